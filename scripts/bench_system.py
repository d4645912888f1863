#!/usr/bin/env python3
"""Steps per second of a lockstep tunnel episode: through ROS 2 (plant, agent and recorder
processes over DDS, with MCAP recording) and in one process without ROS, plus where a step's
time goes. Run after `. scripts/env.sh`:

    python scripts/bench_system.py [--steps 5000] [--repeats 3] [--executor events single_threaded]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def per_call_us(fn, n=2000):
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def breakdown(controller_kind: str) -> list[tuple[str, float]]:
    from rclpy.serialization import deserialize_message, serialize_message

    from kac_msgs.msg import LearnerStatus, TunnelState
    from kac_controller import factory
    from kac_controller.status import fill_status
    from tunnel_sim.plant import TunnelPlant
    from tunnel_sim.ros_conversions import fill_state

    plant = TunnelPlant(seed=1)
    result = plant.reset(1)
    for _ in range(200):
        result = plant.step(15)
    blank = lambda: SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(), frame_id=""))  # noqa: E731
    kw = dict(episode=1, stamp_ns=0, frame_id="tunnel", fail_safe=False, commands_rejected=0)
    msg = fill_state(TunnelState(), result, **kw)
    data = serialize_message(msg)
    profile = factory.make_profile("tunnel")
    controller = factory.make_controller(controller_kind, "tunnel", seed=1)
    obs, reward = profile.observe(msg)
    controller.act(obs)

    def learn_act():
        info = controller.observe(reward, obs)
        return controller.act(obs), info
    action, info = learn_act()
    status = fill_status(LearnerStatus(), msg, controller_kind, obs, reward, info, action, 0.0)
    return [
        ("plant.step (one minute of tunnel physics)", per_call_us(lambda: plant.step(15), 1000)),
        ("fill_state into a TunnelState message", per_call_us(lambda: fill_state(TunnelState(), result, **kw))),
        ("fill_state into a plain object (in-process)", per_call_us(lambda: fill_state(blank(), result, **kw))),
        ("serialize TunnelState (CDR)", per_call_us(lambda: serialize_message(msg))),
        ("deserialize TunnelState (agent side)", per_call_us(lambda: deserialize_message(data, TunnelState))),
        ("profile.observe (state + Eq. 47 reward)", per_call_us(lambda: profile.observe(msg))),
        (f"{controller_kind}: observe + act", per_call_us(learn_act, 1000)),
        ("fill LearnerStatus", per_call_us(lambda: fill_status(LearnerStatus(), msg, controller_kind, obs,
                                                                reward, info, action, 0.0))),
        ("serialize LearnerStatus", per_call_us(lambda: serialize_message(status))),
    ]


def _spread(values) -> str:
    """median [min-max] of rates."""
    v = sorted(values)
    return f"{np.median(v):,.0f} [{v[0]:,.0f}-{v[-1]:,.0f}]" if len(v) > 1 else f"{v[0]:,.0f}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--controller", default="kernel_ac_main")
    p.add_argument("--executor", nargs="+", default=["events", "single_threaded"],
                   choices=("events", "single_threaded"),
                   help="rclpy executor(s) of the plant and agent nodes (their `executor` parameter)")
    p.add_argument("--repeats", type=int, default=3,
                   help="runs per executor, interleaved (this VM's speed drifts by 10-30 %%)")
    args = p.parse_args()

    from kac_tools import analysis
    from kac_tools.inprocess import params_file_values, run_episode
    from kac_tools.orchestrate import ROOT, RunSpec, run

    print("## Where a step's time goes (median of repeated calls, this machine)\n")
    print("| part | us per call |\n|---|---|")
    for name, us in breakdown(args.controller):
        print(f"| {name} | {us:.1f} |")

    values = params_file_values(ROOT / "src" / "kac_controller" / "config" / "tunnel.yaml")
    inproc, stepping, whole, overhead = [], {e: [] for e in args.executor}, {e: [] for e in args.executor}, []
    same = True
    # the first episode in a process pays for imports and first calls (about 0.7 s): not a rate
    run_episode("tunnel", args.controller, 10, seed=1, values=values)
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            t0 = time.perf_counter()
            ep = run_episode("tunnel", args.controller, args.steps, seed=1, values=values)
            inproc.append(args.steps / (time.perf_counter() - t0))
            for executor in args.executor:
                spec = RunSpec(task="tunnel", controller=args.controller, episodes=1, steps=args.steps,
                               seed=1, out_dir=Path(tmp) / f"{executor}_{rep}",
                               agent_params={"executor": executor}, plant_params={"executor": executor})
                seconds = []
                t0 = time.perf_counter()
                [bag] = run(spec, progress=False, step_seconds=seconds)
                total = time.perf_counter() - t0
                stepping[executor].append(args.steps / seconds[0])  # first to last message recorded
                whole[executor].append(args.steps / total)
                overhead.append(total - seconds[0])
                ros_ep = analysis.load_episode(bag, with_profiles=False)
                same = same and np.array_equal(ros_ep["co_peak"], ep["co_peak"])
                print(f"run {rep + 1}/{args.repeats} {executor}: {stepping[executor][-1]:,.0f} steps/s",
                      file=sys.stderr, flush=True)
    print(f"\n## Throughput ({args.steps}-step lockstep tunnel episode, {args.controller}; "
          f"median [min-max] of {args.repeats} runs)\n")
    print("| loop | steps/s |\n|---|---|")
    print(f"| in-process, no ROS | {_spread(inproc)} |")
    for executor in args.executor:
        print(f"| ROS 2, {executor} executor: plant + agent + recorder processes over DDS, MCAP "
              f"recording, stepping only | {_spread(stepping[executor])} |")
        print(f"| the same, start-up and shutdown of the three processes included | "
              f"{_spread(whole[executor])} |")
    print(f"\nstart-up + shutdown of a run: {np.median(overhead):.1f} s (median)")
    print(f"\nROS runs and in-process run identical peak CO at every step: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
