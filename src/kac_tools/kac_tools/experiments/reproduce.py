"""The paper's reproduction in one sweep (scripts/reproduce_paper.py): the 6 tunnel cases of
Table 1 (in-process, kac_tools.experiments.tunnel_trials) and the crawler's Fig. 1 settings (main, Eq. 27,
and alternative, Eq. 29, at each window N; batched, kac_tools.experiments.crawler_trials.batched_setting),
as one list of Ray tasks, and the comparison of the regenerated rows with the stored ones.

A task is (kind, job); :data:`TASKS` names the function of each kind. Every task returns plain
results (a tunnel episode's Table 1 metrics, a crawler setting's trial records), so the sweep
can run them on a local Ray or a cluster.
"""
from __future__ import annotations

import time

import numpy as np

from kac_tools.paths import ROOT

TUNNEL_SUMMARY = ROOT / "docs" / "figures" / "tunnel" / "summary.json"
CRAWLER_SUMMARY = ROOT / "docs" / "figures" / "crawler" / "summary.json"
# the Table 1 columns compared with the stored rows (analysis.TABLE1_COLUMNS)
TUNNEL_METRICS = ("co_mean", "co_std", "co_max", "co_min", "energy_kwh", "starts_per_min",
                  "over_limit")


def tunnel_episode(job) -> tuple:
    """One tunnel episode in-process, its Table 1 metrics (analysis.tunnel_metrics); ``job`` =
    (case, controller kind, steps, seed). Returns (case, seed, metrics)."""
    from kac_tools.reports.analysis import tunnel_metrics
    from kac_tools.runs.inprocess import params_file_values, run_episode
    from kac_tools.experiments.tunnel_trials import params_file
    name, kind, steps, seed = job
    ep = run_episode("tunnel", kind, steps, seed, values=params_file_values(params_file(name)))
    return name, seed, tunnel_metrics(ep)


def crawler_setting(job) -> list:
    """A crawler setting's trials, batched (crawler_trials.batched_setting)."""
    from kac_tools.experiments.crawler_trials import batched_setting
    return batched_setting(job)


TASKS = {"tunnel": tunnel_episode, "crawler": crawler_setting}


def run_task(kind: str, job):
    """One task of the reproduction (``kind`` in :data:`TASKS`); returns (kind, result, the
    task's process CPU seconds, its wall seconds)."""
    c0, w0 = time.process_time(), time.perf_counter()
    result = TASKS[kind](job)
    return kind, result, time.process_time() - c0, time.perf_counter() - w0


def tunnel_tasks(cases, episodes: int, steps: int, seed: int) -> list:
    """Every case's ``episodes`` episodes, seeds ``seed`` .. ``seed + episodes - 1``."""
    from kac_tools.experiments.tunnel_trials import CASES
    return [("tunnel", (name, CASES[name], steps, seed + e)) for name in cases
            for e in range(episodes)]


def crawler_tasks(methods, windows, trials: int, steps: int, seed: int) -> list:
    """One task per Fig. 1 setting (method, N) with its ``trials`` seeds; main's first and the
    larger N first (the costliest tasks start first, so the last to finish is short)."""
    from kac_tools.experiments import crawler_trials as ct
    base = ct.yaml_params()
    optimum = ct.references()["optimum_m_per_step"]
    out = []
    for method, window in ct.settings(methods, windows):
        values = ct.agent_values(method, window, {}, base)
        out.append(("crawler", (method, window, list(range(seed, seed + trials)), steps, values,
                                optimum)))
    out.sort(key=lambda t: -(t[1][1] or 30) * (2 if t[1][0].startswith("main") else 1))
    return out


def compare_rows(new: dict, stored: dict, keys) -> list:
    """Per key: (key, new mean, stored mean, stored sd, |new - stored| / stored sd, within sd,
    equal to the stored value); ``new`` and ``stored`` hold ``key`` and ``key + "_sd"``."""
    out = []
    for k in keys:
        a, b, sd = float(new[k]), float(stored[k]), float(stored.get(k + "_sd", 0.0))
        diff = abs(a - b)
        out.append((k, a, b, sd, diff / sd if sd > 0 else (0.0 if diff == 0 else np.inf),
                    diff <= sd, a == b))
    return out
