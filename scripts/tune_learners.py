#!/usr/bin/env python3
"""Measure and tune the learning controllers on the tunnel (docs/tuning.md).

Every run is one 5000-step episode of the in-process loop (kac_tools.runs.inprocess.run_episode,
the exact control loop of the ROS system), scored over the last 500 steps
(analysis.tunnel_metrics). A *case* is a controller kind, flat parameter overrides on top of a
parameter file, and optionally the decision-period / exploration-schedule wrapper of
kac_controller.decision_period.

Stages (run in this order; results are cached per (case, seed) in --cache, so a rerun only
computes what is missing):

    baseline  every controller with config/tunnel.yaml (paper settings), seeds 1-10
    ejf       kernel_ac_main, E_JF unit 16 vs 1 kWh, paper settings and tuned, seeds 1-10
    sweep     one-factor-at-a-time screens, then combinations, on the tuning seeds (never
              1-10); docs/tuning.md used --seeds 5 (101-105)
    final     config/tunnel_tuned.yaml for every learner (+ the wrapper), seeds 1-10
    table     print the Markdown tables from the cache

Usage:
    nice -n 10 python scripts/tune_learners.py --stage baseline [--jobs 2]
    python scripts/tune_learners.py --stage sweep --only kac     # a subset of the sweep
    python scripts/tune_learners.py --stage table

Episodes run as Ray tasks (kac_tools.runs.sweep): on a local Ray with --jobs CPUs, at most 2 (the
machine is shared), or on a cluster with --ray-address; --jobs 1 runs them in this process.
Every trial runs at nice 10 at least, with OPENBLAS threads 1.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT / "src" / "kac_controller", ROOT / "src" / "tunnel_sim", ROOT / "src" / "kac_tools"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from kac_tools.experiments import tuning  # noqa: E402
from kac_tools.runs.trials import TrialLog  # noqa: E402
from kac_tools.experiments.tuning import (ALL, EVAL_SEEDS, LEARNERS, TUNE_SEEDS, TUNED_YAML,  # noqa: E402
                              case, run_cases, table)


# ----------------------------------------------------------------------------- stages
def baseline_cases() -> list[dict]:
    return [case(f"{k} (paper)", k, "paper") for k in ALL]


def ejf_cases() -> list[dict]:
    out = []
    for unit in (16.0, 1.0):
        out.append(case(f"kernel_ac_main paper E_JF/{unit:g}kWh", "kernel_ac_main", "paper",
                        {"profile.energy_unit_kwh": unit}))
        if TUNED_YAML.exists():
            out.append(case(f"kernel_ac_main tuned E_JF/{unit:g}kWh", "kernel_ac_main", "tuned",
                            {"profile.energy_unit_kwh": unit}))
    return out


def final_cases() -> list[dict]:
    out = [case(f"{k} (paper)", k, "paper") for k in ALL]
    out += [case(f"{k} (tuned)", k, "tuned") for k in LEARNERS]
    # protocol variant (not the paper's): the last 500 steps without exploration, learning on
    out += [case(f"{k} (tuned, greedy last 500)", k, "tuned", wrap={"explore_off_after": 4500})
            for k in ("kernel_ac_main", "dqn")]
    return out


def sweep_cases(only: str | None = None) -> dict[str, list[dict]]:
    """The screens that were run (docs/tuning.md), on the tuning seeds. Groups by name."""
    K = "kernel_ac_main"
    g: dict[str, list[dict]] = {}
    # --- round 1: one factor at a time around the paper settings (kernel_ac_main)
    g["kac_r1"] = [case("main paper", K)]
    for k in (2, 3, 5, 10):
        g["kac_r1"].append(case(f"main period {k}", K, wrap={"period": k}))
    for pd, w in ((7, 0.25), (7, 1 / 6), (9, 0.125), (3, 0.5)):
        g["kac_r1"].append(case(f"main per_dim {pd} width {w:.3g}", K,
                                over={"features.per_dim": pd, "features.width": w}))
    for sa in (1.0, 1.5):
        g["kac_r1"].append(case(f"main sigma_a {sa}", K, over={"actor.sigma_a": sa}))
    for al in (0.1, 1.0):
        g["kac_r1"].append(case(f"main alpha {al}", K, over={"actor.alpha": al}))
    g["kac_r1"].append(case("main sigma_a 2.5->0.5 decay", K,
                            wrap={"sigma_schedule": [2.5, 0.5, 4000]}))
    g["kac_r1"].append(case("main greedy last 500", K, wrap={"explore_off_after": 4500}))
    g["kac_r1"].append(case("main td pre_update", K, over={"critic.td_error": "pre_update"}))
    for gm in (0.8, 0.9):
        g["kac_r1"].append(case(f"main gamma {gm}", K, over={"critic.gamma": gm}))
    g["kac_r1"].append(case("main no source", K, over={"profile.use_source": False}))
    g["kac_r1"].append(case("main co 20-30", K, over={"profile.co_low": 20.0,
                                                      "profile.co_high": 30.0}))
    g["kac_r1"].append(case("main window 120", K, over={"critic.window": 120}))
    g["kac_r1"].append(case("main sigma 0.15", K, over={"critic.sigma": 0.15}))
    # --- round 2: combinations of what helped in round 1 (alpha, per_dim 7, period 2-3)
    P7 = {"features.per_dim": 7, "features.width": 0.25}
    g["kac_r2"] = []
    g["kac_r2"].append(case("main alpha 2.0", K, over={"actor.alpha": 2.0}))
    g["kac_r2"].append(case("main p7 a1", K, over=P7 | {"actor.alpha": 1.0}))
    for k in (2, 3):
        g["kac_r2"].append(case(f"main p7 a1 period {k}", K, over=P7 | {"actor.alpha": 1.0},
                                wrap={"period": k}))
    g["kac_r2"].append(case("main p7 a1 period 2 sigma 2.5->1 p2", K, over=P7 | {"actor.alpha": 1.0},
                            wrap={"period": 2, "sigma_schedule": [2.5, 1.0, 4000],
                                  "alpha_power": 2.0}))
    g["kac_r2"].append(case("main p7 a2 period 2", K, over=P7 | {"actor.alpha": 2.0},
                            wrap={"period": 2}))
    # --- round 3: the period with a per-minute-equivalent step size, hysteresis, annealing
    P7A1 = P7 | {"actor.alpha": 1.0}
    g["kac_r3"] = [case("pi (reference)", "pi"),
                   case("main p7 a1 hysteresis 0.5", K, over=P7A1, wrap={"hysteresis": 0.5}),
                   case("main p7 a1 hysteresis 1.0", K, over=P7A1, wrap={"hysteresis": 1.0}),
                   case("main p7 a0.5 period 2", K, over=P7 | {"actor.alpha": 0.5},
                        wrap={"period": 2}),
                   case("main p7 a1 period 2 mean", K, over=P7A1,
                        wrap={"period": 2, "aggregate": "mean"}),
                   case("main p7 a1 sigma 2.5->1 p2", K, over=P7A1,
                        wrap={"sigma_schedule": [2.5, 1.0, 4000], "alpha_power": 2.0}),
                   case("main p7 a1.5", K, over=P7 | {"actor.alpha": 1.5}),
                   case("main p7 a1 greedy last 500", K, over=P7A1,
                        wrap={"explore_off_after": 4500})]
    # --- round 4: the chosen annealing with a 2-minute period at the per-minute step
    SCH = {"sigma_schedule": [2.5, 1.0, 4000], "alpha_power": 2.0}
    g["kac_r4"] = [case("main p7 a1 sigma 2.5->1 p2 period 2 mean", K, over=P7A1,
                        wrap=SCH | {"period": 2, "aggregate": "mean"}),
                   case("main p7 a1 sigma 2.5->1 p2 period 3 mean", K, over=P7A1,
                        wrap=SCH | {"period": 3, "aggregate": "mean"})]
    # --- controller 1 (RLS NAC): its paper-settings run is unstable (std 2.5)
    N = "nac_rls"
    g["nac_r1"] = [case("nac paper", N)]
    g["nac_r1"].append(case("nac alpha 0.02", N, over={"nac.alpha": 0.02}))
    g["nac_r1"].append(case("nac alpha 0.02 period 2", N, over={"nac.alpha": 0.02},
                            wrap={"period": 2}))
    # --- DQN round 1
    D = "dqn"
    g["dqn_r1"] = [case("dqn paper", D)]
    g["dqn_r1"].append(case("dqn eps_end 0.01", D, over={"dqn.eps_end": 0.01}))
    g["dqn_r1"].append(case("dqn action_step 2", D, over={"dqn.action_step": 2}))
    g["dqn_r1"].append(case("dqn n_step 3", D, over={"dqn.n_step": 3}))
    g["dqn_r1"].append(case("dqn gamma 0.5", D, over={"dqn.gamma": 0.5}))
    g["dqn_r1"].append(case("dqn reward_scale 3", D, over={"dqn.reward_scale": 3.0}))
    g["dqn_r1"].append(case("dqn lr 3e-4", D, over={"dqn.lr": 3e-4}))
    g["dqn_r1"].append(case("dqn period 3", D, wrap={"period": 3}))
    g["dqn_r1"].append(case("dqn greedy last 500", D, wrap={"explore_off_after": 4500}))
    # --- DQN round 2: combinations of what helped in round 1
    DQ = {"dqn.eps_end": 0.01, "dqn.n_step": 3, "dqn.lr": 3e-4}
    g["dqn_r2"] = [case("dqn eps 0.01 n3 lr 3e-4", D, over=DQ),
                   case("dqn eps 0.01 n3 lr 3e-4 period 3", D, over=DQ, wrap={"period": 3}),
                   case("dqn eps 0.01 n3 hysteresis 1.0", D,
                        over={"dqn.eps_end": 0.01, "dqn.n_step": 3}, wrap={"hysteresis": 1.0}),
                   case("dqn eps 0.01 n3 greedy last 500", D,
                        over={"dqn.eps_end": 0.01, "dqn.n_step": 3},
                        wrap={"explore_off_after": 4500})]
    if only:
        g = {k: v for k, v in g.items() if k.startswith(only)}
    return g


def main(argv=None) -> None:
    from kac_tools.runs import sweep
    try:
        stages(argv)
    finally:
        sweep.shutdown()


def stages(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stage", choices=("baseline", "ejf", "sweep", "final", "table"),
                    required=True)
    ap.add_argument("--only", default=None, help="sweep: only groups starting with this")
    ap.add_argument("--seeds", type=int, default=None, help="use only the first N seeds")
    ap.add_argument("--cache", default="/tmp/tuning/results.jsonl")
    from kac_tools.runs import sweep
    sweep.add_arguments(ap)
    args = ap.parse_args(argv)
    cache = TrialLog(Path(args.cache))
    ev = EVAL_SEEDS[: args.seeds] if args.seeds else EVAL_SEEDS
    tu = TUNE_SEEDS[: args.seeds] if args.seeds else TUNE_SEEDS
    if args.stage == "baseline":
        cs = baseline_cases()
        run_cases(cs, ev, cache, args.jobs, args.ray_address)
        print(table(cs, ev, cache, "paper settings, seeds 1-10"))
    elif args.stage == "ejf":
        cs = ejf_cases()
        run_cases(cs, ev, cache, args.jobs, args.ray_address)
        print(table(cs, ev, cache, "E_JF unit, seeds 1-10"))
        for c in cs:
            rows = [tuning.stored(cache, c, s) for s in ev]
            print(c["name"], "per-episode mean peak CO (last 500):",
                  [round(r["co_mean"], 2) for r in rows if r])
    elif args.stage == "sweep":
        groups = sweep_cases(args.only)
        for name, cs in groups.items():
            print(f"== {name}", flush=True)
            run_cases(cs, tu, cache, args.jobs, args.ray_address)
            print(table(cs, tu, cache, f"{name}, tuning seeds {tu[0]}-{tu[-1]}"), flush=True)
    elif args.stage == "final":
        cs = final_cases()
        run_cases(cs, ev, cache, args.jobs, args.ray_address)
        print(table(cs, ev, cache, "evaluation seeds 1-10"))
    else:
        print(table(baseline_cases(), ev, cache, "paper settings, seeds 1-10"))
        print(table(ejf_cases(), ev, cache, "E_JF unit, seeds 1-10"))
        for name, cs in sweep_cases(args.only).items():
            print(table(cs, tu, cache, f"{name}, tuning seeds"))
        if TUNED_YAML.exists():
            print(table(final_cases(), ev, cache, "evaluation seeds 1-10"))


if __name__ == "__main__":
    main()
