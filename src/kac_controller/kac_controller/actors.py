"""Actors: the Gaussian policy (Eqs. 45-46) and the Gibbs (softmax) policy, with their score
functions grad_theta log pi(a|s) and the policy-gradient step of Eq. 43,

    theta <- theta + alpha * TD_t * grad_theta log pi_theta(a_t | s_t).

k_theta(s) (undefined in the paper) is linear in a feature map phi (see features.py):
Gaussian: mean mu(s) = offset + theta^T phi(s); Gibbs: logits theta_b^T phi(s) / T.

Gaussian actors, scalar and vector
----------------------------------
``GaussianActor`` is the paper's scalar policy (Eqs. 45-46, ``action_dim`` = 1): theta is a
vector of n_features. ``VectorGaussianActor`` (``action_dim`` = d > 1, e.g. a d-dimensional
Gymnasium Box) is its componentwise extension,

    a ~ N(mu(s), sigma_a^2 I_d),   mu(s) = offset + Theta^T phi(s),   Theta: (n_features, d),
    log pi(a|s) = -||a - mu(s)||^2 / (2 sigma_a^2) - d log(sigma_a sqrt(2 pi)),
    grad_Theta log pi(a|s) = phi(s) (a - mu(s))^T / sigma_a^2          (n_features x d),

i.e. d independent copies of Eq. 46 sharing phi and sigma_a; for d = 1 it is Eq. 46 itself.
``GaussianActor(config, n)`` with ``config.action_dim > 1`` returns a VectorGaussianActor; with
``action_dim`` = 1 it is the scalar class, whose code path is unchanged (the paper's tunnel
results reproduce bit for bit; tests/core/test_vector_actor.py checks it against a copy of the
original formulas).

Bounded actions: ``GaussianActorConfig.bound``. The plant receives applied = g(a), a
deterministic function of the raw sample a, per component:

    "clip":  g(a) = clip(a, low, high)      (after round(a) if ``integer``; the paper's tunnel)
    "tanh":  g(a) = low + (high - low) (tanh(a) + 1) / 2      (then rounded if ``integer``)

In both cases the learning step uses the Gaussian score of the *raw* sample a, never of g(a).
This is the likelihood-ratio gradient of what was applied: the policy of Eqs. 45-46 is a
density over a, and the plant followed by g is simply another plant whose input is a, so the
policy-gradient estimate of Eqs. 40-43 holds with grad log pi(a|s) of Eq. 46 unchanged.
For "tanh" (without rounding), g is a bijection onto (low, high): the density of u = g(a) is
pi(a|s) / |g'(a)|, and log |g'(a)| does not depend on theta, so grad_theta log p(u|s) =
grad_theta log pi(a|s) exactly: the raw score *is* the score of the applied action. For "clip"
the applied action has atoms at the bounds; the raw score still gives an unbiased gradient
(a sample beyond a bound moves mu although the plant saw the bound, which adds variance,
not bias). The greedy (evaluation) action is g(mu(s)): for a monotone g, the median of the
applied action.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import get_blas_funcs

from .config import GaussianActorConfig, GibbsActorConfig


_axpy = get_blas_funcs("axpy", (np.zeros(1),))


def _policy_step(theta: np.ndarray, score: np.ndarray, step: float) -> None:
    """theta += step * score, in place (BLAS axpy on the flat views)."""
    if step != 0.0:
        _axpy(score.reshape(-1), theta.reshape(-1), a=step)


class GaussianActor:
    """a ~ N(mu(s), sigma_a^2), mu(s) = offset + theta^T phi(s)   (Eqs. 45-46), scalar action.

    Applied action (plant units), ``bound`` = "clip": ``clip(round(a), low, high)`` if
    ``integer`` (the tunnel fan count) else ``clip(a, low, high)``; ``bound`` = "tanh":
    ``low + (high - low) (tanh(a) + 1) / 2`` (rounded if ``integer``). The score always uses
    the raw, unrounded sample a (module docstring):

        grad_theta log pi(a|s) = (a - mu(s)) / sigma_a^2 * phi(s).

    ``GaussianActor(config, n)`` with ``config.action_dim > 1`` builds a VectorGaussianActor.
    """

    action_dim = 1

    def __new__(cls, *args, **kwargs):
        # (*args: copy and pickle call __new__ without arguments)
        config = args[0] if args else kwargs.get("config")
        if cls is GaussianActor and getattr(config, "action_dim", 1) > 1:
            cls = VectorGaussianActor
        return super().__new__(cls)

    def __init__(self, config: GaussianActorConfig, n_features: int):
        self.config = config
        self.n_features = int(n_features)
        self.theta_ = np.full(self.n_features, float(config.theta0))
        self._inv_var = 1.0 / (config.sigma_a * config.sigma_a)
        self._offset = float(config.offset)
        self._sigma_a = float(config.sigma_a)
        self._integer = bool(config.integer)
        self._low, self._high = float(config.low), float(config.high)
        self._tanh = config.bound == "tanh"
        self._score = np.empty(self.n_features)

    def set_config(self, config: GaussianActorConfig) -> None:
        """Swap the configuration (e.g. a runtime learning-rate or exploration change) and
        refresh everything cached from it; theta is kept."""
        if config.action_dim != self.action_dim:
            raise ValueError(f"GaussianActorConfig.action_dim = {config.action_dim} cannot "
                             f"change on a running actor with action_dim {self.action_dim}")
        self.config = config
        self._inv_var = 1.0 / (config.sigma_a * config.sigma_a)
        self._offset = float(config.offset)
        self._sigma_a = float(config.sigma_a)
        self._integer = bool(config.integer)
        self._low, self._high = float(config.low), float(config.high)
        self._tanh = config.bound == "tanh"

    @property
    def n_params(self) -> int:
        return self.theta_.size

    @property
    def sigma_a(self) -> float:
        """The exploration std sigma_a of Eq. 45 (``config.sigma_a``; read-only: a change goes
        through :meth:`set_config`)."""
        return self._sigma_a

    def mean(self, phi: np.ndarray) -> float:
        return self._offset + float(self.theta_.dot(phi))

    def sample(self, phi: np.ndarray, rng: np.random.Generator) -> float:
        """Raw sample a ~ N(mu, sigma_a^2) (Eq. 45)."""
        return (self._offset + float(self.theta_.dot(phi))
                + self._sigma_a * rng.standard_normal())

    def applied(self, a: float) -> np.ndarray:
        """Plant command for a raw sample: clip(round(a), low, high) (or without rounding);
        with bound "tanh", low + (high - low) (tanh(a) + 1) / 2 first (then rounded and
        clipped, which only guards the ends against rounding).
        Rounding is to the nearest integer, halves to even (Python round / np.rint)."""
        if self._tanh:
            a = self._low + (self._high - self._low) * (math.tanh(a) + 1.0) / 2.0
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
        """The mean action mu(s) (raw, before rounding/clipping; ``applied`` maps it)."""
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


class VectorGaussianActor(GaussianActor):
    """a ~ N(mu(s), sigma_a^2 I_d), mu(s) = offset + Theta^T phi(s), Theta (n_features, d):
    the componentwise Eqs. 45-46 for a d-dimensional action (module docstring).

    Arrays instead of floats: ``mean``, ``sample``, ``greedy`` return (d,) arrays, ``applied``
    maps each component with ``bound`` (the same g as the scalar actor), ``score`` is the
    (n_features, d) matrix phi (a - mu)^T / sigma_a^2 (flattened like theta_ where a flat
    vector is needed, e.g. by the natural actor-critic), ``step`` is Eq. 43 as one rank-one
    update. ``low``, ``high``, ``offset``, ``sigma_a`` are shared by all components (the gym
    profile works in normalised units [-1, 1] per component and maps them to the Box).
    """

    def __init__(self, config: GaussianActorConfig, n_features: int):
        self.action_dim = int(config.action_dim)
        self.config = config
        self.n_features = int(n_features)
        self.theta_ = np.full((self.n_features, self.action_dim), float(config.theta0))
        self._score = np.empty_like(self.theta_)
        self._cache(config)

    def _cache(self, config: GaussianActorConfig) -> None:
        self._inv_var = 1.0 / (config.sigma_a * config.sigma_a)
        self._offset = float(config.offset)
        self._sigma_a = float(config.sigma_a)
        self._integer = bool(config.integer)
        self._low, self._high = float(config.low), float(config.high)
        self._tanh = config.bound == "tanh"

    def set_config(self, config: GaussianActorConfig) -> None:
        """Swap the configuration (runtime alpha / sigma_a); theta and action_dim are kept."""
        if config.action_dim != self.action_dim:
            raise ValueError(f"GaussianActorConfig.action_dim = {config.action_dim} cannot "
                             f"change on a running actor with action_dim {self.action_dim}")
        self.config = config
        self._cache(config)

    def mean(self, phi: np.ndarray) -> np.ndarray:
        """mu(s) = offset + Theta^T phi(s), shape (d,) (a new array)."""
        mu = phi.dot(self.theta_)
        mu += self._offset
        return mu

    def sample(self, phi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Raw sample a ~ N(mu, sigma_a^2 I) (Eq. 45 per component), one standard normal
        per component from ``rng``."""
        a = self.mean(phi)
        a += self._sigma_a * rng.standard_normal(self.action_dim)
        return a

    def applied(self, a) -> np.ndarray:
        """g(a) per component: clip(round(a), low, high) / clip(a, low, high), or with bound
        "tanh" low + (high - low) (tanh(a) + 1) / 2 (then rounded if integer, clipped)."""
        a = np.array(a, dtype=float).reshape(self.action_dim)
        if self._tanh:
            a = self._low + (self._high - self._low) * (np.tanh(a) + 1.0) / 2.0
        if self._integer:
            np.rint(a, out=a)
        return np.clip(a, self._low, self._high, out=a)

    def log_prob(self, phi: np.ndarray, a) -> float:
        """log pi(a|s): the sum over components of Eq. 46."""
        sa = self.config.sigma_a
        z = (np.asarray(a, dtype=float).reshape(self.action_dim) - self.mean(phi)) / sa
        return float(-0.5 * z.dot(z) - self.action_dim * np.log(sa * np.sqrt(2.0 * np.pi)))

    def score(self, phi: np.ndarray, a) -> np.ndarray:
        """grad_Theta log pi(a|s) = phi (a - mu)^T / sigma_a^2, shape (n_features, d)
        (reused buffer)."""
        diff = np.asarray(a, dtype=float).reshape(self.action_dim) - self.mean(phi)
        diff *= self._inv_var
        np.multiply(phi[:, None], diff[None, :], out=self._score)
        return self._score

    def greedy(self, phi: np.ndarray) -> np.ndarray:
        """The mean action mu(s) (raw; ``applied`` maps it)."""
        return self.mean(phi)

    def step(self, phi: np.ndarray, a, mu, td: float) -> None:
        """Eq. 43 as one rank-one update: Theta += alpha TD phi (a - mu)^T / sigma_a^2, where
        ``mu`` is mu(s) at the current Theta (the controller caches it from act())."""
        coef = np.subtract(a, mu, dtype=float)
        coef *= self.config.alpha * td * self._inv_var
        if np.any(coef):
            self.theta_ += phi[:, None] * coef[None, :]

    def load_state_dict(self, d: dict) -> None:
        theta = np.asarray(d["theta"], dtype=float)
        if theta.shape != self.theta_.shape:
            raise ValueError(f"actor state theta has shape {theta.shape}, this actor has "
                             f"{self.theta_.shape} (n_features x action_dim)")
        self.theta_[...] = theta


class GibbsActor:
    """pi(b|s) = softmax_b(theta_b^T phi(s) / T) over ``len(actions)`` discrete actions.

    theta_ has shape (n_actions, n_features). Score (flattened like theta_):

        grad_{theta_b} log pi(a|s) = (1[a = b] - pi(b|s)) phi(s) / T.

    ``applied(a)`` returns ``actions[a]`` (e.g. the crawler's motor directions).
    """

    def __init__(self, config: GibbsActorConfig, n_features: int):
        self.config = config
        self.actions = np.asarray(config.actions, float)
        self.n_actions = len(self.actions)
        self.n_features = int(n_features)
        self.theta_ = np.full((self.n_actions, self.n_features), float(config.theta0))
        self._score = np.empty_like(self.theta_)
        self._pi = np.empty(self.n_actions)

    def set_config(self, config: GibbsActorConfig) -> None:
        """Swap the configuration (a runtime alpha or temperature change; both are read at
        every step); theta is kept."""
        self.config = config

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
