"""Bags -> numpy arrays -> the paper's tables (no ROS needed; mcap + mcap_ros2 only).

    from kac_tools import analysis
    ep = analysis.load_episode("results/bags/tunnel_kernel_ac_main/episode_000")
    ep["co_peak"], ep["fans_running"], ep["td_error"]        # one entry per plant step
    analysis.tunnel_metrics(ep)                               # Table 1 columns, last 500 steps

An episode is a dict of equal-length numpy arrays indexed by plant step 0..T (the state after
step t, and the learner status for the state it acted on), plus ``meta`` (the bag's custom_data).
Table 1 statistics use the peak CO of the states of the last ``window`` steps and the energy of
those steps.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from kac_tools.bag import iter_bag, read_metadata

TUNNEL_FIELDS = {  # array name -> TunnelState attribute
    "co_peak": "co_peak", "energy": "energy", "fans_running": "jet_fans_running",
    "fans_commanded": "jet_fans_commanded", "fans_started": "jet_fans_started",
    "air_velocity": "air_velocity", "fail_safe": "fail_safe", "plant_time": "plant_time",
    "commands_rejected": "commands_rejected",
}
CRAWLER_FIELDS = {
    "body_position": "body_position", "displacement": "displacement", "tip_contact": "tip_contact",
    "fail_safe": "fail_safe", "plant_time": "plant_time", "commands_rejected": "commands_rejected",
}
STATUS_FIELDS = ("reward", "td_error", "value", "critic_solve_time", "window_fill", "learning",
                 "states_rejected", "solve_failures")


def load_episode(bag_dir: str | Path, with_profiles: bool = True) -> dict:
    """One episode bag as arrays. ``with_profiles`` also loads the CO profile (T+1 x cells)."""
    bag_dir = Path(bag_dir)
    metadata = read_metadata(bag_dir)
    states, statuses, status = {}, {}, {}
    for m in iter_bag(bag_dir, topics=_episode_topics(metadata), status=status):
        if m.type in ("kac_msgs/msg/TunnelState", "kac_msgs/msg/CrawlerState"):
            states.setdefault(m.message.step, m.message)
        elif m.type == "kac_msgs/msg/LearnerStatus":
            statuses.setdefault(m.message.step, m.message)
    if not states:
        raise ValueError(f"{bag_dir}: no plant states recorded")
    ep = episode_arrays(states, statuses, with_profiles)
    info = metadata.get("rosbag2_bagfile_information") or {}
    ep.update(meta=dict(info.get("custom_data") or {}), truncated=bool(status.get("truncated")),
              path=str(bag_dir))
    return ep


def _episode_topics(metadata: Mapping) -> list[str] | None:
    """The plant-state and learner-status topics of a bag (from metadata.yaml), or None (all)."""
    info = (metadata or {}).get("rosbag2_bagfile_information") or {}
    wanted = {"kac_msgs/msg/TunnelState", "kac_msgs/msg/CrawlerState", "kac_msgs/msg/LearnerStatus"}
    topics = [t["topic_metadata"]["name"] for t in info.get("topics_with_message_count") or []
              if t["topic_metadata"]["type"] in wanted]
    return topics or None


def episode_arrays(states: Mapping[int, object], statuses: Mapping[int, object],
                   with_profiles: bool = True) -> dict:
    """Arrays from plant states and learner statuses keyed by step (messages or look-alikes)."""
    steps = np.array(sorted(states))
    first = states[steps[0]]
    task = "tunnel" if hasattr(first, "co_peak") else "crawler"
    ep: dict = {"task": task, "step": steps, "meta": {}}
    fields = TUNNEL_FIELDS if task == "tunnel" else CRAWLER_FIELDS
    for name, attr in fields.items():
        ep[name] = np.array([getattr(states[s], attr) for s in steps], dtype=float)
    if task == "tunnel":
        ep["source_total"] = np.array([float(np.sum(states[s].pollutant_source)) for s in steps])
        ep["vehicle_count"] = np.array([list(states[s].vehicle_count) for s in steps], dtype=float)
        if with_profiles:
            ep["cell_position"] = np.asarray(first.cell_position, dtype=float)
            ep["co"] = np.array([list(states[s].co) for s in steps], dtype=float)
    else:
        ep["joint_angle"] = np.array([list(states[s].joint_angle) for s in steps], dtype=float)
    nan = math.nan
    for name in STATUS_FIELDS:
        ep[name] = np.array([float(getattr(statuses[s], name)) if s in statuses else nan for s in steps])
    for name in ("action_applied", "action_sample"):
        ep[name] = np.array([float(getattr(statuses[s], name)[0]) if s in statuses and
                             len(getattr(statuses[s], name)) else nan for s in steps])
    ep["status_count"] = len(statuses)
    return ep


def load_run(run_dir: str | Path, jobs: int = 1, with_profiles: bool = True) -> list[dict]:
    """Every episode_* bag under a run directory, in episode order (``jobs`` processes)."""
    bags = sorted(Path(run_dir).glob("episode_*"))
    if not bags:
        raise FileNotFoundError(f"{run_dir}: no episode_* bags")
    if jobs <= 1:
        return [load_episode(b, with_profiles) for b in bags]
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(load_episode, bags, [with_profiles] * len(bags)))


def tunnel_metrics(ep: Mapping, window: int = 500) -> dict:
    """Table 1 of the paper for one episode: peak CO mean/std/max/min [ppm] over the states of
    the last ``window`` steps, the fan energy of those steps [kWh], fan starts per minute,
    the mean fans running, and the share of those steps above 25 ppm."""
    co = np.asarray(ep["co_peak"])[-window:]
    energy = np.asarray(ep["energy"])[-window:]
    starts = np.asarray(ep["fans_started"])[-window:]
    return {"co_mean": float(co.mean()), "co_std": float(co.std()), "co_max": float(co.max()),
            "co_min": float(co.min()), "energy_kwh": float(energy.sum()),
            "starts_per_min": float(starts.mean()),
            "fans_mean": float(np.asarray(ep["fans_running"])[-window:].mean()),
            "over_limit": float(np.mean(co > 25.0)),
            "fail_safe_steps": int(np.sum(np.asarray(ep["fail_safe"]) > 0))}


def crawler_metrics(ep: Mapping, window: int = 1000) -> dict:
    """Average forward speed over the last ``window`` steps [m/step] and overall."""
    d = np.asarray(ep["displacement"])[1:]
    return {"speed_last": float(d[-window:].mean()), "speed_all": float(d.mean()),
            "distance": float(d.sum())}


def block_std(ep: Mapping, block: int = 500) -> np.ndarray:
    """Std of the peak CO in consecutive blocks of ``block`` steps (paper Fig. 5), states 1..T."""
    co = np.asarray(ep["co_peak"])[1:]
    n = len(co) // block
    return co[: n * block].reshape(n, block).std(axis=1)


def aggregate(rows: Iterable[Mapping]) -> dict:
    """Mean and standard deviation across episodes of each metric."""
    rows = list(rows)
    out = {}
    for key in rows[0]:
        vals = np.array([r[key] for r in rows], dtype=float)
        out[key] = float(vals.mean())
        out[key + "_sd"] = float(vals.std(ddof=1)) if len(vals) > 1 else 0.0
    out["episodes"] = len(rows)
    return out


TABLE1_COLUMNS = (("co_mean", "CO mean"), ("co_std", "CO std"), ("co_max", "CO max"),
                  ("co_min", "CO min"), ("energy_kwh", "energy kWh"), ("starts_per_min", "starts/min"),
                  ("over_limit", "> 25 ppm"))


def markdown_table(rows: Mapping[str, Mapping], columns=TABLE1_COLUMNS, spread: bool = True) -> str:
    head = "| case | episodes | " + " | ".join(title for _, title in columns) + " |"
    sep = "|---|---|" + "---|" * len(columns)
    lines = [head, sep]
    for name, agg in rows.items():
        cells = []
        for key, _ in columns:
            v = agg[key]
            fmt = {"energy_kwh": "{:.0f}", "over_limit": "{:.1%}"}.get(
                key, "{:.5f}" if key.startswith("speed") else "{:.2f}")
            cell = fmt.format(v)
            if spread and agg.get("episodes", 1) > 1 and key != "over_limit":
                cell += " ± " + fmt.format(agg[key + "_sd"])
            cells.append(cell)
        lines.append(f"| {name} | {agg.get('episodes', 1)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def csv_table(rows: Mapping[str, Mapping]) -> str:
    buf = io.StringIO()
    keys = sorted({k for agg in rows.values() for k in agg})
    writer = csv.writer(buf)
    writer.writerow(["case", *keys])
    for name, agg in rows.items():
        writer.writerow([name, *[agg.get(k, "") for k in keys]])
    return buf.getvalue()


def summarize_runs(task: str, runs: Mapping[str, list]) -> str:
    """A Markdown summary of finished runs (controller -> bag dirs)."""
    rows = {}
    for controller, bags in runs.items():
        episodes = [load_episode(b, with_profiles=False) for b in bags]
        if task == "tunnel":
            rows[controller] = aggregate(tunnel_metrics(ep, min(500, len(ep["step"]) - 1)) for ep in episodes)
        else:
            rows[controller] = aggregate(crawler_metrics(ep) for ep in episodes)
    if task == "tunnel":
        return markdown_table(rows)
    return markdown_table(rows, columns=(("speed_last", "speed, last 1000 steps [m/step]"),
                                         ("speed_all", "speed, all steps [m/step]")))


def excess_metrics(ep: Mapping, window: int = 500, limit_ppm: float = 25.0) -> dict:
    """Beyond Table 1: the time-weighted excess over the last ``window`` steps, the sum over the
    minutes of max(peak CO - limit, 0) [ppm min], and the share of minutes above the limit."""
    co = np.asarray(ep["co_peak"])[-window:]
    return {"excess_ppm_min": float(np.maximum(co - limit_ppm, 0.0).sum()),
            "over_limit": float(np.mean(co > limit_ppm))}
