#!/usr/bin/env python3
"""Predictive ventilation (beyond the paper, docs/predictive.md): what the daily traffic
pattern is worth to a controller, and controllers that use it.

    python scripts/experiment_predictive.py run        # trials -> results/predictive/trials.jsonl
    python scripts/experiment_predictive.py report     # docs/figures/tunnel/predictive_*.{png,md}

In order: (1) the causal forecast's error (tuning seeds 101-105 choose its settings, seeds 1-10
report it); (2) the receding-horizon search of tunnel_sim.limit with the forecast, beside the
persistence search and the foresight search; (3) the PI with the time-of-day feed-forward, its
lead chosen on 101-105, and its front; (4) the residual and the tuned kernel AC with the
time-of-day inputs, gamma chosen on 101-105 for the 5-8 minute fan-to-peak lag, and their
fronts; then the persistence and foresight searches (in that order, so that the new pieces
come first). In-process, single process, 5,000 steps, the last 500 scored; every trial is
cached as it ends (a rerun resumes).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/tunnel_sim", "src/kac_controller", "src/kac_tools", "src/kac_ros_common"):
    sys.path.insert(0, str(ROOT / sub))

from kac_tools.experiments import predictive as P  # noqa: E402

CACHE = ROOT / "results/predictive/trials.jsonl"
FIG = ROOT / "docs/figures/tunnel"
MODES = ("smooth", "realistic")
TUNE, EVAL = range(101, 106), range(1, 11)
# the searches' prices (kWh per minute above 25 ppm, weight of each ppm above)
SEARCH = {"smooth": [(6.0, 0.5), (8.0, 0.5), (6.0, 5.0), (8.0, 5.0)],
          "realistic": [(8.0, 0.5), (8.0, 5.0)]}
FORESIGHT = {"smooth": [(8.0, 5.0)], "realistic": [(8.0, 5.0)]}
FORECAST_GRID = [dict(bin_min=b, smooth_min=s, level_tau_min=t)
                 for b, s, t in ((15, 0, 30), (30, 0, 30), (30, 10, 30))]
PI_SETPOINTS = [24.5, 24.75, 25.0]
TOD_LEADS = [5.0, 10.0]
GAMMAS = [0.8, 0.875]          # critic horizons 1/(1 - gamma) = 5 and 8 min (the lag's range)
# learner -> (kind, parameter file, knob, knob values on seeds 1-10, knob value when tuning)
LEARNERS = {"residual_tod": ("kernel_ac_residual", "tunnel_residual_predictive.yaml",
                             "base.setpoint", [24.0, 24.5], 24.5),
            "kernel_ac_tuned_tod": ("kernel_ac_main", "tunnel_tuned_predictive.yaml",
                                    "profile.co_ref", [24.5, 25.0], 24.5)}
TOD = {"profile.use_time_of_day": True}

cache = P.TrialCache(CACHE)
out_tuning: dict = {}
T0 = time.time()
count = [0]


def trial(key: str, fn, *args):
    """A cached trial, with a progress line."""
    fresh = key not in cache.done
    m = cache.get(key, fn, *args)
    count[0] += 1
    if fresh:
        print(f"[{time.time() - T0:6.0f} s] {count[0]} {key}: {m.get('energy_kwh', 0):.0f} kWh, "
              f"{m.get('over_limit', 0):.1%} > 25 ppm, max {m.get('co_max', 0):.2f}",
              file=sys.stderr, flush=True)
    return m


def controller(name: str, kind: str, pfile, values: dict, mode: str, seeds) -> list[dict]:
    tag = ",".join(f"{k}={v}" for k, v in sorted(values.items()))
    return [trial(f"ctl|{name}|{tag}|{mode}|{s}", P.controller_trial, kind, pfile, values, mode,
                  s) for s in seeds]


def search(fc: str, mode: str, lam: float, w: float, seeds) -> list[dict]:
    return [trial(f"search|{fc}|{mode}|{s}|{lam}|{w}|10", P.search_trial, fc, mode, s, lam, w,
                  10) for s in seeds]


def pi_front(mode: str, seeds, extra: dict, name: str = "pi") -> list[dict]:
    return [dict(P.mean_row(controller(name, "pi", None, {"baseline.setpoint": sp, **extra},
                                       mode, seeds)), knob=sp) for sp in PI_SETPOINTS]


def saving(rows: list[dict], front: list[dict]) -> float:
    """Mean energy saving [share] of rows against a front at the rows' own shares above."""
    s = [1.0 - r["energy_kwh"] / e for r in rows
         if (e := P.energy_at(front, "over_limit", r["over_limit"])) is not None]
    return sum(s) / len(s) if s else float("-inf")


def choose_lead() -> float:
    """The time-of-day lead with the largest saving against the PI front on 101-105 (both
    modes); the tuning PI at setpoint 24.75."""
    score = {}
    for lead in TOD_LEADS:
        score[lead] = sum(saving([P.mean_row(controller(
            "pi_tod", "pi", None, {"baseline.setpoint": 24.75, "baseline.tod_lead_min": lead},
            m, TUNE))], pi_front(m, TUNE, {})) for m in MODES)
    return max(score, key=score.get)


def cost(r: dict, lam: float = 6.0, weight: float = 5.0) -> float:
    """The searches' cost of a mean row: kWh + lam (minutes above 25 ppm + weight ppm min)."""
    return r["energy_kwh"] + lam * (500 * r["over_limit"] + weight * r["excess_ppm_min"])


def choose_gamma(name: str) -> float:
    """The gamma of least cost (:func:`cost`, summed over both modes) on 101-105."""
    kind, pfile, knob, _, tune_value = LEARNERS[name]
    score = {g: sum(cost(P.mean_row(controller(name, kind, pfile, {
        **TOD, "critic.gamma": g, knob: tune_value}, m, TUNE))) for m in MODES) for g in GAMMAS}
    out_tuning[name] = score
    return min(score, key=score.get)


def run_all(references: bool = True) -> dict:
    """Every trial, in the order of the module docstring; returns the tables' inputs."""
    out = {"forecast": {}, "search": {}, "fronts": {}, "per_seed": {}}
    for mode in MODES:                                     # (1) the forecast
        tune = {i: [trial(f"fc|{mode}|{i}|{s}", P.forecast_trial, mode, s, g) for s in TUNE]
                for i, g in enumerate(FORECAST_GRID)}
        out["forecast"][mode] = {
            "grid": [(g, P.mean_row_plain(tune[i])) for i, g in enumerate(FORECAST_GRID)],
            "eval": P.mean_row_plain([trial(f"fc|{mode}|chosen|{s}", P.forecast_trial, mode, s)
                                      for s in EVAL])}
    searches(out, (("profile", SEARCH),))                  # (2) the forecast search
    lead = choose_lead()                                    # (3) the PI with time of day
    gammas = {name: choose_gamma(name) for name in LEARNERS}   # (4) the learners
    out["chosen"] = {"tod_lead_min": lead, "gamma": gammas, "gamma_cost_101_105": out_tuning}
    for mode in MODES:
        fr = out["fronts"].setdefault(mode, {})
        out["per_seed"].setdefault(mode, {})
        fr["pi"] = pi_front(mode, EVAL, {})
        fr["pi_tod"] = pi_front(mode, EVAL, {"baseline.tod_lead_min": lead}, "pi_tod")
        out["per_seed"][mode]["pi 24.75"] = controller(
            "pi", "pi", None, {"baseline.setpoint": 24.75}, mode, EVAL)
        for name, (kind, pfile, knob, values, _) in LEARNERS.items():
            fr[name] = []
            for v in values:
                rows = controller(name, kind, pfile, {**TOD, "critic.gamma": gammas[name],
                                                      knob: v}, mode, EVAL)
                fr[name].append(dict(P.mean_row(rows), knob=v))
                out["per_seed"][mode][f"{name} {v}"] = rows
    searches(out, (("persistence", SEARCH), ("perfect", FORESIGHT)), only_cached=not references)
    return out


def searches(out: dict, which, only_cached: bool = False) -> None:
    """The searches' rows; with ``only_cached`` just the prices whose episodes are all cached."""
    for mode in MODES:
        for fc, pts in which:
            for lam, w in pts[mode]:
                if only_cached and any(f"search|{fc}|{mode}|{s}|{lam}|{w}|10" not in cache.done
                                       for s in EVAL):
                    continue
                rows = search(fc, mode, lam, w, EVAL)
                out["search"].setdefault(mode, {})[f"{fc} {lam:g}, {w:g}"] = P.mean_row(rows)
                out["per_seed"].setdefault(mode, {})[f"search {fc} {lam:g}, {w:g}"] = rows


def report(out: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    lines = P.report_lines(out)
    FIG.mkdir(parents=True, exist_ok=True)
    (FIG / "predictive_table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    style = {"pi": "o-", "pi_tod": "s-", "residual_tod": "D--", "kernel_ac_tuned_tod": "v--"}
    for mode in MODES:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for ax, key, label in zip(axes, ("over_limit", "co_max"),
                                  ("share of minutes above 25 ppm", "CO max [ppm]")):
            for name, pts in out["fronts"][mode].items():
                pts = sorted(pts, key=lambda p: p["energy_kwh"])
                ax.plot([p[key] for p in pts], [p["energy_kwh"] for p in pts], style[name],
                        label=name)
            for fc, mk, lab in (("profile", "*", "forecast"), ("persistence", "x", "persistence"),
                                ("perfect", "P", "foresight")):
                pts = [(k, r) for k, r in out["search"][mode].items() if k.startswith(fc + " ")]
                ax.plot([r[key] for _, r in pts], [r["energy_kwh"] for _, r in pts], mk, ms=10,
                        linestyle="none", label=f"search: {lab}")
            ax.set_xlabel(label)
            ax.set_ylabel("energy [kWh, last 500 min]")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{mode} traffic, seeds 1-10 (means)")
        fig.tight_layout()
        fig.savefig(FIG / f"predictive_{mode}.png", dpi=110)
        plt.close(fig)
    print(f"wrote {FIG / 'predictive_table.md'} and the figures", file=sys.stderr)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("run", "report"))
    p.add_argument("--no-references", action="store_true",
                   help="run no persistence or foresight search (report those whose episodes "
                        "are all cached; docs/results.md section 1b has them for the same seeds)")
    args = p.parse_args(argv)
    out = run_all(not args.no_references)   # cached: "report" after "run" runs nothing new
    if args.what == "report":
        report(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
