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
``minute_of_day``                  plant clock [min since 00:00] (only PIController with
                                   ``tod_lead_min > 0`` reads it)
=================================  ==========================================================

The action is ``Action(applied=array([n]), sample=array([n]))`` with ``n`` a whole number of fans
in ``[n_min, n_max]`` (``applied == sample``). Tuning and results: docs/tunnel_plant.md
(scripts/tune_baselines.py).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from kac_ros_common.schema import Validated, setting

from .interface import Action, Observation, StepInfo

CO_KEY = "co_peak_ppm"
SOURCE_KEY = "pollutant_source_total_ppm_s"
RUNNING_KEY = "fans_running"
VELOCITY_KEY = "air_velocity_m_s"


def _action(n: int) -> Action:
    a = np.array([float(n)])
    return Action(applied=a, sample=a.copy())


def _check_range(name: str, v: float, lo: float, hi: float) -> None:
    """Cross-field range (bounds given by other fields), beyond the declared ones."""
    if not (lo <= v <= hi) or (isinstance(v, float) and math.isnan(v)):
        raise ValueError(f"{name}={v!r}: out of range, valid range [{lo}, {hi}]")


def _config(cls, config, overrides):
    """``config`` (or the defaults) with keyword ``overrides``: the controllers take either."""
    base = config if config is not None else cls()
    return dataclasses.replace(base, **overrides) if overrides else base


@dataclass(frozen=True)
class FixedConfig(Validated):
    n: int = setting(15, "fan count run at every step (the paper's uncontrolled case: 15)",
                     unit="fans", min=0, max=1000)
    n_max: int = setting(32, "fans installed", unit="fans", min=0, max=1000)

    def _extra_checks(self) -> None:
        _check_range("n", self.n, 0, self.n_max)


@dataclass(frozen=True)
class ThresholdConfig(Validated):
    co_high: float = setting(25.0, "CO above which the count rises", unit="ppm",
                             min=-1e9, max=1e9)
    co_low: float = setting(24.5, "CO below which the count falls", unit="ppm",
                            min=-1e9, max=1e9)
    step_up: int = setting(2, "fans added per rise", unit="fans", min=1, max=1000)
    step_down: int = setting(1, "fans removed per fall", unit="fans", min=1, max=1000)
    dwell_up: int = setting(3, "steps between two rises", unit="steps", min=1, max=10**6)
    dwell_down: int = setting(1, "steps between two falls", unit="steps", min=1, max=10**6)
    n_min: int = setting(0, "fewest fans", unit="fans", min=0, max=1000)
    n_max: int = setting(32, "most fans (installed)", unit="fans", min=0, max=1000)
    n_init: int = setting(15, "fans at the start of an episode", unit="fans", min=0, max=1000)

    def _extra_checks(self) -> None:
        _check_range("co_low", self.co_low, -1e9, self.co_high)
        _check_range("step_up", self.step_up, 1, self.n_max)
        _check_range("step_down", self.step_down, 1, self.n_max)
        _check_range("n_min", self.n_min, 0, self.n_max)
        _check_range("n_init", self.n_init, self.n_min, self.n_max)


@dataclass(frozen=True)
class PIConfig(Validated):
    setpoint: float = setting(24.75, "peak-CO setpoint", unit="ppm", min=0.0, max=1e6)
    kp: float = setting(4.5, "proportional gain", unit="fans/ppm", min=0.0, max=1e6)
    ki: float = setting(0.35, "integral gain per step", unit="fans/(ppm step)", min=0.0,
                        max=1e6)
    k_ff: float = setting(30.0, "feed-forward gain on the relative traffic source (0: off)",
                          unit="fans", min=-1e6, max=1e6)
    source_ref: float = setting(2.635, "traffic source at which the feed-forward is zero",
                                unit="ppm/s", min=1e-12, max=1e12)
    n_bias: float = setting(15.0, "output at zero error and nominal source", unit="fans",
                            min=0.0, max=1000.0)
    n_min: int = setting(0, "fewest fans", unit="fans", min=0, max=1000)
    n_max: int = setting(32, "most fans (installed)", unit="fans", min=0, max=1000)
    q_hyst: float = setting(0.3, "quantisation hysteresis: the count changes when the output "
                            "is more than 0.5 + q_hyst away", unit="fans", min=0.0, max=10.0)
    max_delta: Optional[int] = setting(None, "largest change of the count per step (None: "
                                       "n_max)", unit="fans", min=1, max=1000)
    ff_filter_steps: float = setting(0.0, "time constant of the feed-forward low-pass (0: "
                                     "none)", unit="steps", min=0.0, max=1e6)
    tod_lead_min: float = setting(0.0, "time-of-day feed-forward: the source fed forward is "
                                  "the present one times the daily profile's ratio this many "
                                  "minutes ahead (0: off)", unit="min", min=0.0, max=720.0)
    tod_bin_min: float = setting(30.0, "bin of the daily source profile learned online for the "
                                 "time-of-day feed-forward (must divide 1440)", unit="min",
                                 min=1.0, max=1440.0)

    def _extra_checks(self) -> None:
        _check_range("n_min", self.n_min, 0, self.n_max)
        _check_range("n_bias", self.n_bias, self.n_min, self.n_max)
        if self.max_delta is not None:
            _check_range("max_delta", self.max_delta, 1, self.n_max if self.n_max > 0 else 1)
        if 1440.0 % self.tod_bin_min:
            raise ValueError(f"tod_bin_min={self.tod_bin_min!r}: must divide 1440 minutes")


class DailySourceProfile:
    """Mean traffic source by time of day, learned online from the states seen (bins of
    ``bin_min`` minutes, periodic linear interpolation between bin centres; NaN where a bin
    with weight in the interpolation is not seen yet)."""

    def __init__(self, bin_min: float):
        self.bin_min = float(bin_min)
        self.nbins = int(round(1440.0 / bin_min))
        self.sums = np.zeros(self.nbins)
        self.n = np.zeros(self.nbins)

    def add(self, minute: float, source: float) -> None:
        b = int(math.floor((minute % 1440.0) / self.bin_min)) % self.nbins
        self.sums[b] += source
        self.n[b] += 1.0

    def value(self, minute: float) -> float:
        x = (minute % 1440.0) / self.bin_min - 0.5
        i0 = math.floor(x)
        w = x - i0
        i0, i1 = i0 % self.nbins, (i0 + 1) % self.nbins
        if self.n[i0] == 0 or (w > 0.0 and self.n[i1] == 0):
            return math.nan
        v = (1.0 - w) * self.sums[i0] / self.n[i0]
        return v + w * self.sums[i1] / self.n[i1] if w > 0.0 else v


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

    def __init__(self, config: FixedConfig | None = None, **overrides):
        if isinstance(config, int):           # FixedFans(7): the count
            config, overrides = None, {"n": config, **overrides}
        self.config = _config(FixedConfig, config, overrides)
        self.n, self.n_max = self.config.n, self.config.n_max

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

    def __init__(self, config: ThresholdConfig | None = None, **overrides):
        c = self.config = _config(ThresholdConfig, config, overrides)
        self.co_high, self.co_low = c.co_high, c.co_low
        self.step_up, self.step_down = c.step_up, c.step_down
        self.dwell_up, self.dwell_down = c.dwell_up, c.dwell_down
        self.n_min, self.n_max, self.n_init = c.n_min, c.n_max, c.n_init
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
    * Time-of-day feed-forward (``tod_lead_min`` > 0): the controller learns the daily profile
      P of the raw source by ``minute_of_day`` from the states it has seen (causal, bins of
      ``tod_bin_min``) and feeds forward S * P(t + lead) / P(t), the source expected
      ``tod_lead_min`` minutes ahead (the fans need 5-8 minutes to move the peak CO); while
      either bin is unseen the ratio is 1. Off by default.

    Defaults: tuned on the default (smooth) plant by scripts/tune_baselines.py (grid round 2,
    docs/tunnel_plant.md): 24.88 / 0.48 / 26.76 / 23.89 ppm (mean/std/max/min), 3669 kWh over
    the last 500 of 5000 steps, seeds 1..10.
    """

    name = "pi"

    def __init__(self, config: PIConfig | None = None, **overrides):
        c = self.config = _config(PIConfig, config, overrides)
        self.setpoint, self.kp, self.ki, self.k_ff = c.setpoint, c.kp, c.ki, c.k_ff
        self.source_ref, self.n_bias = c.source_ref, c.n_bias
        self.n_min, self.n_max, self.q_hyst = c.n_min, c.n_max, c.q_hyst
        self.max_delta = c.max_delta if c.max_delta is not None else max(1, c.n_max)
        self.ff_alpha = 1.0 / (1.0 + c.ff_filter_steps)
        self.tod_lead = c.tod_lead_min
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.integral = 0.0
        self.n = int(round(self.n_bias))
        self.v = float(self.n_bias)
        self.s_filt = None
        self.profile = DailySourceProfile(self.config.tod_bin_min)

    def _time_of_day_ratio(self, observation: Observation, s: float) -> float:
        """P(t + lead) / P(t) of the learned daily source profile (1 while unknown); files the
        present source into the profile."""
        minute = _signal(observation, "minute_of_day")
        self.profile.add(minute, s)
        now, ahead = self.profile.value(minute), self.profile.value(minute + self.tod_lead)
        if not (math.isfinite(now) and math.isfinite(ahead)) or now <= 0.0:
            return 1.0
        return ahead / now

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
                ratio = self._time_of_day_ratio(observation, s) if self.tod_lead > 0 else 1.0
                ff = self.k_ff * (self.s_filt * ratio / self.source_ref - 1.0)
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
