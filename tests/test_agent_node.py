"""The agent node on its own over DDS: bad states are rejected and counted and never learned
from, runtime parameter changes are validated, and the learner state is saved and restored."""
import math
import subprocess
import time

import numpy as np
import pytest

from ros_helpers import call_service, new_domain_id, read_until, require_ros, ros2_command, ros_env, stop, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.msg import JetFanCommand, LearnerStatus, TunnelState  # noqa: E402
from kac_msgs.srv import ResetEpisode, SaveState  # noqa: E402
from kac_controller import factory  # noqa: E402
from kac_controller.interface import Observation  # noqa: E402
from kac_controller.persistence import save_controller_state  # noqa: E402


def _state(step, co_peak=24.0):
    cells = 4
    msg = TunnelState(episode=1, step=step, co=[co_peak] * cells, cell_position=[float(i) for i in range(cells)],
                      co_peak=co_peak, pollutant_source=[0.5] * cells, energy=7.5, air_velocity=2.0,
                      jet_fans_running=15, jet_fans_installed=32)
    msg.header.stamp.sec = step
    return msg


class Peer:
    def __init__(self, domain):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("agent_test_peer", context=self.ctx)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.node.create_publisher(TunnelState, "/tunnel/state", qos)
        self.commands, self.statuses = [], []
        self.command_sub = self.node.create_subscription(
            JetFanCommand, "/tunnel/jet_fan_command", self.commands.append, qos)
        self.status_sub = self.node.create_subscription(
            LearnerStatus, "/agent/status", self.statuses.append, qos)

    def matched(self) -> bool:
        """Our side of all three topics matched at DDS level (the agent's side of the plant
        topics is confirmed by a successful reset, see reset())."""
        return (self.pub.get_subscription_count() > 0 and self.command_sub.get_publisher_count() > 0
                and self.status_sub.get_publisher_count() > 0)

    def spin(self):
        self.executor.spin_once(timeout_sec=0.05)

    def call(self, srv_type, name, request):
        return call_service(self.node.create_client(srv_type, name), request, self.spin)

    def reset(self, seed, timeout=60):
        """The agent refuses a reset until its plant link (our state publisher, our command
        subscription) is matched on its side too; a caller retries, as the orchestrator does."""
        replies = []

        def accepted():
            replies.append(self.call(ResetEpisode, "/kac_agent/reset", ResetEpisode.Request(seed=seed)))
            if not replies[-1].success:
                time.sleep(0.1)
            return replies[-1].success

        class What:                  # read when wait_for fails: the last refusal then
            def __str__(self):
                return f"an accepted reset (last reply: {replies[-1].message if replies else None!r})"
        wait_for(accepted, timeout, spin=self.spin, what=What())
        return replies[-1]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def agent(tmp_path):
    procs = []

    def start(*params):
        domain = new_domain_id()
        cmd = ros2_command() + ["run", "kac_controller", "agent", "--ros-args", *sum((["-p", p] for p in params), [])]
        proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(proc)
        out = read_until(proc, "kernel_ac_main on tunnel", 120)
        assert "kernel_ac_main on tunnel" in out, f"no start-up line from the agent in 120 s:\n{out}"
        peer = Peer(domain)
        wait_for(peer.matched, 60, spin=peer.spin, what="the agent's topics matched")
        return proc, peer
    yield start
    for proc in procs:
        stop(proc)


def test_bad_states_are_rejected_counted_and_never_learned_from(agent):
    proc, peer = agent()
    try:
        reply = peer.reset(5)
        assert reply.success, reply.message
        peer.pub.publish(_state(0))
        wait_for(lambda: len(peer.statuses) == 1, 60, spin=peer.spin, what="status 0")
        bad = _state(1)
        bad.co_peak = math.nan
        peer.pub.publish(bad)                          # NaN: rejected, last command repeated
        wait_for(lambda: len(peer.commands) == 2, 60, spin=peer.spin, what="repeated command")
        assert peer.commands[1].step == 1 and peer.commands[1].fan_count == peer.commands[0].fan_count
        wrong = _state(2)
        wrong.co = [1.0, 2.0]                          # wrong size: rejected
        peer.pub.publish(wrong)
        peer.pub.publish(_state(3))
        peer.pub.publish(_state(4))
        wait_for(lambda: len(peer.statuses) == 3, 60, spin=peer.spin, what="statuses 3, 4")
        s3, s4 = peer.statuses[1], peer.statuses[2]
        assert (s3.step, s4.step) == (3, 4)
        assert s3.states_rejected == 2
        assert math.isnan(s3.reward) and not s3.learning   # 2 -> 3 spans a rejected state: no transition
        assert s4.learning and math.isfinite(s4.td_error) and s4.window_fill == 1
    finally:
        peer.close()


def test_runtime_parameters_are_validated(agent):
    proc, peer = agent()
    try:
        from rcl_interfaces.srv import SetParameters
        ok = peer.call(SetParameters, "/kac_agent/set_parameters", SetParameters.Request(
            parameters=[Parameter("actor.alpha", value=0.05).to_parameter_msg()]))
        assert ok.results[0].successful, ok.results[0].reason
        bad = peer.call(SetParameters, "/kac_agent/set_parameters", SetParameters.Request(
            parameters=[Parameter("actor.sigma_a", value=-1.0).to_parameter_msg()]))
        assert not bad.results[0].successful and "sigma_a" in bad.results[0].reason
        ro = peer.call(SetParameters, "/kac_agent/set_parameters", SetParameters.Request(
            parameters=[Parameter("critic.window", value=10).to_parameter_msg()]))
        assert not ro.results[0].successful   # structural: read-only
    finally:
        peer.close()


def test_a_value_owned_by_the_exploration_schedule_refuses_a_runtime_change(agent):
    """With the sigma_a schedule on, a runtime sigma_a would be overwritten within steps: the
    agent refuses it naming the schedule, and takes parameters nothing else owns."""
    proc, peer = agent("decision_period.sigma_start:=2.5", "decision_period.sigma_end:=1.0",
                       "decision_period.sigma_steps:=4000")
    try:
        from rcl_interfaces.srv import SetParameters
        owned = peer.call(SetParameters, "/kac_agent/set_parameters", SetParameters.Request(
            parameters=[Parameter("actor.sigma_a", value=0.5).to_parameter_msg()]))
        assert not owned.results[0].successful
        assert "owned by the exploration schedule" in owned.results[0].reason
        free = peer.call(SetParameters, "/kac_agent/set_parameters", SetParameters.Request(
            parameters=[Parameter("learning", value=True).to_parameter_msg(),
                        Parameter("explore", value=False).to_parameter_msg()]))
        assert all(r.successful for r in free.results), free.results
    finally:
        peer.close()


def test_learner_state_restored_at_start_and_saved_on_request_and_shutdown(agent, tmp_path):
    # a learner that has learned something (theta != 0)
    learned = factory.make_controller("kernel_ac_main", "tunnel", factory_defaults(), seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        learned.act(Observation(rng.random(2)))
        learned.observe(-rng.random(), Observation(rng.random(2)))
    assert np.any(learned.theta_ != 0)
    start_file = tmp_path / "learner.npz"
    save_controller_state(learned, start_file)
    proc, peer = agent(f"state_file:={start_file}", "restore_state:=true")
    try:
        reply = peer.call(SaveState, "/kac_agent/save_state", SaveState.Request(path=str(tmp_path / "copy.npz")))
        assert reply.success, reply.message
    finally:
        peer.close()
    with np.load(start_file) as a, np.load(tmp_path / "copy.npz") as b:
        assert set(a.files) == set(b.files)
        for key in a.files:
            assert np.array_equal(a[key], b[key]), key
    start_file.unlink()
    out = stop(proc, timeout=60)                      # Ctrl-C: saved on shutdown
    assert proc.returncode == 0, f"agent exited {proc.returncode} on Ctrl-C:\n{out}"
    assert start_file.exists()


def factory_defaults():
    return {s.name: s.default for s in factory.parameter_specs("kernel_ac_main", "tunnel")}
