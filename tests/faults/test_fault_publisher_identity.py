"""Fault injection, a participant that sends well-formed messages of the run's own episode and
step: the agent takes states only from the publisher that was the plant at the reset, the plant
commands only from the publisher that was the agent. Real node processes on their default
executor; the test process plays the other side and the impostor (a second publisher on the
same topic, joined after the reset, as a participant joining mid-episode would)."""
import os
import re
import signal
import subprocess
import threading
import time

import pytest

from ros_helpers import (call_service, new_domain_id, read_until, require_ros, ros2_command,
                         ros_env, spawn, stop, wait_for)

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.msg import JetFanCommand, LearnerStatus, TunnelState  # noqa: E402
from kac_msgs.srv import ResetEpisode  # noqa: E402

CELLS = 6
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _state(step, co_peak=24.0):
    msg = TunnelState(episode=1, step=step, co=[co_peak] * CELLS,
                      cell_position=[50.0 * i for i in range(CELLS)], co_peak=co_peak,
                      pollutant_source=[0.5] * CELLS, energy=7.5, air_velocity=2.0,
                      jet_fans_running=15, jet_fans_installed=32)
    msg.header.stamp.sec = step
    return msg


class Side:
    """The test process: one node for the honest side, one for the impostor."""

    def __init__(self, domain):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("identity_peer", context=self.ctx)
        self.rogue_node = rclpy.create_node("identity_rogue", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.rogue_node)

    def spin(self):
        self.executor.spin_once(timeout_sec=0.02)

    def wait(self, predicate, what, timeout=60.0):
        wait_for(predicate, timeout, spin=self.spin, what=what)

    def reset(self, service):
        client = self.node.create_client(ResetEpisode, service)
        reply = call_service(client, ResetEpisode.Request(seed=5), self.spin)
        assert reply.success, reply.message
        return reply

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rogue_node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def agent():
    domain = new_domain_id()
    cmd = ros2_command() + ["run", "kac_controller", "agent", "--ros-args", "-p",
                            f"plant_cells:={CELLS}"]
    proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    assert "kernel_ac_main on tunnel" in read_until(proc, "kernel_ac_main on tunnel", 60)
    side = Side(domain)
    yield side
    side.close()
    stop(proc)


def test_an_impostors_states_of_the_plants_own_episode_are_rejected_and_never_acted_on(agent):
    """A second publisher on the state topic sends, for every step, a copy of the plant's state
    with the CO tripled. The agent answers each step exactly once (a taken copy would have been
    acted on, or answered again as a repeat), and counts every copy as rejected."""
    side = agent
    plant = side.node.create_publisher(TunnelState, "/tunnel/state", QOS)
    commands, statuses = [], []
    side.node.create_subscription(JetFanCommand, "/tunnel/jet_fan_command", commands.append, QOS)
    side.node.create_subscription(LearnerStatus, "/agent/status", statuses.append, QOS)
    side.wait(lambda: plant.get_subscription_count() > 0
              and side.node.count_publishers("/agent/status") > 0, "the agent")
    side.reset("/kac_agent/reset")
    rogue = side.rogue_node.create_publisher(TunnelState, "/tunnel/state", QOS)
    side.wait(lambda: rogue.get_subscription_count() > 0, "the agent to match the impostor")
    steps, copies = 8, 0
    for step in range(steps):
        if step > 0:                  # the plant's step 0 comes first: the pin is the plant's
            rogue.publish(_state(step, co_peak=72.0))
            copies += 1
        plant.publish(_state(step))
        side.wait(lambda: any(c.step == step for c in commands)
                  and any(s.step == step for s in statuses), f"the answer to step {step}")
    # every copy was sent before the plant's state it copies; keep stepping until the agent
    # has counted them all (bounded), then no step may have had two answers
    step = steps
    while True:
        plant.publish(_state(step))
        side.wait(lambda: any(s.step == step for s in statuses), f"the answer to step {step}")
        if statuses[-1].states_rejected >= copies or step >= steps + 50:
            break
        step += 1
    assert statuses[-1].states_rejected == copies
    per_step = [c.step for c in commands]
    assert sorted(per_step) == list(range(step + 1)), "a step answered twice or not at all"


@pytest.fixture
def plant():
    domain = new_domain_id()
    proc = spawn(ros2_command() + ["run", "tunnel_sim", "tunnel_sim", "--ros-args", "-p",
                                   "republish_period:=0.1", "-p", "command_timeout:=0.0"],
                 domain)
    side = Side(domain)
    yield side
    side.close()
    stop(proc)


def test_an_impostors_commands_for_the_awaited_step_are_rejected_and_the_agents_taken(plant):
    """A second publisher on the command topic answers the awaited step first, with other
    fans. The plant counts it as rejected (its republished state says so) and steps with the
    agent's command."""
    side = plant
    states = []
    side.node.create_subscription(TunnelState, "/tunnel/state", states.append, QOS)
    agent = side.node.create_publisher(JetFanCommand, "/tunnel/jet_fan_command", QOS)
    side.wait(lambda: agent.get_subscription_count() > 0
              and side.node.count_publishers("/tunnel/state") > 0, "the plant")
    episode = side.reset("/tunnel_sim/reset").episode
    rogue = side.rogue_node.create_publisher(JetFanCommand, "/tunnel/jet_fan_command", QOS)
    side.wait(lambda: rogue.get_subscription_count() > 0, "the plant to match the impostor")
    side.wait(lambda: any(s.episode == episode for s in states), "the state of step 0")
    del states[:]                               # from here on: this episode's states only
    side.wait(lambda: states, "a republished state of step 0")
    assert all(s.episode == episode for s in states)
    ours, theirs = 4.0, 28.0
    for step in range(3):
        rejected = max(s.commands_rejected for s in states)
        rogue.publish(JetFanCommand(step=step, fan_count=theirs))
        # the plant republishes the awaited state every 0.1 s: it says the command was refused
        # (a plant that took it would have stepped instead)
        side.wait(lambda: any(s.step > step for s in states)
                  or any(s.step == step and s.commands_rejected > rejected for s in states),
                  f"the plant's answer to the impostor at step {step}")
        assert not any(s.step > step for s in states), \
            f"the plant stepped on the impostor's command at step {step}"
        agent.publish(JetFanCommand(step=step, fan_count=ours))
        side.wait(lambda: any(s.step == step + 1 for s in states), f"step {step + 1}")
        after = next(s for s in states if s.step == step + 1)
        assert after.jet_fans_commanded == int(ours)
        assert after.commands_rejected == rejected + 1


def test_an_impostor_joining_an_orchestrated_run_is_recorded_apart_and_never_learned_from(tmp_path):
    """The issue's reproduction: an orchestrated crawler run; once it steps, another process
    copies every plant state (its episode and step, displacement tripled) onto the state topic.
    The run completes; the agent rejected the copies (its status counts them) and answered
    each step with one command; the bag holds the copies on the impostor's own channel, and
    the analysis keeps the plant's complete episode and says what it dropped."""
    from pathlib import Path
    from kac_tools.reports import analysis
    from kac_tools.bags.bag import read_bag
    from kac_tools.runs.orchestrate import RunSpec, run
    from ros_helpers import spawn_python

    domain = new_domain_id()
    out = tmp_path / "run"
    steps = 600
    # no fail-safe and a long no-progress limit: the plant is held while the impostor joins
    spec = RunSpec(task="crawler", controller="kernel_ac_main", episodes=1, steps=steps,
                   seed=3, out_dir=out, domain_id=domain, command_timeout_s=0.0,
                   step_timeout_s=300.0)
    impostor = {}

    def recorded_states():
        try:
            lines = (out / "logs" / "recorder.log").read_text().splitlines()
        except OSError:
            return 0
        found = [int(m.group(1)) for line in lines if line.startswith("progress")
                 for m in [re.search(r"/crawler/state=(\d+)", line)] if m]
        return found[-1] if found else 0

    def join_once_stepping(pids):
        # in the middle of the episode, after the graph check (which would refuse it): the
        # plant is held (SIGSTOP) until the impostor is matched with the agent and recorder
        def wait_and_join():
            deadline = time.monotonic() + 300
            while recorded_states() < 50 and time.monotonic() < deadline:
                time.sleep(0.05)
            os.killpg(pids["plant"], signal.SIGSTOP)
            try:
                proc = impostor["proc"] = spawn_python(
                    Path(__file__).with_name("impostor.py"), [], domain)
                impostor["said"] = read_until(proc, "matched", 120)
            finally:
                os.killpg(pids["plant"], signal.SIGCONT)
        threading.Thread(target=wait_and_join, daemon=True).start()

    try:
        run(spec, progress=False, on_started=join_once_stepping)
    finally:
        if "proc" in impostor:
            stop(impostor["proc"])
    said = impostor.get("said", "")
    assert "matched" in said, said
    bag_dir = next(p for p in out.rglob("metadata.yaml")).parent
    bag = read_bag(bag_dir)
    # a sender is its GID; its node is named on the channels recorded once the graph knew it
    states = bag.topic("/crawler/state")
    node_of = {m.publisher_gid: m.publisher_node for m in states if m.publisher_node}
    plant_gids = {g for g, n in node_of.items() if n == "/crawler_sim"}
    copies = [m for m in states if node_of.get(m.publisher_gid) == "/impostor"]
    assert copies, "the impostor sent nothing during the episode: the scenario did not happen"
    statuses = bag.topic("/agent/status")
    assert max(m.message.states_rejected for m in statuses) > 0
    # never acted on: every status's reward is the plant's displacement (x reward_per_m 100),
    # never a copy's (3 x displacement + 1 cm)
    displacement = {m.message.step: m.message.displacement for m in states
                    if m.publisher_gid in plant_gids}
    for m in statuses:
        if m.message.step > 0 and m.message.reward == m.message.reward:   # NaN: no transition
            assert m.message.reward == pytest.approx(100.0 * displacement[m.message.step])
    commands = [m.message for m in bag.topic("/crawler/motor_command")]
    per_step = {}
    for c in commands:
        per_step.setdefault(c.step, set()).add(tuple(c.direction))
    assert sorted(per_step) == list(range(steps + 1)) or sorted(per_step) == list(range(steps))
    assert all(len(v) == 1 for v in per_step.values()), "a step had two different commands"
    with pytest.warns(analysis.PartialBagWarning, match="from other publishers than crawler_sim"):
        ep = analysis.load_episode(bag_dir)
    assert len(ep["step"]) == steps + 1 and not ep["partial"]
