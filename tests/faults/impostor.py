"""An impostor on a run's domain (a process of its own): for every plant state it sees on the
crawler's state topic it publishes a copy, same episode and step, with the displacement
tripled (plus 1 cm), as a participant that joined mid-episode would. Prints "matched" once its
publisher is matched with two subscriptions (the agent's and the recorder's), then "sent N"
every 100 copies. Ends on SIGTERM."""
import copy
import signal
import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from kac_msgs.msg import CrawlerState

TOPIC = "/crawler/state"


def main() -> int:
    rclpy.init()
    node = rclpy.create_node("impostor")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(CrawlerState, TOPIC, qos)
    sent = [0]

    def on_state(msg):
        if msg.header.frame_id != "impostor":      # a plant's state, not one of its copies
            fake = copy.deepcopy(msg)
            fake.header.frame_id = "impostor"
            fake.displacement = 3.0 * msg.displacement + 0.01
            pub.publish(fake)
            sent[0] += 1
            if sent[0] % 100 == 0:
                print(f"sent {sent[0]}", flush=True)
    node.create_subscription(CrawlerState, TOPIC, on_state, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    said = False
    while rclpy.ok():
        try:
            executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001 - shut down by the signal
            break
        if not said and pub.get_subscription_count() >= 2:
            print("matched", flush=True)
            said = True
    return 0


if __name__ == "__main__":
    sys.exit(main())
