"""Fault injection through an orchestrated run: the recorder process is killed (SIGKILL) in the
middle of an episode. The run fails naming the recorder, its report says the bag is truncated
and how many steps were saved, and the bag is left as a finished file that the stock mcap
reader opens, holding exactly those steps."""
import os
import re
import signal
import threading
import time

import pytest

from ros_helpers import new_domain_id, require_ros

pytestmark = pytest.mark.ros

require_ros()

from kac_tools.runs.orchestrate import RunFailed, RunSpec, run  # noqa: E402

STEPS = 3000


def _recording(out):
    """States the recorder reports in its latest progress line (its own log)."""
    try:
        lines = (out / "logs" / "recorder.log").read_text().splitlines()
    except OSError:
        return 0
    found = [int(m.group(1)) for line in lines if line.startswith("progress")
             for m in [re.search(r"/tunnel/state=(\d+)", line)] if m]
    return found[-1] if found else 0


def test_killed_recorder_run_reports_steps_saved_and_leaves_a_readable_bag(tmp_path):
    out = tmp_path / "run"
    spec = RunSpec(task="tunnel", controller="fixed", episodes=1, steps=STEPS, seed=2,
                   out_dir=out, domain_id=new_domain_id())
    killed = threading.Event()

    def kill_when_recording(pids):
        def wait_and_kill():
            deadline = time.monotonic() + 300
            while _recording(out) < 400:   # a few chunks written
                if time.monotonic() > deadline:
                    return
                time.sleep(0.05)
            os.killpg(pids["recorder"], signal.SIGKILL)   # ros2 run and the recorder with it
            killed.set()
        threading.Thread(target=wait_and_kill, daemon=True).start()

    with pytest.raises(RunFailed) as err:
        run(spec, progress=False, on_started=kill_when_recording)
    assert killed.is_set(), "the recorder was not killed: the run failed for another reason"
    text = str(err.value)
    assert "recorder exited with code -9" in text, text
    m = re.search(r"truncated \(the recorder did not close it\): (\d+) of (\d+) steps saved", text)
    assert m, text
    saved, planned = int(m.group(1)), int(m.group(2))
    assert planned == STEPS + 1 and 0 < saved < planned
    # the bag is now a finished MCAP file: the stock reader reads exactly the steps reported
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag = out / "episode_000"
    with open(bag / "episode_000_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        steps = {msg.step for _, _, _, msg in reader.iter_decoded_messages(topics=["/tunnel/state"])}
    assert steps == set(range(saved))
    # and so does rosbags (an independent rosbag2 reader): metadata.yaml and the file agree
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as rb:
        states = [c for c in rb.connections if c.topic == "/tunnel/state"]
        rb_steps = {rb.deserialize(raw, c.msgtype).step for c, _, raw in rb.messages(connections=states)}
        assert states and rb.message_count >= saved
    assert rb_steps == set(range(saved))
    from kac_tools.reports import analysis
    with pytest.warns(analysis.PartialBagWarning, match=f"{planned - saved} of the planned {planned} missing"):
        ep = analysis.load_episode(bag)
    with pytest.raises(analysis.PartialEpisode):
        analysis.tunnel_metrics(ep)


# ------------------------------------------------ a node that does not stop cleanly is reported
STUBBORN = """
import signal, sys, time
signal.signal(signal.SIGINT, {handler})
print("ready", flush=True)
while True:
    time.sleep(0.05)
"""


@pytest.mark.parametrize("handler,timeout,expected", [
    ("lambda *_: sys.exit(3)", 60.0, "exited with code 3 while stopping"),
    ("signal.SIG_IGN", 1.0, "did not stop within 1 s of Ctrl-C and was killed"),
])
def test_a_child_that_fails_or_hangs_at_stop_is_reported(tmp_path, handler, timeout, expected):
    """Child.stop is what the orchestrator checks after the last episode: a node that must be
    killed, or exits non-zero, may have lost what it saves at shutdown (the learner state)."""
    import sys

    from kac_tools.runs.orchestrate import Child
    script = tmp_path / "node.py"
    script.write_text(STUBBORN.replace("{handler}", handler))
    child = Child("agent", [sys.executable, str(script)], dict(os.environ), tmp_path / "agent.log",
                  control=True)
    child.expect("ready", 60)
    problem = child.stop(timeout=timeout)
    assert problem.startswith(f"agent {expected}"), problem
    assert str(tmp_path / "agent.log") in problem
    assert not child.alive()


def test_a_child_that_stops_cleanly_reports_nothing(tmp_path):
    import sys

    from kac_tools.runs.orchestrate import Child
    script = tmp_path / "node.py"
    script.write_text(STUBBORN.replace("{handler}", "lambda *_: sys.exit(0)"))
    child = Child("plant", [sys.executable, str(script)], dict(os.environ), tmp_path / "plant.log",
                  control=True)
    child.expect("ready", 60)
    assert child.stop(timeout=60.0) == ""
