#!/usr/bin/env python3
"""Steps per second of a lockstep episode: through ROS 2 (plant, agent and recorder
processes over DDS, with MCAP recording) and in one process without ROS, plus where a tunnel
step's time goes: our own code per call, and each process's CPU per step while stepping (from
/proc). Run after `. scripts/env.sh`:

    python scripts/bench_system.py [--steps 5000] [--repeats 3] [--executor events single_threaded]
    python scripts/bench_system.py --task gym --params-file src/kac_controller/config/gym_cartpole.yaml \
        --no-breakdown      # any task of kac_tools.tasks, with its agent parameter file
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "kac_tools"))

PROCESSES = ("plant", "agent", "recorder")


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


def _node_pid(pid: int, wrapped: bool) -> int | None:
    """The node's own process: `ros2 run` (wrapped) starts it as a child; None until it has."""
    if not wrapped:
        return pid
    try:
        kids = open(f"/proc/{pid}/task/{pid}/children").read().split()
    except OSError:
        return None
    return int(kids[0]) if kids else None


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process, all its threads, from /proc (10 ms ticks)."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class CpuSampler:
    """Samples the CPU time of a run's plant, agent and recorder processes every 20 ms, so the
    CPU each spent inside the episode's stepping window (the recorder's first to last message,
    on the same system-wide monotonic clock) can be read off by interpolation."""

    def __init__(self):
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self._stop = threading.Event()
        self._thread = None

    def start(self, pids: dict) -> None:          # orchestrate.run's on_started hook
        self._thread = threading.Thread(target=self._loop, args=(dict(pids),), daemon=True)
        self._thread.start()

    def _loop(self, pids: dict) -> None:
        resolved = {}
        while not self._stop.is_set():
            for name, pid in pids.items():
                if name not in resolved:
                    node = _node_pid(pid, wrapped=True)   # all three run through ros2 run
                    if node is None:
                        continue
                    resolved[name] = node
                cpu = _cpu_s(resolved[name])
                if cpu is not None:
                    self.samples.setdefault(name, []).append((time.monotonic(), cpu))
            time.sleep(0.02)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def cpu_s(self, name: str, t0: float, t1: float) -> float:
        """CPU seconds the process spent between monotonic times t0 and t1."""
        t, c = np.array(self.samples.get(name, [(0.0, np.nan)])).T
        if not (t[0] <= t0 < t1 <= t[-1]):
            return math.nan
        return float(np.interp(t1, t, c) - np.interp(t0, t, c))


def _spread(values, fmt: str = ",.0f") -> str:
    """median [min-max] of the finite values (a run without a stepping window gives NaN)."""
    v = sorted(x for x in values if math.isfinite(x))
    if not v:
        return "n/a"
    return (f"{np.median(v):{fmt}} [{v[0]:{fmt}}-{v[-1]:{fmt}}]" if len(v) > 1
            else f"{v[0]:{fmt}}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--task", default="tunnel", help="a task of kac_tools.tasks")
    p.add_argument("--params-file", type=Path,
                   help="agent parameter file (default src/kac_controller/config/<task>.yaml)")
    p.add_argument("--no-breakdown", action="store_true",
                   help="skip the per-call breakdown (it times the tunnel's code)")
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

    if not args.no_breakdown:
        print("## Where a tunnel step's time goes (median of repeated calls, this machine)\n")
        print("| part | us per call |\n|---|---|")
        for name, us in breakdown(args.controller):
            print(f"| {name} | {us:.1f} |")

    params_file = args.params_file or ROOT / "src" / "kac_controller" / "config" / f"{args.task}.yaml"
    values = params_file_values(params_file)
    values.pop("task", None), values.pop("controller", None)
    inproc, stepping, whole, overhead = [], {e: [] for e in args.executor}, {e: [] for e in args.executor}, []
    cpu_ms = {e: {name: [] for name in PROCESSES} for e in args.executor}
    same = True
    # the first episode in a process pays for imports and first calls (about 0.7 s): not a rate
    run_episode(args.task, args.controller, 10, seed=1, values=values)
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            t0 = time.perf_counter()
            ep = run_episode(args.task, args.controller, args.steps, seed=1, values=values)
            inproc.append(args.steps / (time.perf_counter() - t0))
            for executor in args.executor:
                spec = RunSpec(task=args.task, controller=args.controller, episodes=1,
                               steps=args.steps, seed=1, out_dir=Path(tmp) / f"{executor}_{rep}",
                               agent_params_file=params_file,
                               agent_params={"executor": executor}, plant_params={"executor": executor})
                seconds, windows, sampler = [], [], CpuSampler()
                t0 = time.perf_counter()
                try:
                    [bag] = run(spec, progress=False, on_started=sampler.start,
                                step_seconds=seconds, step_windows=windows)
                finally:
                    sampler.stop()
                total = time.perf_counter() - t0
                stepping[executor].append(args.steps / seconds[0])  # first to last message recorded
                for name in PROCESSES:
                    cpu_ms[executor][name].append(sampler.cpu_s(name, *windows[0]) / args.steps * 1e3)
                whole[executor].append(args.steps / total)
                overhead.append(total - seconds[0])
                ros_ep = analysis.load_episode(bag, with_profiles=False)
                same = same and all(np.array_equal(ros_ep[k], ep[k], equal_nan=True)
                                    for k in ("reward", "action_applied", "td_error"))
                print(f"run {rep + 1}/{args.repeats} {executor}: {stepping[executor][-1]:,.0f} steps/s",
                      file=sys.stderr, flush=True)
    print(f"\n## Throughput ({args.steps}-step lockstep {args.task} episode, {args.controller}; "
          f"median [min-max] of {args.repeats} runs)\n")
    print("| loop | steps/s |\n|---|---|")
    print(f"| in-process, no ROS | {_spread(inproc)} |")
    for executor in args.executor:
        print(f"| ROS 2, {executor} executor: plant + agent + recorder processes over DDS, MCAP "
              f"recording, stepping only | {_spread(stepping[executor])} |")
        print(f"| the same, start-up and shutdown of the three processes included | "
              f"{_spread(whole[executor])} |")
    print(f"\nstart-up + shutdown of a run: {np.nanmedian(overhead):.1f} s (median)")
    print("\n## CPU per step of each process while stepping (ms; median [min-max]; from /proc)\n")
    print("| executor | " + " | ".join(PROCESSES) + " | plant + agent | wall time per step |")
    print("|---" * (len(PROCESSES) + 3) + "|")
    for executor in args.executor:
        pair = [p + a for p, a in zip(cpu_ms[executor]["plant"], cpu_ms[executor]["agent"])]
        wall = [1e3 / r for r in stepping[executor]]
        cells = [_spread(cpu_ms[executor][name], ".3f") for name in PROCESSES]
        print(f"| {executor} | " + " | ".join(cells) + f" | {_spread(pair, '.3f')} | "
              f"{_spread(wall, '.3f')} |")
    print("\nThe plant and agent alternate in lockstep, but each also runs Fast DDS threads "
          "(shared-memory receive, event queue) while the other computes, so their sum can exceed "
          "the wall time per step. The recorder runs alongside on the second core.")
    print(f"\nROS runs and in-process run identical rewards, actions and TD errors at every "
          f"step: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
