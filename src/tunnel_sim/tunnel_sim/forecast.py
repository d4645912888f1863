"""A causal traffic forecast from the time of day: what a deployed controller could know.

Pure Python/numpy (no rclpy). Everything here is estimated from counts a controller has seen
(earlier steps of the same run, or a CSV of other days): the generator's expected values
(``traffic.profile_factor``) are never read.

* :class:`DailyProfile`: the mean count per step of each vehicle class by time of day, in bins
  of ``bin_min`` minutes, read between bin centres by periodic linear interpolation. A bin no
  count has fallen into yet reads the mean of all counts seen.
* :class:`ProfileForecast`: the profile scaled by the present level. The level is the log
  ratio of the step's total count to the profile's value, low-passed over ``smooth_min``
  minutes (an exponential filter); at lead j it decays as exp(-j / level_tau_min) towards the
  profile. Speeds are held at the last step's (a congestion is not foreseen). The profile is
  updated after the level, so each step's ratio is an innovation.
* :func:`forecast_error`: its error against the counts the traffic then produced, beside
  persistence (the last step's counts held).

Times: a step's counts are filed at the minute of day of the step's midpoint (the plant's
``minute_of_day`` is that of the step's end).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import TunnelConfig
from .traffic import CountTable, TrafficSource

MINUTES_PER_DAY = 1440.0


class DailyProfile:
    """Mean count per step and class by time of day (bins of ``bin_min`` minutes)."""

    def __init__(self, bin_min: float = 15.0):
        if not (0.0 < bin_min <= MINUTES_PER_DAY) or MINUTES_PER_DAY % bin_min:
            raise ValueError(f"bin_min={bin_min!r}: must divide 1440 minutes")
        self.bin_min = float(bin_min)
        self.nbins = int(round(MINUTES_PER_DAY / bin_min))
        self.sums = np.zeros((self.nbins, 3))
        self.n = np.zeros(self.nbins)

    def add(self, minute_of_day: float, counts) -> None:
        """File one step's counts (3,) at ``minute_of_day`` [min]."""
        b = int(math.floor((minute_of_day % MINUTES_PER_DAY) / self.bin_min)) % self.nbins
        self.sums[b] += np.asarray(counts, dtype=float)
        self.n[b] += 1.0

    def add_table(self, table: CountTable, start_minute: float, step_s: float) -> None:
        """File every row of a count table (other days): row k's midpoint is
        ``start_minute + (k + 0.5) step_s / 60``."""
        minutes = start_minute + (np.arange(len(table.counts)) + 0.5) * step_s / 60.0
        b = (np.floor((minutes % MINUTES_PER_DAY) / self.bin_min).astype(int)) % self.nbins
        np.add.at(self.sums, b, table.counts)
        np.add.at(self.n, b, 1.0)

    def means(self) -> np.ndarray:
        """(nbins, 3) mean count per step; empty bins read the mean over all counts seen."""
        total = self.n.sum()
        fill = self.sums.sum(axis=0) / total if total else np.zeros(3)
        out = np.empty_like(self.sums)
        seen = self.n > 0
        out[seen] = self.sums[seen] / self.n[seen, None]
        out[~seen] = fill
        return out

    def value(self, minute_of_day) -> np.ndarray:
        """Interpolated mean counts per step at ``minute_of_day`` (scalar -> (3,), array (m,)
        -> (m, 3)), periodic over the day."""
        m = self.means()
        x = np.mod(np.asarray(minute_of_day, dtype=float), MINUTES_PER_DAY) / self.bin_min - 0.5
        i0 = np.floor(x).astype(int)
        w = (x - i0)[..., None]
        return (1.0 - w) * m[i0 % self.nbins] + w * m[(i0 + 1) % self.nbins]


@dataclass(frozen=True)
class ForecastSettings:
    bin_min: float = 15.0          # profile bin [min]
    smooth_min: float = 0.0        # low-pass of the level's log ratio [min] (0: none)
    level_tau_min: float = 30.0    # decay of the level towards the profile with lead [min]


class ProfileForecast:
    """Daily profile x decaying present level; see the module docstring."""

    def __init__(self, settings: ForecastSettings = ForecastSettings(),
                 prior: DailyProfile | None = None):
        self.s = settings
        self.profile = DailyProfile(settings.bin_min)
        if prior is not None:
            if prior.nbins != self.profile.nbins:
                raise ValueError("prior profile has another bin width")
            self.profile.sums += prior.sums
            self.profile.n += prior.n
        self.level = 0.0
        self.speeds = None
        self.steps_seen = 0

    def observe(self, minute_mid: float, counts, speeds) -> None:
        """One step's counts (3,) and speeds (3,) [m/s], filed at its midpoint minute."""
        counts = np.asarray(counts, dtype=float)
        if self.profile.n.sum() > 0:
            ref = float(self.profile.value(minute_mid).sum())
            tot = float(counts.sum())
            r = math.log(max(tot, 0.5) / max(ref, 0.5))
            a = 1.0 if self.s.smooth_min <= 0 else 1.0 - math.exp(-1.0 / self.s.smooth_min)
            self.level += a * (r - self.level)
        self.profile.add(minute_mid, counts)
        self.speeds = np.asarray(speeds, dtype=float).copy()
        self.steps_seen += 1

    def predict(self, minute_mid_next: float, horizon: int, step_min: float = 1.0):
        """Counts (horizon, 3) and speeds (horizon, 3) for the next ``horizon`` steps, the
        first with its midpoint at ``minute_mid_next``."""
        if self.speeds is None:
            raise ValueError("predict needs at least one observed step")
        j = np.arange(horizon)
        prof = self.profile.value(minute_mid_next + j * step_min)
        scale = np.exp(self.level * np.exp(-(j + 1) * step_min / self.s.level_tau_min))
        return prof * scale[:, None], np.tile(self.speeds, (horizon, 1))


def persistence_predict(counts, speeds, horizon: int):
    """The last step's counts and speeds held for ``horizon`` steps."""
    return (np.tile(np.asarray(counts, float), (horizon, 1)),
            np.tile(np.asarray(speeds, float), (horizon, 1)))


def midpoint_minute(cfg: TunnelConfig, step: int) -> float:
    """Minute of day of step ``step``'s midpoint (step 1 covers plant time [0, T])."""
    t0 = cfg.start_hour * 60.0
    return (t0 + (step - 0.5) * cfg.plant_seconds_per_step / 60.0) % MINUTES_PER_DAY


def forecast_error(cfg: TunnelConfig, seed: int, settings: ForecastSettings = ForecastSettings(),
                   steps: int = 5000, window: int = 500, leads=(1, 5, 10),
                   prior: DailyProfile | None = None) -> dict:
    """Mean absolute error of the total count per step at each lead over the scored window
    (the last ``window`` steps), relative to the window's mean count, for the profile forecast
    and for persistence: ``{"profile": {lead: err}, "persistence": {lead: err}}``."""
    tr = TrafficSource(cfg, seed)
    fc = ProfileForecast(settings, prior)
    h = max(leads)
    totals = np.zeros(steps + h)
    preds = {lead: np.full(steps + h, np.nan) for lead in leads}
    pers = {lead: np.full(steps + h, np.nan) for lead in leads}
    step_min = cfg.plant_seconds_per_step / 60.0
    for k in range(1, steps + h + 1):
        counts, speeds = tr.next()
        totals[k - 1] = counts.sum()
        fc.observe(midpoint_minute(cfg, k), counts, speeds)
        if k < steps:
            c, _ = fc.predict(midpoint_minute(cfg, k + 1), h, step_min)
            for lead in leads:
                preds[lead][k - 1 + lead] = c[lead - 1].sum()
                pers[lead][k - 1 + lead] = totals[k - 1]
    w = slice(steps - window, steps)
    mean = totals[w].mean()
    return {"profile": {lead: float(np.nanmean(np.abs(preds[lead][w] - totals[w])) / mean)
                        for lead in leads},
            "persistence": {lead: float(np.nanmean(np.abs(pers[lead][w] - totals[w])) / mean)
                            for lead in leads}}
