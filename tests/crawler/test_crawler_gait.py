"""The exact optimum and the random-policy reference, checked through the plant itself."""
import numpy as np
import pytest

from crawler_sim import ACTIONS, CrawlerConfig, CrawlerPlant, optimal_gait, random_policy_speed
from crawler_sim.gait import _howard, max_mean_cycle, simulate_random_policy

CFG = CrawlerConfig()
PLANT = CrawlerPlant(CFG, seed=0)
TABLE = PLANT.table
GAIT = optimal_gait(plant=PLANT)


def test_gait_is_a_consistent_cycle():
    speed, actions, states = GAIT
    assert len(actions) == len(states) >= 2
    for k, (s, a) in enumerate(zip(states, actions)):
        assert TABLE.next_state[s, a] == states[(k + 1) % len(states)]
    assert speed > 0


def test_optimum_is_achieved_by_replaying_the_gait_through_the_plant():
    plant = CrawlerPlant(CFG, seed=5)
    plant.reset()
    for a in GAIT.approach:
        plant.step(ACTIONS[a])
    assert plant.state_index == GAIT.states[0]
    for rep in range(5):
        x0 = plant.body_position
        for k, d in enumerate(GAIT.directions):
            assert plant.state_index == GAIT.states[k]
            plant.step(d)
        mean = (plant.body_position - x0) / len(GAIT.actions)
        assert mean == pytest.approx(GAIT.speed, rel=1e-12, abs=1e-15)


def test_karp_and_howard_agree():
    lam, _, _ = max_mean_cycle(TABLE)
    lam_h, acts, states = _howard(TABLE)
    assert lam == pytest.approx(lam_h, rel=1e-12)
    assert np.mean([TABLE.displacement[s, a] for s, a in zip(states, acts)]) == pytest.approx(lam)


def test_no_closed_walk_up_to_length_8_beats_the_optimum():
    """Exhaustive: every action sequence of length L <= 8 from every state; those that return
    to their start are closed walks (unions of cycles) and their mean cannot exceed lambda*."""
    nxt, r = TABLE.next_state, TABLE.displacement
    best = -np.inf
    for L in range(1, 9):
        s = np.repeat(np.arange(CFG.n_states), 4 ** L)
        start = s.copy()
        codes = np.tile(np.arange(4 ** L), CFG.n_states)
        total = np.zeros(s.size)
        for k in range(L):
            a = (codes >> (2 * k)) & 3
            total += r[s, a]
            s = nxt[s, a]
        closed = s == start
        best = max(best, float(total[closed].max() / L))
    assert best <= GAIT.speed * (1 + 1e-12)
    if len(GAIT.actions) <= 8:
        assert best == pytest.approx(GAIT.speed, rel=1e-12)


def test_no_random_policy_or_random_long_cycle_beats_the_optimum():
    rng = np.random.default_rng(0)
    nxt, r = TABLE.next_state, TABLE.displacement
    n = CFG.n_states
    # random deterministic stationary policies: each ends in a cycle; its mean <= lambda*
    for _ in range(2000):
        pol = rng.integers(0, 4, n)
        s = int(rng.integers(n))
        seen = {}
        path = []
        while s not in seen:
            seen[s] = len(path)
            path.append(s)
            s = int(nxt[s, pol[s]])
        cyc = path[seen[s]:]
        assert np.mean([r[c, pol[c]] for c in cyc]) <= GAIT.speed * (1 + 1e-12)
    # greedy-perturbed policies near the optimum and long random walks closed back on themselves
    for _ in range(500):
        s0 = int(rng.integers(n))
        s = s0
        total, steps = 0.0, 0
        for _ in range(int(rng.integers(10, 60))):
            a = int(rng.integers(4))
            total += r[s, a]
            s = int(nxt[s, a])
            steps += 1
        # close the walk by the shortest way home (still a closed walk through the plant)
        from crawler_sim.gait import path_to_state
        for a in path_to_state(TABLE, s, s0):
            total += r[s, a]
            s = int(nxt[s, a])
            steps += 1
        assert total / steps <= GAIT.speed * (1 + 1e-12)


def test_random_policy_speed_exact_and_simulated():
    v = random_policy_speed(plant=PLANT)
    assert abs(v) < 1e-12                      # symmetric walk, antisymmetric rewards
    sim = simulate_random_policy(plant=PLANT, steps=200_000, seed=1)
    # per-step std of r is < 0.02 m; the mean of 2e5 correlated steps is well within 2e-4
    assert abs(sim - v) < 2e-4
    assert GAIT.speed > 20 * 2e-4


def test_optimum_for_a_different_lattice():
    """The machinery works for another model too (finer lattice): replay matches."""
    cfg = CrawlerConfig(arm_levels=5, hand_levels=7)
    plant = CrawlerPlant(cfg)
    g = optimal_gait(plant=plant)
    plant.reset()
    for a in g.approach:
        plant.step_index(a)
    x0 = plant.body_position
    for a in g.actions:
        plant.step_index(a)
    assert (plant.body_position - x0) / len(g.actions) == pytest.approx(g.speed, rel=1e-12)
    assert g.speed == pytest.approx(_howard(plant.table)[0], rel=1e-12)
