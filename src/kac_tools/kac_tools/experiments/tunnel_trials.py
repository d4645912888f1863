"""The tunnel studies' trials (scripts/experiment_tunnel.py, experiment_pareto.py,
tunnel_limit.py): the cases of the Table 1 reproduction and their parameter files, the runner
of a ROS case (scripts/run_experiment.py in a child process), the in-process episode and the
E_JF-unit study's trial; the Pareto sweeps' knobs and their episode; one episode of the
physical limit (tunnel_sim.limit). Each trial function takes plain arguments and returns plain
results, so it runs on a Ray worker (kac_tools.runs.sweep) as well as here.
"""
from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import numpy as np

from kac_tools.paths import ROOT

# ---------------------------------------------------------------- Table 1 (experiment_tunnel)

CASES = {  # case name -> controller kind
    "uncontrolled": "fixed",
    "threshold": "threshold",
    "pi": "pi",
    "controller1_nac": "nac_rls",
    "controller2_alternative": "kernel_ac_alternative",
    "controller3_main": "kernel_ac_main",
    "dqn": "dqn",
    "controller2_alternative_tuned": "kernel_ac_alternative",
    "controller3_main_tuned": "kernel_ac_main",
    "dqn_tuned": "dqn",
    "residual_beyond": "kernel_ac_residual",   # beyond the paper: config/tunnel_residual.yaml
}
PAPER_CASES = [name for name in CASES if not name.endswith(("_tuned", "_beyond"))]
CONFIG = ROOT / "src" / "kac_controller" / "config"


def params_file(name: str) -> Path:
    """The agent parameter file of a case: the paper's settings, or the tuned ones."""
    if name.endswith("_beyond"):
        return CONFIG / "tunnel_residual.yaml"
    return CONFIG / ("tunnel_tuned.yaml" if name.endswith("_tuned") else "tunnel.yaml")


PAPER_TABLE1 = {  # paper Table 1, last 500 steps, mean of 10 episodes
    "uncontrolled": dict(co_mean=24.48, co_std=2.23, co_max=29.71, co_min=19.78, energy_kwh=3750),
    "controller1_nac": dict(co_mean=24.34, co_std=0.95, co_max=27.42, co_min=21.87, energy_kwh=3617),
    "controller2_alternative": dict(co_mean=24.99, co_std=0.73, co_max=27.15, co_min=22.42, energy_kwh=3445),
    "controller3_main": dict(co_mean=25.03, co_std=0.59, co_max=25.45, co_min=23.54, energy_kwh=3428),
}


def ros_case(cmd: list[str], log_path: str) -> int:
    """One case: scripts/run_experiment.py in a child process, its output in ``log_path``;
    returns its exit code. Interrupted (the sweep stopped), it stops the child with SIGINT
    (run_experiment.py then stops its nodes) and waits for it."""
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        try:
            while True:          # a bounded wait, so that an interrupt is seen at once
                try:
                    return proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    pass
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=45)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def inprocess_episode(job) -> dict:
    """One tunnel episode in-process with the CO profiles; ``job`` = (case, controller kind,
    steps, seed, --set overrides)."""
    from kac_tools.runs.inprocess import params_file_values, run_episode
    name, kind, steps, seed, overrides = job
    values = {**params_file_values(params_file(name)), **overrides}
    ep = run_episode("tunnel", kind, steps, seed, values=values, with_profiles=True)
    ep.pop("controller", None)
    return ep


def settling_peak(job) -> float:
    """Controller 3 at the paper's settings with E_JF in ``unit`` kWh: the mean peak CO over
    the last 500 steps [ppm]; ``job`` = (unit, seed, steps)."""
    from kac_tools.runs.inprocess import params_file_values, run_episode
    unit, seed, steps = job
    values = {**params_file_values(CONFIG / "tunnel.yaml"), "profile.energy_unit_kwh": unit}
    ep = run_episode("tunnel", "kernel_ac_main", steps, seed, values=values)
    return float(np.mean(ep["co_peak"][-500:]))


def check_cases(cases, items) -> None:
    """Every case's parameters (its file and --set) as its agent would take them, refused
    before any case starts (a typo would otherwise surface per case, after start-up)."""
    from kac_controller import factory
    from kac_tools.runs.cli import parse_pairs
    from kac_tools.runs.inprocess import params_file_values
    overrides = parse_pairs(items, "--set")
    for name, kind in cases.items():
        try:
            factory.run_config(kind, "tunnel", {**params_file_values(params_file(name)), **overrides})
        except ValueError as exc:
            raise SystemExit(f"experiment_tunnel: case {name}: {exc}") from None


# ---------------------------------------------------------- Pareto sweeps (experiment_pareto)

# controller -> (kind, parameter file or None, knob parameter, knob values, extra values)
PARETO_SWEEPS = {
    "fixed": ("fixed", None, "baseline.n", [12, 14, 16, 18, 20, 24], {}),
    "threshold": ("threshold", None, "baseline.co_high", [24.0, 24.5, 25.0, 25.5], {}),
    "pi": ("pi", None, "baseline.setpoint", [23.5, 24.0, 24.5, 24.75, 25.0], {}),
    "kernel_ac_tuned": ("kernel_ac_main", "tunnel_tuned.yaml", "profile.co_ref",
                        [23.5, 24.5, 25.0], {}),
    "residual": ("kernel_ac_residual", "tunnel_residual.yaml", "base.setpoint",
                 [24.25, 24.5, 24.75, 25.0], {}),
}


def pareto_episode(job) -> tuple:
    """One episode of a Pareto sweep: ``job`` = (controller, knob value, traffic mode, seed,
    steps); returns (controller, knob value, mode, seed, the last 500 steps' metrics)."""
    name, knob_value, mode, seed, steps = job
    from kac_tools.reports.analysis import excess_metrics, tunnel_metrics
    from kac_tools.runs.inprocess import params_file_values, run_episode
    from tunnel_sim.config import TunnelConfig
    kind, pfile, knob, _, extra = PARETO_SWEEPS[name]
    values = params_file_values(CONFIG / pfile) if pfile else {}
    values.update(extra)
    values[knob] = knob_value
    if name == "threshold":
        values["baseline.co_low"] = knob_value - 0.5
    ep = run_episode("tunnel", kind, steps, seed, values=values,
                     plant_config=TunnelConfig(traffic_mode=mode))
    m = tunnel_metrics(ep)
    m.update(excess_metrics(ep))
    ctl = ep["controller"]
    if hasattr(ctl, "shield"):
        m["interventions"] = int(ctl.shield.interventions)
        m["intervention_rate"] = float(ctl.shield.intervention_rate)
    return name, knob_value, mode, seed, m


# ------------------------------------------------------------- the physical limit (tunnel_limit)

def limit_trial(what: str, mode: str, seed: int, value, steps: int, horizon: int,
                excess_weight: float = 0.5) -> dict:
    """One episode's metrics: ``what`` is "all_fans", "foresight" or "causal" (``value``: the
    price of a minute above 25 ppm, ``excess_weight`` that of each ppm above it as a share of
    it; "causal" searches without foresight) or "cap" (``value``: the ppm allowed above the
    episode's all-fans CO max)."""
    from tunnel_sim import limit
    from tunnel_sim.config import TunnelConfig
    cfg = TunnelConfig(traffic_mode=mode)
    if what == "all_fans":
        return limit.all_fans_episode(cfg, seed, steps).metrics()
    if what in ("foresight", "causal"):
        traj, _ = limit.foresight_episode(cfg, seed, value, steps=steps, horizon=horizon,
                                          excess_weight=excess_weight,
                                          forecast="perfect" if what == "foresight" else
                                          "persistence")
        return traj.metrics()
    floor = limit.all_fans_episode(cfg, seed, steps).metrics()["co_max"]
    traj, _ = limit.foresight_episode(cfg, seed, 30.0, steps=steps, horizon=horizon,
                                      co_ref=floor + value, excess_weight=10.0)
    m = traj.metrics()
    m["cap_ppm"] = floor + value
    return m
