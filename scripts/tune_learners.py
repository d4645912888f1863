#!/usr/bin/env python3
"""Measure and tune the learning controllers on the tunnel (docs/tuning.md).

Every run is one 5000-step episode of the in-process loop (kac_tools.inprocess.run_episode,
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

Episodes run as Ray tasks (kac_tools.sweep): on a local Ray with --jobs CPUs, at most 2 (the
machine is shared), or on a cluster with --ray-address; --jobs 1 runs them in this process.
Every trial runs at nice 10 at least, with OPENBLAS threads 1.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT / "src" / "kac_controller", ROOT / "src" / "tunnel_sim", ROOT / "src" / "kac_tools"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import numpy as np  # noqa: E402

PAPER_YAML = ROOT / "src" / "kac_controller" / "config" / "tunnel.yaml"
TUNED_YAML = ROOT / "src" / "kac_controller" / "config" / "tunnel_tuned.yaml"
EVAL_SEEDS = list(range(1, 11))
TUNE_SEEDS = list(range(101, 111))
STEPS = 5000
LEARNERS = ("nac_rls", "kernel_ac_alternative", "kernel_ac_main", "kernel_ac_lstd", "dqn")
ALL = ("fixed", "threshold", "pi") + LEARNERS
METRICS = ("co_mean", "co_std", "co_max", "co_min", "energy_kwh", "starts_per_min",
           "fans_mean", "over_limit", "reward_mean")


# ----------------------------------------------------------------------------- parameters
def load_params(path: Path) -> tuple[dict, dict]:
    """(flat controller parameters, wrapper settings) of a kac_agent parameter file. The
    wrapper settings are the ``decision_period.*`` entries (empty in tunnel.yaml)."""
    from kac_ros_common.schema import node_parameters
    flat = node_parameters(path, "kac_agent")
    for k in ("task", "controller", "seed"):
        flat.pop(k, None)
    wrap = {k.split(".", 1)[1]: v for k, v in flat.items() if k.startswith("decision_period.")}
    flat = {k: v for k, v in flat.items() if not k.startswith("decision_period.")}
    return flat, wrap


def values_for(kind: str, flat: dict) -> dict:
    """Only the parameters ``kind`` declares (the node ignores other controllers' names in the
    same way); a name that no controller declares is refused, with the nearest one."""
    from kac_controller import factory
    from kac_ros_common.schema import refuse_unknown
    refuse_unknown(flat, factory.all_parameter_names(), "the tuning case's parameters")
    names = {s.name for s in factory.parameter_specs(kind, "tunnel")}
    return {k: v for k, v in flat.items() if k in names}


def case(name: str, kind: str, base: str = "paper", over: dict | None = None,
         wrap: dict | None = None, inherit_wrap: bool = True) -> dict:
    """A case: ``base`` parameter file ('paper' or 'tuned') + overrides + wrapper settings.
    The wrapper settings of a 'tuned' base are used unless ``inherit_wrap`` is False."""
    from kac_controller import factory
    from kac_ros_common.schema import refuse_unknown
    flat, fwrap = load_params(PAPER_YAML if base == "paper" else TUNED_YAML)
    # an override must reach the case's controller (the file may hold other controllers' names)
    refuse_unknown(over or {}, {s.name for s in factory.parameter_specs(kind, "tunnel")},
                   f"case {name!r} (controller {kind!r})")
    flat.update(over or {})
    # the file's wrappers apply where the factory applies them: the kernel actor-critics
    w = dict(fwrap) if (inherit_wrap and kind in factory.KERNEL_KINDS) else {}
    w.update(wrap or {})
    w = _file_form(w)
    return {"name": name, "kind": kind, "values": values_for(kind, flat), "wrap": w}


def _file_form(w: dict) -> dict:
    """Wrapper settings in parameter-file form (decision_period.* names without the prefix),
    defaults dropped, so a sweep case and the same settings read from a file share a key."""
    from kac_controller.decision_period import DecisionPeriodConfig
    from kac_ros_common.schema import specs_of
    w = dict(w)
    if "sigma_schedule" in w:
        s0, s1, n = w.pop("sigma_schedule")
        w.update(sigma_start=float(s0), sigma_end=float(s1), sigma_steps=int(n))
    defaults = {s.name: s.default for s in specs_of(DecisionPeriodConfig)}
    unknown = set(w) - set(defaults)
    if unknown:
        raise ValueError(f"unknown wrapper settings {sorted(unknown)}")
    if float(w.get("sigma_start", 0.0)) <= 0:          # no annealing: its settings are moot
        for k in ("sigma_start", "sigma_end", "sigma_steps", "alpha_power"):
            w.pop(k, None)
    return {k: v for k, v in sorted(w.items()) if v != defaults[k]}


def case_key(c: dict, seed: int) -> str:
    blob = json.dumps({"kind": c["kind"], "values": c["values"], "wrap": c["wrap"],
                       "seed": seed, "steps": STEPS}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- one episode
def _nice(level: int = 10) -> None:
    """This process at nice ``level`` at least (a worker runs many trials: no compounding)."""
    try:
        now = os.getpriority(os.PRIO_PROCESS, 0)
        if now < level:
            os.setpriority(os.PRIO_PROCESS, 0, level)
    except OSError:
        pass


def run_one_nice(c: dict, seed: int) -> dict:
    """:func:`run_one` at nice 10 (the sweep's trial)."""
    _nice(10)
    return run_one(c, seed)


def run_one(c: dict, seed: int) -> dict:
    from kac_controller import factory
    from kac_tools.analysis import tunnel_metrics
    from kac_tools.inprocess import run_episode
    wrap = {"decision_period." + k: v for k, v in c["wrap"].items()}
    if c["kind"] in factory.KERNEL_KINDS:   # the agent node's path: the factory wraps them
        ctl = factory.make_controller(c["kind"], "tunnel", {**c["values"], **wrap}, seed=seed)
    else:   # wrappers around the other learners: a tuning experiment only, not a ROS setting
        from kac_controller.decision_period import wrap_from_values
        ctl = wrap_from_values(factory.make_controller(c["kind"], "tunnel", c["values"],
                                                       seed=seed), wrap)
    t0 = time.time()
    profile = {k: v for k, v in c["values"].items() if k.startswith("profile.")}
    ep = run_episode("tunnel", c["kind"], STEPS, seed, profile, controller=ctl)
    m = tunnel_metrics(ep)
    r = np.asarray(ep["reward"])[-500:]
    m["reward_mean"] = float(np.nanmean(r))
    m["co_mean_all"] = float(np.mean(ep["co_peak"][1:]))
    # peak CO per 500-step block (learning curve) and the share of the budget above 25 ppm
    co = np.asarray(ep["co_peak"])[1:]
    m["block_mean"] = [float(x) for x in co.reshape(10, 500).mean(axis=1)]
    m["block_std"] = [float(x) for x in co.reshape(10, 500).std(axis=1)]
    m["wall_s"] = time.time() - t0
    return m


# ----------------------------------------------------------------------------- runner
class Cache:
    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.data = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    row = json.loads(line)
                    self.data[row["key"]] = row

    def add(self, row: dict) -> None:
        self.data[row["key"]] = row
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")

    def get(self, c: dict, seed: int):
        row = self.data.get(case_key(c, seed))
        return None if row is None else row["metrics"]


def run_cases(cases: list[dict], seeds: list[int], cache: Cache, jobs: int = 2,
              ray_address: str | None = None) -> None:
    from kac_tools import sweep
    todo = [(c, s) for c in cases for s in seeds if cache.get(c, s) is None]
    if ray_address is None:
        jobs = min(jobs, 2)
    where = f"on Ray at {ray_address}" if ray_address else f"{jobs} workers"
    print(f"{len(todo)} episodes to run ({len(cases)} cases x {len(seeds)} seeds, "
          f"{len(cases) * len(seeds) - len(todo)} cached), {where}", flush=True)
    if not todo:
        return
    t0 = time.time()
    # the local Ray stays up for the next call (the sweep stage runs one call per group);
    # main() stops it
    for i, (k, m) in enumerate(sweep.run(run_one_nice, todo, jobs, ray_address,
                                         errors="return"), 1):
        c, s = todo[k]
        if isinstance(m, sweep.TrialFailed):  # report and go on
            print(f"  FAILED {c['name']} seed {s}: {m.cause!r}", flush=True)
            continue
        cache.add({"key": case_key(c, s), "name": c["name"], "kind": c["kind"],
                   "seed": s, "values": c["values"], "wrap": c["wrap"], "metrics": m})
        el = time.time() - t0
        print(f"  [{i}/{len(todo)}] {c['name']:<40s} seed {s:>3d}: CO {m['co_mean']:.2f} "
              f"std {m['co_std']:.2f} max {m['co_max']:.2f} E {m['energy_kwh']:.0f} "
              f"starts {m['starts_per_min']:.2f} r {m['reward_mean']:.3f} "
              f"({el:.0f} s, eta {el / i * (len(todo) - i):.0f} s)", flush=True)


def summary(c: dict, seeds: list[int], cache: Cache) -> dict | None:
    rows = [cache.get(c, s) for s in seeds]
    rows = [r for r in rows if r is not None]
    if not rows:
        return None
    out = {"n": len(rows)}
    for k in METRICS:
        v = np.array([r[k] for r in rows], float)
        out[k] = float(v.mean())
        out[k + "_sd"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
    # tuning score: reward (Eq. 47, energy in 16 kWh units) is what the learners optimise;
    # the J of scripts/tune_baselines.py is what the PI/threshold were tuned on
    j = [r["co_std"] + 2 * max(0.0, r["co_max"] - 25) + 10 * (r["energy_kwh"] / 3750 - 1)
         for r in rows]
    out["J"], out["J_sd"] = float(np.mean(j)), float(np.std(j, ddof=1)) if len(j) > 1 else 0.0
    return out


def table(cases: list[dict], seeds: list[int], cache: Cache, title: str = "") -> str:
    cols = [("co_mean", "CO mean", 2), ("co_std", "CO std", 2), ("co_max", "CO max", 2),
            ("co_min", "CO min", 2), ("energy_kwh", "kWh", 0), ("starts_per_min", "starts/min", 2),
            ("over_limit", ">25 ppm", 2), ("reward_mean", "reward", 3), ("J", "J", 2)]
    lines = []
    if title:
        lines.append(f"\n{title}\n")
    lines.append("| case | n | " + " | ".join(t for _, t, _ in cols) + " |")
    lines.append("|---|---|" + "---|" * len(cols))
    for c in cases:
        s = summary(c, seeds, cache)
        if s is None:
            continue
        cells = [f"{s[k]:.{d}f} ± {s[k + '_sd']:.{d}f}" for k, _, d in cols]
        lines.append(f"| {c['name']} | {s['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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
    from kac_tools import sweep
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
    from kac_tools import sweep
    sweep.add_arguments(ap)
    args = ap.parse_args(argv)
    cache = Cache(Path(args.cache))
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
            rows = [cache.get(c, s) for s in ev]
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
