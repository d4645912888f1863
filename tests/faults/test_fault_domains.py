"""Fault injection, ROS domains: two runs on one ROS_DOMAIN_ID, and a foreign node on a run's
topics. A run holds its domain (a lock) while it runs, a second run given the same domain
fails at once, and an episode never starts with a foreign participant on the domain."""
import subprocess
import sys

import pytest

from ros_helpers import new_domain_id, read_until, require_ros, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.msg import TunnelState  # noqa: E402
from kac_tools.reports import analysis  # noqa: E402
from kac_tools.runs.orchestrate import (RunFailed, RunSpec, foreign_participants,  # noqa: E402
                                   reserve_domain, run)

STEPS = 120


# ------------------------------------------------------------------ the picker (plain functions)

def test_a_held_domain_is_refused_naming_the_holder_and_skipped_by_the_picker(tmp_path):
    a = reserve_domain(205, lock_dir=tmp_path)
    with pytest.raises(RunFailed, match=r"ROS_DOMAIN_ID 205 is in use by another run \(pid \d+"):
        reserve_domain(205, lock_dir=tmp_path, allow_own=False)
    borrowed = reserve_domain(205, lock_dir=tmp_path)   # this process holds it: lent
    borrowed.release()                                   # a no-op: the owner still holds it
    with pytest.raises(RunFailed):
        reserve_domain(205, lock_dir=tmp_path, allow_own=False)
    picked = [reserve_domain(domains=range(205, 208), lock_dir=tmp_path) for _ in range(2)]
    assert sorted(p.domain for p in picked) == [206, 207]
    with pytest.raises(RunFailed, match="no free ROS_DOMAIN_ID"):
        reserve_domain(domains=range(205, 208), lock_dir=tmp_path)
    a.release()
    assert reserve_domain(205, lock_dir=tmp_path).domain == 205


def test_a_domain_held_by_another_process_is_refused_until_it_ends(tmp_path):
    code = ("import sys; sys.path.insert(0, sys.argv[2]); from pathlib import Path; "
            "from kac_tools.runs.orchestrate import reserve_domain; "
            "lease = reserve_domain(211, lock_dir=Path(sys.argv[1])); print('held', flush=True); "
            "sys.stdin.readline()")
    from ros_helpers import ROOT
    holder = subprocess.Popen([sys.executable, "-c", code, str(tmp_path), str(ROOT / "src" / "kac_tools")],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert "held" in read_until(holder, "held", 60)
        with pytest.raises(RunFailed, match=f"pid {holder.pid}"):
            reserve_domain(211, lock_dir=tmp_path)
    finally:
        holder.stdin.close()
        holder.wait(30)
    assert reserve_domain(211, lock_dir=tmp_path).domain == 211   # freed when the process ended


def test_foreign_participants_are_named():
    own = {"kac_agent": "agent", "tunnel_sim": "plant", "kac_recorder": "r", "kac_orchestrator": "o"}
    expected = {"/tunnel/state": ["tunnel_sim"], "/tunnel/jet_fan_command": ["kac_agent"]}
    clean = foreign_participants(["kac_agent", "tunnel_sim", "kac_recorder", "kac_orchestrator"],
                                 {"/tunnel/state": ["tunnel_sim"], "/tunnel/jet_fan_command": ["kac_agent"]},
                                 {"/tunnel/state": ["kac_agent", "kac_recorder"]}, own, expected)
    assert clean == []
    second_run = foreign_participants(
        ["kac_agent", "kac_agent", "tunnel_sim", "tunnel_sim", "kac_recorder", "kac_orchestrator"],
        {"/tunnel/state": ["tunnel_sim", "tunnel_sim"], "/tunnel/jet_fan_command": ["kac_agent"]},
        {}, own, expected)
    assert "2 nodes named kac_agent" in " ".join(second_run)
    assert "/tunnel/state has publisher(s) ['tunnel_sim'] besides" in " ".join(second_run)
    rogue = foreign_participants(["rogue", "tunnel_sim"], {"/tunnel/state": ["tunnel_sim", "rogue"]},
                                 {"/tunnel/jet_fan_command": ["rogue"]}, own, expected)
    assert any("foreign node rogue" in p for p in rogue)
    assert any("['rogue'] besides" in p for p in rogue)
    assert any("foreign subscriber(s) ['rogue']" in p for p in rogue)
    # a `ros2 topic echo` (the command line's hidden node) only reads: not foreign
    watched = foreign_participants(["kac_agent", "tunnel_sim", "_ros2cli_4711"],
                                   {"/tunnel/state": ["tunnel_sim"],
                                    "/tunnel/jet_fan_command": ["kac_agent"]},
                                   {"/tunnel/state": ["kac_agent", "_ros2cli_4711"]}, own, expected)
    assert watched == []


# ------------------------------------------------------------------ orchestrated runs

def _spec(tmp_path, name, domain, steps=STEPS):
    return RunSpec(task="tunnel", controller="fixed", episodes=1, steps=steps, seed=4,
                   out_dir=tmp_path / name, domain_id=domain)


def test_a_second_run_on_the_same_domain_fails_at_once_and_the_first_is_untouched(tmp_path):
    from kac_tools.runs.orchestrate import LOCK_DIR
    from ros_helpers import ROOT, ros_env
    env = ros_env(new_domain_id())
    domain = new_domain_id(hold=False)   # the first run reserves it
    first = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "run_experiment.py"), "--task", "tunnel",
         "--controller", "fixed", "--episodes", "1", "--steps", "400", "--seed", "4",
         "--domain-id", str(domain), "--out", str(tmp_path), "--name", "a", "--no-summary",
         "--no-progress"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lock = LOCK_DIR / f"domain_{domain}.lock"

    def held_by_first():
        try:
            return lock.read_text().strip() == str(first.pid)
        except OSError:
            return False
    try:
        wait_for(lambda: held_by_first() or first.poll() is not None, 120,
                 what="the first run to hold its domain")
        assert first.poll() is None, first.stdout.read()
        with pytest.raises(RunFailed, match=f"ROS_DOMAIN_ID {domain} is in use by another run"):
            run(_spec(tmp_path, "b", domain), progress=False)
        out, _ = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, out
    assert not (tmp_path / "b" / "episode_000").exists()
    ep = analysis.load_episode(tmp_path / "a" / "episode_000")
    assert list(ep["step"]) == list(range(401)) and not ep["partial"]


def test_an_episode_does_not_start_with_a_foreign_node_on_the_state_topic(tmp_path):
    domain = new_domain_id()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    rogue = rclpy.create_node("fault_rogue", context=ctx)
    rogue.create_publisher(TunnelState, "/tunnel/state",
                           QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    try:
        with pytest.raises(RunFailed) as err:
            run(_spec(tmp_path, "r", domain), progress=False)
    finally:
        rogue.destroy_node()
        rclpy.shutdown(context=ctx)
    text = str(err.value)
    assert "foreign" in text and "fault_rogue" in text, text
    assert not list((tmp_path / "r").glob("episode_*/*.mcap")), "no episode was recorded"


# ------------------------------------------------------------------ the plant's own check

@pytest.mark.parametrize("task", ["tunnel", "crawler"])
def test_plant_refuses_a_reset_with_a_second_commander_naming_both(task):
    from kac_msgs.msg import JetFanCommand, MotorCommand
    from kac_msgs.srv import ResetEpisode
    from ros_helpers import ros2_command, ros_env, stop
    exe, topic, cmd_type = {"tunnel": ("tunnel_sim", "/tunnel/jet_fan_command", JetFanCommand),
                            "crawler": ("crawler_sim", "/crawler/motor_command", MotorCommand)}[task]
    domain = new_domain_id()
    plant = subprocess.Popen(ros2_command() + ["run", exe, exe, "--ros-args", "-p", "autostart:=false"],
                             env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=ctx)
    nodes = [rclpy.create_node(name, context=ctx) for name in ("fault_agent", "fault_rogue")]
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [n.create_publisher(cmd_type, topic, qos) for n in nodes]
    for n in nodes:
        executor.add_node(n)
    client = nodes[0].create_client(ResetEpisode, f"/{exe}/reset")
    replies = []

    def reset():
        future = client.call_async(ResetEpisode.Request(seed=3))
        wait_for(future.done, 30, spin=lambda: executor.spin_once(timeout_sec=0.05), what="reply")
        replies.append(future.result())
        return future.result()
    try:
        wait_for(lambda: client.wait_for_service(timeout_sec=0.1), 60, what="reset service")
        wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs), 60,
                 spin=lambda: executor.spin_once(timeout_sec=0.05), what="both commanders matched")
        # the plant's view of the graph (node names last) can lag ours: ask until it refuses
        # naming the rogue
        wait_for(lambda: not reset().success and "/fault_rogue" in replies[-1].message, 30,
                 what="a reset refused naming the rogue")
        text = replies[-1].message
        assert "foreign publisher on " + topic in text and "/fault_agent" in text and "/fault_rogue" in text, text
        executor.remove_node(nodes[1])
        nodes[1].destroy_node()
        wait_for(lambda: reset().success, 30, what="a reset once the rogue has left")
    finally:
        executor.shutdown()
        nodes[0].destroy_node()
        rclpy.shutdown(context=ctx)
        stop(plant)
