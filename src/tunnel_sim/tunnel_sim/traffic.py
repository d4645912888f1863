"""Traffic through the tube: seeded synthetic generator and a loader for real counts.

Vehicle classes are fixed: ``VEHICLE_CLASSES = ("car", "bus", "truck")``.

Per control step the source yields, per class, the number of vehicles that entered the tube in
the step (a float: expected values in smooth mode, integers otherwise) and their mean speed
[m/s].

Modes
-----
smooth     expected counts of the daily/weekly profile x slow log-normal AR(1) noise, free-flow
           speeds, no congestion. Reproduces Table 1's uncontrolled row (docs/tunnel_plant.md).
realistic  Poisson counts around the same profile x noise, plus congestion episodes (onset rate
           proportional to load^2, 10-30 km/h, entering flow reduced) that raise CO sharply.
csv        counts from a CSV file (``load_counts_csv``), cycled if the episode is longer.

CSV format
----------
UTF-8 text, ``#`` comment lines and blank lines ignored, one header line, comma separated::

    step,car,bus,truck[,car_speed_kmh,bus_speed_kmh,truck_speed_kmh]
    0,14,1,3
    1,12,0,4,...

``step``: consecutive integers starting at 0, one row per control step (the interval between rows
is the plant's ``plant_seconds_per_step``); counts: non-negative integers (vehicles entering the
tube in the step, at most ``MAX_COUNT_PER_STEP``); optional speeds: all three or none, in (0, 150] km/h (default: the free-flow
speeds of the config). A bad file raises ``TrafficCSVError`` naming the file, the line and the
reason.
"""
from __future__ import annotations

import copy
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

# Upper bound of a CSV count (vehicles of one class entering in one step). A lane carries at
# most about 2,400 vehicles an hour, so no tube reaches this at any step length the plant
# allows; it keeps counts far inside the state message's uint32 vehicle_count.
MAX_COUNT_PER_STEP = 100_000

from .config import TunnelConfig

VEHICLE_CLASSES = ("car", "bus", "truck")
KMH = 1.0 / 3.6

# Hourly traffic relative to the mean hour (24 values, hour h covers [h, h+1)). Two values are
# sourced (Korean 2017 national road statistics): 0.118 at 03-04 h and 1.764 at 17-18 h. The
# others are a typical weekday expressway shape [choice], scaled so the mean is exactly 1.
_HOURLY_RAW = np.array([
    0.45, 0.30, 0.18, 0.118, 0.15, 0.35, 0.75, 1.15, 1.35, 1.30, 1.25, 1.25,
    1.22, 1.28, 1.35, 1.45, 1.60, 1.764, 1.62, 1.35, 1.10, 0.90, 0.75, 0.60])


def _normalise_hourly(raw: np.ndarray) -> np.ndarray:
    fixed = np.zeros(24, bool)
    fixed[[3, 17]] = True
    free_sum = 24.0 - raw[fixed].sum()
    out = raw.copy()
    out[~fixed] *= free_sum / raw[~fixed].sum()
    return out


HOURLY_SHAPE = _normalise_hourly(_HOURLY_RAW)
# Day factors relative to the mean day [src]: Fri 1.06, Sat 1.10, Sun 0.95; Mon-Thu share the
# rest so that the week averages 1.
WEEKDAY_FACTOR = np.array([0.9725, 0.9725, 0.9725, 0.9725, 1.06, 1.10, 0.95])


def profile_factor(t_week_h: np.ndarray) -> np.ndarray:
    """Traffic relative to the weekly mean at hour-of-week ``t_week_h`` (array, hours).

    Piecewise linear between hour centres (periodic), times the weekday factor.
    """
    t = np.mod(t_week_h, 168.0)
    h = np.mod(t, 24.0)
    x = h - 0.5
    i0 = np.floor(x).astype(int)
    w = x - i0
    hourly = (1.0 - w) * HOURLY_SHAPE[i0 % 24] + w * HOURLY_SHAPE[(i0 + 1) % 24]
    day = (t // 24.0).astype(int) % 7
    return hourly * WEEKDAY_FACTOR[day]


class TrafficCSVError(ValueError):
    """A traffic CSV file was refused; the message names file, line and reason."""


@dataclass(frozen=True)
class CountTable:
    counts: np.ndarray     # (steps, 3) vehicles per step and class
    speeds: np.ndarray     # (steps, 3) m/s, NaN where the file gives none
    path: str


def load_counts_csv(path: str | Path) -> CountTable:
    """Load per-step counts by class from a CSV file (format in the module docstring)."""
    path = str(path)
    try:
        fh = open(path, newline="", encoding="utf-8")
    except OSError as e:
        raise TrafficCSVError(f"{path}:0: cannot open ({e.strerror})") from None
    counts, speeds = [], []
    header = None
    speed_cols = ("car_speed_kmh", "bus_speed_kmh", "truck_speed_kmh")
    with fh:
        try:
            lines = list(enumerate(fh, start=1))
        except UnicodeDecodeError as e:
            raise TrafficCSVError(f"{path}:0: not UTF-8 text ({e.reason})") from None
        for lineno, raw in lines:
            s = raw.strip()
            if not s or s.startswith("#"):
                continue
            row = [c.strip() for c in next(csv.reader([s]))]
            if header is None:
                header = row
                missing = [c for c in ("step",) + VEHICLE_CLASSES if c not in header]
                if missing:
                    raise TrafficCSVError(f"{path}:{lineno}: header lacks column(s) "
                                          f"{missing} (need step,car,bus,truck)")
                unknown = [c for c in header if c not in ("step",) + VEHICLE_CLASSES
                           + speed_cols]
                if unknown:
                    raise TrafficCSVError(f"{path}:{lineno}: unknown column(s) {unknown}")
                if len(set(header)) != len(header):
                    raise TrafficCSVError(f"{path}:{lineno}: duplicate column name")
                has_sp = [c in header for c in speed_cols]
                if any(has_sp) and not all(has_sp):
                    raise TrafficCSVError(f"{path}:{lineno}: give all three speed columns "
                                          f"{list(speed_cols)} or none")
                idx = {c: header.index(c) for c in header}
                with_speed = all(has_sp)
                continue
            if len(row) != len(header):
                raise TrafficCSVError(f"{path}:{lineno}: {len(row)} fields, header has "
                                      f"{len(header)}")
            try:
                step = int(row[idx["step"]])
            except ValueError:
                raise TrafficCSVError(f"{path}:{lineno}: step {row[idx['step']]!r} is not an "
                                      f"integer") from None
            if step != len(counts):
                raise TrafficCSVError(f"{path}:{lineno}: step {step}, expected {len(counts)} "
                                      f"(consecutive from 0)")
            c = []
            for k in VEHICLE_CLASSES:
                v = row[idx[k]]
                try:
                    n = int(v)
                except ValueError:
                    raise TrafficCSVError(f"{path}:{lineno}: {k} count {v!r} is not an "
                                          f"integer") from None
                if n < 0:
                    raise TrafficCSVError(f"{path}:{lineno}: {k} count {n} is negative")
                if n > MAX_COUNT_PER_STEP:
                    raise TrafficCSVError(f"{path}:{lineno}: {k} count {n} is above "
                                          f"{MAX_COUNT_PER_STEP:,} vehicles per step")
                c.append(n)
            sp = [math.nan] * 3
            if with_speed:
                for j, k in enumerate(speed_cols):
                    v = row[idx[k]]
                    try:
                        x = float(v)
                    except ValueError:
                        raise TrafficCSVError(f"{path}:{lineno}: {k} {v!r} is not a number") \
                            from None
                    if not (0.0 < x <= 150.0):
                        raise TrafficCSVError(f"{path}:{lineno}: {k} {x} outside (0, 150]")
                    sp[j] = x * KMH
            counts.append(c)
            speeds.append(sp)
    if header is None:
        raise TrafficCSVError(f"{path}:0: empty file (no header)")
    if not counts:
        raise TrafficCSVError(f"{path}:0: no data rows")
    return CountTable(np.asarray(counts, float), np.asarray(speeds, float), path)


class TrafficSource:
    """Per-step vehicle counts and speeds, deterministic for a seed.

    Values are generated in chunks (vectorised) and read one step at a time by ``next()``,
    which returns views into internal arrays (copy them to keep them).
    """

    CHUNK = 1024

    def __init__(self, cfg: TunnelConfig, seed: int, table: CountTable | None = None):
        self.cfg = cfg
        self.T = cfg.plant_seconds_per_step
        self.shares = np.array([cfg.share_car, cfg.share_bus, cfg.share_truck])
        self.v_free = np.array([cfg.speed_car_kmh, cfg.speed_bus_kmh, cfg.speed_truck_kmh]) * KMH
        self.mean_per_step = cfg.traffic_mean_veh_h * self.T / 3600.0
        self.table = table
        if cfg.traffic_mode == "csv" and table is None:
            self.table = load_counts_csv(cfg.traffic_csv)
        self.reset(seed)

    def clone(self) -> "TrafficSource":
        """A copy with its own random generator; the chunk arrays (replaced, never changed in
        place) are shared."""
        t = copy.copy(self)
        t.rng = copy.deepcopy(self.rng)
        return t

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7AFF1C]))
        self.step_index = 0
        self._chunk_start = 0
        self.chunk_id = 0
        # AR state drawn from its stationary distribution; lfilter's zi = phi * x_{-1}
        phi = math.exp(-self.T / self.cfg.traffic_noise_tau_s)
        self._ar_zi = np.array([phi * self.rng.normal(0.0, self.cfg.traffic_noise_sigma)])
        self._cong_until = -1           # last step (inclusive) of the current congestion
        self._cong_speed = 0.0
        self._fill(0)

    # ---------------------------------------------------------------------------------
    def _fill(self, k0: int) -> None:
        cfg, n = self.cfg, self.CHUNK
        k = np.arange(k0, k0 + n)
        counts = np.empty((n, 3))
        speeds = np.empty((n, 3))
        if cfg.traffic_mode == "csv":
            tab = self.table
            rows = k % len(tab.counts)
            counts[:] = tab.counts[rows]
            sp = tab.speeds[rows]
            speeds[:] = np.where(np.isnan(sp), self.v_free[None, :], sp)
            self.load = np.ones(n)
        else:
            t_mid_h = cfg.start_weekday * 24.0 + cfg.start_hour + (k + 0.5) * self.T / 3600.0
            load = profile_factor(t_mid_h)
            sig = cfg.traffic_noise_sigma
            phi = math.exp(-self.T / cfg.traffic_noise_tau_s)
            eps = self.rng.standard_normal(n) * sig * math.sqrt(1.0 - phi * phi)
            # x_k = phi x_{k-1} + eps_k
            x, self._ar_zi = lfilter([1.0], [1.0, -phi], eps, zi=self._ar_zi)
            noise = np.exp(x - 0.5 * sig * sig)
            lam = self.mean_per_step * load * noise
            speeds[:] = self.v_free[None, :]
            if cfg.traffic_mode == "smooth":
                counts[:] = lam[:, None] * self.shares[None, :]
            else:
                flow_fac = np.ones(n)
                p = cfg.congestion_rate_per_day * load ** 2 * self.T / 86400.0
                onset = self.rng.random(n) < p
                dur = self.rng.uniform(cfg.congestion_min_s, cfg.congestion_max_s, n)
                vcg = self.rng.uniform(cfg.congestion_speed_min_kmh,
                                       cfg.congestion_speed_max_kmh, n) * KMH
                j = 0
                while j < n:
                    kk = k0 + j
                    if kk <= self._cong_until:
                        end = min(n, self._cong_until - k0 + 1)
                        speeds[j:end] = np.minimum(self._cong_speed, self.v_free)[None, :]
                        flow_fac[j:end] = cfg.congestion_flow_factor
                        j = end
                        continue
                    if onset[j]:
                        self._cong_until = kk + max(1, int(round(dur[j] / self.T))) - 1
                        self._cong_speed = vcg[j]
                        continue
                    j += 1
                counts[:] = self.rng.poisson(lam[:, None] * self.shares[None, :]
                                             * flow_fac[:, None])
            self.load = load
        self._counts, self._speeds = counts, speeds
        self._chunk_start = k0
        self.chunk_id += 1

    def next(self) -> tuple[np.ndarray, np.ndarray]:
        """Counts (3,) and speeds (3,) [m/s] for the next step (views; copy to keep)."""
        j = self.step_index - self._chunk_start
        if j >= self.CHUNK:
            self._fill(self.step_index)
            j = 0
        self.step_index += 1
        return self._counts[j], self._speeds[j]

    def last(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the counts and speeds the last :meth:`next` returned."""
        row = self.step_index - 1 - self._chunk_start
        if row < 0:
            raise ValueError("no traffic step taken yet")
        return self._counts[row].copy(), self._speeds[row].copy()
