"""Build any controller and task profile from one flat table of named parameters.

The agent node declares exactly the parameters :func:`parameter_specs` lists (with their
descriptions and ranges, all taken from the config dataclasses' metadata) and hands their values
to :func:`make_controller` / :func:`make_profile`; the in-process runner uses the same two
functions with a plain dict, so both paths build identical controllers. No rclpy import.

Parameter names: ``profile.*`` (task profile), then by controller kind
``critic.* actor.* features.*`` (kernel actor-critic), ``nac.* actor.* features.*
critic_features.*`` (controller 1), ``dqn.*`` / ``sac.*`` (deep RL), ``baseline.*`` (classical).
``features.state_dim`` is not a parameter: the profile decides it.
"""
from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from typing import Any, Mapping

from kac_controller import baselines, config as cfg
from kac_controller.profiles import PROFILES

KERNEL_KINDS = {"kernel_ac_main": "main", "kernel_ac_alternative": "alternative",
                "kernel_ac_lstd": "lstd"}
BASELINES = {"fixed": baselines.FixedFans, "threshold": baselines.ThresholdController,
             "pi": baselines.PIController}
DEEP_KINDS = {"dqn": ("dqn", "DQNConfig", "DQNAgent"),
              "sac_discrete": ("sac", "SACDiscreteConfig", "SACDiscreteAgent")}
# Beyond the paper: the residual kernel actor-critic on top of the PI (residual.py, tunnel only).
RESIDUAL_KINDS = ("kernel_ac_residual",)
CONTROLLERS = tuple(KERNEL_KINDS) + ("nac_rls",) + tuple(DEEP_KINDS) + tuple(BASELINES) + \
    RESIDUAL_KINDS
TASKS = tuple(PROFILES)
# Parameters a user may change while the agent runs (validated by the node's on-set callback).
RUNTIME = {"actor.alpha", "actor.sigma_a", "actor.temperature", "nac.alpha", "dqn.lr",
           "dqn.eps_end"}


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple | None = None
    read_only: bool = True


def _specs_of(prefix: str, config_cls, skip=()) -> list[ParamSpec]:
    out = []
    for f in dataclasses.fields(config_cls):
        if f.name in skip or not f.metadata or dataclasses.is_dataclass(f.type):
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default) or default is None:
            continue
        md = f.metadata
        name = f"{prefix}.{f.name}"
        out.append(ParamSpec(name, default, md.get("description", ""), md.get("min"), md.get("max"),
                             md.get("choices"), read_only=name not in RUNTIME))
    return out


def _baseline_specs(kind: str, prefix: str = "baseline") -> list[ParamSpec]:
    cls = BASELINES[kind]
    doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else kind
    out = []
    for name, p in inspect.signature(cls.__init__).parameters.items():
        if name == "self" or p.default is inspect.Parameter.empty or p.default is None:
            continue
        out.append(ParamSpec(f"{prefix}.{name}", p.default,
                             f"{cls.__name__} argument '{name}' ({doc}); range checked by the "
                             "controller", -1e9, 1e9))
    return out


def actor_config_cls(kind: str, task: str):
    if kind in DEEP_KINDS or kind in BASELINES:
        return None
    return cfg.GibbsActorConfig if task == "crawler" else cfg.GaussianActorConfig


def parameter_specs(kind: str, task: str) -> list[ParamSpec]:
    """Every parameter the controller ``kind`` on ``task`` takes, with description and range."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller = {kind!r} is not one of {', '.join(CONTROLLERS)}")
    if task not in TASKS:
        raise ValueError(f"task = {task!r} is not one of {', '.join(TASKS)}")
    if kind in RESIDUAL_KINDS and task != "tunnel":
        raise ValueError(f"controller = {kind!r} is for task 'tunnel' only")
    specs = _specs_of("profile", PROFILES[task][1])
    if kind in KERNEL_KINDS or kind in RESIDUAL_KINDS:
        specs += _specs_of("critic", cfg.CriticConfig, skip=("method",))
    if kind == "nac_rls":
        specs += _specs_of("nac", cfg.NACConfig)
        specs += _specs_of("critic_features", cfg.RBFConfig, skip=("state_dim",))
    if actor_config_cls(kind, task) is not None:
        specs += _specs_of("actor", actor_config_cls(kind, task), skip=("actions",))
        specs += _specs_of("features", cfg.RBFConfig, skip=("state_dim",))
    if kind in DEEP_KINDS:
        from kac_controller import deep_rl
        prefix, config_name, _ = DEEP_KINDS[kind]
        specs += _specs_of(prefix, getattr(deep_rl, config_name), skip=("hidden", "seed"))
        specs.append(ParamSpec(f"{prefix}.hidden", [64, 64], "hidden layer widths of the network(s)", 1, 1024))
        specs.append(ParamSpec(f"{prefix}.action_step", 1, "tunnel: fan counts 0, step, 2 step, ... "
                               "up to the number installed [fans]", 1, 32))
    if kind in KERNEL_KINDS:
        specs += wrapper_specs()
    if kind in BASELINES:
        specs += _baseline_specs(kind)
    if kind in RESIDUAL_KINDS:
        from kac_controller.residual import ResidualConfig
        specs += _specs_of("residual", ResidualConfig)
        specs += _baseline_specs("pi", prefix="base")
    return specs


def all_parameter_names() -> set[str]:
    """The parameters of every controller on every task it runs on: what a shared parameter
    file (config/tunnel.yaml serves every controller) may hold beyond the running one's."""
    names = set()
    for kind in CONTROLLERS:
        for task in TASKS:
            try:
                names.update(spec.name for spec in parameter_specs(kind, task))
            except ValueError:      # a combination that does not exist (tunnel-only kinds)
                continue
    return names


# Ranges of the decision_period.* wrapper parameters (kac_controller/decision_period.py,
# docs/tuning.md); their defaults and descriptions come from decision_period.WRAPPER_PARAMS.
_WRAPPER_RANGES = {"period": (1, 1000), "reward_gamma": (0.0, 1.0), "sigma_start": (0.0, 1000.0),
                   "sigma_end": (0.0, 1000.0), "sigma_steps": (1, 10**9), "alpha_power": (0.0, 10.0),
                   "explore_off_after": (-1, 10**12), "hysteresis": (-1.0, 1000.0)}


def wrapper_specs() -> list[ParamSpec]:
    """The decision-period / exploration-schedule / hysteresis parameters (beyond the paper;
    kernel actor-critic only, all off by default)."""
    from kac_controller.decision_period import AGGREGATES, WRAPPER_PARAMS
    out = []
    for name, (default, description) in WRAPPER_PARAMS.items():
        key = name.split(".", 1)[1]
        lo, hi = _WRAPPER_RANGES.get(key, (None, None))
        out.append(ParamSpec(name, default, description, lo, hi,
                             AGGREGATES if key == "aggregate" else None))
    return out


def _sub(values: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    p = prefix + "."
    return {k[len(p):]: v for k, v in values.items() if k.startswith(p)}


def _coerce(config_cls, kwargs: dict[str, Any]) -> dict[str, Any]:
    """ROS parameters arrive as float for integers given as 1.0 etc.; coerce by declared type."""
    types = {f.name: f.type for f in dataclasses.fields(config_cls)}
    out = {}
    for k, v in kwargs.items():
        if k not in types:
            raise ValueError(f"unknown parameter '{k}' for {config_cls.__name__}")
        if types[k] in ("int", int) and isinstance(v, float) and v.is_integer():
            v = int(v)
        if types[k] in ("float", float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        out[k] = v
    return out


def make_profile(task: str, values: Mapping[str, Any] | None = None):
    profile_cls, config_cls = PROFILES[task]
    return profile_cls(config_cls(**_coerce(config_cls, _sub(values or {}, "profile"))))


def make_controller(kind: str, task: str, values: Mapping[str, Any] | None = None,
                    seed: int | None = None, profile=None):
    """The controller ``kind`` for ``task`` from flat parameter ``values`` (defaults elsewhere)."""
    values = dict(values or {})
    parameter_specs(kind, task)  # validates kind and task
    profile = profile or make_profile(task, values)
    if kind in BASELINES:
        return BASELINES[kind](**_sub(values, "baseline"))
    if kind in DEEP_KINDS:
        from kac_controller import deep_rl
        prefix, config_name, agent_name = DEEP_KINDS[kind]
        config_cls = getattr(deep_rl, config_name)
        d = _sub(values, prefix)
        step = int(d.pop("action_step", 1))
        hidden = tuple(int(h) for h in d.pop("hidden", (64, 64)))
        conf = config_cls(hidden=hidden, seed=int(seed or 0), **_coerce(config_cls, d))
        if task == "crawler":
            actions = cfg.CRAWLER_ACTIONS
        else:
            actions = deep_rl.tunnel_actions(profile.config.jet_fans_installed, step)
        return getattr(deep_rl, agent_name)(profile.state_dim, actions, conf)
    features = cfg.RBFConfig(state_dim=profile.state_dim,
                             **_coerce(cfg.RBFConfig, _sub(values, "features")))
    actor_cls = actor_config_cls(kind, task)
    actor_kwargs = _coerce(actor_cls, _sub(values, "actor"))
    if actor_cls is cfg.GaussianActorConfig and task == "tunnel":
        actor_kwargs.setdefault("high", float(profile.config.jet_fans_installed))
    actor = actor_cls(**actor_kwargs)
    if kind in RESIDUAL_KINDS:
        from kac_controller.residual import ResidualConfig, ResidualKernelAC
        critic = cfg.CriticConfig(method="main",
                                  **_coerce(cfg.CriticConfig, _sub(values, "critic")))
        residual = ResidualConfig(**_coerce(ResidualConfig, _sub(values, "residual")))
        return ResidualKernelAC(profile.state_dim, critic=critic, actor=actor, features=features,
                                residual=residual, base=_sub(values, "base"), seed=seed,
                                n_max=int(profile.config.jet_fans_installed))
    if kind in KERNEL_KINDS:
        from kac_controller.kernel_ac import KernelActorCritic
        critic = cfg.CriticConfig(method=KERNEL_KINDS[kind],
                                  **_coerce(cfg.CriticConfig, _sub(values, "critic")))
        from kac_controller.decision_period import wrap_from_values
        inner = KernelActorCritic(cfg.KernelACConfig(critic=critic, actor=actor, features=features,
                                                     seed=seed))
        return wrap_from_values(inner, values, kind)
    from kac_controller.nac import RLSNaturalActorCritic
    critic_features = cfg.RBFConfig(state_dim=profile.state_dim,
                                    **_coerce(cfg.RBFConfig, _sub(values, "critic_features")))
    nac = _coerce(cfg.NACConfig, _sub(values, "nac"))
    return RLSNaturalActorCritic(cfg.NACConfig(actor=actor, features=features,
                                               critic_features=critic_features, seed=seed, **nac))


def _runtime_target(controller, name: str):
    """(object holding a frozen ``config``, field) that the runtime parameter ``name`` changes."""
    group, field_name = name.split(".", 1)
    if group in ("actor",) and hasattr(controller, "actor"):
        return controller.actor, field_name
    if group == "nac" and hasattr(controller, "config"):
        return controller, field_name
    if group in ("dqn", "sac") and hasattr(controller, "config"):
        return controller, field_name
    raise ValueError(f"parameter '{name}' cannot change on a '{getattr(controller, 'name', '?')}' controller")


def check_runtime_value(controller, name: str, value) -> None:
    """Raise ValueError (naming the parameter and its range) if ``value`` is not allowed, or
    naming the owner if a wrapper sets that value itself (it would overwrite the change)."""
    owners = getattr(controller, "owned_parameters", None)
    owner = owners().get(name) if owners is not None else None
    if owner is not None:
        raise ValueError(f"parameter '{name}' is owned by {owner}: a runtime change would be "
                         "overwritten; change the owner's parameters instead")
    holder, field_name = _runtime_target(controller, name)
    try:
        dataclasses.replace(holder.config, **{field_name: value})  # validates in __post_init__
    except (ValueError, TypeError) as exc:
        raise ValueError(f"parameter '{name}' = {value!r} refused: {exc}") from exc


def apply_runtime_value(controller, name: str, value) -> None:
    """Change a learning rate or an exploration setting of a running controller."""
    holder, field_name = _runtime_target(controller, name)
    new = dataclasses.replace(holder.config, **{field_name: value})
    if hasattr(holder, "set_config"):
        holder.set_config(new)  # refreshes what the holder caches from its config
    else:
        holder.config = new
