"""What each task's episode arrays and numbers are (numpy only; no ROS, no kac_tools import).

The task table (``kac_tools.tasks``) names these functions for each task; ``analysis`` and
``analyze`` call them through it. An episode (``ep``) is a dict of arrays indexed by plant step
0..T, as ``analysis.episode_arrays`` builds it.

- ``*_arrays(states, steps, with_profiles)``: the task's own arrays from its state messages
  (``states[s]`` is the state of step ``s``; ``steps`` the sorted steps);
- ``*_report(ep, window, limit, plant_params)``: ``analyze``'s row for one episode over its last
  ``window`` steps (the tunnel: Table 1 and the time above ``limit``; the crawler: speed as a
  fraction of the exact optimum; the gym: the environment episodes' returns and lengths);
- ``*_figures(shown, out, limit)``: the task's own figures (PNG) for the cases in ``shown``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np


class PartialEpisode(ValueError):
    """Metrics asked of an episode with steps missing (``allow_partial`` not given)."""


def check_whole(ep: Mapping, allow_partial: bool) -> None:
    if ep.get("partial") and not allow_partial:
        raise PartialEpisode(f"{ep.get('path', 'episode')}: partial episode "
                             f"({ep.get('missing_steps', '?')} steps missing"
                             f"{', truncated' if ep.get('truncated') else ''}"
                             f"{', damaged' if ep.get('damaged') else ''}); metrics refused "
                             "(allow_partial=True to compute them anyway)")


def _fields(states, steps, fields: Mapping[str, str]) -> dict:
    return {name: np.array([getattr(states[s], attr) for s in steps], dtype=float)
            for name, attr in fields.items()}


# ------------------------------------------------------------------------------------ tunnel

TUNNEL_FIELDS = {  # array name -> TunnelState attribute
    "co_peak": "co_peak", "energy": "energy", "fans_running": "jet_fans_running",
    "fans_commanded": "jet_fans_commanded", "fans_started": "jet_fans_started",
    "air_velocity": "air_velocity", "fail_safe": "fail_safe", "plant_time": "plant_time",
    "commands_rejected": "commands_rejected",
}


def tunnel_arrays(states, steps, with_profiles: bool) -> dict:
    ep = _fields(states, steps, TUNNEL_FIELDS)
    ep["source_total"] = np.array([float(np.sum(states[s].pollutant_source)) for s in steps])
    ep["vehicle_count"] = np.array([list(states[s].vehicle_count) for s in steps], dtype=float)
    if with_profiles:
        ep["cell_position"] = np.asarray(states[steps[0]].cell_position, dtype=float)
        ep["co"] = np.array([list(states[s].co) for s in steps], dtype=float)
    return ep


def tunnel_metrics(ep: Mapping, window: int = 500, allow_partial: bool = False) -> dict:
    """Table 1 of the paper for one episode: peak CO mean/std/max/min [ppm] over the states of
    the last ``window`` steps, the fan energy of those steps [kWh], fan starts per minute,
    the mean fans running, and the share of those steps above 25 ppm. A partial episode
    (``ep['partial']``) raises PartialEpisode unless ``allow_partial``."""
    check_whole(ep, allow_partial)
    co = np.asarray(ep["co_peak"])[-window:]
    energy = np.asarray(ep["energy"])[-window:]
    starts = np.asarray(ep["fans_started"])[-window:]
    return {"co_mean": float(co.mean()), "co_std": float(co.std()), "co_max": float(co.max()),
            "co_min": float(co.min()), "energy_kwh": float(energy.sum()),
            "starts_per_min": float(starts.mean()),
            "fans_mean": float(np.asarray(ep["fans_running"])[-window:].mean()),
            "over_limit": float(np.mean(co > 25.0)),
            "fail_safe_steps": int(np.sum(np.asarray(ep["fail_safe"]) > 0))}


def _step_minutes(ep: Mapping) -> float:
    """Minutes of plant time per control step (the tunnel integrates 60 s per step)."""
    t = np.asarray(ep.get("plant_time", []), dtype=float)
    if len(t) < 2:
        return 1.0
    dt = float(np.median(np.diff(t)))
    return dt / 60.0 if dt > 0 else 1.0


def tunnel_report(ep: Mapping, window: int, limit: float, plant_params: str) -> dict:
    n = min(window, max(1, len(ep["step"]) - 1))   # states after a control step (not the reset's)
    m = tunnel_metrics(ep, n, allow_partial=True)
    minutes = _step_minutes(ep)
    co = np.asarray(ep["co_peak"])[-n:]
    m["starts_per_min"] = m["starts_per_min"] / minutes
    m["over_limit"] = float(np.mean(co > limit))
    m["minutes_over"] = float(np.sum(co > limit) * minutes)
    m["excess_ppm_min"] = float(np.maximum(co - limit, 0.0).sum() * minutes)
    m["window"] = float(n)
    return m


TUNNEL_COLUMNS = (("co_mean", "CO mean [ppm]", "{:.2f}"), ("co_std", "CO std", "{:.2f}"),
                  ("co_max", "CO max", "{:.2f}"), ("co_min", "CO min", "{:.2f}"),
                  ("energy_kwh", "energy [kWh]", "{:.0f}"),
                  ("starts_per_min", "fan starts/min", "{:.2f}"),
                  ("minutes_over", "min > limit", "{:.0f}"),
                  ("excess_ppm_min", "excess [ppm min]", "{:.1f}"),
                  ("fail_safe_steps", "fail-safe steps", "{:.0f}"))


def tunnel_heading(windows: str, limit: float) -> str:
    return f"last {windows} steps of each episode; limit {limit:g} ppm"


def tunnel_figures(shown: Mapping[str, Mapping], out: Path, limit: float, slug) -> list[Path]:
    from kac_tools.reports import figures
    written = [figures.fig_peak_co(ep, out / f"tunnel_peak_co_{slug(name)}.png", co_ref=limit,
                                   title=f"{name}: peak CO and fans running "
                                         f"({Path(ep['path']).name})")
               for name, ep in shown.items()]
    profiles = {n: ep for n, ep in shown.items() if "co" in ep}
    if profiles:
        last = min(50, min(len(ep["step"]) for ep in profiles.values()))
        written.append(figures.fig_co_surface(profiles, out / "tunnel_co_profile.png", last=last))
    return written


# ------------------------------------------------------------------------------------ crawler

CRAWLER_FIELDS = {
    "body_position": "body_position", "displacement": "displacement", "tip_contact": "tip_contact",
    "fail_safe": "fail_safe", "plant_time": "plant_time", "commands_rejected": "commands_rejected",
}


def crawler_arrays(states, steps, with_profiles: bool) -> dict:
    ep = _fields(states, steps, CRAWLER_FIELDS)
    ep["joint_angle"] = np.array([list(states[s].joint_angle) for s in steps], dtype=float)
    return ep


def crawler_metrics(ep: Mapping, window: int = 1000, allow_partial: bool = False) -> dict:
    """Average forward speed over the last ``window`` steps [m/step] and overall (a partial
    episode raises PartialEpisode unless ``allow_partial``)."""
    check_whole(ep, allow_partial)
    d = np.asarray(ep["displacement"])[1:]
    return {"speed_last": float(d[-window:].mean()), "speed_all": float(d.mean()),
            "distance": float(d.sum())}


_optima: dict[str, float] = {}


def crawler_optimum(plant_params: str) -> float:
    """The exact optimal speed [m/step] of the crawler configured by ``plant_params`` (the
    JSON the orchestrator records); the default plant if empty."""
    if plant_params not in _optima:
        import dataclasses

        from crawler_sim.config import CrawlerConfig
        from crawler_sim.gait import optimal_gait
        from kac_ros_common.schema import build
        fields = {f.name for f in dataclasses.fields(CrawlerConfig)}
        values = json.loads(plant_params) if plant_params else {}
        config = build(CrawlerConfig, {k: v for k, v in values.items() if k in fields})
        _optima[plant_params] = float(optimal_gait(config).speed)
    return _optima[plant_params]


def crawler_report(ep: Mapping, window: int, limit: float, plant_params: str) -> dict:
    if len(ep["step"]) < 2:
        raise ValueError("the episode has no step after its initial state")
    n = min(window, len(ep["step"]) - 1)
    m = crawler_metrics(ep, n, allow_partial=True)
    optimum = crawler_optimum(plant_params)
    m.update(optimum=optimum, fraction_last=m["speed_last"] / optimum,
             fraction_all=m["speed_all"] / optimum, window=float(n))
    return m


CRAWLER_COLUMNS = (("speed_last", "speed, last N [mm/step]", "{:.3f}", 1000.0),
                   ("speed_all", "speed, all [mm/step]", "{:.3f}", 1000.0),
                   ("fraction_last", "of optimum, last N", "{:.1%}"),
                   ("fraction_all", "of optimum, all", "{:.1%}"),
                   ("optimum", "optimum [mm/step]", "{:.3f}", 1000.0))


def crawler_heading(windows: str, limit: float) -> str:
    return f"N = last {windows} steps of each episode"


def no_figures(shown, out, limit, slug) -> list[Path]:
    return []


# ---------------------------------------------------------------------------------------- gym

# "env_" names: an episode dict's own "truncated" says whether the bag file was cut
GYM_FIELDS = {"env_reward": "reward", "env_terminated": "terminated",
              "env_truncated": "truncated",
              "env_episode": "env_episode", "env_step": "env_step", "env_return": "env_return",
              "fail_safe": "fail_safe", "plant_time": "plant_time",
              "commands_rejected": "commands_rejected"}


def gym_arrays(states, steps, with_profiles: bool) -> dict:
    return _fields(states, steps, GYM_FIELDS)


def env_episodes(ep: Mapping) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(returns, lengths, end steps) of the environment episodes that ended in the run (at a
    terminated or truncated state), in order."""
    ended = (np.asarray(ep["env_terminated"]) > 0) | (np.asarray(ep["env_truncated"]) > 0)
    return (np.asarray(ep["env_return"], dtype=float)[ended],
            np.asarray(ep["env_step"], dtype=float)[ended], np.asarray(ep["step"])[ended])


def gym_metrics(ep: Mapping, last: int = 100, allow_partial: bool = False) -> dict:
    """The finished environment episodes of a run: how many, their mean return and length,
    and the mean return of the ``last`` of them (NaN where there are none)."""
    check_whole(ep, allow_partial)
    returns, lengths, _ = env_episodes(ep)
    nan = float("nan")
    return {"env_episodes": float(len(returns)),
            "return_mean": float(returns.mean()) if len(returns) else nan,
            f"return_last{last}": float(returns[-last:].mean()) if len(returns) else nan,
            "return_max": float(returns.max()) if len(returns) else nan,
            "length_mean": float(lengths.mean()) if len(lengths) else nan,
            "terminated": float(np.sum(np.asarray(ep["env_terminated"]) > 0))}


def gym_report(ep: Mapping, window: int, limit: float, plant_params: str) -> dict:
    m = gym_metrics(ep, last=window, allow_partial=True)
    m["return_last"] = m.pop(f"return_last{window}")
    m["window"] = float(window)
    return m


GYM_COLUMNS = (("env_episodes", "env episodes", "{:.0f}"),
               ("return_mean", "return, mean", "{:.1f}"),
               ("return_last", "return, last N episodes", "{:.1f}"),
               ("return_max", "return, best", "{:.1f}"),
               ("length_mean", "length, mean", "{:.1f}"),
               ("terminated", "terminated", "{:.0f}"))


def gym_heading(windows: str, limit: float) -> str:
    return f"N = the last {windows} environment episodes"


def gym_figures(shown: Mapping[str, Mapping], out: Path, limit: float, slug) -> list[Path]:
    """Return of each finished environment episode against the plant step it ended at."""
    from kac_tools.reports import figures
    curves = {name: env_episodes(ep) for name, ep in shown.items()}
    return [figures.fig_env_returns({n: (c[2], c[0]) for n, c in curves.items()},
                                    out / "gym_returns.png")]
