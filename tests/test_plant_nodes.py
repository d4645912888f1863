"""What every plant node does alike (kac_ros_common.lockstep.LockstepPlantNode), tested the same
way on both plants: the fail-safe arming rule, who owns a value (a read-only parameter set at
runtime, the episode seed), runtime changes validated alike, a repeated reset, and the same
node parameters on both. Real nodes in their own processes, each test on its own
ROS_DOMAIN_ID with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; every wait is for an event.
"""
import time

import pytest

from ros_helpers import call_service, new_domain_id, require_ros, ros2_command, spawn, stop, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
import rclpy.executors  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.srv import ResetEpisode  # noqa: E402
from kac_ros_common.lockstep import parameter_specs  # noqa: E402
from kac_ros_common.topics import PLANTS, message_class  # noqa: E402

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _adapter(task):
    if task == "tunnel":
        from tunnel_sim.node import TunnelAdapter
        return TunnelAdapter
    from crawler_sim.node import CrawlerAdapter
    return CrawlerAdapter


# per plant: a valid command for a step, "this state is a fail-safe step after that one",
# a read-only plant field with another valid value, and a runtime plant field (or None)
CASES = {
    "tunnel": (lambda cls, step: cls(step=step, fan_count=20.0),
               lambda s, prev: s.fail_safe and s.jet_fans_commanded == 15,
               ("cfl", 0.5), None),
    "crawler": (lambda cls, step: cls(step=step, direction=[1, -1]),
                lambda s, prev: (s.fail_safe and s.displacement == 0.0
                                 and list(s.joint_angle) == list(prev.joint_angle)),
                ("body_length", 0.3), ("angle_noise_std", 0.05)),
}


class Peer:
    """The test process as a second participant: observer, commander, parameter client."""

    def __init__(self, task, domain):
        self.topics = PLANTS[task]
        self.command_class = message_class(self.topics.command_type)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(f"{task}_plant_test_peer", context=self.ctx)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.states = []                # (monotonic arrival time, state)
        self.node.create_subscription(message_class(self.topics.state_type),
                                      self.topics.state_topic,
                                      lambda m: self.states.append((time.monotonic(), m)), QOS)
        self.pub = None
        self.set_client = self.node.create_client(SetParameters,
                                                  f"/{self.topics.node}/set_parameters")

    def spin(self):
        self.executor.spin_once(timeout_sec=0.02)

    def wait(self, pred, timeout, what):
        wait_for(pred, timeout, spin=self.spin, what=what)

    def steps(self):
        return [m.step for _, m in self.states]

    def state(self, step):
        return next(m for _, m in self.states if m.step == step)

    def set(self, name, value):
        reply = call_service(self.set_client, SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg()]), self.spin)
        return reply.results[0]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def plant(request):
    """(task, peer, process) for ``request.param = (task, [-p overrides])``."""
    task, params = request.param
    domain = new_domain_id()
    args = [a for p in params for a in ("-p", p)]
    proc = spawn(ros2_command() + ["run", PLANTS[task].package, PLANTS[task].executable,
                                   "--ros-args", *args], domain)
    peer = Peer(task, domain)
    yield task, peer, proc
    peer.close()
    stop(proc)


def _cases(params):
    return [pytest.param((task, params), id=task) for task in sorted(CASES)]


@pytest.mark.parametrize("plant", _cases(["command_timeout:=1.0", "republish_period:=0.2"]),
                         indirect=True)
def test_fail_safe_is_armed_by_a_present_commander_and_waits_for_its_first_state(plant):
    """1. No command publisher: not armed, the node waits at step 0 (republishing).
    2. A commander appears and stays silent: armed. Its wait starts with the first state
       published after it appeared (a republish): with the republish period raised to 3 s at
       runtime, a step-0 state reaches it before the fail-safe step does, and that step holds
       the plant's safe command.
    3. A valid answer gives a step that is not fail-safe.
    4. The commander leaves: still armed (it had sent a valid command), fail-safe again."""
    task, peer, proc = plant
    command, is_safe_after, _, _ = CASES[task]
    # 1. 8 copies of step 0 at 0.2 s are over 1.4 s of the node's time, past the 1 s timeout
    peer.wait(lambda: len(peer.states) >= 8, 60, "8 republished step-0 states")
    assert set(peer.steps()) == {0} and not any(m.fail_safe for _, m in peer.states)
    # 2. a republish period longer than the timeout: a rule that counted from the moment the
    # commander appeared would mostly step before the commander could see a state
    res = peer.set("republish_period", 3.0)
    assert res.successful, res.reason
    appeared = time.monotonic()
    peer.pub = peer.node.create_publisher(peer.command_class, peer.topics.command_topic, QOS)
    peer.wait(lambda: 1 in peer.steps(), 60, "the fail-safe step 1")
    arrived = {m.step: t for t, m in reversed(peer.states)}      # first arrival per step
    seen_after = [t for t, m in peer.states if m.step == 0 and t > appeared]
    assert seen_after and seen_after[0] < arrived[1], \
        "the fail-safe step came before any state published after the commander appeared"
    assert arrived[1] - appeared >= 1.0, arrived[1] - appeared     # never before the timeout
    assert is_safe_after(peer.state(1), peer.state(0)), peer.state(1)
    # 3. answer the newest state until a step follows that is not fail-safe (the node may take
    # another fail-safe step before our answer arrives; that answer is then stale)
    sent = []

    def recovered():
        if any(not m.fail_safe for _, m in peer.states if m.step >= 2):
            return True
        newest = max(peer.steps())
        if not sent or sent[-1][0] != newest or time.monotonic() - sent[-1][1] > 0.25:
            peer.pub.publish(command(peer.command_class, newest))
            sent.append((newest, time.monotonic()))
        return False
    peer.wait(recovered, 30, "a step after the fail-safe that is not flagged")
    ok = next(m for _, m in peer.states if m.step >= 2 and not m.fail_safe)
    assert ok.step - 1 in {s for s, _ in sent}, (ok.step, sent)
    # 4. the commander leaves: armed by its valid commands, the node steps on in fail-safe
    peer.node.destroy_publisher(peer.pub)
    peer.wait(lambda: any(m.fail_safe for _, m in peer.states if m.step > ok.step), 60,
              "a fail-safe step after the commander left")
    after = next(m for _, m in peer.states if m.step == ok.step + 1)
    assert is_safe_after(after, ok), after
    assert proc.poll() is None


@pytest.mark.parametrize("plant", _cases([]), indirect=True)
def test_a_value_something_else_owns_is_refused_naming_the_owner(plant):
    """Two owners: a plant field fixes the physics of every episode (read-only: refused,
    saying so), the episode seed belongs to the reset service (the seed parameter only seeds
    the first episode: refused, naming the service), a node setting fixed at start likewise.
    Runtime settings are validated alike in both plants: a value out of range is refused
    naming the parameter, a valid one is taken, and the plant's runtime fields likewise."""
    task, peer, proc = plant
    _, _, (fixed, other), runtime_field = CASES[task]
    describe = peer.node.create_client(DescribeParameters,
                                       f"/{peer.topics.node}/describe_parameters")
    names = [fixed, "seed", "lockstep", "command_timeout", "republish_period", "max_steps"]
    reply = call_service(describe, DescribeParameters.Request(names=names), peer.spin)
    ro = {d.name: d.read_only for d in reply.descriptors}
    assert ro == {fixed: True, "seed": True, "lockstep": True, "command_timeout": False,
                  "republish_period": False, "max_steps": False}, ro

    res = peer.set(fixed, other)
    assert not res.successful
    assert f"'{fixed}' is read-only" in res.reason and "fixed for every episode" in res.reason
    res = peer.set("seed", 3)
    assert not res.successful
    assert "'seed' is read-only" in res.reason and f"/{peer.topics.node}/reset" in res.reason
    res = peer.set("lockstep", False)
    assert not res.successful and "'lockstep' is read-only" in res.reason, res.reason

    res = peer.set("command_timeout", -1.0)
    assert not res.successful and "command_timeout" in res.reason, res.reason
    for name, value in (("command_timeout", 5.0), ("republish_period", 0.5), ("max_steps", 7)):
        res = peer.set(name, value)
        assert res.successful, (name, res.reason)
    if runtime_field is not None:
        name, value = runtime_field
        res = peer.set(name, value)
        assert res.successful, res.reason
        res = peer.set(name, 1e9)
        assert not res.successful and name in res.reason, res.reason
    assert proc.poll() is None


@pytest.mark.parametrize("plant", _cases(["autostart:=false"]), indirect=True)
def test_a_repeated_reset_is_answered_without_resetting_twice(plant):
    """A caller whose reset got no answer asks again: same seed, the episode still at step 0,
    so the node answers with the same episode instead of starting another."""
    task, peer, proc = plant
    client = peer.node.create_client(ResetEpisode, peer.topics.reset_service)
    first = call_service(client, ResetEpisode.Request(seed=7), peer.spin)
    assert first.success and first.episode == 1, first.message
    again = call_service(client, ResetEpisode.Request(seed=7), peer.spin)
    assert again.success and again.episode == 1 and "already started" in again.message
    other = call_service(client, ResetEpisode.Request(seed=8), peer.spin)
    assert other.success and other.episode == 2, other.message
    peer.wait(lambda: any(m.episode == 2 for _, m in peer.states), 60, "episode 2's step 0")
    assert proc.poll() is None


def test_both_plants_take_the_same_node_parameters():
    """The node's own parameters are declared once (LockstepSettings): the same names, the
    same runtime ones, in both plants; the tunnel adds only its sim-time step."""
    tunnel_node, tunnel_plant = parameter_specs(_adapter("tunnel"))
    crawler_node, crawler_plant = parameter_specs(_adapter("crawler"))
    names = {s.name for s in tunnel_node} - {"sim_seconds_per_step"}
    assert names == {s.name for s in crawler_node}
    runtime = {s.name for s in tunnel_node if s.runtime}
    assert runtime == {s.name for s in crawler_node if s.runtime} == {
        "real_time_factor", "command_timeout", "max_steps", "republish_period"}
    for task, specs in (("tunnel", tunnel_node), ("crawler", crawler_node)):
        defaults = {s.name: s.default for s in specs}
        topics = PLANTS[task]
        assert (defaults["state_topic"], defaults["command_topic"], defaults["frame_id"]) == \
            (topics.state_topic, topics.command_topic, topics.frame_id)
    assert not any(s.runtime for s in tunnel_plant)
    assert {s.name for s in crawler_plant if s.runtime} == {"angle_noise_std", "step_duration"}
