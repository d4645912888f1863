"""Actors: the Gaussian policy (Eqs. 45-46) and the Gibbs (softmax) policy, with their score
functions grad_theta log pi(a|s) and the policy-gradient step of Eq. 43,

    theta <- theta + alpha * TD_t * grad_theta log pi_theta(a_t | s_t).

k_theta(s) (undefined in the paper) is linear in a feature map phi (see features.py):
Gaussian: mean mu(s) = offset + theta^T phi(s); Gibbs: logits theta_b^T phi(s) / T.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import get_blas_funcs

from .config import GaussianActorConfig, GibbsActorConfig, validate


_axpy = get_blas_funcs("axpy", (np.zeros(1),))


def _policy_step(theta: np.ndarray, score: np.ndarray, step: float) -> None:
    """theta += step * score, in place (BLAS axpy on the flat views)."""
    if step != 0.0:
        _axpy(score.reshape(-1), theta.reshape(-1), a=step)


class GaussianActor:
    """a ~ N(mu(s), sigma_a^2), mu(s) = offset + theta^T phi(s)   (Eqs. 45-46), scalar action.

    Applied action (plant units): ``clip(round(a), low, high)`` if ``integer`` (the tunnel fan
    count) else ``clip(a, low, high)``. The score always uses the raw, unrounded sample a:

        grad_theta log pi(a|s) = (a - mu(s)) / sigma_a^2 * phi(s).
    """

    def __init__(self, config: GaussianActorConfig, n_features: int):
        validate(config)
        self.config = config
        self.n_features = int(n_features)
        self.theta_ = np.full(self.n_features, float(config.theta0))
        self._inv_var = 1.0 / (config.sigma_a * config.sigma_a)
        self._offset = float(config.offset)
        self._sigma_a = float(config.sigma_a)
        self._integer = bool(config.integer)
        self._low, self._high = float(config.low), float(config.high)
        self._score = np.empty(self.n_features)

    def set_config(self, config: GaussianActorConfig) -> None:
        """Swap the configuration (e.g. a runtime learning-rate or exploration change) and
        refresh everything cached from it; theta is kept."""
        validate(config)
        self.config = config
        self._inv_var = 1.0 / (config.sigma_a * config.sigma_a)
        self._offset = float(config.offset)
        self._sigma_a = float(config.sigma_a)
        self._integer = bool(config.integer)
        self._low, self._high = float(config.low), float(config.high)

    @property
    def n_params(self) -> int:
        return self.theta_.size

    def mean(self, phi: np.ndarray) -> float:
        return self._offset + float(self.theta_.dot(phi))

    def sample(self, phi: np.ndarray, rng: np.random.Generator) -> float:
        """Raw sample a ~ N(mu, sigma_a^2) (Eq. 45)."""
        return (self._offset + float(self.theta_.dot(phi))
                + self._sigma_a * rng.standard_normal())

    def applied(self, a: float) -> np.ndarray:
        """Plant command for a raw sample: clip(round(a), low, high) (or without rounding).
        Rounding is to the nearest integer, halves to even (Python round / np.rint)."""
        if self._integer:
            a = float(round(a))
        return np.array([min(max(a, self._low), self._high)])

    def log_prob(self, phi: np.ndarray, a: float) -> float:
        """log pi(a|s) of Eq. 46."""
        sa = self.config.sigma_a
        z = (a - self.mean(phi)) / sa
        return float(-0.5 * z * z - np.log(sa * np.sqrt(2.0 * np.pi)))

    def score(self, phi: np.ndarray, a: float) -> np.ndarray:
        """grad_theta log pi(a|s) = (a - mu) phi / sigma_a^2 (reused buffer, flat)."""
        np.multiply(phi, (a - self.mean(phi)) * self._inv_var, out=self._score)
        return self._score

    def update(self, td: float, score: np.ndarray, alpha: float | None = None) -> None:
        """Eq. 43: theta += alpha * TD * score."""
        _policy_step(self.theta_, score, (self.config.alpha if alpha is None else alpha) * td)

    def greedy(self, phi: np.ndarray) -> float:
        """The mean action mu(s) (raw, before rounding/clipping)."""
        return self.mean(phi)

    def step(self, phi: np.ndarray, a: float, mu: float, td: float) -> None:
        """Eq. 43 in one BLAS call: theta += alpha TD (a - mu) / sigma_a^2 phi, where ``mu`` is
        mu(s) at the current theta (the controller caches it from act())."""
        coef = self.config.alpha * td * (a - mu) * self._inv_var
        if coef != 0.0:
            _axpy(phi, self.theta_, a=coef)

    def state_dict(self) -> dict:
        return {"theta": self.theta_.copy()}

    def load_state_dict(self, d: dict) -> None:
        self.theta_[...] = np.asarray(d["theta"]).reshape(self.theta_.shape)


class GibbsActor:
    """pi(b|s) = softmax_b(theta_b^T phi(s) / T) over ``len(actions)`` discrete actions.

    theta_ has shape (n_actions, n_features). Score (flattened like theta_):

        grad_{theta_b} log pi(a|s) = (1[a = b] - pi(b|s)) phi(s) / T.

    ``applied(a)`` returns ``actions[a]`` (e.g. the crawler's motor directions).
    """

    def __init__(self, config: GibbsActorConfig, n_features: int):
        validate(config)
        self.config = config
        self.actions = np.asarray(config.actions, float)
        self.n_actions = len(self.actions)
        self.n_features = int(n_features)
        self.theta_ = np.full((self.n_actions, self.n_features), float(config.theta0))
        self._score = np.empty_like(self.theta_)
        self._pi = np.empty(self.n_actions)

    @property
    def n_params(self) -> int:
        return self.theta_.size

    def probs(self, phi: np.ndarray) -> np.ndarray:
        """pi(.|s) (reused buffer)."""
        z = self.theta_.dot(phi, out=self._pi)
        if self.config.temperature != 1.0:
            z /= self.config.temperature
        z -= z.max()
        np.exp(z, out=z)
        z /= z.sum()
        return z

    def sample(self, phi: np.ndarray, rng: np.random.Generator) -> int:
        """Action index drawn from pi(.|s) by inverse CDF with one uniform."""
        pi = self.probs(phi)
        u = rng.random()
        idx = int(np.searchsorted(np.cumsum(pi), u, side="right"))
        return min(idx, self.n_actions - 1)

    def applied(self, a: int) -> np.ndarray:
        return self.actions[int(a)].copy()

    def log_prob(self, phi: np.ndarray, a: int) -> float:
        z = self.theta_ @ phi / self.config.temperature
        m = z.max()
        return float(z[int(a)] - m - np.log(np.exp(z - m).sum()))

    def score(self, phi: np.ndarray, a: int) -> np.ndarray:
        """grad_theta log pi(a|s), shape (n_actions, n_features) (reused buffer)."""
        pi = self.probs(phi)
        g = -pi
        g[int(a)] += 1.0
        if self.config.temperature != 1.0:
            g /= self.config.temperature
        np.multiply(g[:, None], phi[None, :], out=self._score)
        return self._score

    def update(self, td: float, score: np.ndarray, alpha: float | None = None) -> None:
        """Eq. 43: theta += alpha * TD * score."""
        _policy_step(self.theta_, score, (self.config.alpha if alpha is None else alpha) * td)

    def greedy(self, phi: np.ndarray) -> int:
        return int(np.argmax(self.theta_ @ phi))

    def state_dict(self) -> dict:
        return {"theta": self.theta_.copy()}

    def load_state_dict(self, d: dict) -> None:
        self.theta_[...] = np.asarray(d["theta"]).reshape(self.theta_.shape)


def make_actor(config, n_features: int):
    """GaussianActor or GibbsActor from the matching config."""
    if isinstance(config, GaussianActorConfig):
        return GaussianActor(config, n_features)
    if isinstance(config, GibbsActorConfig):
        return GibbsActor(config, n_features)
    raise ValueError(f"actor config {config!r}: must be GaussianActorConfig or GibbsActorConfig")
