"""MCAP bags in the rosbag2 layout: written from raw CDR bytes, read back by an independent
reader (mcap_ros2), metadata consistent, readable after the writer was killed, and recorded by
the recorder process from real DDS traffic."""
import time

import pytest
import yaml

from ros_helpers import RecorderProcess as _Recorder
from ros_helpers import new_domain_id, require_ros, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from kac_msgs.msg import JetFanCommand, TunnelState  # noqa: E402
from kac_tools.bags.bag import BagWriter, MessageDefinitions, header_stamp_ns, read_bag  # noqa: E402


def _state(step):
    msg = TunnelState(episode=3, step=step, plant_time=60.0 * step, co=[0.5 * step, 1.0, 2.0],
                      cell_position=[25.0, 75.0, 125.0], co_peak=24.0 + step / 100.0,
                      vehicle_class=["car", "bus", "truck"], vehicle_count=[step % 7, 1, 2],
                      jet_fans_running=step % 33, energy=7.5)
    msg.header.stamp.sec = 1000 + step
    msg.header.stamp.nanosec = 250_000_000
    return msg


def _write_bag(bag_dir, steps, chunk_size=256 * 1024):
    with BagWriter(bag_dir, chunk_size=chunk_size, custom_data={"seed": "7"}) as bag:
        bag.add_topic("/tunnel/state", "kac_msgs/msg/TunnelState")
        bag.add_topic("/tunnel/jet_fan_command", "kac_msgs/msg/JetFanCommand")
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for step in range(steps):
            state = _state(step)
            stamp = (1000 + step) * 10**9
            bag.write("/clock", serialize_message(Clock(clock=state.header.stamp)), stamp)
            data = serialize_message(state)
            bag.write("/tunnel/state", data, header_stamp_ns(data))
            cmd = JetFanCommand(step=step, fan_count=float(step % 33))
            cmd.header.stamp = state.header.stamp
            data = serialize_message(cmd)
            bag.write("/tunnel/jet_fan_command", data, header_stamp_ns(data))


def test_header_stamp_read_from_cdr_bytes():
    msg = _state(42)
    assert header_stamp_ns(serialize_message(msg)) == (1042 * 10**9 + 250_000_000)
    assert header_stamp_ns(serialize_message(Clock(clock=msg.header.stamp))) == 1042 * 10**9 + 250_000_000


def test_schema_contains_every_dependency_once():
    text = MessageDefinitions().schema("kac_msgs/msg/TunnelState")
    assert text.count("MSG: std_msgs/Header") == 1
    assert text.count("MSG: builtin_interfaces/Time") == 1
    assert text.index("MSG: std_msgs/Header") < text.index("MSG: builtin_interfaces/Time")


def test_bag_reads_back_with_independent_reader_and_metadata_matches(tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    bag_dir = tmp_path / "episode_000"
    _write_bag(bag_dir, 300)
    decoded = [m for m in read_ros2_messages(str(bag_dir / "episode_000_0.mcap"), topics=["/tunnel/state"])]
    assert [m.ros_msg.step for m in decoded] == list(range(300))
    for m in decoded:
        ref = _state(m.ros_msg.step)
        assert list(m.ros_msg.co) == list(ref.co) and m.ros_msg.co_peak == ref.co_peak
        assert list(m.ros_msg.vehicle_class) == ["car", "bus", "truck"]
        assert m.log_time_ns == ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 900
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {"/tunnel/state": 300, "/tunnel/jet_fan_command": 300, "/clock": 300}
    types = {t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in meta["topics_with_message_count"]}
    assert types["/tunnel/state"] == "kac_msgs/msg/TunnelState"
    hashes = [t["topic_metadata"]["type_description_hash"] for t in meta["topics_with_message_count"]]
    assert all(h.startswith("RIHS01_") for h in hashes)
    assert yaml.safe_load(meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"])[0]["reliability"] == 1
    assert meta["relative_file_paths"] == ["episode_000_0.mcap"]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == 1000 * 10**9
    assert meta["duration"]["nanoseconds"] == 299 * 10**9 + 250_000_000
    assert meta["custom_data"] == {"seed": "7"}
    ours = read_bag(bag_dir)
    assert not ours.truncated and len(ours.messages) == 900


def test_killed_writer_leaves_bag_readable_up_to_last_chunk(tmp_path):
    full = tmp_path / "full"
    _write_bag(full, 2000, chunk_size=16 * 1024)
    data = (full / "full_0.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes(data[: int(len(data) * 0.6)])  # as if killed mid-write
    bag = read_bag(cut, topics=["/tunnel/state"])
    assert bag.truncated
    steps = [m.message.step for m in bag.messages]
    assert steps == list(range(len(steps))), "a prefix, in order, nothing invented"
    assert 0.4 * 2000 < len(steps) < 2000


def _state_and_clock_publishers():
    """A node with reliable /t/state and /clock publishers, once a recorder subscribes to both:
    (node, state publisher, clock publisher)."""
    node = rclpy.create_node("bag_test_pub")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(TunnelState, "/t/state", qos)
    clock = node.create_publisher(Clock, "/clock", qos)
    wait_for(lambda: pub.get_subscription_count() > 0 and clock.get_subscription_count() > 0,
             timeout=60, what="the recorder's subscriptions")
    return node, pub, clock


def test_recorder_process_records_dds_traffic(tmp_path):
    domain = new_domain_id()
    rec = _Recorder(domain, "--topic", "/t/state=kac_msgs/msg/TunnelState",
                    "--topic", "/clock=rosgraph_msgs/msg/Clock")
    try:
        rec.line("ready", "start-up")
        line = rec.ask(f"open {tmp_path / 'rec'} seed=11", "opened")
        assert line == f"opened {tmp_path / 'rec'}", line
        rclpy.init(domain_id=domain)
        node, pub, clock = _state_and_clock_publishers()
        rec.wait_matched(["/t/state", "/clock"])
        for step in range(50):
            msg = _state(step)
            clock.publish(Clock(clock=msg.header.stamp))
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.001)
        # the publishers live on until the recorder has everything: a reliable writer destroyed
        # with samples not yet acknowledged takes them with it (a loaded recorder lags)
        try:
            rec.wait_progress({"/t/state": 50, "/clock": 50}, "50 recorded states and clocks")
        except pytest.fail.Exception as exc:
            pytest.fail(f"{exc}; {_missing_steps(rec, tmp_path / 'rec')}")
        node.destroy_node()
        rclpy.shutdown()
        assert rec.ask("close", "closed").split()[1] == "100"
    finally:
        rclpy.try_shutdown()
        rec.quit()
    bag = read_bag(tmp_path / "rec")
    states = bag.topic("/t/state")
    assert [m.message.step for m in states] == list(range(50))
    assert all(m.log_time_ns == (1000 + m.message.step) * 10**9 + 250_000_000 for m in states)
    assert bag.custom_data == {"seed": "11"}


def _in_process_recorder(tmp_path, domain):
    """A Recorder node in this process (state and /clock topics) with a bag open, and a
    publisher node for each topic: (recorder, node, state publisher, clock publisher)."""
    from kac_tools.bags.recorder import Recorder
    rclpy.init(domain_id=domain)   # the Recorder node takes the default context
    rec = Recorder({"/t/state": "kac_msgs/msg/TunnelState", "/clock": "rosgraph_msgs/msg/Clock"},
                   discover=False)
    rec.open(str(tmp_path / "rec"), {})
    return (rec, *_state_and_clock_publishers())


def test_sweep_records_what_waits_in_the_readers_once_quiet(tmp_path):
    """Messages no executor was told of (here: no executor at all) wait in the readers; the
    sweep takes them all, in order, and counts them, but only once the recorder has been
    quiet for quiet_s."""
    rec, node, pub, clock = _in_process_recorder(tmp_path, new_domain_id())
    try:
        for step in range(30):
            msg = _state(step)
            pub.publish(msg)
            clock.publish(Clock(clock=msg.header.stamp))
        wait_for(lambda: (rec.sweep_readers(quiet_s=0.0), rec.counts["/t/state"] == 30
                          and rec.counts["/clock"] == 30)[1], timeout=60,
                 what="the sweep to find 30 states and 30 clocks")
        assert rec.swept == 60
        pub.publish(_state(30))
        assert pub.wait_for_all_acked(Duration(seconds=60)), "the 31st state not acknowledged"
        assert rec.sweep_readers(quiet_s=3600.0) == 0      # a message came less than 1 h ago
        assert rec.counts["/t/state"] == 30
        assert rec.sweep_readers(quiet_s=0.0) == 1
        assert rec.close() == 61
    finally:
        node.destroy_node()
        rec.destroy_node()
        rclpy.shutdown()
    states = read_bag(tmp_path / "rec").topic("/t/state")
    assert [m.message.step for m in states] == list(range(31))


def test_sweep_between_spins_of_the_executor_neither_loses_nor_repeats(tmp_path):
    """The recorder's loop: its executor spins, and the sweep runs between spins, here after
    every spin with no quiet time, so it often takes messages the executor saw ready. The
    executor then finds the next message or none: every message is recorded exactly once, in
    the order sent, with its publisher."""
    from rclpy.executors import SingleThreadedExecutor
    rec, node, pub, clock = _in_process_recorder(tmp_path, new_domain_id())
    sender = node.get_fully_qualified_name()
    executor = SingleThreadedExecutor()
    executor.add_node(rec)
    try:
        for step in range(300):
            msg = _state(step)
            pub.publish(msg)
            clock.publish(Clock(clock=msg.header.stamp))
            if step % 3 == 0:
                executor.spin_once(timeout_sec=0.0)
                rec.sweep_readers(quiet_s=0.0)

        def all_recorded():
            executor.spin_once(timeout_sec=0.01)
            rec.sweep_readers(quiet_s=0.0)
            return rec.counts["/t/state"] >= 300 and rec.counts["/clock"] >= 300
        wait_for(all_recorded, timeout=60, what="300 states and 300 clocks recorded")
        for _ in range(20):          # notifications still queued find nothing more to take
            executor.spin_once(timeout_sec=0.01)
        assert rec.close() == 600
        assert rec.swept > 0      # the scenario happened: the sweep took some of them
    finally:
        executor.shutdown()
        node.destroy_node()
        rec.destroy_node()
        rclpy.shutdown()
    bag = read_bag(tmp_path / "rec")
    assert [m.message.step for m in bag.topic("/t/state")] == list(range(300))
    assert [m.message.clock.sec for m in bag.topic("/clock")] == [1000 + s for s in range(300)]
    # each message's sender is kept: the test node's publishers, one GID per topic
    for topic in ("/t/state", "/clock"):
        senders = {(m.publisher_node, m.publisher_gid) for m in bag.topic(topic)}
        assert len(senders) == 1 and next(iter(senders))[0] == sender
    assert bag.topic("/t/state")[0].publisher_gid != bag.topic("/clock")[0].publisher_gid


def _missing_steps(rec, bag_dir) -> str:
    """Which steps a short recording lacks, per topic (the first, the last or one between tells
    a late match from a lost notification): the bag is closed and read back."""
    rec.ask("close", "closed")
    bag = read_bag(bag_dir)
    seen = {"/t/state": {m.message.step for m in bag.topic("/t/state")},
            "/clock": {m.message.clock.sec - 1000 for m in bag.topic("/clock")}}
    return "missing steps: " + ", ".join(
        f"{topic} {sorted(set(range(50)) - steps)}" for topic, steps in seen.items())


def test_recorder_span_covers_only_its_named_topics(tmp_path):
    """span_s (the stepping time the benchmark and orchestrator report) runs from the first to
    the last message of a --topic topic. A discovered topic (here a latched String, like the
    /rosout lines a node logs at start) is recorded too but must not stretch the span: before
    this rule, start-up log lines made a 4 s episode read as 6.7 s."""
    from rclpy.qos import DurabilityPolicy
    from std_msgs.msg import String

    domain = new_domain_id()
    rec = _Recorder(domain, "--discover", "--topic", "/t/state=kac_msgs/msg/TunnelState")
    gap_s = 1.0
    context = None
    try:
        rec.line("ready", "start-up")
        rec.ask(f"open {tmp_path / 'rec'}", "opened")
        context = rclpy.Context()
        rclpy.init(domain_id=domain, context=context)
        node = rclpy.create_node("bag_span_pub", context=context)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        extra = node.create_publisher(String, "/t/extra", latched)
        pub = node.create_publisher(TunnelState, "/t/state",
                                    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        wait_for(lambda: pub.get_subscription_count() > 0, timeout=60, what="recorder subscription")
        # (no rec.wait_matched here: with --discover the recorder's "matched" can fail with
        # "dictionary changed size during iteration" while it subscribes to a new topic; the
        # samples are not lost meanwhile: our reliable writer keeps them until acknowledged)
        extra.publish(String(data="before"))
        rec.wait_progress({"/t/extra": 1}, "the discovered topic's first message")
        time.sleep(gap_s)        # the scenario: quiet time between the extra topic and the states
        t0 = time.monotonic()
        for step in range(20):
            pub.publish(_state(step))
        rec.wait_progress({"/t/state": 20}, "20 recorded states")
        states_s = time.monotonic() - t0     # an upper bound of the states' own span
        time.sleep(gap_s)        # the scenario: quiet time again before the extra topic
        extra.publish(String(data="after"))
        rec.wait_progress({"/t/extra": 2}, "the discovered topic's second message")
        node.destroy_node()
        closed = rec.ask("close", "closed").split()
        again = rec.ask("close", "closed").split()   # no bag open: no span either
    finally:
        if context is not None:
            context.try_shutdown()
        rec.quit()
    assert closed[1] == "22"                 # the discovered topic is recorded ...
    fields = dict(w.split("=", 1) for w in closed[2:])
    span, first, last = (float(fields[k]) for k in ("span_s", "first_s", "last_s"))
    # ... but the span is the states' alone: inside the window from before their first publish
    # to after the recorder counted all 20 (the old rule's span, from the first extra message
    # to the second, is longer than that window by both gaps). No upper bound in wall seconds:
    # a loaded machine may stretch the states' own span.
    assert 0.0 < span <= states_s
    assert span == pytest.approx(last - first, abs=2e-6)
    again_fields = dict(w.split("=", 1) for w in again[2:])
    assert again[1] == "0" and [again_fields[k] for k in ("span_s", "first_s", "last_s")] == ["nan"] * 3
    # first_s/last_s are on the machine-wide monotonic clock: inside this process's window
    assert t0 <= first < last <= t0 + states_s
    assert [m.message.data for m in read_bag(tmp_path / "rec").topic("/t/extra")] == ["before", "after"]
