"""What happened in a bag: ``ros2 run kac_tools analyze BAG_OR_RUN_DIR... [options]``.

    ros2 run kac_tools analyze results/bags/tunnel_kernel_ac_main/episode_000
    ros2 run kac_tools analyze results/bags/tunnel_kernel_ac_main results/bags/tunnel_pi --out results/compare
    ros2 run kac_tools analyze results/bags --format json

Each argument is a bag (a rosbag2-layout folder: metadata.yaml and its .mcap file), a run folder
(bags as subfolders, as ``scripts/run.sh`` and the experiments write them: ``episode_000/``,
...), or a folder of run folders (``results/bags/``). Every bag or run is one case, and all
cases go side by side into one table per task (a run's row is the mean ± sd over its episodes):

- tunnel: the paper's Table 1 row over the last ``--window`` steps of each episode (default
  500): peak CO mean, std, max and min [ppm], fan energy [kWh], fan starts per minute, and
  beyond it the time above the limit (``--limit``, 25 ppm) [min] and the excess over it, the sum
  of max(peak CO - limit, 0) over that time [ppm min];
- crawler: the mean speed over the last ``--window`` steps (default 1000) and over the whole
  episode, as a fraction of the exact optimum of the plant the bag was recorded from
  (``crawler_sim.gait.optimal_gait`` with the run's plant parameters);
- gym: the environment episodes that ended in the run (a run of T steps spans many): their
  count, mean return, the mean return of the last ``--window`` of them (default 100), the
  best return and the mean length, and a figure of each episode's return against the step it
  ended at (``gym_returns.png``).

What each task's row, columns and figures are is declared in ``kac_tools.tasks``.

Below the table, each case's provenance as its bags' metadata.yaml records it (controller,
seeds, the parameter file, overrides and every effective parameter, the commit).

With ``--out DIR``: the table (``summary.md|csv|json``) and the figures as PNG: per tunnel case
the peak CO and the fans over the episode (``tunnel_peak_co_CASE.png``); the CO along the tube
over the last 50 steps (``tunnel_co_profile.png``, cases side by side); the learning curves
from the LearnerStatus (``TASK_learning.png``, cases overlaid); and, for two or more cases, one
overlay of them all (``TASK_overlay.png``). Time-series figures show each case's first
analysed episode (the same seed across runs of one experiment).

Nothing partial passes as whole. A truncated or damaged bag, or one with steps missing, is
listed as partial with what is missing and left out of its case's numbers; ``--allow-partial``
computes them over what was read and marks the row. A bag with foreign or conflicting states is
refused with the reason, and an argument that is not a bag gets one line saying so. The exit
code is 1 when anything was left out or refused, 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kac_tools.runs import cli
from kac_tools import tasks



@dataclass
class Episode:
    bag: Path
    status: str = "whole"          # whole | partial | refused
    note: str = ""                 # what is missing, or why it was refused
    ep: dict | None = None
    metrics: dict | None = None
    meta: dict = field(default_factory=dict)


@dataclass
class Case:
    name: str
    path: Path
    episodes: list[Episode]
    task: str | None = None
    row: dict | None = None        # aggregate of the analysed episodes
    provenance: dict = field(default_factory=dict)

    @property
    def analysed(self) -> list[Episode]:
        return [e for e in self.episodes if e.metrics is not None]


# ------------------------------------------------------------------------------------ inputs

def is_bag(path: Path) -> bool:
    """A rosbag2-layout folder: an .mcap file or a metadata.yaml in it."""
    return path.is_dir() and (any(path.glob("*.mcap")) or (path / "metadata.yaml").is_file())


def _bags_in(folder: Path) -> list[Path]:
    return sorted(c for c in folder.iterdir() if is_bag(c))


def find_cases(args: list[str]) -> tuple[list[Case], list[str]]:
    """The cases the arguments name, and one line for each argument that names none."""
    cases: list[Case] = []
    problems: list[str] = []
    for raw in args:
        path = Path(raw)
        if not path.exists():
            problems.append(f"{raw}: no such file or folder")
            continue
        if path.is_file() and path.suffix == ".mcap":
            path = path.parent
        if is_bag(path):
            cases.append(Case(f"{path.parent.name}/{path.name}" if path.parent.name else path.name,
                              path, [Episode(path)]))
            continue
        if path.is_dir():
            bags = _bags_in(path)
            if bags:
                cases.append(Case(path.resolve().name, path, [Episode(b) for b in bags]))
                continue
            runs = [(c, _bags_in(c)) for c in sorted(path.iterdir()) if c.is_dir()]
            runs = [(c, b) for c, b in runs if b]
            if runs:
                cases += [Case(c.name, c, [Episode(b) for b in bags]) for c, bags in runs]
                continue
        problems.append(f"{raw}: not a bag (no .mcap file or metadata.yaml in it), nor a folder "
                        "of bags")
    seen: dict[str, int] = {}
    for case in cases:
        seen[case.name] = seen.get(case.name, 0) + 1
    for case in cases:   # the same name twice (two runs called alike): the path tells them apart
        if seen[case.name] > 1:
            case.name = str(case.path)
    return cases, problems


# ----------------------------------------------------------------------------------- loading

def load(episode: Episode) -> None:
    """Fill ``episode`` from its bag: the arrays, or why it is partial or refused."""
    from kac_tools.reports.analysis import BagRefused, PartialBagWarning, load_episode
    from kac_tools.bags.bag import METADATA_MISSING, read_metadata

    try:
        full = read_metadata(episode.bag)
        info = full.get("rosbag2_bagfile_information") or {}
        episode.meta = dict(info.get("custom_data") or {})
    except Exception as exc:  # noqa: BLE001 - an unreadable metadata.yaml is the bag's fault
        episode.status, episode.note = "refused", f"{episode.bag}: metadata.yaml unreadable ({exc})"
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PartialBagWarning)
        try:
            ep = load_episode(episode.bag, with_profiles=True)
        except BagRefused as exc:
            episode.status, episode.note = "refused", str(exc)
            return
        except Exception as exc:  # noqa: BLE001 - any unreadable bag: one line, no traceback
            text = str(exc) if isinstance(exc, (OSError, ValueError)) else f"{type(exc).__name__}: {exc}"
            episode.status = "refused"
            episode.note = text if text.startswith(str(episode.bag)) else f"{episode.bag}: {text}"
            return
    notes = [str(w.message) for w in caught if issubclass(w.category, PartialBagWarning)]
    episode.ep = ep
    if (not full or full.get(METADATA_MISSING)) and not str(episode.meta.get("steps", "")).isdigit():
        # no metadata.yaml and no planned length in the .mcap either: nothing to show the bag
        # is whole against
        episode.status = "partial"
        episode.note = "; ".join(notes + [f"{episode.bag}: no metadata.yaml and no planned "
                                          "length in the .mcap: planned length unknown"])
        return
    if full.get(METADATA_MISSING):
        notes.append(f"{episode.bag}: metadata.yaml missing; provenance and planned length "
                     "from the .mcap file")
    if ep.get("partial"):
        episode.status = "partial"
        episode.note = "; ".join(notes) or f"{episode.bag}: partial episode"
    elif notes:
        episode.note = "; ".join(notes)


def episode_metrics(ep: dict, task: str, window: int, limit: float, plant_params: str) -> dict:
    """One episode's numbers over its last ``window`` steps (the task's ``report``)."""
    return tasks.get(task).analysis.report(ep, window, limit, plant_params)


def analyse(case: Case, window: int | None, limit: float, allow_partial: bool) -> None:
    """Load the case's bags and compute its row (whole episodes only unless allow_partial)."""
    from kac_tools.reports.analysis import aggregate

    for e in case.episodes:
        load(e)
        if e.ep is None:
            continue
        task = e.ep["task"]
        if case.task is None:
            case.task = task
        elif task != case.task:
            e.status, e.note = "refused", f"{e.bag}: a {task} bag in a {case.task} run"
            continue
        if e.status == "partial" and not allow_partial:
            continue
        w = window or tasks.get(task).analysis.window
        try:
            e.metrics = episode_metrics(e.ep, task, w, limit, e.meta.get("plant_params", ""))
        except (ValueError, KeyError) as exc:
            e.status, e.note = "refused", f"{e.bag}: {exc}"
    if case.analysed:
        case.row = aggregate(e.metrics for e in case.analysed)
    case.provenance = provenance(case)


def provenance(case: Case) -> dict:
    """What the case's bags say made them; a value that differs between episodes is listed."""
    metas = [e.meta for e in case.episodes if e.meta]
    out: dict = {}
    if not metas:
        return out
    keys = ("task", "controller", "steps", "run", "commit", "agent_params_file", "agent_params",
            "plant_params", "effective_params")
    for key in keys:
        values = sorted({m[key] for m in metas if key in m})
        if not values:
            continue
        if key.endswith("params"):
            parsed = []
            for v in values:
                try:
                    parsed.append(json.loads(v))
                except ValueError:
                    parsed.append(v)
            out[key] = parsed[0] if len(parsed) == 1 else parsed
        else:
            out[key] = values[0] if len(values) == 1 else values
    seeds = sorted({int(m["seed"]) for m in metas if str(m.get("seed", "")).isdigit()})
    if seeds:
        out["seeds"] = seeds
    return out


# ------------------------------------------------------------------------------------ output

def _status(case: Case) -> str:
    left = [e for e in case.episodes if e.metrics is None]
    partial_in = [e for e in case.analysed if e.status == "partial"]
    parts = []
    if partial_in:
        parts.append(f"{len(partial_in)} partial, analysed as read")
    if left:
        kinds = sorted({e.status for e in left})
        parts.append(f"{len(left)} left out ({', '.join(kinds)})")
    return "; ".join(parts) or "whole"


def _cell(row: dict, column: tuple, spread: bool) -> str:
    """A table cell: ``column`` is (key, title, format[, scale]) of the task's columns."""
    key, fmt = column[0], column[2]
    scale = column[3] if len(column) > 3 else 1.0
    v = row[key] * scale
    text = fmt.format(v)
    if spread and row.get("episodes", 1) > 1:
        text += " ± " + fmt.format(row[key + "_sd"] * scale)
    return text


def markdown(cases: list[Case], problems: list[str], limit: float, figures: list[Path]) -> str:
    lines: list[str] = []
    for task, spec in tasks.TASKS.items():
        columns = spec.analysis.columns
        mine = [c for c in cases if c.task == task]
        if not mine:
            continue
        windows = sorted({int(e.metrics["window"]) for c in mine for e in c.analysed})
        what = (spec.analysis.heading(", ".join(map(str, windows)), limit) if windows
                else "no episode analysed")
        lines += [f"## {task.capitalize()} ({what})", "",
                  "| case | episodes | " + " | ".join(c[1] for c in columns) + " | status |",
                  "|---|---|" + "---|" * len(columns) + "---|"]
        for c in mine:
            if c.row is None:
                cells = ["-"] * len(columns)
                n = 0
            else:
                cells = [_cell(c.row, col, col[0] not in ("optimum", "fail_safe_steps"))
                         for col in columns]
                n = c.row["episodes"]
            lines.append(f"| {c.name} | {n} | " + " | ".join(cells) + f" | {_status(c)} |")
        lines.append("")
    unknown = [c for c in cases if c.task is None]
    if unknown:
        lines += ["## Not analysed", ""] + [f"- {c.name}: none of its bags could be read (below)"
                                             for c in unknown] + [""]
    described = [c for c in cases if c.provenance]
    if described:
        lines += ["## Provenance", ""]
        for c in described:
            lines.append(f"- **{c.name}** ({c.path}): " + _provenance_text(c.provenance))
        lines.append("")
    notes = [e.note for c in cases for e in c.episodes if e.note] + problems
    if notes:
        lines += ["## Partial, refused or not a bag", ""] + [f"- {n}" for n in notes] + [""]
    if figures:
        lines += ["## Figures", ""] + [f"- {p}" for p in figures] + [""]
    return "\n".join(lines).rstrip() + "\n"


def _compact(value) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(value.items())) or "none"
    return json.dumps(value)


def _provenance_text(p: dict) -> str:
    parts = []
    for key, title in (("controller", "controller"), ("task", "task"), ("seeds", "seeds"),
                       ("steps", "steps"), ("commit", "commit"),
                       ("agent_params_file", "parameter file")):
        if key in p and p[key] != "":
            v = p[key]
            parts.append(f"{title} {', '.join(map(str, v)) if isinstance(v, list) else v}")
    if "commit" not in p:
        parts.append("commit not recorded")
    for key, title in (("agent_params", "agent overrides"), ("plant_params", "plant overrides")):
        if key in p:
            parts.append(f"{title}: {_compact(p[key])}")
    text = "; ".join(parts)
    if "effective_params" in p:
        text += f"\n  - effective parameters: {_compact(p['effective_params'])}"
    return text


def _plain(value):
    """JSON-safe: numpy scalars as floats, NaN as null."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    return value


def as_json(cases: list[Case], problems: list[str], limit: float, figures: list[Path]) -> str:
    out = {"limit_ppm": limit, "cases": [], "problems": problems,
           "figures": [str(p) for p in figures]}
    for c in cases:
        out["cases"].append({
            "name": c.name, "path": str(c.path), "task": c.task, "status": _status(c),
            "row": c.row, "provenance": c.provenance,
            "episodes": [{"bag": str(e.bag), "status": e.status, "note": e.note,
                          "analysed": e.metrics is not None, "metrics": e.metrics}
                         for e in c.episodes]})
    return json.dumps(_plain(out), indent=2, sort_keys=False) + "\n"


def as_csv(cases: list[Case]) -> str:
    import csv
    import io

    keys = sorted({k for c in cases if c.row for k in c.row})
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["case", "task", "status", "controller", "seeds", "commit", *keys])
    for c in cases:
        p = c.provenance
        writer.writerow([c.name, c.task or "", _status(c), p.get("controller", ""),
                         " ".join(map(str, p.get("seeds", []))), p.get("commit", ""),
                         *[(c.row or {}).get(k, "") for k in keys]])
    return buf.getvalue()


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "case"


def write_figures(cases: list[Case], out: Path, limit: float) -> list[Path]:
    """The figures of the module docstring, for the cases with an analysed episode."""
    from kac_tools.reports import figures

    written: list[Path] = []
    for task, spec in tasks.TASKS.items():
        shown = {c.name: c.analysed[0].ep for c in cases if c.task == task and c.analysed}
        if not shown:
            continue
        written += spec.analysis.figures(shown, out, limit, _slug)
        learners = {n: ep for n, ep in shown.items()
                    if np.isfinite(np.asarray(ep["td_error"], dtype=float)).any()}
        if learners:
            steps = max(len(ep["step"]) for ep in learners.values())
            written.append(figures.fig_learning(learners, out / f"{task}_learning.png",
                                                window=max(1, min(100, steps // 10))))
        if len(shown) > 1:
            written.append(figures.fig_overlay(shown, out / f"{task}_overlay.png", co_ref=limit))
    return written


# -------------------------------------------------------------------------------------- main





def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ros2 run kac_tools analyze", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="What happened in a bag: Table 1 (tunnel), the speed against the optimum "
                    "(crawler) or the environment episodes' returns (gym), figures and "
                    "provenance; several bags or runs side by side.",
        epilog=__doc__.split("\n\n", 2)[2])
    p.add_argument("paths", nargs="+", metavar="BAG_OR_RUN_DIR",
                   help="a bag, a run folder (bags as subfolders) or a folder of runs")
    p.add_argument("--window", type=cli.positive_int, default=None,
                   help="steps at the end of each episode the numbers cover; gym: the last "
                        "environment episodes (default: "
                        + ", ".join(f"{t.analysis.window} {n}" for n, t in tasks.TASKS.items())
                        + ")")
    p.add_argument("--limit", type=cli.positive_float, default=25.0,
                   help="tunnel CO limit for the time above it and the excess [ppm] (default 25)")
    p.add_argument("--out", type=Path, metavar="DIR", help="write the table and the figures here")
    p.add_argument("--format", choices=("md", "csv", "json"), default="md",
                   help="table format on stdout and in DIR/summary.* (default md)")
    p.add_argument("--allow-partial", action="store_true",
                   help="also compute the numbers of partial episodes (rows marked)")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        print(f"analyze: --out {args.out} exists and is not a folder", file=sys.stderr)
        return 2
    cases, problems = find_cases(args.paths)
    for case in cases:
        analyse(case, args.window, args.limit, args.allow_partial)
    written: list[Path] = []
    if args.out is not None:
        import os
        os.environ.setdefault("MPLBACKEND", "Agg")
        args.out.mkdir(parents=True, exist_ok=True)
        written = write_figures(cases, args.out, args.limit)
    if args.format == "json":
        text = as_json(cases, problems, args.limit, written)
    elif args.format == "csv":
        text = as_csv(cases)
    else:
        text = markdown(cases, problems, args.limit, written)
    sys.stdout.write(text)
    if args.out is not None:
        (args.out / f"summary.{args.format}").write_text(text)
    if args.format != "md":   # the notes are in the md and json text; csv has no room for them
        for line in ([e.note for c in cases for e in c.episodes if e.note] + problems
                     if args.format == "csv" else []):
            print(f"analyze: {line}", file=sys.stderr)
    left_out = problems or any(e.metrics is None for c in cases for e in c.episodes)
    return 1 if left_out or not cases else 0


if __name__ == "__main__":
    sys.exit(main())
