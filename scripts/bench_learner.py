#!/usr/bin/env python3
"""Benchmark one full agent step of the kernel actor-critic (act + critic update + actor
update) for several window sizes and critic methods; prints a Markdown table of the median
time per step [us].

    python scripts/bench_learner.py [--steps 2000] [--sizes 15 25 60 120 250 500]
                                    [--methods main alternative lstd] [--state-dim 3]
    python scripts/bench_learner.py --ratios [--sizes 60 250 500] [--rounds 5]
    python scripts/bench_learner.py --accuracy 1000000 [--window 60]

Each configuration first fills the window (N + 50 steps), then times ``--steps`` steps one by
one (perf_counter) and reports the median and the 90th percentile, best of ``--repeats`` runs. The state is a random
point in [0, 1]^d (tunnel-like: d = 3, Gaussian actor, 5 RBF centres per dimension + bias).
Runs on whatever BLAS threading/OPENBLAS_CORETYPE the environment sets; the header says which.

``--ratios``: the machine's speed varies 3x, so this mode gives same-run ratios. For each N it
times, interleaved in rounds (every round runs each case once, in turn, so drift hits all of them
alike): the naive dense numpy Eq. 27 solve of the same problem (K rebuilt, H K, the normal
matrix, np.linalg.solve), and full agent steps with the main critic (solver 'direct' and
'incremental') and the alternative critic; it prints each case's median time per step and its
ratio to the naive solve's, and the load average.

``--accuracy STEPS``: the incremental Eq. 27 solver against a dense numpy solve of the window at
every step (a tunnel-like random walk, the paper's beta = 0.999, i.e. with forgetting); prints
the largest relative error of A and of the window's values K A, the solver's bound, CG
iterations and refactorisations.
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


def _dense_problem(n: int, state_dim: int, seed: int):
    """A window of the naive solve: n + 1 states of a random walk and n rewards."""
    rng = np.random.default_rng(seed)
    X = np.clip(0.5 + np.cumsum(0.05 * rng.standard_normal((n + 1, state_dim)), axis=0), 0, 1)
    return X, -rng.random(n)


def naive_dense_solve(X: np.ndarray, R: np.ndarray, H: np.ndarray, d2: np.ndarray,
                      eps: float = 1e-3, sigma: float = 0.3) -> np.ndarray:
    """Eq. 27 the naive way: K rebuilt (Eq. 23), H K, the normal matrix, np.linalg.solve."""
    from kac_controller.kernels import gaussian_kernel_matrix
    K = gaussian_kernel_matrix(X, sigma=sigma)
    HK = H @ K
    M = eps * np.eye(len(X)) + HK.T @ (d2[:, None] * HK)
    return np.linalg.solve(M, HK.T @ (d2 * R))


class _StepCase:
    """One full agent step (act + observe) of a controller whose window is already full."""

    def __init__(self, cfg, n: int, state_dim: int, n_obs: int, seed: int):
        rng = np.random.default_rng(seed)
        walk = np.clip(0.5 + np.cumsum(0.05 * rng.standard_normal((n_obs, state_dim)), axis=0),
                       0, 1)
        self.obs = [Observation(state=x) for x in walk]
        self.rewards = -rng.random(n_obs)
        self.ctl = KernelActorCritic(cfg)
        self.i = 0
        for _ in range(n + 50):
            self.step()

    def step(self) -> None:
        i = self.i % (len(self.obs) - 1)
        self.ctl.act(self.obs[i])
        self.ctl.observe(self.rewards[i], self.obs[i + 1])
        self.i += 1


def ratios(sizes, rounds: int, per_round: int, state_dim: int) -> None:
    """Interleaved medians and ratios to the naive dense solve (see the module docstring)."""
    from kac_controller.critic import bellman_matrix, discount_weights
    pc = time.perf_counter
    print(f"load average before: {os.getloadavg()}")
    print()
    print("| N | naive dense solve [us] | main, direct [us] (ratio) | main, incremental [us] "
          "(ratio) | alternative [us] (ratio) |")
    print("|---|---|---|---|---|")
    for n in sizes:
        H = bellman_matrix(n, 0.5)
        d2 = discount_weights(n, 0.999) ** 2
        problems = [_dense_problem(n, state_dim, k) for k in range(8)]
        cases = {}
        for label, kw in (("direct", dict(method="main")),
                          ("incremental", dict(method="main", solver="incremental")),
                          ("alternative", dict(method="alternative"))):
            cfg = KernelACConfig(critic=CriticConfig(window=n, **kw),
                                 features=RBFConfig(state_dim=state_dim), seed=1)
            cases[label] = _StepCase(cfg, n, state_dim, 4 * n + 2000, seed=2)
        times = {k: [] for k in ("naive", *cases)}
        reps = max(1, per_round if n < 250 else per_round // 10)
        for _ in range(rounds):
            for k in range(reps):
                X, R = problems[k % len(problems)]
                t0 = pc()
                naive_dense_solve(X, R, H, d2)
                times["naive"].append(pc() - t0)
            for label, case in cases.items():
                for _ in range(reps):
                    t0 = pc()
                    case.step()
                    times[label].append(pc() - t0)
        med = {k: float(np.median(v)) * 1e6 for k, v in times.items()}
        mean = {k: float(np.mean(v)) * 1e6 for k, v in times.items()}
        cells = [f"{med[k]:.0f} ({med[k] / med['naive']:.3f}; mean {mean[k] / mean['naive']:.3f})"
                 for k in cases]
        print(f"| {n} | {med['naive']:.0f} (mean {mean['naive']:.0f}) | " + " | ".join(cells)
              + " |", flush=True)
    print()
    print("Cells: median us per step (median ratio to the naive solve; ratio of the means). "
          f"{rounds} interleaved rounds.")
    print(f"load average after: {os.getloadavg()}")


def accuracy(steps: int, n: int, state_dim: int, beta: float, seed: int = 0) -> None:
    """The incremental solver against the dense Eq. 27 solve at every step."""
    from collections import deque

    from kac_controller.critic import SlidingWindowCritic, bellman_matrix, discount_weights
    from kac_controller.kernels import gaussian_kernel_matrix
    cfg = CriticConfig(method="main", window=n, beta=beta, solver="incremental")
    c = SlidingWindowCritic(cfg, state_dim)
    H = bellman_matrix(n, cfg.gamma)
    d2 = discount_weights(n, beta) ** 2
    rng = np.random.default_rng(seed)
    s = rng.random(state_dim)
    c.start(s)
    X, R = deque([s], maxlen=n + 1), deque(maxlen=n)
    worst_A = worst_V = worst_bound = 0.0
    its = np.zeros(cfg.solver_max_iter + 2, dtype=np.int64)
    t0 = time.perf_counter()
    for t in range(steps):
        s_next = np.clip(s + 0.05 * rng.standard_normal(state_dim), 0.0, 1.0)
        r = -float(rng.random())
        c.push(s, r, s_next)
        X.append(s_next)
        R.append(r)
        s = s_next
        if len(R) < n:
            continue
        K = gaussian_kernel_matrix(np.asarray(X), sigma=cfg.sigma)
        HK = H @ K
        A_ref = np.linalg.solve(cfg.epsilon * np.eye(n + 1) + HK.T @ (d2[:, None] * HK),
                                HK.T @ (d2 * np.asarray(R)))
        err = c.alpha_ - A_ref
        worst_A = max(worst_A, float(np.linalg.norm(err) / np.linalg.norm(A_ref)))
        worst_V = max(worst_V, float(np.linalg.norm(K @ err) / np.linalg.norm(K @ A_ref)))
        worst_bound = max(worst_bound, c.solver_bound_)
        its[min(c.solver_iterations_, len(its) - 1)] += 1
        if (t + 1) % 100000 == 0:
            print(f"  {t + 1} steps: max rel. error A {worst_A:.2e}, values {worst_V:.2e} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    print(f"incremental Eq. 27 solver vs dense np.linalg.solve, N = {n}, beta = {beta}, "
          f"{steps} steps (rebuild_every {cfg.rebuild_every}, refactor_every "
          f"{cfg.refactor_every}, solver_tol {cfg.solver_tol}):")
    print(f"  max relative error of A: {worst_A:.3e}; of the window's values K A: {worst_V:.3e}")
    print(f"  max bound reported: {worst_bound:.3e}; refactorisations: {c.refactorizations_}; "
          f"CG iterations per step (count): "
          + ", ".join(f"{k}: {v}" for k, v in enumerate(its) if v))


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
    ap.add_argument("--ratios", action="store_true",
                    help="interleaved same-run ratios to the naive dense solve (docstring)")
    ap.add_argument("--rounds", type=int, default=5, help="--ratios: interleaved rounds")
    ap.add_argument("--per-round", type=int, default=200,
                    help="--ratios: steps per case and round (a tenth for N >= 250)")
    ap.add_argument("--accuracy", type=int, metavar="STEPS",
                    help="check the incremental solver against the dense solve for STEPS steps")
    ap.add_argument("--window", type=int, default=60, help="--accuracy: window N")
    ap.add_argument("--beta", type=float, default=0.999, help="--accuracy: forgetting factor")
    args = ap.parse_args(argv)
    if args.accuracy:
        accuracy(args.accuracy, args.window, args.state_dim, args.beta)
        return 0
    if args.ratios:
        print(f"python {platform.python_version()}, numpy {np.__version__}, "
              f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}, "
              f"state_dim={args.state_dim}")
        sizes = args.sizes if "--sizes" in (argv or sys.argv) else [60, 250, 500]
        ratios(sizes, args.rounds, args.per_round, args.state_dim)
        return 0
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
