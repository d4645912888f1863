"""`ros2 run kac_tools play`: a bag from scripts/run.sh played back and recorded again holds the
same messages (decoded) in the same order with the same times and QoS, at the asked rate; /clock
from the bag's time; --start and --loop; bad arguments refused with one line. Every wait is for
an event (a line, a match, a message) with a bound."""
import re
import subprocess
import time

import pytest

from ros_helpers import (RecorderProcess, call_service, new_domain_id, read_until, require_ros,
                         ros2_command, ros_env, stop, wait_for)

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from kac_msgs.msg import TunnelState  # noqa: E402
from kac_tools.reports.analysis import _flat  # noqa: E402
from kac_tools.bags.bag import BagWriter, iter_bag, parse_qos, read_metadata  # noqa: E402

TOPICS = {"/tunnel/state": "kac_msgs/msg/TunnelState",
          "/tunnel/jet_fan_command": "kac_msgs/msg/JetFanCommand",
          "/agent/status": "kac_msgs/msg/LearnerStatus", "/clock": "rosgraph_msgs/msg/Clock"}


def play(bag, *args, domain):
    return subprocess.Popen(ros2_command() + ["run", "kac_tools", "play", str(bag), *map(str, args)],
                            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def unpause(node, spin):
    client = node.create_client(SetParameters, "/kac_player/set_parameters")
    value = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=False)
    reply = call_service(client, SetParameters.Request(parameters=[Parameter(name="paused", value=value)]), spin)
    assert reply.results[0].successful, reply.results[0].reason


def by_topic(bag):
    out: dict = {}
    for m in iter_bag(bag, topics=list(TOPICS)):
        out.setdefault(m.topic, []).append((m.log_time_ns, _flat(m.message)))
    return out


def test_played_back_bag_recorded_again_has_the_same_messages_in_the_same_order(recorded_runs, tmp_path):
    bag = recorded_runs["main"] / "episode_000"
    domain = new_domain_id()
    rate = 20.0
    rec = RecorderProcess(domain, *[a for t, ty in TOPICS.items() for a in ("--topic", f"{t}={ty}")])
    player = None
    context, node, executor = _node(domain, "play_test")
    spin = lambda: executor.spin_once(timeout_sec=0.05)  # noqa: E731
    original = by_topic(bag)
    total = sum(map(len, original.values()))
    try:
        rec.line("ready", "start-up")
        rec.ask(f"open {tmp_path / 'again'}", "opened")
        # both sides of every topic matched before the first message: the player's publishers
        # (--wait-for-subscribers) and the recorder's subscriptions (wait_matched)
        player = play(bag, "--topics", *TOPICS, "--rate", rate, "--paused",
                      "--wait-for-subscribers", 1, domain=domain)
        assert "ready:" in read_until(player, "ready:", 60)
        rec.wait_matched(list(TOPICS))
        unpause(node, spin)
        started = time.monotonic()
        text = read_until(player, "played", 120)
        elapsed = time.monotonic() - started
        assert f"played {total} messages" in text, text
        rec.wait_progress({t: len(v) for t, v in original.items()}, "every message played")
        assert rec.ask("close", "closed").split()[1] == str(total)
        assert player.wait(60) == 0
    finally:
        if player is not None:
            stop(player)
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        rec.quit()
    again = by_topic(tmp_path / "again")
    assert set(again) == set(original)
    for topic in original:
        assert again[topic] == original[topic], topic      # decoded, in order, same times
    span = (max(t for v in original.values() for t, _ in v) -
            min(t for v in original.values() for t, _ in v)) / 1e9
    assert elapsed >= 0.95 * span / rate, (elapsed, span)   # the recorded timing, at --rate

    def offers(b):
        info = read_metadata(b)["rosbag2_bagfile_information"]["topics_with_message_count"]
        return {t["topic_metadata"]["name"]: [(o["reliability"], o["durability"]) for o in
                                              parse_qos(t["topic_metadata"]["offered_qos_profiles"])]
                for t in info if t["topic_metadata"]["name"] in TOPICS}
    assert offers(tmp_path / "again") == offers(bag)          # the recorded QoS, offered again


def _node(domain, name):
    from rclpy.executors import SingleThreadedExecutor
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return context, node, executor


def _synthetic_bag(path, n=20, t0_s=100):
    """States 0..n-1 one second apart from t0_s, and a /clock topic of other times (5000 s on)
    that --clock must not play."""
    with BagWriter(path) as bag:
        bag.add_topic("/t/state", "kac_msgs/msg/TunnelState")
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for i in range(n):
            s = TunnelState(episode=1, step=i, co_peak=float(i))
            s.header.stamp.sec = t0_s + i
            bag.write("/t/state", serialize_message(s), (t0_s + i) * 10**9)
            c = Clock()
            c.clock.sec = 5000 + i
            bag.write("/clock", serialize_message(c), (t0_s + i) * 10**9)
    return path


@pytest.fixture
def listener():
    domain = new_domain_id()
    context, node, executor = _node(domain, "play_listener")
    got = {"states": [], "clock": []}
    sub = node.create_subscription(TunnelState, "/t/state", lambda m: got["states"].append(m.step),
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(Clock, "/clock", lambda m: got["clock"].append(
        m.clock.sec + m.clock.nanosec * 1e-9),   # reliable, as a recorder asks
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    yield domain, node, sub, got, lambda: executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()


def test_clock_from_the_bag_and_not_the_bags_clock_topic(listener, tmp_path):
    domain, node, sub, got, spin = listener
    bag = _synthetic_bag(tmp_path / "b")
    player = play(bag, "--clock", 50, "--rate", 10, "--paused", "--wait-for-subscribers", 1,
                  domain=domain)
    try:
        assert "is not played" in read_until(player, "ready:", 60)
        wait_for(lambda: sub.get_publisher_count() > 0, 60, spin=spin, what="our side matched")
        unpause(node, spin)
        wait_for(lambda: len(got["states"]) == 20, 60, spin=spin, what="20 played states")
        wait_for(lambda: got["clock"] and got["clock"][-1] >= 119.0, 30, spin=spin,
                 what="the clock at the last message")
        assert player.wait(60) == 0
    finally:
        stop(player)
    assert got["states"] == list(range(20))
    clock = got["clock"]
    assert all(100.0 <= c <= 119.0 for c in clock) and clock == sorted(clock), clock[:5]
    assert len(clock) > 20          # 40 Hz of wall time over 1.9 s, plus one per message


def test_start_offset_and_loop(listener, tmp_path):
    domain, node, sub, got, spin = listener
    bag = _synthetic_bag(tmp_path / "b")
    player = play(bag, "--topics", "/t/state", "--start", 15, "--loop", "--rate", 20, "--paused",
                  "--wait-for-subscribers", 1, domain=domain)
    try:
        assert "ready: 5 messages" in read_until(player, "ready:", 60)
        wait_for(lambda: sub.get_publisher_count() > 0, 60, spin=spin, what="our side matched")
        unpause(node, spin)
        wait_for(lambda: len(got["states"]) >= 11, 60, spin=spin, what="two loops and a bit")
        player.send_signal(2)
        assert player.wait(30) == 0
    finally:
        stop(player)
    assert got["states"][:11] == [15, 16, 17, 18, 19] * 2 + [15]


def test_lockstep_waits_for_each_answer_and_sends_an_unanswered_message_again(listener, tmp_path):
    """--answered-by: each state goes out once the previous one was answered (here by this
    test, as an agent would), at up to 1000 times the recorded pace; a state left unanswered
    (step 3, the first time) is sent again after --answer-timeout."""
    from kac_msgs.msg import JetFanCommand
    domain, node, sub, got, spin = listener
    answer = node.create_publisher(JetFanCommand, "/t/answer",
                                   QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    seen: list[int] = []

    def on_state(m):
        seen.append(m.step)
        if m.step != 3 or seen.count(3) > 1:
            answer.publish(JetFanCommand(step=m.step))
    node.create_subscription(TunnelState, "/t/state", on_state,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    bag = _synthetic_bag(tmp_path / "b")
    player = play(bag, "--topics", "/t/state", "--rate", 1000, "--paused", "--answered-by",
                  "/t/answer", "--answer-timeout", 0.5, "--wait-for-subscribers", 1, domain=domain)
    try:
        assert "paused:" in read_until(player, "paused:", 60)     # its answer reader exists
        wait_for(lambda: sub.get_publisher_count() > 0 and answer.get_subscription_count() > 0,
                 60, spin=spin, what="our state reader and answer writer matched")
        unpause(node, spin)
        # this node answers from its callbacks: spin it until the player is done
        wait_for(lambda: player.poll() is not None, 90, spin=spin, what="the player to finish")
        text = stop(player)
        assert player.returncode == 0, text
    finally:
        stop(player)
    found = re.search(r"played 20 messages \((\d+) sent again, unanswered for 0.5 s\)", text)
    assert found and int(found.group(1)) >= 1, text
    # every state once in order, each sent again only while unanswered (a message lost to a
    # match still under way would be sent again too, and the order kept)
    assert [x for i, x in enumerate(seen) if i == 0 or x != seen[i - 1]] == list(range(20))
    assert seen.count(3) >= 2


@pytest.mark.parametrize("args, code, message", [
    (["--topics", "/nope"], 2, "has no topic /nope (it has /clock, /t/state)"),
    (["--rate", "0"], 2, "--rate: 0.0 must be in [0.001, 1000000]"),
    (["--clock", "-1"], 2, "--clock: -1.0 must be a finite number >= 0"),
    (["--ros-args", "-p", "rat:=2.0"], 1, "kac_player: unknown parameter 'rat' (did you mean 'rate'?)"),
    (["--ros-args", "-p", "rate:=0.0"], 1, "kac_player: parameter 'rate'"),
])
def test_bad_arguments_are_refused_with_one_line(tmp_path, args, code, message):
    bag = _synthetic_bag(tmp_path / "b", n=2)
    r = subprocess.run(ros2_command() + ["run", "kac_tools", "play", str(bag), *args],
                       env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == code and message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_a_folder_that_is_not_a_bag_is_one_line(tmp_path):
    r = subprocess.run(ros2_command() + ["run", "kac_tools", "play", str(tmp_path)],
                       env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stderr.strip() == f"play: {tmp_path}: not a bag (no .mcap " \
                                                     "file or metadata.yaml in it)"
