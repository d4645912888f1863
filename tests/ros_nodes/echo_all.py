#!/usr/bin/env python3
"""Echo every kac_msgs message type from /in/<Type> to /out/<Type>, and answer the
ResetEpisode service on /echo/reset (episode = seed + 1). A test peer in its own process."""
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from kac_msgs import msg as kac
from kac_msgs.srv import ResetEpisode

TYPES = [kac.TunnelState, kac.JetFanCommand, kac.CrawlerState, kac.MotorCommand, kac.LearnerStatus]


class Echo(Node):
    def __init__(self):
        super().__init__("kac_echo")
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pubs = {}
        for t in TYPES:
            name = t.__name__
            self._pubs[name] = self.create_publisher(t, f"/out/{name}", qos)
            self.create_subscription(t, f"/in/{name}", lambda m, n=name: self._pubs[n].publish(m), qos)
        self.create_service(ResetEpisode, "/echo/reset", self._reset)
        self.get_logger().info("echo ready")

    def _reset(self, request, response):
        response.success = True
        response.message = f"seed {request.seed}"
        response.episode = request.seed + 1
        return response


def main():
    rclpy.init()
    node = Echo()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
