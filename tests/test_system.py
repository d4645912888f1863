"""Issue 6: the running system - plant, agent and recorder as real ROS 2 processes over DDS.

Each test runs the orchestrator on a ROS_DOMAIN_ID of its own, for short lockstep episodes."""
import math
import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env

pytestmark = pytest.mark.ros

require_ros()

from mcap_ros2.reader import read_ros2_messages  # noqa: E402

from kac_tools.runs import shm  # noqa: E402
from kac_tools.runs.orchestrate import RunFailed, RunSpec, recorded_steps, run  # noqa: E402

STEPS = 150


def _agent_alone(spec_kw: dict) -> dict:
    """``spec_kw`` with the plant's fail-safe timeout at the run's step timeout (unless given):
    the tests that assert every step was the agent's do not depend on how long the agent may
    pause on a busy host, since a silence long enough for a fail-safe step fails the run anyway
    (the fail-safe itself is test_killed_agent_triggers_fail_safe_and_is_reported's)."""
    return {"command_timeout_s": spec_kw.get("step_timeout_s", RunSpec.step_timeout_s), **spec_kw}


def _run(tmp_path, task, controller="kernel_ac_main", steps=STEPS, episodes=1, seed=3, name="run", **kw):
    spec = RunSpec(task=task, controller=controller, episodes=episodes, steps=steps, seed=seed,
                   out_dir=tmp_path / name, domain_id=new_domain_id(), **_agent_alone(kw))
    return run(spec, progress=False)


def _decoded(bag_dir, topic, republished: bool = False):
    """A topic's messages from a bag, with the republished copies dropped unless
    ``republished``: the plant republishes a state it got no answer to within
    republish_period (with its /clock), and the agent answers it again, so on a loaded machine
    a step can appear twice. A copy repeats the message before it exactly; anything else
    repeated is a real duplicate and stays."""
    files = sorted(bag_dir.glob("*.mcap"))
    msgs = [m.ros_msg for m in read_ros2_messages(str(files[0]), topics=[topic])]
    if republished:
        return msgs
    return [m for i, m in enumerate(msgs) if i == 0 or m != msgs[i - 1]]


def _replay_tunnel(states, commands, seed):
    """The plant's own computation of the same episode: the in-process plant, same seed, fed the
    recorded commands."""
    from tunnel_sim.plant import TunnelPlant
    plant = TunnelPlant(seed=seed)
    first = plant.reset(seed)
    peaks = [first.co_peak_ppm]
    by_step = {c.step: c for c in commands}
    for step in range(len(states) - 1):
        peaks.append(plant.step(int(by_step[step].fan_count)).co_peak_ppm)
    return np.array(peaks)


def test_tunnel_episode_recorded_once_per_step_and_matches_plant(tmp_path):
    [bag] = _run(tmp_path, "tunnel")
    states = _decoded(bag, "/tunnel/state")
    statuses = _decoded(bag, "/agent/status")
    commands = _decoded(bag, "/tunnel/jet_fan_command")
    assert [s.step for s in states] == list(range(STEPS + 1)), "every step exactly once"
    assert [s.step for s in statuses] == list(range(STEPS + 1))
    assert sorted({c.step for c in commands}) == list(range(STEPS + 1))
    assert not any(s.fail_safe for s in states)
    # sim time: one second per control step, one plant minute per step
    stamps = np.array([s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in states])
    assert np.allclose(np.diff(stamps), 1.0)
    assert np.allclose(np.diff([s.plant_time for s in states]), 60.0)
    clock = _decoded(bag, "/clock")
    assert len(clock) >= STEPS
    # the learner learned at every step after the first, and TD errors are finite
    assert all(s.controller == "kernel_ac_main" for s in statuses)
    assert all(math.isfinite(s.td_error) for s in statuses[1:])
    # contents match the plant's own computation of the same episode
    peaks = _replay_tunnel(states, commands, seed=3)
    assert np.array_equal(peaks, [s.co_peak for s in states])


@pytest.mark.parametrize("executor", ["events", "single_threaded"])
def test_crawler_episode_through_dds(tmp_path, executor):
    # agent parameters given on the command line reach the agent and the bag's metadata; either
    # executor serves the reset services and the lockstep loop
    params = {"critic.window": 20, "actor.alpha": 0.01, "executor": executor}
    [bag] = _run(tmp_path, "crawler", steps=STEPS, agent_params=params,
                 plant_params={"executor": executor})
    states = _decoded(bag, "/crawler/state")
    commands = {c.step: list(c.direction) for c in _decoded(bag, "/crawler/motor_command")}
    assert [s.step for s in states] == list(range(STEPS + 1))
    import json
    from kac_tools.bags.bag import read_metadata
    custom = read_metadata(bag)["rosbag2_bagfile_information"]["custom_data"]
    assert json.loads(custom["agent_params"]) == params
    assert all(s.window_size == 20 for s in _decoded(bag, "/agent/status")[1:])
    from crawler_sim.plant import CrawlerPlant
    plant = CrawlerPlant(seed=3)
    plant.reset(3)
    for s in states[1:]:
        r = plant.step(commands[s.step - 1])
        assert r.body_position == s.body_position and list(r.joint_angle) == list(s.joint_angle)


@pytest.mark.slow
def test_same_seed_same_bag_contents(tmp_path):
    def contents(bag):
        out = []
        for topic in ("/tunnel/state", "/tunnel/jet_fan_command", "/agent/status"):
            for m in _decoded(bag, topic):
                fields = {f: getattr(m, f) for f in m.__slots__} if hasattr(m, "__slots__") else vars(m)
                fields = {k: v for k, v in fields.items() if k != "critic_solve_time"}  # wall time
                out.append((topic, repr(sorted(fields.items(), key=lambda kv: kv[0]))))
        return out
    [a] = _run(tmp_path, "tunnel", steps=60, name="a", seed=11)
    [b] = _run(tmp_path, "tunnel", steps=60, name="b", seed=11)
    [c] = _run(tmp_path, "tunnel", steps=60, name="c", seed=12)
    assert contents(a) == contents(b)
    assert contents(a) != contents(c)


def test_each_bag_holds_exactly_its_own_episode(tmp_path):
    """Three episodes in one run: every per-step topic of every bag has each step of that
    episode exactly once; nothing of one episode spills into the next bag (the recorder can lag
    on one topic while the others are complete). The spill showed only with two runs at a time
    saturating both cores, so this guards the invariant rather than reproducing that load."""
    steps = 400
    bags = _run(tmp_path, "tunnel", controller="kernel_ac_main", steps=steps, episodes=3, seed=5)
    from kac_tools.bags.bag import read_metadata
    for episode, bag in enumerate(bags):
        info = read_metadata(bag)["rosbag2_bagfile_information"]
        counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
        for topic in ("/tunnel/state", "/tunnel/jet_fan_command", "/agent/status", "/clock"):
            # every message in the bag is in the metadata; republished copies count too
            assert counts[topic] == len(_decoded(bag, topic, republished=True)), (episode, topic)
            assert len(_decoded(bag, topic)) == steps + 1, (episode, topic, counts)
        states = _decoded(bag, "/tunnel/state")
        assert [s.step for s in states] == list(range(steps + 1))
        assert len({s.episode for s in states}) == 1
        assert [c.step for c in _decoded(bag, "/tunnel/jet_fan_command")] == list(range(steps + 1))


STALL_S = 1.0   # about 1,000 steps of backlog; a full writer history is the capped test below
WAIT_LOGGED = "waits for a reader to catch up"   # kac_ros_common.runtime.publish_waiting
FREEZE_MAX_S = 45.0   # longest freeze waiting for a log line; below the republish period used


def _run_with_frozen_recorder(out, stall_s: float | None = None, until_logged: str | None = None,
                              steps: int = 4000, **spec_kw):
    """A lockstep tunnel episode whose recorder is frozen (SIGSTOP) once 200 steps are
    recorded, while the plant and agent go on; returns its bag.

    The freeze lasts ``stall_s`` seconds, or, with ``until_logged``, until the plant's or the
    agent's log holds that text (at most FREEZE_MAX_S; the test fails if it never appears). The
    recorder is always released (SIGCONT), also when the run fails."""
    spec = RunSpec(task="tunnel", controller="fixed", episodes=1, steps=steps, seed=2,
                   out_dir=out, domain_id=new_domain_id(), **_agent_alone(
                       {"step_timeout_s": 90.0, **spec_kw}))
    frozen = threading.Event()
    released = []
    run_over = threading.Event()
    logs = [out / "logs" / "plant.log", out / "logs" / "agent.log"]

    def logged() -> bool:
        return any(until_logged in (p.read_text(errors="replace") if p.exists() else "")
                   for p in logs)

    def stall_recorder_later(pids):
        def staller():
            deadline = time.monotonic() + 90
            while recorded_steps(out, steps, "/tunnel/state") <= 200:
                if run_over.is_set() or time.monotonic() > deadline:
                    return
                time.sleep(0.05)
            os.killpg(pids["recorder"], signal.SIGSTOP)   # ros2 run and the recorder with it
            frozen.set()
            try:
                if until_logged is None:
                    run_over.wait(stall_s)
                    released.append(not run_over.is_set())
                    return
                deadline = time.monotonic() + FREEZE_MAX_S
                while not run_over.is_set() and time.monotonic() < deadline:
                    if logged():
                        released.append(True)
                        return
                    time.sleep(0.02)
            finally:
                os.killpg(pids["recorder"], signal.SIGCONT)
        threading.Thread(target=staller, daemon=True).start()

    spans = []
    t0 = time.monotonic()
    try:
        [bag] = run(spec, progress=False, on_started=stall_recorder_later, step_seconds=spans)
    finally:
        run_over.set()
    assert frozen.is_set(), "the episode ended before the recorder had 200 steps"
    if until_logged is not None:
        assert released, (f"no node logged {until_logged!r} within {FREEZE_MAX_S:.0f} s of the "
                          "recorder freezing")
    else:
        assert released, f"the episode ended while the recorder was frozen ({stall_s} s)"
        # the episode's recorded span (first to last message) holds the freeze, within the run
        assert len(spans) == 1 and stall_s <= spans[0] < time.monotonic() - t0
    return bag


def _assert_every_step_once(bag, steps: int = 4000):
    for topic in ("/tunnel/state", "/agent/status", "/tunnel/jet_fan_command"):
        assert [m.step for m in _decoded(bag, topic)] == list(range(steps + 1)), topic
    # and every step was the agent's: no fail-safe step slipped in while a node waited
    assert not any(m.fail_safe for m in _decoded(bag, "/tunnel/state"))
    clock = [m.clock.sec for m in _decoded(bag, "/clock")]
    assert clock == list(range(steps + 1))          # one /clock per step, 1 s of sim time each


@pytest.mark.slow
def test_stalled_recorder_loses_nothing(tmp_path):
    """The recorder is frozen for STALL_S mid-episode (about 1,000 steps of backlog):
    afterwards every topic still has every step exactly once (reliable keep-all publishers
    hold what the recorder has not acknowledged). The plant's fail-safe timeout is the run's
    step timeout (_agent_alone), so a busy host's pauses do not decide the last check."""
    _assert_every_step_once(_run_with_frozen_recorder(tmp_path / "stall", stall_s=STALL_S))


SMALL_WRITER_HISTORY = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="small_history" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>100</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>100</max_samples_per_instance>
          <allocated_samples>50</allocated_samples>
        </resourceLimitsQos>
      </topic>
    </data_writer>
  </profiles>
</dds>
"""


@pytest.mark.slow
def test_full_writer_history_makes_publishers_wait_not_fail(tmp_path, monkeypatch):
    """Writers' histories capped at 100 samples (a Fast DDS XML profile). The recorder stays
    frozen until a node has logged that its write was refused and it waits (so the full
    history is forced, not hoped for), then is released. Fast DDS refuses the write and rclpy
    raises; the nodes wait and retry (kac_ros_common.publish_waiting) instead of dying or
    dropping the sample, so every step is still recorded exactly once. Without the retry the
    plant or the agent exits 1 with 'cannot publish data' and no wait is ever logged (Fast
    DDS's default cap, 5,000 samples, is reached the same way by a recorder frozen 3-5 s).

    While the agent waits, the plant's wall-clock watchdog runs on: after republish_period it
    would republish the state, after command_timeout take a fail-safe step (NOTES.md). Both are
    above the FREEZE_MAX_S the freeze may last, so this test sees the waiting alone."""
    profile = tmp_path / "small_writer_history.xml"
    profile.write_text(SMALL_WRITER_HISTORY)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", str(profile))
    _assert_every_step_once(_run_with_frozen_recorder(
        tmp_path / "capped", until_logged=WAIT_LOGGED, plant_params={"republish_period": 60.0}))


def test_killed_agent_triggers_fail_safe_and_is_reported(tmp_path):
    out = tmp_path / "killed"
    spec = RunSpec(task="tunnel", controller="fixed", episodes=1, steps=100000, seed=1,
                   out_dir=out, domain_id=new_domain_id(), command_timeout_s=0.5, step_timeout_s=20)

    def kill_agent_later(pids):
        def killer():
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline:  # wait until the episode is well under way
                if recorded_steps(out, spec.steps, "/tunnel/state") > 50:
                    break
                time.sleep(0.1)
            for pgid in pids.values():
                run_files.update(shm.owned_shm(shm.group_pids(pgid)))
            os.killpg(pids["agent"], signal.SIGKILL)   # ros2 run and the node with it
        threading.Thread(target=killer, daemon=True).start()

    run_files = set()
    with pytest.raises(RunFailed) as err:
        run(spec, progress=False, on_started=kill_agent_later)
    text = str(err.value)
    assert "agent exited" in text
    assert "fail-safe engaged" in text
    # Fast DDS leaves shared-memory files of the run's participants behind (the killed
    # agent's, and port files and semaphores of the others); the run removed them, except a
    # port that a live process elsewhere on the machine listens on too
    assert run_files, "the run's nodes held no Fast DDS shared-memory files"
    held_elsewhere = shm.owned_shm(shm.live_pids())
    left = [p.name for name in run_files - held_elsewhere for p in shm.files_of(name) if p.exists()]
    assert not left, f"the run's shared-memory files were left in /dev/shm: {left}"


def test_bad_parameter_file_makes_agent_exit_1_naming_the_parameter(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("kac_agent:\n  ros__parameters:\n    critic:\n      beta: 1.5\n")
    result = subprocess.run(ros2_command() + ["run", "kac_controller", "agent", "--ros-args",
                                              "--params-file", str(bad)],
                            env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "critic.beta" in result.stderr and "1.5" in result.stderr
