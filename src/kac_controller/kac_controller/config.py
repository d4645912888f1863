"""Frozen configuration dataclasses of the learning core.

Every field is declared with ``kac_ros_common.schema.setting`` (default, description, unit,
range or choices, and ``runtime`` if a running agent may change it): the one declaration the
agent node's ROS parameters, the in-process runner, the tuning scripts and ``--set`` checks all
derive from. Each config validates itself on construction (``schema.Validated``) and raises
``ValueError("<Class>.<field> = <value> is out of range: valid range <range> (<description>)")``.

The class defaults are the settings every task shares; the few that differ per task (the
tunnel actor's offset of 15 fans, the crawler's window, gamma and actor features) are
the task's ``profiles.PROFILES`` entry (``defaults``), which ``factory.run_config`` applies, so a config built there (as
the node, ``run_episode`` and the scripts do) holds the paper's settings of its task, and a
class built directly (``KernelACConfig()``) does not.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Tuple

from kac_ros_common import topics as _interface
from kac_ros_common.schema import Validated, setting, validate  # noqa: F401  (validate: re-export)

CRITIC_METHODS = ("main", "alternative", "lstd")
CRITIC_SOLVERS = ("direct", "incremental")


@dataclass(frozen=True)
class CriticConfig(Validated):
    """Sliding-window kernel critic (paper Eqs. 12-38; docs/learning_core.md for the LSTD option).

    Defaults are the paper's tunnel settings (N 60, gamma 0.5, sigma 0.3, beta 0.999).
    """

    method: str = setting("main", "critic solution: 'main' (Eq. 27), 'alternative' (Eq. 29, "
                          "recursive K^-1), 'lstd' (windowed kernel LSTD fixed point)",
                          choices=CRITIC_METHODS)
    window: int = setting(60, "window size N: number of transitions (N+1 states)",
                          unit="transitions", min=2, max=100000)
    gamma: float = setting(0.5, "discount rate gamma", min=0.0, max=1.0, max_exclusive=True)
    beta: float = setting(0.999, "forgetting factor beta, D = diag(beta^(N-1)..beta^0)",
                          min=0.0, max=1.0, min_exclusive=True)
    sigma: float = setting(0.3, "Gaussian kernel width sigma in normalised state units, Eq. 13",
                           min=0.0, min_exclusive=True)
    epsilon: float = setting(1e-3, "ridge epsilon of Eq. 27 (main) and of the LSTD solve",
                             min=0.0, min_exclusive=True)
    inverse_reg: float = setting(1e-3, "regulariser c of the recursive inverse (K + c I)^-1 "
                                 "of the alternative (docs/learning_core.md; c = 0 is the "
                                 "paper's form)", min=0.0, min_exclusive=True)
    fill: str = setting("grow", "behaviour while fewer than N transitions are stored: 'grow' "
                        "fits the n < N available transitions; 'wait' does not fit (V = 0) "
                        "and the actor does not learn until the window is full",
                        choices=("grow", "wait"))
    td_error: str = setting("in_window", "which critic the TD error of Eq. 44 uses: "
                            "'in_window' (paper: fitted on the window that already contains "
                            "the current transition) or 'pre_update' (fitted before admitting "
                            "it: an out-of-sample TD error)",
                            choices=("in_window", "pre_update"))
    skip_repeats: bool = setting(False, "corner-trap remedy (beyond the paper): do not admit a "
                                 "transition that exactly repeats the last admitted one "
                                 "(s_t = s_{t+1} = previous s and same reward)")
    repeat_tol: float = setting(0.0, "max |state difference| (inf-norm) counted as a repeat; "
                                "rewards must match within the same tolerance", min=0.0)
    rebuild_every: int = setting(5000, "recompute the incrementally maintained matrices from "
                                 "the window states every this many slides (0 = never)",
                                 unit="steps", min=0)
    solver: str = setting("direct", "how the main critic solves Eq. 27 each step: 'direct' "
                          "(one Cholesky factorisation, O(N^3)) or 'incremental' (preconditioned "
                          "conjugate gradient on the updated last factor, O(N^2) per step, "
                          "refactorised every refactor_every steps; docs/learning_core.md); "
                          "only the main method uses it", choices=CRITIC_SOLVERS)
    solver_tol: float = setting(1e-11, "incremental solver: bound on the relative error "
                                "||A - A*|| / ||A*|| of Eq. 27's solution, checked every step",
                                min=0.0, max=1e-3, min_exclusive=True)
    refactor_every: int = setting(8, "incremental solver: refactorise (Cholesky) at least every "
                                  "this many solves", unit="steps", min=1, max=1000)
    solver_max_iter: int = setting(12, "incremental solver: conjugate-gradient iterations after "
                                   "which a step refactorises instead", min=1, max=1000)


@dataclass(frozen=True)
class RBFConfig(Validated):
    """Gaussian RBF feature map of the actor (and of the NAC critic): k_theta(s) = theta^T phi(s).

    Centres on a regular grid over [low, high]^state_dim with ``per_dim`` points per
    dimension; phi_j(s) = exp(-||s - c_j||^2 / (2 width^2)), plus a constant 1 if ``bias``.
    """

    state_dim: int = setting(1, "dimension of the normalised state vector", min=1, max=64)
    per_dim: int = setting(5, "RBF centres per state dimension (grid)", min=1, max=100)
    width: float = setting(0.25, "RBF width in normalised state units", min=0.0,
                           min_exclusive=True)
    low: float = setting(0.0, "lower edge of the centre grid (normalised units)")
    high: float = setting(1.0, "upper edge of the centre grid (normalised units)")
    bias: bool = setting(True, "append a constant feature 1")
    normalize: bool = setting(False, "divide the RBF part by its sum (normalised RBF)")

    def _extra_checks(self) -> None:
        if not self.high > self.low:
            raise ValueError(f"RBFConfig.high = {self.high!r} must be > low = {self.low!r}")
        if self.per_dim ** self.state_dim > 100000:
            raise ValueError(f"RBFConfig.per_dim = {self.per_dim} gives "
                             f"{self.per_dim ** self.state_dim} centres for state_dim = "
                             f"{self.state_dim}: valid range per_dim^state_dim <= 100000")


GAUSSIAN_BOUNDS = ("clip", "tanh")


@dataclass(frozen=True)
class GaussianActorConfig(Validated):
    """Gaussian policy, Eqs. 45-46: a ~ N(offset + Theta^T phi(s), sigma_a^2 I).

    ``action_dim`` = 1 (default, the paper's scalar k_theta(s)): theta is a vector. For
    ``action_dim`` d > 1 (a d-dimensional Box of the gym task) Theta is (n_features, d) and the
    d components are independent with the same sigma_a (actors.VectorGaussianActor).
    ``action_dim`` is not a user parameter: the task profile fixes it, as it fixes
    ``RBFConfig.state_dim``.

    The plant receives ``applied = g(a)`` per component, with ``bound``:
      "clip" (the paper's tunnel): g(a) = clip(round(a), low, high) if ``integer`` else
             clip(a, low, high);
      "tanh": g(a) = low + (high - low) (tanh(a) + 1) / 2 (then rounded if ``integer``), a
             smooth squashing; the mean offset + Theta^T phi = 0 maps to the middle of
             [low, high] and sigma_a is in the units of the raw, unsquashed sample.
    The gradient always uses the raw sample a (actors.py). Defaults: tunnel fan count.
    """

    alpha: float = setting(0.3, "actor learning rate alpha of Eq. 43", min=0.0, runtime=True)
    sigma_a: float = setting(2.5, "standard deviation sigma_a of the policy (plant units)",
                             unit="fans", min=0.0, min_exclusive=True, runtime=True)
    offset: float = setting(0.0, "action offset: mean = offset + theta^T phi(s), where the "
                            "policy starts with theta_0 = 0 (plant units)")
    low: float = setting(0.0, "lower action bound (plant units, e.g. fans)")
    high: float = setting(32.0, "upper action bound (plant units, e.g. fans)")
    integer: bool = setting(True, "round the sample to the nearest integer before clipping")
    theta0: float = setting(0.0, "initial value of every actor parameter")
    bound: str = setting("clip", "how the raw Gaussian sample a becomes the applied action: "
                         "'clip' = clip(a, low, high) (the paper's); 'tanh' = low + (high - "
                         "low) (tanh(a) + 1) / 2; the gradient uses the raw a in both",
                         choices=GAUSSIAN_BOUNDS)
    action_dim: int = setting(1, "number of action components d (Theta is n_features x d); "
                              "fixed by the task profile, not a user parameter",
                              unit="components", min=1, max=64)

    def _extra_checks(self) -> None:
        if not self.high >= self.low:
            raise ValueError(f"GaussianActorConfig.high = {self.high!r} must be >= "
                             f"low = {self.low!r}")


# the crawler's motor-direction pairs as the actors' applied vectors (the interface's table)
CRAWLER_ACTIONS = tuple(tuple(float(d) for d in pair) for pair in _interface.CRAWLER_ACTIONS)


@dataclass(frozen=True)
class GibbsActorConfig(Validated):
    """Gibbs (softmax) policy: pi(b|s) = exp(theta_b^T phi(s)/T) / sum_c exp(theta_c^T phi(s)/T).

    ``actions[i]`` is what the plant receives for index i (default: the crawler's four
    motor-direction pairs).
    """

    alpha: float = setting(0.3, "actor learning rate alpha of Eq. 43", min=0.0, runtime=True)
    temperature: float = setting(1.0, "softmax temperature T", min=0.0, min_exclusive=True,
                                 runtime=True)
    theta0: float = setting(0.0, "initial value of every actor parameter")
    actions: Tuple[Tuple[float, ...], ...] = setting(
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
class KernelACConfig(Validated):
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
class NACConfig(Validated):
    """Controller 1 of Table 1: RLS-based natural actor-critic (LSTD-Q(lambda), Peters &
    Schaal 2008, recursive form; see docs/learning_core.md)."""

    alpha: float = setting(0.01, "actor step size on the natural gradient w", min=0.0,
                           runtime=True)
    gamma: float = setting(0.5, "discount rate gamma", min=0.0, max=1.0, max_exclusive=True)
    lam: float = setting(0.0, "eligibility-trace decay lambda", min=0.0, max=1.0)
    mu: float = setting(0.99, "RLS forgetting factor mu", min=0.0, max=1.0, min_exclusive=True)
    p0: float = setting(100.0, "initial RLS inverse P_0 = p0 * I", min=0.0, min_exclusive=True)
    update_every: int = setting(1, "apply theta += alpha w every this many steps",
                                unit="steps", min=1)
    warmup: int = setting(10, "steps of RLS before the first actor update", unit="steps", min=0)
    critic_features: RBFConfig = field(default_factory=RBFConfig)
    actor: Any = field(default_factory=GaussianActorConfig)
    features: RBFConfig = field(default_factory=RBFConfig)
    seed: Optional[int] = None

    def _extra_checks(self) -> None:
        if not isinstance(self.actor, (GaussianActorConfig, GibbsActorConfig)):
            raise ValueError(f"NACConfig.actor = {self.actor!r}: must be a "
                             "GaussianActorConfig or GibbsActorConfig")
