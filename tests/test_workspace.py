"""Issue 2: the workspace on real ROS 2 - every kac_msgs type crosses DDS between two processes
intact, and `ros2 run` finds executables and reports missing ones like ros2cli does."""
import math
import subprocess
import time

import pytest

from ros_helpers import NODES, call_service, new_domain_id, require_ros, ros2_command, ros_env, spawn_python, stop, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs import msg as kac  # noqa: E402
from kac_msgs.srv import ResetEpisode  # noqa: E402


def _filled_messages():
    """One message of each type with distinctive values in every field kind."""
    third = 1.0 / 3.0
    ts = kac.TunnelState(episode=2**40 + 3, step=4999, plant_time=299_940.0,
                         cell_position=[25.0 + 50.0 * i for i in range(66)],
                         co=[third * i for i in range(66)], co_peak=21.75,
                         pollutant_source=[1e-5 * i for i in range(66)],
                         vehicle_class=["car", "bus", "truck"], vehicle_count=[41, 2, 9],
                         vehicle_speed=[22.2, 19.4, 19.4], air_velocity=-0.625,
                         jet_fans_installed=32, jet_fans_commanded=17, jet_fans_running=16,
                         jet_fans_started=3, energy=8.45, fail_safe=True, commands_rejected=7)
    ts.header.stamp.sec, ts.header.stamp.nanosec, ts.header.frame_id = 4999, 5, "tunnel"
    fc = kac.JetFanCommand(step=4999, fan_count=14.0)
    fc.header.stamp.sec = 4999
    cs = kac.CrawlerState(episode=1, step=12, plant_time=12.0, joint_angle=[0.5236, -1.25],
                          joint_angle_normalized=[1.0, 0.125], body_position=0.875,
                          displacement=-0.0125, tip_x=0.2, tip_z=0.0, tip_contact=True,
                          fail_safe=False, commands_rejected=2**31)
    mc = kac.MotorCommand(step=12, direction=[1, -1])
    ls = kac.LearnerStatus(episode=1, step=12, controller="kernel_ac_main", reward=-0.46875,
                           td_error=math.inf, value=-1.5, state=[0.25, 0.5, 0.75],
                           action_sample=[13.37], action_applied=[13.0], critic_solve_time=4.2e-5,
                           window_fill=60, window_size=60, states_rejected=1, solve_failures=0,
                           learning=True)
    return [ts, fc, cs, mc, ls]


def _plain(value):
    if hasattr(value, "get_fields_and_field_types"):
        return {f: _plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [_plain(v) for v in (value.tolist() if hasattr(value, "tolist") else value)]
    return value


@pytest.fixture
def echo_peer():
    domain = new_domain_id()
    proc = spawn_python(NODES / "echo_all.py", [], domain)
    rclpy.init(domain_id=domain)
    node = rclpy.create_node("kac_workspace_test")
    yield node, proc
    node.destroy_node()
    rclpy.shutdown()
    stop(proc)


def test_every_message_type_crosses_dds_intact(echo_peer):
    node, proc = echo_peer
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    sent = _filled_messages()
    received = {}
    pubs = {}
    for msg in sent:
        name = type(msg).__name__
        pubs[name] = node.create_publisher(type(msg), f"/in/{name}", qos)
        node.create_subscription(type(msg), f"/out/{name}", lambda m, n=name: received.__setitem__(n, m), qos)
    spin = lambda: rclpy.spin_once(node, timeout_sec=0.05)  # noqa: E731
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
             and all(node.count_publishers(f"/out/{n}") > 0 for n in pubs),
             timeout=60, spin=spin, what="echo peer discovery (its start-up and both sides' topics)")
    # A match seen on our side can precede the peer's side by a moment, and a sample sent in
    # between is dropped (volatile): resend what has not come back yet, every half second.
    last_sent = [-1.0]

    def all_echoed() -> bool:
        if len(received) == len(sent):
            return True
        if time.monotonic() - last_sent[0] > 0.5:
            for msg in sent:
                if type(msg).__name__ not in received:
                    pubs[type(msg).__name__].publish(msg)
            last_sent[0] = time.monotonic()
        return False
    wait_for(all_echoed, timeout=60, spin=spin,
             what=f"echoed messages (sent {[type(m).__name__ for m in sent]})")
    for msg in sent:
        assert _plain(received[type(msg).__name__]) == _plain(msg), type(msg).__name__

    client = node.create_client(ResetEpisode, "/echo/reset")
    reply = call_service(client, ResetEpisode.Request(seed=2**63 + 11), spin)
    assert reply.success and reply.episode == 2**63 + 12 and reply.message == f"seed {2**63 + 11}"
    assert proc.poll() is None, "echo peer died"


def _ros2(args, timeout=120):
    return subprocess.run(ros2_command() + args, env=ros_env(new_domain_id()), capture_output=True,
                          text=True, timeout=timeout)


def test_ros2_run_reports_missing_package():
    result = _ros2(["run", "no_such_package_kac", "agent"])
    assert result.returncode == 1
    assert "Package 'no_such_package_kac' not found" in result.stderr


def test_ros2_run_reports_missing_executable():
    result = _ros2(["run", "kac_controller", "no_such_executable"])
    assert result.returncode == 1
    assert "No executable found" in result.stderr


def test_ros2_run_starts_the_agent_and_passes_ros_args():
    # A parameter outside its range must reach the node through `--ros-args -p` and make it exit 1
    # naming the parameter: proof that ros2 run found the executable and passed the arguments on.
    result = _ros2(["run", "kac_controller", "agent", "--ros-args", "-p", "controller:=no_such_controller"])
    assert result.returncode == 1, result.stdout + result.stderr
    assert "controller" in (result.stdout + result.stderr)
    assert "no_such_controller" in (result.stdout + result.stderr)
