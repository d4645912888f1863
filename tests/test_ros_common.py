"""kac_ros_common.runtime.publish_waiting against a stand-in publisher whose writer history is
full for a given number of attempts (the DDS case is in test_system.py)."""
import pytest

from ros_helpers import require_ros

require_ros()

from kac_ros_common import runtime  # noqa: E402


class FullHistoryPublisher:
    """Refuses the first ``refusals`` writes the way rclpy does when Fast DDS's write fails."""
    topic_name = "/t"

    def __init__(self, refusals: int):
        self.refusals = refusals
        self.attempts = 0
        self.published = []

    def publish(self, msg):
        self.attempts += 1
        if self.attempts <= self.refusals:
            raise runtime._rclpy.RCLError("Failed to publish: cannot publish data")
        self.published.append(msg)


class Log:
    def __init__(self):
        self.warnings, self.infos = [], []

    def warning(self, text):
        self.warnings.append(text)

    def info(self, text):
        self.infos.append(text)


# warnings: on the first refusal and on every 50th (WAIT_LOG_EVERY) after it, not on each
@pytest.mark.parametrize("refusals, warnings", [(0, 0), (1, 1), (49, 1), (50, 2), (120, 3)])
def test_retries_until_the_write_goes_through_once(refusals, warnings, monkeypatch):
    assert runtime.WAIT_LOG_EVERY == 50
    monkeypatch.setattr(runtime.rclpy, "ok", lambda: True)
    pub, log = FullHistoryPublisher(refusals), Log()
    assert runtime.publish_waiting(pub, "sample", log) == refusals
    assert pub.published == ["sample"]                   # exactly once, never dropped
    assert pub.attempts == refusals + 1
    assert len(log.warnings) == warnings
    assert len(log.infos) == (1 if refusals else 0)


def test_gives_up_when_rclpy_shuts_down(monkeypatch):
    monkeypatch.setattr(runtime.rclpy, "ok", lambda: False)
    pub = FullHistoryPublisher(refusals=10)
    with pytest.raises(runtime._rclpy.RCLError):
        runtime.publish_waiting(pub, "sample", Log())
    assert pub.attempts == 1 and pub.published == []
