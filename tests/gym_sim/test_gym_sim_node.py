"""The gym_sim node over real DDS (its own process, its own ROS_DOMAIN_ID per test, discovery on
localhost; tests/ros_helpers.py): CartPole-v1 driven by this process's commands reproduces
Gymnasium's own trajectory bit for bit across env episodes, the reset service starts env
episode 0 of the new seed, the fail-safe takes the safe action, and refusals (bad parameters,
unsupported spaces, an environment that raises) are one line and exit 1. Every wait is for an
event, bounded."""
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from gym_sim_reference import env_seed, gym_reference
from ros_helpers import (call_service, new_domain_id, own_lines, read_until, require_ros,
                         ros2_command, ros_env, spawn, stop, wait_for)

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
STEP_NS = 20_000_000          # CartPole-v1: 1 / render_fps = 0.02 s per step


@pytest.fixture(autouse=True)
def _ros_environment():
    require_ros()       # a missing ROS environment is a failure, never a silent skip


def node_cmd(*params: str, params_file: Path = None) -> list:
    args = ["--params-file", str(params_file)] if params_file else []
    for p in params:
        args += ["-p", p]
    return ros2_command() + ["run", "gym_sim", "gym_sim", "--ros-args", *args]


def envs_on_path() -> dict:
    """PYTHONPATH with this directory first: the node imports gym_sim_test_envs."""
    return {"PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}


class Peer:
    """The test process as a second participant: observer, commander, service client."""

    def __init__(self, domain):
        import rclpy
        import rclpy.executors
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from kac_msgs.msg import GymCommand, GymState
        self.rclpy, self.GymCommand = rclpy, GymCommand
        self.qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("gym_sim_test_peer", context=self.ctx)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.states = {}                 # (episode, step) -> first copy
        self.node.create_subscription(GymState, "/gym/state", self._on_state, self.qos)
        self.pub = None

    def _on_state(self, msg):
        self.states.setdefault((msg.episode, msg.step), msg)

    def spin(self):
        self.executor.spin_once(timeout_sec=0.02)

    def wait(self, pred, timeout, what):
        wait_for(pred, timeout, spin=self.spin, what=what)

    def publisher(self):
        if self.pub is None:
            self.pub = self.node.create_publisher(self.GymCommand, "/gym/command", self.qos)
        self.wait(lambda: self.pub.get_subscription_count() > 0, 60, "the node's subscription")
        return self.pub

    def answer(self, episode, step, action, timeout=30):
        """Send the command for ``step`` until state step + 1 arrives (again every 0.25 s: a
        lost command would stall lockstep; a repeat is stale and ignored by the node)."""
        pub = self.publisher()
        last = [-1.0]

        def done():
            if (episode, step + 1) in self.states:
                return True
            if time.monotonic() - last[0] > 0.25:
                pub.publish(self.GymCommand(step=step, action=[float(v) for v in action]))
                last[0] = time.monotonic()
            return False
        self.wait(done, timeout, f"state ({episode}, {step + 1})")

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def node_and_peer(request):
    params = getattr(request, "param", [])
    domain = new_domain_id()
    proc = spawn(node_cmd(*params), domain, **envs_on_path())
    peer = Peer(domain)
    yield proc, peer
    peer.close()
    stop(proc)


def assert_state_equals(msg, ref, step, episode=0):
    obs, reward, terminated, truncated, env_episode, env_step, env_return = ref
    assert (msg.episode, msg.step) == (episode, step)
    assert np.array_equal(np.asarray(msg.observation, np.float64), obs), (step, msg, ref)
    assert (msg.reward, msg.terminated, msg.truncated, msg.env_episode, msg.env_step,
            msg.env_return) == (reward, terminated, truncated, env_episode, env_step,
                                env_return), (step, msg, ref)
    assert msg.env_id == "CartPole-v1" and msg.header.frame_id == "world"


STEPS = 90


@pytest.mark.parametrize("node_and_peer", [["env_id:=CartPole-v1", "seed:=4",
                                            "command_timeout:=0.0"]], indirect=True)
def test_cartpole_through_ros_equals_gymnasium_bit_for_bit(node_and_peer):
    """Fixed actions through /gym/command, one invalid command on the way: every state on
    /gym/state equals Gymnasium's own trajectory (several terminations in one plant episode),
    its sim time is step x 0.02 s, the invalid command is counted; the reset service then
    starts env episode 0 of the new seed."""
    from kac_msgs.srv import ResetEpisode
    proc, peer = node_and_peer
    actions = np.random.default_rng(2).integers(0, 2, STEPS).tolist()
    peer.wait(lambda: (0, 0) in peer.states, 60, "the step-0 state")
    for k, a in enumerate(actions):
        if k == 10:                     # rejected and counted, the valid one follows in order
            peer.publisher().publish(peer.GymCommand(step=k, action=[0.5]))
        peer.answer(0, k, [a])
    reference = gym_reference("CartPole-v1", 4, actions)
    assert sum(r[2] for r in reference) >= 3, "the actions should end several env episodes"
    for k, ref in enumerate(reference):
        msg = peer.states[(0, k)]
        assert_state_equals(msg, ref, k)
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == k * STEP_NS
        assert msg.plant_time == k * 0.02
        assert msg.commands_rejected == (0 if k <= 10 else 1) and not msg.fail_safe
    client = peer.node.create_client(ResetEpisode, "/gym_sim/reset")
    reply = call_service(client, ResetEpisode.Request(seed=9), peer.spin)
    assert reply.success and reply.episode == 1, reply.message
    assert reply.message == (f"episode 1 started with seed 9 (CartPole-v1, env episode 0 reset "
                             f"with env seed {env_seed(9, 0)})")
    peer.wait(lambda: (1, 0) in peer.states, 60, "episode 1's step-0 state")
    assert_state_equals(peer.states[(1, 0)], gym_reference("CartPole-v1", 9, [])[0], 0,
                        episode=1)
    peer.answer(1, 0, [1])
    assert_state_equals(peer.states[(1, 1)], gym_reference("CartPole-v1", 9, [1])[1], 1,
                        episode=1)
    assert proc.poll() is None


@pytest.mark.parametrize("node_and_peer", [["env_id:=CartPole-v1", "seed:=2", "safe_action:=[1.0]",
                                            "command_timeout:=1.0"]], indirect=True)
def test_a_silent_commander_gets_the_given_safe_action(node_and_peer):
    """A commander is present but silent: after command_timeout the node steps with
    ``safe_action`` (a list parameter given on the command line), flagged fail_safe; the
    states are Gymnasium's for action 1."""
    proc, peer = node_and_peer
    peer.publisher()
    peer.wait(lambda: (0, 2) in peer.states, 60, "two fail-safe steps")
    reference = gym_reference("CartPole-v1", 2, [1, 1])
    for k in (0, 1, 2):
        assert_state_equals(peer.states[(0, k)], reference[k], k)
        assert peer.states[(0, k)].fail_safe == (k > 0)
    assert proc.poll() is None


def test_an_env_that_raises_in_step_stops_the_node_with_one_line():
    """gym_sim_test_envs:GymSimRaising-v0 raises at env step 3: the node exits 1 and says
    which env, which step and what it raised, in one line, without a traceback."""
    domain = new_domain_id()
    proc = spawn(node_cmd("env_id:=gym_sim_test_envs:GymSimRaising-v0", "command_timeout:=0.0"),
                 domain, **envs_on_path())
    peer = Peer(domain)
    try:
        def exited():
            if proc.poll() is not None:
                return True
            newest = max((s for e, s in peer.states if e == 0), default=None)
            if newest is not None and peer.pub is not None:
                peer.pub.publish(peer.GymCommand(step=newest, action=[1.0]))
            return False
        peer.wait(lambda: (0, 0) in peer.states, 60, "the step-0 state")
        peer.publisher()
        peer.wait(exited, 60, "the node's exit after the env raised")
    finally:
        peer.close()
        out = stop(proc)
    assert proc.returncode == 1, out
    lines = [line for line in out.splitlines() if "boom" in line]
    assert len(lines) == 1, out
    assert ("gym_sim failed: EnvFailure: env 'gym_sim_test_envs:GymSimRaising-v0' raised in "
            "step at step 3 (env episode 0, env step 3): RuntimeError: boom at env step 3") \
        in lines[0], out
    assert "Traceback" not in out and "Error occurred" not in out, out
    assert sorted(s for e, s in peer.states if e == 0) == [0, 1, 2]


def _refused(params, params_file=None):
    result = subprocess.run(node_cmd(*params, params_file=params_file),
                            env=ros_env(new_domain_id(), **envs_on_path()), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr, result.stdout + result.stderr
    return result.stderr


@pytest.mark.parametrize("params,expect", [
    (["env_id:=CartPol-v1"], "gym_sim: env_id 'CartPol-v1' is not a registered Gymnasium "
     "environment; nearest: CartPole-v1"),
    (["env_id:=gym_sim_test_envs:GymSimDict-v0"], "gym_sim: observation space "
     "Dict('x': Discrete(2)) of 'gym_sim_test_envs:GymSimDict-v0' is not supported: Box or "
     "Discrete"),
    (["safe_action:=[0.5]"], "gym_sim: safe_action [0.5] does not fit the action space of "
     "'CartPole-v1'"),
    (["env_kwargs:=nojson"], "env_kwargs"),
    (["env_id:=Pendulum-v1", "safe_action:=[3.0]"], "safe_action [3.0] does not fit"),
    (["max_episode_steps:=-1"], "max_episode_steps"),
    (["safe_action:=[1]"], "gym_sim: parameter 'safe_action'"),      # floats, as every float list
])
def test_bad_parameters_are_refused_in_one_line(params, expect):
    stderr = _refused(params)
    assert expect in stderr and len(own_lines(stderr.strip())) == 1, stderr


def test_an_env_that_raises_at_start_is_refused_in_one_line(tmp_path):
    path = tmp_path / "raising.yaml"
    path.write_text('gym_sim:\n  ros__parameters:\n'
                    '    env_id: "gym_sim_test_envs:GymSimRaising-v0"\n'
                    '    env_kwargs: \'{"raise_in_reset": true}\'\n')
    stderr = _refused([], params_file=path)
    assert stderr.strip() == (
        "gym_sim: the plant failed at start: EnvFailure: env "
        "'gym_sim_test_envs:GymSimRaising-v0' raised in reset at step 0 (env episode 0, env "
        "step 0): RuntimeError: boom in reset"), stderr


def test_the_config_file_is_accepted():
    path = ROOT / "src" / "gym_sim" / "config" / "gym_sim.yaml"
    proc = spawn(node_cmd(params_file=path), new_domain_id())
    expected = ("gym plant CartPole-v1 (observation Box(4,) float32, action Discrete(2), time "
                "limit 500 steps, 0.02 s per step), lockstep: /gym/command -> /gym/state, /clock")
    out = read_until(proc, expected, timeout=120)  # a bad file would make it exit instead
    alive = proc.poll() is None
    out += stop(proc)
    assert alive and expected in out, out
