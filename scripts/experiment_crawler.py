#!/usr/bin/env python3
"""The crawling-robot experiment of the paper (Fig. 1): average speed vs window size N.

    python scripts/experiment_crawler.py                       # 20 trials x 20,000 steps, main + alternative
    python scripts/experiment_crawler.py --methods main alternative main_skip alternative_skip dqn
    python scripts/experiment_crawler.py --trials 2 --windows 5 25 --steps 300 --out /tmp/c   # a quick look
    python scripts/experiment_crawler.py --analyze-only        # tables and figures from finished trials
    python scripts/experiment_crawler.py --seed 21 --methods main_tuned_skip alternative_tuned_skip dqn \
        --windows 15 25 40 60 --reference docs/figures/crawler/summary.json   # the final Fig. 1
    python scripts/experiment_crawler.py --backend ros --trials 2 --windows 25 --steps 500 --out /tmp/cr

Settings: method x window size N (default N in 5 10 15 25 40 60). Methods: ``main``
(kernel_ac_main, Eq. 27) and ``alternative`` (kernel_ac_alternative, Eq. 29) as in the paper;
beyond the paper ``main_skip`` / ``alternative_skip`` (the same with critic.skip_repeats=true, the
corner-trap remedy of docs/learning_core.md), ``dqn`` (the project's numpy DQN; it has no
window, so it is one setting), and the tuned crawler configurations, whose base parameters are
src/kac_controller/config/crawler_tuned_main.yaml and crawler_tuned_alternative.yaml instead of
crawler.yaml (docs/results_crawler.md): ``main_tuned_skip`` / ``alternative_tuned_skip`` are those
files as shipped (the final configuration, critic.skip_repeats=true), ``main_tuned`` /
``alternative_tuned`` the same with critic.skip_repeats=false (as chosen on the tuning seeds). ``--reference
SUMMARY`` adds the rows of a stored summary.json (same steps) for selected settings that have no
trials in this run, marked "(stored)" in the tables, e.g. the published 20-trial paper rows. Each setting runs ``--trials`` independent trials; trial i uses
seed ``--seed`` + i for plant and agent, the same seeds for every setting; every trial starts with
all links horizontal (the plant's reset) and a fresh learner. Agent parameters: the crawler YAML
(src/kac_controller/config/crawler.yaml: gamma 0.95, 7 x 7 RBF actor features of width 1/6 + bias,
actor alpha 0.005, reward in cm), then the method's own settings, then ``--set`` overrides, then
critic.window = N.

Metric: the average forward speed over the last 1,000 steps of a trial, in m/step and as a
fraction of the model's exact optimum (crawler_sim.gait.optimal_gait, 0.0123631 m/step); the
uniformly random policy's exact speed (crawler_sim.gait.random_policy_speed) is 0. A trial
"found a gait" when it reaches > 50 % of the optimum; it is "trapped" when it visited fewer than
3 distinct joint states in its last 1,000 steps (the corner trap: the arm held at a joint limit).

Backends. ``--backend inprocess`` (default) runs kac_tools.runs.inprocess.run_episode: the exact
control loop of the ROS system (same factory, profile, message conversion and learner status),
one trial per Ray task (kac_tools.runs.sweep: ``--jobs`` at a time on a local Ray, or on a cluster
with ``--ray-address``; ``--jobs 1`` runs them in this process). ``--batched`` runs each
setting's trials in one task instead, stepped together with numpy arrays across the trials
(kac_controller.batched, main and alternative; tests/crawler_experiment/test_batched_trials.py
checks it against the per-trial runs: the same actions, values within 1e-9), about 6-7x fewer
CPU seconds (docs/performance.md); its trials go to the same store. The in-process backend is
the default because the full experiment is 240 trials x 20,000 steps = 4.8 million lockstep steps: through DDS (plant,
agent and recorder as ROS 2 processes, about 400-1000 steps/s on this shared 2-core machine)
that would take well over an hour (2-3 h), in-process about 1,200 CPU s (10 min on 2 idle
cores), batched about 190 CPU s (docs/performance.md). ``--backend ros`` runs each setting through
kac_tools.runs.orchestrate.run (one run per setting, episodes = trials, seed = --seed, one Ray task per
setting, each run on a ROS domain of its own) and records one MCAP bag per trial under
OUT/bags/<method>_N<N>/episode_NNN; the task reads the metrics back from its bags. Use it for
small configurations or to spot-check the in-process numbers. On a cluster the bags stay on the
node that ran the setting (the trial JSONs come back to this machine).

Every finished trial is stored as JSON under OUT/trials/<backend>/ (so an interrupted run
resumes and ``--analyze-only`` works); a stored trial is reused only if its steps and parameters
match. Outputs in OUT (default results/crawler): table.md, table.csv, table_by_steps.md (mean
fraction of the optimum in 1,000-step blocks at several points of training: is T long enough?),
summary.json, fig1_speed_vs_window.png (paper methods), fig1_all_methods.png (when the
extra methods ran), fig_learning_curves.png.

The machinery (the method table, each setting's parameters, the plan, both backends and the
trial cache) is kac_tools.experiments.crawler_trials; this script is the experiment: its settings, its
tables and its figures (kac_tools.reports.figures).
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # tiny matrices: threads only oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("kac_controller", "crawler_sim", "tunnel_sim", "kac_tools"):  # fallback when not sourced
    sys.path.append(str(ROOT / "src" / _pkg))

from kac_tools.experiments import crawler_trials as ct  # noqa: E402
from kac_tools.runs import sweep  # noqa: E402
from kac_tools.runs.cli import parse_pairs  # noqa: E402
from kac_tools.experiments.crawler_trials import METHODS, METRIC_WINDOW  # noqa: E402

WINDOWS = (5, 10, 15, 25, 40, 60)
LEARNING_CURVE_N = (15, 25, 60)  # settings shown in the learning-curve figure


def table_md(rows: list) -> str:
    """Table: per setting, the fraction of the optimum over its trials."""
    lines = ["| method | N | trials | mean fraction of optimum | sd | median | found a gait (> 50 %) "
             "| trapped | mean speed [mm/step] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']}{' (stored)' if r.get('stored') else ''} | "
                     f"{r['window'] if r['window'] is not None else '-'} | {r['trials']} | "
                     f"{r['mean']:.3f} | {r['sd']:.3f} | {r['median']:.3f} | "
                     f"{round(r['found_gait'] * r['trials'])}/{r['trials']} | {r['trapped']}/{r['trials']} | "
                     f"{1000 * r['speed_mean_m']:.2f} ± {1000 * r['speed_sd_m']:.2f} |")
    return "\n".join(lines)


def table_csv(rows: list) -> str:
    csv = ["method,label,window,trials,mean_fraction,sd_fraction,median_fraction,min_fraction,"
           "max_fraction,found_gait,trapped,speed_mean_m_per_step,speed_sd_m_per_step"]
    for r in rows:
        csv.append(",".join(str(x) for x in (
            r["method"], f"\"{r['label']}\"", r["window"] if r["window"] is not None else "",
            r["trials"], f"{r['mean']:.6f}", f"{r['sd']:.6f}", f"{r['median']:.6f}", f"{r['min']:.6f}",
            f"{r['max']:.6f}", f"{r['found_gait']:.4f}", r["trapped"], f"{r['speed_mean_m']:.8f}",
            f"{r['speed_sd_m']:.8f}")))
    return "\n".join(csv) + "\n"


def table_by_steps(rows: list) -> str:
    """Is T long enough: the mean fraction of the optimum in 1,000-step blocks of training."""
    marks = sorted({s for r in rows for s in r["by_steps"]})
    show = [s for s in marks if s in (1000, 2000, 5000, 10000, 15000, 20000, 30000, 40000)] or marks
    if marks and marks[-1] not in show:
        show.append(marks[-1])
    bl = ["| method | N | " + " | ".join(f"steps {s - METRIC_WINDOW + 1:,}-{s:,}" for s in show) + " |",
          "|---|---|" + "---|" * len(show)]
    for r in rows:
        bl.append(f"| {r['label']}{' (stored)' if r.get('stored') else ''} | {r['window'] if r['window'] is not None else '-'} | " +
                  " | ".join(f"{r['by_steps'].get(s, float('nan')):.3f}" for s in show) + " |")
    return "\n".join(bl) if show else "(trials shorter than 1,000 steps: no blocks)"


def analyze(args, jobs, refs: dict, runtime_s: float | None) -> dict:
    opt, rnd = refs["optimum_m_per_step"], refs["random_m_per_step"]
    recs, missing = ct.collect(jobs, args.out, args.backend, args.steps)
    if not recs:
        raise SystemExit(f"experiment_crawler: no finished trials in {args.out / 'trials' / args.backend}")
    if missing:
        print(f"[crawler] note: {missing} planned trials are not finished; the table uses what exists",
              file=sys.stderr)
    rows = ct.setting_rows(recs, opt)
    if args.reference:
        rows += ct.reference_rows(args.reference, args.steps, args.windows,
                                  {(r["method"], r["window"]) for r in rows})
    rows = ct.sort_rows(rows)

    # tables
    table, by_steps = table_md(rows), table_by_steps(rows)
    (args.out / "table.md").write_text(
        f"Crawler, {args.steps:,} steps per trial, metric = mean speed over the last {METRIC_WINDOW:,} "
        f"steps as a fraction of the exact optimum {opt:.7f} m/step (random policy: {rnd:.2g} m/step); "
        f"backend {args.backend}; seeds {args.seed}..{args.seed + args.trials - 1}.\n\n" + table + "\n")
    (args.out / "table.csv").write_text(table_csv(rows))
    (args.out / "table_by_steps.md").write_text(
        "Mean fraction of the optimum in 1,000-step blocks during training (all trials).\n\n"
        + by_steps + "\n")

    # figures: Fig. 1 (paper methods), all methods, paper vs tuned, learning curves
    from kac_tools.reports import figures
    results = {}
    for r in rows:
        if r["window"] is not None:
            results.setdefault(r["label"], {})[r["window"]] = [f * opt for f in r["fractions"]]
    label = {m: METHODS[m][0] for m in METHODS}
    paper = {label[m]: results[label[m]] for m in ct.PAPER_METHODS if label[m] in results}
    figs = []
    if paper:
        figs.append(figures.fig_crawler_window(paper, args.out / "fig1_speed_vs_window.png", opt, rnd))
    if len(results) > len(paper):
        figs.append(figures.fig_crawler_window(results, args.out / "fig1_all_methods.png", opt, rnd))
    tuned = {label[m]: results[label[m]] for m in ct.PAPER_METHODS + ct.TUNED_METHODS
             if label[m] in results}
    if any(label[m] in results for m in ct.TUNED_METHODS):
        peer = next((r for r in rows if r["method"] == "dqn"), None)
        figs.append(figures.fig_crawler_tuned(tuned, args.out / "fig1_tuned_vs_paper.png", opt,
                                              peer["mean"] if peer else None, args.steps))
    figs.append(figures.fig_crawler_learning(recs, args.out / "fig_learning_curves.png", opt,
                                             label, LEARNING_CURVE_N))

    summary = {
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]) if sys.argv else "",
        "backend": args.backend, "trials": args.trials, "steps": args.steps,
        "windows": list(args.windows), "methods": list(args.methods),
        "seeds": list(range(args.seed, args.seed + args.trials)),
        "metric": f"mean displacement per step over the last {METRIC_WINDOW} steps",
        "gait_threshold": ct.GAIT_THRESHOLD, "references": refs,
        "agent_params": {ct.setting_name(m, n): ct.agent_values(m, n, args.overrides, args.base)
                         for m, n in ct.settings(args.methods, args.windows)},
        "rows": rows, "missing_trials": missing, "runtime_s": runtime_s,
        "versions": ct.versions(), "figures": [str(Path(f).name) for f in figs],
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(table)
    print()
    print(by_steps)
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--trials", type=int, default=20, help="independent trials per setting")
    p.add_argument("--steps", type=int, default=20000, help="control steps per trial (T)")
    p.add_argument("--seed", type=int, default=1, help="trial i uses seed SEED + i (every setting)")
    p.add_argument("--windows", type=int, nargs="+", default=list(WINDOWS), help="window sizes N")
    p.add_argument("--methods", nargs="+", default=list(ct.PAPER_METHODS), choices=list(METHODS))
    p.add_argument("--backend", choices=("inprocess", "ros"), default="inprocess")
    p.add_argument("--batched", action="store_true", help="in-process: one task per setting "
                   "that steps its trials together (kac_controller.batched; main and "
                   "alternative only, tested equal to the per-trial runs)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "crawler")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="agent parameter override for every setting, e.g. critic.gamma=0.9")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the first ROS run")
    p.add_argument("--analyze-only", action="store_true", help="no new trials: tables and figures")
    p.add_argument("--reference", type=Path, help="a stored summary.json whose rows fill in "
                   "selected settings that have no trials here (e.g. the published paper rows)")
    sweep.add_arguments(p)
    args = p.parse_args(argv)
    if args.trials < 1 or args.steps < METRIC_WINDOW // 10 or args.jobs < 1:
        p.error("--trials and --jobs must be >= 1, --steps >= 100")
    if any(n < 1 for n in args.windows):
        p.error("--windows must be >= 1")
    if args.batched and args.backend != "inprocess":
        p.error("--batched is an in-process option")
    args.overrides = parse_pairs(args.set, "--set")
    ct.check_overrides(args.overrides, args.methods)
    args.base = ct.yaml_params()
    args.out.mkdir(parents=True, exist_ok=True)
    refs = ct.references()
    jobs = ct.plan(args.methods, args.windows, args.trials, args.seed, args.overrides, args.base)
    t0 = time.monotonic()
    runtime = None
    if not args.analyze_only:
        if args.backend == "inprocess":
            ct.run_inprocess(jobs, args.out, args.steps, refs["optimum_m_per_step"], args.jobs,
                             args.ray_address, batched=args.batched)
        else:
            ct.run_ros(jobs, args.out, args.trials, args.steps, args.seed,
                       refs["optimum_m_per_step"], args.jobs, args.ray_address, args.domain_id)
        runtime = time.monotonic() - t0
        print(f"[crawler] trials finished in {runtime / 60:.1f} min", file=sys.stderr)
    analyze(args, jobs, refs, runtime)
    print(f"[crawler] tables and figures in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
