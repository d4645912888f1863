"""Hyper-parameters of the deep RL agents: frozen dataclasses, validated on construction."""
from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, Mapping

import numpy as np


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
