"""Fault injection, bounded and counted inputs: a traffic CSV count too large for the plant is
refused at load with file:line, and commands for another step than the awaited one (stale or
future) are counted in the plant's state like rejected ones (real tunnel_sim / crawler_sim
processes)."""
import os
import signal
import subprocess

import pytest

from ros_helpers import new_domain_id, read_until, require_ros, ros2_command, ros_env, stop, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.msg import CrawlerState, JetFanCommand, MotorCommand, TunnelState  # noqa: E402
from tunnel_sim.traffic import TrafficCSVError, load_counts_csv  # noqa: E402


@pytest.mark.parametrize("count", ["5000000000", "100001"])
def test_csv_count_beyond_bound_is_refused_at_load_with_file_and_line(tmp_path, count):
    csv = tmp_path / "counts.csv"
    csv.write_text(f"step,car,bus,truck\n0,10,1,2\n1,{count},1,2\n")
    with pytest.raises(TrafficCSVError, match=r"counts\.csv:3: car count"):
        load_counts_csv(csv)
    cmd = ros2_command() + ["run", "tunnel_sim", "tunnel_sim", "--ros-args", "-p",
                            "traffic_mode:=csv", "-p", f"traffic_csv:={csv}"]
    # its own process group: a plant that wrongly starts is stopped with its `ros2` wrapper
    proc = subprocess.Popen(cmd, env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
    out = stdout + stderr
    assert proc.returncode == 1, out
    assert "counts.csv:3:" in stderr and "Traceback" not in out, out


def test_csv_count_at_bound_is_accepted(tmp_path):
    csv = tmp_path / "counts.csv"
    csv.write_text("step,car,bus,truck\n0,100000,0,0\n")
    assert load_counts_csv(csv).counts[0, 0] == 100000


class Commander:
    def __init__(self, domain, state_type, state_topic, command_type, command_topic):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("fault_commander", context=self.ctx)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.node.create_publisher(command_type, command_topic, qos)
        self.command_type = command_type
        self.states = []
        self.node.create_subscription(state_type, state_topic, self.states.append, qos)

    def spin(self):
        self.executor.spin_once(timeout_sec=0.05)

    def send(self, step, **fields):
        self.pub.publish(self.command_type(step=step, **fields))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


PLANTS = {
    "tunnel": (["tunnel_sim", "tunnel_sim"], TunnelState, "/tunnel/state", JetFanCommand,
               "/tunnel/jet_fan_command", dict(fan_count=10.0), dict(fan_count=float("nan"))),
    "crawler": (["crawler_sim", "crawler_sim"], CrawlerState, "/crawler/state", MotorCommand,
                "/crawler/motor_command", dict(direction=[1, -1]), dict(direction=[1])),
}


@pytest.mark.parametrize("task", sorted(PLANTS))
def test_stale_and_future_commands_are_counted_in_the_state(task):
    exe, state_type, state_topic, command_type, command_topic, good, bad = PLANTS[task]
    domain = new_domain_id()
    proc = subprocess.Popen(ros2_command() + ["run", *exe, "--ros-args", "-p", "command_timeout:=0.0"],
                            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    peer = Commander(domain, state_type, state_topic, command_type, command_topic)
    try:
        read_until(proc, "lockstep", 60)
        wait_for(lambda: peer.pub.get_subscription_count() > 0 and
                 any(s.step == 0 for s in peer.states), 60, spin=peer.spin, what="plant state 0")
        peer.send(7, **good)            # future: not the awaited step 0
        peer.send(0, **bad)             # invalid: rejected
        peer.send(0, **good)            # the awaited one: the plant steps to 1
        wait_for(lambda: any(s.step == 1 for s in peer.states), 30, spin=peer.spin, what="state 1")
        peer.send(0, **good)            # stale: step 0 is done
        peer.send(1, **good)            # awaited: the plant steps to 2
        wait_for(lambda: any(s.step == 2 for s in peer.states), 30, spin=peer.spin, what="state 2")
        s2 = [s for s in peer.states if s.step == 2][-1]
        assert (s2.commands_ignored, s2.commands_rejected) == (2, 1)
    finally:
        peer.close()
        stop(proc)
