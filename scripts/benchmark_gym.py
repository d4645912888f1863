#!/usr/bin/env python3
"""The kernel actor-critic on standard control benchmarks, beside Stable-Baselines3 and RL Zoo's
published scores (docs/benchmarks.md).

    python scripts/benchmark_gym.py --tune     # choose the kernel AC settings (seeds 101-103)
    python scripts/benchmark_gym.py            # the full protocol: seeds 1-10, 100k steps
    python scripts/benchmark_gym.py --seeds 1-3 --sb3-seeds 1-2 --sb3-budget 50000 \\
        --offpolicy-budget 20000               # the reduced protocol docs/benchmarks.md reports
    python scripts/benchmark_gym.py --smoke    # CI: seed 1, 5,000 steps, a minute or two

Tasks: CartPole-v1, Acrobot-v1, Pendulum-v1, MountainCarContinuous-v0 (``--tasks``). Rows per
task: the kernel actor-critic with the main, alternative and LSTD critics (the settings of
src/kac_controller/config/gym_<env>.yaml, chosen by ``--tune`` on the tuning seeds only);
SB3 PPO and A2C, DQN (discrete actions), SAC and TD3 (continuous), each with RL Zoo's tuned
hyperparameters and with SB3's defaults; the uniformly random policy; RL Zoo's published score
with its training budget (reference, not run here). Protocol (kac_tools.gym.benchmark): online
learning from the first env step, checkpoints at 5k, 20k, 50k and 100k env steps evaluated
with the deterministic policy on 10 fresh episodes (env seeds 1,000,000 + k), mean return.

Trials run on Ray through kac_tools.runs.sweep (``--jobs``, ``--ray-address``); each is cached as
JSON under OUT/trials/ and a rerun only runs what is missing. Outputs in OUT (default
results/benchmarks, results/benchmarks_tune, results/benchmarks_smoke): tables.md,
summary.json, learning_curves.png, eval_checkpoints.png.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("kac_controller", "kac_tools", "gym_sim", "kac_ros_common"):
    if str(ROOT / "src" / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / "src" / sub))

from kac_tools.gym import benchmark as bm  # noqa: E402
from kac_tools.runs import sweep  # noqa: E402

KERNEL_ROWS = {"kernel AC main": "kernel_ac_main", "kernel AC alternative":
               "kernel_ac_alternative", "kernel AC LSTD": "kernel_ac_lstd"}
OFF_POLICY = ("dqn", "sac", "td3")
# --tune: a handful of settings per task, kernel AC main, TUNE_BUDGET env steps, tuning seeds.
# Each candidate is TUNE_BASE (the starting point, written before any run) plus its overrides;
# the chosen one went into src/kac_controller/config/gym_<env>.yaml. Round 2 (Pendulum's last
# four) was added after round 1 had failed there.
TUNE_BUDGET = 20_000
_RBF = {"critic.window": 60, "critic.gamma": 0.99, "critic.sigma": 0.3}
TUNE_BASE = {
    "CartPole-v1": {"profile.env_id": "CartPole-v1",
                    "profile.obs_low": [-2.4, -2.0, -0.2095, -3.0],
                    "profile.obs_high": [2.4, 2.0, 0.2095, 3.0], **_RBF, "actor.alpha": 0.01,
                    "actor.temperature": 1.0, "features.per_dim": 5, "features.width": 0.25},
    "Acrobot-v1": {"profile.env_id": "Acrobot-v1",
                   "profile.obs_low": [-1.0, -1.0, -1.0, -1.0, -6.0, -12.0],
                   "profile.obs_high": [1.0, 1.0, 1.0, 1.0, 6.0, 12.0], **_RBF,
                   "actor.alpha": 0.01, "actor.temperature": 1.0, "features.per_dim": 3,
                   "features.width": 0.35},
    "Pendulum-v1": {"profile.env_id": "Pendulum-v1", **_RBF, "actor.alpha": 0.002,
                    "actor.sigma_a": 0.3, "actor.bound": "clip", "features.per_dim": 7,
                    "features.width": 0.17},
    "MountainCarContinuous-v0": {"profile.env_id": "MountainCarContinuous-v0", **_RBF,
                                 "actor.alpha": 0.002, "actor.sigma_a": 0.5,
                                 "actor.bound": "clip", "features.per_dim": 9,
                                 "features.width": 0.125},
}
TUNE_CANDIDATES = {
    "CartPole-v1": [{}, {"actor.alpha": 0.03}, {"critic.window": 200},
                    {"actor.alpha": 0.003}],
    "Acrobot-v1": [{}, {"actor.alpha": 0.03}, {"critic.window": 200},
                   {"features.per_dim": 4, "features.width": 0.25}],
    "Pendulum-v1": [{}, {"actor.alpha": 0.01}, {"critic.window": 200},
                    {"actor.sigma_a": 0.6}, {"critic.gamma": 0.95},
                    {"critic.gamma": 0.95, "actor.bound": "tanh"},
                    {"critic.gamma": 0.95, "profile.reward_scale": 0.1},
                    {"critic.gamma": 0.9}, {"critic.gamma": 0.95, "critic.window": 200}],
    "MountainCarContinuous-v0": [{}, {"actor.sigma_a": 1.0}, {"critic.window": 200},
                                 {"actor.sigma_a": 1.0, "actor.alpha": 0.01}],
}

# 1. The plan: which trials -------------------------------------------------------------------

def plan(args) -> list[bm.Trial]:
    trials = []
    for env_id in args.tasks:
        task = bm.TASKS[env_id]
        if args.tune:
            for i, extra in enumerate(TUNE_CANDIDATES[env_id]):
                for seed in args.seeds:
                    trials.append(bm.Trial(f"candidate {i}", env_id, seed, "kernel",
                                           ("kernel_ac_main", {**TUNE_BASE[env_id], **extra}),
                                           args.budget, args.checkpoints))
            continue
        base = bm.params_values(task.params_file)
        for row, kind in KERNEL_ROWS.items():
            seeds = args.seeds if kind == "kernel_ac_main" else args.critic_seeds
            if row in args.rows:
                trials += [bm.Trial(row, env_id, s, "kernel", (kind, base), args.budget,
                                    args.checkpoints) for s in seeds]
        for algo in task.sb3_algos:
            budget = args.offpolicy_budget if algo in ("sac", "td3") else args.sb3_budget
            for setting in ("zoo", "defaults"):
                row = f"SB3 {algo.upper()} ({setting})"
                if row in args.rows or f"SB3 {algo.upper()}" in args.rows:
                    trials += [bm.Trial(row, env_id, s, "sb3", (algo, setting), budget,
                                        args.checkpoints) for s in args.sb3_seeds]
        if "random" in args.rows:
            trials += [bm.Trial("random", env_id, s, "random", (), 0, ())
                       for s in args.seeds]
    return trials

# 2. Main -------------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tune", action="store_true", help="kernel AC main candidates on the "
                    f"tuning seeds {bm.TUNE_SEEDS}, {TUNE_BUDGET:,} steps")
    ap.add_argument("--smoke", action="store_true", help="seed 1, 5,000 steps, a few rows")
    ap.add_argument("--tasks", nargs="+", default=list(bm.TASKS), choices=list(bm.TASKS))
    ap.add_argument("--rows", nargs="+", default=None, help="rows to run (default: all); "
                    "e.g. 'kernel AC main' 'SB3 PPO' 'SB3 DQN (zoo)' random")
    ap.add_argument("--seeds", type=sweep.seeds_arg, default=None, help="e.g. 1-10")
    ap.add_argument("--critic-seeds", type=sweep.seeds_arg, default=None, help="seeds of the "
                    "alternative and LSTD rows; default --seeds")
    ap.add_argument("--sb3-seeds", type=sweep.seeds_arg, default=None, help="default --seeds")
    ap.add_argument("--budget", type=int, default=None, help="env steps per kernel AC run")
    ap.add_argument("--sb3-budget", type=int, default=None, help="default --budget")
    ap.add_argument("--offpolicy-budget", type=int, default=None, help="SAC and TD3; "
                    "default --sb3-budget")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--cached-only", action="store_true", help="run nothing: tables and "
                    "figures from the trials already in OUT/trials (the others listed as not run)")
    ap.add_argument("--through-ros", type=int, nargs="?", const=5000, default=0,
                    metavar="STEPS", help="each task's kernel AC main (first seed) through ROS "
                    "and in process for STEPS env steps (5,000), compared step by step")
    ap.add_argument("--cost", type=int, nargs="?", const=2000, default=0, metavar="STEPS",
                    help="the full protocol's CPU-hours per row, from the stored trials (none "
                    "is run) and a STEPS-step (2,000) measurement of each row that has none")
    sweep.add_arguments(ap)
    args = ap.parse_args(argv)
    mode = "tune" if args.tune else "smoke" if args.smoke else "eval"
    args.seeds = args.seeds or ([1] if args.smoke else list(bm.TUNE_SEEDS) if args.tune
                                else list(bm.EVAL_SEEDS))
    args.critic_seeds = args.critic_seeds or args.seeds
    if not args.tune and set(args.seeds + args.critic_seeds) & set(bm.TUNE_SEEDS):
        ap.error(f"seeds {bm.TUNE_SEEDS} are the tuning seeds: report on others")
    args.sb3_seeds = args.sb3_seeds or ([1] if args.smoke else args.seeds)
    args.budget = args.budget or (5000 if args.smoke else TUNE_BUDGET if args.tune
                                  else bm.CHECKPOINTS[-1])
    args.sb3_budget = args.sb3_budget or args.budget
    args.offpolicy_budget = args.offpolicy_budget or args.sb3_budget
    args.checkpoints = tuple(c for c in bm.CHECKPOINTS if c <= max(
        args.budget, args.sb3_budget, args.offpolicy_budget))
    all_rows = list(KERNEL_ROWS) + [f"SB3 {a.upper()} ({s})" for a in
                                    ("ppo", "a2c", "dqn", "sac", "td3")
                                    for s in ("zoo", "defaults")] + ["random"]
    args.rows = args.rows or (["kernel AC main", "SB3 PPO (defaults)", "random"]
                              if args.smoke else all_rows)
    if any(r.startswith("SB3") for r in args.rows) and not args.tune:
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            print("benchmark_gym: Stable-Baselines3 is not installed (KAC_EXTRAS=sb3 bash "
                  "scripts/bootstrap.sh); running without the SB3 rows", file=sys.stderr)
            args.rows = [r for r in args.rows if not r.startswith("SB3")]
    out = args.out or ROOT / "results" / ("benchmarks" if mode == "eval" else
                                          f"benchmarks_{mode}")
    out.mkdir(parents=True, exist_ok=True)

    if args.through_ros:
        from kac_tools.gym import benchmark_ros
        return benchmark_ros.main(args.tasks, args.seeds[0], args.through_ros, out,
                                  not args.cached_only)
    trials = plan(args)
    if args.cached_only or args.cost:       # --cost runs its probes only
        results_list = [bm.load_cached(t, out) for t in trials]
    else:
        results_list = bm.run_trials(trials, out, args.jobs, args.ray_address)
    results: dict = {}
    not_run = sorted({f"{t.env_id} {t.row}" for t, r in zip(trials, results_list) if r is None})
    for t, r in zip(trials, results_list):
        if r is not None:
            results.setdefault(t.env_id, {}).setdefault(t.row, []).append(r)
    summary = {env_id: {name: bm.summarize(rs, bm.TASKS[env_id].threshold)
                        for name, rs in rows.items()} for env_id, rows in results.items()}
    for env_id, rows in summary.items():
        for s in rows.values():
            s["mean_first"] = bm.seed_mean_first(s, bm.TASKS[env_id].threshold)
    runs = (f"kernel AC main, candidates on top of TUNE_BASE, seeds {args.seeds}, "
            f"{args.budget:,} steps" if args.tune else
            f"kernel AC seeds {args.seeds} (alternative, LSTD {args.critic_seeds}), "
            f"{args.budget:,} steps; SB3 seeds {args.sb3_seeds}, {args.sb3_budget:,} steps "
            f"(SAC/TD3 {args.offpolicy_budget:,})")
    text = [f"# Benchmarks ({mode}): {runs}; {bm.EVAL_EPISODES} deterministic evaluation "
            "episodes per checkpoint; cells: mean ± sd over seeds of the evaluation mean", ""]
    for env_id, rows in summary.items():
        text += [f"## {env_id} (threshold {bm.TASKS[env_id].threshold:g})", "",
                 bm.task_table(env_id, rows, args.checkpoints), ""]
    if not_run:
        text += ["Not run (no cached trial for at least one seed; rows above use the seeds "
                 "that ran): " + "; ".join(not_run), ""]
    if args.tune:
        for env_id, rows in summary.items():
            best = max(rows, key=lambda n: (rows[n]["eval"][args.budget]["mean"]
                                            if args.budget in rows[n]["eval"] else -np.inf))
            text.append(f"- {env_id}: best {best}: {TUNE_CANDIDATES[env_id][int(best.split()[1])]}")
        text.append("")
    else:
        text += ["## Targets", "", bm.targets(summary, KERNEL_ROWS), ""]
    cost = []
    if args.cost:
        probes = bm.cost_probes(trials, results_list, args.cost)
        got = ([bm.load_cached(t, out) for t in probes] if args.cached_only else
               bm.run_trials(probes, out, args.jobs, args.ray_address))
        measured = {e: {n: list(rs) for n, rs in rows.items()} for e, rows in results.items()}
        for t, r in zip(probes, got):
            if r is not None:
                measured.setdefault(t.env_id, {}).setdefault(t.row, []).append(r)
        cost = bm.protocol_cost(measured)
        text += ["## Compute of the full protocol", "", bm.cost_table(cost), ""]
    (out / "tables.md").write_text("\n".join(text))
    diag = {env_id: {name: [{"last_1k": r.get("diagnostics", [])[-1:], "theta_abs_max":
                             r.get("theta_abs_max"), "value_check": [
                                 e.get("value_check") for e in r["evals"][-1:]]}
                            for r in rs] for name, rs in rows.items()
                     if name.startswith("kernel") or name.startswith("candidate")}
            for env_id, rows in results.items()}
    (out / "summary.json").write_text(json.dumps(
        {"mode": mode, "argv": sys.argv[1:], "seeds": args.seeds, "sb3_seeds": args.sb3_seeds,
         "critic_seeds": args.critic_seeds, "not_run": not_run,
         "budgets": [args.budget, args.sb3_budget, args.offpolicy_budget],
         "eval_episodes": bm.EVAL_EPISODES, "eval_env_seed": bm.EVAL_ENV_SEED,
         "rows": summary, "kernel_diagnostics": diag, "cost": cost}, indent=1, default=str))
    if not args.tune:
        bm.figures(results, summary, out, max(args.budget, args.sb3_budget))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
