"""Classical tunnel-ventilation baselines behind the Controller interface (no learning).

They act on raw measurements in ``Observation.signals`` (``Observation.state`` is ignored).
Signal keys a task profile must provide:

=================================  ==========================================================
``co_peak_ppm``                    peak CO along the tube at this step [ppm] (all baselines
                                   except FixedFans)
``pollutant_source_total_ppm_s``   traffic CO source of the step, SUM over all cells of the
                                   per-cell source [ppm/s] (tunnel_sim: 66 cells by default;
                                   ``tunnel_sim.plant.result_signals`` computes it). Only
                                   PIController with ``k_ff != 0`` reads it.
``fans_running``                   fans actually running in the step [-] (optional; PI uses it
                                   for anti-windup tracking when the allocator's minimum on/off
                                   times hold the count away from the command)
``air_velocity_m_s``               air velocity [m/s] (optional, not used by the defaults)
=================================  ==========================================================

The action is ``Action(applied=array([n]), sample=array([n]))`` with ``n`` a whole number of fans
in ``[n_min, n_max]`` (``applied == sample``). Tuning and results: docs/tunnel_plant.md
(scripts/tune_baselines.py).
"""
from __future__ import annotations

import math

import numpy as np

from .interface import Action, Observation, StepInfo

CO_KEY = "co_peak_ppm"
SOURCE_KEY = "pollutant_source_total_ppm_s"
RUNNING_KEY = "fans_running"
VELOCITY_KEY = "air_velocity_m_s"


def _action(n: int) -> Action:
    a = np.array([float(n)])
    return Action(applied=a, sample=a.copy())


def _check_range(name: str, v: float, lo: float, hi: float) -> None:
    if not (lo <= v <= hi) or (isinstance(v, float) and math.isnan(v)):
        raise ValueError(f"{name}={v!r}: out of range, valid range [{lo}, {hi}]")


def _signal(obs: Observation, key: str) -> float:
    try:
        v = float(obs.signals[key])
    except KeyError:
        raise KeyError(f"observation.signals lacks {key!r} (keys: {sorted(obs.signals)})") \
            from None
    return v


class FixedFans:
    """Always the same fan count (the paper's 'uncontrolled' case: 15 of 32)."""

    name = "fixed"

    def __init__(self, n: int = 15, n_max: int = 32):
        _check_range("n", n, 0, n_max)
        self.n = int(n)
        self.n_max = int(n_max)

    def act(self, observation: Observation) -> Action:
        return _action(self.n)

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        return StepInfo()

    def reset(self, seed: int | None = None) -> None:
        pass


class ThresholdController:
    """Step control with hysteresis on peak CO (what tunnel PLCs do).

    If CO > co_high the count rises by ``step_up`` (at most once per ``dwell_up`` steps); if
    CO < co_low it falls by ``step_down`` (at most once per ``dwell_down`` steps); in between
    (the hysteresis band) it holds. Clipped to [n_min, n_max]; starts at ``n_init``.

    Defaults: tuned on the default (smooth) plant by scripts/tune_baselines.py (grid round 2,
    docs/tunnel_plant.md): 25.09 / 1.08 / 28.25 / 22.65 ppm, 3491 kWh (seeds 1..10).
    """

    name = "threshold"

    def __init__(self, co_high: float = 25.0, co_low: float = 24.5, step_up: int = 2,
                 step_down: int = 1, dwell_up: int = 3, dwell_down: int = 1, n_min: int = 0,
                 n_max: int = 32, n_init: int = 15):
        _check_range("co_high", co_high, -1e9, 1e9)
        _check_range("co_low", co_low, -1e9, co_high)
        _check_range("step_up", step_up, 1, n_max)
        _check_range("step_down", step_down, 1, n_max)
        _check_range("dwell_up", dwell_up, 1, 10 ** 6)
        _check_range("dwell_down", dwell_down, 1, 10 ** 6)
        _check_range("n_min", n_min, 0, n_max)
        _check_range("n_init", n_init, n_min, n_max)
        self.co_high, self.co_low = float(co_high), float(co_low)
        self.step_up, self.step_down = int(step_up), int(step_down)
        self.dwell_up, self.dwell_down = int(dwell_up), int(dwell_down)
        self.n_min, self.n_max, self.n_init = int(n_min), int(n_max), int(n_init)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.n = self.n_init
        self.since_change = 10 ** 9

    def act(self, observation: Observation) -> Action:
        co = _signal(observation, CO_KEY)
        self.since_change += 1
        if math.isfinite(co):
            if co > self.co_high and self.since_change >= self.dwell_up and self.n < self.n_max:
                self.n = min(self.n + self.step_up, self.n_max)
                self.since_change = 0
            elif co < self.co_low and self.since_change >= self.dwell_down \
                    and self.n > self.n_min:
                self.n = max(self.n - self.step_down, self.n_min)
                self.since_change = 0
        return _action(self.n)

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        return StepInfo()


class PIController:
    """PI on peak CO with anti-windup, integer quantisation and optional source feed-forward.

    Continuous output (fans)::

        e = co - setpoint
        v = n_bias + k_ff * (S / source_ref - 1) + kp * e + I,     I += ki * e  (per step)

    * Anti-windup: the integrator only integrates when that does not push a saturated output
      (or a count the allocator could not apply) further into saturation (conditional
      integration), and it is clamped so that ``n_bias + I`` stays in [n_min, n_max]; it is
      therefore bounded whatever the error.
    * Quantisation: the applied count is the nearest integer of ``v`` clipped to
      [n_min, n_max], with a quantisation hysteresis ``q_hyst`` (the count changes only when
      ``|v - n_prev| > 0.5 + q_hyst``) and at most ``max_delta`` fans change per step.
    * Feed-forward: S is ``pollutant_source_total_ppm_s``; ``source_ref`` is its value at the
      traffic for which ``n_bias`` fans are right (default 2.635 ppm/s: the default plant, 66
      cells, at the weekly mean traffic of 1000 veh/h). ``ff_filter_steps`` > 0 low-passes S
      first (time constant in steps) — useful with Poisson traffic (realistic mode).

    Defaults: tuned on the default (smooth) plant by scripts/tune_baselines.py (grid round 2,
    docs/tunnel_plant.md): 24.88 / 0.48 / 26.76 / 23.89 ppm (mean/std/max/min), 3669 kWh over
    the last 500 of 5000 steps, seeds 1..10.
    """

    name = "pi"

    def __init__(self, setpoint: float = 24.75, kp: float = 4.5, ki: float = 0.35,
                 k_ff: float = 30.0, source_ref: float = 2.635, n_bias: float = 15.0,
                 n_min: int = 0, n_max: int = 32, q_hyst: float = 0.3,
                 max_delta: int | None = None, ff_filter_steps: float = 0.0):
        if max_delta is None:
            max_delta = max(1, n_max)
        _check_range("setpoint", setpoint, 0.0, 1e6)
        _check_range("kp", kp, 0.0, 1e6)
        _check_range("ki", ki, 0.0, 1e6)
        _check_range("k_ff", k_ff, -1e6, 1e6)
        _check_range("source_ref", source_ref, 1e-12, 1e12)
        _check_range("n_min", n_min, 0, n_max)
        _check_range("n_bias", n_bias, n_min, n_max)
        _check_range("q_hyst", q_hyst, 0.0, 10.0)
        _check_range("max_delta", max_delta, 1, n_max if n_max > 0 else 1)
        self.setpoint, self.kp, self.ki, self.k_ff = float(setpoint), float(kp), float(ki), \
            float(k_ff)
        self.source_ref, self.n_bias = float(source_ref), float(n_bias)
        self.n_min, self.n_max = int(n_min), int(n_max)
        self.q_hyst, self.max_delta = float(q_hyst), int(max_delta)
        _check_range("ff_filter_steps", ff_filter_steps, 0.0, 1e6)
        self.ff_alpha = 1.0 / (1.0 + float(ff_filter_steps))
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.integral = 0.0
        self.n = int(round(self.n_bias))
        self.v = float(self.n_bias)
        self.s_filt = None

    @property
    def integral_bounds(self) -> tuple[float, float]:
        return self.n_min - self.n_bias, self.n_max - self.n_bias

    def act(self, observation: Observation) -> Action:
        co = _signal(observation, CO_KEY)
        if not math.isfinite(co):
            return _action(self.n)
        e = co - self.setpoint
        ff = 0.0
        if self.k_ff != 0.0:
            s = _signal(observation, SOURCE_KEY)
            if math.isfinite(s):
                # first-order low-pass (ff_filter_steps = 0: none); Poisson counts make the
                # raw source noisy and the feed-forward would pass that noise to the fans
                self.s_filt = s if self.s_filt is None else \
                    self.s_filt + self.ff_alpha * (s - self.s_filt)
                ff = self.k_ff * (self.s_filt / self.source_ref - 1.0)
        # was the last count actually applied? (allocator locks may hold it elsewhere)
        running = observation.signals.get(RUNNING_KEY, None)
        held_low = running is not None and float(running) < self.n
        held_high = running is not None and float(running) > self.n
        base = self.n_bias + ff + self.kp * e
        i_new = self.integral + self.ki * e
        v_try = base + i_new
        saturating_up = e > 0 and (v_try > self.n_max or held_low)
        saturating_dn = e < 0 and (v_try < self.n_min or held_high)
        if not (saturating_up or saturating_dn):
            self.integral = i_new
        lo, hi = self.integral_bounds
        self.integral = min(max(self.integral, lo), hi)
        v = base + self.integral
        self.v = v
        n = self.n
        if abs(v - n) > 0.5 + self.q_hyst:
            n = int(round(v))
        n = max(self.n - self.max_delta, min(self.n + self.max_delta, n))
        self.n = max(self.n_min, min(self.n_max, n))
        return _action(self.n)

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        return StepInfo()
