"""Exact reference speeds of the crawler: the best gait (upper bound) and a random policy.

The plant is deterministic on the joint lattice: state s = (i_arm, j_hand), four actions, each
edge s -a-> s' with reward r(s, a) = the body displacement the plant computes for that step
(``CrawlerPlant.table``). The graph is strongly connected (every move is undone by the
opposite action, and clamping at the limits connects the two parity classes), so from any start
the best achievable long-run average speed equals the **maximum mean cycle**

    lambda* = max over cycles C of (1/|C|) sum_{e in C} r(e)

computed here exactly by Karp's algorithm (R. M. Karp, "A characterization of the minimum
cycle mean in a digraph", Discrete Math. 23, 1978), adapted to maxima:

    D_0(v) = 0,  D_k(v) = max_{(u,v)} D_{k-1}(u) + r(u,v),
    lambda* = max_v min_{0 <= k < n} (D_n(v) - D_k(v)) / (n - k),    n = number of states.

A cycle attaining lambda* is read off the n-edge walk that realises D_n(v*) and checked against
lambda*; a Howard policy iteration (``_howard``) gives an independent value used as a cross-
check.

The uniformly random policy's expected speed is exact from the stationary distribution pi of
the lattice random walk P(s, s') = #{a : s -a-> s'} / 4: v_rand = sum_s pi(s) mean_a r(s, a).
(For this plant it is 0 up to rounding: P is symmetric, so pi is uniform and the stationary
flow is reversible, while the reverse step traverses the same joint path backwards and
earns -r.)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from .config import CrawlerConfig
from .plant import ACTIONS, CrawlerPlant, TransitionTable

__all__ = ["Gait", "optimal_gait", "random_policy_speed", "simulate_random_policy",
           "max_mean_cycle", "path_to_state"]


@dataclass(frozen=True)
class Gait:
    """The optimal periodic gait.

    speed:      mean body displacement per step over the cycle [m/step]
    actions:    action indices into ACTIONS, one per step of the cycle
    states:     lattice state indices the cycle visits; states[k] -actions[k]-> states[k+1 mod len]
    lattice:    the same states as (i_arm, j_hand)
    angles:     the same states as joint angles (arm, hand) [rad]
    approach:   actions that bring the plant from its reset state to states[0] (shortest)
    """

    speed: float
    actions: Tuple[int, ...]
    states: Tuple[int, ...]
    lattice: Tuple[Tuple[int, int], ...]
    angles: Tuple[Tuple[float, float], ...]
    approach: Tuple[int, ...]

    @property
    def directions(self) -> Tuple[Tuple[int, int], ...]:
        """The cycle as motor directions (arm, hand)."""
        return tuple(ACTIONS[a] for a in self.actions)

    def __iter__(self):  # (speed, actions, states) unpacking as in the brief
        return iter((self.speed, self.actions, self.states))


def _edges(table: TransitionTable):
    n = table.next_state.shape[0]
    src = np.repeat(np.arange(n), 4)
    act = np.tile(np.arange(4), n)
    dst = table.next_state.reshape(-1)
    w = table.displacement.reshape(-1)
    return src, act, dst, w


def max_mean_cycle(table: TransitionTable) -> Tuple[float, List[int], List[int]]:
    """Karp's maximum mean cycle: (lambda*, cycle actions, cycle states)."""
    src, act, dst, w = _edges(table)
    n = table.next_state.shape[0]
    D = np.full((n + 1, n), -np.inf)
    pred = np.full((n + 1, n), -1, dtype=np.int64)       # edge index into src/dst
    D[0] = 0.0
    order = np.arange(src.size)
    for k in range(1, n + 1):
        cand = D[k - 1][src] + w
        # max over incoming edges: sort by (dst, cand) and take the last of each dst group
        idx = np.lexsort((cand, dst))
        last = np.r_[dst[idx][1:] != dst[idx][:-1], True]
        best = idx[last]
        D[k, dst[best]] = cand[best]
        pred[k, dst[best]] = order[best]
    ks = np.arange(n)[:, None]
    with np.errstate(invalid="ignore"):
        ratios = (D[n][None, :] - D[:n]) / (n - ks)
    ratios[~np.isfinite(ratios)] = np.inf
    per_v = ratios.min(axis=0)
    v_star = int(np.argmax(per_v))
    lam = float(per_v[v_star])
    # walk of n edges ending at v_star
    walk_v = [v_star]
    walk_e = []
    v = v_star
    for k in range(n, 0, -1):
        e = int(pred[k, v])
        walk_e.append(e)
        v = int(src[e])
        walk_v.append(v)
    walk_v.reverse()
    walk_e.reverse()                                     # walk_e[t]: walk_v[t] -> walk_v[t+1]
    best_cycle: Optional[Tuple[float, List[int], List[int]]] = None
    last_seen = {}
    for t, v in enumerate(walk_v):
        if v in last_seen:
            a = last_seen[v]
            es = walk_e[a:t]
            mean = float(np.mean(w[es]))
            if best_cycle is None or mean > best_cycle[0]:
                best_cycle = (mean, [int(act[e]) for e in es], [int(src[e]) for e in es])
        last_seen[v] = t
    if best_cycle is None or abs(best_cycle[0] - lam) > 1e-12 * max(1.0, abs(lam)):
        # fall back on policy iteration (never needed so far, kept for safety)
        lam_h, acts, states = _howard(table)
        return lam_h, acts, states
    return lam, best_cycle[1], best_cycle[2]


def _howard(table: TransitionTable, max_iter: int = 10000):
    """Howard policy iteration for the maximum mean cycle of a deterministic graph.

    Policy pi: state -> action. Each state's policy path ends in a cycle; its gain g is that
    cycle's mean, its bias h solves h(s) = r(s, pi) - g + h(next). Improve on the gain first,
    then the bias, until stable. Returns (gain, cycle actions, cycle states) of the best cycle.
    """
    nxt, r = table.next_state, table.displacement
    n = nxt.shape[0]
    pol = np.argmax(r, axis=1)
    for _ in range(max_iter):
        g = np.full(n, np.nan)
        h = np.full(n, np.nan)
        for s0 in range(n):
            if not np.isnan(g[s0]):
                continue
            path = []
            pos = {}
            s = s0
            while np.isnan(g[s]) and s not in pos:
                pos[s] = len(path)
                path.append(s)
                s = int(nxt[s, pol[s]])
            if np.isnan(g[s]):                          # found a new cycle starting at s
                cyc = path[pos[s]:]
                gain = float(np.mean([r[c, pol[c]] for c in cyc]))
                h[s] = 0.0
                g[s] = gain
                for c in reversed(cyc[1:]):
                    nx = int(nxt[c, pol[c]])
                    h[c] = r[c, pol[c]] - gain + h[nx]
                    g[c] = gain
                path = path[:pos[s]]
            for c in reversed(path):
                nx = int(nxt[c, pol[c]])
                g[c] = g[nx]
                h[c] = r[c, pol[c]] - g[nx] + h[nx]
        gq = g[nxt]                                      # (n, 4)
        hq = r - g[:, None] + h[nxt]
        new = pol.copy()
        tol = 1e-13
        for s in range(n):
            best_g = gq[s].max()
            if best_g > g[s] + tol:
                new[s] = int(np.argmax(gq[s]))
                continue
            cand = np.where(gq[s] >= g[s] - tol)[0]
            a = cand[np.argmax(hq[s, cand])]
            if hq[s, a] > h[s] + tol:
                new[s] = int(a)
        if np.array_equal(new, pol):
            break
        pol = new
    s = int(np.argmax(g))
    seen = []
    while s not in seen:
        seen.append(s)
        s = int(nxt[s, pol[s]])
    cyc = seen[seen.index(s):]
    return float(np.max(g)), [int(pol[c]) for c in cyc], cyc


def path_to_state(table: TransitionTable, start: int, goal: int) -> List[int]:
    """Shortest action sequence from lattice state ``start`` to ``goal`` (breadth-first)."""
    if start == goal:
        return []
    prev = {start: None}
    frontier = [start]
    while frontier:
        nxt_frontier = []
        for s in frontier:
            for a in range(4):
                s2 = int(table.next_state[s, a])
                if s2 not in prev:
                    prev[s2] = (s, a)
                    if s2 == goal:
                        acts = []
                        while prev[s2] is not None:
                            s2, a2 = prev[s2]
                            acts.append(a2)
                        return acts[::-1]
                    nxt_frontier.append(s2)
        frontier = nxt_frontier
    raise ValueError(f"state {goal} is not reachable from {start}")


def optimal_gait(config: Optional[CrawlerConfig] = None, plant: Optional[CrawlerPlant] = None) -> Gait:
    """The exact best periodic gait of the plant (maximum mean cycle, see module docstring).

    The cycle is rotated to start at the state the reset state reaches first (shortest
    approach; ties broken by the lower state index).
    """
    plant = plant if plant is not None else CrawlerPlant(config)
    cfg, table = plant.config, plant.table
    lam, acts, states = max_mean_cycle(table)
    i0, j0 = cfg.initial_index
    start = i0 * cfg.hand_levels + j0
    approaches = [(len(path_to_state(table, start, s)), s, k) for k, s in enumerate(states)]
    _, _, k0 = min(approaches)
    acts = acts[k0:] + acts[:k0]
    states = states[k0:] + states[:k0]
    lattice = tuple(divmod(s, cfg.hand_levels) for s in states)
    angles = tuple((float(table.angles[s, 0]), float(table.angles[s, 1])) for s in states)
    return Gait(speed=lam, actions=tuple(acts), states=tuple(states), lattice=lattice,
                angles=angles, approach=tuple(path_to_state(table, start, states[0])))


def random_policy_speed(config: Optional[CrawlerConfig] = None,
                        plant: Optional[CrawlerPlant] = None) -> float:
    """Exact long-run mean speed [m/step] of the uniformly random policy (each of the 4 actions
    with probability 1/4): sum_s pi(s) mean_a r(s, a), pi the stationary distribution of the
    lattice random walk (unique: the walk is irreducible)."""
    plant = plant if plant is not None else CrawlerPlant(config)
    t = plant.table
    n = t.next_state.shape[0]
    P = np.zeros((n, n))
    for a in range(4):
        np.add.at(P, (np.arange(n), t.next_state[:, a]), 0.25)
    # pi (P - I) = 0, sum pi = 1
    A = np.vstack([(P - np.eye(n)).T, np.ones((1, n))])
    b = np.zeros(n + 1)
    b[-1] = 1.0
    pi, *_ = np.linalg.lstsq(A, b, rcond=None)
    return float(pi @ t.displacement.mean(axis=1))


def simulate_random_policy(config: Optional[CrawlerConfig] = None, steps: int = 100_000,
                           seed: int = 0, plant: Optional[CrawlerPlant] = None) -> float:
    """Mean speed [m/step] of a seeded uniformly random policy run through the plant from reset
    (a Monte-Carlo check of ``random_policy_speed``)."""
    plant = plant if plant is not None else CrawlerPlant(config)
    t = plant.table
    rng = np.random.default_rng(seed)
    acts = rng.integers(0, 4, steps)
    i0, j0 = plant.config.initial_index
    s = i0 * plant.config.hand_levels + j0
    total = 0.0
    nxt, disp = t.next_state, t.displacement
    for a in acts:
        total += disp[s, a]
        s = nxt[s, a]
    return total / steps
