#!/usr/bin/env python3
"""A scripted commander for the crawler_sim node tests (a separate process, own rclpy).

Answers every CrawlerState (episode, step) of episode 0 with the next motor directions of a
fixed script (again when republished), sending one deliberately invalid command first at
``--invalid-at``. It waits for the state and the /clock of the last step (``--steps``; that
state is answered too, so a node that ignored max_steps would step beyond it), calls the node's
reset service with ``--reset-seed``, waits for the new episode's step-0 state and writes
everything it saw to ``--out`` (JSON), then exits 0. Every wait is for an event, bounded by
``--timeout`` wall seconds in all; on a timeout it says on stderr what it was waiting for and
exits 2 (the JSON is written anyway).

    crawler_commander.py --actions 3,3,1,0 --steps 4 --reset-seed 9 --out states.json
"""
import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from kac_msgs.msg import CrawlerState, MotorCommand
from kac_msgs.srv import ResetEpisode

ACTIONS = [(1, 1), (1, -1), (-1, 1), (-1, -1)]


def state_dict(m):
    return {"episode": m.episode, "step": m.step, "plant_time": m.plant_time,
            "stamp": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
            "frame_id": m.header.frame_id,
            "joint_angle": list(m.joint_angle),
            "joint_angle_normalized": list(m.joint_angle_normalized),
            "body_position": m.body_position, "displacement": m.displacement, "tip_x": m.tip_x,
            "tip_z": m.tip_z, "tip_contact": m.tip_contact, "fail_safe": m.fail_safe,
            "commands_rejected": m.commands_rejected}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--actions", required=True, help="comma-separated indices into ACTIONS")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--invalid-at", type=int, default=-1)
    ap.add_argument("--reset-seed", type=int, default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--timeout", type=float, default=120.0,
                    help="wall seconds for everything (start-up, discovery, stepping, reset)")
    args = ap.parse_args()
    script = [int(a) for a in args.actions.split(",")]

    rclpy.init()
    node = rclpy.create_node("crawler_commander")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(MotorCommand, "/crawler/motor_command", qos)
    seen = {}          # (episode, step) -> state dict (first copy)
    duplicates = [0]
    clocks = []

    def on_state(m):
        key = (m.episode, m.step)
        first = key not in seen
        if first:
            seen[key] = state_dict(m)
        else:
            duplicates[0] += 1          # republished while the node awaits us: answer again
        if m.episode == 0 and m.step <= args.steps:      # the last step too: must be ignored
            if m.step == args.invalid_at and first:
                bad = MotorCommand(step=m.step, direction=[1, 0])
                pub.publish(bad)
            cmd = MotorCommand(step=m.step, direction=list(ACTIONS[script[m.step % len(script)]]))
            cmd.header.stamp = m.header.stamp
            pub.publish(cmd)

    node.create_subscription(CrawlerState, "/crawler/state", on_state, qos)
    # a best-effort reader of the node's reliable /clock writer (as `ros2 topic echo` would be)
    node.create_subscription(Clock, "/clock",
                             lambda c: clocks.append(c.clock.sec + 1e-9 * c.clock.nanosec),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    deadline = time.monotonic() + args.timeout
    failure = []

    def spin_until(pred, what) -> bool:
        while not pred():
            if time.monotonic() > deadline:
                failure.append(f"crawler_commander: timed out ({args.timeout} s in all) waiting "
                               f"for {what}; states seen: {sorted(seen)[-5:]} (last 5), "
                               f"{len(clocks)} clocks")
                return False
            rclpy.spin_once(node, timeout_sec=0.05)
        return True

    reply = None
    # states may arrive before the match: they are answered again when republished
    if spin_until(lambda: pub.get_subscription_count() > 0, "the node's command subscription") \
            and spin_until(lambda: (0, args.steps) in seen, f"the last state (0, {args.steps})") \
            and spin_until(lambda: float(args.steps) in clocks, f"the /clock of step {args.steps}"):
        # A node that ignored max_steps would answer our command for the last step at once with
        # a state beyond it; any such state is published (same writer, in order) before the
        # reset's step-0 state we wait for below, so it cannot go unseen. The short spin only
        # gives our command for the last step a head start on the reset request.
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
        if args.reset_seed is not None:
            client = node.create_client(ResetEpisode, "/crawler_sim/reset")
            if spin_until(lambda: client.wait_for_service(timeout_sec=0.1), "the reset service"):
                # sent again every 10 s while unanswered (a request right after discovery
                # can be lost); the plant answers a repeated reset without resetting twice
                futs, sent = [client.call_async(ResetEpisode.Request(seed=args.reset_seed))], [time.monotonic()]

                def answered():
                    if time.monotonic() - sent[0] > 10.0:
                        futs.append(client.call_async(ResetEpisode.Request(seed=args.reset_seed)))
                        sent[0] = time.monotonic()
                    return any(f.done() for f in futs)
                if spin_until(answered, "the reset reply"):
                    r = next(f for f in futs if f.done()).result()
                    reply = {"success": r.success, "message": r.message, "episode": r.episode}
                    spin_until(lambda: (1, 0) in seen, "state (1, 0) after the reset")
    ok = not failure
    with open(args.out, "w") as f:
        json.dump({"ok": ok, "states": sorted(seen.values(), key=lambda d: (d["episode"], d["step"])),
                   "duplicates": duplicates[0], "clocks": clocks, "reset_reply": reply}, f)
    node.destroy_node()
    rclpy.shutdown()
    if failure:
        print(failure[0], file=sys.stderr, flush=True)
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
