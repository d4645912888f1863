#!/usr/bin/env python3
"""Instrumented crawler trials: why the alternative critic stalls and why small windows fail.

    python scripts/diagnose_crawler.py                          # paper setting, main/alternative x N 15/60
    python scripts/diagnose_crawler.py --methods main_tuned alternative_tuned --tag tuned
    python scripts/diagnose_crawler.py --seeds 101 102 103 --steps 20000 --out docs/figures/crawler

Each trial runs the crawler plant and a kernel actor-critic built by the project's factory with
the parameters scripts/experiment_crawler.py gives the method (kac_tools.experiments.crawler_diagnosis: the
same loop as kac_tools.runs.inprocess.run_episode, without the message layer), and records per
step: the lattice state, the action, the reward, the TD error the actor used (Eq. 44), both
variants of that TD error (``in_window``: critic refitted with the current transition, the
paper's indexing; ``pre_update``: critic fitted before admitting it), and the number of distinct states in the window. Every ``--every`` steps it stores the critic's
V over the whole 9 x 13 joint lattice (Eq. 28), the Gibbs policy's entropy on the lattice, and
the exact value function of the current policy, V^pi, solved from the plant's exact transition
table (``CrawlerPlant.table``): V^pi = (I - gamma P_pi)^-1 r_pi. The true advantage of a taken
action is A(s, a) = r(s, a) + gamma V^pi(s') - V^pi(s) (transitions are deterministic), and the
correlation of the TD error with A over each block measures how much the actor's signal says
about the action (independent truth, not the critic's own fit).

Outputs (OUT, default results/crawler_diagnosis): diagnosis_<tag>.json (per-block numbers),
fig_diag_<tag>_curves.png (TD error, corr(TD, A), entropy, visited states, speed over time) and
fig_diag_<tag>_values.png (critic V and exact V^pi over the lattice at three times).
Trials run as Ray tasks (kac_tools.runs.sweep): ``--jobs`` at a time on a local Ray, or on a cluster
with ``--ray-address``; ``--jobs 1`` runs them in this process.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("kac_controller", "crawler_sim", "tunnel_sim", "kac_tools"):
    sys.path.append(str(ROOT / "src" / _pkg))

import numpy as np  # noqa: E402

from kac_tools.experiments.crawler_diagnosis import run_trial  # noqa: E402


def fig_curves(trials, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = [("speed_fraction", "speed / optimum"),
            ("abs_td_used", "mean |TD| the actor used"),
            ("corr_td_used_adv", "corr(TD used, true advantage)"),
            ("entropy_visited", "policy entropy at visited states [nat]"),
            ("distinct_visited", "distinct states visited per block"),
            ("window_distinct", "distinct states in the window"),
            ("zero_reward_window", "fraction of steps with no reward in the window")]
    settings = sorted({(t["method"], t["window"]) for t in trials})
    fig, axes = plt.subplots(2, 4, figsize=(19, 8))
    colors = {s: f"C{i}" for i, s in enumerate(settings)}
    for ax, (k, lab) in zip(axes.ravel(), keys):
        for t in trials:
            s = (t["method"], t["window"])
            x = [b["t_end"] for b in t["blocks"]]
            y = [b[k] for b in t["blocks"]]
            first = t is next(u for u in trials if (u["method"], u["window"]) == s)
            ax.plot(x, y, color=colors[s], lw=1, alpha=0.8,
                    label=f"{s[0]} N = {s[1]}" if first else None)
        ax.set_title(lab, fontsize=10)
        ax.set_xlabel("control step")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title + " (one line per trial)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig_values(trials, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    chosen = []
    for s in sorted({(t["method"], t["window"]) for t in trials}):
        chosen.append(next(t for t in trials if (t["method"], t["window"]) == s))
    fig, axes = plt.subplots(len(chosen), 5, figsize=(17, 3.0 * len(chosen)), squeeze=False)
    for row, t in zip(axes, chosen):
        na, nh = t["shape"]
        last = t["snapshots"][-1]
        panels = [(t["snapshots"][1]["V_critic"], f"critic V, t = {t['snapshots'][1]['t']}"),
                  (last["V_critic"], f"critic V, t = {last['t']}"),
                  (last["V_pi"], f"exact V^pi, t = {last['t']}"),
                  (last["entropy"], f"policy entropy, t = {last['t']}"),
                  (t["occupancy_thirds"][-1], "visits, last third")]
        for ax, (z, lab) in zip(row, panels):
            im = ax.imshow(np.asarray(z).reshape(na, nh), origin="lower", aspect="auto",
                           cmap="viridis")
            fig.colorbar(im, ax=ax, fraction=0.046)
            ax.set_title(f"{t['method']} N = {t['window']} seed {t['seed']}: {lab}", fontsize=8)
            ax.set_xlabel("hand level")
            ax.set_ylabel("arm level")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--methods", nargs="+", default=["main", "alternative"],
                   help="experiment_crawler.py method names (e.g. main_tuned alternative_tuned)")
    p.add_argument("--tag", default="paper", help="name part of the output files")
    p.add_argument("--windows", type=int, nargs="+", default=[15, 60])
    p.add_argument("--seeds", type=int, nargs="+", default=[101, 102, 103])
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--every", type=int, default=1000, help="block / snapshot length [steps]")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "crawler_diagnosis")
    from kac_tools.runs import sweep
    sweep.add_arguments(p)
    args = p.parse_args(argv)
    from crawler_sim.gait import optimal_gait
    opt = float(optimal_gait().speed)
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(m, n, s, args.steps, args.every, opt)
            for m in args.methods for n in args.windows for s in args.seeds]
    t0 = time.monotonic()
    trials: list = [None] * len(jobs)
    try:
        for done, (i, tr) in enumerate(sweep.run(run_trial, [(j,) for j in jobs], args.jobs,
                                                 args.ray_address), start=1):
            trials[i] = tr           # in job order, whatever order they finished in
            b = tr["blocks"][-1]
            print(f"[diagnose {done}/{len(jobs)}, {(time.monotonic() - t0) / 60:.1f} min] "
                  f"{tr['method']} N={tr['window']} seed {tr['seed']}: speed {b['speed_fraction']:.2f}, "
                  f"corr(TD,A) {b['corr_td_used_adv']:.2f}", file=sys.stderr, flush=True)
    finally:
        sweep.shutdown()
    (args.out / f"diagnosis_{args.tag}.json").write_text(json.dumps(
        [{k: v for k, v in t.items() if k != "snapshots"} for t in trials], indent=1))
    title = f"crawler diagnosis, configuration {args.tag}"
    fig_curves(trials, args.out / f"fig_diag_{args.tag}_curves.png", title)
    fig_values(trials, args.out / f"fig_diag_{args.tag}_values.png", title)
    # a compact table: per setting, means over trials of early (blocks 1-5) and late blocks
    print("| config | method | N | block | speed/opt | abs TD used | abs TD in-window | abs TD pre-update "
          "| abs r | corr(TD used, A) | corr(TD in-window, A) | corr(TD pre-update, A) | corr(r, A) "
          "| entropy visited [nat] | distinct states in window | steps with a reward-free window |")
    print("|" + "---|" * 16)
    for m in args.methods:
        for n in args.windows:
            ts = [t for t in trials if t["method"] == m and t["window"] == n]
            nb = len(ts[0]["blocks"])
            for name, sl in (("first 5k", slice(0, max(1, nb // 4))), ("last 5k", slice(nb - max(1, nb // 4), nb))):
                def mean(k):
                    return np.mean([b[k] for t in ts for b in t["blocks"][sl]])
                print(f"| {args.tag} | {m} | {n} | {name} | {mean('speed_fraction'):.2f} | "
                      f"{mean('abs_td_used'):.3f} | {mean('abs_td_in'):.3f} | {mean('abs_td_pre'):.3f} | "
                      f"{mean('abs_reward'):.3f} | {mean('corr_td_used_adv'):.2f} | {mean('corr_td_in_adv'):.2f} | "
                      f"{mean('corr_td_pre_adv'):.2f} | {mean('corr_reward_adv'):.2f} | "
                      f"{mean('entropy_visited'):.2f} | {mean('window_distinct'):.1f} | "
                      f"{mean('zero_reward_window'):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
