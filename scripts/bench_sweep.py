"""What running sweeps on Ray costs on this machine, against a plain process pool.

    python scripts/bench_sweep.py [--trials 8] [--steps 3000] [--repeat 3]

Measures, each ``--repeat`` times (medians printed):
- start-up: ``ray.init`` of a local Ray with 2 CPUs, and a 2-process pool's first (no-op) task;
- overhead per trial: 100 no-op trials on each, wall time per trial once started;
- throughput on real trials (``kac_tools.runs.sweep.episode_metrics``, crawler, main critic, N 25):
  serial in this process, Ray with 1 CPU, Ray with 2 CPUs, and the pool with 2 processes, in
  trials per minute once the workers are up.
The machine is shared: quote medians and ratios, not single runs.
"""
from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/kac_controller", "src/tunnel_sim", "src/crawler_sim", "src/kac_tools"):
    sys.path.insert(0, str(ROOT / sub))

from kac_tools.runs import sweep  # noqa: E402


def noop(i: int) -> int:
    return i


def trial_args(n: int, steps: int):
    return [("crawler", "kernel_ac_main", steps, seed, {"critic.window": 25}) for seed in range(1, n + 1)]


def ray_startup_and_overhead(jobs: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    sweep.run_all(noop, [(0,)], jobs=jobs)           # starts the local Ray
    start = time.perf_counter() - t0
    t1 = time.perf_counter()
    sweep.run_all(noop, [(i,) for i in range(100)], jobs=jobs)
    per = (time.perf_counter() - t1) / 100
    sweep.shutdown()
    return start, per


def _pool(jobs: int) -> ProcessPoolExecutor:
    # spawned, not forked: this process has used Ray, and a forked child of it can crash
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))


def pool_startup_and_overhead(jobs: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    with _pool(jobs) as pool:
        pool.submit(noop, 0).result()
        start = time.perf_counter() - t0
        t1 = time.perf_counter()
        list(pool.map(noop, range(100)))
        per = (time.perf_counter() - t1) / 100
    return start, per


def throughput(kind: str, n: int, steps: int) -> float:
    """Trials per minute once the workers are up (start-up is measured separately)."""
    args = trial_args(n, steps)
    if kind == "serial":
        t0 = time.perf_counter()
        sweep.run_all(sweep.episode_metrics, args, jobs=1)
        return n / ((time.perf_counter() - t0) / 60)
    if kind.startswith("ray"):
        workers = int(kind[-1])
        sweep.init_ray(workers, None)          # a local Ray with this many CPUs
        sweep.run_all(noop, [(0,)], jobs=2)     # workers up
        t0 = time.perf_counter()
        sweep.run_all(sweep.episode_metrics, args, jobs=2)   # at most `workers` at a time
        rate = n / ((time.perf_counter() - t0) / 60)
        sweep.shutdown()
        return rate
    with _pool(2) as pool:
        pool.submit(noop, 0).result()
        t0 = time.perf_counter()
        list(pool.map(sweep.episode_metrics, *zip(*args)))
        return n / ((time.perf_counter() - t0) / 60)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rows = {}
    for r in range(args.repeat):
        for name, fn in (("ray (2 CPUs)", ray_startup_and_overhead), ("process pool (2)", pool_startup_and_overhead)):
            start, per = fn(2)
            rows.setdefault((name, "start-up s"), []).append(start)
            rows.setdefault((name, "per no-op trial ms"), []).append(1e3 * per)
        for kind in ("serial", "ray1", "ray2", "pool2"):
            rows.setdefault((kind, f"trials/min ({args.steps}-step trials)"), []).append(
                throughput(kind, args.trials, args.steps))
        print(f"repeat {r + 1}/{args.repeat} done", file=sys.stderr, flush=True)
    print(f"| what | measure | median | min | max |  ({args.repeat} repeats, {args.trials} trials)")
    print("|---|---|---|---|---|")
    for (name, what), vals in rows.items():
        print(f"| {name} | {what} | {statistics.median(vals):.3g} | {min(vals):.3g} | {max(vals):.3g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
