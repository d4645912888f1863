"""Fast DDS shared-memory files of killed processes are found by pid and removed
(kac_tools.runs.shm), and files of live processes are never touched."""
import os
import signal
import subprocess
import sys

import pytest

from ros_helpers import new_domain_id, read_until, require_ros, ros_env

pytestmark = pytest.mark.ros

require_ros()

from kac_tools.runs import shm  # noqa: E402

PARTICIPANT = """
import rclpy, time
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("shm_probe")
node.create_publisher(String, "probe", 10)
node.create_subscription(String, "probe", lambda m: None, 10)
print("up", flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def _participant(domain):
    return subprocess.Popen([sys.executable, "-c", PARTICIPANT], env=ros_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _existing(names):
    return sorted(p.name for n in names for p in shm.files_of(n) if p.exists())


def test_killed_participant_files_are_removed_and_a_live_participants_kept():
    domain = new_domain_id()
    victim, bystander = _participant(domain), _participant(new_domain_id())
    try:
        for proc in (victim, bystander):
            assert "up" in read_until(proc, "up", timeout=60), "participant did not start"
        kept = shm.owned_shm(shm.group_pids(bystander.pid))
        owned = shm.kill_group(victim.pid)
        victim.wait(10)
        assert owned and kept
        assert not owned & kept
        # Fast DDS does not remove a killed process's files: they are all still there
        assert _existing(owned), "nothing of the killed participant was left to clean"
        removed = shm.remove_unused(owned | kept)
        assert sorted(removed) == sorted(owned)
        assert _existing(owned) == []
        assert _existing(kept), "a live participant's files were removed"
        assert shm.owned_shm(shm.group_pids(bystander.pid)) == kept
    finally:
        for proc in (victim, bystander):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                proc.wait(10)
        shm.remove_unused(kept)
