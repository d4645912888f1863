"""Fault injection, bags: a recorder process killed mid-episode, damage in the middle of a file,
a file cut to 100 bytes, half a bag, and bags holding foreign or conflicting states. What was
written is read (by our reader, and after `recover` by the stock mcap reader and mcap_ros2),
partial data is never analysed as whole, and foreign data is refused with a one-line reason."""
import signal
import subprocess
import sys
import warnings

import numpy as np
import pytest
import yaml

import os

from ros_helpers import ROOT, new_domain_id, read_until, require_ros, ros_env, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from kac_msgs.msg import LearnerStatus, TunnelState  # noqa: E402
from kac_tools.reports import analysis  # noqa: E402
from kac_tools.bags.bag import BagWriter, read_bag, read_metadata, recover_bag  # noqa: E402

STEPS = 600


def _env(domain):
    return ros_env(domain, PYTHONPATH=os.pathsep.join([str(ROOT / "src" / "kac_tools"), os.environ.get("PYTHONPATH", "")]))


def _tstate(t, cells=4, episode=1, co=None):
    co_peak = 20.0 + (t % 17) if co is None else co
    s = TunnelState(episode=episode, step=t, plant_time=60.0 * t, co_peak=co_peak,
                    co=[co_peak] * cells, cell_position=[50.0 * i for i in range(cells)],
                    pollutant_source=[0.1] * cells, energy=1.0 + t % 5, jet_fans_running=3,
                    jet_fans_started=t % 2)
    s.header.stamp.sec = t
    return s


def _status(t, episode=1):
    st = LearnerStatus(episode=episode, step=t, reward=-1.0, td_error=0.5, value=1.0,
                       action_applied=[15.0], action_sample=[15.2])
    st.header.stamp.sec = t
    return st


def _bag(path, steps=STEPS, extra=(), chunk_size=8 * 1024, planned=None, plant_episode=None):
    custom = {"steps": str(planned if planned is not None else steps)}
    if plant_episode is not None:     # what the orchestrator records
        custom["plant_episode"] = str(plant_episode)
    with BagWriter(path, chunk_size=chunk_size, custom_data=custom) as bag:
        bag.add_topic("/tunnel/state", "kac_msgs/msg/TunnelState")
        bag.add_topic("/agent/status", "kac_msgs/msg/LearnerStatus")
        for t in range(steps + 1):
            bag.write("/tunnel/state", serialize_message(_tstate(t)), t * 10**9)
            bag.write("/agent/status", serialize_message(_status(t)), t * 10**9)
        for topic, msg, t in extra:
            bag.write(topic, serialize_message(msg), t * 10**9)
    return path


def _chunk_offsets(data):
    """Byte offsets of the top-level chunk records of an MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if op == 0x06:
            out.append(pos)
        if op == 0x02:
            break
        pos += 9 + length
    return out


# ------------------------------------------------------------------ damage and truncation

def test_damage_in_the_middle_skips_one_chunk_and_reads_the_chunks_after_it(tmp_path):
    bag_dir = _bag(tmp_path / "ep")
    f = bag_dir / "ep_0.mcap"
    data = bytearray(f.read_bytes())
    chunks = _chunk_offsets(data)
    assert len(chunks) > 10
    victim = chunks[len(chunks) // 2]
    for i in range(victim + 60, victim + 80):        # inside the compressed records
        data[i] ^= 0x5A
    f.write_bytes(bytes(data))
    bag = read_bag(bag_dir, topics=["/tunnel/state"])
    steps = [m.message.step for m in bag.messages]
    assert bag.damaged and not bag.truncated
    assert steps == sorted(steps) and steps[-1] == STEPS, "the chunks after the damage are read"
    assert 0 < STEPS + 1 - len(steps) < (STEPS + 1) / 5, "one chunk's worth lost, not the rest"
    with pytest.warns(analysis.PartialBagWarning, match="damaged"):
        ep = analysis.load_episode(bag_dir)
    assert ep["partial"] and ep["missing_steps"] == STEPS + 1 - len(steps)
    with pytest.raises(analysis.PartialEpisode, match="steps missing"):
        analysis.tunnel_metrics(ep)
    assert analysis.tunnel_metrics(ep, allow_partial=True)["co_max"] > 0


def test_half_a_bag_warns_with_the_missing_count_and_metrics_refuse_it(tmp_path):
    bag_dir = _bag(tmp_path / "ep")
    f = bag_dir / "ep_0.mcap"
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])             # as if the writer died half-way
    with pytest.warns(analysis.PartialBagWarning) as record:
        ep = analysis.load_episode(bag_dir)
    text = " ".join(str(w.message) for w in record)
    n = len(ep["step"])
    assert 0 < n < STEPS + 1 and ep["truncated"] and ep["partial"]
    assert f"{STEPS + 1 - n} of the planned {STEPS + 1} missing" in text
    with pytest.raises(analysis.PartialEpisode):
        analysis.tunnel_metrics(ep)
    with pytest.raises(analysis.PartialEpisode):
        analysis.summarize_runs("tunnel", {"c": [bag_dir]})


def test_a_100_byte_file_says_truncated_and_what_the_metadata_expected(tmp_path):
    bag_dir = _bag(tmp_path / "ep")
    f = bag_dir / "ep_0.mcap"
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(ValueError) as err:
        analysis.load_episode(bag_dir)
    text = str(err.value)
    assert "truncated" in text and f"lists {STEPS + 1} state messages" in text and "\n" not in text


def test_whole_bag_loads_without_warning(tmp_path):
    bag_dir = _bag(tmp_path / "ep")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ep = analysis.load_episode(bag_dir)
    assert not ep["partial"] and len(ep["step"]) == STEPS + 1


# ------------------------------------------------------------------ foreign and duplicate states

def test_bag_with_foreign_geometry_states_is_refused_in_one_line(tmp_path):
    extra = [("/tunnel/state", _tstate(t, cells=3), t) for t in (5, 6, 7)]
    bag_dir = _bag(tmp_path / "ep", extra=extra)
    with pytest.raises(analysis.BagRefused) as err:
        analysis.load_episode(bag_dir)
    assert "3 foreign state(s)" in str(err.value) and "3 cells" in str(err.value)
    assert "\n" not in str(err.value)
    with pytest.raises(analysis.BagRefused):
        analysis.summarize_runs("tunnel", {"c": [bag_dir]})


def test_bag_with_another_episodes_states_is_refused(tmp_path):
    extra = [("/tunnel/state", _tstate(t, episode=2), t) for t in range(3)]
    bag_dir = _bag(tmp_path / "ep", extra=extra)
    with pytest.raises(analysis.BagRefused, match="episode 2, not the plant's episode 1"):
        analysis.load_episode(bag_dir)
    with pytest.warns(analysis.PartialBagWarning, match="foreign"):
        ep = analysis.load_episode(bag_dir, strict=False)
    assert len(ep["step"]) == STEPS + 1 and np.array_equal(ep["co_peak"],
                                                            [_tstate(t).co_peak for t in range(STEPS + 1)])


@pytest.mark.parametrize("size", [0, 100])
def test_recover_refuses_a_bag_with_nothing_recoverable_and_leaves_it_as_it_was(tmp_path, size,
                                                                              capsys):
    from kac_tools.bags import bag
    bag_dir = _bag(tmp_path / "ep")
    f = bag_dir / "ep_0.mcap"
    f.write_bytes(f.read_bytes()[:size])
    before = {p.name: p.read_bytes() for p in bag_dir.iterdir()}
    assert bag.main(["recover", str(bag_dir)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nothing recoverable" in err[0] and f"{size} bytes" in err[0]
    assert {p.name: p.read_bytes() for p in bag_dir.iterdir()} == before


def test_a_rogue_cannot_outvote_the_plant_whose_episode_the_bag_records(tmp_path):
    """177 step-0 states (and statuses) of episode 999 beside the plant's complete episode 1:
    with the plant's episode in the metadata the plant's states are analysed and the rogue's
    dropped and counted in one line; an older bag without it is refused, not misread."""
    extra = [("/tunnel/state", _tstate(0, co=40.0, episode=999), 0) for _ in range(177)]
    extra += [("/agent/status", _status(0, episode=999), 0)]
    recorded = _bag(tmp_path / "known", extra=extra, plant_episode=1)
    with pytest.warns(analysis.PartialBagWarning, match="177 foreign state.*plant's episode is 1"):
        ep = analysis.load_episode(recorded)
    assert len(ep["step"]) == STEPS + 1 and not ep["partial"]
    np.testing.assert_array_equal(ep["co_peak"], [_tstate(t).co_peak for t in range(STEPS + 1)])
    old = _bag(tmp_path / "old", extra=extra)
    with pytest.raises(analysis.BagRefused):
        analysis.load_episode(old)


PLANT_GID, AGENT_GID, ROGUE_GID = "aa" * 16, "bb" * 16, "cc" * 16


def _bag_with_publishers(path, rogue=True):
    """The plant's and agent's complete episode, each message with its sender as the recorder
    keeps it (the plant's step 0 before the graph named it), and an impostor's copies of the
    plant's states (episode and steps the plant's, CO tripled) and statuses."""
    with BagWriter(path, custom_data={"steps": str(STEPS), "plant_episode": "1"}) as bag:
        bag.add_topic("/tunnel/state", "kac_msgs/msg/TunnelState")
        bag.add_topic("/agent/status", "kac_msgs/msg/LearnerStatus")
        for t in range(STEPS + 1):
            plant = (PLANT_GID, "" if t == 0 else "/tunnel_sim")
            bag.write("/tunnel/state", serialize_message(_tstate(t)), t * 10**9, publisher=plant)
            bag.write("/agent/status", serialize_message(_status(t)), t * 10**9,
                      publisher=(AGENT_GID, "/kac_agent"))
            if rogue and t > 0:
                bag.write("/tunnel/state", serialize_message(_tstate(t, co=3 * 24.0)), t * 10**9,
                          publisher=(ROGUE_GID, "/rogue"))
                bag.write("/agent/status", serialize_message(_status(t)), t * 10**9,
                          publisher=(ROGUE_GID + "01", "/rogue"))
    return path


def test_the_plants_states_are_told_by_publisher_and_an_impostors_are_dropped_and_counted(tmp_path):
    """Copies of the plant's own episode and steps from another publisher: the analysis keeps
    the plant's states and the agent's statuses, says in one line per topic what it dropped
    and from whom; stock readers still see every message; a recovered bag keeps the senders."""
    bag_dir = _bag_with_publishers(tmp_path / "rogue")
    with pytest.warns(analysis.PartialBagWarning) as caught:
        ep = analysis.load_episode(bag_dir)
    notes = [str(w.message) for w in caught]
    assert any(f"{STEPS} state message(s) from other publishers than tunnel_sim dropped "
               "(/rogue)" in n for n in notes), notes
    assert any(f"{STEPS} learner status message(s) from other publishers than kac_agent"
               in n for n in notes), notes
    assert len(ep["step"]) == STEPS + 1 and not ep["partial"]
    np.testing.assert_array_equal(ep["co_peak"], [_tstate(t).co_peak for t in range(STEPS + 1)])
    from mcap_ros2.reader import read_ros2_messages
    seen = sum(1 for m in read_ros2_messages(str(bag_dir / f"{bag_dir.name}_0.mcap"),
                                             topics=["/tunnel/state"]))
    assert seen == 2 * STEPS + 1
    # the same messages without their senders are two different states per step: refused
    with pytest.raises(analysis.BagRefused, match="duplicate state"):
        analysis.select_own([m.message for m in read_bag(bag_dir).topic("/tunnel/state")], [],
                            STEPS, plant_episode=1)
    # cut the file: recover keeps each sender's channel and counts the topic's messages once
    data = (bag_dir / f"{bag_dir.name}_0.mcap").read_bytes()
    (bag_dir / f"{bag_dir.name}_0.mcap").write_bytes(data[:len(data) * 3 // 4])
    report = recover_bag(bag_dir)
    recovered = read_bag(bag_dir).topic("/tunnel/state")
    assert report["per_topic"]["/tunnel/state"] == len(recovered)
    assert {m.publisher_node for m in recovered} == {"", "/tunnel_sim", "/rogue"}


def test_conflicting_duplicate_states_are_refused_identical_repeats_are_kept_once(tmp_path):
    same = _bag(tmp_path / "same", extra=[("/tunnel/state", _tstate(9), 9)])   # a republish
    ep = analysis.load_episode(same)
    assert len(ep["step"]) == STEPS + 1 and not ep["partial"]
    other = _bag(tmp_path / "other", extra=[("/tunnel/state", _tstate(9, co=99.0), 9)])
    with pytest.raises(analysis.BagRefused, match="1 duplicate state"):
        analysis.load_episode(other)


def test_a_republished_state_differing_only_in_the_plants_counters_is_one_step(tmp_path):
    """The plant republishes the awaited state with its counters as they are now: a command
    ignored or rejected meanwhile, or the fail-safe flag, changes the copy, not the step."""
    repeat = _tstate(9)
    repeat.commands_ignored, repeat.commands_rejected = 1, 2
    bag_dir = _bag(tmp_path / "counters", extra=[("/tunnel/state", repeat, 9)])
    ep = analysis.load_episode(bag_dir)
    assert len(ep["step"]) == STEPS + 1 and not ep["partial"]
    assert ep["commands_rejected"][9] == 0          # the first copy is kept
    assert analysis.tunnel_metrics(ep)["co_max"] > 0


def test_states_beyond_the_planned_steps_are_refused(tmp_path):
    bag_dir = _bag(tmp_path / "ep", planned=STEPS - 10)
    with pytest.raises(analysis.BagRefused, match="beyond the episode's"):
        analysis.load_episode(bag_dir)


# ------------------------------------------------------------------ a killed recorder process

def _open_recorder(bag_dir, stdin):
    """A recorder process recording /tunnel/state into ``bag_dir`` from its start (--open),
    and a publishing node on its domain: (process, context, node)."""
    domain = new_domain_id()
    rec = subprocess.Popen([sys.executable, "-m", "kac_tools.bags.recorder", "--open", str(bag_dir),
                            "--topic", "/tunnel/state=kac_msgs/msg/TunnelState"],
                           env=_env(domain), stdin=stdin, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    return rec, ctx, rclpy.create_node("fault_publisher", context=ctx)


def _matched_publisher(rec, node):
    """A reliable keep-all /tunnel/state publisher, once the recorder is ready and matched."""
    assert "ready" in read_until(rec, "ready", 60)
    pub = node.create_publisher(TunnelState, "/tunnel/state",
                                QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                           reliability=ReliabilityPolicy.RELIABLE))
    wait_for(lambda: pub.get_subscription_count() > 0, 60, what="recorder subscription")
    return pub


def test_killed_recorder_leaves_current_metadata_and_recover_makes_it_readable_by_stock_readers(tmp_path):
    bag_dir = tmp_path / "rec"
    rec, ctx, node = _open_recorder(bag_dir, subprocess.PIPE)
    n = 3000
    try:
        pub = _matched_publisher(rec, node)
        for t in range(n):
            pub.publish(_tstate(t, cells=66))
        # the recorder rewrites metadata.yaml with every progress line (0.5 s): it must come to
        # count every message while the recorder still runs
        wait_for(lambda: _meta_count(bag_dir) == n, 120, what="metadata.yaml counting all messages")
        rec.send_signal(signal.SIGKILL)
        rec.wait(30)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        if rec.poll() is None:
            rec.kill()
    f = bag_dir / "rec_0.mcap"
    from mcap.reader import make_reader
    with pytest.raises(Exception):                    # the crashed file: no summary, no footer
        with open(f, "rb") as fh:
            list(make_reader(fh).iter_messages())
    ours = read_bag(bag_dir)
    assert ours.truncated and 0 < len(ours.messages) <= n
    readable = len(ours.messages)
    report = recover_bag(bag_dir)
    assert report["truncated"] and report["messages"] == readable and report["metadata_messages"] == n
    # after recover: a finished file that the stock readers open, and metadata that counts it
    with open(f, "rb") as fh:
        steps = [m.step for _, _, m in _ros2_decoded(fh)]
    assert steps == list(range(readable))
    info = read_metadata(bag_dir)["rosbag2_bagfile_information"]
    assert info["message_count"] == readable
    assert [t["message_count"] for t in info["topics_with_message_count"]] == [readable]
    assert (bag_dir / "rec_0.mcap.orig").exists()
    assert recover_bag(bag_dir)["intact"]


def test_a_recorder_started_with_open_and_no_stdin_records_until_stopped(tmp_path):
    """``recorder --open BAG`` run from a script with stdin closed: the end of stdin does not
    stop it (it did: "ready", "stopped 0" and an empty bag); SIGINT does, with the bag closed."""
    bag_dir = tmp_path / "rec"
    rec, ctx, node = _open_recorder(bag_dir, subprocess.DEVNULL)
    try:
        pub = _matched_publisher(rec, node)
        for t in range(20):
            pub.publish(_tstate(t, cells=66))
        wait_for(lambda: _meta_count(bag_dir) == 20, 60, what="metadata.yaml counting 20 states")
        assert rec.poll() is None, "the recorder stopped at the end of stdin"
        rec.send_signal(signal.SIGINT)
        assert "stopped 20" in read_until(rec, "stopped", 60)
        assert rec.wait(30) == 0
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        if rec.poll() is None:
            rec.kill()
    assert [m.message.step for m in read_bag(bag_dir).messages] == list(range(20))


def _meta_count(bag_dir):
    try:
        return yaml.safe_load((bag_dir / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"]["message_count"]
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return -1


def _ros2_decoded(fh):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    reader = make_reader(fh, decoder_factories=[DecoderFactory()])
    assert reader.get_summary() is not None and reader.get_summary().statistics.message_count > 0
    for schema, channel, _, decoded in reader.iter_decoded_messages():
        yield schema, channel, decoded


def test_recover_command_line(tmp_path):
    bag_dir = _bag(tmp_path / "ep")
    f = bag_dir / "ep_0.mcap"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    r = subprocess.run([sys.executable, "-m", "kac_tools.bags.bag", "recover", str(bag_dir)],
                       env=_env(new_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "recovered" in r.stdout and "truncated" in r.stdout
    with open(f, "rb") as fh:
        assert sum(1 for _ in _ros2_decoded(fh)) > 0
