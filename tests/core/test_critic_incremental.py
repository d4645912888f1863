"""The incremental Eq. 27 solver (``CriticConfig.solver = "incremental"``, main critic) against a
dense numpy solve of Eq. 27 at every step, and the default ``"direct"`` solver left unchanged.

Reference, independent of the implementation: the window's K rebuilt from the states the test
fed (Eq. 23), H with rows e_i - g_i e_{i+1} (Eq. 18; g_i = 0 after a termination), D (Eq. 17)
and M = diag(m_i) (m_i = 0 for a bridge row), and

    A = (eps I + K H^T D^2 M H K)^{-1} K H^T D^2 M R        (Eq. 27)

by np.linalg.solve. The incremental solver's own bound (``solver_bound_``) must stay below
``solver_tol`` and the solution within 1e-9 (relative) of the reference, on A and on the
window's values K A, at every step, with forgetting (beta < 1: the ridge ageing that makes an
exact low-rank update impossible), exact repeats, terminal rows, bridges and both fill modes.
Long runs (10^6 steps) are in scripts/bench_learner.py --accuracy, not here.
"""
import numpy as np
import pytest

from kac_controller.config import CriticConfig, KernelACConfig, RBFConfig
from kac_controller.critic import SlidingWindowCritic, discount_weights
from kac_controller.interface import Observation
from kac_controller.kernel_ac import KernelActorCritic
from kac_controller.kernels import gaussian_kernel_matrix

TOL = 1e-9


def _dense_main(X, R, g, m, cfg):
    n = len(R)
    K = gaussian_kernel_matrix(np.asarray(X), sigma=cfg.sigma)
    H = np.zeros((n, n + 1))
    H[np.arange(n), np.arange(n)] = 1.0
    H[np.arange(n), np.arange(n) + 1] = -np.asarray(g)
    w = discount_weights(n, cfg.beta) ** 2 * np.asarray(m)
    HK = H @ K
    lhs = cfg.epsilon * np.eye(n + 1) + HK.T @ (w[:, None] * HK)
    return np.linalg.solve(lhs, HK.T @ (w * np.asarray(R))), K


class _Stream:
    """The test's own record: states and (r, g, m) per transition row."""

    def __init__(self, s0, gamma):
        self.X, self.rows, self.gamma = [np.array(s0)], [], gamma

    def push(self, r, s_next, terminated=False):
        self.rows.append((r, 0.0 if terminated else self.gamma, 1.0))
        self.X.append(np.array(s_next))

    def bridge(self, s_new):
        self.rows.append((0.0, self.gamma, 0.0))
        self.X.append(np.array(s_new))

    def window(self, N):
        n = min(len(self.rows), N)
        X = np.array(self.X[len(self.X) - n - 1:])
        R, g, m = (np.array(v) for v in zip(*self.rows[len(self.rows) - n:]))
        return X, R, g, m


def _check(c, rec, cfg, worst):
    X, R, g, m = rec.window(cfg.window)
    if not m.any():
        return worst
    A_ref, K = _dense_main(X, R, g, m, cfg)
    A = c.alpha_
    nA = np.linalg.norm(A_ref)
    err_A = np.linalg.norm(A - A_ref) / nA
    err_V = np.linalg.norm(K @ (A - A_ref)) / max(np.linalg.norm(K @ A_ref), 1e-300)
    assert err_A < TOL and err_V < TOL, (err_A, err_V)
    assert c.solver_bound_ <= cfg.solver_tol
    return max(worst, err_A, err_V)


def _walk(rng, s, d, p_repeat):
    if rng.random() < p_repeat:
        return s.copy()
    return np.clip(s + 0.08 * rng.standard_normal(d), 0.0, 1.0)


@pytest.mark.parametrize("N, beta, steps", [(25, 0.95, 3000), (60, 0.999, 1500)])
def test_incremental_matches_the_dense_solve_at_every_step_with_forgetting(N, beta, steps):
    cfg = CriticConfig(method="main", window=N, beta=beta, solver="incremental",
                       rebuild_every=700)
    rng = np.random.default_rng(N)
    d = 3
    s = rng.random(d)
    c = SlidingWindowCritic(cfg, d)
    c.start(s)
    rec = _Stream(s, cfg.gamma)
    worst, iterations = 0.0, 0
    for _ in range(steps):
        s_next = _walk(rng, s, d, 0.1)
        r = -float(rng.random())
        c.push(s, r, s_next)
        rec.push(r, s_next)
        s = s_next
        worst = _check(c, rec, cfg, worst)
        iterations += c.solver_iterations_
    assert worst < TOL
    assert iterations > steps          # it does iterate (beta < 1: the ridge drifts) ...
    # ... and refactorises on its schedule, not at every step
    assert c.refactorizations_ <= steps / cfg.refactor_every + steps / 700 + 2


@pytest.mark.parametrize("fill", ["grow", "wait"])
def test_incremental_with_terminal_rows_and_bridges(fill):
    N = 12
    cfg = CriticConfig(method="main", window=N, gamma=0.8, beta=0.97, fill=fill,
                       solver="incremental", refactor_every=5, rebuild_every=400)
    rng = np.random.default_rng(7)
    d = 2
    s = rng.random(d)
    c = SlidingWindowCritic(cfg, d)
    c.start(s)
    rec = _Stream(s, cfg.gamma)
    worst, n_special = 0.0, 0
    for _ in range(2500):
        u = rng.random()
        if u < 0.08:                     # an episode boundary (after termination/truncation)
            s = rng.random(d)
            c.bridge(s)
            rec.bridge(s)
        else:
            s_next = _walk(rng, s, d, 0.2)
            term = u < 0.16
            r = float(rng.normal())
            c.push(s, r, s_next, terminated=term)
            rec.push(r, s_next, term)
            s = s_next
        if c.ready:
            worst = _check(c, rec, cfg, worst)
            n_special += c._nspecial > 0
    assert worst < TOL
    assert n_special > 1000              # terminal rows / bridges were in the window


def test_direct_is_the_default_and_unchanged():
    assert CriticConfig().solver == "direct"
    rng = np.random.default_rng(3)
    seq = [rng.random(3) for _ in range(400)]
    rewards = -rng.random(400)
    out = {}
    for label, kw in (("default", {}), ("direct", {"solver": "direct"}),
                      ("incremental", {"solver": "incremental"})):
        c = SlidingWindowCritic(CriticConfig(method="main", window=30, **kw), 3)
        c.start(seq[0])
        out[label] = np.array([c.push(seq[i], rewards[i], seq[i + 1]) for i in range(399)])
        out[label + "_A"] = c.alpha_
        if label != "incremental":
            assert c.refactorizations_ == 0 and c.solver_iterations_ == 0
            assert not any(k.startswith("_inc") or k.startswith("_i") and k[2:3].isupper()
                           for k in c.state_dict())
    assert np.array_equal(out["default"], out["direct"])            # bit for bit
    assert np.array_equal(out["default_A"], out["direct_A"])
    assert not np.array_equal(out["default"], out["incremental"])   # another computation ...
    assert np.allclose(out["default"], out["incremental"], rtol=1e-8, atol=1e-10)   # ... same TD


def test_incremental_state_dict_continues_bit_for_bit():
    cfg = KernelACConfig(critic=CriticConfig(method="main", window=20, beta=0.99,
                                             solver="incremental"),
                         features=RBFConfig(state_dim=2), seed=5)
    rng = np.random.default_rng(11)
    obs = [Observation(state=rng.random(2)) for _ in range(301)]
    rewards = -rng.random(300)
    a, b = KernelActorCritic(cfg), KernelActorCritic(cfg)
    tds_a = []
    for i in range(300):
        a.act(obs[i])
        tds_a.append(a.observe(rewards[i], obs[i + 1]).td_error)
        if i == 133:                     # mid-cycle: the factor's record is not empty
            assert a.critic._inc_rank > 0
            state = a.state_dict()
    b.load_state_dict(state)
    tds_b = []
    for i in range(134, 300):
        b.act(obs[i])
        tds_b.append(b.observe(rewards[i], obs[i + 1]).td_error)
    assert tds_b == tds_a[134:]
    assert np.array_equal(a.critic.alpha_, b.critic.alpha_)
    # a state saved by the direct solver loads into an incremental critic (it refactorises)
    d = KernelActorCritic(KernelACConfig(critic=CriticConfig(method="main", window=20,
                                                              beta=0.99),
                                         features=RBFConfig(state_dim=2), seed=5))
    for i in range(50):
        d.act(obs[i])
        d.observe(rewards[i], obs[i + 1])
    e = KernelActorCritic(cfg)
    e.load_state_dict(d.state_dict())
    e.act(obs[50])
    info = e.observe(rewards[50], obs[51])
    d.act(obs[50])
    ref = d.observe(rewards[50], obs[51])
    assert abs(info.td_error - ref.td_error) <= 1e-9 * max(1.0, abs(ref.td_error))
