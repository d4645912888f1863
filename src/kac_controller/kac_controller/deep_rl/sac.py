"""Discrete soft actor-critic (:class:`SACDiscreteAgent`)."""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..interface import Observation
from .agent_base import _ReplayAgent
from .arrays import _assign
from .configs import SACDiscreteConfig
from .networks import MLP, _log_softmax
from .optim import Adam, _clip_, _polyak, _set_adam


class SACDiscreteAgent(_ReplayAgent):
    """Soft actor-critic for discrete actions (Christodoulou 2019, arXiv:1910.07207).

    Actor: softmax policy ``pi(.|s)`` from an MLP of logits. Two critics ``Q1, Q2`` (one
    2-member :class:`MLP` ensemble ``critic``, one Adam, gradient clipped on the joint norm)
    with a Polyak target ``critic_target``. Per update (minibatch from replay, n-step returns as in :class:`DQNAgent`):

    * critic target  ``y = R + disc * sum_a' pi(a'|s') [min_i Q_i,target(s', a') - alpha log pi(a'|s')]``;
      each critic minimises the Huber loss of ``Q_i(s, a) - y`` (``huber_delta``; large = MSE);
    * actor          minimises ``E_s sum_a pi(a|s) [alpha log pi(a|s) - min_i Q_i(s, a)]``
                     (gradient w.r.t. the logits ``z``: ``pi * (h - <pi, h>)``, ``h = alpha log pi - minQ``),
                     with the critics' values from before this update's critic steps;
    * temperature    with ``autotune_alpha``, ``log alpha`` takes an Adam step along
                     ``H(pi) - H_target``, ``H_target = target_entropy_ratio * log(n_actions)``.

    Acting: sample ``a ~ pi(.|s)`` when training; in eval mode ``argmax pi`` (``eval_greedy``).
    StepInfo: ``td_error`` = one-step ``r + gamma V_target(s') - min_i Q_i(s, a)`` before the
    update (``V_target`` the soft value of the target above); ``value`` = soft
    ``V(s') = sum_a pi(a|s') [min_i Q_i(s', a) - alpha log pi(a|s')]`` with the online critics
    after this step's updates.
    """

    name = "sac_discrete"
    config_cls = SACDiscreteConfig

    def __init__(self, state_dim: int, actions: Sequence[Sequence[float]] | Sequence[float],
                 config: SACDiscreteConfig | None = None):
        super().__init__(state_dim, actions, config)

    def _build_nets(self, rng: np.random.Generator) -> None:
        c = self.config
        sizes = (self.state_dim, *c.hidden, self.n_actions)
        self.actor = MLP(sizes, c.activation, rng, out_scale=c.out_init_scale)
        # the twin critics Q1, Q2 as one 2-member ensemble (evaluated together; member k is
        # critic.W[i][k], critic.b[i][k, 0]); forward gives (2, B, n_actions)
        self.critic = MLP(sizes, c.activation, rng, out_scale=c.out_init_scale, ensemble=2)
        self.critic_target = self.critic.clone()
        ab = (c.adam_beta1, c.adam_beta2, c.adam_eps)
        self.actor_opt = Adam(self.actor.n_params, c.actor_lr, *ab)
        self.critic_opt = Adam(self.critic.n_params, c.critic_lr, *ab)
        self.log_alpha = np.array([math.log(c.init_alpha)])
        self.alpha_opt = Adam(1, c.alpha_lr, *ab)
        self.target_entropy = c.target_entropy_ratio * math.log(self.n_actions)
        self.last_entropy = float("nan")
        self._dq = np.zeros((2, c.batch_size, self.n_actions))

    @property
    def alpha(self) -> float:
        return float(math.exp(self.log_alpha[0]))

    # -- policy --------------------------------------------------------------------------
    def policy(self, observation: Observation | np.ndarray) -> np.ndarray:
        """``pi(.|s)`` of one state."""
        s = self._state(observation)
        return np.exp(_log_softmax(self.actor.forward(s[None, :])[0]))

    def greedy_action(self, observation: Observation | np.ndarray) -> int:
        return int(np.argmax(self.policy(observation)))

    def q_values(self, observation: Observation | np.ndarray) -> np.ndarray:
        """``min(Q1, Q2)(s, .)`` of one state."""
        s = self._state(observation)[None, :]
        return self.critic.forward(s).min(axis=0)[0]

    def _choose(self, s: np.ndarray) -> int:
        p = np.exp(_log_softmax(self.actor.forward(s[None, :])[0]))
        if not self.training and self.config.eval_greedy:
            return int(np.argmax(p))
        cp = np.cumsum(p)
        return int(min(np.searchsorted(cp, self.rng.random() * cp[-1], side="right"),
                       self.n_actions - 1))

    # -- learning ------------------------------------------------------------------------
    def _soft_value(self, s2: np.ndarray, critic: MLP) -> np.ndarray:
        logp = _log_softmax(self.actor.forward(s2))
        qmin = critic.forward(s2).min(axis=0)
        return np.sum(np.exp(logp) * (qmin - self.alpha * logp), axis=1)

    def td_target(self, r: np.ndarray, s2: np.ndarray, disc: np.ndarray) -> np.ndarray:
        """Critic target ``y = r + disc * V_target(s2)`` for a batch (rewards already scaled)."""
        return r + disc * self._soft_value(s2, self.critic_target)

    def _td_error(self, s, a, r, s2, terminal) -> float:
        disc = 0.0 if terminal else self.config.gamma
        y = self.td_target(np.array([r]), s2[None, :], np.array([disc]))[0]
        return float(y - self.q_values(s)[a])

    def _value(self, s2: np.ndarray) -> float:
        return float(self._soft_value(s2[None, :], self.critic)[0])

    def actor_loss_grad(self, s: np.ndarray, qmin: np.ndarray | None = None
                        ) -> tuple[float, np.ndarray, float]:
        """Actor loss on states ``s`` given ``qmin = min(Q1, Q2)(s, .)`` (default: the current
        critics), its gradient (written into ``actor.grad``, returned) and the mean entropy."""
        z, cache = self.actor.forward(s, keep=True)
        logp = _log_softmax(z)
        p = np.exp(logp)
        if qmin is None:
            qmin = self.critic.forward(s).min(axis=0)
        h = self.alpha * logp - qmin
        loss = float(np.mean(np.sum(p * h, axis=1)))
        dz = p * (h - np.sum(p * h, axis=1, keepdims=True))
        dz /= len(s)
        g = self.actor.backward(cache, dz)
        entropy = float(-np.mean(np.sum(p * logp, axis=1)))
        return loss, g, entropy

    def _update(self) -> None:
        c = self.config
        B = c.batch_size
        s, a, r, s2, disc = self.replay.sample(self.rng, B)
        y = self.td_target(r, s2, disc)
        rows = self._rows
        # both critics in one pass; loss = sum over the two critics of the batch-mean Huber
        q, cache = self.critic.forward(s, keep=True)           # (2, B, A)
        err = q[:, rows, a] - y                                 # (2, B)
        np.clip(err, -c.huber_delta, c.huber_delta, out=err)
        dq = self._dq
        dq.fill(0.0)
        dq[:, rows, a] = err / B
        g = self.critic.backward(cache, dq)
        _clip_(g, c.grad_clip_norm)                             # global norm over both critics
        _set_adam(self.critic_opt, c.critic_lr, c)
        self.critic_opt.step(self.critic.params, g)
        # actor and temperature losses use the same batch and the critics as they were before
        # this update's critic step (as in the usual simultaneous SAC update)
        _, g, entropy = self.actor_loss_grad(s, q.min(axis=0))
        self.last_grad_norm = _clip_(g, c.grad_clip_norm)
        _set_adam(self.actor_opt, c.actor_lr, c)
        self.actor_opt.step(self.actor.params, g)
        self.last_entropy = entropy
        self.target_entropy = c.target_entropy_ratio * math.log(self.n_actions)
        if c.autotune_alpha:
            _set_adam(self.alpha_opt, c.alpha_lr, c)
            # J(log a) = log a * (H - H_target) (Haarnoja et al. 2018, Eq. 18 for discrete pi);
            # dJ/dlog a = H - H_target: alpha falls while the policy is more random than wanted
            self.alpha_opt.step(self.log_alpha, np.array([entropy - self.target_entropy]))
        if (self.updates + 1) % c.target_period == 0:
            _polyak(self.critic_target, self.critic, c.target_tau)

    # -- persistence ---------------------------------------------------------------------
    _NETS = ("actor", "critic", "critic_target")
    _OPTS = ("actor_opt", "critic_opt", "alpha_opt")

    def _nets_state(self) -> dict:
        d = {k: getattr(self, k).params.copy() for k in self._NETS}
        d.update({k: getattr(self, k).state_dict() for k in self._OPTS})
        d["log_alpha"] = self.log_alpha.copy()
        return d

    def _load_nets_state(self, d: Mapping[str, Any]) -> None:
        for k in self._NETS:
            _assign(getattr(self, k).params, d[k], k)
        for k in self._OPTS:
            getattr(self, k).load_state_dict(d[k])
        _assign(self.log_alpha, d["log_alpha"], "log_alpha")
