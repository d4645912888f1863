#!/usr/bin/env python3
"""A scripted commander for the tunnel_sim node tests (a separate process, own rclpy).

Answers every new TunnelState of episode 0 with the next fan count of a fixed script (cycled).
At ``--invalid-at`` it first sends the invalid commands NaN, 2.5, -1 and 33 (each must be
rejected). With ``--silent-after K`` it stops answering after step K and records states until
``--safe-steps`` states beyond the first unanswered one have come (fail-safe test). Otherwise it
waits for the state and the /clock of the last step (``--steps``; it answers that state too, so a
node that ignored max_steps would step beyond it), calls the reset service with ``--reset-seed``
and waits for the new episode's step-0 state. Every wait is for an event, bounded by
``--timeout`` wall seconds in all; on a timeout it says on stderr what it was waiting for and
exits 1. Everything it saw goes to ``--out`` (JSON), also on a failure; exit 0 on success.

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
    ap.add_argument("--safe-steps", type=int, default=3,
                    help="with --silent-after: states to record beyond the first unanswered one")
    ap.add_argument("--reset-seed", type=int, default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--timeout", type=float, default=120.0,
                    help="wall seconds for everything (start-up, discovery, stepping, reset)")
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
        if silent[0] or m.episode != 0 or m.step > args.steps:
            return
        if 0 <= args.silent_after < m.step:
            silent[0] = True
            return
        if m.step == args.invalid_at and first:
            for v in INVALID:
                pub.publish(JetFanCommand(step=m.step, fan_count=v))
        # answered again when republished (our first answer may predate the node's match);
        # the state of the last step is answered too: the node must ignore it (max_steps)
        cmd = JetFanCommand(step=m.step, fan_count=script[m.step % len(script)])
        cmd.header.stamp = m.header.stamp
        pub.publish(cmd)

    node.create_subscription(TunnelState, "/tunnel/state", on_state, qos)
    node.create_subscription(Clock, "/clock",
                             lambda c: clocks.append(c.clock.sec + 1e-9 * c.clock.nanosec), qos)
    deadline = time.monotonic() + args.timeout
    failure = []

    def spin_until(pred, what) -> bool:
        while not pred():
            if time.monotonic() > deadline:
                failure.append(f"tunnel_commander: timed out ({args.timeout} s in all) waiting "
                               f"for {what}; states seen: {sorted(seen)[-5:]} (last 5), "
                               f"{len(clocks)} clocks")
                return False
            rclpy.spin_once(node, timeout_sec=0.05)
        return True

    reply = None
    if args.silent_after >= 0:
        last = args.silent_after + 1 + args.safe_steps
        spin_until(lambda: (0, last) in seen,
                   f"state (0, {last}): {args.safe_steps} states after falling silent")
    elif spin_until(lambda: (0, args.steps) in seen, f"the last state (0, {args.steps})") and \
            spin_until(lambda: float(args.steps) in clocks, f"the /clock of step {args.steps}"):
        # A node that ignored max_steps would answer our command for the last step at once with
        # a state beyond it; any such state is published (same writer, in order) before the
        # reset's step-0 state we wait for below, so it cannot go unseen. The short spin only
        # gives our command for the last step a head start on the reset request.
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        if args.reset_seed is not None:
            cli = node.create_client(ResetEpisode, "/tunnel_sim/reset")
            if spin_until(lambda: cli.wait_for_service(timeout_sec=0.1), "the reset service"):
                # sent again every 10 s while unanswered (a request right after discovery
                # can be lost); the plant answers a repeated reset without resetting twice
                futs, sent = [cli.call_async(ResetEpisode.Request(seed=args.reset_seed))], [time.monotonic()]

                def answered():
                    if time.monotonic() - sent[0] > 10.0:
                        futs.append(cli.call_async(ResetEpisode.Request(seed=args.reset_seed)))
                        sent[0] = time.monotonic()
                    return any(f.done() for f in futs)
                if spin_until(answered, "the reset reply"):
                    r = next(f for f in futs if f.done()).result()
                    reply = {"success": r.success, "episode": r.episode, "message": r.message}
                    spin_until(lambda: (1, 0) in seen, "state (1, 0) after the reset")
    with open(args.out, "w") as fh:
        json.dump({"states": sorted(seen.values(), key=lambda s: (s["episode"], s["step"])),
                   "clocks": clocks, "reset_reply": reply}, fh)
    node.destroy_node()
    rclpy.try_shutdown()
    if failure:
        print(failure[0], file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
