"""The incremental sliding-window critic against dense, directly solved references.

References (independent of the implementation's update formulas):
* K: rebuilt from the window states (Eq. 23).
* main (Eq. 27): the stacked ridge least-squares problem [D H K; sqrt(eps) I] A ~ [D R; 0]
  (Eqs. 12/16 plus the ridge), solved by np.linalg.lstsq.
* alternative (Eq. 29): (K + cI)^-1 pinv(DH) D R with np.linalg.pinv / np.linalg.inv.
* lstd: (Phi^T D^2 H K + eps I)^-1 Phi^T D^2 R with Phi = K[:N], np.linalg.solve.
"""
import numpy as np
import pytest

from kac_controller.config import CriticConfig
from kac_controller.critic import (SlidingWindowCritic, bellman_matrix, discount_weights,
                                   min_norm_bellman_solution)
from kac_controller.kernels import gaussian_kernel_matrix


def _stream(rng, n, d=2, p_repeat=0.3):
    """States in [0,1]^d with exact repeats (a state is held with probability p_repeat)."""
    s = rng.random(d)
    out = [s]
    for _ in range(n):
        s = s.copy() if rng.random() < p_repeat else rng.random(d)
        out.append(s)
    return out


def _reference(method, X, R, cfg):
    n = len(R)
    K = gaussian_kernel_matrix(X, sigma=cfg.sigma)
    H = bellman_matrix(n, cfg.gamma)
    D = np.diag(discount_weights(n, cfg.beta))
    if method == "main":
        lhs = np.vstack([D @ H @ K, np.sqrt(cfg.epsilon) * np.eye(n + 1)])
        rhs = np.concatenate([D @ R, np.zeros(n + 1)])
        return np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    if method == "alternative":
        return np.linalg.inv(K + cfg.inverse_reg * np.eye(n + 1)) @ np.linalg.pinv(D @ H) @ D @ R
    Phi = K[:n]
    return np.linalg.solve(Phi.T @ D @ D @ H @ K + cfg.epsilon * np.eye(n + 1),
                           Phi.T @ D @ D @ R)


@pytest.mark.parametrize("rebuild_every", [0, 7])
@pytest.mark.parametrize("method", ["main", "alternative", "lstd"])
def test_incremental_kernel_matrix_and_solution_match_dense_reference(method, rebuild_every):
    # every step is checked, so the solves right after a periodic rebuild are covered too
    rng = np.random.default_rng(1)
    cfg = CriticConfig(method=method, window=12, gamma=0.8, beta=0.97, sigma=0.3,
                       epsilon=1e-2, inverse_reg=1e-2, rebuild_every=rebuild_every)
    c = SlidingWindowCritic(cfg, 2)
    states = _stream(rng, 600)
    rewards = rng.normal(size=600)
    c.start(states[0])
    worst_k = worst_a = 0.0
    for t in range(600):
        c.push(states[t], rewards[t], states[t + 1])
        n = min(t + 1, cfg.window)
        X = np.array(states[t + 1 - n: t + 2])
        R = rewards[t + 1 - n: t + 1]
        assert np.array_equal(c.window_, X)
        assert np.array_equal(c.rewards_, R)
        K = gaussian_kernel_matrix(X, sigma=cfg.sigma)
        worst_k = max(worst_k, np.abs(c.kernel_matrix() - K).max())
        A = _reference(method, X, R, cfg)
        worst_a = max(worst_a, np.abs(c.alpha_ - A).max() / (1.0 + np.abs(A).max()))
    assert worst_k < 1e-12
    assert worst_a < 1e-7


@pytest.mark.parametrize("method", ["main", "alternative", "lstd"])
def test_value_and_td_error_definitions(method):
    rng = np.random.default_rng(2)
    cfg = CriticConfig(method=method, window=8, sigma=0.3)
    c = SlidingWindowCritic(cfg, 1)
    states = _stream(rng, 30, d=1, p_repeat=0.0)
    c.start(states[0])
    for t in range(30):
        td = c.push(states[t], -1.0 + t * 0.01, states[t + 1])
        A, X = c.alpha_, c.window_
        q = rng.random(1)
        v_direct = sum(A[i] * np.exp(-np.sum((X[i] - q) ** 2) / (2 * 0.3 ** 2))
                       for i in range(len(A)))
        assert abs(c.value(q) - v_direct) < 1e-10                     # Eq. 28
        assert abs(c.values(q[None])[0] - v_direct) < 1e-10
        # Eq. 44 with the paper's indexing: V fitted on the window that contains (s_t, r_t)
        expected = -1.0 + t * 0.01 + cfg.gamma * c.value(states[t + 1]) - c.value(states[t])
        assert abs(td - expected) < 1e-9
        assert abs(c.last_value_ - c.value(states[t + 1])) < 1e-9


def test_pre_update_td_uses_the_previous_fit():
    rng = np.random.default_rng(3)
    cfg = CriticConfig(window=6, td_error="pre_update")
    c = SlidingWindowCritic(cfg, 1)
    states = _stream(rng, 20, d=1, p_repeat=0.0)
    c.start(states[0])
    for t in range(20):
        expected = 0.5 + cfg.gamma * c.value(states[t + 1]) - c.value(states[t])
        td = c.push(states[t], 0.5, states[t + 1])
        assert abs(td - expected) < 1e-10


def test_recursive_inverse_matches_direct_inverse_over_10000_slides():
    rng = np.random.default_rng(4)
    N, c_reg = 10, 1e-3
    cfg = CriticConfig(method="alternative", window=N, inverse_reg=c_reg, rebuild_every=0)
    c = SlidingWindowCritic(cfg, 2)
    # a small lattice so exact repeats (and near-singular K) are frequent
    lattice = rng.random((6, 2))
    s = lattice[0]
    c.start(s)
    worst = 0.0
    n_slides = 12000
    for t in range(n_slides):
        s2 = lattice[rng.integers(6)] if rng.random() < 0.7 else rng.random(2)
        c.push(s, rng.normal(), s2)
        s = s2
        if t % 97 == 0 or t == n_slides - 1:
            sl = c._time_slots()
            Kinv = c._Kinv[np.ix_(sl, sl)]
            X = c.window_
            direct = np.linalg.inv(gaussian_kernel_matrix(X, sigma=cfg.sigma)
                                   + c_reg * np.eye(len(X)))
            worst = max(worst, np.abs(Kinv - direct).max() / np.abs(direct).max())
    assert c._slides == n_slides and c.recoveries_ == 0   # the recursion alone, no rebuilds
    assert worst < 1e-8                                    # measured ~3e-10


def test_alternative_pseudo_inverse_is_independent_of_beta():
    for n in (1, 2, 5, 17):
        H = bellman_matrix(n, 0.7)
        D = np.diag(discount_weights(n, 0.9))
        R = np.random.default_rng(n).normal(size=n)
        Y = np.linalg.pinv(D @ H) @ D @ R
        assert np.allclose(Y, np.linalg.pinv(H) @ R, atol=1e-10)
        assert np.allclose(Y, min_norm_bellman_solution(R, 0.7), atol=1e-10)
        assert np.allclose(H @ Y, R, atol=1e-10)


@pytest.mark.parametrize("method", ["main", "alternative", "lstd"])
def test_rebuild_removes_nothing_but_drift(method):
    rng = np.random.default_rng(5)
    states = _stream(rng, 400)
    rewards = rng.normal(size=400)
    out = []
    for every in (0, 37):
        c = SlidingWindowCritic(CriticConfig(method=method, window=15, rebuild_every=every,
                                             epsilon=1e-2, inverse_reg=1e-2), 2)
        c.start(states[0])
        for t in range(400):
            c.push(states[t], rewards[t], states[t + 1])
        out.append(c.alpha_)
    assert np.abs(out[0] - out[1]).max() < 1e-8 * (1 + np.abs(out[0]).max())


@pytest.mark.parametrize("method", ["main", "alternative", "lstd"])
def test_fill_modes(method):
    rng = np.random.default_rng(6)
    states = _stream(rng, 12, d=1, p_repeat=0.0)
    grow = SlidingWindowCritic(CriticConfig(method=method, window=8, fill="grow"), 1)
    wait = SlidingWindowCritic(CriticConfig(method=method, window=8, fill="wait"), 1)
    grow.start(states[0])
    wait.start(states[0])
    for t in range(12):
        grow.push(states[t], 1.0, states[t + 1])
        wait.push(states[t], 1.0, states[t + 1])
        assert grow.ready
        assert wait.ready == (t >= 7)
        assert grow.n_transitions == wait.n_transitions == min(t + 1, 8)
        if t < 7:
            assert np.all(wait.alpha_ == 0.0)
            assert wait.value(states[t]) == 0.0
            assert np.any(grow.alpha_ != 0.0)
    assert np.allclose(grow.alpha_, wait.alpha_, atol=1e-9)


def test_corner_trap_and_the_skip_repeats_remedy():
    """Without the remedy a stuck state fills the window, V there -> r/(1-gamma) = 0 and the TD
    error vanishes; with skip_repeats the window keeps its earlier, informative states."""
    rng = np.random.default_rng(7)
    N = 10
    path = [rng.random(2) for _ in range(15)]
    corner = np.array([1.0, 1.0])
    results = {}
    for skip in (False, True):
        c = SlidingWindowCritic(CriticConfig(window=N, gamma=0.9, skip_repeats=skip), 2)
        s = path[0]
        c.start(s)
        for s2 in path[1:]:
            c.push(s, 1.0, s2)
            s = s2
        c.push(s, 0.0, corner)
        tds, admitted = [], []
        for _ in range(3 * N):
            tds.append(c.push(corner, 0.0, corner))
            admitted.append(c.admitted_)
        distinct = len({tuple(x) for x in c.window_})
        results[skip] = (np.abs(tds[-5:]).max(), distinct, admitted)
    td_trap, distinct_trap, adm_trap = results[False]
    td_fix, distinct_fix, adm_fix = results[True]
    assert all(adm_trap) and distinct_trap == 1 and td_trap < 1e-6
    assert adm_fix[0] and not any(adm_fix[1:])      # one self-loop admitted, then skipped
    assert distinct_fix > N // 2
    assert td_fix > 1e-3


@pytest.mark.parametrize("method", ["main", "alternative", "lstd"])
def test_state_dict_round_trip_continues_identically(method):
    rng = np.random.default_rng(8)
    states = _stream(rng, 80)
    rewards = rng.normal(size=80)
    cfg = CriticConfig(method=method, window=9)
    a = SlidingWindowCritic(cfg, 2)
    a.start(states[0])
    for t in range(40):
        a.push(states[t], rewards[t], states[t + 1])
    b = SlidingWindowCritic(cfg, 2)
    b.load_state_dict(a.state_dict())
    for t in range(40, 80):
        assert a.push(states[t], rewards[t], states[t + 1]) == \
            b.push(states[t], rewards[t], states[t + 1])
    assert np.array_equal(a.alpha_, b.alpha_)
    with pytest.raises(ValueError):
        SlidingWindowCritic(CriticConfig(method=method, window=5), 2).load_state_dict(
            a.state_dict())


@pytest.mark.parametrize("method", ["main", "lstd"])
def test_lazy_ageing_scale_renormalises_without_loss(method):
    """beta = 0.8: the stored scale beta^(2t) underflows past 1e-150 several times in 1200
    slides and is folded back into the matrix; the solution still matches the dense one."""
    rng = np.random.default_rng(9)
    cfg = CriticConfig(method=method, window=10, gamma=0.7, beta=0.8, epsilon=1e-2,
                       rebuild_every=0)
    c = SlidingWindowCritic(cfg, 2)
    states = _stream(rng, 1200)
    rewards = rng.normal(size=1200)
    c.start(states[0])
    scales = []
    for t in range(1200):
        c.push(states[t], rewards[t], states[t + 1])
        scales.append(c._gscale)
        if t in (300, 1199):
            X = np.array(states[t + 1 - 10: t + 2])
            A = _reference(method, X, rewards[t + 1 - 10: t + 1], cfg)
            assert np.abs(c.alpha_ - A).max() / (1 + np.abs(A).max()) < 1e-7
    assert max(np.diff(np.log(scales))) > 100          # at least one renormalisation happened
