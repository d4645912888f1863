"""The agent node: runs one controller online against a plant (filled in by the running-system
work; for now it validates its controller choice and idles)."""
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor

CONTROLLERS = ("kernel_ac_main", "kernel_ac_alternative", "kernel_ac_lstd", "nac_rls", "fixed",
               "threshold", "pi", "dqn")


class AgentNode(Node):
    def __init__(self):
        super().__init__("kac_agent")
        kind = self.declare_parameter(
            "controller", "kernel_ac_main",
            ParameterDescriptor(description=f"controller to run, one of {', '.join(CONTROLLERS)}",
                                read_only=True)).value
        if kind not in CONTROLLERS:
            raise ValueError(f"parameter 'controller' = {kind!r} is not one of {', '.join(CONTROLLERS)}")


def main(args=None):
    rclpy.init(args=args)
    try:
        node = AgentNode()
    except ValueError as exc:
        print(f"kac_agent: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
