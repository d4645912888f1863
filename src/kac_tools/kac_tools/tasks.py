"""The task table: every control task the system runs, declared once (no rclpy import).

A task joins three declarations, each made where it belongs:

- the **plant** side: the plant package's ``spec`` module (a ``kac_ros_common.plant.PlantAdapter``
  subclass: ROS interface, config, core, state fill, command parse, fail-safe command);
- the **agent** side: ``kac_controller.profiles.PROFILES[name]`` (the profile class that turns a
  state into the learner's state and reward and an action into a command, the actor it needs,
  the task's defaults, the controllers that apply);
- the **analysis** side: ``kac_tools.reports.task_metrics`` (the arrays, numbers, table columns and
  figures of a recorded run).

:data:`TASKS` holds them together with the **couplings** between plant and agent: a plant
parameter the agent must agree with (the tunnel's ``fans_installed`` is the agent's action
bound ``profile.jet_fans_installed``; the gym plant's ``env_id`` is the agent's
``profile.env_id``). :func:`join` applies them on every path (the orchestrator, the
in-process runner, the Gymnasium environments): a value given on one side is taken by the
other, and two explicit values that disagree are refused, naming both.

    >>> from kac_tools.tasks import TASKS
    >>> sorted(TASKS)
    ['crawler', 'gym', 'tunnel']

Nothing outside this table, the spec modules and the profiles compares a task's name.
"""
from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from kac_tools.reports import task_metrics as tm


@dataclass(frozen=True)
class Coupling:
    """A plant parameter and the agent parameter that must hold the same value."""
    plant: str
    agent: str
    why: str


@dataclass(frozen=True)
class TaskAnalysis:
    """How a recorded run of the task is analysed (functions of ``task_metrics``)."""
    arrays: Callable                 # (states, steps, with_profiles) -> the task's arrays
    summary: Callable                # (ep, window) -> the task's metrics (tunnel: Table 1)
    report: Callable                 # (ep, window, limit, plant_params) -> analyze's row
    window: int                      # analyze's default --window
    columns: tuple                   # (key, title, format[, scale]) of analyze's table
    heading: Callable                # (windows, limit) -> the table's heading
    figures: Callable = tm.no_figures   # (shown, out, limit, slug) -> PNG paths


@dataclass(frozen=True)
class Task:
    """One control task: plant spec + agent profile + couplings + analysis."""
    name: str
    plant_spec: str                  # "package.module:AdapterClass", imported when used
    episode_steps: int               # a run's default length [control steps]
    analysis: TaskAnalysis
    couplings: tuple = ()

    @property
    def plant(self):
        """The plant's PlantAdapter subclass."""
        module, name = self.plant_spec.split(":")
        return getattr(importlib.import_module(module), name)

    @property
    def profile(self):
        """The agent side: ``kac_controller.profiles.PROFILES[name]``."""
        from kac_controller.factory import task_profile
        return task_profile(self.name)

    @property
    def topics(self):
        from kac_ros_common.topics import PLANTS
        return PLANTS[self.name]

    @property
    def state_type(self) -> str:
        return self.topics.state_type


TASKS: dict[str, Task] = {t.name: t for t in (
    Task("tunnel", "tunnel_sim.spec:TunnelAdapter", episode_steps=5000,
         analysis=TaskAnalysis(tm.tunnel_arrays, tm.tunnel_metrics, tm.tunnel_report, 500,
                               tm.TUNNEL_COLUMNS, tm.tunnel_heading, tm.tunnel_figures),
         couplings=(Coupling("fans_installed", "profile.jet_fans_installed",
                             "the agent's action bound is the number of fans installed"),)),
    Task("crawler", "crawler_sim.spec:CrawlerAdapter", episode_steps=20000,
         analysis=TaskAnalysis(tm.crawler_arrays, tm.crawler_metrics, tm.crawler_report, 1000,
                               tm.CRAWLER_COLUMNS, tm.crawler_heading),
         couplings=tuple(Coupling(limit, f"profile.{limit}", "the agent checks each state's "
                                  "normalised joint angles against the plant's joint limits")
                         for limit in ("arm_angle_min", "arm_angle_max", "hand_angle_min",
                                       "hand_angle_max"))),
    Task("gym", "gym_sim.spec:GymAdapter", episode_steps=20000,
         analysis=TaskAnalysis(tm.gym_arrays, tm.gym_metrics, tm.gym_report, 100,
                               tm.GYM_COLUMNS, tm.gym_heading, tm.gym_figures),
         couplings=(Coupling("env_id", "profile.env_id",
                             "the agent's spaces are the hosted environment's"),
                    Coupling("env_kwargs", "profile.env_kwargs",
                             "the agent's spaces are the hosted environment's"))),
)}


def get(name: str) -> Task:
    """The task called ``name``; ValueError naming the tasks if there is none."""
    if name not in TASKS:
        raise ValueError(f"task {name!r} is not one of {', '.join(TASKS)}")
    return TASKS[name]


def by_state_type(type_name: str) -> Task | None:
    """The task whose plant publishes states of ``type_name`` ("kac_msgs/msg/TunnelState")."""
    for task in TASKS.values():
        if task.state_type == type_name:
            return task
    return None


def state_types() -> set[str]:
    return {t.state_type for t in TASKS.values()}


def plant_config(task: str, values: Mapping[str, Any] | None = None):
    """The plant's frozen config from its parameter values (the node's own names, coerced and
    range-checked as the node does; an unknown name is refused with the nearest one)."""
    from kac_ros_common import schema
    cls = get(task).plant.config_class
    values = dict(values or {})
    specs = {s.name: s for s in schema.specs_of(cls)}
    schema.refuse_unknown(values, specs, f"the {task} plant ({cls.__name__})")
    return schema.build(cls, {k: specs[k].coerce(v) for k, v in values.items()})


def check_plant_params(task: str, values: Mapping[str, Any]) -> None:
    """ValueError for a plant node parameter the node does not declare (with the nearest one)
    or a value outside its declared range, before any node is started."""
    from kac_ros_common import plant, schema
    node_specs, plant_specs = plant.parameter_specs(get(task).plant)
    specs = {s.name: s for s in node_specs + plant_specs}
    schema.refuse_unknown(values, specs, f"--plant-set ({task} plant node)")
    for name, value in values.items():
        specs[name].coerce(value)   # type and range, as the node would check them
    plant_config(task, {k: v for k, v in values.items() if k in {s.name for s in plant_specs}})


def plant_config_values(task: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The plant node values that are fields of the plant's config (the others are the node's
    own settings: topics, timeouts), as :func:`join` and :func:`plant_config` take them."""
    names = {f.name for f in dataclasses.fields(get(task).plant.config_class)}
    return {k: v for k, v in values.items() if k in names}


def join(task: str, plant_values: Mapping[str, Any] | None,
         agent_values: Mapping[str, Any] | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(plant values, agent values) with every coupled pair made equal: a value given on one
    side is taken by the other, neither given takes the plant's default. ValueError when both
    sides give a value and they differ, naming both."""
    plant, agent = dict(plant_values or {}), dict(agent_values or {})
    for c in get(task).couplings:
        if c.plant in plant:
            value = getattr(plant_config(task, {c.plant: plant[c.plant]}), c.plant)
            if c.agent in agent and _as(value, agent[c.agent]) != value:
                raise ValueError(f"plant parameter {c.plant} = {value!r} but agent parameter "
                                 f"{c.agent} = {agent[c.agent]!r}: {c.why}, so they must "
                                 "agree (set one of them)")
        elif c.agent in agent:
            value = getattr(plant_config(task, {c.plant: agent[c.agent]}), c.plant)
        else:
            value = getattr(plant_config(task), c.plant)
        plant[c.plant] = agent[c.agent] = value
    return plant, agent


def couple(task: str, plant_values: Mapping[str, Any] | None,
           agent_values: Mapping[str, Any] | None) -> dict[str, Any]:
    """The agent's values of :func:`join`."""
    return join(task, plant_values, agent_values)[1]


def _as(like, value):
    """``value`` as the type of ``like`` where it converts (a CLI's "20" for 20 fans)."""
    try:
        return type(like)(value)
    except (TypeError, ValueError):
        return value
