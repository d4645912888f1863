#!/usr/bin/env python3
"""The paper's reproduction in one command: Table 1's 6 tunnel cases (uncontrolled, threshold,
PI, controllers 1-3; 10 episodes x 5,000 steps, in-process) and Fig. 1's 240 crawler trials
(main, Eq. 27, and alternative, Eq. 29, at N = 5 10 15 25 40 60, 20 trials x 20,000 steps,
batched per setting), compared row by row with the stored tables.

    python scripts/reproduce_paper.py                     # all of it, 2 tasks at a time
    python scripts/reproduce_paper.py --tunnel-episodes 1 --crawler-trials 2 --crawler-steps 2000
    python scripts/reproduce_paper.py --bench 4 --bench-steps 2000   # batched vs per-trial speed

The tasks (60 tunnel episodes, 12 crawler settings) run as one sweep (kac_tools.experiments.reproduce,
kac_tools.runs.sweep: ``--jobs`` at a time on a local Ray, ``--jobs 1`` in this process). The
stored rows are docs/figures/tunnel/summary.json and docs/figures/crawler/summary.json; a
regenerated row "holds" when its mean lies within the stored row's sd (across episodes or
trials) of the stored mean. Outputs in OUT (default results/reproduce): tunnel_table1.md,
crawler_table.md, comparison.md (every compared number), reproduction.json (rows, comparison,
times, load averages, the checkout) and the crawler's trial records under OUT/trials/inprocess/
(``experiment_crawler.py --analyze-only --out OUT`` draws Fig. 1 from them).

Times: wall seconds of the whole run and the sum of the tasks' process CPU seconds (the CPU
seconds over the cores used is the run's wall time on an idle machine), with the load average
before and after. ``--bench K`` instead times, in this process and interleaved, K per-trial
crawler runs (kac_tools.runs.inprocess.run_episode) against one batch of the same K trials
(kac_controller.batched), for main and alternative at each N, and prints steps/s per core.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("kac_controller", "crawler_sim", "tunnel_sim", "kac_ros_common", "kac_tools"):
    sys.path.append(str(ROOT / "src" / _pkg))   # fallback when the environment is not sourced

from kac_tools.reports import analysis  # noqa: E402
from kac_tools.runs import sweep  # noqa: E402
from kac_tools.experiments import crawler_trials as ct  # noqa: E402
from kac_tools.experiments import reproduce as rp  # noqa: E402
from kac_tools.runs.progress import Progress  # noqa: E402
from kac_tools.experiments.tunnel_trials import PAPER_CASES  # noqa: E402

TUNNEL_CASES = [c for c in PAPER_CASES if c != "dqn"]   # the 6 cases of the paper's Table 1
WINDOWS = (5, 10, 15, 25, 40, 60)


def load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def run(args) -> dict:
    tasks = (rp.crawler_tasks(ct.PAPER_METHODS, args.windows, args.crawler_trials,
                              args.crawler_steps, args.seed)
             + rp.tunnel_tasks(TUNNEL_CASES, args.tunnel_episodes, args.tunnel_steps, args.seed))
    kinds = collections.Counter(k for k, _ in tasks)
    print(f"[reproduce] {kinds['tunnel']} tunnel episodes ({len(TUNNEL_CASES)} cases x "
          f"{args.tunnel_episodes} x {args.tunnel_steps:,} steps) and {kinds['crawler']} crawler "
          f"settings ({args.crawler_trials} trials x {args.crawler_steps:,} steps each, batched), "
          f"{args.jobs} at a time; load average {load()}", file=sys.stderr)
    store = ct.cache(args.out, "inprocess")
    episodes: dict = {c: {} for c in TUNNEL_CASES}
    recs: dict = {}
    cpu = dict.fromkeys(kinds, 0.0)

    def tunnel_done(result, cpu_s) -> str:
        name, seed, metrics = result
        episodes[name][seed] = metrics
        return f"tunnel {name} seed {seed}"

    def crawler_done(result, cpu_s) -> str:
        for rec in result:
            ct.save(store, rec)
            recs.setdefault((rec["method"], rec["window"]), []).append(rec)
        fr = np.mean([r["fraction_last"] for r in result])
        return (f"crawler {ct.setting_name(result[0]['method'], result[0]['window'])}: "
                f"{fr:.3f} of optimum ({cpu_s:.0f} CPU s)")
    on_done = {"tunnel": tunnel_done, "crawler": crawler_done}   # per kind of work item
    bar = Progress("reproduce: tasks", len(tasks))
    load0, c0, w0 = os.getloadavg(), time.process_time(), time.perf_counter()
    done = 0
    try:
        for _, (kind, result, cpu_s, _wall) in sweep.run(
                rp.run_task, tasks, args.jobs, args.ray_address,
                tick=lambda: bar.advance(done, "tasks"), tick_s=5.0):
            done += 1
            cpu[kind] += cpu_s
            text = on_done[kind](result, cpu_s)
            bar.advance(done, f"tasks; last {text}; load {load()}")
    finally:
        sweep.shutdown()
    bar.finish()
    wall = time.perf_counter() - w0
    timing = {"wall_s": wall, "task_cpu_s": cpu, "driver_cpu_s": time.process_time() - c0,
              "load_before": list(load0), "load_after": list(os.getloadavg()), "jobs": args.jobs}
    tunnel_rows = {c: analysis.aggregate(episodes[c][s] for s in sorted(episodes[c]))
                   for c in TUNNEL_CASES}
    crawler_rows = ct.sort_rows(ct.setting_rows(recs, ct.references()["optimum_m_per_step"]))
    return {"timing": timing, "tunnel_rows": tunnel_rows, "crawler_rows": crawler_rows}


def compare(res: dict) -> tuple[list, str]:
    """Every regenerated number against its stored mean ± sd (Markdown and a flat list)."""
    flat, lines = [], ["## Tunnel, Table 1 (stored: docs/figures/tunnel/summary.json)", "",
                       "| case | metric | regenerated | stored ± sd | off by (sd) | holds | equal |",
                       "|---|---|---|---|---|---|---|"]
    stored_t = json.loads(rp.TUNNEL_SUMMARY.read_text())["rows"]
    for case, row in res["tunnel_rows"].items():
        for k, a, b, sd, z, within, equal in rp.compare_rows(row, stored_t[case],
                                                               rp.TUNNEL_METRICS):
            flat.append(("tunnel", case, k, a, b, sd, z, within, equal))
            lines.append(f"| {case} | {k} | {a:.4g} | {b:.4g} ± {sd:.2g} | {z:.2f} | "
                         f"{'yes' if within else '**no**'} | {'yes' if equal else 'no'} |")
    lines += ["", "## Crawler, Fig. 1 (stored: docs/figures/crawler/summary.json)", "",
              "| method | N | regenerated mean fraction | stored ± sd | off by (sd) | holds | "
              "trials equal to the stored |", "|---|---|---|---|---|---|---|"]
    stored_c = {(r["method"], r["window"]): r for r in
                json.loads(rp.CRAWLER_SUMMARY.read_text())["rows"]}
    for row in res["crawler_rows"]:
        ref = stored_c.get((row["method"], row["window"]))
        if ref is None:
            continue
        (k, a, b, sd, z, within, equal), = rp.compare_rows(
            {"mean": row["mean"]}, {"mean": ref["mean"], "mean_sd": ref["sd"]}, ["mean"])
        same = sum(x == y for s, x in zip(row["seeds"], row["fractions"])
                   for t, y in zip(ref["seeds"], ref["fractions"]) if s == t)
        flat.append(("crawler", row["method"], row["window"], a, b, sd, z, within, equal))
        lines.append(f"| {row['label']} | {row['window']} | {a:.3f} | {b:.3f} ± {sd:.3f} | "
                     f"{z:.2f} | {'yes' if within else '**no**'} | {same}/{row['trials']} |")
    held = sum(f[7] for f in flat)
    lines += ["", f"{held} of {len(flat)} regenerated numbers lie within the stored ± sd."]
    return flat, "\n".join(lines)


def crawler_table(rows: list) -> str:
    lines = ["| method | N | trials | mean fraction of optimum | sd | median | found a gait "
             "(> 50 %) | trapped |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['window']} | {r['trials']} | {r['mean']:.3f} | "
                     f"{r['sd']:.3f} | {r['median']:.3f} | "
                     f"{round(r['found_gait'] * r['trials'])}/{r['trials']} | "
                     f"{r['trapped']}/{r['trials']} |")
    return "\n".join(lines)


def bench(args) -> None:
    """Steps/s per core of K per-trial runs and of one batch of the same K trials, interleaved
    per setting in this process (one core)."""
    from kac_tools.runs.inprocess import run_episode
    base = ct.yaml_params()
    seeds = list(range(args.seed, args.seed + args.bench))
    print(f"[bench] {args.bench} trials x {args.bench_steps:,} steps per setting, per-trial then "
          f"batched; load average {load()}", file=sys.stderr)
    print("| method | N | per-trial steps/s | batched steps/s | batched / per-trial | load |")
    print("|---|---|---|---|---|---|")
    tot = {"per": 0.0, "bat": 0.0}
    for method in ct.PAPER_METHODS:
        for n in args.windows:
            values = ct.agent_values(method, n, {}, base)
            kind = ct.METHODS[method][1]
            c0 = time.process_time()
            for s in seeds:
                run_episode("crawler", kind, args.bench_steps, s, values=values)
            c1 = time.process_time()
            ct.batched_run(kind, seeds, args.bench_steps, values)
            c2 = time.process_time()
            steps = args.bench * args.bench_steps
            tot["per"] += c1 - c0
            tot["bat"] += c2 - c1
            print(f"| {method} | {n} | {steps / (c1 - c0):,.0f} | {steps / (c2 - c1):,.0f} | "
                  f"{(c1 - c0) / (c2 - c1):.2f} | {load()} |", flush=True)
    print(f"| all | | {tot['per']:.1f} CPU s | {tot['bat']:.1f} CPU s | "
          f"{tot['per'] / tot['bat']:.2f} | {load()} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "reproduce")
    p.add_argument("--seed", type=int, default=1, help="episode / trial i uses seed SEED + i")
    p.add_argument("--tunnel-episodes", type=int, default=10)
    p.add_argument("--tunnel-steps", type=int, default=5000)
    p.add_argument("--crawler-trials", type=int, default=20)
    p.add_argument("--crawler-steps", type=int, default=20000)
    p.add_argument("--windows", type=int, nargs="+", default=list(WINDOWS))
    p.add_argument("--bench", type=int, metavar="K", help="only time K per-trial crawler runs "
                   "against one batch of K, per setting (steps/s per core)")
    p.add_argument("--bench-steps", type=int, default=2000)
    sweep.add_arguments(p)
    args = p.parse_args(argv)
    if args.bench:
        bench(args)
        return 0
    if min(args.tunnel_episodes, args.crawler_trials, args.jobs) < 1 or \
            args.crawler_steps < ct.METRIC_WINDOW or args.tunnel_steps < 500:
        p.error("--tunnel-episodes, --crawler-trials, --jobs >= 1; --crawler-steps >= 1000, "
                "--tunnel-steps >= 500 (the metrics' windows)")
    args.out.mkdir(parents=True, exist_ok=True)
    res = run(args)
    flat, text = compare(res)
    t = res["timing"]
    cpu = sum(t["task_cpu_s"].values())
    timing = (f"wall {t['wall_s']:.0f} s ({t['wall_s'] / 60:.1f} min), tasks' CPU {cpu:.0f} s "
              f"(tunnel {t['task_cpu_s']['tunnel']:.0f} s, crawler "
              f"{t['task_cpu_s']['crawler']:.0f} s; {cpu / 2:.0f} s = {cpu / 120:.1f} min on 2 "
              f"idle cores), {t['jobs']} at a time, load average "
              f"{' / '.join(f'{x:.1f}' for x in t['load_before'])} before, "
              f"{' / '.join(f'{x:.1f}' for x in t['load_after'])} after")
    (args.out / "tunnel_table1.md").write_text(analysis.markdown_table(res["tunnel_rows"]) + "\n")
    (args.out / "crawler_table.md").write_text(crawler_table(res["crawler_rows"]) + "\n")
    (args.out / "comparison.md").write_text(f"Reproduction: {timing}.\n\n{text}\n")
    res.update(comparison=flat, versions=ct.versions(),
               command=" ".join([Path(sys.argv[0]).name] + sys.argv[1:]))
    (args.out / "reproduction.json").write_text(json.dumps(res, indent=2, default=str))
    print(analysis.markdown_table(res["tunnel_rows"]))
    print()
    print(crawler_table(res["crawler_rows"]))
    print()
    print(text)
    print(f"\n[reproduce] {timing}; outputs in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
