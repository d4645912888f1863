"""What an orchestrated run's phases decide, from hand-built inputs, without DDS or processes
(kac_tools.runs.orchestrate): the per-step topics declared once and everything derived from them
(the recorder's topics, the matched wait, the publishers each topic may have), the recorder's
replies, when an episode is complete or stalled, whether a graph snapshot can be judged, and
what each episode's bag says about itself."""
import shlex
import subprocess
import sys

import pytest

from kac_ros_common import topics
from kac_ros_common.topics import StepTopic
from kac_tools.runs.orchestrate import (EpisodeProgress, Run, RunFailed, RunSpec, recorder_counts,
                                   agent_command, all_matched, closed_fields, episode_meta,
                                   foreign_participants, graph_verdict, no_progress_message,
                                   open_line, plant_args, recorder_topics, refusal_is_final)


def _spec(tmp_path, task="tunnel", **kw) -> RunSpec:
    return RunSpec(task=task, out_dir=tmp_path / "run", **kw)


# ------------------------------------------------------------------ the per-step topics

def test_the_tunnel_run_records_state_command_status_and_clock_from_their_publishers(tmp_path):
    assert recorder_topics(topics.PLANTS["tunnel"].as_dict(), with_status=True) == [
        "/tunnel/state=kac_msgs/msg/TunnelState",
        "/tunnel/jet_fan_command=kac_msgs/msg/JetFanCommand",
        "/agent/status=kac_msgs/msg/LearnerStatus",
        "/clock=rosgraph_msgs/msg/Clock"]
    r = Run(_spec(tmp_path))
    assert r.topics == ("/tunnel/state", "/tunnel/jet_fan_command", "/agent/status", "/clock")
    assert r.expected == {"/tunnel/state": ["tunnel_sim"], "/clock": ["tunnel_sim"],
                          "/tunnel/jet_fan_command": ["kac_agent"],
                          "/agent/status": ["kac_agent"]}
    assert r.own == {"kac_agent": "agent", "tunnel_sim": "plant", "kac_recorder": "recorder",
                     "kac_orchestrator": "orchestrator"}


def test_a_run_without_a_learning_agent_records_no_status():
    assert recorder_topics(topics.PLANTS["crawler"].as_dict(), with_status=False) == [
        "/crawler/state=kac_msgs/msg/CrawlerState",
        "/crawler/motor_command=kac_msgs/msg/MotorCommand",
        "/clock=rosgraph_msgs/msg/Clock"]


@pytest.mark.parametrize("task", sorted(topics.PLANTS))
def test_every_plant_has_its_own_state_and_command_and_the_shared_status_and_clock(task):
    plant = topics.PLANTS[task]
    assert {(t.topic, t.publisher) for t in topics.step_topics(plant)} == {
        (plant.state_topic, "plant"), (plant.command_topic, "agent"),
        ("/agent/status", "agent"), ("/clock", "plant")}


def test_a_per_step_topic_declared_once_is_recorded_awaited_and_audited(tmp_path, monkeypatch):
    declared = topics.step_topics
    extra = StepTopic("extra", "/crawler/extra", "std_msgs/msg/Empty", "plant")
    monkeypatch.setattr(topics, "step_topics", lambda plant: (*declared(plant), extra))
    plant = topics.PLANTS["crawler"].as_dict()
    assert "/crawler/extra=std_msgs/msg/Empty" in recorder_topics(plant, with_status=True)
    r = Run(_spec(tmp_path, "crawler"))
    assert r.expected["/crawler/extra"] == ["crawler_sim"]
    counts = {"/crawler/state": 1, "/crawler/motor_command": 1, "/agent/status": 1, "/clock": 1}
    assert not all_matched(counts, r.topics)
    assert all_matched({**counts, "/crawler/extra": 1}, r.topics)
    p = EpisodeProgress(r.topics, "/crawler/state", want=3, since=0.0)
    p.update({t: 3 for t in counts}, now=1.0)
    assert not p.complete()
    p.update({**{t: 3 for t in counts}, "/crawler/extra": 3}, now=2.0)
    assert p.complete()


def test_a_run_is_declared_without_starting_anything(tmp_path):
    r = Run(_spec(tmp_path, "gym"))
    assert not (tmp_path / "run").exists()
    assert r.close() == []          # nothing started: nothing to stop
    with pytest.raises(RunFailed, match="task 'nope' is not one of tunnel, crawler, gym"):
        Run(_spec(tmp_path, "nope"))


# ------------------------------------------------------------------ the recorder's replies

def test_the_recorders_counts_are_read_topic_by_topic():
    assert recorder_counts("progress /tunnel/state=3 /clock=4") == {"/tunnel/state": 3, "/clock": 4}
    assert recorder_counts("matched /a=1 note=x /b=0 junk") == {"/a": 1, "/b": 0}
    assert recorder_counts("matched") == {}


def test_the_closed_reply_gives_the_episodes_times():
    fields = closed_fields("closed span_s=1.25 first_s=100.5 last_s=101.75 path=/x=y")
    assert fields == {"span_s": "1.25", "first_s": "100.5", "last_s": "101.75", "path": "/x=y"}


def test_the_open_command_survives_the_recorders_shlex_split(tmp_path):
    spec = _spec(tmp_path, "crawler", seed=7, steps=50, agent_params={"critic.window": 25},
                 plant_params={"body_mass": 1.5})
    provenance = {"commit": "abc+dirty", "agent_params_file": "",
                  "effective_params": '{"a": 1, "b": "it\'s"}'}
    meta = episode_meta(spec, 2, provenance)
    assert (meta["episode"], meta["plant_episode"], meta["seed"]) == (2, 3, 9)
    assert (meta["task"], meta["controller"], meta["steps"], meta["run"]) == \
        ("crawler", "kernel_ac_main", 50, "crawler_kernel_ac_main")
    assert meta["agent_params"] == '{"critic.window": 25}'
    bag = tmp_path / "a dir" / "episode_002"
    words = shlex.split(open_line(bag, meta))
    assert words[:2] == ["open", str(bag)]
    assert dict(w.split("=", 1) for w in words[2:]) == {k: str(v) for k, v in meta.items()}


# ------------------------------------------------------------------ an episode's progress

TOPICS = ("/s", "/c", "/st", "/clock")


def _counted(s, c, st, clock):
    return dict(zip(TOPICS, (s, c, st, clock)))


def test_an_episode_is_complete_when_every_per_step_topic_is():
    p = EpisodeProgress(TOPICS, "/s", want=11, since=0.0)
    assert not p.complete()
    p.update(_counted(11, 11, 11, 10), now=1.0)     # the states alone are not enough
    assert not p.complete()
    p.update(_counted(11, 11, 11, 11), now=2.0)
    assert p.complete()
    p.update(_counted(12, 11, 11, 11), now=3.0)     # more than wanted is complete too
    assert p.complete()


def test_an_episode_stalls_only_after_the_timeout_without_growth_on_any_topic():
    p = EpisodeProgress(TOPICS, "/s", want=101, since=0.0)
    assert not p.stalled(now=10.0, timeout_s=10.0)
    assert p.stalled(now=10.5, timeout_s=10.0)      # nothing reported since the start
    p.update(_counted(5, 4, 4, 5), now=8.0)
    p.update(_counted(5, 5, 4, 5), now=15.0)         # one topic grew: progress
    assert (p.states, p.since) == (5, 15.0)
    p.update(_counted(5, 5, 4, 5), now=20.0)         # the same counts again: no progress
    assert p.since == 15.0
    assert not p.stalled(now=25.0, timeout_s=10.0)
    assert p.stalled(now=25.5, timeout_s=10.0)


def test_a_stall_message_names_the_counts_and_the_silent_node(tmp_path):
    plant = topics.PLANTS["tunnel"].as_dict()
    r = Run(_spec(tmp_path))
    p = EpisodeProgress(r.topics, plant["state_topic"], want=101, since=0.0)
    p.update({"/tunnel/state": 6, "/tunnel/jet_fan_command": 5, "/agent/status": 5,
              "/clock": 6}, now=1.0)
    text = no_progress_message(p, 1, 30.0, plant, tmp_path / "logs")
    assert text.startswith("no progress for 30 s in episode 1 (recorded 6 of 101 states")
    assert ("of each per-step topic: /tunnel/state 6, /tunnel/jet_fan_command 5, "
            "/agent/status 5, /clock 6") in text
    assert "the agent was silent: state 5 got no command" in text
    assert text.endswith(f"logs in {tmp_path / 'logs'}")


# ------------------------------------------------------------------ the graph audit

EXPECTED = {"/s": ["plant"], "/c": ["agent"]}
UNKNOWN = "_NODE_NAME_UNKNOWN_"


@pytest.mark.parametrize("pubs, subs, timed_out, verdict", [
    ({"/s": ["plant"], "/c": ["agent"]}, {"/s": ["agent"]}, False, "judge"),
    ({"/s": ["plant", "rogue"], "/c": ["agent"]}, {}, False, "judge"),
    ({"/s": ["plant"], "/c": []}, {}, False, "wait"),               # the agent not seen yet
    ({"/s": ["plant"], "/c": ["agent"]}, {"/s": [UNKNOWN]}, False, "wait"),   # not named yet
    ({"/s": ["plant"], "/c": []}, {}, True, "missing"),
    ({"/s": [UNKNOWN], "/c": ["agent"]}, {}, True, "by count"),      # names lag, counts right
    ({"/s": ["plant", UNKNOWN], "/c": ["agent"]}, {}, True, "judge"),   # one too many
    ({"/s": [UNKNOWN, UNKNOWN], "/c": ["agent"]}, {}, True, "missing"),
    # the run's own still unnamed, a named stranger beside them: judged (it is foreign)
    ({"/s": [UNKNOWN, "rogue"], "/c": [UNKNOWN]}, {}, True, "judge"),
    ({"/s": [UNKNOWN, "rogue"], "/c": [UNKNOWN]}, {}, False, "wait"),
])
def test_a_graph_snapshot_is_judged_once_it_shows_the_runs_own_named_publishers(
        pubs, subs, timed_out, verdict):
    assert graph_verdict(pubs, subs, EXPECTED, timed_out) == verdict


def test_the_plant_publishing_the_agents_status_is_foreign(tmp_path):
    r = Run(_spec(tmp_path))
    nodes = ["kac_agent", "tunnel_sim", "kac_recorder", "kac_orchestrator"]
    pubs = {"/tunnel/state": ["tunnel_sim"], "/clock": ["tunnel_sim"],
            "/tunnel/jet_fan_command": ["kac_agent"], "/agent/status": ["kac_agent"]}
    subs = {"/tunnel/state": ["kac_agent", "kac_recorder"], "/clock": ["kac_recorder"]}
    assert foreign_participants(nodes, pubs, subs, r.own, r.expected) == []
    pubs["/agent/status"] = ["kac_agent", "tunnel_sim"]
    assert foreign_participants(nodes, pubs, subs, r.own, r.expected) == [
        "/agent/status has publisher(s) ['tunnel_sim'] besides the expected ['kac_agent']"]


# ------------------------------------------------------------------ resets, node arguments

def test_a_refused_reset_is_asked_again_only_with_retry_in_time_and_nothing_foreign():
    assert not refusal_is_final("not matched with the plant yet", retry=True, past_deadline=False)
    assert refusal_is_final("not matched with the plant yet", retry=False, past_deadline=False)
    assert refusal_is_final("not matched with the plant yet", retry=True, past_deadline=True)
    assert refusal_is_final("foreign commander kac_agent_2", retry=True, past_deadline=False)


def test_the_plant_runs_lockstep_started_by_the_orchestrator(tmp_path):
    assert plant_args(_spec(tmp_path, steps=40, seed=5)) == {
        "lockstep": True, "autostart": False, "max_steps": 40, "seed": 5}
    given = plant_args(_spec(tmp_path, command_timeout_s=2.5, plant_params={"seed": 9}))
    assert given["command_timeout"] == 2.5 and given["seed"] == 9


def test_the_agent_gets_its_parameter_file_only_if_it_exists(tmp_path):
    params = {"controller": "pi", "critic.window": 25, "flag": True, "name": "a'b"}
    missing = agent_command("ros2", tmp_path / "none.yaml", params)
    assert missing == ["ros2", "run", "kac_controller", "agent", "--ros-args",
                       "-p", "controller:='pi'", "-p", "critic.window:=25", "-p", "flag:=true",
                       "-p", "name:='a''b'"]
    file = tmp_path / "agent.yaml"
    file.write_text("{}\n")
    assert agent_command("ros2", file, {})[5:] == ["--params-file", str(file)]


def test_a_start_refused_before_any_process_frees_its_domain(tmp_path, monkeypatch):
    from kac_tools.runs import orchestrate

    def refuse(spec, params_file):
        raise RunFailed("refused")
    monkeypatch.setattr(orchestrate, "LOCK_DIR", tmp_path / "locks")
    monkeypatch.setattr(orchestrate, "ros2_executable", lambda: "ros2")
    monkeypatch.setattr(orchestrate, "coupled_params", refuse)
    r = Run(_spec(tmp_path, domain_id=7))
    with pytest.raises(RunFailed, match="^refused$"):
        r.start()
    assert r.close() == [] and not r.children
    lock = tmp_path / "locks" / "domain_7.lock"
    probe = subprocess.run([sys.executable, "-c", "import fcntl, sys; "
                            "fcntl.flock(open(sys.argv[1], 'a+'), fcntl.LOCK_EX | fcntl.LOCK_NB)",
                            str(lock)], capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr     # another process can take the domain now
