#!/usr/bin/env python3
"""Systematic tuning of the threshold and PI baselines on the tunnel plant.

Method (docs/tunnel_plant.md, "Baseline tuning"):
* Stage 1 (grid): for each seed the plant runs 15 fixed fans up to step 5000 - 500 - WARM
  (the controllers hold no long-lived state: PI's integrator and the threshold's hysteresis
  settle within WARM = 100 steps), the state is snapshotted, and every candidate runs the last
  500 + WARM steps from that snapshot. Score over the last 500 steps, mean over the seeds:

      J = co_std + 2 * max(0, co_max - 25) + 10 * (E / 3750 - 1)

  (1 ppm of std ~ 10 % energy; every ppm of peak CO above the 25 ppm limit costs 2).
* Stage 2: the best few of each family run full 5000-step episodes on 10 seeds (1..10), which
  is the reported result.

Usage: python scripts/tune_baselines.py [--grid 1|2|realistic|quick] [--seeds 4] [--top 3]
                                       [--mode smooth|realistic]
"""
from __future__ import annotations

import argparse
import copy
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("tunnel_sim", "kac_controller"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from kac_controller.baselines import FixedFans, PIController, ThresholdController  # noqa: E402
from kac_controller.interface import Observation  # noqa: E402
from tunnel_sim import TunnelConfig, TunnelPlant, result_signals  # noqa: E402

STEPS, WINDOW, WARM = 5000, 500, 100
EMPTY = np.zeros(0)


def score(m: dict) -> float:
    return m["co_std"] + 2.0 * max(0.0, m["co_max"] - 25.0) + 10.0 * (m["energy_kwh"] / 3750.0 - 1.0)


def window_metrics(co, energy, running, starts) -> dict:
    return {"co_mean": float(co.mean()), "co_std": float(co.std()), "co_max": float(co.max()),
            "co_min": float(co.min()), "energy_kwh": float(energy.sum()),
            "fans_mean": float(running.mean()), "starts": int(starts.sum())}


def run(plant: TunnelPlant, ctl, steps: int, r) -> dict:
    """Closed loop from the current plant state (r = its last result); metrics of the last
    WINDOW steps."""
    ctl.reset()
    co = np.empty(steps)
    en = np.empty(steps)
    nr = np.empty(steps)
    st = np.empty(steps)
    obs = Observation(EMPTY, result_signals(r))
    for k in range(steps):
        a = ctl.act(obs)
        r = plant.step(int(a.applied[0]))
        obs = Observation(EMPTY, result_signals(r))
        ctl.observe(0.0, obs)
        co[k], en[k], nr[k], st[k] = r.co_peak_ppm, r.energy_kwh, r.fans_running, r.fans_started
    w = slice(-WINDOW, None)
    return window_metrics(co[w], en[w], nr[w], st[w])


def snapshots(cfg, seeds):
    out = []
    for s in seeds:
        p = TunnelPlant(cfg, s)
        r = p.reset(s)
        for _ in range(STEPS - WINDOW - WARM):
            r = p.step(cfg.fans_nominal)
        out.append((p, r))
    return out


def evaluate(make, params, snaps):
    ms = []
    for p0, r0 in snaps:
        ms.append(run(copy.deepcopy(p0), make(**params), WINDOW + WARM, r0))
    m = {k: float(np.mean([x[k] for x in ms])) for k in ms[0]}
    m["J"] = float(np.mean([score(x) for x in ms]))
    return m


def full(make, params, cfg, seeds):
    ms = []
    for s in seeds:
        p = TunnelPlant(cfg, s)
        ms.append(run(p, make(**params), STEPS, p.reset(s)))
    agg = {k: float(np.mean([x[k] for x in ms])) for k in ms[0]}
    agg["J"] = float(np.mean([score(x) for x in ms]))
    agg["co_std_sd"] = float(np.std([x["co_std"] for x in ms]))
    agg["co_max_worst"] = float(np.max([x["co_max"] for x in ms]))
    return agg


def grids(name: str):
    """Round 1 was a coarse grid; its PI optimum sat on the edges (kp, ki, k_ff, setpoint) and
    its threshold optimum at co_high 25 / dwell_down 3, so round 2 extends those edges."""
    if name == "quick":
        return (dict(setpoint=[24.0], kp=[1.0, 2.0], ki=[0.05, 0.1], k_ff=[0.0, 10.0],
                     q_hyst=[0.3]),
                dict(co_high=[24.0], band=[1.0], step_up=[1, 2], dwell_up=[3], dwell_down=[6]))
    if name == "1":
        return (dict(setpoint=[23.5, 24.0, 24.5, 24.75], kp=[0.5, 1.0, 2.0, 3.0],
                     ki=[0.02, 0.05, 0.1, 0.2], k_ff=[0.0, 5.0, 10.0, 20.0], q_hyst=[0.0, 0.3]),
                dict(co_high=[24.0, 24.5, 25.0], band=[0.5, 1.0, 2.0], step_up=[1, 2],
                     dwell_up=[1, 3, 5], dwell_down=[3, 6, 10]))
    if name == "2":
        return (dict(setpoint=[24.5, 24.75], kp=[3.0, 4.5, 6.0, 8.0], ki=[0.2, 0.35, 0.5],
                     k_ff=[20.0, 30.0, 45.0, 60.0], q_hyst=[0.3]),
                dict(co_high=[24.5, 24.75, 25.0], band=[0.25, 0.5, 1.0], step_up=[1, 2, 3],
                     dwell_up=[1, 2, 3], dwell_down=[1, 2, 3]))
    if name == "realistic":     # for --mode realistic: noisy CO and source, lower gains, filter
        return (dict(setpoint=[24.0, 24.5, 24.75], kp=[1.0, 2.0, 3.0], ki=[0.05, 0.1, 0.2],
                     k_ff=[0.0, 15.0, 30.0], ff_filter_steps=[5.0], q_hyst=[0.3, 0.6]),
                dict(co_high=[24.5, 25.0], band=[0.5, 1.0, 2.0], step_up=[1, 2],
                     dwell_up=[2, 3, 5], dwell_down=[2, 3, 5]))
    raise SystemExit(f"unknown grid {name!r}")


def expand(grid):
    keys = list(grid)
    for vals in itertools.product(*(grid[k] for k in keys)):
        yield dict(zip(keys, vals))


def make_threshold(co_high, band, step_up, dwell_up, dwell_down):
    return ThresholdController(co_high=co_high, co_low=co_high - band, step_up=step_up,
                               step_down=1, dwell_up=dwell_up, dwell_down=dwell_down)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--top", type=int, default=3)
    ap.add_argument("--final-seeds", type=int, default=10)
    ap.add_argument("--mode", default="smooth")
    ap.add_argument("--grid", default="2", choices=["quick", "1", "2", "realistic"])
    ap.add_argument("--out", default="")
    a = ap.parse_args()
    cfg = TunnelConfig(traffic_mode=a.mode)
    t0 = time.time()
    snaps = snapshots(cfg, range(101, 101 + a.seeds))     # tuning seeds != report seeds
    pig, thg = grids(a.grid)
    results = {"pi": [], "threshold": []}
    for fam, make, grid in (("pi", PIController, pig), ("threshold", make_threshold, thg)):
        for params in expand(grid):
            m = evaluate(make, params, snaps)
            results[fam].append((params, m))
        results[fam].sort(key=lambda pm: pm[1]["J"])
        print(f"# stage 1 {fam}: {len(results[fam])} candidates x {a.seeds} seeds "
              f"({time.time() - t0:.0f} s)", flush=True)
        for params, m in results[fam][:8]:
            print(f"  J {m['J']:+.3f} std {m['co_std']:.2f} max {m['co_max']:.2f} "
                  f"E {m['energy_kwh']:.0f} starts {m['starts']:.0f} {params}", flush=True)
    final_seeds = range(1, 1 + a.final_seeds)
    table = []
    m = full(FixedFans, {"n": 15}, cfg, final_seeds)
    table.append(("fixed 15", {"n": 15}, m))
    for fam, make in (("pi", PIController), ("threshold", make_threshold)):
        for params, _ in results[fam][:a.top]:
            table.append((fam, params, full(make, params, cfg, final_seeds)))
    print(f"\n# stage 2: full {STEPS}-step episodes, seeds 1..{a.final_seeds}, last {WINDOW} "
          f"steps, mean over seeds ({time.time() - t0:.0f} s)")
    print("| controller | params | CO mean | CO std | CO max | CO min | energy kWh | fans | "
          "starts | J |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for fam, params, m in table:
        print(f"| {fam} | {json.dumps(params)} | {m['co_mean']:.2f} | {m['co_std']:.2f} | "
              f"{m['co_max']:.2f} | {m['co_min']:.2f} | {m['energy_kwh']:.0f} | "
              f"{m['fans_mean']:.1f} | {m['starts']:.0f} | {m['J']:+.3f} |")
    if a.out:
        Path(a.out).write_text(json.dumps({"stage1": results, "stage2": table}, indent=1))


if __name__ == "__main__":
    main()
