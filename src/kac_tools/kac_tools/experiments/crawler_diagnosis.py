"""Instrumented crawler trials (scripts/diagnose_crawler.py): why the alternative critic
stalls and why small windows fail.

A trial runs the crawler plant and a kernel actor-critic built by the project's factory with
the parameters the crawler experiment gives the method (kac_tools.experiments.crawler_trials.agent_values;
the loop of kac_tools.runs.inprocess.run_episode without the message layer) and records per step
the TD error the actor used (Eq. 44), both variants of it (``in_window``: the critic refitted
with the current transition, the paper's indexing; ``pre_update``: fitted before admitting
it) and the true advantage A(s, a) = r + gamma V^pi(s') - V^pi(s) from the exact value of the
current policy (:func:`exact_policy_value`, the plant's transition table), per block of
``every`` steps.
"""
from __future__ import annotations

import numpy as np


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
    from kac_tools.experiments.crawler_trials import METHODS, agent_values, yaml_params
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
