"""The kernel actor-critic controller (paper section 2): sliding-window kernel critic
(critic.py, main / alternative / lstd) + Gaussian or Gibbs actor (actors.py), Eq. 43.

One step, in interface order (interface.py):

    a_t  = act(obs_t)           phi(s_t), sample a_t ~ pi_theta(.|s_t)
    info = observe(r_t, obs_{t+1})
           critic.push(s_t, r_t, s_{t+1})     window slides (Eq. 24), A_t refitted (27/29/LSTD)
           TD_t = r_t + gamma V(s_{t+1}) - V(s_t)       (Eq. 44, with the refitted V)
           theta += alpha TD_t grad log pi(a_t|s_t)     (Eq. 43, score at theta_t)

If ``act`` receives a state different from the last ``next_observation`` (e.g. the plant was
reset without resetting the controller), the critic starts a new chain from that state (empty
window; the actor keeps theta), because the window must hold consecutive transitions.

Episodic tasks (Observation flags, interface.py; beyond the paper): ``observe(r, obs)`` with
``obs.terminated`` admits a terminal transition (no bootstrap: TD = r - V(s_t)), and
``act(obs)`` with ``obs.episode_start`` bridges the critic's window to the new episode's first
state (SlidingWindowCritic.bridge: the window is kept, the link is weighted 0) instead of
starting a new chain; with an empty window it starts one as before. No actor update happens at
a bridge (there is no transition to learn from).
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np

from .actors import make_actor
from .config import KernelACConfig
from .controller_base import PolicyControllerBase, fast_step_info
from .critic import SlidingWindowCritic
from .features import FeatureMap, RBFFeatures
from .interface import Action, Observation, StepInfo


class KernelActorCritic(PolicyControllerBase):
    """Kernel actor-critic behind the Controller interface.

    Args:
        config:   KernelACConfig (critic, actor = GaussianActorConfig | GibbsActorConfig,
                  features = RBFConfig, seed).
        features: optional feature map for the actor (default RBFFeatures.from_config).

    name: ``"kernel_ac_main"``, ``"kernel_ac_alternative"`` or ``"kernel_ac_lstd"``.
    """

    def __init__(self, config: KernelACConfig = KernelACConfig(),
                 features: Optional[FeatureMap] = None):
        self.config = config
        self.name = f"kernel_ac_{config.critic.method}"
        self._features_arg = features
        self._build(config.seed)

    def _build(self, seed: Optional[int]) -> None:
        cfg = self.config
        features = self._features_arg or RBFFeatures.from_config(cfg.features)
        self.state_dim = getattr(features, "state_dim", cfg.features.state_dim)
        self.critic = SlidingWindowCritic(cfg.critic, self.state_dim)
        self._init_policy(make_actor(cfg.actor, features.n_features), features, seed)

    # ------------------------------------------------------------------ interface
    def act(self, observation: Observation) -> Action:
        action = self._policy_act(observation)
        c = self.critic
        if c.n_states and getattr(observation, "episode_start", False):
            # a new environment episode: link the window across the boundary (no transition
            # leads into this state); in evaluation (learning off) the critic is left alone
            if self.learning:
                c.bridge(self._s_t)
        # the chain continues if this is the state observe() received (same object or equal)
        elif c.n_states == 0 or (observation.state is not self._next_state_ref
                                 and not np.array_equal(c.last_state, self._s_t)):
            c.start(self._s_t)
        return action

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        self._require_pending()
        c = self.critic
        s_next = next_observation.state
        self._next_state_ref = s_next
        if s_next.__class__ is not np.ndarray or s_next.ndim != 1:
            s_next = np.asarray(s_next, dtype=float).reshape(-1)
        self._pending = False
        self.steps_ += 1
        terminated = getattr(next_observation, "terminated", False)
        if not self.learning:
            self._next_state_ref = None     # the window did not advance: next act() re-checks
            if terminated:                  # no bootstrap from a terminal state
                v = 0.0
                td = float(reward) - c.value(self._s_t)
            else:
                v = c.value(s_next)
                td = float(reward) + c.gamma * v - c.value(self._s_t)
            return StepInfo(td_error=td, value=v, window_fill=c.n_transitions,
                            window_size=c.N, learning=False)
        td = c.push(self._s_t, reward, s_next, terminated)
        learning = c.ready
        if learning and td == td:
            if self._gibbs:
                self.actor.update(td, self.actor.score(self._phi_t, self._a_t))
            else:                                     # same Eq. 43 step, one BLAS call
                self.actor.step(self._phi_t, self._a_t, self._mu_t, td)
        return fast_step_info(td_error=td, value=c.last_value_,
                              critic_solve_time_s=c.solve_time_s, window_fill=c.n_transitions,
                              window_size=c.N, solve_failed=c.solve_failed_,
                              learning=learning)

    def reset(self, seed: Optional[int] = None) -> None:
        """Forget everything learned (theta = theta_0, empty window); reseed if ``seed`` given,
        otherwise the RNG stream continues."""
        rng = self.rng
        self._build(self.seed if seed is None else seed)
        if seed is None:
            self.rng = rng

    # ------------------------------------------------------------------ inspection
    @property
    def alpha_(self) -> np.ndarray:
        return self.critic.alpha_

    @property
    def window_(self) -> np.ndarray:
        return self.critic.window_

    def value(self, state: np.ndarray) -> float:
        """V(s) of the current critic (Eq. 28)."""
        return self.critic.value(np.asarray(state, float))

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> Dict[str, object]:
        """Everything needed to continue exactly: critic, actor, RNG, pending (s_t, a_t)."""
        d = self._base_state()
        d["kind"] = self.name
        for k, v in self.critic.state_dict().items():
            d["critic." + k] = v
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        if str(d["kind"]) != self.name:
            raise ValueError(f"state_dict is for {d['kind']!r}, this controller is {self.name!r}")
        self._load_base_state(d)
        self.critic.load_state_dict({k[len("critic."):]: v for k, v in d.items()
                                     if k.startswith("critic.")})
