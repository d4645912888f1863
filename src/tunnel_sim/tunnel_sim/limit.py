"""The physical limit of the tunnel plant: what a controller that knows the future could do.

Beyond the paper. This is a *reference*, not a controller anyone could deploy: it searches fan
counts on copies of the plant itself, so it knows the future traffic, the future natural
ventilation pressure and the exact plant. Pure Python/numpy (no rclpy).

Two results per episode:

* **Lowest achievable CO max** (exact): the plant's air velocity rises with the fan count
  (thrust n * dp0 (1 - u/u_jet) > 0 for every running fan while u < u_jet) and the CO along the
  tube is a convex combination of the entering air and the uniform traffic source integrated
  along the air's path, so more air never raises the peak. All 32 fans from the first minute is
  therefore the pointwise lowest CO trajectory (no switching, no start-ups): its CO max over
  the scored window is the floor. :func:`all_fans_episode` runs it.
* **Least energy at a given exceedance** (a search, an achievable point): a receding-horizon
  search with perfect foresight (:func:`foresight_episode`). At every minute it tries a set of
  fan counts, each held for ``horizon`` minutes on a copy of the plant, and applies the first
  minute of the cheapest under the Lagrangian cost

      J = sum over the horizon of  E_kWh + lam * (1[CO > co_ref] + excess_weight * max(CO - co_ref, 0))

  Sweeping ``lam`` traces energy against the share of minutes above co_ref. Every point is a
  trajectory of the real plant (replayed, not predicted), so the true limit is at least as good
  as each point; the search is not proven optimal (the held-count candidates and the finite
  horizon can miss better schedules), so the front is an upper bound on the limit's energy.

The same search without foresight (``forecast="persistence"``, :func:`causal_clone`: the
traffic held at the last step's, the natural pressure relaxing to its mean) is a causal
model-predictive controller with an exact plant model: not a bound, but a measure of how much
of the gap to the limit a causal controller could close.

With ``forecast="profile"`` the look-ahead copies are driven by a causal daily-profile forecast
(:mod:`tunnel_sim.forecast`: the mean counts by time of day of the steps seen so far, optionally
with a prior profile of other days, scaled by the present level decaying towards it; speeds and
the natural pressure as in persistence). It is fed every real step, the prefix included, and
never reads the generator's expected values: the causal bound with the information of the time
of day.

The scored window is the last ``window`` states of an episode of ``steps`` steps (the Table 1
convention of kac_tools.reports.analysis.tunnel_metrics). The search starts ``lead_in`` steps before
the window from the state that ``prefix_controller`` (a function step -> fan count) left; the
lead-in is searched with the same cost, so the window does not start from a state the search
could not have prepared.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .config import TunnelConfig
from .forecast import DailyProfile, ForecastSettings, ProfileForecast, midpoint_minute
from .plant import TunnelPlant


def clone_plant(p: TunnelPlant) -> TunnelPlant:
    """A copy of the plant whose future equals the original's (``TunnelPlant.clone``)."""
    return p.clone()


class _HeldTraffic:
    """The traffic of the plant's last step, held for every later step: a persistence forecast.
    Implements what TunnelPlant.step reads of a TrafficSource (one-row chunk)."""

    CHUNK = 1

    def __init__(self, counts: np.ndarray, speeds: np.ndarray):
        self._counts = np.array(counts, dtype=float)[None, :]
        self._speeds = np.array(speeds, dtype=float)[None, :]
        self._chunk_start = 0
        self.step_index = 0
        self.chunk_id = object()   # never the plant's cached chunk: its terms are recomputed

    def next(self) -> tuple[np.ndarray, np.ndarray]:
        self.step_index = 1        # TunnelPlant reads row step_index - 1 - _chunk_start = 0
        return self._counts[0], self._speeds[0]

    def clone(self) -> "_HeldTraffic":
        return self


def causal_clone(p: TunnelPlant) -> TunnelPlant:
    """A copy of the plant that knows only the present: the traffic of the last step held
    constant (persistence) and the natural ventilation pressure relaxing to its mean without
    noise (the conditional mean of its Ornstein-Uhlenbeck process). The plant model itself is
    exact; only the future inputs are forecast, as a model-predictive controller would."""
    try:
        counts, speeds = p.traffic.last()
    except ValueError:
        raise ValueError("causal_clone needs a plant that has taken at least one step") from None
    return p.clone_with(_HeldTraffic(counts, speeds), natural_noise=False)


class _ForecastTraffic:
    """Forecast counts and speeds (h, 3) for the next h steps (the last row held beyond);
    implements what TunnelPlant.step reads of a TrafficSource."""

    def __init__(self, counts: np.ndarray, speeds: np.ndarray):
        self._counts, self._speeds = counts, speeds
        self.CHUNK = len(counts)
        self._chunk_start = 0
        self.step_index = 0
        self.chunk_id = object()

    def next(self) -> tuple[np.ndarray, np.ndarray]:
        self.step_index = min(self.step_index + 1, self.CHUNK)
        return self._counts[self.step_index - 1], self._speeds[self.step_index - 1]

    def clone(self) -> "_ForecastTraffic":
        return _ForecastTraffic(self._counts, self._speeds)


class _Known:
    """Look-ahead by a function of the plant alone (foresight, persistence)."""

    def __init__(self, look):
        self._look = look

    def observe(self, plant: TunnelPlant) -> None:
        pass

    def look(self, plant: TunnelPlant, horizon: int) -> TunnelPlant:
        return self._look(plant)


class _Profile:
    """Look-ahead by the causal daily-profile forecast, fed every real step."""

    def __init__(self, settings: ForecastSettings | None = None,
                 prior: DailyProfile | None = None):
        self.fc = ProfileForecast(settings or ForecastSettings(), prior)
        self._cached = None

    def observe(self, plant: TunnelPlant) -> None:
        self.fc.observe(midpoint_minute(plant.cfg, plant.step_index), *plant.traffic.last())
        self._cached = None

    def look(self, plant: TunnelPlant, horizon: int) -> TunnelPlant:
        if self._cached is None or len(self._cached[0]) < horizon:
            self._cached = self.fc.predict(midpoint_minute(plant.cfg, plant.step_index + 1),
                                           horizon, plant.T / 60.0)
        return plant.clone_with(_ForecastTraffic(*self._cached), natural_noise=False)


#: look-ahead copies of the plant: the real future (a bound), the present held (causal), the
#: causal daily-profile forecast (causal); each builds a fresh forecaster (the profile's from
#: its ``settings`` and ``prior``, the others ignore them)
FORECASTS = {"perfect": lambda **kw: _Known(clone_plant),
             "persistence": lambda **kw: _Known(causal_clone),
             "profile": lambda **kw: _Profile(**kw)}


@dataclass
class Trajectory:
    """Per step t = 1..steps: peak CO of the state after the step [ppm], energy of the step
    [kWh], fans started and running in the step, fans commanded."""

    co_peak: np.ndarray
    energy: np.ndarray
    fans_started: np.ndarray
    fans_running: np.ndarray
    fans_commanded: np.ndarray

    def metrics(self, window: int = 500, co_ref: float = 25.0) -> dict:
        """The Table 1 columns over the last ``window`` steps, plus the time-weighted excess
        [ppm min] (same definitions as kac_tools.reports.analysis.tunnel_metrics)."""
        co = self.co_peak[-window:]
        return {"co_mean": float(co.mean()), "co_std": float(co.std()),
                "co_max": float(co.max()), "co_min": float(co.min()),
                "energy_kwh": float(self.energy[-window:].sum()),
                "starts_per_min": float(self.fans_started[-window:].mean()),
                "fans_mean": float(self.fans_running[-window:].mean()),
                "over_limit": float(np.mean(co > co_ref)),
                "excess_ppm_min": float(np.maximum(co - co_ref, 0.0).sum())}


def _record(plant: TunnelPlant, commands: Sequence[int] | Callable[[int, float], int],
            steps: int, out: Trajectory | None = None, start: int = 0,
            observe: Callable[[TunnelPlant], None] | None = None) -> Trajectory:
    co = np.zeros(steps)
    en = np.zeros(steps)
    st = np.zeros(steps)
    run = np.zeros(steps)
    cmd = np.zeros(steps)
    for k in range(steps):
        n = commands[k] if not callable(commands) else commands(start + k, 0.0)
        r = plant.step(int(n))
        if observe is not None:
            observe(plant)
        co[k], en[k], st[k], run[k], cmd[k] = (r.co_peak_ppm, r.energy_kwh, r.fans_started,
                                               r.fans_running, r.fans_commanded)
    return Trajectory(co, en, st, run, cmd)


def replay(config: TunnelConfig, seed: int, commands: Sequence[int]) -> Trajectory:
    """Run a fresh plant (reset with ``seed``) through a fixed command sequence."""
    plant = TunnelPlant(config, seed=seed)
    plant.reset(seed)
    return _record(plant, list(commands), len(commands))


def all_fans_episode(config: TunnelConfig, seed: int, steps: int = 5000) -> Trajectory:
    """Every installed fan on for the whole episode: the lowest CO trajectory the plant has."""
    return replay(config, seed, [config.fans_installed] * steps)


def default_candidates(n_prev: int, n_max: int) -> list[int]:
    """Fan counts tried at each minute: near the last command, coarse steps, and all fans."""
    c = {n_prev + d for d in (-6, -3, -2, -1, 0, 1, 2, 3, 6)} | {0, n_max}
    return sorted(x for x in c if 0 <= x <= n_max)


def foresight_episode(config: TunnelConfig, seed: int, lam: float, steps: int = 5000,
                      window: int = 500, lead_in: int = 30, horizon: int = 10,
                      co_ref: float = 25.0, excess_weight: float = 0.5,
                      prefix_commands: Sequence[int] | None = None,
                      candidates: Callable[[int, int], list[int]] = default_candidates,
                      forecast: str = "perfect", forecast_settings: ForecastSettings | None = None,
                      forecast_prior: DailyProfile | None = None
                      ) -> tuple[Trajectory, list[int]]:
    """The receding-horizon foresight search of the module docstring for one episode.

    ``lam`` [kWh per minute above co_ref] prices exceedance against energy. The first
    ``steps - window - lead_in`` steps replay ``prefix_commands`` (default: the nominal fan
    count); the rest are searched. Returns the trajectory (all ``steps``) and the commands.

    ``forecast="persistence"`` searches on :func:`causal_clone` copies instead: the same
    search as a causal model-predictive controller with an exact plant model but no knowledge
    of the future traffic or natural pressure. Its points are not a bound; they show how much
    of the gap to the limit a causal controller with a perfect model closes.
    ``forecast="profile"`` searches on copies driven by the causal daily-profile forecast
    (``forecast_settings``, optional ``forecast_prior`` profile of other days).
    """
    if forecast not in FORECASTS:
        raise ValueError(f"forecast={forecast!r} is not one of {', '.join(FORECASTS)}")
    look_ahead = FORECASTS[forecast](settings=forecast_settings, prior=forecast_prior)
    n_max = config.fans_installed
    n_pre = steps - window - lead_in
    if n_pre < 0:
        raise ValueError(f"steps={steps} < window + lead_in = {window + lead_in}")
    if prefix_commands is None:
        prefix_commands = [config.fans_nominal] * n_pre
    prefix_commands = [int(c) for c in prefix_commands[:n_pre]]
    plant = TunnelPlant(config, seed=seed)
    plant.reset(seed)
    pre = _record(plant, prefix_commands, n_pre, observe=look_ahead.observe)
    commands = list(prefix_commands)
    n_prev = commands[-1] if commands else config.fans_nominal
    rec = {k: [] for k in ("co", "en", "st", "run", "cmd")}
    for k in range(n_pre, steps):
        h = min(horizon, steps - k)
        best, best_cost = n_prev, None
        for n in candidates(n_prev, n_max):
            q = look_ahead.look(plant, h)
            cost = 0.0
            for _ in range(h):
                r = q.step(n)
                c = r.co_peak_ppm
                cost += r.energy_kwh
                if c > co_ref:
                    cost += lam * (1.0 + excess_weight * (c - co_ref))
                if best_cost is not None and cost >= best_cost:
                    break
            if best_cost is None or cost < best_cost:
                best, best_cost = n, cost
        r = plant.step(best)
        look_ahead.observe(plant)
        commands.append(best)
        n_prev = best
        for key, v in (("co", r.co_peak_ppm), ("en", r.energy_kwh), ("st", r.fans_started),
                       ("run", r.fans_running), ("cmd", r.fans_commanded)):
            rec[key].append(v)
    traj = Trajectory(np.concatenate([pre.co_peak, rec["co"]]),
                      np.concatenate([pre.energy, rec["en"]]),
                      np.concatenate([pre.fans_started, rec["st"]]),
                      np.concatenate([pre.fans_running, rec["run"]]),
                      np.concatenate([pre.fans_commanded, rec["cmd"]]))
    return traj, commands
