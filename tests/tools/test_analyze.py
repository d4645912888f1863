"""`ros2 run kac_tools analyze`: a bag from scripts/run.sh analysed and compared with a second
run's, checked against the states read by an independent rosbag2 reader (rosbags); the
provenance the bags record; partial, foreign and non-bag inputs reported, never analysed as
whole; bad arguments refused with one line; the crawler's speed against its exact optimum."""
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import ROOT, new_domain_id, require_ros, ros2_command, ros_env

pytestmark = pytest.mark.ros

require_ros()

from rclpy.serialization import serialize_message  # noqa: E402

from kac_msgs.msg import CrawlerState, TunnelState  # noqa: E402
from kac_tools.bags.bag import BagWriter, iter_raw, read_metadata  # noqa: E402

STEPS = 40   # the recorded runs' episode length (tests/tools/conftest.py)


def analyze(*args, timeout=300):
    return subprocess.run(ros2_command() + ["run", "kac_tools", "analyze", *map(str, args)],
                          env=ros_env(new_domain_id(), MPLBACKEND="Agg"), capture_output=True,
                          text=True, timeout=timeout)


def _states_by_rosbags(bag):
    """Peak CO, energy and fan starts of the plant states 1..T, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as rb:
        conns = [c for c in rb.connections if c.topic == "/tunnel/state"]
        states = {}
        for c, _, raw in rb.messages(connections=conns):
            m = rb.deserialize(raw, c.msgtype)
            states.setdefault(m.step, m)
    steps = sorted(states)
    assert steps == list(range(STEPS + 1))
    last = [states[s] for s in steps[1:]]
    return (np.array([m.co_peak for m in last]), np.array([m.energy for m in last]),
            np.array([m.jet_fans_started for m in last], dtype=float))


def _expected_commit():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    return head


@pytest.mark.slow
def test_a_run_sh_bag_is_analysed_and_compared_with_a_second_run(recorded_runs, tmp_path):
    bag = recorded_runs["main"] / "episode_000"
    one = analyze(bag)
    assert one.returncode == 0, one.stdout + one.stderr
    assert "| tunnel_kernel_ac_main/episode_000 | 1 |" in one.stdout
    assert "controller kernel_ac_main" in one.stdout and f"commit {_expected_commit()}" in one.stdout

    out = tmp_path / "compare"
    both = analyze(recorded_runs["main"], recorded_runs["pi"], "--out", out, "--format", "json",
                   "--limit", "10")
    assert both.returncode == 0, both.stdout + both.stderr
    report = json.loads(both.stdout)
    assert report == json.loads((out / "summary.json").read_text())
    cases = {c["name"]: c for c in report["cases"]}
    assert set(cases) == {"tunnel_kernel_ac_main", "tunnel_pi"}
    for name, run in (("tunnel_kernel_ac_main", "main"), ("tunnel_pi", "pi")):
        co, energy, starts = _states_by_rosbags(recorded_runs[run] / "episode_000")
        row = cases[name]["row"]
        assert row["episodes"] == 1 and cases[name]["status"] == "whole"
        assert row["window"] == STEPS
        assert row["co_mean"] == pytest.approx(co.mean(), abs=1e-12)
        assert row["co_std"] == pytest.approx(co.std(), abs=1e-12)
        assert row["co_max"] == co.max() and row["co_min"] == co.min()
        assert row["energy_kwh"] == pytest.approx(energy.sum())
        assert row["starts_per_min"] == pytest.approx(starts.mean())      # one minute per step
        assert row["minutes_over"] == np.sum(co > 10.0)
        assert row["excess_ppm_min"] == pytest.approx(np.maximum(co - 10.0, 0).sum())
    assert cases["tunnel_pi"]["row"]["minutes_over"] > 0     # the limit of 10 ppm is crossed
    # provenance, as the orchestrator recorded it
    p = cases["tunnel_kernel_ac_main"]["provenance"]
    assert p["controller"] == "kernel_ac_main" and p["seeds"] == [1] and p["steps"] == str(STEPS)
    assert p["commit"].split("+")[0] == _expected_commit()
    assert p["agent_params"] == {"state_file": str(recorded_runs["learner"])}
    assert p["effective_params"]["critic.window"] == 60 and p["effective_params"]["actor.alpha"] == 0.3
    assert p["agent_params_file"].endswith("src/kac_controller/config/tunnel.yaml")
    assert cases["tunnel_pi"]["provenance"]["effective_params"]["baseline.setpoint"] == 10.0
    figures = {f.split("/")[-1] for f in report["figures"]}
    assert figures == {"tunnel_peak_co_tunnel_kernel_ac_main.png", "tunnel_peak_co_tunnel_pi.png",
                       "tunnel_co_profile.png", "tunnel_learning.png", "tunnel_overlay.png"}
    for name in figures:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name

    md = analyze(recorded_runs["main"], recorded_runs["pi"], "--format", "csv")
    assert md.returncode == 0, md.stderr
    lines = md.stdout.strip().splitlines()
    assert lines[0].startswith("case,task,status,controller,seeds,commit,") and len(lines) == 3


def test_partial_foreign_and_non_bag_inputs_are_reported_not_analysed(recorded_runs, tmp_path):
    # the run's bag in small chunks (a 5,000-step bag has many), cut as by a killed recorder
    cut = tmp_path / "cut"
    source = recorded_runs["main"] / "episode_000"
    custom = read_metadata(source)["rosbag2_bagfile_information"]["custom_data"]
    with BagWriter(cut, chunk_size=4096, custom_data=custom) as bag:
        for schema, channel, message in iter_raw(next(source.glob("*.mcap"))):
            bag.add_topic(channel.topic, schema.name, channel.metadata["offered_qos_profiles"])
            bag.write(channel.topic, message.data, message.log_time)
    mcap = next(cut.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])
    foreign = tmp_path / "foreign"
    with BagWriter(foreign) as bag:
        bag.add_topic("/tunnel/state", "kac_msgs/msg/TunnelState")
        for step, co in ((0, 10.0), (1, 11.0), (1, 30.0)):     # two different states for step 1
            s = TunnelState(episode=1, step=step, co_peak=co, co=[co], cell_position=[0.0],
                            pollutant_source=[0.0])
            bag.write("/tunnel/state", serialize_message(s), step * 10**9)
    (tmp_path / "empty").mkdir()
    r = analyze(cut, foreign, tmp_path / "empty", tmp_path / "missing")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    assert "/cut | 0 | - |" in r.stdout and "1 left out (partial)" in r.stdout
    assert f"{cut}: partial episode (truncated)" in r.stdout
    assert "/foreign: none of its bags could be read" in r.stdout
    assert f"{foreign}: 1 duplicate state(s) that differ from the first one of their step" in r.stdout
    assert f"{tmp_path / 'empty'}: not a bag" in r.stdout
    assert f"{tmp_path / 'missing'}: no such file or folder" in r.stdout
    # asked for, the partial episode's numbers over what was read, marked so
    partial = analyze(cut, "--allow-partial", "--format", "json")
    assert partial.returncode == 0, partial.stdout + partial.stderr
    case = json.loads(partial.stdout)["cases"][0]
    assert case["status"] == "1 partial, analysed as read"
    assert case["episodes"][0]["status"] == "partial" and case["row"]["window"] < STEPS


def test_a_bag_without_metadata_yaml_keeps_its_provenance_and_plan_from_the_mcap(recorded_runs,
                                                                                tmp_path):
    """metadata.yaml lost (only the .mcap kept): the writer's custom data inside the .mcap
    still gives the provenance and the planned length, so a cut-short episode is partial, not
    whole; a bag with neither cannot be shown whole and is partial too."""
    import shutil
    source = recorded_runs["main"] / "episode_000"
    custom = read_metadata(source)["rosbag2_bagfile_information"]["custom_data"]
    whole, short, bare = tmp_path / "whole", tmp_path / "short", tmp_path / "bare"
    shutil.copytree(source, whole)
    for bag_dir, keep, own in ((short, STEPS // 2, custom), (bare, STEPS + 1, None)):
        with BagWriter(bag_dir, custom_data=own) as bag:
            for schema, channel, message in iter_raw(next(source.glob("*.mcap"))):
                if channel.topic == "/tunnel/state" and bag.topic_counts().get(channel.topic, 0) >= keep:
                    continue
                bag.add_topic(channel.topic, schema.name, channel.metadata["offered_qos_profiles"])
                bag.write(channel.topic, message.data, message.log_time)
    for bag_dir in (whole, short, bare):
        (bag_dir / "metadata.yaml").unlink()
    assert read_metadata(whole)["rosbag2_bagfile_information"]["custom_data"] == custom
    r = analyze(whole, short, bare, "--format", "json")
    assert r.returncode == 1, r.stdout + r.stderr
    cases = {Path(c["path"]).name: c for c in json.loads(r.stdout)["cases"]}
    assert cases["whole"]["episodes"][0]["status"] == "whole", cases
    assert "metadata.yaml missing; provenance and planned length from the .mcap file" in \
        cases["whole"]["episodes"][0]["note"]
    assert cases["whole"]["provenance"]["controller"] == custom["controller"]
    assert cases["short"]["episodes"][0]["status"] == "partial"
    assert f"of the planned {STEPS + 1} missing" in cases["short"]["episodes"][0]["note"]
    assert cases["bare"]["episodes"][0]["status"] == "partial"
    assert "planned length unknown" in cases["bare"]["episodes"][0]["note"]


@pytest.mark.parametrize("args, message", [
    (["--window", "0"], "--window: 0 must be >= 1"),
    (["--format", "xml"], "invalid choice: 'xml'"),
    (["--limit", "nan"], "--limit: nan must be a finite number > 0"),
])
def test_bad_arguments_are_refused_with_one_line(tmp_path, args, message):
    r = analyze(tmp_path, *args)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_crawler_speed_is_given_as_a_fraction_of_the_exact_optimum(tmp_path, capsys):
    from crawler_sim.gait import optimal_gait
    from kac_tools.reports import analyze as tool
    optimum = optimal_gait().speed
    bag_dir = tmp_path / "crawler"
    with BagWriter(bag_dir, custom_data={"task": "crawler", "controller": "x", "seed": "3",
                                         "steps": "200", "plant_params": "{}"}) as bag:
        bag.add_topic("/crawler/state", "kac_msgs/msg/CrawlerState")
        for t in range(201):
            d = 0.0 if t == 0 else (0.25 if t <= 100 else 0.75) * optimum
            s = CrawlerState(episode=1, step=t, displacement=d, joint_angle=[0.0, 0.0])
            bag.write("/crawler/state", serialize_message(s), t * 10**9)
    assert tool.main([str(bag_dir), "--window", "100", "--format", "json"]) == 0
    row = json.loads(capsys.readouterr().out)["cases"][0]["row"]
    assert row["optimum"] == pytest.approx(optimum)
    assert row["fraction_last"] == pytest.approx(0.75) and row["fraction_all"] == pytest.approx(0.5)

