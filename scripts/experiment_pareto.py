#!/usr/bin/env python3
"""The operator's comparison (beyond the paper): every tunnel controller with its own trade-off
knob swept, energy against the share of minutes above 25 ppm and against the CO max, beside the
physical limit (scripts/tunnel_limit.py), in smooth and realistic traffic.

    python scripts/tunnel_limit.py --seeds 1-10                 # results/pareto/limit.json
    python scripts/experiment_pareto.py run --seeds 1-10        # results/pareto/sweep.json
    python scripts/experiment_pareto.py report                  # figures + table in docs/

In-process runs (kac_tools.runs.inprocess.run_episode: the agent node's loop without ROS), 5,000
steps per episode, the last 500 scored. Evaluation seeds 1-10 were used by no tuning (the
baselines were tuned on seeds 1-10 by scripts/tune_baselines.py before this study: that
favours the PI, not the learner). Episodes run as Ray tasks (kac_tools.runs.sweep): ``--jobs`` at a
time on a local Ray (default 1: in this process, no Ray), or on a cluster with ``--ray-address``.
Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/tunnel_sim", "src/kac_controller", "src/crawler_sim", "src/kac_tools"):
    sys.path.insert(0, str(ROOT / sub))

from kac_tools.runs import sweep as trials  # noqa: E402  (sweep is the results' name here)
from kac_tools.runs.sweep import seeds_arg  # noqa: E402
from kac_tools.experiments.tunnel_trials import PARETO_SWEEPS as SWEEPS  # noqa: E402
from kac_tools.experiments.tunnel_trials import pareto_episode  # noqa: E402

OUT = ROOT / "results/pareto"
FIG = ROOT / "docs/figures/tunnel"


def run(args) -> int:
    jobs = [(name, kv, mode, seed, args.steps) for name in args.controllers
            for kv in SWEEPS[name][3] for mode in args.modes for seed in args.seeds]
    path = Path(args.out)
    res = json.loads(path.read_text()) if path.exists() else {}
    t0 = time.time()
    results: list = [None] * len(jobs)
    try:
        for done, (i, r) in enumerate(trials.run(pareto_episode, [(j,) for j in jobs], args.jobs,
                                                args.ray_address), start=1):
            results[i] = r
            name, kv, mode, seed, m = r
            print(f"[{time.time() - t0:6.0f} s] {done}/{len(jobs)} {mode} {name} {kv} seed "
                  f"{seed}: {m['energy_kwh']:.0f} kWh, {m['over_limit']:.1%}, max "
                  f"{m['co_max']:.2f}", file=sys.stderr, flush=True)
    finally:
        trials.shutdown()
    for name, kv, mode, seed, m in results:        # in job order, whatever order they finished in
        res.setdefault(mode, {}).setdefault(name, {}).setdefault(str(kv), {})[str(seed)] = m
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=1))
    print(f"wrote {path}", file=sys.stderr)
    return 0


KEYS = ("energy_kwh", "over_limit", "co_max", "co_std", "excess_ppm_min", "starts_per_min")


def mean_row(per_seed: dict) -> dict:
    rows = list(per_seed.values())
    out = {k: float(np.mean([r[k] for r in rows])) for k in KEYS if k in rows[0]}
    out["co_max_worst"] = float(max(r["co_max"] for r in rows))
    if "interventions" in rows[0]:
        out["intervention_rate"] = float(np.mean([r["intervention_rate"] for r in rows]))
    out["episodes"] = len(rows)
    return out


def load_limit(path: Path) -> dict:
    """limit.json -> {mode: {"foresight": {lam: mean_row}, "all_fans": mean_row}}."""
    d = json.loads(path.read_text())
    out = {}
    for mode, r in d["modes"].items():
        out[mode] = {"all_fans": mean_row(r["all_fans"]),
                     "foresight": {lam: mean_row(v) for lam, v in r["foresight"].items()},
                     "cap": {dl: mean_row(v) for dl, v in r.get("cap", {}).items()},
                     "per_seed": r}
    return out


def report(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sweep = json.loads(Path(args.out).read_text())
    lim = load_limit(Path(args.limit))
    FIG.mkdir(parents=True, exist_ok=True)
    lines = ["| traffic | controller | knob | energy kWh | > 25 ppm | excess ppm min | CO max "
             "(mean / worst) | CO std | fan starts/min | shield |", "|---" * 10 + "|"]
    styles = {"fixed": "s:", "threshold": "^:", "pi": "o-", "kernel_ac_tuned": "v--",
              "residual": "D-"}
    for mode in args.modes:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        L = lim.get(mode)
        if L:
            pts = sorted(L["foresight"].items(), key=lambda kv: float(kv[0]))
            e = [p["energy_kwh"] for _, p in pts]
            for ax, key in zip(axes, ("over_limit", "co_max")):
                y = [p[key] * (100 if key == "over_limit" else 1) for _, p in pts]
                ax.plot(e, y, "k*-", label="limit (foresight search)")
                a = L["all_fans"]
                ax.plot([a["energy_kwh"]], [a[key] * (100 if key == "over_limit" else 1)], "kX",
                        ms=10, label="all 32 fans (CO-max floor)")
            for lam, p in pts:
                lines.append(_row(mode, "limit (foresight)", f"lam {lam}", p))
            caps = sorted(L["cap"].items(), key=lambda kv: float(kv[0]))
            if caps:
                for ax, key in zip(axes, ("over_limit", "co_max")):
                    ax.plot([p["energy_kwh"] for _, p in caps],
                            [p[key] * (100 if key == "over_limit" else 1) for _, p in caps],
                            "kP--", label="limit, CO max within 0.25/0.5/1 ppm of the floor")
                for dl, p in caps:
                    lines.append(_row(mode, "limit (CO-max cap)", f"floor + {dl} ppm", p))
            lines.append(_row(mode, "limit: all 32 fans", "-", L["all_fans"]))
        for name, by_knob in sweep.get(mode, {}).items():
            pts = sorted(((float(k), mean_row(v)) for k, v in by_knob.items()))
            e = [p["energy_kwh"] for _, p in pts]
            for ax, key in zip(axes, ("over_limit", "co_max")):
                ax.plot(e, [p[key] * (100 if key == "over_limit" else 1) for _, p in pts],
                        styles.get(name, ".-"), label=f"{name} ({SWEEPS[name][2]})")
            for k, p in pts:
                lines.append(_row(mode, name, f"{SWEEPS[name][2]} = {k:g}", p))
        axes[0].set_ylabel("minutes above 25 ppm [%]")
        axes[1].set_ylabel("CO max [ppm] (mean over episodes)")
        for ax in axes:
            ax.set_xlabel("energy, last 500 min [kWh] (mean over episodes)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{mode} traffic, evaluation seeds {args.seeds_text}")
        fig.tight_layout()
        fig.savefig(FIG / f"pareto_{mode}.png", dpi=110)
        plt.close(fig)
    table = "\n".join(lines)
    text = table + "\n\n" + targets(sweep, lim, args.modes) + "\n"
    (FIG / "pareto_table.md").write_text(text)
    print(text)
    return 0


def _interp_energy(front: list[tuple[float, float]], share: float) -> float:
    """Energy of a front [(share, energy)] at ``share``, linear between its points (nan outside)."""
    pts = sorted(front)
    for (s0, e0), (s1, e1) in zip(pts, pts[1:]):
        if s0 <= share <= s1:
            return e0 if s1 == s0 else e0 + (e1 - e0) * (share - s0) / (s1 - s0)
    return float("nan")


def _lower_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The non-dominated (share, energy) points: less energy for every higher share."""
    out, best = [], float("inf")
    for s, e in sorted(points):
        if e < best:
            out.append((s, e))
            best = e
    return out


def targets(sweep: dict, lim: dict, modes, pi_knob: str = "24.75",
            learner: str = "residual", learner_knob: str = "24.75") -> str:
    """Item 3 of issue 14, measured: the learner's front against the PI's and the limit."""
    out = ["Targets (means over the evaluation episodes; energy of the last 500 min):", ""]
    for mode in modes:
        if mode not in sweep or "pi" not in sweep[mode]:
            continue
        pi = mean_row(sweep[mode]["pi"][pi_knob])
        share = pi["over_limit"]
        L = lim.get(mode)
        lim_front = _lower_front([(p["over_limit"], p["energy_kwh"])
                                  for p in L["foresight"].values()]) if L else []
        e_lim = _interp_energy(lim_front, share)
        e_lim_dom = min((e for s, e in lim_front if s <= share), default=float("nan"))
        out.append(f"- {mode}: PI (setpoint {pi_knob}) {pi['energy_kwh']:.0f} kWh, "
                   f"{share:.1%} above 25 ppm, CO max {pi['co_max']:.2f} (worst "
                   f"{pi['co_max_worst']:.2f}); limit at that share {e_lim:.0f} kWh "
                   f"(interpolated on the foresight front; best searched point with no more "
                   f"exceedance {e_lim_dom:.0f} kWh); all-fans CO-max floor "
                   f"{L['all_fans']['co_max']:.2f}" if L else "")
        if learner not in sweep[mode]:
            continue
        lf = {k: mean_row(v) for k, v in sweep[mode][learner].items()}
        front = _lower_front([(p["over_limit"], p["energy_kwh"]) for p in lf.values()])
        e_l = _interp_energy(front, share)
        if e_l == e_l:
            saving = 1.0 - e_l / pi["energy_kwh"]
            closed = (pi["energy_kwh"] - e_l) / (pi["energy_kwh"] - e_lim_dom)
            out.append(f"  - {learner} at the PI's share: {e_l:.0f} kWh (saving {saving:+.1%} vs "
                       f"PI; target >= 5 %), share of the PI-to-limit gap closed {closed:+.0%} "
                       f"(against the best searched limit point; target >= 50 %)")
        else:
            out.append(f"  - {learner} does not reach the PI's share on its swept knob (its "
                       f"shares: {min(s for s, _ in front):.1%} to {max(s for s, _ in front):.1%})")
        pi_front = _lower_front([(mean_row(v)["over_limit"], mean_row(v)["energy_kwh"])
                                 for v in sweep[mode]["pi"].values()])
        for k, p in sorted(lf.items(), key=lambda kv: float(kv[0])):
            e_pi = _interp_energy(pi_front, p["over_limit"])
            out.append(f"  - {learner} knob {k}: {p['energy_kwh']:.0f} kWh, {p['over_limit']:.1%}, "
                       f"PI front at that share {e_pi:.0f} kWh (saving {1 - p['energy_kwh'] / e_pi:+.1%}), "
                       f"CO max {p['co_max']:.2f} (worst {p['co_max_worst']:.2f}), "
                       f"shield {p.get('intervention_rate', float('nan')):.1%} of the minutes")
        per_pi = sweep[mode]["pi"][pi_knob]
        per_l = sweep[mode][learner].get(learner_knob, {})
        seeds = sorted(set(per_pi) & set(per_l), key=int)
        worse_max = [s for s in seeds if per_l[s]["co_max"] > per_pi[s]["co_max"] + 1e-9]
        worse_share = [s for s in seeds if per_l[s]["over_limit"] > per_pi[s]["over_limit"] + 1e-9]
        out.append(f"  - per episode, {learner} {learner_knob} vs PI {pi_knob}: CO max higher in "
                   f"{len(worse_max)}/{len(seeds)} (seeds {', '.join(worse_max) or '-'}), share "
                   f"above higher in {len(worse_share)}/{len(seeds)} "
                   f"(seeds {', '.join(worse_share) or '-'})")
    return "\n".join(out)


def _row(mode, name, knob, p) -> str:
    shield = f"{p['intervention_rate']:.1%}" if "intervention_rate" in p else ""
    return (f"| {mode} | {name} | {knob} | {p['energy_kwh']:.0f} | {p['over_limit']:.1%} | "
            f"{p.get('excess_ppm_min', float('nan')):.0f} | {p['co_max']:.2f} / "
            f"{p['co_max_worst']:.2f} | {p['co_std']:.2f} | {p['starts_per_min']:.2f} | {shield} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("run", "report"))
    p.add_argument("--modes", nargs="+", default=["smooth", "realistic"])
    p.add_argument("--seeds", default="1-10")
    p.add_argument("--controllers", nargs="+", default=list(SWEEPS), choices=list(SWEEPS))
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--out", default=str(OUT / "sweep.json"))
    p.add_argument("--limit", default=str(OUT / "limit.json"))
    trials.add_arguments(p)
    p.set_defaults(jobs=1)
    args = p.parse_args(argv)
    args.seeds_text = args.seeds
    args.seeds = seeds_arg(args.seeds)
    return run(args) if args.what == "run" else report(args)


if __name__ == "__main__":
    raise SystemExit(main())
