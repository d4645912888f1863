"""Double DQN for discrete actions (:class:`DQNAgent`)."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..interface import Observation
from .agent_base import _ReplayAgent
from .arrays import _assign
from .configs import DQNConfig
from .networks import MLP, huber
from .optim import Adam, _clip_, _polyak, _set_adam


class DQNAgent(_ReplayAgent):
    """Double DQN controller for a discrete action set.

    ``actions[i]`` is the ``applied`` vector (plant units) of action index ``i``; ``act``
    returns ``Action(applied=actions[i], sample=[i])``.

    Per online step (``observe``): compute the reported TD error of the transition (before any
    update), store it (as an n-step transition once ``n_step`` steps are queued), then, once
    ``learning_starts`` steps are observed and the buffer holds ``batch_size`` transitions, do
    ``updates_per_step`` minibatch updates: Huber loss on ``y - Q(s, a)`` with
    ``y = R + gamma^n Q_target(s', argmax_a Q(s', a))`` (no bootstrap after a terminal),
    global-norm clip, Adam, target update every ``target_period`` updates.

    StepInfo: ``td_error`` = the one-step ``r + gamma boot(s') - Q(s, a)`` of the latest
    transition under the networks as they were when it arrived (``boot`` as in learning: the
    Double-DQN ``Q_target(s', argmax Q(s', .))``, or ``max_a' Q_target(s', a')`` with
    ``double=False``), in scaled reward units, whatever ``n_step`` is; ``value`` =
    ``max_a Q(s', a)`` under the online network after this step's updates (what the next
    ``act`` uses); ``learning`` = the agent's ``learning`` switch (training mode).

    ``observe(..., terminal=True)`` marks ``s'`` as terminal (no bootstrap); the plants here are
    continuing tasks and never need it.
    """

    name = "dqn"
    config_cls = DQNConfig

    def __init__(self, state_dim: int, actions: Sequence[Sequence[float]] | Sequence[float],
                 config: DQNConfig | None = None):
        super().__init__(state_dim, actions, config)

    def _build_nets(self, rng: np.random.Generator) -> None:
        c = self.config
        self.q = MLP((self.state_dim, *c.hidden, self.n_actions), c.activation, rng,
                     out_scale=c.out_init_scale)
        self.q_target = self.q.clone()
        self.opt = Adam(self.q.n_params, c.lr, c.adam_beta1, c.adam_beta2, c.adam_eps)
        self._dq = np.zeros((2 * c.batch_size, self.n_actions))

    def _invalidate(self) -> None:
        self._cache_s: np.ndarray | None = None     # state whose online Q-values are cached
        self._cache_q: np.ndarray | None = None

    # -- policy --------------------------------------------------------------------------
    @property
    def epsilon(self) -> float:
        """Current exploration rate (linear decay over ``eps_decay_steps`` online steps)."""
        c = self.config
        if not self.learning:
            return c.eps_eval
        if c.eps_decay_steps == 0:
            return c.eps_end
        frac = min(1.0, self.steps / c.eps_decay_steps)
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def q_values(self, observation: Observation | np.ndarray) -> np.ndarray:
        """Online-network Q-values of one state (copy)."""
        s = self._state(observation)
        return self.q.forward(s[None, :])[0].copy()

    def _q_cached(self, s: np.ndarray) -> np.ndarray:
        if self._cache_s is not None and np.array_equal(self._cache_s, s):
            return self._cache_q
        q = self.q.forward(s[None, :])[0]
        self._cache_s, self._cache_q = s.copy(), q
        return q

    def _choose(self, s: np.ndarray) -> int:
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return int(np.argmax(self._q_cached(s)))

    def greedy_action(self, observation: Observation | np.ndarray) -> int:
        return int(np.argmax(self.q_values(observation)))

    # -- learning ------------------------------------------------------------------------
    def td_target(self, r: np.ndarray, s2: np.ndarray, disc: np.ndarray) -> np.ndarray:
        """Learning target ``y = r + disc * boot(s2)`` for a batch (rewards already scaled;
        ``disc`` = ``gamma**n``, 0 for terminal ``s2``); ``boot`` is
        ``Q_target(s2, argmax_a Q(s2, a))`` (Double DQN) or ``max_a Q_target(s2, a)``."""
        qt = self.q_target.forward(s2)
        if self.config.double:
            a_star = np.argmax(self.q.forward(s2), axis=1)
            boot = qt[np.arange(len(a_star)), a_star]
        else:
            boot = qt.max(axis=1)
        return r + disc * boot

    def _td_error(self, s, a, r, s2, terminal) -> float:
        disc = 0.0 if terminal else self.config.gamma
        y = self.td_target(np.array([r]), s2[None, :], np.array([disc]))[0]
        return float(y - self._q_cached(s)[a])

    def _value(self, s2: np.ndarray) -> float:
        return float(np.max(self._q_cached(s2)))

    def update(self) -> None:
        c = self.config
        B = c.batch_size
        s, a, r, s2, disc = self.replay.sample(self.rng, B)
        # one online pass over [s; s2]: Q(s, .) for the loss, Q(s2, .) for the Double-DQN argmax
        q_all, cache = self.q.forward(np.concatenate((s, s2)), keep=True)
        qt = self.q_target.forward(s2)
        rows = self._rows
        if c.double:
            boot = qt[rows, np.argmax(q_all[B:], axis=1)]
        else:
            boot = qt.max(axis=1)
        y = r + disc * boot                                    # = td_target(r, s2, disc)
        err = q_all[rows, a] - y                               # d(0.5 err^2)/dq = err
        np.clip(err, -c.huber_delta, c.huber_delta, out=err)   # Huber derivative
        dq = self._dq                                          # (2B, A); rows B.. stay zero
        dq[:B].fill(0.0)
        dq[rows, a] = err / B                                  # mean over the batch
        g = self.q.backward(cache, dq)
        self.last_grad_norm = _clip_(g, c.grad_clip_norm)
        _set_adam(self.opt, c.lr, c)
        self.opt.step(self.q.params, g)
        if (self.updates + 1) % c.target_period == 0:
            _polyak(self.q_target, self.q, c.target_tau)

    def update_target(self, tau: float) -> None:
        """``target <- (1 - tau) target + tau online``."""
        _polyak(self.q_target, self.q, tau)

    def loss(self, s, a, r, s2, disc) -> float:
        """Mean Huber loss of a batch under the current networks (diagnostics / tests)."""
        y = self.td_target(np.asarray(r, float), np.asarray(s2, float), np.asarray(disc, float))
        q = self.q.forward(np.asarray(s, float))
        l, _ = huber(q[np.arange(len(y)), np.asarray(a)] - y, self.config.huber_delta)
        return float(np.mean(l))

    # -- persistence ---------------------------------------------------------------------
    def _nets_state(self) -> dict:
        return {"q": self.q.params.copy(), "q_target": self.q_target.params.copy(),
                "adam": self.opt.state_dict()}

    def _load_nets_state(self, d: Mapping[str, Any]) -> None:
        _assign(self.q.params, d["q"], "q")
        _assign(self.q_target.params, d["q_target"], "q_target")
        self.opt.load_state_dict(d["adam"])
