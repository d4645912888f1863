"""The same control loop as the ROS run, in one process and without ROS: plant core + task
profile + controller, with the plant's states converted exactly as the plant node converts them
(its ros_conversions.fill_state) and the learner status filled as the agent node fills it.

    from kac_tools.inprocess import run_episode
    ep = run_episode("tunnel", "kernel_ac_main", steps=5000, seed=1)
    analysis.tunnel_metrics(ep)

It mirrors the orchestrated run step for step: the controller is built with ``seed`` and reset
with the episode's seed, the plant is reset with the episode's seed, and each state is observed
(learn) then acted on. The result has the keys of ``analysis.load_episode``.
"""
from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Callable, Mapping

from kac_controller import factory
from kac_ros_common import schema
from kac_controller.status import fill_status

from kac_tools.analysis import episode_arrays


def params_file_values(path, node: str = "kac_agent") -> dict:
    """A ROS parameter YAML as the flat ``a.b`` names the node declares
    (``kac_ros_common.schema.node_parameters``), so an in-process run uses exactly the node's
    parameters."""
    return schema.node_parameters(path, node)


def _blank_message():
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0), frame_id=""))


def make_plant(task: str, seed: int, plant_config=None):
    if task == "tunnel":
        from tunnel_sim.plant import TunnelPlant
        from tunnel_sim.ros_conversions import fill_state
        return TunnelPlant(plant_config, seed=seed), fill_state, "tunnel"
    from crawler_sim.plant import CrawlerPlant
    from crawler_sim.ros_conversions import fill_state
    return CrawlerPlant(plant_config, seed=seed), fill_state, "world"


def run_episode(task: str, kind: str, steps: int, seed: int, values: Mapping | None = None,
                plant_config=None, controller=None, with_profiles: bool = False,
                on_step: Callable[[int], None] | None = None, episode: int = 1) -> dict:
    """One episode of ``steps`` control steps; returns the arrays of analysis.load_episode
    (plus ``controller``: the controller object, for inspection)."""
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
    plant, fill_state, frame = make_plant(task, seed, plant_config)
    result = plant.reset(seed)
    states, statuses = {}, {}
    for t in range(steps + 1):
        msg = fill_state(_blank_message(), result, episode=episode, stamp_ns=t * 1_000_000_000,
                         frame_id=frame, fail_safe=False, commands_rejected=0)
        states[t] = msg
        t0 = time.perf_counter()
        obs, reward = profile.observe(msg)
        info = controller.observe(reward, obs) if t > 0 else None
        action = controller.act(obs)
        statuses[t] = fill_status(_blank_message(), msg, getattr(controller, "name", kind), obs, reward,
                                  info, action, time.perf_counter() - t0)
        if t < steps:
            command = profile.command(action)
            result = plant.step(int(command) if task == "tunnel" else tuple(command))
        if on_step is not None:
            on_step(t)
    ep = episode_arrays(states, statuses, with_profiles)
    ep["controller"] = controller
    return ep
