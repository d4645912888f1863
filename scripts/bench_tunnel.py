#!/usr/bin/env python3
"""Benchmark the tunnel plant step (pure numpy core, no ROS).

Usage: python scripts/bench_tunnel.py [--steps 5000] [--repeats 5] [--mode smooth]
Prints the time per plant step (best and median of the repeats) and per 5000-step episode.
"""
import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "tunnel_sim"))

from tunnel_sim import TunnelConfig, TunnelPlant  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mode", default="smooth", choices=["smooth", "realistic"])
    ap.add_argument("--fans", type=int, default=15)
    a = ap.parse_args()
    plant = TunnelPlant(TunnelConfig(traffic_mode=a.mode), seed=1)
    per_step = []
    subs = 0
    for rep in range(a.repeats):
        plant.reset(rep + 1)
        step = plant.step
        t0 = time.perf_counter()
        for k in range(a.steps):
            step(a.fans)
        dt = time.perf_counter() - t0
        per_step.append(dt / a.steps)
        subs += plant.last_substeps
    best, med = min(per_step) * 1e6, statistics.median(per_step) * 1e6
    print(f"tunnel plant, {a.mode} mode, {plant.n} cells, {a.fans} fans, "
          f"~{subs / a.repeats:.0f} sub-steps/step: "
          f"best {best:.1f} us/step, median {med:.1f} us/step; "
          f"{a.steps}-step episode {min(per_step) * a.steps:.3f} s (best) "
          f"[target <= 100 us/step, < 0.5 s/episode]")


if __name__ == "__main__":
    main()
