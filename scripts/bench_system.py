#!/usr/bin/env python3
"""Steps per second of a lockstep episode: through ROS 2 (plant, agent and recorder
processes over DDS, with MCAP recording) and in one process without ROS, plus where a tunnel
step's time goes: our own code per call, and each process's CPU per step while stepping (from
/proc). Run after `. scripts/env.sh`:

    python scripts/bench_system.py [--steps 5000] [--repeats 3] [--executor events single_threaded]
    python scripts/bench_system.py --task gym --params-file src/kac_controller/config/gym_cartpole.yaml \
        --no-breakdown      # any task of kac_tools.tasks, with its agent parameter file

The tunnel runs also time a bare rclpy ping-pong of the same messages between two processes
(``--pingpong``, on by default for the tunnel): one sends a kac_msgs/JetFanCommand, the other
answers with a kac_msgs/TunnelState filled from a real plant step, with the nodes' QoS
(reliable, keep-all publishers, keep-last-10 reliable subscriptions) and executor, and nothing
else: no plant, no learner, no recorder. It runs interleaved with the lockstep runs, and the
table gives each executor's lockstep rate as a fraction of the ping-pong's. Every process that
starts ROS nodes runs on a ROS_DOMAIN_ID of its own (kac_tools.runs.orchestrate.reserve_domain) with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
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


PP_STATE_TOPIC, PP_COMMAND_TOPIC = "/kac_pingpong/state", "/kac_pingpong/command"
PP_CLOCK_TOPIC, PP_STATUS_TOPIC = "/kac_pingpong/clock", "/kac_pingpong/status"
# --pingpong-profile: the ping-pong with what the lockstep loop adds, one thing at a time
PP_VARIANTS = {
    "bare": (False, False),
    "+ /clock and LearnerStatus publications": (True, False),
    "+ a recorder-like reader of all four topics (raw takes, nothing written)": (True, True),
}


def pingpong_role(role: str, steps: int, executor_kind: str, extra: bool = False) -> int:
    """One side of the ping-pong (a child process; see the module docstring).

    ping (the agent's side): waits until both topics are matched, sends command 0, and answers
    every TunnelState k with the JetFanCommand for step k until it has ``steps`` answers; it
    prints the round trips per second between the first and the last answer. pong (the
    plant's side): answers every command k with the TunnelState of step k + 1. ``extra``: pong
    also publishes a rosgraph_msgs/Clock after each state and ping a kac_msgs/LearnerStatus
    after each command, as the plant and the agent do. sink: a reader of all four topics
    with the recorder's QoS (keep-all, reliable, raw messages), until it has seen ``steps``
    states."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock as ClockMsg

    from kac_msgs.msg import JetFanCommand, LearnerStatus, TunnelState
    from kac_ros_common.runtime import make_executor, publish_waiting
    from tunnel_sim.plant import TunnelPlant
    from tunnel_sim.ros_conversions import fill_state

    sub_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    rclpy.init()
    node = rclpy.create_node(f"kac_pingpong_{role}")
    log = node.get_logger()
    executor = make_executor(executor_kind)
    executor.add_node(node)
    done = {"n": 0, "t0": None, "t1": None, "stop": False}
    if role == "sink":
        rec_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE)

        def on_raw(data, topic=None):
            if topic == PP_STATE_TOPIC:
                done["n"] += 1
                if done["n"] >= steps:
                    done["stop"] = True
        for topic, cls in ((PP_STATE_TOPIC, TunnelState), (PP_COMMAND_TOPIC, JetFanCommand),
                           (PP_CLOCK_TOPIC, ClockMsg), (PP_STATUS_TOPIC, LearnerStatus)):
            node.create_subscription(cls, topic, lambda d, t=topic: on_raw(d, t), rec_qos,
                                     raw=True)
        print("ready", flush=True)
    elif role == "pong":
        plant = TunnelPlant(seed=1)
        result = plant.reset(1)
        for _ in range(50):
            result = plant.step(15)
        state = fill_state(TunnelState(), result, episode=1, stamp_ns=0, frame_id="tunnel",
                           fail_safe=False, commands_rejected=0)
        pub = node.create_publisher(TunnelState, PP_STATE_TOPIC, pub_qos)
        clock_pub = node.create_publisher(ClockMsg, PP_CLOCK_TOPIC, pub_qos) if extra else None
        clock = ClockMsg()

        def on_command(msg):             # the plant's answer: the next state
            state.step = msg.step + 1
            state.header.stamp.nanosec = int(msg.step % 1_000_000_000)
            publish_waiting(pub, state, log)
            if clock_pub is not None:
                clock.clock.sec = int(msg.step)
                publish_waiting(clock_pub, clock, log)
            if msg.step + 1 >= steps:
                done["stop"] = True
        # answer only once the state writer has matched the reader: a state published
        # earlier could be lost and stall the exchange
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        node.create_subscription(JetFanCommand, PP_COMMAND_TOPIC, on_command, sub_qos)
    else:
        command = JetFanCommand()
        pub = node.create_publisher(JetFanCommand, PP_COMMAND_TOPIC, pub_qos)
        status_pub = (node.create_publisher(LearnerStatus, PP_STATUS_TOPIC, pub_qos)
                      if extra else None)
        status = LearnerStatus()

        def on_state(msg):               # the agent's answer: the command for this step
            if msg.step != command.step + 1:
                return                   # a repeated answer to a re-sent command
            done["n"] += 1
            now = time.perf_counter()
            if done["t0"] is None:
                done["t0"] = now
            done["t1"] = now
            command.step = msg.step
            command.header.stamp = msg.header.stamp
            command.fan_count = float(msg.step % 33)
            done["last"] = time.monotonic()
            publish_waiting(pub, command, log)
            if status_pub is not None:
                status.step = msg.step
                publish_waiting(status_pub, status, log)
            if msg.step >= steps:
                done["stop"] = True
        node.create_subscription(TunnelState, PP_STATE_TOPIC, on_state, sub_qos)
        deadline = time.monotonic() + 60.0
        while (pub.get_subscription_count() < 1 or node.count_publishers(PP_STATE_TOPIC) < 1):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                print("nan", flush=True)
                return 1
        done["last"] = time.monotonic()
        done["resent"] = 0
        pub.publish(command)             # step 0 starts the exchange
    deadline = time.monotonic() + 600.0
    while not done["stop"] and time.monotonic() < deadline:
        try:
            executor.spin_once(timeout_sec=0.5)
        except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
            return 0                     # the sink, stopped by run_pingpong
        if role == "ping" and time.monotonic() - done["last"] > 1.0:
            done["last"] = time.monotonic()      # unanswered for 1 s: send it again
            done["resent"] += 1
            publish_waiting(pub, command, log)
    if role == "ping" and done["resent"]:
        print(f"ping-pong: {done['resent']} command(s) re-sent", file=sys.stderr)
    if role == "ping":
        rate = (done["n"] - 1) / (done["t1"] - done["t0"]) if done["n"] > 1 else math.nan
        print(f"{rate:.3f}", flush=True)
    else:                                # let the last sample reach the reader before leaving
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return 0


def run_pingpong(steps: int, executor_kind: str, extra: bool = False,
                 sink: bool = False) -> float:
    """Round trips per second of the ping-pong, both sides (and the sink) in child processes
    on a ROS_DOMAIN_ID held by this process for the duration."""
    import subprocess

    from kac_tools.runs.orchestrate import reserve_domain
    lease = reserve_domain()
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        cmd = [sys.executable, str(Path(__file__).resolve()), "--pingpong-role"]
        args = ["--steps", str(steps), "--executor", executor_kind] + (
            ["--pingpong-extra"] if extra else [])
        sink_proc = None
        if sink:                         # started first and ready, so it reads every message
            sink_proc = subprocess.Popen(cmd + ["sink"] + args, env=env, stdout=subprocess.PIPE,
                                         text=True)
            sink_proc.stdout.readline()
        pong = subprocess.Popen(cmd + ["pong"] + args, env=env, stdout=subprocess.DEVNULL)
        try:
            out = subprocess.run(cmd + ["ping"] + args, env=env, capture_output=True,
                                 text=True, timeout=900)
        finally:
            try:
                pong.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pong.terminate()
                pong.wait(timeout=10)
            if sink_proc is not None:        # it may have missed a message before matching
                try:
                    sink_proc.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    sink_proc.terminate()
                    sink_proc.wait(timeout=10)
        try:
            return float(out.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            print(f"ping-pong failed: {out.stderr.strip()[-500:]}", file=sys.stderr)
            return math.nan
    finally:
        lease.release()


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
    p.add_argument("--no-pingpong", action="store_true",
                   help="skip the bare rclpy ping-pong (it is the tunnel's messages)")
    p.add_argument("--pingpong-profile", action="store_true",
                   help="also run the ping-pong with what the loop adds, one thing at a time "
                        "(extra publications, a recorder-like reader), interleaved")
    p.add_argument("--pingpong-role", choices=("ping", "pong", "sink"), help=argparse.SUPPRESS)
    p.add_argument("--pingpong-extra", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.pingpong_role:
        return pingpong_role(args.pingpong_role, args.steps, args.executor[0],
                             args.pingpong_extra)
    # the ping-pong exchanges the tunnel's messages: a reference for runs of that plant only
    from kac_tools import tasks
    pingpong = (tasks.get(args.task).state_type == "kac_msgs/msg/TunnelState"
                and not args.no_pingpong)

    from kac_tools.reports import analysis
    from kac_tools.runs.inprocess import params_file_values, run_episode
    from kac_tools.runs.orchestrate import ROOT, RunSpec, run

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
    pp_rate = {e: [] for e in args.executor}
    pp_profile = {(e, v): [] for e in args.executor for v in PP_VARIANTS}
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
                if pingpong:
                    pp_rate[executor].append(run_pingpong(args.steps, executor))
                    print(f"run {rep + 1}/{args.repeats} {executor} ping-pong: "
                          f"{pp_rate[executor][-1]:,.0f} round trips/s", file=sys.stderr, flush=True)
                if pingpong and args.pingpong_profile:
                    pp_profile[executor, "bare"].append(pp_rate[executor][-1])
                    for variant, (extra, sink) in list(PP_VARIANTS.items())[1:]:
                        pp_profile[executor, variant].append(
                            run_pingpong(args.steps, executor, extra, sink))
                        print(f"run {rep + 1}/{args.repeats} {executor} ping-pong {variant}: "
                              f"{pp_profile[executor, variant][-1]:,.0f} round trips/s",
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
    if pingpong:
        for executor in args.executor:
            ratio = [a / b for a, b in zip(stepping[executor], pp_rate[executor])]
            print(f"| bare rclpy ping-pong, {executor} executor: TunnelState out, JetFanCommand "
                  f"back, two processes, same QoS, no plant, learner or recorder | "
                  f"{_spread(pp_rate[executor])} |")
            print(f"| lockstep loop / ping-pong, {executor} (run by run) | "
                  f"{_spread(ratio, '.2f')} |")
    if pingpong and args.pingpong_profile:
        print("\n## Where the loop's step goes beyond the ping-pong (us per step, median of "
              "the interleaved runs; each line adds one thing)\n")
        print("| executor | variant | us per round trip / step | added |\n|---|---|---|---|")
        for executor in args.executor:
            prev = None
            rows = [(v, pp_profile[executor, v]) for v in PP_VARIANTS]
            rows.append(("the lockstep loop: + plant, learner, recorder writing MCAP",
                         stepping[executor]))
            for variant, rates in rows:
                us = 1e6 / np.nanmedian(rates) if rates else math.nan
                added = "" if prev is None else f"{us - prev:+.0f}"
                print(f"| {executor} | {variant} | {us:.0f} | {added} |")
                prev = us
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
