"""scripts/reproduce_paper.py end to end on a tiny configuration (in this process, no Ray):
its tables, the comparison with every stored row, and the timing it reports."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "reproduce_paper.py"


@pytest.mark.slow
def test_tiny_reproduction_writes_tables_and_compares_every_row(tmp_path):
    out = tmp_path / "rep"
    args = ["--tunnel-episodes", "1", "--tunnel-steps", "500", "--crawler-trials", "2",
            "--crawler-steps", "1000", "--windows", "5", "--jobs", "1", "--out", str(out)]
    result = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                            text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "tasks" in result.stderr and "CPU" in result.stderr     # progress and timing
    rep = json.loads((out / "reproduction.json").read_text())
    assert set(rep["tunnel_rows"]) == {"uncontrolled", "threshold", "pi", "controller1_nac",
                                       "controller2_alternative", "controller3_main"}
    assert [(r["method"], r["window"], r["trials"]) for r in rep["crawler_rows"]] == \
        [("main", 5, 2), ("alternative", 5, 2)]
    # every Table 1 metric of the 6 cases and both crawler rows against the stored ones
    kinds = [c[0] for c in rep["comparison"]]
    assert kinds.count("tunnel") == 6 * 7 and kinds.count("crawler") == 2
    assert rep["timing"]["task_cpu_s"]["crawler"] > 0 and rep["timing"]["wall_s"] > 0
    for name in ("tunnel_table1.md", "crawler_table.md", "comparison.md"):
        assert (out / name).read_text().strip()
    # the crawler's trial records are in the experiment's store
    assert len(list((out / "trials" / "inprocess").rglob("seed_*.json"))) == 4
