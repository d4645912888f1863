"""Value estimates on chains with known V, for all three critic options.

Truths: V = (I - gamma P)^{-1} r (the Bellman equation solved directly), and for the main
critic additionally the Bellman-residual-minimisation (BRM) fixed point it is known to target
on stochastic chains: argmin_V sum_s d(s) sum_s' P(s,s') (r(s) + gamma V(s') - V(s))^2.
States are points on [0, 1] with a kernel width (0.08) narrow enough for V to be representable.

Stated tolerances (max abs error over the states; V ranges over about 1.4):
  deterministic chain:   main, lstd 1e-6;  alternative 0.15 (Eq. 29's min-norm H^+ R
                         truncates the returns of the newest states; averaged over repeats)
  random walk, gamma .5, N = 200: lstd 0.12, alternative 0.15, main 0.3 vs V (biased) and
                         0.12 vs its BRM target.
"""
import numpy as np
import pytest

from kac_controller.config import CriticConfig
from kac_controller.critic import SlidingWindowCritic

POS = np.linspace(0.0, 1.0, 5)[:, None]
R = np.array([0.0, 0.2, 0.5, 0.1, 1.0])


def _walk_P():
    n = len(POS)
    P = np.zeros((n, n))
    for i in range(n):
        P[i, max(i - 1, 0)] += 0.5
        P[i, min(i + 1, n - 1)] += 0.5
    return P


def _run(method, P, gamma, window, steps, seed, reg=1e-6):
    rng = np.random.default_rng(seed)
    c = SlidingWindowCritic(CriticConfig(method=method, window=window, gamma=gamma, beta=1.0,
                                         sigma=0.08, epsilon=reg, inverse_reg=reg,
                                         fill="wait"), 1)
    i = 2
    c.start(POS[i])
    for _ in range(steps):
        j = rng.choice(len(POS), p=P[i])
        c.push(POS[i], R[i], POS[j])
        i = j
    assert c.ready
    return c.values(POS)


@pytest.mark.parametrize("method, tol", [("main", 1e-6), ("lstd", 1e-6), ("alternative", 0.15)])
def test_deterministic_chain(method, tol):
    gamma = 0.5
    P = np.roll(np.eye(5), 1, axis=1)                    # 0 -> 1 -> ... -> 4 -> 0
    V = np.linalg.solve(np.eye(5) - gamma * P, R)
    est = _run(method, P, gamma, window=60, steps=200, seed=0,
               reg=1e-8 if method != "alternative" else 1e-3)
    assert np.abs(est - V).max() < tol


def test_deterministic_chain_alternative_exact_for_distinct_states():
    """Without repeats in the window, Eq. 29 interpolates Y = H^+ R exactly."""
    gamma = 0.5
    pos = np.linspace(0, 1, 12)[:, None]
    r = np.sin(np.arange(12))
    c = SlidingWindowCritic(CriticConfig(method="alternative", window=11, gamma=gamma,
                                         sigma=0.03, inverse_reg=1e-9), 1)
    c.start(pos[0])
    for i in range(11):
        c.push(pos[i], r[i], pos[i + 1])
    # the returns along the window, truncated by the min-norm tail: H V = R holds exactly
    v = c.values(pos)
    assert np.allclose(v[:-1] - gamma * v[1:], r[:11], atol=1e-6)


def _brm_solution(P, gamma):
    n = len(POS)
    d = np.full(n, 1.0 / n)                               # P symmetric: uniform stationary
    rows, rhs, w = [], [], []
    for s in range(n):
        for s2 in range(n):
            if P[s, s2] > 0:
                row = np.zeros(n)
                row[s] += 1.0
                row[s2] -= gamma
                rows.append(row)
                rhs.append(R[s])
                w.append(np.sqrt(d[s] * P[s, s2]))
    w = np.array(w)
    return np.linalg.lstsq(np.array(rows) * w[:, None], np.array(rhs) * w, rcond=None)[0]


@pytest.mark.parametrize("method, tol", [("lstd", 0.12), ("alternative", 0.15), ("main", 0.3)])
def test_random_walk(method, tol):
    gamma = 0.5
    P = _walk_P()
    V = np.linalg.solve(np.eye(5) - gamma * P, R)
    for seed in range(3):
        est = _run(method, P, gamma, window=200, steps=201, seed=seed,
                   reg=1e-3 if method == "alternative" else 1e-6)
        assert np.abs(est - V).max() < tol, (seed, est, V)


def test_random_walk_main_targets_the_bellman_residual_solution():
    gamma = 0.5
    P = _walk_P()
    V = np.linalg.solve(np.eye(5) - gamma * P, R)
    V_brm = _brm_solution(P, gamma)
    assert np.abs(V_brm - V).max() > 0.1               # the bias is real ...
    for seed in range(3):
        est = _run("main", P, gamma, window=200, steps=201, seed=seed)
        assert np.abs(est - V_brm).max() < 0.12        # ... and main lands on it
