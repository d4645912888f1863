"""scripts/experiment_crawler.py end to end on tiny configurations (paper Fig. 1 command).

In-process: the table, CSV, JSON and PNGs appear with the expected content and pixel sizes, and a
second call reuses the stored trials. ROS: one run through real nodes records one decodable bag
per trial, and each bag reproduces the in-process trial with the same seed step for step.
Run via `bash scripts/test.sh tests/crawler_experiment` (the ROS test needs the sourced env).
"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "experiment_crawler.py"
sys.path.insert(0, str(ROOT / "tests"))

from ros_helpers import new_domain_id, require_ros, ros_env  # noqa: E402


def _text(data) -> str:
    return data.decode(errors="replace") if isinstance(data, bytes) else (data or "")


def _run(args, env=None, timeout=600):
    """Run the script to its end. ``timeout`` only catches a hung run (the script bounds its
    own waits for nodes and services); on it the test fails with the output so far."""
    try:
        result = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                                text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"experiment_crawler.py {' '.join(args)} still running after {timeout} s; "
                    f"its output so far:\n{_text(exc.stdout)[-3000:]}\n{_text(exc.stderr)[-3000:]}")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.mark.ray
@pytest.mark.slow
def test_inprocess_tiny_configuration_end_to_end(tmp_path):
    out = tmp_path / "crawler"
    args = ["--trials", "2", "--windows", "5", "15", "--steps", "300", "--out", str(out),
            "--jobs", "2", "--seed", "3"]
    result = _run(args)
    assert "trials planned" in result.stderr  # progress is shown
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 2 and summary["steps"] == 300 and summary["seeds"] == [3, 4]
    assert summary["references"]["optimum_m_per_step"] == pytest.approx(0.0123631, abs=1e-7)
    assert abs(summary["references"]["random_m_per_step"]) < 1e-12
    rows = {(r["method"], r["window"]): r for r in summary["rows"]}
    assert set(rows) == {(m, n) for m in ("main", "alternative") for n in (5, 15)}
    for (m, n), r in rows.items():
        assert r["trials"] == 2 and r["seeds"] == [3, 4]
        assert -1.0 <= r["mean"] <= 1.0 + 1e-9
        assert r["mean"] == pytest.approx(np.mean(r["fractions"]))
        params = summary["agent_params"][f"{m}_N{n}"]
        assert params["critic.window"] == n and params["critic.gamma"] == 0.95  # YAML + window
        assert params["features.per_dim"] == 7
    # the same seeds in every setting: trial JSONs exist per setting and seed
    for m in ("main", "alternative"):
        for n in (5, 15):
            for s in (3, 4):
                rec = json.loads((out / "trials" / "inprocess" / f"{m}_N{n}" / f"seed_{s:04d}.json").read_text())
                assert rec["seed"] == s and rec["steps"] == 300 and len(rec["block_speed"]) == 3
    table = (out / "table.md").read_text()
    assert "| main | 5 | 2 |" in table and "| alternative | 15 | 2 |" in table
    with open(out / "table.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == 4 and {r["window"] for r in csv_rows} == {"5", "15"}
    assert _png_size(out / "fig1_speed_vs_window.png") == (880, 495)  # 8 x 4.5 in at 110 dpi
    assert _png_size(out / "fig_learning_curves.png")[0] > 500
    for name in ("fig1_speed_vs_window.png", "fig_learning_curves.png"):
        assert (out / name).stat().st_size > 10_000, name
    # a second call runs nothing new (stored trials are reused) and gives the same table
    again = _run(args + ["--analyze-only"])
    assert (out / "table.md").read_text() == table
    assert "note:" not in again.stderr


@pytest.mark.ray
@pytest.mark.slow
def test_tuned_methods_take_their_own_yaml_and_sit_beside_the_paper_rows(tmp_path):
    import yaml
    out = tmp_path / "crawler"
    _run(["--trials", "1", "--windows", "15", "--steps", "300", "--out", str(out), "--jobs", "2",
          "--methods", "main", "alternative", "main_tuned_skip", "alternative_tuned"])
    summary = json.loads((out / "summary.json").read_text())
    config = ROOT / "src" / "kac_controller" / "config"
    # the final configuration is the tuned YAML as shipped; "alternative_tuned" is the same
    # file with skip_repeats off (the rows as chosen on the tuning seeds)
    for method, yml, own in (("main", "crawler", {}), ("alternative", "crawler", {}),
                             ("main_tuned_skip", "crawler_tuned_main", {}),
                             ("alternative_tuned", "crawler_tuned_alternative",
                              {"critic.skip_repeats": False})):
        doc = yaml.safe_load((config / f"{yml}.yaml").read_text())["kac_agent"]["ros__parameters"]
        params = summary["agent_params"][f"{method}_N15"]
        for group in ("critic", "actor"):
            for key, value in doc[group].items():
                if key != "window":
                    name = f"{group}.{key}"
                    assert params[name] == own.get(name, value), (method, group, key)
        assert params["critic.window"] == 15
    assert summary["agent_params"]["main_tuned_skip_N15"]["critic.skip_repeats"] is True
    assert summary["agent_params"]["main_N15"]["critic.sigma"] == 0.3
    assert "critic.td_error" not in summary["agent_params"]["alternative_N15"]   # paper default
    assert _png_size(out / "fig1_tuned_vs_paper.png")[0] > 500
    table = (out / "table.md").read_text()
    assert "| main, tuned + skip_repeats | 15 | 1 |" in table and "| alternative | 15 | 1 |" in table


@pytest.mark.ros
def test_ros_backend_records_one_decodable_bag_per_trial(tmp_path):
    require_ros()
    from kac_tools.reports import analysis
    from kac_tools.runs.inprocess import run_episode

    out = tmp_path / "crawler_ros"
    domain = new_domain_id(hold=False)   # the experiment's run reserves it
    _run(["--backend", "ros", "--methods", "main", "--trials", "2", "--windows", "10", "--steps", "100",
          "--out", str(out), "--jobs", "1", "--domain-id", str(domain)], env=ros_env(domain))
    bags = sorted((out / "bags" / "main_N10").glob("episode_*"))
    assert len(bags) == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "ros" and [r["trials"] for r in summary["rows"]] == [2]
    params = summary["agent_params"]["main_N10"]
    for i, bag in enumerate(bags):
        ep = analysis.load_episode(bag, with_profiles=False)
        assert len(ep["step"]) == 101 and ep["status_count"] == 101
        assert ep["meta"]["seed"] == str(1 + i)
        # the ROS run is the in-process loop: identical trajectory for the same seed and params
        ref = run_episode("crawler", "kernel_ac_main", 100, 1 + i, values=params)
        assert np.array_equal(ep["displacement"], ref["displacement"])
    assert _png_size(out / "fig1_speed_vs_window.png") == (880, 495)
