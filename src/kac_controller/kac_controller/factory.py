"""Every controller and task profile from one schema: parameters -> frozen config -> controller.

    specs = parameter_specs(kind, task)          # what the agent node declares
    cfg = run_config(kind, task, values, seed)   # one frozen, nested, validated config
    controller = build_controller(cfg)           # the same for a ROS run, in-process, tuning

The agent node declares exactly ``parameter_specs(kind, task)`` (descriptions, units, ranges and
runtime flags all come from the config dataclasses' ``kac_ros_common.schema.setting``
declarations) and hands the values it read to :func:`run_config`; the in-process runner, the
Gymnasium environments, the tuning and the experiment scripts call the same two functions with
a plain dict, so both paths build identical controllers. No rclpy import.

Parameter groups (prefix -> config class) by controller kind, see :data:`GROUPS`:
``profile.*`` always; ``critic.* actor.* features.* decision_period.*`` (kernel actor-critic);
``nac.* critic_features.* actor.* features.*`` (controller 1); ``dqn.*`` (deep RL);
``baseline.*`` (classical); ``critic.* actor.* features.* residual.* base.*`` (residual).
``features.state_dim`` is not a parameter: the profile decides it.

Defaults are the dataclasses' own, which are the paper's tunnel settings, except where a task
needs another value: :data:`TASK_DEFAULTS` (the one place those are written).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Optional

from kac_ros_common import schema
from kac_ros_common.schema import Spec
from kac_ros_common.topics import PLANTS, STATUS_TOPIC

from kac_controller import baselines, config as cfg
from kac_controller.decision_period import DecisionPeriodConfig, wrap_from_config
from kac_controller.profiles import PROFILES
from kac_controller.residual import ResidualConfig

KERNEL_KINDS = {"kernel_ac_main": "main", "kernel_ac_alternative": "alternative",
                "kernel_ac_lstd": "lstd"}
BASELINES = {"fixed": (baselines.FixedFans, baselines.FixedConfig),
             "threshold": (baselines.ThresholdController, baselines.ThresholdConfig),
             "pi": (baselines.PIController, baselines.PIConfig)}
DEEP_KINDS = {"dqn": ("dqn", "DQNConfig", "DQNAgent")}
# Beyond the paper: the residual kernel actor-critic on top of the PI (residual.py, tunnel only).
RESIDUAL_KINDS = ("kernel_ac_residual",)
CONTROLLERS = tuple(KERNEL_KINDS) + ("nac_rls",) + tuple(DEEP_KINDS) + tuple(BASELINES) + \
    RESIDUAL_KINDS
TASKS = tuple(PROFILES)
# Controllers that only make sense on one task (they act on tunnel signals or fan counts).
TUNNEL_ONLY = tuple(BASELINES) + RESIDUAL_KINDS
DEEP_PREFIXES = tuple(prefix for prefix, _, _ in DEEP_KINDS.values())

# Task settings that differ from the config classes' defaults (the paper's tunnel settings).
# The crawler's are the ones of docs/results_crawler.md (Fig. 1 sweeps the window N).
TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    # controller 3 starts from the nominal 15 of 32 fans (offset + theta_0^T phi = 15)
    # controller 1 (the RLS natural actor-critic) takes natural-gradient steps of 0.05 on both
    "tunnel": {"actor.offset": 15.0, "nac.alpha": 0.05, "dqn.gamma": 0.9},
    "crawler": {"critic.window": 25, "critic.gamma": 0.95, "actor.alpha": 0.005,
                "features.per_dim": 7, "features.width": 0.1667, "nac.gamma": 0.95,
                "nac.alpha": 0.05},
}


# What the agent node runs: declared first, the rest of its parameters depend on them.
SELECTORS = (Spec("controller", "kernel_ac_main", "controller to run", choices=CONTROLLERS,
                  owner="agent"),
             Spec("task", "tunnel", "task profile", choices=TASKS, owner="agent"))


def node_specs(task: str) -> list[Spec]:
    """The agent node's own parameters on ``task`` (the controller's: :func:`parameter_specs`)."""
    state_topic, command_topic = PLANTS[task].state_topic, PLANTS[task].command_topic
    own = [
        Spec("seed", 0, "seed of the controller's random generator", min=0, max=2**63 - 1),
        Spec("state_topic", state_topic, "plant state topic"),
        Spec("command_topic", command_topic, "plant command topic"),
        Spec("status_topic", STATUS_TOPIC, "learner status topic"),
        Spec("state_file", "", "learner state file (.npz); '' = none"),
        Spec("restore_state", False, "load state_file at start; a missing or unreadable file "
             "is an error"),
        Spec("save_on_shutdown", True, "save the learner to state_file on shutdown"),
        Spec("executor", "events", "rclpy executor: events (EventsExecutor, faster) or "
             "single_threaded (SingleThreadedExecutor)", choices=("events", "single_threaded")),
        Spec("learning", True, "learn online (false: act only, e.g. to evaluate a policy)",
             runtime=True),
        Spec("explore", True, "sample actions from the policy (false: its mean or most "
             "probable action, to evaluate it; DQN acts greedily when learning is off)",
             runtime=True),
    ]
    if task == "tunnel":
        own.append(Spec("plant_cells", 0, "cells of the tunnel plant's states (its geometry; "
                        "states with another count are rejected); 0 = fixed by the first "
                        "valid state of each episode", unit="cells", min=0, max=1_000_000))
    return [dataclasses.replace(s, owner="agent") for s in own]


def _deep_rl():
    from kac_controller import deep_rl   # numpy networks: imported only when a deep kind runs
    return deep_rl


def _actor_cls(task: str):
    return cfg.GibbsActorConfig if task == "crawler" else cfg.GaussianActorConfig


def check_combination(kind: str, task: str) -> None:
    """ValueError unless the controller ``kind`` can run on ``task``."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller = {kind!r} is not one of {', '.join(CONTROLLERS)}")
    if task not in TASKS:
        raise ValueError(f"task = {task!r} is not one of {', '.join(TASKS)}")
    if kind in TUNNEL_ONLY and task != "tunnel":
        raise ValueError(f"controller = {kind!r} runs on task 'tunnel' only (it acts on the "
                         f"tunnel's CO and fan counts), not on {task!r}")


def groups(kind: str, task: str) -> list[tuple[str, type, tuple[str, ...]]]:
    """(prefix, config class, fields that are not parameters) of every parameter group."""
    check_combination(kind, task)
    out: list[tuple[str, type, tuple[str, ...]]] = [("profile", PROFILES[task][1], ())]
    actor = [("actor", _actor_cls(task), ("actions",)), ("features", cfg.RBFConfig, ("state_dim",))]
    if kind in KERNEL_KINDS:
        out += [("critic", cfg.CriticConfig, ("method",))] + actor
        out.append(("decision_period", DecisionPeriodConfig, ()))
    elif kind in RESIDUAL_KINDS:
        out += [("critic", cfg.CriticConfig, ("method",))] + actor
        out += [("residual", ResidualConfig, ()), ("base", baselines.PIConfig, ("n_max",))]
    elif kind == "nac_rls":
        out.append(("nac", cfg.NACConfig, ("critic_features", "actor", "features", "seed")))
        out.append(("critic_features", cfg.RBFConfig, ("state_dim",)))
        out += actor
    elif kind in DEEP_KINDS:
        prefix, config_name, _ = DEEP_KINDS[kind]
        out.append((prefix, getattr(_deep_rl(), config_name), ("seed",)))
    else:
        out.append(("baseline", BASELINES[kind][1], ()))
    return out


def parameter_specs(kind: str, task: str) -> list[Spec]:
    """Every parameter the controller ``kind`` on ``task`` takes, with its task default."""
    task_defaults = TASK_DEFAULTS[task] if task in TASK_DEFAULTS else {}
    specs = []
    for prefix, cls, skip in groups(kind, task):
        specs += schema.specs_of(cls, prefix, skip=skip)
    if kind in DEEP_KINDS:
        prefix = DEEP_KINDS[kind][0]
        specs.append(Spec(f"{prefix}.action_step", 1, "tunnel: fan counts 0, step, 2 step, ... "
                          "up to the number installed", unit="fans", min=1, max=32,
                          owner="factory"))
    return [dataclasses.replace(s, default=task_defaults[s.name]) if s.name in task_defaults
            else s for s in specs]


def all_parameter_names() -> set[str]:
    """The agent's parameters for every controller on every task it runs on: what a shared
    parameter file (config/tunnel.yaml serves every controller) may hold beyond the running
    one's."""
    names = {s.name for s in SELECTORS}
    for task in TASKS:
        names.update(s.name for s in node_specs(task))
    for kind in CONTROLLERS:
        for task in TASKS:
            if kind in TUNNEL_ONLY and task != "tunnel":
                continue
            names.update(spec.name for spec in parameter_specs(kind, task))
    return names


@dataclass(frozen=True)
class RunConfig:
    """One frozen, validated configuration of a controller on a task: the kind, the task, the
    seed and one frozen config per parameter group (``cfg["critic"]`` is a CriticConfig)."""
    kind: str
    task: str
    seed: Optional[int]
    parts: tuple[tuple[str, Any], ...]

    def __getitem__(self, prefix: str):
        for name, part in self.parts:
            if name == prefix:
                return part
        raise KeyError(f"{self.kind} has no parameter group '{prefix}'")


def run_config(kind: str, task: str, values: Mapping[str, Any] | None = None,
               seed: Optional[int] = None) -> RunConfig:
    """The frozen config of ``kind`` on ``task`` from flat parameter ``values`` (defaults for
    the rest). A name that no controller declares is refused, with the nearest declared one;
    names of other controllers are ignored (one parameter file serves every controller, as
    the agent node does)."""
    values = dict(values or {})
    specs = parameter_specs(kind, task)
    schema.refuse_unknown(values, all_parameter_names(), f"controller {kind!r} on {task!r}")
    flat = {s.name: s.default for s in specs}
    flat.update({s.name: s.coerce(values[s.name]) for s in specs if s.name in values})
    profile = schema.build(PROFILES[task][1], flat, "profile")
    state_dim = PROFILES[task][0](profile).state_dim
    parts: list[tuple[str, Any]] = [("profile", profile)]
    fixed: dict[str, dict[str, Any]] = {
        "features": {"state_dim": state_dim}, "critic_features": {"state_dim": state_dim},
        "critic": {"method": KERNEL_KINDS.get(kind, "main")}}
    for prefix in DEEP_PREFIXES:
        fixed[prefix] = {"seed": int(seed or 0)}
    if task == "tunnel":
        fans = profile.jet_fans_installed
        fixed["base"] = {"n_max": int(fans)}
        if "actor.high" not in values:       # the actor's upper bound: the fans installed
            fixed["actor"] = {"high": float(fans)}
    for prefix, cls, _ in groups(kind, task)[1:]:
        if prefix == "nac":
            continue   # built below, around its nested actor and feature configs
        own = {k: v for k, v in flat.items()
               if k.split(".", 1)[0] == prefix and k != f"{prefix}.action_step"}
        parts.append((prefix, schema.build(cls, own, prefix, **fixed.get(prefix, {}))))
    if kind == "nac_rls":
        by = dict(parts)
        own = {k: v for k, v in flat.items() if k.startswith("nac.")}
        parts.append(("nac", schema.build(cfg.NACConfig, own, "nac", actor=by["actor"],
                                          features=by["features"],
                                          critic_features=by["critic_features"], seed=seed)))
    if kind in DEEP_KINDS:
        prefix = DEEP_KINDS[kind][0]
        parts.append(("action_step", int(flat[f"{prefix}.action_step"])))
    if "decision_period" in dict(parts):
        _check_wrappers_fit_actions(dict(parts)["decision_period"], task)
    return RunConfig(kind, task, seed, tuple(parts))


def _check_wrappers_fit_actions(dp: DecisionPeriodConfig, task: str) -> None:
    """The Gibbs actor (discrete actions) has no sigma_a to anneal and no count to hold: a
    schedule or hysteresis asked for there would be accepted and do nothing."""
    if _actor_cls(task) is cfg.GaussianActorConfig:
        return
    asked = [name for name, on in (("decision_period.sigma_start", dp.sigma_start > 0),
                                   ("decision_period.hysteresis", dp.hysteresis >= 0)) if on]
    if asked:
        raise ValueError(f"{', '.join(asked)}: task {task!r} has discrete actions (a Gibbs "
                         "actor with no sigma_a and no fan count), so this setting would do "
                         "nothing; leave it at its default")


def make_profile(task: str, values: Mapping[str, Any] | None = None):
    """The task profile from flat ``profile.*`` values (other names ignored)."""
    profile_cls, config_cls = PROFILES[task]
    specs = {s.name: s for s in schema.specs_of(config_cls, "profile")}
    own = {k: specs[k].coerce(v) for k, v in (values or {}).items() if k in specs}
    schema.refuse_unknown([k for k in (values or {}) if k.startswith("profile.")], specs,
                          f"task {task!r}")
    return profile_cls(schema.build(config_cls, own, "profile"))


def build_profile(run: RunConfig):
    """The task profile a :class:`RunConfig` describes."""
    return PROFILES[run.task][0](run["profile"])


def build_controller(run: RunConfig):
    """The controller a :class:`RunConfig` describes."""
    kind, task, seed = run.kind, run.task, run.seed
    profile = build_profile(run)
    if kind in BASELINES:
        return BASELINES[kind][0](run["baseline"])
    if kind in DEEP_KINDS:
        deep_rl = _deep_rl()
        prefix, _, agent_name = DEEP_KINDS[kind]
        if task == "crawler":
            actions = cfg.CRAWLER_ACTIONS
        else:
            actions = deep_rl.tunnel_actions(profile.config.jet_fans_installed,
                                             run["action_step"])
        return getattr(deep_rl, agent_name)(profile.state_dim, actions, run[prefix])
    actor = run["actor"]
    if kind in RESIDUAL_KINDS:
        from kac_controller.residual import ResidualKernelAC
        return ResidualKernelAC(profile.state_dim, critic=run["critic"], actor=actor,
                                features=run["features"], residual=run["residual"],
                                base=dataclasses.asdict(run["base"]), seed=seed,
                                n_max=int(profile.config.jet_fans_installed))
    if kind in KERNEL_KINDS:
        from kac_controller.kernel_ac import KernelActorCritic
        inner = KernelActorCritic(cfg.KernelACConfig(critic=run["critic"], actor=actor,
                                                     features=run["features"], seed=seed))
        return wrap_from_config(inner, run["decision_period"])
    from kac_controller.nac import RLSNaturalActorCritic
    return RLSNaturalActorCritic(run["nac"])


def make_controller(kind: str, task: str, values: Mapping[str, Any] | None = None,
                    seed: int | None = None, profile=None):
    """``build_controller(run_config(kind, task, values, seed))``. ``profile`` is accepted
    for callers that already built one; the controller is built from ``values`` alone."""
    return build_controller(run_config(kind, task, values, seed))
