"""The vector Gaussian actor (action_dim d > 1) and the tanh bound, against independent truth:
finite differences of the log-density, scipy's multivariate normal, sample moments, the
mappings' closed forms; and the scalar path (the paper's tunnel actor) against a verbatim copy
of the formulas it had before the vector actor was added, bit for bit."""
import math

import numpy as np
import pytest
from scipy.linalg import get_blas_funcs
from scipy.stats import multivariate_normal

from kac_controller import persistence
from kac_controller.actors import GaussianActor, VectorGaussianActor, make_actor
from kac_controller.config import (CriticConfig, GaussianActorConfig, KernelACConfig,
                                   NACConfig, RBFConfig)
from kac_controller.interface import Observation
from kac_controller.kernel_ac import KernelActorCritic
from kac_controller.nac import RLSNaturalActorCritic


def _fd_grad(f, theta, h=1e-6):
    g = np.zeros_like(theta)
    it = np.nditer(theta, flags=["multi_index"])
    for _ in it:
        idx = it.multi_index
        old = theta[idx]
        theta[idx] = old + h
        fp = f()
        theta[idx] = old - h
        fm = f()
        theta[idx] = old
        g[idx] = (fp - fm) / (2 * h)
    return g


def _vector(d=3, n=5, **kw):
    kw = {"low": -1.0, "high": 1.0, "integer": False, "sigma_a": 0.7, **kw}
    return GaussianActor(GaussianActorConfig(action_dim=d, **kw), n)


# ------------------------------------------------------------------ the policy itself

def test_action_dim_selects_the_vector_actor():
    assert type(GaussianActor(GaussianActorConfig(), 4)) is GaussianActor
    v = GaussianActor(GaussianActorConfig(action_dim=3), 4)
    assert type(v) is VectorGaussianActor and v.theta_.shape == (4, 3) and v.n_params == 12
    assert type(make_actor(GaussianActorConfig(action_dim=2), 4)) is VectorGaussianActor
    with pytest.raises(ValueError, match="action_dim"):
        GaussianActorConfig(action_dim=0)
    with pytest.raises(ValueError, match="bound"):
        GaussianActorConfig(bound="sigmoid")
    import dataclasses
    with pytest.raises(ValueError, match="action_dim"):
        v.set_config(dataclasses.replace(v.config, action_dim=2))


@pytest.mark.parametrize("bound", ["clip", "tanh"])
def test_vector_score_matches_finite_differences_of_the_log_density(bound):
    rng = np.random.default_rng(0)
    actor = _vector(bound=bound, offset=0.3)
    actor.theta_[:] = rng.normal(size=actor.theta_.shape)
    for _ in range(5):
        phi = rng.random(5)
        a = actor.sample(phi, rng)
        fd = _fd_grad(lambda: actor.log_prob(phi, a), actor.theta_)
        assert np.allclose(actor.score(phi, a), fd, rtol=1e-6, atol=1e-8)
        # log pi is the density of N(mu, sigma_a^2 I) (Eq. 46 per component), from scipy
        mu = 0.3 + actor.theta_.T @ phi
        ref = multivariate_normal(mean=mu, cov=0.49 * np.eye(3)).logpdf(a)
        assert actor.log_prob(phi, a) == pytest.approx(ref, abs=1e-12)


def test_vector_sample_moments():
    rng = np.random.default_rng(2)
    actor = _vector(d=3, n=2, sigma_a=0.7, offset=0.5)
    actor.theta_[:] = [[1.0, -2.0, 0.0], [0.5, 0.25, 3.0]]
    phi = np.array([0.5, 0.2])
    n = 40000
    a = np.array([actor.sample(phi, rng) for _ in range(n)])
    mu = np.array([0.5 + 0.5 + 0.1, 0.5 - 1.0 + 0.05, 0.5 + 0.6])
    assert np.abs(a.mean(0) - mu).max() < 4 * 0.7 / math.sqrt(n)
    cov = np.cov(a.T)
    assert np.abs(np.diag(cov) - 0.49).max() < 4 * 0.49 * math.sqrt(2 / n)
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 4 * 0.49 / math.sqrt(n)


def test_clip_and_tanh_mappings_exact_values():
    clip = _vector(d=3, low=-1.0, high=1.0)
    assert clip.applied([-2.0, 0.3, 5.0]).tolist() == [-1.0, 0.3, 1.0]
    rounded = _vector(d=3, low=0.0, high=32.0, integer=True)
    assert rounded.applied([14.5, 15.5, -3.0]).tolist() == [14.0, 16.0, 0.0]   # half to even
    tanh = _vector(d=4, low=-2.0, high=6.0, bound="tanh")
    a = np.array([0.0, math.atanh(0.5), -40.0, 40.0])
    # g(a) = low + (high - low) (tanh(a) + 1) / 2: 2, -2 + 8 * 0.75, low, high
    assert tanh.applied(a) == pytest.approx([2.0, 4.0, -2.0, 6.0], abs=1e-12)
    ref = [-2.0 + 8.0 * (math.tanh(x) + 1.0) / 2.0 for x in a]
    assert tanh.applied(a).tolist() == ref
    assert tanh.applied([0.0, 0.0, 0.0, 0.0]).tolist() == [2.0] * 4
    # the scalar actor maps with the same g
    s_tanh = GaussianActor(GaussianActorConfig(low=-2.0, high=6.0, integer=False,
                                               bound="tanh"), 3)
    for x in a:
        assert s_tanh.applied(x)[0] == -2.0 + 8.0 * (math.tanh(x) + 1.0) / 2.0
    s_int = GaussianActor(GaussianActorConfig(low=0.0, high=32.0, bound="tanh"), 3)
    assert s_int.applied(0.0)[0] == 16.0 and s_int.applied(math.atanh(0.5))[0] == 24.0


def test_vector_step_is_eq_43():
    rng = np.random.default_rng(5)
    a1, a2 = _vector(alpha=0.3, offset=0.1), _vector(alpha=0.3, offset=0.1)
    for _ in range(10):
        phi = rng.random(5)
        a = a1.sample(phi, rng)
        td = rng.normal()
        expected = a1.theta_ + 0.3 * td * np.outer(phi, a - a1.mean(phi)) / 0.49
        a1.update(td, a1.score(phi, a).copy())
        a2.step(phi, a, a2.mean(phi), td)
        assert np.allclose(a1.theta_, expected, rtol=1e-13, atol=1e-15)
        assert np.allclose(a2.theta_, expected, rtol=1e-13, atol=1e-15)


# ------------------------------------------------------------------ in a controller

def _kac(actor_cfg, seed=1, window=10, state_dim=2):
    return KernelActorCritic(KernelACConfig(critic=CriticConfig(window=window), actor=actor_cfg,
                                            features=RBFConfig(state_dim=state_dim, per_dim=3),
                                            seed=seed))


@pytest.mark.parametrize("bound", ["clip", "tanh"])
def test_greedy_is_the_mean_mapped_the_same_way(bound):
    cfg = GaussianActorConfig(action_dim=3, low=-1.0, high=1.0, integer=False, sigma_a=0.5,
                              bound=bound)
    ctl = _kac(cfg)
    rng = np.random.default_rng(3)
    ctl.actor.theta_[:] = rng.normal(size=ctl.actor.theta_.shape)
    s = np.array([0.2, 0.9])
    mu = ctl.actor.theta_.T @ ctl.features(s)
    g = np.clip(mu, -1, 1) if bound == "clip" else -1.0 + 2.0 * (np.tanh(mu) + 1.0) / 2.0
    before = ctl.rng.bit_generator.state
    greedy = ctl.greedy_action(Observation(s))
    assert np.allclose(greedy.sample, mu, atol=1e-14) and greedy.sample.shape == (3,)
    assert np.allclose(greedy.applied, g, atol=1e-14)
    ctl.explore = False
    act = ctl.act(Observation(s))
    assert np.array_equal(act.sample, greedy.sample) and np.array_equal(act.applied,
                                                                        greedy.applied)
    assert ctl.rng.bit_generator.state == before          # no noise drawn


def test_vector_controller_samples_mu_plus_noise():
    """One standard normal per component from the controller's RNG, after mu(s)."""
    cfg = GaussianActorConfig(action_dim=2, low=-1.0, high=1.0, integer=False, sigma_a=0.3)
    ctl = _kac(cfg, seed=4)
    ctl.actor.theta_[:] = np.random.default_rng(0).normal(size=ctl.actor.theta_.shape)
    twin = np.random.Generator(np.random.PCG64(4))
    for s in (np.array([0.5, 0.5]), np.array([0.1, 0.8])):
        mu = ctl.actor.theta_.T @ ctl.features(s)
        a = ctl.act(Observation(s))
        assert np.array_equal(a.sample, mu + 0.3 * twin.standard_normal(2))
        assert np.array_equal(a.applied, np.clip(a.sample, -1.0, 1.0))
        ctl.observe(0.0, Observation(s))


def test_vector_path_at_one_component_equals_the_scalar_path():
    """A VectorGaussianActor built with action_dim 1 follows the scalar actor's trajectory up
    to rounding (the same sample stream, Eq. 43 step and TD errors)."""
    cfg = GaussianActorConfig(low=-1.0, high=1.0, integer=False, sigma_a=0.3, alpha=0.005,
                              bound="tanh")
    a, b = _kac(cfg, seed=1, state_dim=1), _kac(cfg, seed=1, state_dim=1)
    b._init_policy(VectorGaussianActor(cfg, b.features.n_features), b.features, 1)
    assert b._vector and b.actor.theta_.shape == (4, 1)
    rng = np.random.default_rng(0)
    s = rng.random(1)
    for _ in range(300):
        x, y = a.act(Observation(s)), b.act(Observation(s))
        assert x.sample == pytest.approx(y.sample, abs=1e-12)
        assert x.applied == pytest.approx(y.applied, abs=1e-12)
        r = -float((x.applied[0] - (s[0] - 0.5)) ** 2) / 0.09
        s = rng.random(1)
        a.observe(r, Observation(s))
        b.observe(r, Observation(s))
    assert np.abs(a.theta_ - b.theta_[:, 0]).max() < 1e-12


@pytest.mark.parametrize("bound", ["clip", "tanh"])
def test_vector_policy_improves_on_a_task_with_a_known_best_action(bound):
    """Contextual task (as tests/core/test_learning.py): s ~ U[0, 1] afresh each step, best
    action a*(s) = (-0.5 + s, 0.6 - 0.8 s), r = -||g(a) - a*(s)||^2 / 0.2^2. Quality = mean over
    a grid of max_i |g(mu(s))_i - a*_i(s)|: 0.356 at the start (mu = 0); required < half."""
    feats = RBFConfig(state_dim=1, per_dim=5, width=0.25)
    grid = np.linspace(0.0, 1.0, 11)

    def best(s):
        return np.array([-0.5 + s, 0.6 - 0.8 * s])

    def quality(ctl):
        return float(np.mean([np.abs(ctl.actor.applied(ctl.actor.mean(
            ctl.features(np.array([g])))) - best(g)).max() for g in grid]))

    for seed in range(3):
        ctl = KernelActorCritic(KernelACConfig(
            critic=CriticConfig(window=20), features=feats, seed=seed,
            actor=GaussianActorConfig(action_dim=2, low=-1.0, high=1.0, integer=False,
                                      sigma_a=0.2, alpha=0.001, bound=bound)))
        rng = np.random.default_rng(100 + seed)
        q0 = quality(ctl)
        s = rng.random(1)
        for _ in range(2000):
            a = ctl.act(Observation(s))
            r = -float(np.sum(((a.applied - best(s[0])) / 0.2) ** 2))
            s = rng.random(1)
            ctl.observe(r, Observation(s))
        q1 = quality(ctl)
        assert q0 == pytest.approx(0.356, abs=1e-3)
        assert q1 < 0.5 * q0, (seed, q0, q1)


def test_vector_save_load_continue_is_identical_and_shapes(tmp_path):
    cfg = GaussianActorConfig(action_dim=3, low=-1.0, high=1.0, integer=False, sigma_a=0.4,
                              alpha=0.05, bound="tanh")
    rng = np.random.default_rng(0)
    states = rng.random((60, 2))

    def run(ctl, k0, k1):
        out = []
        for k in range(k0, k1):
            a = ctl.act(Observation(states[k]))
            out.append(a.sample.copy())
            ctl.observe(-float(a.applied.sum()), Observation(states[k + 1]))
        return out

    ref = _kac(cfg, seed=7)
    full = run(ref, 0, 40)
    ctl = _kac(cfg, seed=7)
    first = run(ctl, 0, 20)
    ctl.act(Observation(states[20]))                     # a pending (s_t, a_t): arrays of 3
    d = ctl.state_dict()
    assert np.asarray(d["pending_a"]).shape == (3,) and d["actor.theta"].shape == (10, 3)
    persistence.save_controller_state(ctl, tmp_path / "v.npz")
    back = _kac(cfg, seed=99)
    persistence.load_controller_state(back, tmp_path / "v.npz")
    assert np.array_equal(back.theta_, ctl.theta_)
    back.observe(-float(back.actor.applied(back._a_t).sum()), Observation(states[21]))
    ref2 = _kac(cfg, seed=7)
    run(ref2, 0, 20)
    ref2.act(Observation(states[20]))
    ref2.observe(-float(ref2.actor.applied(ref2._a_t).sum()), Observation(states[21]))
    rest_a, rest_b = run(back, 21, 40), run(ref2, 21, 40)
    assert all(np.array_equal(x, y) for x, y in zip(rest_a, rest_b))
    assert all(np.array_equal(x, y) for x, y in zip(first, full[:20]))
    # a scalar learner's state does not fit a vector learner: refused with the reason
    scalar = _kac(GaussianActorConfig(low=-1.0, high=1.0, integer=False), seed=7)
    scalar.act(Observation(states[0]))
    with pytest.raises(ValueError, match="action_dim 3"):
        _kac(cfg).load_state_dict(scalar.state_dict())


def test_nac_takes_the_vector_actor():
    cfg = GaussianActorConfig(action_dim=2, low=-1.0, high=1.0, integer=False, sigma_a=0.5)
    f = RBFConfig(state_dim=2, per_dim=3)
    ctl = RLSNaturalActorCritic(NACConfig(actor=cfg, features=f, critic_features=f, seed=1,
                                          warmup=2))
    assert ctl.n_w == 20
    rng = np.random.default_rng(1)
    s = rng.random(2)
    for _ in range(30):
        a = ctl.act(Observation(s))
        s = rng.random(2)
        info = ctl.observe(-float(np.sum(a.applied ** 2)), Observation(s))
    assert info.learning and np.all(np.isfinite(ctl.theta_)) and np.any(ctl.theta_ != 0)


# ------------------------------------------------------------------ the scalar path, unchanged

_axpy = get_blas_funcs("axpy", (np.zeros(1),))


class _OldGaussianActor:
    """Verbatim copy of the scalar formulas of actors.GaussianActor before the vector actor
    (commit 1d6fd8f): mean, sample, applied, log_prob, score, step."""

    def __init__(self, cfg, n):
        self.theta_ = np.full(n, float(cfg.theta0))
        self.c = cfg
        self._inv_var = 1.0 / (cfg.sigma_a * cfg.sigma_a)

    def mean(self, phi):
        return float(self.c.offset) + float(self.theta_.dot(phi))

    def sample(self, phi, rng):
        return (float(self.c.offset) + float(self.theta_.dot(phi))
                + float(self.c.sigma_a) * rng.standard_normal())

    def applied(self, a):
        if self.c.integer:
            a = float(round(a))
        return np.array([min(max(a, float(self.c.low)), float(self.c.high))])

    def log_prob(self, phi, a):
        sa = self.c.sigma_a
        z = (a - self.mean(phi)) / sa
        return float(-0.5 * z * z - np.log(sa * np.sqrt(2.0 * np.pi)))

    def score(self, phi, a):
        return phi * ((a - self.mean(phi)) * self._inv_var)

    def step(self, phi, a, mu, td):
        coef = self.c.alpha * td * (a - mu) * self._inv_var
        if coef != 0.0:
            _axpy(phi, self.theta_, a=coef)      # BLAS axpy, as the old code (maybe an FMA)


@pytest.mark.parametrize("integer", [True, False])
def test_scalar_actor_is_bit_identical_to_the_old_formulas(integer):
    cfg = GaussianActorConfig(offset=15.0, integer=integer)
    new, old = GaussianActor(cfg, 7), _OldGaussianActor(cfg, 7)
    assert type(new) is GaussianActor and new.theta_.shape == (7,)
    r1, r2 = np.random.default_rng(11), np.random.default_rng(11)
    data = np.random.default_rng(12)
    for _ in range(500):
        phi, td = data.random(7), data.normal()
        a, b = new.sample(phi, r1), old.sample(phi, r2)
        assert a == b and isinstance(a, float)
        assert np.array_equal(new.applied(a), old.applied(b))
        assert new.log_prob(phi, a) == old.log_prob(phi, b)
        assert np.array_equal(new.score(phi, a), old.score(phi, b))
        new.step(phi, a, new.mean(phi), td)
        old.step(phi, b, old.mean(phi), td)
        assert np.array_equal(new.theta_, old.theta_)


def test_scalar_controller_follows_the_old_formulas_bit_for_bit():
    """The tunnel's actor inside the kernel actor-critic: every sample, applied count and theta
    equals a hand loop over the old formulas fed the controller's own TD errors."""
    cfg = GaussianActorConfig(offset=15.0)
    ctl = _kac(cfg, seed=3, window=20)
    old = _OldGaussianActor(cfg, ctl.features.n_features)
    twin = np.random.Generator(np.random.PCG64(3))
    rng = np.random.default_rng(8)
    s = np.array([0.3, 0.6])
    for _ in range(400):
        phi = ctl.features(s).copy()
        a = ctl.act(Observation(s))
        mu = old.mean(phi)
        b = mu + cfg.sigma_a * twin.standard_normal()
        assert a.sample.tolist() == [b] and np.array_equal(a.applied, old.applied(b))
        s = np.clip(s + 0.05 * rng.normal(size=2), 0, 1)
        info = ctl.observe(-abs(a.applied[0] - 10 - 10 * s[0]), Observation(s))
        if info.learning:
            old.step(phi, b, mu, info.td_error)
        assert np.array_equal(ctl.theta_, old.theta_)


def test_scalar_state_layout_is_the_old_one():
    """Old state files hold 0-d pending_a / pending_mu and a flat theta: the scalar learner
    still writes and reads exactly that layout."""
    ctl = _kac(GaussianActorConfig(offset=15.0), seed=2)
    ctl.act(Observation(np.array([0.1, 0.2])))
    d = ctl.state_dict()
    assert np.asarray(d["pending_a"]).shape == () and np.asarray(d["pending_mu"]).shape == ()
    assert d["actor.theta"].shape == (ctl.features.n_features,)
    back = _kac(GaussianActorConfig(offset=15.0), seed=5)
    back.load_state_dict(d)
    assert isinstance(back._a_t, float) and back._a_t == ctl._a_t
