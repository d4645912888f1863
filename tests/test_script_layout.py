"""scripts/ holds programs, not a library: their shared pieces live in kac_tools.

Read from the source (ast), nothing is run: no script imports another script, no test imports
a script as a module (a test runs a script as a program, in a child process), and every
experiment, tuning, benchmark, comparison, diagnosis and run script stays short enough to
read top to bottom as one experiment.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "scripts").glob("*.py"))
SCRIPT_NAMES = {p.stem for p in SCRIPTS}
TESTS = sorted((ROOT / "tests").rglob("*.py"))
MAX_LINES = 300
# the one-experiment scripts (bench_*.py are measurements of the machinery, and exempt)
EXPERIMENT_PREFIXES = ("experiment_", "tune_", "benchmark_", "compare_", "diagnose_", "run_")


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, top-level module name) of every import in ``path``, also ``import_module("X")``
    and ``__import__("X")`` with a literal name."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name.split(".")[0]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            name = node.func.attr if isinstance(node.func, ast.Attribute) else \
                getattr(node.func, "id", "")
            if name in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value.split(".")[0]))
    return out


def script_imports(paths) -> list[str]:
    return [f"{p.relative_to(ROOT)}:{line} imports {name}" for p in paths
            for line, name in imported_modules(p) if name in SCRIPT_NAMES]


def test_the_scan_sees_a_script_import(tmp_path):
    """The scan itself: each form of import of a script module is found."""
    probe = tmp_path / "probe.py"
    probe.write_text("import experiment_crawler\nfrom run_experiment import main\n"
                     "import importlib\nimportlib.import_module('tune_learners')\n"
                     "from kac_tools.experiments import crawler_trials\n")
    assert [name for _, name in imported_modules(probe) if name in SCRIPT_NAMES] == [
        "experiment_crawler", "run_experiment", "tune_learners"]


def test_no_script_imports_another_script():
    assert SCRIPTS, "no scripts found"
    assert script_imports(SCRIPTS) == []


def test_no_test_imports_a_script():
    assert script_imports(TESTS) == []


@pytest.mark.parametrize("path", [p for p in SCRIPTS if p.name.startswith(EXPERIMENT_PREFIXES)],
                         ids=lambda p: p.name)
def test_an_experiment_script_is_at_most_300_lines(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.name}: {lines} lines; move its machinery into kac_tools"
