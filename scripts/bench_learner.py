#!/usr/bin/env python3
"""Benchmark one full agent step of the kernel actor-critic (act + critic update + actor
update) for several window sizes and critic methods; prints a Markdown table of the median
time per step [us].

    python scripts/bench_learner.py [--steps 2000] [--sizes 15 25 60 120 250 500]
                                    [--methods main alternative lstd] [--state-dim 3]

Each configuration first fills the window (N + 50 steps), then times ``--steps`` steps one by
one (perf_counter) and reports the median and the 90th percentile, best of ``--repeats`` runs. The state is a random
point in [0, 1]^d (tunnel-like: d = 3, Gaussian actor, 5 RBF centres per dimension + bias).
Runs on whatever BLAS threading/OPENBLAS_CORETYPE the environment sets; the header says which.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "kac_controller"))

from kac_controller.config import CriticConfig, KernelACConfig, RBFConfig  # noqa: E402
from kac_controller.interface import Observation  # noqa: E402
from kac_controller.kernel_ac import KernelActorCritic  # noqa: E402
from kac_controller.nac import RLSNaturalActorCritic  # noqa: E402
from kac_controller.config import NACConfig  # noqa: E402


def bench_one(ctl, n_warm: int, n_steps: int, state_dim: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    obs = [Observation(state=rng.random(state_dim)) for _ in range(n_warm + n_steps + 1)]
    rewards = -rng.random(n_warm + n_steps)
    for i in range(n_warm):
        ctl.act(obs[i])
        ctl.observe(rewards[i], obs[i + 1])
    times = np.empty(n_steps)
    cpu = np.empty(n_steps)
    pc = time.perf_counter
    tt = time.thread_time
    for k in range(n_steps):
        i = n_warm + k
        c0 = tt()
        t0 = pc()
        ctl.act(obs[i])
        ctl.observe(rewards[i], obs[i + 1])
        times[k] = pc() - t0
        cpu[k] = tt() - c0
    return (float(np.median(times)) * 1e6, float(np.percentile(times, 90)) * 1e6,
            float(np.median(cpu)) * 1e6)


def bench_dense_main(n: int, state_dim: int, reps: int = 300) -> float:
    """Median time [us] of a plain dense numpy Eq. 27 (K rebuilt, np.linalg.solve) at size n:
    the reference the structured implementation is compared with."""
    from kac_controller.critic import bellman_matrix, discount_weights
    from kac_controller.kernels import gaussian_kernel_matrix
    rng = np.random.default_rng(0)
    H = bellman_matrix(n, 0.5)
    d2 = discount_weights(n, 0.999) ** 2
    times = np.empty(reps)
    for k in range(reps):
        X = rng.random((n + 1, state_dim))
        R = rng.random(n)
        t0 = time.perf_counter()
        K = gaussian_kernel_matrix(X, sigma=0.3)
        HK = H @ K
        M = 1e-3 * np.eye(n + 1) + HK.T @ (d2[:, None] * HK)
        np.linalg.solve(M, HK.T @ (d2 * R))
        times[k] = time.perf_counter() - t0
    return float(np.median(times)) * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[15, 25, 60, 120, 250, 500])
    ap.add_argument("--methods", nargs="+", default=["main", "alternative", "lstd"])
    ap.add_argument("--state-dim", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3,
                    help="independent runs per cell; the run with the lowest median is "
                         "reported (the usual 'best of' on a shared machine)")
    ap.add_argument("--max-steps-large", type=int, default=300,
                    help="cap on timed steps when N >= 250 (O(N^3) methods are slow)")
    args = ap.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}, "
          f"state_dim={args.state_dim}")
    print()
    print("Cells: wall-clock median [us] (p90) / median CPU time of this thread [us]. The CPU"
          " time excludes waiting for a core on a shared machine (multi-threaded BLAS work in"
          " other threads is not counted).")
    print()
    print("| N | " + " | ".join(f"{m}" for m in args.methods) + " |")
    print("|---|" + "---|" * len(args.methods))
    for n in args.sizes:
        cells = []
        for m in args.methods:
            steps = args.steps if n < 250 else min(args.steps, args.max_steps_large)
            cfg = KernelACConfig(critic=CriticConfig(method=m, window=n),
                                 features=RBFConfig(state_dim=args.state_dim), seed=1)
            med, p90, cpu = min(bench_one(KernelActorCritic(cfg), n + 50, steps,
                                          args.state_dim, seed=k)
                                for k in range(args.repeats))
            cells.append(f"{med:.1f} ({p90:.1f}) / {cpu:.1f}")
        print(f"| {n} | " + " | ".join(cells) + " |", flush=True)
    cfg = NACConfig(features=RBFConfig(state_dim=args.state_dim),
                    critic_features=RBFConfig(state_dim=args.state_dim), seed=1)
    med, p90, cpu = min(bench_one(RLSNaturalActorCritic(cfg), 50, args.steps, args.state_dim,
                                  seed=k) for k in range(args.repeats))
    print()
    print(f"controller 1 (nac_rls, {5 ** args.state_dim + 1} + {5 ** args.state_dim + 1} "
          f"features): median {med:.1f} us (p90 {p90:.1f}) / CPU {cpu:.1f} us")
    print()
    print("plain dense numpy Eq. 27 critic solve alone (K rebuilt + np.linalg.solve), median: "
          + ", ".join(f"N={n}: {bench_dense_main(n, args.state_dim):.1f} us"
                      for n in args.sizes if n <= 120))
    print()
    print(f"load average at the end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
