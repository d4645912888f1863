"""Issue 5: the crawler_sim node over real DDS (separate processes, own ROS_DOMAIN_ID each).

Run through scripts/test.sh (it sources the built workspace); every process gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST from tests/ros_helpers.py.
"""
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros_helpers import (call_service, new_domain_id, read_until, require_ros, ros2_command, ros_env, spawn, stop,
                         wait_for)

pytestmark = pytest.mark.ros

try:  # the ROS imports fail only outside scripts/test.sh; then every test here fails (no skip)
    import rclpy
    import rclpy.executors
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rcl_interfaces.srv import DescribeParameters, SetParameters

    from kac_msgs.msg import CrawlerState, MotorCommand
    from kac_msgs.srv import ResetEpisode

    QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
except ImportError:
    rclpy = None

from crawler_sim import ACTIONS, CrawlerConfig, CrawlerPlant, optimal_gait  # noqa: E402


@pytest.fixture(autouse=True)
def _ros_environment():
    require_ros()       # a missing ROS environment is a failure, never a silent skip


HERE = Path(__file__).resolve().parent


def sim_cmd(*params: str) -> list:
    args = []
    for p in params:
        args += ["-p", p]
    return ros2_command() + ["run", "crawler_sim", "crawler_sim", "--ros-args", *args]


def test_lockstep_episode_with_scripted_commander(tmp_path):
    """The commander (own process) drives approach + 3 optimal cycles; the node's states equal
    the in-process plant step for step (noise on, same seed), nothing beyond max_steps, one
    invalid command counted, /clock at one step per sim second, reset starts episode 1."""
    gait = optimal_gait(CrawlerConfig())
    script = list(gait.approach) + list(gait.actions) * 3
    steps = len(script)
    domain = new_domain_id()
    out = tmp_path / "states.json"
    sim = spawn(sim_cmd(f"max_steps:={steps}", "seed:=5", "angle_noise_std:=0.01",
                        "command_timeout:=0.0"), domain)
    try:
        cmd = spawn([sys.executable, str(HERE / "crawler_commander.py"),
                     "--actions", ",".join(map(str, script)), "--steps", str(steps),
                     "--invalid-at", "3", "--reset-seed", "11", "--out", str(out)], domain)
        try:        # the commander bounds its own waits (120 s) and names what it awaited
            cmd.wait(timeout=180)
        except subprocess.TimeoutExpired:
            cmd.kill()
            cmd.wait()
            pytest.fail(f"crawler_commander hung for 180 s: {cmd.stdout.read()}")
        cmd_out = cmd.stdout.read()
        assert cmd.returncode == 0, f"crawler_commander exited {cmd.returncode}:\n{cmd_out}"
    finally:
        sim_out = stop(sim)
    assert "rejected command for step 3" in sim_out, sim_out
    data = json.loads(out.read_text())
    states = data["states"]
    ep0 = [s for s in states if s["episode"] == 0]
    ep1 = [s for s in states if s["episode"] == 1]
    assert [s["step"] for s in ep0] == list(range(steps + 1))         # nothing beyond max_steps

    plant = CrawlerPlant(CrawlerConfig(angle_noise_std=0.01), seed=5)
    ref = [plant.reset(5)] + [plant.step_index(a) for a in script]
    for s, r in zip(ep0, ref):
        assert s["joint_angle"] == list(r.joint_angle)
        assert s["joint_angle_normalized"] == list(r.joint_angle_normalized)
        assert s["body_position"] == r.body_position and s["displacement"] == r.displacement
        assert (s["tip_x"], s["tip_z"], s["tip_contact"]) == (r.tip_x, r.tip_z, r.tip_contact)
        assert s["plant_time"] == r.plant_time == s["stamp"] == float(r.step)
        assert not s["fail_safe"] and s["frame_id"] == "world"
        assert s["commands_rejected"] == (0 if r.step <= 3 else 1)
    # the gait through ROS earns the optimum over the replayed cycles
    k0 = len(gait.approach)
    mean = (ep0[-1]["body_position"] - ep0[k0]["body_position"]) / (3 * len(gait.actions))
    assert mean == pytest.approx(gait.speed, rel=1e-12)
    # /clock: whole sim seconds, never backwards, up to the last step
    clocks = data["clocks"]
    assert clocks == sorted(clocks) and max(clocks) == float(steps)
    assert all(c == int(c) for c in clocks)
    # reset: episode 1 at step 0, links horizontal, clock did not go back
    assert data["reset_reply"] == {"success": True, "episode": 1,
                                   "message": "episode 1 started with seed 11"}
    assert ep1 and ep1[0]["step"] == 0 and ep1[0]["body_position"] == 0.0
    assert ep1[0]["stamp"] == float(steps) and ep1[0]["plant_time"] == 0.0
    r0 = CrawlerPlant(CrawlerConfig(angle_noise_std=0.01), seed=0).reset(11)
    assert ep1[0]["joint_angle"] == list(r0.joint_angle)


@pytest.mark.parametrize("param,expect", [
    ("command_timeout:=-1.0", "command_timeout"),
    ("arm_levels:=1", "arm_levels"),
    ("angle_noise_std:=5.0", "angle_noise_std"),
    ("max_steps:=-3", "max_steps"),
    ("lockstep:=3", "lockstep"),
    ("initial_hand_angle:=0.05", "initial_hand_angle"),
    ("executor:=multi_threaded", "executor"),
])
def test_bad_parameter_exits_1_naming_it(param, expect):
    result = subprocess.run(sim_cmd(param), env=ros_env(new_domain_id()), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert expect in result.stderr, result.stderr


def test_config_yaml_is_accepted_and_matches_defaults():
    import yaml
    from crawler_sim.node import CrawlerAdapter
    from kac_ros_common.lockstep import parameter_specs
    path = HERE.parents[1] / "src" / "crawler_sim" / "config" / "crawler_sim.yaml"
    values = yaml.safe_load(path.read_text())["crawler_sim"]["ros__parameters"]
    node_specs, plant_specs = parameter_specs(CrawlerAdapter)
    specs = {s.name: s for s in node_specs + plant_specs}
    assert set(values) == set(specs)
    for k, v in values.items():
        assert v == specs[k].default, k
    # the node accepts the file as it is
    cmd = ros2_command() + ["run", "crawler_sim", "crawler_sim", "--ros-args",
                            "--params-file", str(path)]
    proc = spawn(cmd, new_domain_id())
    expected = "crawler plant (9x13 joint lattice), lockstep"
    out = read_until(proc, expected, timeout=120)  # a bad file would make it exit instead
    assert proc.poll() is None, out + stop(proc)
    stop(proc)
    assert expected in out, f"no start-up line {expected!r} within 120 s:\n{out}"


class _Peer:
    """The test process as a second DDS participant (commander / observer / param client)."""

    def __init__(self, domain):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("crawler_test_peer", context=self.ctx)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.states = []
        self.pub = None                 # created by the first send(): a commander appears
        self.node.create_subscription(CrawlerState, "/crawler/state", self.states.append, QOS)

    def spin(self):
        self.executor.spin_once(timeout_sec=0.02)

    def wait(self, pred, timeout, what):
        wait_for(pred, timeout, spin=self.spin, what=what)

    def call(self, client, request, timeout=60):
        """One service call; start-up and discovery may take many seconds on a loaded machine."""
        return call_service(client, request, self.spin, timeout)

    def _publisher(self):
        if self.pub is None:
            self.pub = self.node.create_publisher(MotorCommand, "/crawler/motor_command", QOS)
        self.wait(lambda: self.pub.get_subscription_count() > 0, 60, "the node's subscription")
        return self.pub

    def send(self, step, direction):
        """Publish one command, once our side has matched the node's subscription."""
        self._publisher().publish(MotorCommand(step=step, direction=list(direction)))

    def answer(self, step, direction, until, what, timeout=30):
        """Send the command for ``step`` and again every 0.25 s until ``until()``: the node's
        side of the match can lag ours, and a lost command would stall lockstep. In lockstep
        a repeat for a step already taken is stale and ignored, so this steps exactly once."""
        pub = self._publisher()
        last = [-1.0]

        def done():
            if until():
                return True
            if time.monotonic() - last[0] > 0.25:
                pub.publish(MotorCommand(step=step, direction=list(direction)))
                last[0] = time.monotonic()
            return False
        self.wait(done, timeout, what)

    def spin_for(self, seconds):
        """Spin for a wall-time window: only for checks that nothing happens in it."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            self.spin()

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def sim_and_peer(request):
    domain = new_domain_id()
    params = getattr(request, "param", [])
    sim = spawn(sim_cmd(*params), domain)
    peer = _Peer(domain)
    yield sim, peer
    peer.close()
    out = stop(sim)
    request.node.sim_output = out


@pytest.mark.parametrize("sim_and_peer", [["command_timeout:=1.0", "republish_period:=0.2"]],
                         indirect=True)
def test_lockstep_fail_safe_holds_motors_and_recovers(sim_and_peer):
    """Not armed without a commander; a silent commander gets held (fail-safe) steps; a valid
    command for the current step clears it. command_timeout is 1 s so that this test process,
    slowed by a loaded machine, still answers in time; every wait is for a state."""
    sim, peer = sim_and_peer
    peer.wait(lambda: any(s.step == 0 for s in peer.states), 60, "step-0 state")
    # No command publisher yet -> not armed: the node waits at step 0, republishing every 0.2 s
    # of its own clock. 8 copies of step 0 prove it waited more than 7 x 0.2 s = 1.4 s, past
    # the 1 s timeout, without a fail-safe step (that would have been a step-1 state first).
    peer.wait(lambda: len(peer.states) >= 8, 60, "8 republished step-0 states")
    assert {s.step for s in peer.states} == {0} and not any(s.fail_safe for s in peer.states)
    for k in range(3):
        peer.answer(k, ACTIONS[3], lambda: any(s.step == k + 1 for s in peer.states),
                    f"step {k + 1}")
    last = [s for s in peer.states if s.step == 3][0]
    # now silent: after 1 s a held step, flagged, joints and body unchanged
    peer.wait(lambda: any(s.step == 4 for s in peer.states), 60, "fail-safe step 4")
    held = [s for s in peer.states if s.step == 4][0]
    assert held.fail_safe and held.displacement == 0.0
    assert list(held.joint_angle) == list(last.joint_angle)
    assert held.body_position == last.body_position
    # A valid command for the current step clears it. The node may take another held step
    # before our command arrives (then that command is stale): answer the newest state until
    # a step follows that is not fail-safe - and it must be the one we answered.
    answered = []

    def recovered():
        ok = [s for s in peer.states if s.step >= 5 and not s.fail_safe]
        if ok:
            return True
        cur = max(s.step for s in peer.states)
        if not answered or answered[-1][0] != cur or time.monotonic() - answered[-1][1] > 0.25:
            peer.send(cur, ACTIONS[0])
            answered.append((cur, time.monotonic()))
        return False
    peer.wait(recovered, 30, "a step after the fail-safe that is not flagged")
    first_ok = [s for s in peer.states if s.step >= 5 and not s.fail_safe][0]
    assert first_ok.step - 1 in {a[0] for a in answered}, (first_ok.step, answered)
    assert all(s.fail_safe for s in peer.states if 4 <= s.step < first_ok.step)
    assert sim.poll() is None


@pytest.mark.parametrize("sim_and_peer", [["lockstep:=false", "real_time_factor:=20.0",
                                           "command_timeout:=0.0"]], indirect=True)
def test_free_running_holds_last_command_and_stops_at_max_steps(sim_and_peer):
    """Free-running at 20 steps per wall second: steps come without being answered, the last
    command is held, a runtime max_steps stops the episode, a reset starts the next one."""
    sim, peer = sim_and_peer
    peer.wait(lambda: len(peer.states) >= 3, 60, "free-running states")
    assert all(s.displacement == 0.0 and not s.fail_safe for s in peer.states)  # no command yet
    start = list(peer.states[0].joint_angle)
    # the one command (step field ignored when free-running), resent until a state shows it
    # (the node's side of the match may lag ours); from then on it is only held
    peer.answer(0, ACTIONS[0], lambda: list(peer.states[-1].joint_angle) != start,
                "the joints moving under (+1,+1)")
    cfg = CrawlerConfig()
    top = [cfg.arm_angle_max, cfg.hand_angle_max]
    peer.wait(lambda: list(peer.states[-1].joint_angle) == top, 30, "(+1,+1) held to the limits")
    setp = peer.node.create_client(SetParameters, "/crawler_sim/set_parameters")
    peer.wait(lambda: setp.wait_for_service(timeout_sec=0.05), 60, "service set_parameters")
    # A runtime max_steps ahead of the current step stops the episode exactly there. 60 steps
    # ahead is 3 s at 20 steps/s for one call to a discovered service; were the call later
    # than that, the failure below says so instead of blaming the node.
    stop_at = peer.states[-1].step + 60
    res = peer.call(setp, SetParameters.Request(parameters=[
        Parameter("max_steps", value=stop_at).to_parameter_msg()])).results[0]
    assert res.successful, res.reason
    assert peer.states[-1].step < stop_at, \
        f"set_parameters answered after step {peer.states[-1].step} >= max_steps {stop_at}"
    peer.wait(lambda: peer.states[-1].step >= stop_at, 30, "max_steps")
    peer.spin_for(0.5)                  # a step beyond it would come within 0.05 s
    # reset restarts the episode (its steps count from 0 again, so it runs to max_steps again);
    # its first state comes after every state of episode 0 (one writer, in order), so episode
    # 0 is complete here however late the node was
    client = peer.node.create_client(ResetEpisode, "/crawler_sim/reset")
    reply = peer.call(client, ResetEpisode.Request(seed=4))
    assert reply.success and reply.episode == 1
    peer.wait(lambda: any(s.episode == 1 and s.step >= 5 for s in peer.states), 30,
              "episode 1 running")
    assert max(s.step for s in peer.states if s.episode == 0) == stop_at   # stopped at max_steps
    stamps = [s.header.stamp.sec for s in peer.states]
    assert stamps == sorted(stamps)                            # sim time never goes back


def test_parameter_descriptors_and_runtime_validation(sim_and_peer):
    sim, peer = sim_and_peer
    describe = peer.node.create_client(DescribeParameters, "/crawler_sim/describe_parameters")
    reply = peer.call(describe, DescribeParameters.Request(
        names=["body_length", "arm_levels", "angle_noise_std", "command_timeout", "lockstep"]))
    d = {x.name: x for x in reply.descriptors}
    assert d["body_length"].read_only and d["body_length"].floating_point_range[0].to_value == 5.0
    assert d["arm_levels"].integer_range[0].from_value == 2
    assert not d["angle_noise_std"].read_only and "noise" in d["angle_noise_std"].description
    assert not d["command_timeout"].read_only and d["lockstep"].read_only
    setp = peer.node.create_client(SetParameters, "/crawler_sim/set_parameters")
    res = peer.call(setp, SetParameters.Request(parameters=[
        Parameter("angle_noise_std", value=3.0).to_parameter_msg()])).results[0]
    assert not res.successful and "angle_noise_std" in res.reason
    res = peer.call(setp, SetParameters.Request(parameters=[
        Parameter("body_length", value=0.3).to_parameter_msg()])).results[0]
    assert not res.successful
    res = peer.call(setp, SetParameters.Request(parameters=[
        Parameter("angle_noise_std", value=0.05).to_parameter_msg()])).results[0]
    assert res.successful, res.reason
    # invalid commands are counted and reported in the state. Step 0 is answered first (resent
    # until step 1 comes), so the node has matched our command writer both ways; the two
    # invalid commands and the answer to step 1 then arrive in order, none lost.
    peer.wait(lambda: len(peer.states) > 0, 60, "first state")
    peer.answer(0, ACTIONS[1], lambda: any(s.step == 1 for s in peer.states), "step 1")
    s1 = [s for s in peer.states if s.step == 1][0]
    assert s1.commands_rejected == 0 and not s1.fail_safe
    peer.send(1, [1, 1, 1])
    peer.send(1, [2, -1])
    peer.send(1, ACTIONS[1])
    peer.wait(lambda: any(s.step == 2 for s in peer.states), 60, "step 2")
    s2 = [s for s in peer.states if s.step == 2][0]
    assert s2.commands_rejected == 2 and not s2.fail_safe
    assert math.isfinite(s2.joint_angle[0])


@pytest.mark.parametrize("sim_and_peer", [["autostart:=false", "command_timeout:=1.0"]],
                         indirect=True)
def test_autostart_false_idles_until_reset(sim_and_peer):
    """With a commander present the node publishes nothing until a reset (no fail-safe steps
    while idle), then steps on commands. command_timeout is 1 s so that this test process,
    slowed by a loaded machine, still answers step 0 in time."""
    sim, peer = sim_and_peer
    client = peer.node.create_client(ResetEpisode, "/crawler_sim/reset")
    peer.wait(lambda: client.wait_for_service(timeout_sec=0.05), 60, "service /crawler_sim/reset")
    peer.pub = peer.node.create_publisher(MotorCommand, "/crawler/motor_command", QOS)
    peer.wait(lambda: peer.pub.get_subscription_count() > 0, 60, "the node's subscription")
    # A commander is present, yet nothing happens: a node armed while idle would take its
    # first fail-safe step 1 s after seeing us; watch for twice that (a check that nothing
    # happens can only watch a window; a late node can only make it miss, never fail).
    peer.spin_for(2.0)
    assert peer.states == []
    reply = peer.call(client, ResetEpisode.Request(seed=2))
    assert reply.success and reply.episode == 1
    peer.wait(lambda: any(s.episode == 1 and s.step == 0 for s in peer.states), 60, "step 0")
    peer.answer(0, ACTIONS[2], lambda: any(s.episode == 1 and s.step == 1 for s in peer.states),
                "step 1")
    s1 = [s for s in peer.states if s.episode == 1 and s.step == 1][0]
    assert not s1.fail_safe
