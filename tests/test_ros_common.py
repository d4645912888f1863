"""kac_ros_common.runtime.publish_waiting against a stand-in publisher whose writer history is
full for a given number of attempts, on a simulated clock (the DDS case is in test_system.py)."""
import math

import pytest

from ros_helpers import require_ros

pytestmark = pytest.mark.ros

require_ros()

from rclpy.executors import ExternalShutdownException  # noqa: E402

from kac_ros_common import runtime  # noqa: E402


class SimClock:
    def __init__(self):
        self.now = 0.0
        self.sleeps = []

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.sleeps.append(seconds)
        self.now += seconds


class FullHistoryPublisher:
    """Refuses the first ``refusals`` writes the way rclpy does when Fast DDS's write fails,
    each refusal taking ``block_s`` of (simulated) time, like Fast DDS's max_blocking_time (100 ms;
    0.125 s here, exact in binary, so the expected counts below are not at the mercy of rounding)."""
    topic_name = "/t"

    def __init__(self, clock: SimClock, refusals: float, block_s: float = 0.125):
        self.clock, self.refusals, self.block_s = clock, refusals, block_s
        self.attempts = 0
        self.published = []

    def publish(self, msg):
        self.attempts += 1
        if self.attempts <= self.refusals:
            self.clock.now += self.block_s
            raise runtime._rclpy.RCLError("Failed to publish: cannot publish data")
        self.published.append(msg)


class Log:
    def __init__(self):
        self.warnings, self.infos, self.errors = [], [], []

    def warning(self, text):
        self.warnings.append(text)

    def info(self, text):
        self.infos.append(text)

    def error(self, text):
        self.errors.append(text)


@pytest.fixture
def running(monkeypatch):
    monkeypatch.setattr(runtime.rclpy, "ok", lambda: True)


def _publish(pub, clock, log, **kw):
    return runtime.publish_waiting(pub, "sample", log, clock=clock, sleep=clock.sleep, **kw)


# 0.125 s per refusal; a warning on the first refusal and then once per 5 s (WARN_EVERY_S):
# refusal k ends at 0.125 k s, so the 2nd warning is at refusal 41 (5.125 s - 0.125 s >= 5 s)
@pytest.mark.parametrize("refusals, warnings", [(0, 0), (1, 1), (40, 1), (41, 2), (120, 3)])
def test_retries_until_the_write_goes_through_once(refusals, warnings, running):
    assert runtime.WARN_EVERY_S == 5.0
    clock, log = SimClock(), Log()
    pub = FullHistoryPublisher(clock, refusals)
    assert _publish(pub, clock, log) == refusals
    assert pub.published == ["sample"]                   # exactly once, never dropped
    assert pub.attempts == refusals + 1
    assert len(log.warnings) == warnings
    assert len(log.infos) == (1 if refusals else 0)
    assert clock.sleeps == []                            # Fast DDS's own block paces the retries


def test_an_immediate_refusal_is_followed_by_a_pause(running):
    """A write that fails at once (no Fast DDS block) must not turn the retry into a busy loop."""
    clock, log = SimClock(), Log()
    pub = FullHistoryPublisher(clock, refusals=30, block_s=0.0)
    assert _publish(pub, clock, log) == 30
    assert clock.sleeps == [runtime.RETRY_PAUSE_S] * 30
    assert pub.published == ["sample"]


def test_gives_up_after_the_limit_and_raises(running):
    clock, log = SimClock(), Log()
    pub = FullHistoryPublisher(clock, refusals=math.inf)
    with pytest.raises(runtime._rclpy.RCLError):
        _publish(pub, clock, log, give_up_s=3.0)
    # refusal k ends at 0.125 k s; the first past 3 s of waiting is refusal 25 (3.125 s)
    assert pub.attempts == 25 and pub.published == []
    assert len(log.errors) == 1 and "giving up" in log.errors[0]


def test_a_shutdown_while_waiting_is_a_normal_stop(monkeypatch):
    monkeypatch.setattr(runtime.rclpy, "ok", lambda: False)
    clock = SimClock()
    pub = FullHistoryPublisher(clock, refusals=10)
    with pytest.raises(ExternalShutdownException):
        _publish(pub, clock, Log())
    assert pub.attempts == 1 and pub.published == []


# ---------------------------------------------------------------- run_node's stop signals
NODE_SCRIPT = """
import os, signal, sys
from rclpy.node import Node as RosNode
from kac_ros_common.runtime import run_node

class Node(RosNode):
    executor_kind = "single_threaded"
    def __init__(self):
        super().__init__("stop_signal_probe")
        self.create_timer(0.05, self.announce)
    def announce(self):
        print("spinning", flush=True)

def finish(node):
    # the second copy of the stop signal arrives while the node saves what it keeps
    os.kill(os.getpid(), signal.SIG{second})
    for _ in range(1000):        # give a pending handler every chance to run
        sum(range(100))
    with open(sys.argv[1], "w") as f:
        f.write("saved")
    return 0

sys.exit(run_node("probe", Node, finish=finish))
"""


@pytest.mark.parametrize("first,second", [("INT", "INT"), ("TERM", "INT"), ("INT", "TERM")])
def test_a_second_stop_signal_during_finish_does_not_stop_the_save(tmp_path, first, second):
    import signal
    import subprocess
    import sys

    from ros_helpers import new_domain_id, read_until, ros_env
    script = tmp_path / "probe.py"
    script.write_text(NODE_SCRIPT.replace("{second}", second))
    saved = tmp_path / "saved.txt"
    proc = subprocess.Popen([sys.executable, str(script), str(saved)], text=True,
                            env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        assert "spinning" in read_until(proc, "spinning", 60)
        proc.send_signal(getattr(signal, f"SIG{first}"))
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert saved.read_text() == "saved"
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out


HANGING_FINISH = """
import sys, time
from rclpy.node import Node as RosNode
from kac_ros_common import runtime

runtime.STOP_REPORT_S = 0.5
err = open(sys.argv[1], "w")
sys.stderr = err
import os
os.dup2(err.fileno(), 2)     # faulthandler writes to file descriptor 2

class Node(RosNode):
    executor_kind = "events"
    def __init__(self):
        super().__init__("stop_report_probe")
        self.create_timer(0.05, lambda: print("spinning", flush=True))

def finish(node):
    # a shutdown step that hangs: wait (bounded) until the stack dump is in the log
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if "most recent call first" in open(sys.argv[1]).read():
            return 0
        time.sleep(0.05)
    return 7

sys.exit(runtime.run_node("probe", Node, finish=finish))
"""


def test_a_node_slow_to_stop_writes_where_it_is_to_its_log(tmp_path):
    import signal
    import subprocess
    import sys

    from ros_helpers import new_domain_id, read_until, ros_env
    script, log = tmp_path / "probe.py", tmp_path / "stderr.txt"
    script.write_text(HANGING_FINISH)
    proc = subprocess.Popen([sys.executable, str(script), str(log)], text=True,
                            env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        assert "spinning" in read_until(proc, "spinning", 60)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert proc.returncode == 0, text
    assert "most recent call first" in text and "in finish" in text, text
