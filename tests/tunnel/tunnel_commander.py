#!/usr/bin/env python3
"""A scripted commander for the tunnel_sim node tests (a separate process, own rclpy).

Answers every new TunnelState of episode 0 with the next fan count of a fixed script (cycled).
At ``--invalid-at`` it first sends the invalid commands NaN, 2.5, -1 and 33 (each must be
rejected). With ``--silent-after K`` it stops answering after step K and just records states for
``--listen`` wall seconds (fail-safe test). After the last step (``--steps``) it calls the reset
service with ``--reset-seed`` and waits for the new episode's step-0 state. Everything it saw
goes to ``--out`` (JSON); exit 0 on success.

    tunnel_commander.py --fans 15,20,10 --steps 12 --invalid-at 3 --reset-seed 9 --out s.json
"""
import argparse
import json
import math
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from kac_msgs.msg import JetFanCommand, TunnelState
from kac_msgs.srv import ResetEpisode

INVALID = [math.nan, 2.5, -1.0, 33.0]


def state_dict(m, wall):
    return {"episode": m.episode, "step": m.step, "plant_time": m.plant_time,
            "stamp": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
            "frame_id": m.header.frame_id, "cell_position": list(m.cell_position),
            "co": list(m.co), "co_peak": m.co_peak, "pollutant_source": list(m.pollutant_source),
            "vehicle_class": list(m.vehicle_class), "vehicle_count": list(m.vehicle_count),
            "vehicle_speed": list(m.vehicle_speed), "air_velocity": m.air_velocity,
            "installed": m.jet_fans_installed, "commanded": m.jet_fans_commanded,
            "running": m.jet_fans_running, "started": m.jet_fans_started, "energy": m.energy,
            "fail_safe": m.fail_safe, "commands_rejected": m.commands_rejected, "wall": wall}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fans", required=True, help="comma-separated fan counts (cycled)")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--invalid-at", type=int, default=-1)
    ap.add_argument("--silent-after", type=int, default=-1)
    ap.add_argument("--listen", type=float, default=3.0)
    ap.add_argument("--reset-seed", type=int, default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    script = [float(a) for a in args.fans.split(",")]

    rclpy.init()
    node = rclpy.create_node("tunnel_commander")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JetFanCommand, "/tunnel/jet_fan_command", qos)
    seen = {}
    clocks = []
    silent = [False]

    def on_state(m):
        key = (m.episode, m.step)
        first = key not in seen
        if first:
            seen[key] = state_dict(m, time.monotonic())
        if silent[0] or m.episode != 0 or m.step >= args.steps:
            return
        if 0 <= args.silent_after < m.step:
            silent[0] = True
            return
        if m.step == args.invalid_at and first:
            for v in INVALID:
                pub.publish(JetFanCommand(step=m.step, fan_count=v))
        cmd = JetFanCommand(step=m.step, fan_count=script[m.step % len(script)])
        cmd.header.stamp = m.header.stamp
        pub.publish(cmd)

    node.create_subscription(TunnelState, "/tunnel/state", on_state, qos)
    node.create_subscription(Clock, "/clock",
                             lambda c: clocks.append(c.clock.sec + 1e-9 * c.clock.nanosec), qos)
    deadline = time.monotonic() + args.timeout
    ok = True
    if args.silent_after >= 0:
        while not silent[0] and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        end = time.monotonic() + args.listen
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        ok = silent[0]
    else:
        while (0, args.steps) not in seen:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                ok = False
                break
        # nothing beyond max_steps: listen a little longer
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    reply = None
    if ok and args.reset_seed is not None:
        cli = node.create_client(ResetEpisode, "/tunnel_sim/reset")
        if not cli.wait_for_service(timeout_sec=20):
            ok = False
        else:
            fut = cli.call_async(ResetEpisode.Request(seed=args.reset_seed))
            rclpy.spin_until_future_complete(node, fut, timeout_sec=20)
            r = fut.result()
            reply = {"success": r.success, "episode": r.episode, "message": r.message}
            while (1, 0) not in seen and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.05)
    with open(args.out, "w") as fh:
        json.dump({"states": sorted(seen.values(), key=lambda s: (s["episode"], s["step"])),
                   "clocks": clocks, "reset_reply": reply}, fh)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
