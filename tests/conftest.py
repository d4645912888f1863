"""Test-wide setup.

The pure cores (kac_controller, tunnel_sim, crawler_sim, gym_sim) and kac_ros_common are imported straight from src/ so
their unit tests need no ROS build. Tests that start ROS nodes use the built workspace
(ros2_ws/install) through the helpers in tests/ros_helpers.py.

Markers (pytest.ini): ``ros`` on every test that starts ROS nodes or needs rclpy / the built
workspace, ``ray`` on every test that starts Ray, ``slow`` on a test over about 10 s.
``bash scripts/test.sh --fast`` runs the rest (-m "not ros and not ray"). The markers are
enforced here: a test without ``ros`` that calls a ROS helper (tests/ros_helpers.py) or whose
processes create a Fast DDS participant fails, and so does a test without ``ray`` whose
processes start a Ray.
"""
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE = ("kac_controller", "tunnel_sim", "crawler_sim", "gym_sim", "kac_ros_common", "kac_tools")
for path in [ROOT / "src" / pkg for pkg in PURE]:
    path = str(path)
    if path not in sys.path:
        sys.path.insert(0, path)

# DDS must never leave this machine: discovery stays on localhost.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


# Scheduling under pytest-xdist, `--dist loadgroup` (scripts/test.sh): the tests that start Ray
# run on one worker, one after the other (one local Ray at a time on this machine's 2 cores,
# and tests/test_sweep.py's one Ray for all its tests), the tests on the tools' recorded runs
# (tests/tools/conftest.py) on one worker, so that the session fixture records them once, and
# so do the tests of one explicit xdist_group. xdist 3.8's own loadgroup does not group under
# pytest 9 (it renames item._nodeid, which pytest 9 no longer reads), so the workers write
# each test's group to a file and the controller schedules by it (a LoadScopeScheduling whose
# scope is the group, or the test itself).
_GROUPS_DIR = pytest.StashKey[str]()


def _group(item) -> str | None:
    mark = item.get_closest_marker("xdist_group")
    if mark is not None:
        return str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
    if item.get_closest_marker("ray") is not None:
        return "ray"
    if "recorded_runs" in getattr(item, "fixturenames", ()):
        return "recorded_runs"
    return None


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """Controller: where the workers write their tests' groups."""
    config = node.config
    if _GROUPS_DIR not in config.stash:
        config.stash[_GROUPS_DIR] = tempfile.mkdtemp(prefix="kac_xdist_groups_")
    node.workerinput["kac_groups_dir"] = config.stash[_GROUPS_DIR]


def pytest_collection_modifyitems(config, items):
    """Worker: each test's group (none: the test is its own unit of work)."""
    groups_dir = getattr(config, "workerinput", {}).get("kac_groups_dir")
    if groups_dir is None:
        return
    groups = {item.nodeid: f"group:{g}" for item in items if (g := _group(item)) is not None}
    out = Path(groups_dir) / f"{config.workerinput['workerid']}.json"
    out.with_suffix(".tmp").write_text(json.dumps(groups))
    out.with_suffix(".tmp").replace(out)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """Controller, `--dist loadgroup`: schedule by the groups the workers wrote."""
    if config.getoption("dist", "no") != "loadgroup" or _GROUPS_DIR not in config.stash:
        return None
    from xdist.scheduler import LoadScopeScheduling
    groups_dir = Path(config.stash[_GROUPS_DIR])

    class ByGroup(LoadScopeScheduling):
        # called once every worker has finished its collection, so every file is there
        _groups: dict[str, str] | None = None

        def _split_scope(self, nodeid: str) -> str:
            if self._groups is None:
                self._groups = {}
                for path in sorted(groups_dir.glob("*.json")):
                    self._groups.update(json.loads(path.read_text()))
            return self._groups.get(nodeid, nodeid)

    return ByGroup(config, log)


def pytest_unconfigure(config):
    if _GROUPS_DIR in config.stash:
        shutil.rmtree(config.stash[_GROUPS_DIR], ignore_errors=True)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """The running test and its markers, for the ROS helpers' marker check."""
    import ros_helpers
    ros_helpers.running = (item.nodeid, {m.name for m in item.iter_markers()})
    try:
        yield
    finally:
        ros_helpers.running = None


def pytest_sessionfinish(session):
    """The Fast DDS files of processes that outlived their test (a module fixture's nodes)."""
    import ros_helpers
    if ros_helpers.dds_files.names:
        ros_helpers.dds_files.clean(wait_live_s=5.0)


@pytest.fixture(autouse=True)
def _clean_up_after_nodes(request):
    """After each test: the Fast DDS shared-memory files its processes left (by pid), and the
    ROS domains it held. A test without the ``ros`` marker whose processes (itself included)
    created a Fast DDS participant or imported rclpy fails, and one without ``ray`` whose
    processes started a Ray."""
    from ros_helpers import dds_files, release_domains
    marks = {m.name for m in request.node.iter_markers()}
    dds_files.start()
    dds_files.begin_test()
    had_rclpy = "rclpy" in sys.modules
    yield
    new_dds, new_ray = dds_files.end_test()
    dds_files.clean()
    release_domains()
    unmarked = []
    if "ros" not in marks and (new_dds or (not had_rclpy and "rclpy" in sys.modules)):
        what = "created a Fast DDS participant" if new_dds else "imported rclpy"
        unmarked.append(("ros", f"{what} (ROS 2)"))
    if "ray" not in marks and new_ray:
        unmarked.append(("ray", "started a Ray (raylet / gcs_server)"))
    if unmarked:
        pytest.fail("; ".join(f"this test or a process it started {what} but the test is not "
                              f"marked `{m}`: add `pytestmark = pytest.mark.{m}` to its module or "
                              f"`@pytest.mark.{m}` to it (pytest.ini)" for m, what in unmarked),
                    pytrace=False)
