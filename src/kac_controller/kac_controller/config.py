"""Frozen configuration dataclasses of the learning core, with bounds declared in one place.

Every field carries ``dataclasses.field(metadata=...)`` with the keys

    description : str            what the field means, with its unit
    min, max    : float | None   bounds (None = unbounded)
    min_exclusive, max_exclusive : bool (default False) whether the bound itself is invalid
    choices     : tuple          allowed values for string fields

:func:`validate` checks any such dataclass (recursing into nested config dataclasses) and
raises ``ValueError("<Class>.<field> = <value> is out of range <range>: <description>")``.
:func:`describe` returns the table so a ROS node can derive ParameterDescriptors/ranges from
the same declaration.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple


def param(default: Any, description: str, min: Optional[float] = None,
          max: Optional[float] = None, *, min_exclusive: bool = False,
          max_exclusive: bool = False, choices: Optional[tuple] = None):
    """A dataclass field with validation metadata (the one place bounds are declared)."""
    md: Dict[str, Any] = {"description": description, "min": min, "max": max,
                          "min_exclusive": min_exclusive, "max_exclusive": max_exclusive}
    if choices is not None:
        md["choices"] = tuple(choices)
    if isinstance(default, (list, dict)):
        raise TypeError("mutable defaults are not allowed in frozen configs")
    return field(default=default, metadata=md)


def range_text(md: Dict[str, Any]) -> str:
    """Human-readable valid range of a field, e.g. ``(0, 1]`` or ``one of ('a', 'b')``."""
    if "choices" in md:
        return f"one of {md['choices']}"
    lo, hi = md.get("min"), md.get("max")
    left = "(" if (lo is None or md.get("min_exclusive")) else "["
    right = ")" if (hi is None or md.get("max_exclusive")) else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{left}{lo_s}, {hi_s}{right}"


def _check_value(owner: str, name: str, value: Any, md: Dict[str, Any]) -> None:
    where = f"{owner}.{name} = {value!r}"
    if "choices" in md:
        if value not in md["choices"]:
            raise ValueError(f"{where} is invalid: must be {range_text(md)} ({md['description']})")
        return
    lo, hi = md.get("min"), md.get("max")
    if lo is None and hi is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where} is not a number: valid range {range_text(md)} "
                         f"({md['description']})")
    v = float(value)
    bad = math.isnan(v)
    if lo is not None:
        bad |= (v <= lo) if md.get("min_exclusive") else (v < lo)
    if hi is not None:
        bad |= (v >= hi) if md.get("max_exclusive") else (v > hi)
    if bad:
        raise ValueError(f"{where} is out of range: valid range {range_text(md)} "
                         f"({md['description']})")


def validate(cfg: Any) -> None:
    """Validate every field of a config dataclass (recursively) against its metadata."""
    owner = type(cfg).__name__
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            validate(value)
            continue
        if f.metadata:
            if f.type in ("int", int) and not (isinstance(value, int)
                                               and not isinstance(value, bool)):
                raise ValueError(f"{owner}.{f.name} = {value!r} is not an integer: valid "
                                 f"range {range_text(dict(f.metadata))} "
                                 f"({f.metadata['description']})")
            _check_value(owner, f.name, value, dict(f.metadata))


def describe(cls_or_cfg: Any) -> Dict[str, Dict[str, Any]]:
    """``{field: {description, min, max, ..., default}}`` for a config dataclass (flat)."""
    out: Dict[str, Dict[str, Any]] = {}
    for f in dataclasses.fields(cls_or_cfg):
        if f.metadata:
            d = dict(f.metadata)
            d["default"] = f.default
            out[f.name] = d
    return out


class _Validated:
    def __post_init__(self) -> None:  # noqa: D105
        validate(self)
        extra = getattr(self, "_extra_checks", None)
        if extra is not None:
            extra()


CRITIC_METHODS = ("main", "alternative", "lstd")


@dataclass(frozen=True)
class CriticConfig(_Validated):
    """Sliding-window kernel critic (paper Eqs. 12-38; notes for the LSTD option).

    Defaults are the paper's tunnel settings (N 60, gamma 0.5, sigma 0.3, beta 0.999).
    """

    method: str = param("main", "critic solution: 'main' (Eq. 27), 'alternative' (Eq. 29, "
                        "recursive K^-1), 'lstd' (windowed kernel LSTD fixed point)",
                        choices=CRITIC_METHODS)
    window: int = param(60, "window size N: number of transitions (N+1 states) [-]", 2, 100000)
    gamma: float = param(0.5, "discount rate gamma [-]", 0.0, 1.0, max_exclusive=True)
    beta: float = param(0.999, "forgetting factor beta, D = diag(beta^(N-1)..beta^0) [-]",
                        0.0, 1.0, min_exclusive=True)
    sigma: float = param(0.3, "Gaussian kernel width sigma in normalised state units, Eq. 13",
                         0.0, None, min_exclusive=True)
    epsilon: float = param(1e-3, "ridge epsilon of Eq. 27 (main) and of the LSTD solve [-]",
                           0.0, None, min_exclusive=True)
    inverse_reg: float = param(1e-3, "regulariser c of the recursive inverse (K + c I)^-1 "
                               "of the alternative (notes; c = 0 is the paper's form) [-]",
                               0.0, None, min_exclusive=True)
    fill: str = param("grow", "behaviour while fewer than N transitions are stored: 'grow' "
                      "fits the n < N available transitions; 'wait' does not fit (V = 0) "
                      "and the actor does not learn until the window is full",
                      choices=("grow", "wait"))
    td_error: str = param("in_window", "which critic the TD error of Eq. 44 uses: "
                          "'in_window' (paper: fitted on the window that already contains "
                          "the current transition) or 'pre_update' (fitted before admitting "
                          "it: an out-of-sample TD error)", choices=("in_window", "pre_update"))
    skip_repeats: bool = param(False, "corner-trap remedy (beyond the paper): do not admit a "
                               "transition that exactly repeats the last admitted one "
                               "(s_t = s_{t+1} = previous s and same reward)")
    repeat_tol: float = param(0.0, "max |state difference| (inf-norm) counted as a repeat; "
                              "rewards must match within the same tolerance [-]", 0.0, None)
    rebuild_every: int = param(5000, "recompute the incrementally maintained matrices from "
                               "the window states every this many slides (0 = never) [steps]",
                               0, None)


@dataclass(frozen=True)
class RBFConfig(_Validated):
    """Gaussian RBF feature map of the actor (and of the NAC critic): k_theta(s) = theta^T phi(s).

    Centres on a regular grid over [low, high]^state_dim with ``per_dim`` points per
    dimension; phi_j(s) = exp(-||s - c_j||^2 / (2 width^2)), plus a constant 1 if ``bias``.
    """

    state_dim: int = param(1, "dimension of the normalised state vector [-]", 1, 64)
    per_dim: int = param(5, "RBF centres per state dimension (grid) [-]", 1, 100)
    width: float = param(0.25, "RBF width in normalised state units [-]", 0.0, None,
                         min_exclusive=True)
    low: float = param(0.0, "lower edge of the centre grid (normalised units)")
    high: float = param(1.0, "upper edge of the centre grid (normalised units)")
    bias: bool = param(True, "append a constant feature 1")
    normalize: bool = param(False, "divide the RBF part by its sum (normalised RBF)")

    def _extra_checks(self) -> None:
        if not self.high > self.low:
            raise ValueError(f"RBFConfig.high = {self.high!r} must be > low = {self.low!r}")
        if self.per_dim ** self.state_dim > 100000:
            raise ValueError(f"RBFConfig.per_dim = {self.per_dim} gives "
                             f"{self.per_dim ** self.state_dim} centres for state_dim = "
                             f"{self.state_dim}: valid range per_dim^state_dim <= 100000")


@dataclass(frozen=True)
class GaussianActorConfig(_Validated):
    """Gaussian policy, Eqs. 45-46: a ~ N(offset + theta^T phi(s), sigma_a^2).

    The plant receives ``applied = clip(round(a), low, high)`` if ``integer`` else
    ``clip(a, low, high)``; the gradient uses the raw sample a. Defaults: tunnel fan count.
    """

    alpha: float = param(0.3, "actor learning rate alpha of Eq. 43 [-]", 0.0, None)
    sigma_a: float = param(2.5, "standard deviation sigma_a of the policy, plant units "
                           "(fans)", 0.0, None, min_exclusive=True)
    offset: float = param(0.0, "action offset: mean = offset + theta^T phi(s); 0 with "
                          "theta_0 = 0 is the paper's start (plant units)")
    low: float = param(0.0, "lower action bound (plant units, e.g. fans)")
    high: float = param(32.0, "upper action bound (plant units, e.g. fans)")
    integer: bool = param(True, "round the sample to the nearest integer before clipping")
    theta0: float = param(0.0, "initial value of every actor parameter [-]")

    def _extra_checks(self) -> None:
        if not self.high >= self.low:
            raise ValueError(f"GaussianActorConfig.high = {self.high!r} must be >= "
                             f"low = {self.low!r}")


CRAWLER_ACTIONS = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))


@dataclass(frozen=True)
class GibbsActorConfig(_Validated):
    """Gibbs (softmax) policy: pi(b|s) = exp(theta_b^T phi(s)/T) / sum_c exp(theta_c^T phi(s)/T).

    ``actions[i]`` is what the plant receives for index i (default: the crawler's four
    motor-direction pairs).
    """

    alpha: float = param(0.3, "actor learning rate alpha of Eq. 43 [-]", 0.0, None)
    temperature: float = param(1.0, "softmax temperature T [-]", 0.0, None,
                               min_exclusive=True)
    theta0: float = param(0.0, "initial value of every actor parameter [-]")
    actions: Tuple[Tuple[float, ...], ...] = param(
        CRAWLER_ACTIONS, "applied vector (plant units) per discrete action index")

    def _extra_checks(self) -> None:
        if len(self.actions) < 2:
            raise ValueError(f"GibbsActorConfig.actions has {len(self.actions)} entries: "
                             f"valid range >= 2 actions")
        lens = {len(a) for a in self.actions}
        if len(lens) != 1:
            raise ValueError("GibbsActorConfig.actions: all action vectors must have the "
                             f"same length, got lengths {sorted(lens)}")


@dataclass(frozen=True)
class KernelACConfig(_Validated):
    """The kernel actor-critic controller (paper section 2; controllers 2 and 3 of Table 1)."""

    critic: CriticConfig = field(default_factory=CriticConfig)
    actor: Any = field(default_factory=GaussianActorConfig)   # Gaussian- or GibbsActorConfig
    features: RBFConfig = field(default_factory=RBFConfig)
    seed: Optional[int] = None

    def _extra_checks(self) -> None:
        if not isinstance(self.actor, (GaussianActorConfig, GibbsActorConfig)):
            raise ValueError(f"KernelACConfig.actor = {self.actor!r}: must be a "
                             "GaussianActorConfig or GibbsActorConfig")


@dataclass(frozen=True)
class NACConfig(_Validated):
    """Controller 1 of Table 1: RLS-based natural actor-critic (LSTD-Q(lambda), Peters &
    Schaal 2008, recursive form; see docs/learning_core.md)."""

    alpha: float = param(0.01, "actor step size on the natural gradient w [-]", 0.0, None)
    gamma: float = param(0.5, "discount rate gamma [-]", 0.0, 1.0, max_exclusive=True)
    lam: float = param(0.0, "eligibility-trace decay lambda [-]", 0.0, 1.0)
    mu: float = param(0.99, "RLS forgetting factor mu [-]", 0.0, 1.0, min_exclusive=True)
    p0: float = param(100.0, "initial RLS inverse P_0 = p0 * I [-]", 0.0, None,
                      min_exclusive=True)
    update_every: int = param(1, "apply theta += alpha w every this many steps [steps]", 1,
                              None)
    warmup: int = param(10, "steps of RLS before the first actor update [steps]", 0, None)
    critic_features: RBFConfig = field(default_factory=RBFConfig)
    actor: Any = field(default_factory=GaussianActorConfig)
    features: RBFConfig = field(default_factory=RBFConfig)
    seed: Optional[int] = None

    def _extra_checks(self) -> None:
        if not isinstance(self.actor, (GaussianActorConfig, GibbsActorConfig)):
            raise ValueError(f"NACConfig.actor = {self.actor!r}: must be a "
                             "GaussianActorConfig or GibbsActorConfig")


def tunnel_paper_config(state_dim: int = 3, seed: Optional[int] = None,
                        method: str = "main", **critic_overrides) -> KernelACConfig:
    """``critic_overrides`` replace CriticConfig fields (e.g. window=25, td_error=...).

    The paper's tunnel settings (section 3): alpha 0.3, gamma 0.5, sigma 0.3, N 60,
    beta 0.999, theta_0 = 0, Gaussian policy over the fan count with sigma_a 2.5, fans in
    [0, 32], offset 0 (mean 0 fans at the start, as theta_0 = 0 implies)."""
    critic = dict(method=method, window=60, gamma=0.5, beta=0.999, sigma=0.3)
    critic.update(critic_overrides)
    return KernelACConfig(
        critic=CriticConfig(**critic),
        actor=GaussianActorConfig(alpha=0.3, sigma_a=2.5, offset=0.0, low=0.0, high=32.0,
                                  integer=True, theta0=0.0),
        features=RBFConfig(state_dim=state_dim, per_dim=5, width=0.25),
        seed=seed)


def crawler_config(seed: Optional[int] = None, method: str = "main", window: int = 40,
                   **critic_overrides) -> KernelACConfig:
    """Crawler settings that learned in the exploratory model of the notes (beyond the
    paper): Gibbs policy over the 4 motor-direction pairs, 7 x 7 RBF bumps (width 1/6) + bias
    on the 2 normalised joint angles, alpha 0.005, gamma 0.95, N 40, corner-trap remedy on."""
    critic = dict(method=method, window=window, gamma=0.95, beta=0.999, sigma=0.3,
                  skip_repeats=True)
    critic.update(critic_overrides)
    return KernelACConfig(
        critic=CriticConfig(**critic),
        actor=GibbsActorConfig(alpha=0.005, actions=CRAWLER_ACTIONS),
        features=RBFConfig(state_dim=2, per_dim=7, width=1.0 / 6.0),
        seed=seed)
