"""Issue 7: bags -> arrays -> tables and figures, checked on synthetic bags whose statistics
are known exactly, and the tunnel experiment command end to end on a short configuration."""
import csv
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from ros_helpers import ROOT, new_domain_id, require_ros, ros_env

pytestmark = pytest.mark.ros

require_ros()

from rclpy.serialization import serialize_message  # noqa: E402

from kac_msgs.msg import LearnerStatus, TunnelState  # noqa: E402
from kac_tools.reports import analysis, figures  # noqa: E402
from kac_tools.bags.bag import BagWriter  # noqa: E402

STEPS = 1000
RNG = np.random.default_rng(42)
CO_PEAK = 24.0 + RNG.normal(0, 1.5, STEPS + 1)
ENERGY = RNG.integers(0, 33, STEPS + 1) * 0.5
STARTS = RNG.integers(0, 3, STEPS + 1)
REWARD = -RNG.random(STEPS + 1)


def _synthetic_bag(path, co_peak=CO_PEAK):
    with BagWriter(path, custom_data={"controller": "synthetic", "seed": "4"}) as bag:
        bag.add_topic("/tunnel/state", "kac_msgs/msg/TunnelState")
        bag.add_topic("/agent/status", "kac_msgs/msg/LearnerStatus")
        for t in range(STEPS + 1):
            s = TunnelState(episode=1, step=t, plant_time=60.0 * t, co_peak=float(co_peak[t]),
                            co=[float(co_peak[t]) / 2, float(co_peak[t])], cell_position=[0.0, 1.0],
                            pollutant_source=[0.1, 0.2], energy=float(ENERGY[t]),
                            jet_fans_running=int(ENERGY[t] * 2), jet_fans_started=int(STARTS[t]))
            s.header.stamp.sec = t
            bag.write("/tunnel/state", serialize_message(s), t * 10**9)
            st = LearnerStatus(episode=1, step=t, reward=float(REWARD[t]), td_error=0.5, value=1.0,
                               action_applied=[15.0], action_sample=[15.2])
            st.header.stamp.sec = t
            bag.write("/agent/status", serialize_message(st), t * 10**9)


def test_table1_metrics_from_a_bag_equal_the_exact_statistics(tmp_path):
    _synthetic_bag(tmp_path / "ep")
    ep = analysis.load_episode(tmp_path / "ep")
    assert ep["step"].tolist() == list(range(STEPS + 1)) and ep["meta"]["seed"] == "4"
    m = analysis.tunnel_metrics(ep, window=500)
    last = CO_PEAK[-500:]
    assert m["co_mean"] == pytest.approx(last.mean(), abs=1e-12)
    assert m["co_std"] == pytest.approx(last.std(), abs=1e-12)
    assert m["co_max"] == last.max() and m["co_min"] == last.min()
    assert m["energy_kwh"] == pytest.approx(ENERGY[-500:].sum())
    assert m["starts_per_min"] == pytest.approx(STARTS[-500:].mean())
    assert m["over_limit"] == pytest.approx(np.mean(last > 25.0))
    assert np.allclose(ep["reward"], REWARD) and ep["co"].shape == (STEPS + 1, 2)
    blocks = analysis.block_std(ep, 250)
    assert np.allclose(blocks, CO_PEAK[1:].reshape(4, 250).std(axis=1))


def test_aggregate_tables_markdown_and_csv():
    rows = [{"co_mean": 1.0, "co_std": 2.0}, {"co_mean": 3.0, "co_std": 4.0}]
    agg = analysis.aggregate(rows)
    assert agg["co_mean"] == 2.0 and agg["co_mean_sd"] == pytest.approx(np.sqrt(2.0))
    assert agg["episodes"] == 2
    table = analysis.markdown_table({"x": agg}, columns=(("co_mean", "CO mean"), ("co_std", "CO std")))
    assert "| x | 2 | 2.00 ± 1.41 | 3.00 ± 1.41 |" in table
    parsed = list(csv.DictReader(io.StringIO(analysis.csv_table({"x": agg}))))
    assert parsed[0]["case"] == "x" and float(parsed[0]["co_std"]) == 3.0


def test_figures_are_non_empty_pngs_of_the_right_size(tmp_path):
    from PIL import Image

    _synthetic_bag(tmp_path / "a")
    _synthetic_bag(tmp_path / "b", co_peak=CO_PEAK[::-1].copy())
    a, b = analysis.load_episode(tmp_path / "a"), analysis.load_episode(tmp_path / "b")
    paths = [
        figures.fig_peak_co(a, tmp_path / "f3.png"),
        figures.fig_co_surface({"a": a, "b": b}, tmp_path / "f24.png"),
        figures.fig_block_std({"a": [a, b], "b": [b]}, tmp_path / "f5.png"),
        figures.fig_learning({"a": a}, tmp_path / "fl.png"),
        figures.fig_crawler_window({"main": {5: [0.001, 0.002], 10: [0.003]}}, tmp_path / "f1.png",
                                   optimum=0.0124, random_speed=0.0),
        figures.fig_settling({"kWh/16": [24.9, 25.1], "kWh": [27.0, 28.0]}, tmp_path / "fs.png"),
    ]
    expected = {"f3.png": (1100, 440), "f24.png": (1100, 440), "f5.png": (880, 495),
                "fl.png": (990, 660), "f1.png": (880, 495), "fs.png": (770, 440)}
    for p in paths:
        with Image.open(p) as im:
            assert im.size == expected[p.name], p.name
            pixels = np.asarray(im.convert("L"))
            assert pixels.std() > 5, f"{p.name} looks blank"


def test_truncated_bag_loads_what_was_recorded(tmp_path):
    _synthetic_bag(tmp_path / "full")
    data = (tmp_path / "full" / "full_0.mcap").read_bytes()
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cut_0.mcap").write_bytes(data[: len(data) // 2])
    ep = analysis.load_episode(tmp_path / "cut")
    assert ep["truncated"] and 0 < len(ep["step"]) < STEPS + 1
    assert np.array_equal(ep["co_peak"], CO_PEAK[: len(ep["step"])])


@pytest.mark.ray      # experiment_tunnel.py runs its cases on a local Ray
@pytest.mark.slow
def test_tunnel_experiment_command_end_to_end(tmp_path):
    out = tmp_path / "tunnel"
    cmd = [sys.executable, str(ROOT / "scripts" / "experiment_tunnel.py"), "--episodes", "2", "--steps", "120",
           "--cases", "uncontrolled", "controller3_main", "--out", str(out)]
    result = subprocess.run(cmd, env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for case in ("uncontrolled", "controller3_main"):
        assert len(list((out / "bags" / f"tunnel_{case}").glob("episode_*/metadata.yaml"))) == 2
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["rows"]) == {"uncontrolled", "controller3_main"}
    assert summary["rows"]["uncontrolled"]["episodes"] == 2
    # the same traffic for every case: the uncontrolled run is reproduced by the in-process plant
    ep = analysis.load_episode(out / "bags" / "tunnel_uncontrolled" / "episode_001")
    from kac_tools.runs.inprocess import run_episode
    ref = run_episode("tunnel", "fixed", 120, seed=2)
    assert np.array_equal(ep["co_peak"], ref["co_peak"])
    for name in ("table1.md", "table1.csv", "fig3_peak_co_main.png", "fig2_fig4_co_profile.png",
                 "fig5_block_std.png"):
        assert (out / name).stat().st_size > 0, name


def test_progress_rate_leaves_out_the_start_up():
    """The progress line's steps/s and ETA count from its first update, so the seconds the
    processes take to start (before any step) do not drag the rate down."""
    from kac_tools.runs.progress import Progress
    out = io.StringIO()
    bar = Progress("t", 5000, stream=out)
    assert bar.rate(0, now=100.0) == 0.0           # first point: no rate yet
    assert bar.rate(1000, now=101.0) == 1000.0
    assert bar.rate(3000, now=102.0) == 1500.0     # (3000 - 0) / (102 - 100)
    bar = Progress("t", 5000, stream=out)
    bar.update(0, 1, 1, 0)
    assert "ETA ?" in out.getvalue()


def test_recorded_steps_reads_progress_from_the_recorder_log(tmp_path):
    from kac_tools.runs.orchestrate import recorded_steps
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "recorder.log").write_text(
        "ready\nopened a\nprogress /tunnel/state=301 /clock=301\nclosed 1200 dropped=0\n"
        "opened b\nprogress /tunnel/state=41 /agent/status=40\n")
    assert recorded_steps(tmp_path, 300, "/tunnel/state") == 300 + 40
    assert recorded_steps(tmp_path / "missing", 300, "/tunnel/state") == 0
    # a line the recorder is still writing (no newline yet) is not read, and an item that is
    # not TOPIC=COUNT is skipped instead of failing the caller's progress display
    with open(tmp_path / "logs" / "recorder.log", "a") as log:
        log.write("progress /clock=0opened /tunnel/state=61\nprogress /tunnel/state=9")
    assert recorded_steps(tmp_path, 300, "/tunnel/state") == 300 + 60
