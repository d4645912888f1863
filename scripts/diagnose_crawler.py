#!/usr/bin/env python3
"""Instrumented crawler trials: why the alternative critic stalls and why small windows fail.

    python scripts/diagnose_crawler.py                          # paper setting, main/alternative x N 15/60
    python scripts/diagnose_crawler.py --methods main_tuned alternative_tuned --tag tuned
    python scripts/diagnose_crawler.py --seeds 101 102 103 --steps 20000 --out docs/figures/crawler

Each trial runs the crawler plant and a kernel actor-critic built by the project's factory with
the parameters scripts/experiment_crawler.py gives the method (the same loop as kac_tools.inprocess.run_episode, without the
message layer), and records per step: the lattice state, the action, the reward, the TD error the
actor used (Eq. 44), both variants of that TD error (``in_window``: critic refitted with the
current transition, the paper's indexing; ``pre_update``: critic fitted before admitting it),
and the number of distinct states in the window. Every ``--every`` steps it stores the critic's
V over the whole 9 x 13 joint lattice (Eq. 28), the Gibbs policy's entropy on the lattice, and
the exact value function of the current policy, V^pi, solved from the plant's exact transition
table (``CrawlerPlant.table``): V^pi = (I - gamma P_pi)^-1 r_pi. The true advantage of a taken
action is A(s, a) = r(s, a) + gamma V^pi(s') - V^pi(s) (transitions are deterministic), and the
correlation of the TD error with A over each block measures how much the actor's signal says
about the action (independent truth, not the critic's own fit).

Outputs (OUT, default results/crawler_diagnosis): diagnosis_<tag>.json (per-block numbers),
fig_diag_<tag>_curves.png (TD error, corr(TD, A), entropy, visited states, speed over time) and
fig_diag_<tag>_values.png (critic V and exact V^pi over the lattice at three times).
Trials run as Ray tasks (kac_tools.sweep): ``--jobs`` at a time on a local Ray, or on a cluster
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

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
for _pkg in ("kac_controller", "crawler_sim", "tunnel_sim", "kac_tools"):
    sys.path.append(str(ROOT / "src" / _pkg))

import numpy as np  # noqa: E402


def exact_policy_value(table, probs: np.ndarray, reward_per_m: float, gamma: float) -> np.ndarray:
    """V^pi on the lattice for a stochastic policy probs[s, a] (exact linear solve)."""
    n = probs.shape[0]
    P = np.zeros((n, n))
    for a in range(probs.shape[1]):
        np.add.at(P, (np.arange(n), table.next_state[:, a]), probs[:, a])
    r = (probs * table.displacement * reward_per_m).sum(axis=1)
    return np.linalg.solve(np.eye(n) - gamma * P, r)


def run_trial(job) -> dict:
    """One instrumented trial; ``job`` = (method, N, seed, steps, every, exact optimum [m/step])."""
    method, window, seed, steps, every, opt = job
    from crawler_sim.config import CrawlerConfig
    from crawler_sim.plant import CrawlerPlant, normalize_angles
    from kac_controller import factory
    from kac_controller.interface import Observation
    from experiment_crawler import METHODS, agent_values, yaml_params
    values = agent_values(method, window, {}, yaml_params())
    kind = METHODS[method][1]
    ctl = factory.make_controller(kind, "crawler", values, seed=seed)
    ctl.reset(seed)
    cfg = CrawlerConfig()
    plant = CrawlerPlant(cfg, seed=seed)
    res = plant.reset(seed)
    table = plant.table
    lattice = np.clip(normalize_angles(cfg, table.angles), 0.0, 1.0)
    phis = np.array([ctl.features(x).copy() for x in lattice])   # features() reuses its buffer
    rpm = float(values.get("profile.reward_per_m", 100.0))
    gamma = ctl.critic.gamma
    critic = ctl.critic
    rec = {k: [] for k in ("state", "action", "reward", "td_used", "td_in", "td_pre",
                           "win_distinct", "adv")}
    snaps = []
    vpi = None
    s_idx = plant.state_index
    for t in range(steps):
        if t % every == 0:
            probs = np.array([ctl.actor.probs(p).copy() for p in phis])
            vpi = exact_policy_value(table, probs, rpm, gamma)
            ent = -(probs * np.log(np.clip(probs, 1e-300, None))).sum(axis=1)
            snaps.append({"t": t, "V_critic": critic.values(lattice).tolist() if critic.n_states else
                          [0.0] * len(lattice), "V_pi": vpi.tolist(), "entropy": ent.tolist(),
                          "pmax": probs.max(axis=1).tolist()})
        x = lattice[s_idx]
        act = ctl.act(Observation(x.copy(), {}))
        a = int(np.asarray(act.sample).ravel()[0])   # the Gibbs action index
        res = plant.step_index(a)
        s2 = plant.state_index
        r = res.displacement * rpm
        x2 = lattice[s2]
        if critic.n_states:
            v_old_next, v_old_cur = critic.value(x2), critic.value(x)
        else:
            v_old_next = v_old_cur = 0.0
        info = ctl.observe(r, Observation(x2.copy(), {}))
        td_in = r + gamma * critic.value(x2) - critic.value(x)
        rec["state"].append(s_idx)
        rec["action"].append(a)
        rec["reward"].append(r)
        rec["td_used"].append(float(info.td_error))
        rec["td_in"].append(float(td_in))
        rec["td_pre"].append(float(r + gamma * v_old_next - v_old_cur))
        w = np.round(critic.window_, 6)
        rec["win_distinct"].append(len({tuple(q) for q in w}))
        rec["adv"].append(float(r + gamma * vpi[s2] - vpi[s_idx]))
        s_idx = s2
    arr = {k: np.asarray(v, float) for k, v in rec.items()}
    # steps whose window (the last N transitions) holds no reward at all: then R = 0, A = 0,
    # V = 0 on the whole lattice and the TD error is the bare reward (0 here)
    nz = np.concatenate([[0], np.cumsum(np.abs(arr["reward"]) > 1e-12)])
    idx = np.arange(1, steps + 1)
    zero_window = (nz[idx] - nz[np.maximum(idx - window, 0)]) == 0
    nb = steps // every
    blocks = []
    for b in range(nb):
        sl = slice(b * every, (b + 1) * every)

        def corr(u, v):
            u, v = u[sl], v[sl]
            if u.std() < 1e-12 or v.std() < 1e-12:
                return 0.0
            return float(np.corrcoef(u, v)[0, 1])
        st = arr["state"][sl].astype(int)
        ent = np.asarray(snaps[b]["entropy"])
        blocks.append({
            "t_end": (b + 1) * every,
            "speed_fraction": float(arr["reward"][sl].mean() / rpm / opt),
            "abs_td_used": float(np.abs(arr["td_used"][sl]).mean()),
            "abs_td_in": float(np.abs(arr["td_in"][sl]).mean()),
            "abs_td_pre": float(np.abs(arr["td_pre"][sl]).mean()),
            "abs_reward": float(np.abs(arr["reward"][sl]).mean()),
            "corr_td_used_adv": corr(arr["td_used"], arr["adv"]),
            "corr_td_in_adv": corr(arr["td_in"], arr["adv"]),
            "corr_td_pre_adv": corr(arr["td_pre"], arr["adv"]),
            "corr_reward_adv": corr(arr["reward"], arr["adv"]),
            "entropy_visited": float(ent[st].mean()),
            "entropy_lattice": float(ent.mean()),
            "distinct_visited": int(len(set(st.tolist()))),
            "window_distinct": float(arr["win_distinct"][sl].mean()),
            "zero_reward_window": float(zero_window[sl].mean()),
            "critic_value_range": float(np.ptp(snaps[b]["V_critic"])),
            "true_value_range": float(np.ptp(snaps[b]["V_pi"])),
        })
    occ = np.zeros((3, len(lattice)))
    thirds = np.array_split(arr["state"].astype(int), 3)
    for i, part in enumerate(thirds):
        occ[i] = np.bincount(part, minlength=len(lattice)) / len(part)
    return {"method": method, "window": window, "seed": seed,
            "steps": steps, "every": every, "blocks": blocks,
            "snapshots": [snaps[0], snaps[len(snaps) // 2], snaps[-1]],
            "occupancy_thirds": occ.tolist(),
            "recoveries": int(getattr(critic, "recoveries_", 0)),
            "shape": [cfg.arm_levels, cfg.hand_levels]}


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
    from kac_tools import sweep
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
