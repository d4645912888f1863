#!/usr/bin/env python3
"""A scripted commander for the crawler_sim node tests (a separate process, own rclpy).

Answers every new CrawlerState (episode, step) with the next motor directions of a fixed
script, sending one deliberately invalid command first at ``--invalid-at``; after the last
step it calls the node's reset service with ``--reset-seed``, waits for the new episode's
step-0 state and writes everything it saw to ``--out`` (JSON), then exits 0.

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
    ap.add_argument("--timeout", type=float, default=60.0)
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
        if m.episode == 0 and m.step < args.steps:
            if m.step == args.invalid_at and first:
                bad = MotorCommand(step=m.step, direction=[1, 0])
                pub.publish(bad)
            cmd = MotorCommand(step=m.step, direction=list(ACTIONS[script[m.step % len(script)]]))
            cmd.header.stamp = m.header.stamp
            pub.publish(cmd)

    node.create_subscription(CrawlerState, "/crawler/state", on_state, qos)
    node.create_subscription(Clock, "/clock",
                             lambda c: clocks.append(c.clock.sec + 1e-9 * c.clock.nanosec),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    deadline = time.monotonic() + args.timeout
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)       # states may arrive meanwhile: re-answered
    ok = True
    while (0, args.steps) not in seen:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > deadline:
            ok = False
            break
    # a moment more: anything beyond max_steps would show up here
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    reply = None
    if ok and args.reset_seed is not None:
        client = node.create_client(ResetEpisode, "/crawler_sim/reset")
        if not client.wait_for_service(timeout_sec=20):
            ok = False
        else:
            fut = client.call_async(ResetEpisode.Request(seed=args.reset_seed))
            rclpy.spin_until_future_complete(node, fut, timeout_sec=20)
            r = fut.result()
            reply = None if r is None else {"success": r.success, "message": r.message,
                                            "episode": r.episode}
            while (1, 0) not in seen and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.05)
    with open(args.out, "w") as f:
        json.dump({"ok": ok, "states": sorted(seen.values(), key=lambda d: (d["episode"], d["step"])),
                   "duplicates": duplicates[0], "clocks": clocks, "reset_reply": reply}, f)
    node.destroy_node()
    rclpy.shutdown()
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
