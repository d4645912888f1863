"""General-purpose deep RL baseline in pure numpy: Double DQN for discrete actions.

The agent implements the project's :class:`~kac_controller.interface.Controller` protocol and
is meant to be given the same online budget (e.g. 5,000 steps) as the kernel actor-critic.

Pieces (each usable and tested on its own):

* :class:`MLP`           fully connected network, tanh or ReLU hidden layers, linear output,
                         He / Glorot init, manual backprop. All weights live in one flat
                         vector (the layer matrices are views), so the optimiser, gradient
                         clipping and target updates are single vector operations.
* :class:`Adam`          Adam (Kingma & Ba 2015) on a flat parameter vector.
* :func:`huber`          Huber loss and its derivative.
* :class:`ReplayBuffer`  preallocated ring buffer of transitions, uniform sampling.
* :class:`DQNConfig`     frozen, validated hyper-parameters; every numeric field carries
                         ``metadata={"description", "min", "max"}`` (see
                         :func:`parameter_specs`, :func:`validate_config`).
* :class:`DQNAgent`      Double DQN (van Hasselt et al. 2016) with a target network (soft
                         Polyak or periodic hard update), Huber loss, global-norm gradient
                         clipping, epsilon-greedy with a linear decay over the online steps,
                         learning after a warm-up, optional n-step returns;
                         ``state_dict`` / ``load_state_dict`` so a restarted agent continues
                         bit-for-bit (plain arrays only: the project's .npz persistence works).
* :class:`SACDiscreteAgent` discrete soft actor-critic (Christodoulou 2019): softmax actor,
                         twin critics (a 2-member MLP ensemble) with Polyak target, automatic
                         temperature; same plumbing and persistence (:class:`SACDiscreteConfig`).

Both are built as ``Agent(state_dim, actions, config)`` where ``actions[i]`` is the ``applied``
vector of action index ``i``: ``tunnel_actions()`` (fan counts 0..32) or ``CRAWLER_ACTIONS``.

No rclpy, no torch: numpy only.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, Mapping, Sequence

import numpy as np

from .interface import Action, Observation, StepInfo

__all__ = [
    "MLP",
    "Adam",
    "huber",
    "ReplayBuffer",
    "DQNConfig",
    "DQNAgent",
    "SACDiscreteConfig",
    "SACDiscreteAgent",
    "validate_config",
    "parameter_specs",
    "tunnel_actions",
    "CRAWLER_ACTIONS",
]

#: The crawler's four motor-direction pairs (joint 1, joint 2).
CRAWLER_ACTIONS: tuple[tuple[float, float], ...] = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))


def tunnel_actions(n_max: int = 32, step: int = 1) -> tuple[tuple[float], ...]:
    """Fan-count action set ``0, step, 2*step, ..., n_max`` (``n_max`` always included).

    ``tunnel_actions()`` gives the 33 counts 0..32; ``tunnel_actions(step=4)`` gives
    0, 4, ..., 32 (9 actions).
    """
    if int(n_max) != n_max or n_max < 1:
        raise ValueError(f"n_max={n_max!r} is invalid; valid range: integer >= 1")
    if int(step) != step or not 1 <= step <= n_max:
        raise ValueError(f"step={step!r} is invalid; valid range: integer in [1, {n_max}]")
    counts = list(range(0, int(n_max) + 1, int(step)))
    if counts[-1] != n_max:
        counts.append(int(n_max))
    return tuple((float(c),) for c in counts)


# ----------------------------------------------------------------------------------------
# Network
# ----------------------------------------------------------------------------------------
class MLP:
    """Fully connected network ``x -> act(x W1 + b1) -> ... -> x Wn + bn`` (linear output).

    Parameters are stored in one flat float64 vector ``params`` (layer ``i`` has
    ``W[i]`` of shape ``(sizes[i], sizes[i+1])`` and ``b[i]`` of shape ``(sizes[i+1],)``, both
    views into ``params``); :meth:`backward` writes into the matching flat ``grad`` vector.

    ``ensemble=K > 1`` holds K independent networks of the same shape evaluated together
    (e.g. SAC's twin critics): ``W[i]`` is ``(K, sizes[i], sizes[i+1])``, ``b[i]`` is
    ``(K, 1, sizes[i+1])``, and ``forward(x)`` of a ``(B, sizes[0])`` batch returns
    ``(K, B, sizes[-1])``. Member ``k`` alone is ``W[i][k], b[i][k, 0]``.

    Init (per member): biases zero; weights He-normal (std ``sqrt(2/fan_in)``) for ReLU,
    Glorot-uniform (limit ``sqrt(6/(fan_in+fan_out))``) for tanh. The output layer uses
    Glorot-uniform scaled by ``out_scale`` so initial outputs are small.
    """

    ACTIVATIONS = ("relu", "tanh")

    def __init__(self, sizes: Sequence[int], activation: str = "relu",
                 rng: np.random.Generator | None = None, out_scale: float = 1.0,
                 ensemble: int = 1):
        sizes = tuple(int(s) for s in sizes)
        if len(sizes) < 2 or any(s < 1 for s in sizes):
            raise ValueError(f"sizes={sizes!r} is invalid; need >= 2 layer sizes, each >= 1")
        if activation not in self.ACTIVATIONS:
            raise ValueError(f"activation={activation!r} is invalid; valid: {self.ACTIVATIONS}")
        if int(ensemble) != ensemble or ensemble < 1:
            raise ValueError(f"ensemble={ensemble!r} is invalid; valid range: integer >= 1")
        self.sizes = sizes
        self.activation = activation
        self.ensemble = K = int(ensemble)
        n = K * sum(sizes[i] * sizes[i + 1] + sizes[i + 1] for i in range(len(sizes) - 1))
        self.n_params = n
        self.params = np.zeros(n)
        self.grad = np.zeros(n)
        self.W, self.b = self._views(self.params)
        self.gW, self.gb = self._views(self.grad)
        if rng is not None:
            self.init(rng, out_scale)

    def _views(self, flat: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        Ws, bs, k, K = [], [], 0, self.ensemble
        for i in range(len(self.sizes) - 1):
            fi, fo = self.sizes[i], self.sizes[i + 1]
            if K == 1:
                Ws.append(flat[k:k + fi * fo].reshape(fi, fo))
                k += fi * fo
                bs.append(flat[k:k + fo])
                k += fo
            else:
                Ws.append(flat[k:k + K * fi * fo].reshape(K, fi, fo))
                k += K * fi * fo
                bs.append(flat[k:k + K * fo].reshape(K, 1, fo))
                k += K * fo
        return Ws, bs

    def init(self, rng: np.random.Generator, out_scale: float = 1.0) -> None:
        """(Re)initialise the weights in place from ``rng``; biases are set to zero."""
        last = len(self.W) - 1
        for i, (W, b) in enumerate(zip(self.W, self.b)):
            fi, fo = W.shape[-2:]
            if i == last or self.activation == "tanh":
                lim = math.sqrt(6.0 / (fi + fo)) * (out_scale if i == last else 1.0)
                W[...] = rng.uniform(-lim, lim, size=W.shape)
            else:
                W[...] = rng.standard_normal(W.shape) * math.sqrt(2.0 / fi)
            b[...] = 0.0

    def clone(self) -> "MLP":
        """A copy with its own parameter storage (used for target networks)."""
        other = MLP(self.sizes, self.activation, ensemble=self.ensemble)
        other.params[...] = self.params
        return other

    def forward(self, x: np.ndarray, keep: bool = False):
        """Output for a batch ``x`` of shape ``(B, sizes[0])``: ``(B, sizes[-1])``, or
        ``(K, B, sizes[-1])`` for an ensemble.

        With ``keep=True`` returns ``(out, cache)`` for :meth:`backward`, else just ``out``.
        """
        h = x
        cache = [x]
        last = len(self.W) - 1
        relu = self.activation == "relu"
        for i in range(last + 1):
            z = np.matmul(h, self.W[i])
            z += self.b[i]
            if i < last:
                if relu:
                    np.maximum(z, 0.0, out=z)
                else:
                    np.tanh(z, out=z)
                if keep:
                    cache.append(z)
            h = z
        return (h, cache) if keep else h

    def backward(self, cache: list[np.ndarray], dout: np.ndarray) -> np.ndarray:
        """Write d(loss)/d(params) into ``self.grad`` given ``dout`` = d(loss)/d(out).

        ``cache`` is from ``forward(x, keep=True)``; returns ``self.grad`` (the flat vector).
        """
        relu = self.activation == "relu"
        ens = self.ensemble > 1
        d = dout
        for i in range(len(self.W) - 1, -1, -1):
            h_in = cache[i]
            hT = h_in.T if h_in.ndim == 2 else h_in.transpose(0, 2, 1)
            np.matmul(hT, d, out=self.gW[i])
            if ens:
                np.sum(d, axis=1, keepdims=True, out=self.gb[i])
            else:
                np.sum(d, axis=0, out=self.gb[i])
            if i > 0:
                d = np.matmul(d, self.W[i].transpose(0, 2, 1) if ens else self.W[i].T)
                if relu:
                    d *= h_in > 0.0
                else:
                    d *= 1.0 - h_in * h_in
        return self.grad


class Adam:
    """Adam on a flat parameter vector, bias-corrected as in Kingma & Ba (2015), Alg. 1::

        m <- b1 m + (1-b1) g;  v <- b2 v + (1-b2) g^2;  t <- t+1
        p <- p - lr * (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)
    """

    def __init__(self, n: int, lr: float = 1e-3, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-8):
        self.lr, self.beta1, self.beta2, self.eps = float(lr), float(beta1), float(beta2), float(eps)
        self.m = np.zeros(n)
        self.v = np.zeros(n)
        self.t = 0
        self._tmp = np.zeros(n)
        self._tmp2 = np.zeros(n)

    def step(self, params: np.ndarray, grad: np.ndarray) -> None:
        """Update ``params`` in place from ``grad``."""
        b1, b2 = self.beta1, self.beta2
        self.t += 1
        self.m *= b1
        self.m += (1.0 - b1) * grad
        self.v *= b2
        np.multiply(grad, grad, out=self._tmp)
        self._tmp *= 1.0 - b2
        self.v += self._tmp
        c1 = 1.0 - b1 ** self.t
        c2 = 1.0 - b2 ** self.t
        # denominator: sqrt(v / c2) + eps
        np.multiply(self.v, 1.0 / c2, out=self._tmp)
        np.sqrt(self._tmp, out=self._tmp)
        self._tmp += self.eps
        np.divide(self.m, self._tmp, out=self._tmp2)
        self._tmp2 *= self.lr / c1
        params -= self._tmp2

    def state_dict(self) -> dict:
        return {"m": self.m.copy(), "v": self.v.copy(), "t": int(self.t)}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        _assign(self.m, d["m"], "adam.m")
        _assign(self.v, d["v"], "adam.v")
        self.t = int(d["t"])


def huber(x: np.ndarray, delta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Elementwise Huber loss of residual ``x`` and its derivative d(loss)/dx.

    loss = x^2 / 2 for |x| <= delta, delta (|x| - delta/2) otherwise; dloss/dx = clip(x, -delta, delta).
    """
    x = np.asarray(x, dtype=float)
    ax = np.abs(x)
    quad = ax <= delta
    loss = np.where(quad, 0.5 * x * x, delta * (ax - 0.5 * delta))
    return loss, np.clip(x, -delta, delta)


# ----------------------------------------------------------------------------------------
# Replay
# ----------------------------------------------------------------------------------------
class ReplayBuffer:
    """Ring buffer of ``(s, a, R, s', disc)``; once full the oldest transition is overwritten.

    ``R`` is the (possibly n-step) return and ``disc`` the discount applied to the bootstrap
    value of ``s'`` (``gamma**n``, or 0 if the transition ended in a terminal state), so the
    learning target is ``R + disc * Q_target(s', .)``.
    """

    def __init__(self, capacity: int, state_dim: int):
        if capacity < 1:
            raise ValueError(f"capacity={capacity!r} is invalid; valid range: >= 1")
        self.capacity = int(capacity)
        self.state_dim = int(state_dim)
        self.s = np.zeros((capacity, state_dim))
        self.s2 = np.zeros((capacity, state_dim))
        self.a = np.zeros(capacity, dtype=np.int64)
        self.r = np.zeros(capacity)
        self.disc = np.zeros(capacity)
        self.pos = 0        # next slot to write
        self.size = 0       # number of valid transitions

    def __len__(self) -> int:
        return self.size

    def add(self, s, a: int, r: float, s2, disc: float) -> None:
        i = self.pos
        self.s[i] = s
        self.a[i] = a
        self.r[i] = r
        self.s2[i] = s2
        self.disc[i] = float(disc)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def ordered_indices(self) -> np.ndarray:
        """Slot indices of the stored transitions, oldest first."""
        if self.size < self.capacity:
            return np.arange(self.size)
        return (np.arange(self.capacity) + self.pos) % self.capacity

    def sample(self, rng: np.random.Generator, batch: int):
        """Uniform sample with replacement: ``(s, a, r, s2, disc)`` arrays of length ``batch``."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch)
        return self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.disc[idx]

    def state_dict(self) -> dict:
        return {"s": self.s.copy(), "s2": self.s2.copy(), "a": self.a.copy(), "r": self.r.copy(),
                "disc": self.disc.copy(), "pos": int(self.pos), "size": int(self.size)}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        for k in ("s", "s2", "a", "r", "disc"):
            _assign(getattr(self, k), d[k], f"replay.{k}")
        self.pos, self.size = int(d["pos"]), int(d["size"])


def _assign(dst: np.ndarray, src, what: str) -> None:
    src = np.asarray(src)
    if src.shape != dst.shape:
        raise ValueError(f"{what}: shape {src.shape} does not match {dst.shape}")
    dst[...] = src


# ----------------------------------------------------------------------------------------
# Config
# ----------------------------------------------------------------------------------------
def _num(default, description: str, lo, hi, *, integer: bool = False):
    return field(default=default, metadata={"description": description, "min": lo, "max": hi,
                                            "integer": integer})


@dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters of :class:`DQNAgent` (validated on construction).

    Defaults are chosen for a 5,000-step online budget (see docs/deep_rl.md).
    Every numeric field has ``metadata`` with ``description``, inclusive ``min`` / ``max`` and
    ``integer``; :func:`parameter_specs` lists them for e.g. ROS parameter descriptors.
    """

    hidden: tuple[int, ...] = field(default=(64, 64), metadata={
        "description": "hidden layer widths of the Q-network", "min": 1, "max": 1024,
        "integer": True, "sequence": True, "min_len": 1, "max_len": 8})
    activation: str = field(default="relu", metadata={
        "description": "hidden-layer activation", "choices": ("relu", "tanh")})
    gamma: float = _num(0.95, "discount factor", 0.0, 0.9999)
    lr: float = _num(1e-3, "Adam learning rate", 1e-7, 1.0)
    adam_beta1: float = _num(0.9, "Adam first-moment decay", 0.0, 0.9999)
    adam_beta2: float = _num(0.999, "Adam second-moment decay", 0.0, 0.999999)
    adam_eps: float = _num(1e-8, "Adam denominator epsilon", 1e-12, 1.0)
    batch_size: int = _num(32, "minibatch size per update", 1, 4096, integer=True)
    replay_capacity: int = _num(5000, "replay ring-buffer capacity [transitions]", 1, 10_000_000,
                                integer=True)
    learning_starts: int = _num(250, "warm-up: online steps stored before the first update "
                                "(also >= batch_size transitions are needed)", 0, 10_000_000,
                                integer=True)
    updates_per_step: int = _num(1, "gradient updates per online step once learning", 0, 64,
                                 integer=True)
    target_tau: float = _num(0.01, "target update weight: target <- (1-tau) target + tau online; "
                             "1 = hard copy", 1e-6, 1.0)
    target_period: int = _num(1, "apply the target update every this many gradient updates "
                              "(soft: tau 0.01, period 1; periodic hard: tau 1, period e.g. 250)",
                              1, 1_000_000, integer=True)
    n_step: int = _num(1, "n-step return length of the stored transitions (1 = standard "
                       "one-step DQN; 3-5 helps with the tunnel's lagged CO response)", 1, 50,
                       integer=True)
    double: bool = field(default=True, metadata={
        "description": "Double DQN target (online argmax, target evaluation); False = plain DQN"})
    huber_delta: float = _num(1.0, "Huber loss threshold (on the scaled reward's TD error)",
                              1e-6, 1e6)
    grad_clip_norm: float = _num(10.0, "global L2 gradient-norm clip; 0 disables", 0.0, 1e9)
    eps_start: float = _num(1.0, "epsilon-greedy: initial exploration rate", 0.0, 1.0)
    eps_end: float = _num(0.05, "epsilon-greedy: final exploration rate (<= eps_start)", 0.0, 1.0)
    eps_decay_steps: int = _num(2500, "online steps over which epsilon decays linearly "
                                "from eps_start to eps_end", 0, 10_000_000, integer=True)
    eps_eval: float = _num(0.0, "exploration rate when not training (evaluation mode)", 0.0, 1.0)
    reward_scale: float = _num(1.0, "rewards are multiplied by this before learning", 1e-9, 1e9)
    out_init_scale: float = _num(0.1, "scale of the output-layer init (small initial Q)",
                                 1e-6, 10.0)
    seed: int = _num(0, "seed of the agent's random generator", 0, 2**63 - 1, integer=True)

    def __post_init__(self):
        # normalise list -> tuple so the dataclass stays hashable / comparable
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        validate_config(self)


@dataclass(frozen=True)
class SACDiscreteConfig:
    """Hyper-parameters of :class:`SACDiscreteAgent` (validated on construction).

    Same conventions as :class:`DQNConfig` (inclusive ``min`` / ``max`` in the metadata).
    """

    hidden: tuple[int, ...] = field(default=(64, 64), metadata={
        "description": "hidden layer widths of the actor and of each critic", "min": 1,
        "max": 1024, "integer": True, "sequence": True, "min_len": 1, "max_len": 8})
    activation: str = field(default="relu", metadata={
        "description": "hidden-layer activation", "choices": ("relu", "tanh")})
    gamma: float = _num(0.95, "discount factor", 0.0, 0.9999)
    actor_lr: float = _num(3e-4, "Adam learning rate of the policy network", 1e-7, 1.0)
    critic_lr: float = _num(1e-3, "Adam learning rate of the two critics", 1e-7, 1.0)
    alpha_lr: float = _num(3e-4, "Adam learning rate of log(alpha) (temperature)", 1e-7, 1.0)
    adam_beta1: float = _num(0.9, "Adam first-moment decay", 0.0, 0.9999)
    adam_beta2: float = _num(0.999, "Adam second-moment decay", 0.0, 0.999999)
    adam_eps: float = _num(1e-8, "Adam denominator epsilon", 1e-12, 1.0)
    batch_size: int = _num(32, "minibatch size per update", 1, 4096, integer=True)
    replay_capacity: int = _num(5000, "replay ring-buffer capacity [transitions]", 1, 10_000_000,
                                integer=True)
    learning_starts: int = _num(250, "warm-up: online steps observed before the first update "
                                "(also >= batch_size transitions are needed)", 0, 10_000_000,
                                integer=True)
    updates_per_step: int = _num(1, "gradient updates per online step once learning", 0, 64,
                                 integer=True)
    target_tau: float = _num(0.01, "critic target update weight (1 = hard copy)", 1e-6, 1.0)
    target_period: int = _num(1, "apply the target update every this many gradient updates",
                              1, 1_000_000, integer=True)
    n_step: int = _num(1, "n-step return length of the stored transitions", 1, 50, integer=True)
    huber_delta: float = _num(10.0, "Huber threshold of the critic loss (large = MSE)",
                              1e-6, 1e6)
    grad_clip_norm: float = _num(10.0, "global L2 gradient-norm clip per network; 0 disables",
                                 0.0, 1e9)
    init_alpha: float = _num(0.1, "initial entropy temperature alpha", 1e-6, 100.0)
    autotune_alpha: bool = field(default=True, metadata={
        "description": "learn alpha so the policy entropy tracks the target entropy"})
    target_entropy_ratio: float = _num(0.5, "target entropy as a fraction of the maximum "
                                       "log(n_actions)", 0.0, 1.0)
    eval_greedy: bool = field(default=True, metadata={
        "description": "in eval mode take argmax pi (True) or keep sampling from pi (False)"})
    reward_scale: float = _num(1.0, "rewards are multiplied by this before learning", 1e-9, 1e9)
    out_init_scale: float = _num(0.1, "scale of the output-layer inits (near-uniform initial "
                                 "policy, small initial Q)", 1e-6, 10.0)
    seed: int = _num(0, "seed of the agent's random generator", 0, 2**63 - 1, integer=True)

    def __post_init__(self):
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        validate_config(self)


def _range_error(name: str, value, spec: str) -> ValueError:
    return ValueError(f"{name}={value!r} is invalid; valid range: {spec}")


def _check_number(name: str, value, meta: Mapping[str, Any]) -> None:
    lo, hi, integer = meta["min"], meta["max"], meta.get("integer", False)
    kind = "integer" if integer else "number"
    spec = f"{kind} in [{lo}, {hi}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _range_error(name, value, spec)
    if integer and not isinstance(value, (int, np.integer)):
        raise _range_error(name, value, spec)
    if not math.isfinite(float(value)) or not lo <= value <= hi:
        raise _range_error(name, value, spec)


def validate_config(cfg) -> None:
    """Check every field of a config dataclass against its metadata; raise ValueError naming
    the field, the value and the valid range. Also checks cross-field constraints of DQNConfig."""
    for f in fields(cfg):
        meta, value = f.metadata, getattr(cfg, f.name)
        if "choices" in meta:
            if value not in meta["choices"]:
                raise _range_error(f.name, value, f"one of {meta['choices']}")
        elif meta.get("sequence"):
            spec = (f"{meta['min_len']}..{meta['max_len']} integers, each in "
                    f"[{meta['min']}, {meta['max']}]")
            if not isinstance(value, (tuple, list)) or not meta["min_len"] <= len(value) <= meta["max_len"]:
                raise _range_error(f.name, value, spec)
            for v in value:
                try:
                    _check_number(f.name, v, meta)
                except ValueError:
                    raise _range_error(f.name, value, spec) from None
        elif "min" in meta:
            _check_number(f.name, value, meta)
        elif f.type in ("bool", bool):
            if not isinstance(value, (bool, np.bool_)):
                raise _range_error(f.name, value, "True or False")
    if hasattr(cfg, "eps_end") and hasattr(cfg, "eps_start") and cfg.eps_end > cfg.eps_start:
        raise _range_error("eps_end", cfg.eps_end, f"number in [0.0, eps_start={cfg.eps_start}]")
    if (hasattr(cfg, "batch_size") and hasattr(cfg, "replay_capacity")
            and cfg.batch_size > cfg.replay_capacity):
        raise _range_error("batch_size", cfg.batch_size,
                           f"integer in [1, replay_capacity={cfg.replay_capacity}]")


def parameter_specs(cls=None) -> dict[str, dict[str, Any]]:
    """``{field: {"default", "description", "min"?, "max"?, "integer"?, "choices"?}}``."""
    out = {}
    for f in fields(DQNConfig if cls is None else cls):
        d = dict(f.metadata)
        d["default"] = f.default if f.default is not MISSING else None
        out[f.name] = d
    return out


# ----------------------------------------------------------------------------------------
# Agents
# ----------------------------------------------------------------------------------------
def _polyak(target: MLP, online: MLP, tau: float) -> None:
    """``target <- (1 - tau) target + tau online`` (an exact copy for ``tau >= 1``)."""
    if tau >= 1.0:
        target.params[...] = online.params
    else:
        target.params *= 1.0 - tau
        target.params += tau * online.params


def _clip_(g: np.ndarray, max_norm: float) -> float:
    """Scale ``g`` in place to global L2 norm <= ``max_norm`` (0 = off); returns the norm before."""
    # einsum, not g @ g: BLAS ddot goes multi-threaded above ~10k elements, and on a loaded
    # machine its thread hand-off cost milliseconds per call (measured: 3.4 ms for 13k)
    gn = math.sqrt(float(np.einsum("i,i->", g, g)))
    if max_norm > 0.0 and gn > max_norm:
        g *= max_norm / gn
    return gn


def _set_adam(opt: Adam, lr: float, c) -> None:
    """Use the agent's current config (it may be replaced at run time, e.g. a new lr)."""
    opt.lr, opt.beta1, opt.beta2, opt.eps = lr, c.adam_beta1, c.adam_beta2, c.adam_eps


def _plain(v):
    """0-d numpy values (e.g. from an .npz) -> Python scalars."""
    return v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else \
        (v.item() if isinstance(v, np.generic) else v)


def _log_softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=-1, keepdims=True)
    return z - np.log(np.exp(z).sum(axis=-1, keepdims=True))


class _ReplayAgent:
    """Shared plumbing of the replay-based agents: action set, pending (s, a) between act and
    observe, n-step queue, replay, warm-up / update loop, train/eval mode, persistence.

    Subclasses define ``config_cls``, ``_build_nets(rng)``, ``_choose(s) -> int``,
    ``_td_error(s, a, r, s2, terminal)``, ``_update()``, ``_value(s2)``, ``_nets_state()`` /
    ``_load_nets_state(d)`` and may override ``_invalidate()`` (drop caches).
    """

    name = "replay_agent"
    config_cls: type = object

    def __init__(self, state_dim: int, actions: Sequence[Sequence[float]] | Sequence[float],
                 config=None):
        if isinstance(state_dim, bool) or int(state_dim) != state_dim or state_dim < 1:
            raise ValueError(f"state_dim={state_dim!r} is invalid; valid range: integer >= 1")
        try:
            acts = np.array(actions, dtype=float)
        except (TypeError, ValueError):
            acts = np.zeros((0, 0))
        if acts.ndim == 1:
            acts = acts[:, None]
        if acts.ndim != 2 or acts.shape[0] < 1 or acts.shape[1] < 1 or not np.all(np.isfinite(acts)):
            raise ValueError(f"actions={actions!r} is invalid; need a non-empty list of "
                             "equal-length finite action vectors")
        self.config = config if config is not None else self.config_cls()
        if not isinstance(self.config, self.config_cls):
            raise ValueError(f"config={config!r} is invalid; expected a {self.config_cls.__name__}")
        self.state_dim = int(state_dim)
        self.actions = acts
        self.actions.setflags(write=False)
        self.n_actions = acts.shape[0]
        self.training = True
        self._seed = int(self.config.seed)
        self._build(np.random.default_rng(self._seed))

    # -- construction / reset ----------------------------------------------------------
    def _build(self, rng: np.random.Generator) -> None:
        c = self.config
        self.rng = rng
        self._build_nets(rng)
        self.replay = ReplayBuffer(c.replay_capacity, self.state_dim)
        self.steps = 0               # transitions observed (online steps)
        self.updates = 0             # gradient updates done
        self.last_grad_norm = float("nan")
        self._pending_s: np.ndarray | None = None   # state of the last act (awaiting observe)
        self._pending_a = -1
        self._nq: list[tuple[np.ndarray, int, float]] = []   # n-step queue (s, a, r)
        self._rows = np.arange(c.batch_size)
        self._invalidate()

    def _invalidate(self) -> None:
        pass

    def reset(self, seed: int | None = None) -> None:
        """Forget everything learned (weights, optimiser, replay, counters).

        With ``seed`` the generator is reseeded (the agent then behaves exactly like a new one
        built with that seed); without, a fresh init is drawn from the current generator.
        """
        if seed is not None:
            self._seed = int(seed)
            rng = np.random.default_rng(self._seed)
        else:
            rng = self.rng
        self._build(rng)

    def _state(self, observation: Observation | np.ndarray) -> np.ndarray:
        s = observation.state if isinstance(observation, Observation) else observation
        s = np.asarray(s, dtype=float).reshape(-1)
        if s.shape[0] != self.state_dim:
            raise ValueError(f"observation state has {s.shape[0]} dims; the agent expects "
                             f"state_dim={self.state_dim}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"observation state {s!r} is invalid; must be finite")
        return s

    # -- Controller protocol -----------------------------------------------------------
    def act(self, observation: Observation) -> Action:
        s = self._state(observation)
        a = self._choose(s)
        self._pending_s, self._pending_a = s.copy(), a
        return Action(applied=self.actions[a].copy(), sample=np.array([a]))

    def observe(self, reward: float, next_observation: Observation,
                terminal: bool = False) -> StepInfo:
        if self._pending_s is None:
            raise RuntimeError("observe() called before act()")
        t0 = time.perf_counter()
        c = self.config
        s, a = self._pending_s, self._pending_a
        s2 = self._state(next_observation)
        r = float(reward) * c.reward_scale
        if not math.isfinite(r):
            raise ValueError(f"reward={reward!r} is invalid; must be finite")
        td = self._td_error(s, a, r, s2, terminal)   # before learning from it
        self._store(s, a, r, s2, terminal)
        self.steps += 1
        self._pending_s, self._pending_a = None, -1
        if (self.training and self.steps >= c.learning_starts
                and len(self.replay) >= c.batch_size):
            for _ in range(c.updates_per_step):
                self._update()
                self.updates += 1
            self._invalidate()
        return StepInfo(td_error=td, value=self._value(s2),
                        critic_solve_time_s=time.perf_counter() - t0,
                        window_fill=len(self.replay), window_size=self.replay.capacity,
                        learning=self.training)

    def _store(self, s: np.ndarray, a: int, r: float, s2: np.ndarray, terminal: bool) -> None:
        """Push into replay via the n-step queue: once n steps are queued, store
        ``(s_t, a_t, sum_k gamma^k r_{t+k}, s_{t+n}, gamma^n)``; a terminal flushes the queue
        with disc 0."""
        c = self.config
        q = self._nq
        q.append((s, a, r))
        if terminal:
            while q:
                R = sum(c.gamma ** k * rk for k, (_, _, rk) in enumerate(q))
                self.replay.add(q[0][0], q[0][1], R, s2, 0.0)
                q.pop(0)
        elif len(q) == c.n_step:
            if c.n_step == 1:
                R = r
            else:
                R = sum(c.gamma ** k * rk for k, (_, _, rk) in enumerate(q))
            self.replay.add(q[0][0], q[0][1], R, s2, c.gamma ** c.n_step)
            q.pop(0)

    # -- evaluation mode -----------------------------------------------------------------
    def train(self, mode: bool = True):
        """Training mode (exploration, updates) or, with ``mode=False``, evaluation mode
        (evaluation policy, no updates; transitions are still stored)."""
        self.training = bool(mode)
        return self

    def eval(self):
        return self.train(False)

    # -- persistence ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue identically: config, actions, weights, targets,
        Adam moments, replay buffer, RNG state, counters, pending transition, n-step queue."""
        d = {
            "kind": self.name,
            "config": asdict(self.config),
            "state_dim": self.state_dim,
            "actions": self.actions.copy(),
            "replay": self.replay.state_dict(),
            "rng": copy.deepcopy(self.rng.bit_generator.state),
            "seed": self._seed,
            "steps": self.steps,
            "updates": self.updates,
            "training": self.training,
            "pending_s": None if self._pending_s is None else self._pending_s.copy(),
            "pending_a": self._pending_a,
            # the n-step queue as plain arrays (no object arrays: savez without pickle works)
            "nstep_s": np.array([q[0] for q in self._nq]).reshape(len(self._nq), self.state_dim),
            "nstep_a": np.array([q[1] for q in self._nq], dtype=np.int64),
            "nstep_r": np.array([q[2] for q in self._nq], dtype=float),
        }
        d.update(self._nets_state())
        return d

    #: config fields that fix array shapes or the network; a state dict must agree on them
    STRUCTURAL = ("hidden", "activation", "batch_size", "replay_capacity")

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict`.

        The kind, state_dim, actions and the :attr:`STRUCTURAL` config fields must match (else
        ValueError naming them); the other config fields (e.g. a learning rate changed at run
        time) are taken from the state dict, so the agent continues exactly as saved.
        """
        if d.get("kind", self.name) != self.name:
            raise ValueError(f"state dict is of a {d['kind']!r} agent, not {self.name!r}")
        saved = {k: (tuple(int(h) for h in v) if k == "hidden" else _plain(v))
                 for k, v in d["config"].items()}
        cfg = self.config_cls(**saved)
        for k in self.STRUCTURAL:
            if getattr(cfg, k) != getattr(self.config, k):
                raise ValueError(f"state dict has config {k}={getattr(cfg, k)!r}, the agent "
                                 f"{k}={getattr(self.config, k)!r}")
        if int(d["state_dim"]) != self.state_dim:
            raise ValueError(f"state dict has state_dim={int(d['state_dim'])}, the agent "
                             f"state_dim={self.state_dim}")
        if not np.array_equal(np.asarray(d["actions"]), self.actions):
            raise ValueError("state dict actions do not match the agent's actions")
        self.config = cfg
        self._load_nets_state(d)
        self.replay.load_state_dict(d["replay"])
        bg = getattr(np.random, d["rng"]["bit_generator"])()
        bg.state = copy.deepcopy(d["rng"])
        self.rng = np.random.Generator(bg)
        self._seed = int(d["seed"])
        self.steps, self.updates = int(d["steps"]), int(d["updates"])
        self.training = bool(d["training"])
        ps = d["pending_s"]
        self._pending_s = None if ps is None else np.asarray(ps, dtype=float).copy()
        self._pending_a = int(d["pending_a"])
        ns = np.asarray(d["nstep_s"], dtype=float).reshape(-1, self.state_dim)
        na, nr = np.asarray(d["nstep_a"]).reshape(-1), np.asarray(d["nstep_r"]).reshape(-1)
        self._nq = [(ns[i].copy(), int(na[i]), float(nr[i])) for i in range(len(na))]
        self._invalidate()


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
    ``act`` uses); ``learning`` = the agent is in training mode.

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
        if not self.training:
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

    def _update(self) -> None:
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
