#!/usr/bin/env python3
"""Benchmark the crawler plant: construction (exact transition table), step, optimum.

    python scripts/bench_crawler.py [--steps 200000] [--noise 0.01]

Prints microseconds per step for CrawlerPlant.step (motor directions, full result dataclass),
step_index (action index) and the raw table look-up the in-process loops can use, plus the
time to build the table and to compute the exact optimum. No ROS needed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "crawler_sim"))

import numpy as np  # noqa: E402

from crawler_sim import (ACTIONS, CrawlerConfig, CrawlerPlant, optimal_gait,  # noqa: E402
                         random_policy_speed)


def timeit(fn, n):
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--noise", type=float, default=0.0, help="angle_noise_std [rad]")
    ap.add_argument("--arm-levels", type=int, default=9)
    ap.add_argument("--hand-levels", type=int, default=13)
    args = ap.parse_args(argv)
    cfg = CrawlerConfig(angle_noise_std=args.noise, arm_levels=args.arm_levels,
                        hand_levels=args.hand_levels)

    t0 = time.perf_counter()
    plant = CrawlerPlant(cfg, seed=0)
    build_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    gait = optimal_gait(plant=plant)
    v_rand = random_policy_speed(plant=plant)
    opt_ms = (time.perf_counter() - t0) * 1e3

    acts = np.random.default_rng(0).integers(0, 4, args.steps)
    dirs = [ACTIONS[a] for a in acts]

    def run_step(n):
        step = plant.step
        for k in range(n):
            step(dirs[k])

    def run_index(n):
        step = plant.step_index
        for k in range(n):
            step(int(acts[k]))

    def run_table(n):
        nxt, disp = plant.table.next_state, plant.table.displacement
        s, x = plant.state_index, 0.0
        for k in range(n):
            a = acts[k]
            x += disp[s, a]
            s = nxt[s, a]

    n = args.steps
    us_step = timeit(run_step, n)
    us_index = timeit(run_index, n)
    us_table = timeit(run_table, n)
    print(f"config: {cfg.arm_levels}x{cfg.hand_levels} lattice, substeps={cfg.substeps}, "
          f"noise={cfg.angle_noise_std} rad")
    print(f"table build (exact contact, {cfg.n_states * 4} edges): {build_ms:8.1f} ms")
    print(f"optimum + random-policy speed:                 {opt_ms:8.1f} ms")
    print(f"step(directions) -> CrawlerStepResult: {us_step:7.2f} us/step")
    print(f"step_index(a)    -> CrawlerStepResult: {us_index:7.2f} us/step")
    print(f"raw table look-up (numpy scalar):      {us_table:7.2f} us/step")
    print(f"optimum {gait.speed:.6f} m/step over a {len(gait.actions)}-step cycle, "
          f"random policy {v_rand:.3g} m/step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
