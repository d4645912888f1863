"""The figures of the paper (and a few more) from episode arrays (analysis.load_episode or the
in-process runner). Every function writes one PNG and returns its path. matplotlib, Agg backend.

- fig_peak_co:        peak CO over an episode with the 25 ppm limit and the fan count (Fig. 3)
- fig_co_surface:     CO along the tube over the last 50 steps, heatmaps side by side (Figs. 2, 4)
- fig_block_std:      std of peak CO per 500-step block, mean over episodes, per controller (Fig. 5)
- fig_crawler_window: crawler speed vs window size, main vs alternative, optimum and random (Fig. 1)
- fig_crawler_tuned:  Fig. 1 with the paper-setting and the tuned crawler rows, beside the DQN peer
- fig_crawler_learning: crawler speed over training per setting, mean over trials with IQR band
- fig_learning:       reward and TD error over an episode (moving averages)
- fig_settling:       where the learned peak CO settles under different E_JF units
- fig_replay:         commands sent vs a replayed policy's, over the step
- fig_env_returns:    episodic tasks: each environment episode's return over the run
- fig_overlay:        several episodes on one time axis: peak CO and fans (tunnel), or body
                      position (crawler)
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from kac_tools.reports.analysis import block_std  # noqa: E402

DPI = 110


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    x = np.where(np.isfinite(x), x, np.nan)
    if len(x) < n:
        return x
    valid = np.isfinite(x).astype(float)
    c = np.convolve(np.nan_to_num(x), np.ones(n), "valid")
    w = np.convolve(valid, np.ones(n), "valid")
    return np.concatenate([np.full(n - 1, np.nan), np.divide(c, w, out=np.full_like(c, np.nan), where=w > 0)])


def fig_peak_co(ep: Mapping, path, title: str = "", co_ref: float = 25.0) -> Path:
    fig, ax = plt.subplots(figsize=(10, 4))
    t = np.asarray(ep["step"])
    ax.plot(t, ep["co_peak"], lw=0.6, color="tab:red", label="peak CO")
    ax.axhline(co_ref, color="k", ls="--", lw=1, label=f"limit {co_ref:g} ppm")
    ax.set_xlabel("control step [min]")
    ax.set_ylabel("peak CO along the tube [ppm]")
    ax2 = ax.twinx()
    ax2.step(t, ep["fans_running"], where="post", lw=0.5, color="tab:blue", alpha=0.6, label="fans running")
    ax2.set_ylabel("jet fans running [-]", color="tab:blue")
    ax2.set_ylim(0, 33)
    lines = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(lines, [line.get_label() for line in lines], loc="upper right", fontsize=8)
    ax.set_title(title or "Peak CO and fan count over the episode (paper Fig. 3)")
    return _save(fig, path)


def fig_co_surface(cases: Mapping[str, Mapping], path, last: int = 50) -> Path:
    """One heatmap per case: CO over (time, position) for the last ``last`` steps."""
    n = len(cases)
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 4), squeeze=False)
    vmax = max(float(np.max(ep["co"][-last:])) for ep in cases.values())
    for ax, (name, ep) in zip(axes[0], cases.items()):
        co = np.asarray(ep["co"])[-last:]
        steps = np.asarray(ep["step"])[-last:]
        x = np.asarray(ep["cell_position"])
        im = ax.pcolormesh(x, steps, co, shading="nearest", cmap="magma", vmin=0, vmax=vmax)
        ax.set_xlabel("distance along the tube [m]")
        ax.set_ylabel("control step [min]")
        ax.set_title(f"{name}: CO over the last {last} steps")
        fig.colorbar(im, ax=ax, label="CO [ppm]")
    return _save(fig, path)


def fig_block_std(runs: Mapping[str, Sequence[Mapping]], path, block: int = 500) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, episodes in runs.items():
        stds = np.array([block_std(ep, block) for ep in episodes])
        mean = stds.mean(axis=0)
        x = (np.arange(len(mean)) + 1) * block
        ax.plot(x, mean, marker="o", label=name)
        if len(episodes) > 1:
            sd = stds.std(axis=0, ddof=1)
            ax.fill_between(x, mean - sd, mean + sd, alpha=0.15)
    ax.set_xlabel("control step [min] (end of each 500-step block)")
    ax.set_ylabel("std of peak CO in the block [ppm]")
    ax.set_title("Std of peak CO per 500 steps, mean over episodes (± sd) (paper Fig. 5)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def fig_crawler_window(results: Mapping[str, Mapping[int, Sequence[float]]], path,
                       optimum: float, random_speed: float, unit: str = "mm/step",
                       scale: float = 1000.0) -> Path:
    """``results[method][N]`` = the speeds of the trials [m/step]."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (method, by_n) in enumerate(results.items()):
        ns = sorted(by_n)
        vals = [np.asarray(by_n[n]) * scale for n in ns]
        mean = np.array([v.mean() for v in vals])
        lo = np.array([np.percentile(v, 25) for v in vals])
        hi = np.array([np.percentile(v, 75) for v in vals])
        off = (i - 0.5) * 0.6
        # the mean of a skewed set of trials can lie outside its IQR: clip the bar lengths at 0
        ax.errorbar(np.array(ns) + off, mean, yerr=[np.maximum(0, mean - lo), np.maximum(0, hi - mean)],
                    marker="o", capsize=3, label=f"{method} (mean; bars: IQR over trials)")
        for n, v in zip(ns, vals):
            ax.scatter(np.full(len(v), n + off), v, s=6, alpha=0.3)
    ax.axhline(optimum * scale, color="k", ls="--", lw=1, label="exact optimum of the model")
    ax.axhline(random_speed * scale, color="gray", ls=":", lw=1, label="uniformly random policy")
    ax.set_xlabel("window size N")
    ax.set_ylabel(f"average speed [{unit}]")
    ax.set_title("Crawler: average speed vs window size (paper Fig. 1)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def fig_crawler_tuned(results: Mapping[str, Mapping[int, Sequence[float]]], path,
                      optimum: float, peer_fraction: float | None, steps: int) -> Path:
    """Fig. 1 with the paper-setting and the tuned rows: ``results[label][N]`` = the trials'
    speeds [m/step]; mean fraction of the optimum vs N (markers), interquartile range (bars),
    every trial (dots), the DQN peer's mean fraction (dashed, if given)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    styles = {"main": ("C0", "o", ":"), "alternative": ("C1", "s", ":"),
              "main, tuned": ("C0", "o", "-"), "alternative, tuned": ("C1", "s", "-"),
              "main, tuned + skip_repeats": ("C2", "o", "--"),
              "alternative, tuned + skip_repeats": ("C4", "s", "--")}
    for k, (label, by_n) in enumerate(results.items()):
        color, marker, ls = styles.get(label, (f"C{k + 2}", "^", "-"))
        ns = sorted(by_n)
        fr = [np.asarray(by_n[n]) / optimum for n in ns]
        mean = np.array([f.mean() for f in fr])
        q1 = np.array([np.percentile(f, 25) for f in fr])
        q3 = np.array([np.percentile(f, 75) for f in fr])
        off = (k - (len(results) - 1) / 2) * 0.5
        x = np.array(ns, float) + off
        ax.errorbar(x, mean, yerr=[np.clip(mean - q1, 0, None), np.clip(q3 - mean, 0, None)],
                    color=color, marker=marker, ls=ls, lw=1.4, capsize=3,
                    label=f"{label} (mean, IQR; {len(fr[0])} trials)")
        for xi, f in zip(x, fr):
            ax.plot(np.full(len(f), xi), f, ".", color=color, alpha=0.25, ms=3)
    if peer_fraction is not None:
        ax.axhline(peer_fraction, color="C3", ls="--", lw=1.2,
                   label=f"DQN (numpy, peer): {peer_fraction:.2f}")
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label="exact optimum")
    ax.axhline(0.0, color="gray", ls=":", lw=0.8)
    ax.set_xlabel("window size N [transitions]")
    ax.set_ylabel(f"speed / optimum, last 1,000 of {steps:,} steps")
    ax.set_title("Crawler, Fig. 1: paper setting (dotted), tuned (solid), tuned + skip_repeats (dashed)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center right")
    return _save(fig, path)


def fig_crawler_learning(recs: Mapping[tuple, Sequence[Mapping]], path, optimum: float,
                         labels: Mapping[str, str], windows: Sequence[int] = (15, 25, 60),
                         smooth: int = 10) -> Path:
    """Moving-average speed over training (fraction of the optimum), mean over trials with the
    interquartile band. ``recs[(method, N)]`` = the trials' records (``block_speed``: mean
    speed per ``block`` steps [m/step]; N None for a method without a window); one panel per
    method, in the order of ``labels`` (method -> panel title); the settings at ``windows``
    (all settings when none is there)."""
    chosen = [(m, n) for (m, n) in recs if n is None or n in windows]
    if not chosen:  # small configurations: show whatever exists
        chosen = list(recs)
    methods = [m for m in labels if any(c[0] == m for c in chosen)]
    fig, axes = plt.subplots(1, len(methods), figsize=(5.2 * len(methods), 4.2), squeeze=False,
                             sharey=True)
    block = 1
    for ax, m in zip(axes[0], methods):
        for (mm, n) in sorted((c for c in chosen if c[0] == m), key=lambda c: c[1] or 0):
            rs = recs[(mm, n)]
            curves = np.array([moving_average(np.asarray(r["block_speed"]) / optimum, smooth)
                               for r in rs])
            block = rs[0]["block"]
            x = (np.arange(curves.shape[1]) + 1) * block
            label = f"N = {n}" if n is not None else "all"
            ax.plot(x, np.nanmean(curves, axis=0), lw=1.3, label=f"{label} (mean of {len(rs)})")
            if len(rs) > 1:
                with np.errstate(all="ignore"):
                    lo, hi = np.nanpercentile(curves, 25, axis=0), np.nanpercentile(curves, 75, axis=0)
                ax.fill_between(x, lo, hi, alpha=0.15)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="exact optimum")
        ax.axhline(0.0, color="gray", ls=":", lw=1, label="random policy")
        ax.set_title(labels[m], fontsize=10)
        ax.set_xlabel("control step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel(f"speed / optimum ({smooth * block}-step moving mean; IQR band)")
    fig.suptitle("Crawler learning curves (mean over trials)", fontsize=11)
    return _save(fig, path)


def fig_learning(episodes: Mapping[str, Mapping], path, window: int = 100) -> Path:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, ep in episodes.items():
        a1.plot(ep["step"], moving_average(ep["reward"], window), lw=1, label=name)
        a2.plot(ep["step"], moving_average(np.abs(ep["td_error"]), window), lw=1, label=name)
    a1.set_ylabel(f"reward ({window}-step mean)")
    a2.set_ylabel(f"|TD error| ({window}-step mean)")
    a2.set_xlabel("control step")
    a1.legend(fontsize=8)
    a1.set_title("Learning curves from the learner status")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return _save(fig, path)


def fig_settling(rows: Mapping[str, Sequence[float]], path, co_ref: float = 25.0) -> Path:
    """Peak CO (last 500 steps, per episode) under each reading of Eq. 47's energy unit."""
    fig, ax = plt.subplots(figsize=(7, 4))
    names = list(rows)
    ax.boxplot([rows[n] for n in names], showmeans=True)
    ax.set_xticks(range(1, len(names) + 1), names, fontsize=8)
    ax.axhline(co_ref, color="k", ls="--", lw=1)
    ax.set_ylabel("mean peak CO, last 500 steps [ppm]")
    ax.set_title("Where the learned CO settles vs the unit of E_JF in Eq. 47")
    return _save(fig, path)


def fig_overlay(cases: Mapping[str, Mapping], path, co_ref: float = 25.0) -> Path:
    """Several episodes (one per case) over the control step on shared axes. Tunnel: peak CO
    with the limit above, fans running below; crawler: body position."""
    tunnel = all("co_peak" in ep for ep in cases.values())
    if tunnel:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True,
                                     gridspec_kw={"height_ratios": [2, 1]})
    else:
        fig, a1 = plt.subplots(figsize=(10, 4))
    for name, ep in cases.items():
        t = np.asarray(ep["step"])
        if tunnel:
            line, = a1.plot(t, ep["co_peak"], lw=0.8, label=name)
            a2.step(t, ep["fans_running"], where="post", lw=0.7, color=line.get_color(), label=name)
        else:
            a1.plot(t, ep["body_position"], lw=0.8, label=name)
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    if tunnel:
        a1.axhline(co_ref, color="k", ls="--", lw=1)
        a1.set_ylabel("peak CO along the tube [ppm]")
        a2.set_ylabel("jet fans running [-]")
        a2.set_xlabel("control step [min]")
        a2.grid(alpha=0.3)
        a1.set_title(f"Peak CO (limit {co_ref:g} ppm) and fans running, side by side")
    else:
        a1.set_ylabel("body position [m]")
        a1.set_xlabel("control step")
        a1.set_title("Crawler body position, side by side")
    return _save(fig, path)


def fig_replay(ep: Mapping, sent: Mapping[int, Sequence[float]], replayed: Mapping[int, Sequence[float]],
               path, label: str = "policy (replayed)", co_ref: float = 25.0) -> Path:
    """The commands a run sent and those a policy gave for the same recorded states, over the
    step (first command component: the fan count), with the states' peak CO (tunnel)."""
    tunnel = "co_peak" in ep
    fig, axes = plt.subplots(2 if tunnel else 1, 1, figsize=(10, 6 if tunnel else 3.5), sharex=True,
                             squeeze=False)
    ax = axes[0][0]
    for commands, name, style in ((sent, "sent in the run", "-"), (replayed, label, "--")):
        steps = sorted(commands)
        ax.step(steps, [commands[s][0] for s in steps], where="post", ls=style, lw=0.9, label=name)
    ax.set_ylabel("fans commanded [-]" if tunnel else "first motor direction [-]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("Commands sent vs the policy's for the same recorded states (open loop)")
    if tunnel:
        a2 = axes[1][0]
        a2.plot(ep["step"], ep["co_peak"], lw=0.8, color="tab:red")
        a2.axhline(co_ref, color="k", ls="--", lw=1)
        a2.set_ylabel("peak CO [ppm]")
        a2.grid(alpha=0.3)
    axes[-1][0].set_xlabel("control step")
    return _save(fig, path)


def fig_env_returns(curves: Mapping[str, tuple], path, window: int = 20) -> Path:
    """Episodic tasks: each environment episode's return against the control step it ended
    at (dots) and the mean of the last ``window`` episodes (line), one colour per case.
    ``curves``: name -> (end steps, returns)."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, (steps, returns) in curves.items():
        steps, returns = np.asarray(steps, dtype=float), np.asarray(returns, dtype=float)
        if not len(returns):
            continue
        dots = ax.plot(steps, returns, ".", ms=3, alpha=0.35)[0]
        mean = np.array([returns[max(0, i - window + 1): i + 1].mean() for i in range(len(returns))])
        ax.plot(steps, mean, lw=1.5, color=dots.get_color(), label=f"{name} ({window}-episode mean)")
    ax.set_xlabel("control step (environment steps)")
    ax.set_ylabel("return of the environment episode")
    ax.set_title("Learning curve: environment episode returns")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
