"""Fault injection, foreign states on the state topic: a real agent process is fed the plant's
states by a peer, with foreign ones in between (a NaN state stamped with the next step, a
self-consistent state of the wrong geometry). The agent rejects and counts them before any
bookkeeping and still acts on the real state of every step."""
import math
import subprocess

import pytest

from ros_helpers import call_service, new_domain_id, read_until, require_ros, ros2_command, ros_env, stop, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.msg import JetFanCommand, LearnerStatus, TunnelState  # noqa: E402
from kac_msgs.srv import ResetEpisode  # noqa: E402

CELLS = 6


def _state(step, cells=CELLS, co_peak=24.0, episode=1):
    msg = TunnelState(episode=episode, step=step, co=[co_peak] * cells,
                      cell_position=[50.0 * i for i in range(cells)], co_peak=co_peak,
                      pollutant_source=[0.5] * cells, energy=7.5, air_velocity=2.0,
                      jet_fans_running=15, jet_fans_installed=32)
    msg.header.stamp.sec = step
    return msg


class Peer:
    def __init__(self, domain):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("fault_peer", context=self.ctx)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.node.create_publisher(TunnelState, "/tunnel/state", qos)
        self.commands, self.statuses = [], []
        self.node.create_subscription(JetFanCommand, "/tunnel/jet_fan_command", self.commands.append, qos)
        self.node.create_subscription(LearnerStatus, "/agent/status", self.statuses.append, qos)

    def spin(self):
        self.executor.spin_once(timeout_sec=0.05)

    def reset(self):
        client = self.node.create_client(ResetEpisode, "/kac_agent/reset")
        reply = call_service(client, ResetEpisode.Request(seed=5), self.spin)
        assert reply.success, reply.message

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(params=["plant_cells:=0", f"plant_cells:={CELLS}"])
def agent(request):
    domain = new_domain_id()
    cmd = ros2_command() + ["run", "kac_controller", "agent", "--ros-args", "-p", request.param]
    proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    assert "kernel_ac_main on tunnel" in read_until(proc, "kernel_ac_main on tunnel", 60)
    peer = Peer(domain)
    wait_for(lambda: peer.pub.get_subscription_count() > 0 and
             peer.node.count_publishers("/agent/status") > 0, 30, spin=peer.spin, what="agent")
    yield peer
    peer.close()
    stop(proc)


def test_foreign_states_are_rejected_before_bookkeeping(agent):
    peer = agent
    peer.reset()
    peer.pub.publish(_state(0))
    wait_for(lambda: len(peer.statuses) == 1, 20, spin=peer.spin, what="status 0")
    # a NaN state stamped with the step the plant publishes next, ahead of the real one
    rogue = _state(1)
    rogue.co_peak = math.nan
    peer.pub.publish(rogue)
    peer.pub.publish(_state(1, co_peak=30.0))      # the plant's real step 1
    wait_for(lambda: len(peer.statuses) == 2, 20, spin=peer.spin, what="status of real step 1")
    s1 = peer.statuses[1]
    assert s1.step == 1 and s1.states_rejected == 1
    assert s1.learning and math.isfinite(s1.reward)   # learned from the real 0 -> 1 transition
    # a self-consistent state of another geometry (3 cells instead of the plant's), then the
    # real step 2: the foreign one is rejected, the real one acted on
    peer.pub.publish(_state(2, cells=3))
    peer.pub.publish(_state(2, co_peak=20.0))
    wait_for(lambda: len(peer.statuses) == 3, 20, spin=peer.spin, what="status of real step 2")
    s2 = peer.statuses[2]
    assert s2.step == 2 and s2.states_rejected == 2 and s2.learning
    # the agent answered the real step 2 with a fresh command computed from it. The rejected
    # foreign state was answered first with the last command repeated (step 2 too), and the
    # commands arrive on their own topic, after the status or before it: wait for the fresh one
    wait_for(lambda: any(c.step == 2 and c.fan_count == s2.action_applied[0]
                         for c in peer.commands), 20, spin=peer.spin,
             what=f"a step-2 command of the status's action {s2.action_applied[0]}")
    assert [c for c in peer.commands if c.step == 2][-1].fan_count == s2.action_applied[0]


def test_valid_states_of_another_episode_are_rejected_counted_and_never_acted_on(agent):
    """After a reset the episode the plant started is the agent's: a well-formed state of
    episode 999, carrying the next step number, is rejected and counted, gets no command and
    no status, and the real state of that step is acted on and learned from."""
    peer = agent
    peer.reset()
    peer.pub.publish(_state(0))
    wait_for(lambda: len(peer.statuses) == 1, 20, spin=peer.spin, what="status 0")
    peer.pub.publish(_state(1, co_peak=31.0, episode=999))
    peer.pub.publish(_state(1, co_peak=30.0))       # the plant's real step 1
    wait_for(lambda: len(peer.statuses) == 2, 20, spin=peer.spin, what="status of real step 1")
    s1 = peer.statuses[1]
    assert s1.episode == 1 and s1.step == 1 and s1.states_rejected == 1 and s1.learning
    # one more real state: had the foreign state been acted on, a second step-1 status or
    # command from it would be in by now (they precede step 2's on their topics)
    peer.pub.publish(_state(2, co_peak=29.0))
    wait_for(lambda: len(peer.statuses) == 3, 20, spin=peer.spin, what="status of real step 2")
    assert [s.episode for s in peer.statuses] == [1, 1, 1]
    wait_for(lambda: any(c.step == 2 for c in peer.commands), 20, spin=peer.spin,
             what="the step-2 command")
    assert sum(c.step == 1 for c in peer.commands) == 1     # the real step's command only


def test_a_foreign_nan_state_ahead_of_the_plant_costs_no_step_and_the_plants_own_is_answered(agent):
    """A NaN state stamped with the awaited step, followed by the plant's valid one, gets no
    command of its own: the plant's step 1 runs on the fresh decision, not on a repeat. A bad
    state with no valid one after it (the plant's own) is answered with the last command once
    bad_state_grace has passed, so the plant keeps going."""
    peer = agent
    peer.reset()
    peer.pub.publish(_state(0))
    wait_for(lambda: len(peer.statuses) == 1, 20, spin=peer.spin, what="status 0")
    rogue = _state(1)
    rogue.co_peak = math.nan
    peer.pub.publish(rogue)
    peer.pub.publish(_state(1, co_peak=30.0))
    wait_for(lambda: len(peer.statuses) == 2, 20, spin=peer.spin, what="status of real step 1")
    wait_for(lambda: any(c.step == 1 for c in peer.commands), 20, spin=peer.spin,
             what="the step-1 command")
    bad = _state(2)
    bad.co_peak = math.nan
    peer.pub.publish(bad)                      # the plant's own bad state: nothing follows it
    wait_for(lambda: any(c.step == 2 for c in peer.commands), 30, spin=peer.spin,
             what="the repeated command for the plant's bad step 2")
    step1 = [c for c in peer.commands if c.step == 1]
    assert len(step1) == 1 and step1[0].fan_count == peer.statuses[1].action_applied[0]
    assert [c for c in peer.commands if c.step == 2][0].fan_count == step1[0].fan_count
    assert len(peer.statuses) == 2              # the repeat is no decision: no status
