"""The same control loop as the ROS run, in one process and without ROS: plant core + task
profile + controller, with the plant's states converted exactly as the plant node converts them
(its ros_conversions.fill_state) and the learner status filled as the agent node fills it.

    from kac_tools.runs.inprocess import run_episode
    ep = run_episode("tunnel", "kernel_ac_main", steps=5000, seed=1)
    analysis.tunnel_metrics(ep)

It mirrors the orchestrated run step for step: the plant is the task's adapter (``kac_tools.tasks``,
the object the plant node steps), the controller is built with ``seed`` and reset with the
episode's seed, the plant is reset with the episode's seed, each state is observed (learn) then
acted on, and each command goes through a look-alike of the command message and the plant's
own parser. The result has the keys of ``analysis.load_episode``.
"""
from __future__ import annotations

import dataclasses
import math
import time
from types import SimpleNamespace
from typing import Callable, Mapping

from kac_controller import factory
from kac_ros_common import schema
from kac_ros_common.topics import AGENT_NODE
from kac_controller.status import fill_status

from kac_tools import tasks
from kac_tools.reports.analysis import episode_arrays


def params_file_values(path, node: str = AGENT_NODE) -> dict:
    """A ROS parameter YAML as the flat ``a.b`` names the node declares
    (``kac_ros_common.schema.node_parameters``), so an in-process run uses exactly the node's
    parameters."""
    return schema.node_parameters(path, node)


def blank_message():
    """An empty message with a header, for the plant's ``fill_state`` and ``fill_status``
    (the in-process stand-in of a ROS message)."""
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0), frame_id=""))


_blank_message = blank_message   # deprecated name (callers not yet renamed)


def make_plant(task: str, seed: int, plant_config=None):
    """The task's plant adapter (the very object the plant node steps) around its core."""
    adapter = tasks.get(task).plant
    return adapter(plant_config if plant_config is not None else adapter.config_class(), seed)


def command_message(task: str, step: int, value) -> SimpleNamespace:
    """A look-alike of the task's command message, as the agent node fills it."""
    return SimpleNamespace(step=step, **{tasks.get(task).profile.command_field: value})


def run_episode(task: str, kind: str, steps: int, seed: int, values: Mapping | None = None,
                plant_config=None, controller=None, with_profiles: bool = False,
                on_step: Callable[[int], None] | None = None, episode: int = 1) -> dict:
    """One episode of ``steps`` control steps; returns the arrays of analysis.load_episode
    (plus ``controller``: the controller object, for inspection). Coupled parameters are
    made equal (``tasks.join``): a 20-fan ``plant_config`` bounds the agent's actions at 20,
    ``values={"profile.env_id": "Pendulum-v1"}`` without a plant config hosts that env, and an
    explicit value that disagrees is refused."""
    if plant_config is None:     # the plant takes the agent's coupled values (the gym's env)
        plant_values, values = tasks.join(task, {}, values)
        plant_config = tasks.plant_config(task, plant_values)
    else:
        values = tasks.couple(task, {f.name: getattr(plant_config, f.name)
                                     for f in dataclasses.fields(plant_config)}, values)
    plant = make_plant(task, seed, plant_config)
    if controller is None:
        run = factory.run_config(kind, task, values, seed=seed)
        profile, controller = factory.build_profile(run), factory.build_controller(run)
    else:   # a controller built elsewhere; ``kind`` only labels its statuses
        ignored = sorted(k for k in (values or {}) if not k.startswith("profile."))
        if ignored:
            raise ValueError(f"run_episode: with a controller built elsewhere only profile.* "
                             f"values apply, not {', '.join(ignored)}")
        profile = factory.make_profile(task, values)
    controller.reset(seed)
    frame = plant.topics.frame_id
    result = plant.reset(seed)
    states, statuses = {}, {}
    for t in range(steps + 1):
        msg = plant.fill_state(blank_message(), result, episode=episode,
                               stamp_ns=t * 1_000_000_000, frame_id=frame, fail_safe=False,
                               commands_rejected=0)
        states[t] = msg
        t0 = time.perf_counter()
        obs, reward = profile.observe(msg)
        # an environment episode's first state follows no transition (interface.Observation)
        learn = t > 0 and not obs.episode_start
        info = controller.observe(reward, obs) if learn else None
        action = controller.act(obs)
        statuses[t] = fill_status(blank_message(), msg, getattr(controller, "name", kind), obs,
                                  math.nan if t > 0 and not learn else reward, info, action,
                                  time.perf_counter() - t0)
        if t < steps:
            command = command_message(task, t, profile.command(action))
            result = plant.step(plant.parse_command(command))
        if on_step is not None:
            on_step(t)
    ep = episode_arrays(states, statuses, with_profiles, task=task)
    ep["controller"] = controller
    return ep
