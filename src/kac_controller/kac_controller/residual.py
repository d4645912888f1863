"""Residual kernel actor-critic for the tunnel (beyond the paper).

The paper's tunnel actor is k_theta(s) = 15 + theta^T phi(s) (Gaussian policy, Eqs. 45-46,
updated by Eq. 43 with the sliding-window kernel critic's TD error, Eq. 44). Here the constant
15 becomes a base controller (the tuned PI with source feed-forward, baselines.PIController):

    n_t = shield( clip(round(base(s_t) + a_t), 0, n_max) ),   a_t ~ N(theta^T phi(s_t), sigma_a^2)

clipped to |a_t| <= residual_max_fans (residual policy learning: Silver et al. 2018; Johannink
et al., ICRA 2019). The learner is the paper's: KernelActorCritic (critic.py, actors.py),
learning online from the first minute, composed here with its actor offset 0. What is added
(each can be switched off, docs/tuning.md ablates them):

* **safety layer** (safety.SafetyLayer): above ``co_hard_ppm`` the count is never below the
  base's count + ``boost_fans``; interventions are counted;
* **bounded exploration**: above ``explore_co_max_ppm`` the residual acts with its mean
  (no exploration noise, and so no Eq. 43 step: a - mu = 0);
* **constrained reward** (Altman 1999; Tessler et al., ICLR 2019): with ``lagrange_target`` >= 0
  the learner receives r_t - lambda_t 1[CO_{t+1} > co_limit_ppm] instead of Eq. 47's r_t,
  and lambda_{t+1} = max(0, lambda_t + lagrange_lr (1[CO_{t+1} > co_limit_ppm] - target));
* **richer state**: with ``use_trend`` the state gets the one-minute CO change and source
  change, each scaled from [-scale, +scale] to [0, 1].

With theta = 0 and exploration off the controller is the base controller exactly (the shield
never lowers a count, and round(n_base + 0) = n_base). No rclpy.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np

from .baselines import CO_KEY, SOURCE_KEY, PIController
from kac_ros_common.schema import Validated, setting

from .config import CriticConfig, GaussianActorConfig, KernelACConfig, RBFConfig
from .controller_base import fast_action
from .interface import Action, Observation, StepInfo
from .kernel_ac import KernelActorCritic
from .safety import SafetyLayer


@dataclass(frozen=True)
class ResidualConfig(Validated):
    """The parts of the residual controller beyond the paper (module docstring)."""

    residual_max_fans: float = setting(4.0, "largest correction |a| the learner adds to the "
                                       "base count", unit="fans", min=0.0, max=32.0)
    safety: bool = setting(True, "enable the safety layer")
    co_hard_ppm: float = setting(25.5, "safety layer: above this peak CO never fewer fans than "
                                 "the base controller (+ boost_fans)", unit="ppm", min=0.0,
                                 max=1000.0)
    boost_fans: int = setting(0, "safety layer: fans added to the base count above "
                              "co_hard_ppm", unit="fans", min=0, max=32)
    explore_co_max_ppm: float = setting(25.0, "no exploration noise above this peak CO (1000 = "
                                        "explore everywhere)", unit="ppm", min=0.0, max=1000.0)
    lagrange_target: float = setting(-1.0, "target share of minutes above co_limit_ppm for the "
                                     "learned Lagrange multiplier (< 0: off, Eq. 47 as "
                                     "written)", min=-1.0, max=1.0)
    lagrange_lr: float = setting(0.01, "step of the Lagrange multiplier per minute", min=0.0,
                                 max=100.0)
    lagrange_init: float = setting(0.0, "initial Lagrange multiplier", min=0.0, max=1000.0)
    co_limit_ppm: float = setting(25.0, "the CO limit of the constraint", unit="ppm", min=0.0,
                                  max=1000.0)
    use_trend: bool = setting(False, "append the one-minute CO and source changes to the state")
    co_trend_scale_ppm: float = setting(1.0, "CO change mapped to the state's ends",
                                        unit="ppm/min", min=0.0, max=1000.0, min_exclusive=True)
    source_trend_scale: float = setting(0.5, "source change mapped to the state's ends",
                                        unit="ppm/s per min", min=0.0, max=1000.0,
                                        min_exclusive=True)

class ResidualKernelAC:
    """k = base(s) + theta^T phi(s) with the paper's kernel actor-critic learning theta.

    Args:
        state_dim: the profile's state dimension (the trend adds 2 when ``use_trend``).
        critic, actor, features: the kernel actor-critic's configs (actor offset/low/high
            are overridden: offset 0, bounds +-residual_max_fans, no rounding).
        residual: ResidualConfig.  base: keyword arguments of baselines.PIController.
    """

    name = "kernel_ac_residual"

    def __init__(self, state_dim: int, critic: CriticConfig = CriticConfig(),
                 actor: GaussianActorConfig = GaussianActorConfig(),
                 features: Optional[RBFConfig] = None,
                 residual: ResidualConfig = ResidualConfig(), base: Optional[dict] = None,
                 seed: Optional[int] = None, n_max: int = 32):
        self.residual = residual
        self.n_max = int(n_max)
        self.base_kwargs = dict(base or {})
        self.base_kwargs.setdefault("n_max", self.n_max)
        self.base = PIController(**self.base_kwargs)
        r = float(residual.residual_max_fans)
        self.actor_config = dataclasses.replace(actor, offset=0.0, low=-r, high=r, integer=False)
        dim = int(state_dim) + (2 if residual.use_trend else 0)
        features = dataclasses.replace(features or RBFConfig(state_dim=dim), state_dim=dim)
        self.inner = KernelActorCritic(KernelACConfig(critic=critic, actor=self.actor_config,
                                                      features=features, seed=seed))
        self.shield = SafetyLayer(residual.co_hard_ppm, residual.boost_fans, self.n_max,
                                  enabled=residual.safety)
        self.seed = seed
        self.explore = True
        self._obs_src = self._obs_cache = None   # the observation observe() saw, and its state
        self._reset_own()

    # ------------------------------------------------------------------ helpers
    def _reset_own(self) -> None:
        self.lagrange_ = float(self.residual.lagrange_init)
        self._prev_co = None
        self._prev_src = None
        self.last_base_ = 0
        self.last_residual_ = 0.0
        self.over_steps_ = 0

    @property
    def learning(self) -> bool:
        """The inner learner's switch: False = observe() changes no learned state (theta, the
        critic's window, the Lagrange multiplier)."""
        return self.inner.learning

    @learning.setter
    def learning(self, v: bool) -> None:
        self.inner.learning = bool(v)

    @property
    def actor(self):
        return self.inner.actor

    def runtime_holder(self, group: str):
        """The kernel actor-critic's (``actor.*``)."""
        return self.inner.runtime_holder(group)

    def owned_parameters(self) -> Dict[str, str]:
        return self.inner.owned_parameters()

    @property
    def theta_(self) -> np.ndarray:
        return self.inner.theta_

    @property
    def interventions_(self) -> int:
        return self.shield.interventions

    def _state(self, obs: Observation, advance: bool) -> Observation:
        """The learner's observation: the profile's state, plus the trends if configured."""
        if not self.residual.use_trend:
            return obs
        rc = self.residual
        co = float(obs.signals[CO_KEY])
        src = float(obs.signals[SOURCE_KEY])
        dco = 0.0 if self._prev_co is None else co - self._prev_co
        dsrc = 0.0 if self._prev_src is None else src - self._prev_src
        if advance:
            self._prev_co, self._prev_src = co, src
        extra = [min(1.0, max(0.0, 0.5 + 0.5 * dco / rc.co_trend_scale_ppm)),
                 min(1.0, max(0.0, 0.5 + 0.5 * dsrc / rc.source_trend_scale))]
        return Observation(np.concatenate([np.asarray(obs.state, float), extra]), obs.signals,
                           terminated=obs.terminated, episode_start=obs.episode_start)

    # ------------------------------------------------------------------ interface
    def act(self, observation: Observation) -> Action:
        co = float(observation.signals[CO_KEY])
        n_base = int(round(float(self.base.act(observation).applied[0])))
        obs = self._obs_cache if self._obs_src is observation else \
            self._state(observation, advance=True)
        self._obs_src = None
        self.inner.explore = bool(self.explore) and not (co > self.residual.explore_co_max_ppm)
        a = self.inner.act(obs)
        res = float(a.applied[0])
        n = min(max(int(round(n_base + res)), 0), self.n_max)
        n = self.shield(n, co, n_base)
        self.last_base_, self.last_residual_ = n_base, res
        return fast_action(np.array([float(n)]), np.asarray(a.sample, dtype=float))

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        rc = self.residual
        r = float(reward)
        co = float(next_observation.signals[CO_KEY])
        over = 1.0 if co > rc.co_limit_ppm else 0.0
        self.over_steps_ += int(over)
        if rc.lagrange_target >= 0.0:
            r -= self.lagrange_ * over
            if self.inner.learning:
                self.lagrange_ = max(0.0, self.lagrange_ + rc.lagrange_lr * (over - rc.lagrange_target))
        # the trend state of s_{t+1} is computed once and reused by the next act()
        obs = self._state(next_observation, advance=True)
        self._obs_src, self._obs_cache = next_observation, obs
        return self.inner.observe(r, obs)

    def reset(self, seed: Optional[int] = None) -> None:
        self.base.reset(seed)
        self.inner.reset(seed)
        self.shield.reset()
        self._obs_src = None
        self._reset_own()

    def greedy_action(self, observation: Observation) -> Action:
        """Not supported without side effects on the base PI's integrator."""
        raise NotImplementedError("ResidualKernelAC has no side-effect-free greedy action")

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> Dict[str, object]:
        d = {"inner." + k: v for k, v in self.inner.state_dict().items()}
        b = self.base
        d.update({"kind": self.name, "base.integral": b.integral, "base.n": b.n, "base.v": b.v,
                  "base.s_filt": np.nan if b.s_filt is None else b.s_filt,
                  "lagrange": self.lagrange_,
                  "prev_co": np.nan if self._prev_co is None else self._prev_co,
                  "prev_src": np.nan if self._prev_src is None else self._prev_src})
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        if str(d["kind"]) != self.name:
            raise ValueError(f"state_dict is for {d['kind']!r}, this controller is {self.name!r}")
        self.inner.load_state_dict({k[6:]: v for k, v in d.items() if k.startswith("inner.")})
        b = self.base
        b.integral, b.n, b.v = float(d["base.integral"]), int(d["base.n"]), float(d["base.v"])
        sf = float(d["base.s_filt"])
        b.s_filt = None if sf != sf else sf
        self.lagrange_ = float(d["lagrange"])
        pc, ps = float(d["prev_co"]), float(d["prev_src"])
        self._prev_co = None if pc != pc else pc
        self._prev_src = None if ps != ps else ps
        self._obs_src = None
