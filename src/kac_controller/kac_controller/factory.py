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
needs another value: its ``profiles.PROFILES`` entry (``defaults``, the one place those are
written). Everything that differs between tasks comes from that entry and from the profile
class it names (the actor, the discrete action set, the command field); nothing here tests a
task's name.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Optional

from kac_ros_common import schema
from kac_ros_common.identity import EXECUTOR_CHOICES, EXECUTOR_DEFAULT, EXECUTOR_DESCRIPTION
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
DEEP_PREFIXES = tuple(prefix for prefix, _, _ in DEEP_KINDS.values())
# every actor config a profile can ask for: their parameters are all known names
ACTOR_CONFIGS = (cfg.GaussianActorConfig, cfg.GibbsActorConfig)


# What the agent node runs: declared first, the rest of its parameters depend on them.
SELECTORS = (Spec("controller", "kernel_ac_main", "controller to run", choices=CONTROLLERS,
                  owner="agent"),
             Spec("task", "tunnel", "task profile", choices=TASKS, owner="agent"))


def task_profile(task: str):
    """The ``profiles.PROFILES`` entry of ``task``; ValueError naming the tasks if unknown."""
    if task not in PROFILES:
        raise ValueError(f"task = {task!r} is not one of {', '.join(TASKS)}")
    return PROFILES[task]


def controllers_for(task: str) -> tuple[str, ...]:
    """The controller kinds that run on ``task``."""
    return task_profile(task).controllers or CONTROLLERS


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
        Spec("executor", EXECUTOR_DEFAULT, EXECUTOR_DESCRIPTION, choices=EXECUTOR_CHOICES),
        Spec("learning", True, "learn online (false: act only, e.g. to evaluate a policy)",
             runtime=True),
        Spec("explore", True, "sample actions from the policy (false: its mean or most "
             "probable action, to evaluate it; DQN acts greedily when learning is off)",
             runtime=True),
        Spec("bad_state_grace", 1.0, "wall time a refused state of the awaited step waits for "
             "a valid state of that step before the last command is repeated for it (the "
             "plant's own bad state keeps the plant going; a foreign one, followed by the "
             "plant's valid state, costs nothing)", unit="s", min=0.0, max=60.0, runtime=True),
    ]
    own += task_profile(task).node_specs
    return [dataclasses.replace(s, owner="agent") for s in own]


def _deep_rl():
    from kac_controller import deep_rl   # numpy networks: imported only when a deep kind runs
    return deep_rl


def check_combination(kind: str, task: str) -> None:
    """ValueError unless the controller ``kind`` can run on ``task``."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller = {kind!r} is not one of {', '.join(CONTROLLERS)}")
    if kind not in controllers_for(task):
        where = [repr(t) for t in TASKS if kind in controllers_for(t)]
        raise ValueError(f"controller = {kind!r} runs on task {' and '.join(where)} only, not "
                         f"on {task!r} (there: {', '.join(controllers_for(task))})")


def profile_values(task: str, values: Mapping[str, Any] | None) -> dict[str, Any]:
    """The ``profile.*`` values of ``values``, coerced; a name the profile lacks is refused."""
    specs = {s.name: s for s in schema.specs_of(task_profile(task).config_class, "profile")}
    given = {k: v for k, v in (values or {}).items() if k.startswith("profile.")}
    schema.refuse_unknown(given, specs, f"task {task!r}")
    return {k: specs[k].coerce(v) for k, v in given.items()}


def make_profile(task: str, values: Mapping[str, Any] | None = None):
    """The task profile from flat ``profile.*`` values (other names ignored)."""
    entry = task_profile(task)
    return entry.profile_class(schema.build(entry.config_class, profile_values(task, values),
                                            "profile"))


def groups(kind: str, task: str, profile=None) -> list[tuple[str, type, tuple[str, ...]]]:
    """(prefix, config class, fields that are not parameters) of every parameter group;
    ``profile`` (default: the task's with default settings) chooses the actor."""
    check_combination(kind, task)
    entry = task_profile(task)
    profile = profile if profile is not None else make_profile(task)
    fixed = tuple(profile.actor_setup().fixed) + ("actions", "action_dim")
    out: list[tuple[str, type, tuple[str, ...]]] = [("profile", entry.config_class, ())]
    actor = [("actor", profile.actor_setup().config_class, fixed),
             ("features", cfg.RBFConfig, ("state_dim",))]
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


def parameter_specs(kind: str, task: str, values: Mapping[str, Any] | None = None) -> list[Spec]:
    """Every parameter the controller ``kind`` on ``task`` takes, with its task default
    (``values``: the ``profile.*`` settings, which can choose the actor, e.g. the gym task's
    environment)."""
    task_defaults = task_profile(task).defaults
    specs = []
    for prefix, cls, skip in groups(kind, task, make_profile(task, values)):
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
        for kind in controllers_for(task):
            names.update(spec.name for spec in parameter_specs(kind, task))
    for actor in ACTOR_CONFIGS:
        names.update(s.name for s in schema.specs_of(actor, "actor"))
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
    schema.refuse_unknown(values, all_parameter_names(), f"controller {kind!r} on {task!r}")
    task_profile_obj = make_profile(task, values)
    specs = parameter_specs(kind, task, values)
    flat = {s.name: s.default for s in specs}
    # defaults the task's settings decide (the tunnel's bounds: its fans), then given values
    flat.update({k: v for k, v in task_profile_obj.parameter_defaults().items() if k in flat})
    # given values as they are: schema.build coerces and checks each once, against its spec
    flat.update({s.name: values[s.name] for s in specs if s.name in values})
    profile = task_profile_obj.config
    state_dim = task_profile_obj.state_dim
    parts: list[tuple[str, Any]] = [("profile", profile)]
    fixed: dict[str, dict[str, Any]] = {
        "features": {"state_dim": state_dim}, "critic_features": {"state_dim": state_dim},
        "critic": {"method": KERNEL_KINDS.get(kind, "main")}}
    for prefix in DEEP_PREFIXES:
        fixed[prefix] = {"seed": int(seed or 0)}
    if kind in RESIDUAL_KINDS:      # the PI base's bound: the baselines' (the fans installed)
        fixed["base"] = {"n_max": int(task_profile_obj.parameter_defaults()["baseline.n_max"])}
    fixed["actor"] = _actor_fields(task, task_profile_obj.actor_setup(), values)
    for prefix, cls, _ in groups(kind, task, task_profile_obj)[1:]:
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
        step = next(s for s in specs if s.name == f"{DEEP_KINDS[kind][0]}.action_step")
        parts.append(("action_step", step.coerce(flat[step.name])))   # no config holds it
    if "decision_period" in dict(parts):
        _check_wrappers_fit_actions(dict(parts)["decision_period"], task, dict(parts)["actor"])
    return RunConfig(kind, task, seed, tuple(parts))


def _actor_fields(task: str, setup, values: Mapping[str, Any]) -> dict[str, Any]:
    """The actor fields the profile fixes (a given value that differs is refused, naming
    both)."""
    out = {}
    for k, v in setup.fixed.items():
        given = values.get(f"actor.{k}")
        if given is not None and given != v:
            raise ValueError(f"actor.{k} = {given!r}: task {task!r} fixes it to {v!r} (the "
                             "profile's action space)")
        out[k] = v
    return out


def _check_wrappers_fit_actions(dp: DecisionPeriodConfig, task: str, actor) -> None:
    """The Gibbs actor (discrete actions) has no sigma_a to anneal and no count to hold: a
    schedule or hysteresis asked for there would be accepted and do nothing."""
    if isinstance(actor, cfg.GaussianActorConfig):
        return
    asked = [name for name, on in (("decision_period.sigma_start", dp.sigma_start > 0),
                                   ("decision_period.hysteresis", dp.hysteresis >= 0)) if on]
    if asked:
        raise ValueError(f"{', '.join(asked)}: task {task!r} has discrete actions (a Gibbs "
                         "actor with no sigma_a and no fan count), so this setting would do "
                         "nothing; leave it at its default")


def build_profile(run: RunConfig):
    """The task profile a :class:`RunConfig` describes."""
    return task_profile(run.task).profile_class(run["profile"])


def build_controller(run: RunConfig):
    """The controller a :class:`RunConfig` describes."""
    kind, seed = run.kind, run.seed
    profile = build_profile(run)
    if kind in BASELINES:
        return BASELINES[kind][0](run["baseline"])
    if kind in DEEP_KINDS:
        deep_rl = _deep_rl()
        prefix, _, agent_name = DEEP_KINDS[kind]
        actions = profile.discrete_actions(run["action_step"])
        return getattr(deep_rl, agent_name)(profile.state_dim, actions, run[prefix])
    actor = run["actor"]
    if kind in RESIDUAL_KINDS:
        from kac_controller.residual import ResidualKernelAC
        return ResidualKernelAC(profile.state_dim, critic=run["critic"], actor=actor,
                                features=run["features"], residual=run["residual"],
                                base=dataclasses.asdict(run["base"]), seed=seed,
                                n_max=run["base"].n_max)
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
