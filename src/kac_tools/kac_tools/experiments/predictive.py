"""Predictive ventilation (docs/predictive.md): the trials of scripts/experiment_predictive.py
and the reading of fronts.

Each trial takes plain arguments and returns a plain dict of the scored window's metrics (the
last 500 of 5,000 steps), so :class:`TrialCache` can keep it in a JSON-lines file and a run
resumes where it stopped.

* :func:`search_trial`: one episode of the receding-horizon search of ``tunnel_sim.limit``
  with the future known (``perfect``), the present held (``persistence``) or the causal
  daily-profile forecast (``profile``, settings :data:`FORECAST_SETTINGS`).
* :func:`forecast_trial`: the forecast's error against the realised counts.
* :func:`controller_trial`: one in-process episode of a controller (kind, parameter file,
  values), with the per-episode CO max.
* :func:`energy_at`: a front's energy at a given share above 25 ppm or CO max, linearly
  interpolated between its points (None outside their range).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kac_tools.paths import ROOT

CONFIG = ROOT / "src" / "kac_controller" / "config"
STEPS = 5000

#: forecast settings per traffic mode, chosen on tuning seeds 101-105 by the mean absolute
#: error of the count 10 minutes ahead (docs/predictive.md, section 2)
FORECAST_SETTINGS = {"smooth": dict(bin_min=30.0, smooth_min=0.0, level_tau_min=30.0),
                     "realistic": dict(bin_min=30.0, smooth_min=10.0, level_tau_min=30.0)}


def _plant_config(mode: str):
    from tunnel_sim.config import TunnelConfig
    return TunnelConfig(traffic_mode=mode)


def search_trial(forecast: str, mode: str, seed: int, lam: float, excess_weight: float,
                 horizon: int = 10) -> dict:
    """One searched episode's metrics (``lam``: kWh per minute above 25 ppm; each ppm above
    costs ``excess_weight * lam`` more)."""
    from tunnel_sim import limit
    from tunnel_sim.forecast import ForecastSettings
    traj, _ = limit.foresight_episode(
        _plant_config(mode), seed, lam, steps=STEPS, horizon=horizon,
        excess_weight=excess_weight, forecast=forecast,
        forecast_settings=ForecastSettings(**FORECAST_SETTINGS[mode]))
    return traj.metrics()


def forecast_trial(mode: str, seed: int, settings: dict | None = None) -> dict:
    """The forecast's mean absolute error of the count per step at leads 1, 5, 10 min over
    the scored window, relative to its mean count, beside persistence's."""
    from tunnel_sim.forecast import ForecastSettings, forecast_error
    s = ForecastSettings(**(settings or FORECAST_SETTINGS[mode]))
    e = forecast_error(_plant_config(mode), seed, s, steps=STEPS)
    return {f"{k}_{lead}": v for k, d in e.items() for lead, v in d.items()}


def controller_trial(kind: str, params_file: str | None, values: dict, mode: str,
                     seed: int) -> dict:
    """One in-process episode (kac_tools.runs.inprocess) of ``kind`` with the parameter file (in
    src/kac_controller/config) and values over it."""
    from kac_tools.reports.analysis import excess_metrics, tunnel_metrics
    from kac_tools.runs.inprocess import params_file_values, run_episode
    v = params_file_values(CONFIG / params_file) if params_file else {}
    v.update(values)
    ep = run_episode("tunnel", kind, STEPS, seed, values=v, plant_config=_plant_config(mode))
    m = tunnel_metrics(ep)
    m.update(excess_metrics(ep))
    shield = getattr(ep["controller"], "shield", None)
    if shield is not None:
        m["intervention_rate"] = float(shield.intervention_rate)
    return {k: float(x) for k, x in m.items() if np.isscalar(x)}


class TrialCache:
    """Trial results by key in a JSON-lines file (appended as each trial ends)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.done: dict = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    rec = json.loads(line)
                    self.done[rec["key"]] = rec["result"]

    def get(self, key: str, fn, *args, **kw) -> dict:
        if key not in self.done:
            self.done[key] = fn(*args, **kw)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as fh:
                fh.write(json.dumps({"key": key, "result": self.done[key]}) + "\n")
        return self.done[key]


def mean_row(rows: list[dict]) -> dict:
    """Means over episodes, plus the worst episode's CO max."""
    out = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    out["co_max_worst"] = float(max(r["co_max"] for r in rows))
    return out


def energy_at(points: list[dict], key: str, x: float) -> float | None:
    """Energy of a front (mean rows) at ``key`` = x, linearly interpolated between the two
    neighbouring points in ``key`` order; None if x is outside the points' range."""
    pts = sorted(points, key=lambda p: p[key])
    xs = [p[key] for p in pts]
    if not pts or x < xs[0] or x > xs[-1]:
        return None
    return float(np.interp(x, xs, [p["energy_kwh"] for p in pts]))


def mean_row_plain(rows: list[dict]) -> dict:
    """Means over episodes of every key."""
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:+.1%}"


def _kwh(x: float | None) -> str:
    return "outside its points" if x is None else f"{x:.0f}"


def report_lines(out: dict) -> list[str]:
    """The markdown tables of docs/predictive.md from scripts/experiment_predictive.py's
    results: forecast error, searches, fronts, per-episode CO max against the PI."""
    L = ["## Forecast error (mean absolute error of the count per step / window mean count)",
         "", "| traffic | seeds | forecast | lead 1 min | lead 5 min | lead 10 min |",
         "|---|---|---|---|---|---|"]
    for mode, f in out["forecast"].items():
        for g, r in f["grid"]:
            L.append(f"| {mode} | 101-105 | profile bin {g['bin_min']:g}, smooth "
                     f"{g['smooth_min']:g}, tau {g['level_tau_min']:g} | " + " | ".join(
                         f"{r[f'profile_{k}']:.1%}" for k in (1, 5, 10)) + " |")
        r = f["eval"]
        L.append(f"| {mode} | 1-10 | profile (chosen: {FORECAST_SETTINGS[mode]}) | " +
                 " | ".join(f"{r[f'profile_{k}']:.1%}" for k in (1, 5, 10)) + " |")
        L.append(f"| {mode} | 1-10 | persistence | " +
                 " | ".join(f"{r[f'persistence_{k}']:.1%}" for k in (1, 5, 10)) + " |")
    L += ["", "## Searches (seeds 1-10, means; CO max mean / worst)", "",
          "| traffic | search, price per min above, weight per ppm | energy kWh | > 25 ppm | "
          "excess ppm min | CO max | starts/min | PI front at that share | vs PI front | "
          "vs PI+ToD front |", "|---" * 10 + "|"]
    for mode, rows in out["search"].items():
        fr = out["fronts"].get(mode, {})
        for key, r in rows.items():
            e_pi = energy_at(fr.get("pi", []), "over_limit", r["over_limit"])
            e_tod = energy_at(fr.get("pi_tod", []), "over_limit", r["over_limit"])
            L.append(f"| {mode} | {key} | {r['energy_kwh']:.0f} | {r['over_limit']:.1%} | "
                     f"{r['excess_ppm_min']:.0f} | {r['co_max']:.2f} / {r['co_max_worst']:.2f}"
                     f" | {r['starts_per_min']:.2f} | {_kwh(e_pi)} | "
                     f"{_pct(None if e_pi is None else r['energy_kwh'] / e_pi - 1)} | "
                     f"{_pct(None if e_tod is None else r['energy_kwh'] / e_tod - 1)} |")
    L += ["", "## The searches at the PI's share and at the PI's CO max (setpoint 24.75; "
          "energy interpolated between a search's points)", "",
          "| traffic | PI share / CO max | search | energy at the PI's share | "
          "energy at the PI's CO max |", "|---|---|---|---|---|"]
    for mode, rows in out["search"].items():
        pi = [r for r in out["fronts"].get(mode, {}).get("pi", []) if r.get("knob") == 24.75]
        if not pi:
            continue
        for fc in ("persistence", "profile", "perfect"):
            pts = [r for k, r in rows.items() if k.startswith(fc + " ")]
            L.append(f"| {mode} | {pi[0]['over_limit']:.1%} / {pi[0]['co_max']:.2f} | {fc} | "
                     f"{_kwh(energy_at(pts, 'over_limit', pi[0]['over_limit']))} | "
                     f"{_kwh(energy_at(pts, 'co_max', pi[0]['co_max']))} |")
    L += ["", "## Fronts (seeds 1-10, means; energy against the PI front at the row's own "
          "share above 25 ppm)", "",
          "| traffic | controller | knob | energy kWh | > 25 ppm | excess ppm min | CO max "
          "(mean / worst) | starts/min | shield | vs PI front | vs PI+ToD front |",
          "|---" * 11 + "|"]
    for mode, fr in out["fronts"].items():
        for name, pts in fr.items():
            for i, r in enumerate(pts):
                knob = r.get("knob", ("setpoint", i))
                e_pi = energy_at(fr["pi"], "over_limit", r["over_limit"])
                e_tod = energy_at(fr["pi_tod"], "over_limit", r["over_limit"])
                sh = f"{r['intervention_rate']:.1%}" if "intervention_rate" in r else ""
                L.append(f"| {mode} | {name} | {knob} | {r['energy_kwh']:.0f} | "
                         f"{r['over_limit']:.1%} | {r['excess_ppm_min']:.0f} | "
                         f"{r['co_max']:.2f} / {r['co_max_worst']:.2f} | "
                         f"{r['starts_per_min']:.2f} | {sh} | "
                         f"{_pct(None if e_pi is None else r['energy_kwh'] / e_pi - 1)} | "
                         f"{_pct(None if e_tod is None else r['energy_kwh'] / e_tod - 1)} |")
    L += ["", "## Per-episode CO max against the PI (setpoint 24.75, same seed)", "",
          "| traffic | controller | episodes with CO max > PI's + 0.5 ppm | > PI's | "
          "largest excess over the PI's [ppm] |", "|---|---|---|---|---|"]
    for mode, per in out["per_seed"].items():
        ref = [r["co_max"] for r in per["pi 24.75"]]
        for name, rows in per.items():
            if name == "pi 24.75":
                continue
            d = [r["co_max"] - c for r, c in zip(rows, ref)]
            L.append(f"| {mode} | {name} | {sum(x > 0.5 for x in d)} of {len(d)} | "
                     f"{sum(x > 1e-9 for x in d)} | {max(d):+.2f} |")
    L += ["", f"Chosen on seeds 101-105: {out.get('chosen', {})}"]
    return L
