"""The tunnel tuning runs (scripts/tune_learners.py, docs/tuning.md): a *case* is a controller
kind, flat parameter overrides on top of a parameter file (the paper's config/tunnel.yaml or
config/tunnel_tuned.yaml), and optionally the decision-period / exploration-schedule wrapper of
kac_controller.decision_period. Every run is one ``STEPS``-step episode of the in-process loop
(kac_tools.runs.inprocess.run_episode, the exact control loop of the ROS system), scored over the
last 500 steps (analysis.tunnel_metrics). Episodes are cached per (case, seed) in a JSON-lines
:class:`kac_tools.runs.trials.TrialLog` under :func:`case_key`, so a rerun only computes what is
missing.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from kac_tools.paths import ROOT
from kac_tools.runs.trials import TrialLog, digest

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
    from kac_ros_common.topics import AGENT_NODE
    flat = node_parameters(path, AGENT_NODE)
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
    """The cache key of case ``c`` at ``seed``: what decides the episode's result."""
    return digest({"kind": c["kind"], "values": c["values"], "wrap": c["wrap"],
                   "seed": seed, "steps": STEPS}, length=16)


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
    from kac_tools.reports.analysis import tunnel_metrics
    from kac_tools.runs.inprocess import run_episode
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
def stored(log: TrialLog, c: dict, seed: int):
    """The cached metrics of case ``c`` at ``seed``, or None."""
    return log.get(case_key(c, seed))


def run_cases(cases: list[dict], seeds: list[int], log: TrialLog, jobs: int = 2,
              ray_address: str | None = None) -> None:
    from kac_tools.runs import sweep
    todo = [(c, s) for c in cases for s in seeds if stored(log, c, s) is None]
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
        log.add({"key": case_key(c, s), "name": c["name"], "kind": c["kind"],
                   "seed": s, "values": c["values"], "wrap": c["wrap"], "metrics": m})
        el = time.time() - t0
        print(f"  [{i}/{len(todo)}] {c['name']:<40s} seed {s:>3d}: CO {m['co_mean']:.2f} "
              f"std {m['co_std']:.2f} max {m['co_max']:.2f} E {m['energy_kwh']:.0f} "
              f"starts {m['starts_per_min']:.2f} r {m['reward_mean']:.3f} "
              f"({el:.0f} s, eta {el / i * (len(todo) - i):.0f} s)", flush=True)


def summary(c: dict, seeds: list[int], log: TrialLog) -> dict | None:
    rows = [stored(log, c, s) for s in seeds]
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


def table(cases: list[dict], seeds: list[int], log: TrialLog, title: str = "") -> str:
    cols = [("co_mean", "CO mean", 2), ("co_std", "CO std", 2), ("co_max", "CO max", 2),
            ("co_min", "CO min", 2), ("energy_kwh", "kWh", 0), ("starts_per_min", "starts/min", 2),
            ("over_limit", ">25 ppm", 2), ("reward_mean", "reward", 3), ("J", "J", 2)]
    lines = []
    if title:
        lines.append(f"\n{title}\n")
    lines.append("| case | n | " + " | ".join(t for _, t, _ in cols) + " |")
    lines.append("|---|---|" + "---|" * len(cols))
    for c in cases:
        s = summary(c, seeds, log)
        if s is None:
            continue
        cells = [f"{s[k]:.{d}f} ± {s[k + '_sd']:.{d}f}" for k, _, d in cols]
        lines.append(f"| {c['name']} | {s['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
