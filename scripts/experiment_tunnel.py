#!/usr/bin/env python3
"""The tunnel reproduction: Table 1 and Figs. 2-5 of the paper, plus stronger baselines.

    python scripts/experiment_tunnel.py                     # 10 episodes x 5000 steps, all cases
    python scripts/experiment_tunnel.py --episodes 2 --steps 600 --out /tmp/t   # a quick look
    python scripts/experiment_tunnel.py --analyze-only      # tables and figures from existing bags
    python scripts/experiment_tunnel.py --ejf-study         # where CO settles vs Eq. 47's E_JF unit

Cases (each one run of E episodes; episode e uses seed + e, so every case sees the same traffic):
uncontrolled (15 fixed fans), threshold, PI, controller 1 (RLS natural actor-critic), controller 2
(kernel actor-critic, alternative Eq. 29), controller 3 (main Eq. 27), and DQN (deep RL), at the
paper's settings (config/tunnel.yaml), and controllers 2, 3 and DQN tuned beyond the paper
(config/tunnel_tuned.yaml, docs/tuning.md) as the *_tuned cases, and the residual kernel
actor-critic beyond the paper (config/tunnel_residual.yaml) as residual_beyond.
``--backend ros`` (default) runs each case through real ROS 2 nodes with MCAP recording
(scripts/run_experiment.py, each on its own ROS_DOMAIN_ID); ``--backend inprocess`` runs the same
loop without ROS (no bags) for quick studies, and so does ``--ejf-study``. Cases (ros) and
episodes (in-process) run as Ray tasks (kac_tools.runs.sweep): up to ``--jobs`` at a time on a local
Ray, or on a cluster with ``--ray-address``; ``--jobs 1`` runs them one after another from this
process. On a cluster a ROS case writes its bags on the node that runs it, and the analysis
reads OUT/bags here: OUT must be a directory every node shares at the same path.
Outputs in OUT (default results/tunnel): bags/<case>/episode_NNN, table1.md, table1.csv,
summary.json, fig*.png.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "kac_tools"))

import numpy as np  # noqa: E402

from kac_tools.reports import analysis, figures  # noqa: E402
from kac_tools.runs import sweep  # noqa: E402
from kac_tools.runs.cli import parse_pairs  # noqa: E402
from kac_tools.runs.orchestrate import PLANTS, ROOT, recorded_steps  # noqa: E402
from kac_tools.runs.progress import Progress  # noqa: E402
from kac_tools.experiments.tunnel_trials import (CASES, PAPER_TABLE1, check_cases,  # noqa: E402
                                     inprocess_episode, params_file, ros_case, settling_peak)


def run_dir(args, name: str) -> Path:
    return args.out / "bags" / f"tunnel_{name}"


def run_ros(cases, args) -> None:
    names = list(cases)
    trials = []
    for index, (name, kind) in enumerate(cases.items()):
        cmd = [sys.executable, str(ROOT / "scripts" / "run_experiment.py"), "--task", "tunnel",
               "--controller", kind, "--name", f"tunnel_{name}", "--params-file", str(params_file(name)),
               "--episodes", str(args.episodes), "--steps", str(args.steps),
               "--seed", str(args.seed), "--out", str(args.out / "bags"), "--no-progress",
               "--no-summary"]
        if args.domain_id is not None:     # else each run reserves a free domain itself
            cmd += ["--domain-id", str(args.domain_id + index)]
        for item in args.set:
            cmd += ["--set", item]
        trials.append((cmd, str(args.out / f"run_{name}.log")))
    bar = Progress("tunnel", len(cases) * args.episodes * args.steps)
    finished: set[str] = set()
    failures = []

    def show():
        steps = {name: recorded_steps(run_dir(args, name), args.steps, PLANTS["tunnel"]["state_topic"]) for name in cases}
        running = [n for n in names if n not in finished and steps[n] > 0]
        bar.advance(sum(steps.values()), f"steps, recording: {', '.join(running) or '-'}")

    try:
        for i, code in sweep.run(ros_case, trials, args.jobs, args.ray_address,
                                 errors="return", tick=show, tick_s=1.0, stop_s=60.0):
            name = names[i]
            finished.add(name)
            if isinstance(code, sweep.TrialFailed) or code != 0:
                failures.append(name)
                why = code.cause if isinstance(code, sweep.TrialFailed) else f"exit {code}"
                print(f"\n{name} failed ({why}); see {args.out / f'run_{name}.log'}", file=sys.stderr)
            show()
    finally:
        sweep.shutdown()
    bar.finish()
    if failures:
        raise SystemExit(f"experiment_tunnel: cases failed: {', '.join(failures)}")


def run_inprocess(cases, args) -> dict:
    values = parse_pairs(args.set, "--set")
    jobs = [(name, (name, kind, args.steps, args.seed + e, values)) for name, kind in cases.items()
            for e in range(args.episodes)]
    eps: list = [None] * len(jobs)
    bar = Progress("tunnel in-process", len(jobs))
    try:
        for done, (i, ep) in enumerate(sweep.run(inprocess_episode, [(j,) for _, j in jobs],
                                                 args.jobs, args.ray_address), start=1):
            eps[i] = ep
            bar.advance(done, "episodes")
    finally:
        sweep.shutdown()
    bar.finish()
    out: dict = {name: [] for name in cases}
    for (name, _), ep in zip(jobs, eps):       # in episode order, whatever order they finished in
        out[name].append(ep)
    return out


def settling_study(args) -> dict:
    """Where the learned peak CO settles under each reading of Eq. 47's E_JF unit (in-process,
    controller 3 at the paper's settings, the same seeds): kWh/16 (fraction of full fan power,
    our default) and kWh."""
    readings = {"E_JF = kWh / 16 (default)": 16.0, "E_JF = kWh": 1.0}
    jobs = [(unit, args.seed + e, args.steps) for unit in readings.values() for e in range(args.episodes)]
    try:
        results = sweep.run_all(settling_peak, [(j,) for j in jobs], args.jobs, args.ray_address)
    finally:
        sweep.shutdown()
    rows = {name: results[i * args.episodes:(i + 1) * args.episodes] for i, name in enumerate(readings)}
    figures.fig_settling(rows, args.out / "fig_ejf_settling.png")
    (args.out / "ejf_settling.json").write_text(json.dumps(rows, indent=2))
    for name, vals in rows.items():
        print(f"  {name:28s} mean peak CO over the last 500 steps: {np.mean(vals):.2f} ppm "
              f"(episodes: {', '.join(f'{v:.2f}' for v in vals)})")
    return rows


def analyze(runs: dict, args) -> dict:
    rows = {name: analysis.aggregate(analysis.tunnel_metrics(ep) for ep in eps) for name, eps in runs.items()}
    table = analysis.markdown_table(rows)
    (args.out / "table1.md").write_text(table + "\n")
    (args.out / "table1.csv").write_text(analysis.csv_table(rows))
    paper = {k: dict(v, episodes=10) for k, v in PAPER_TABLE1.items()}
    paper_table = analysis.markdown_table(
        {f"paper: {k}": {**v, "starts_per_min": float("nan"), "over_limit": float("nan")} for k, v in paper.items()},
        spread=False)
    (args.out / "table1_paper.md").write_text(paper_table + "\n")
    ratios = {}
    if "uncontrolled" in rows:
        u = rows["uncontrolled"]
        for name, r in rows.items():
            ratios[name] = {"std_ratio": u["co_std"] / r["co_std"], "max_vs_limit": r["co_max"] / 25.0 - 1.0,
                            "energy_change": r["energy_kwh"] / u["energy_kwh"] - 1.0}
    summary = {"rows": rows, "ratios": ratios, "paper": PAPER_TABLE1,
               "paper_ratios": {"std_ratio": 2.23 / 0.59, "max_vs_limit": 25.45 / 25 - 1, "energy_change": 3428 / 3750 - 1},
               "episodes": args.episodes, "steps": args.steps, "seed": args.seed}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    # figures
    main = next((n for n in ("controller3_main", *runs) if n in runs), None)
    figures.fig_peak_co(runs[main][0], args.out / "fig3_peak_co_main.png",
                        title=f"{main}, episode 0: peak CO and fans (paper Fig. 3)")
    if "pi" in runs:
        figures.fig_peak_co(runs["pi"][0], args.out / "fig3_peak_co_pi.png", title="PI, episode 0")
    surface = {n: runs[n][0] for n in ("uncontrolled", main) if n in runs and "co" in runs[n][0]}
    if surface:
        figures.fig_co_surface(surface, args.out / "fig2_fig4_co_profile.png")
    figures.fig_block_std(runs, args.out / "fig5_block_std.png")
    figures.fig_learning({n: runs[n][0] for n in runs if CASES.get(n) in ("kernel_ac_main", "kernel_ac_alternative",
                                                                       "nac_rls", "dqn")},
                         args.out / "fig_learning_curves.png")
    print(table)
    print("\nratios against our uncontrolled case (paper, main: std / 3.78, max +1.8 %, energy -8.6 %):")
    for name, r in ratios.items():
        print(f"  {name:26s} std / {r['std_ratio']:.2f}, max {100 * r['max_vs_limit']:+.1f} % vs 25 ppm, "
              f"energy {100 * r['energy_change']:+.1f} %")
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES),  # all
                   help="default: all; the *_tuned cases use config/tunnel_tuned.yaml")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "tunnel")
    p.add_argument("--backend", choices=("ros", "inprocess"), default="ros")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="agent parameter override for every case")
    p.add_argument("--domain-id", type=int)
    p.add_argument("--analyze-only", action="store_true")
    p.add_argument("--ejf-study", action="store_true",
                   help="only the E_JF-unit study (in-process): where the learned CO settles")
    sweep.add_arguments(p)
    p.set_defaults(jobs=max(1, (os.cpu_count() or 2) // 2 + 1))   # cases (ros) or episodes at a time
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    cases = {name: CASES[name] for name in args.cases}
    if not args.analyze_only:
        check_cases(cases, args.set)
    t0 = time.monotonic()
    if args.ejf_study:
        settling_study(args)
        return 0
    if args.backend == "inprocess":
        runs = run_inprocess(cases, args)
    else:
        if not args.analyze_only:
            run_ros(cases, args)
        t_load = time.monotonic()
        runs = {}
        for name, kind in cases.items():
            runs[name] = analysis.load_run(run_dir(args, name), jobs=args.jobs,
                                           with_profiles=name in ("uncontrolled", "controller3_main"))
            print(f"loaded {name} ({time.monotonic() - t_load:.0f} s)", file=sys.stderr)
    print(f"runs finished in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    analyze(runs, args)
    print(f"tables and figures in {args.out} ({time.monotonic() - t0:.0f} s in all)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
