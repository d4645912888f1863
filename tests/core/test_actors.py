"""Score functions vs finite differences of log pi; action mapping; sampling distributions."""
import numpy as np
import pytest

from kac_controller.actors import GaussianActor, GibbsActor
from kac_controller.config import GaussianActorConfig, GibbsActorConfig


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


def test_gaussian_score_matches_finite_differences():
    rng = np.random.default_rng(0)
    actor = GaussianActor(GaussianActorConfig(sigma_a=2.5, offset=15.0), 6)
    actor.theta_[:] = rng.normal(size=6)
    for _ in range(5):
        phi = rng.random(6)
        a = actor.sample(phi, rng)
        fd = _fd_grad(lambda: actor.log_prob(phi, a), actor.theta_)
        assert np.allclose(actor.score(phi, a), fd, rtol=1e-6, atol=1e-8)
        # log_prob is the density of Eq. 46
        mu = 15.0 + actor.theta_ @ phi
        dens = np.exp(-(a - mu) ** 2 / (2 * 2.5 ** 2)) / (2.5 * np.sqrt(2 * np.pi))
        assert abs(np.exp(actor.log_prob(phi, a)) - dens) < 1e-12


@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_gibbs_score_matches_finite_differences(temperature):
    rng = np.random.default_rng(1)
    actor = GibbsActor(GibbsActorConfig(temperature=temperature), 5)
    actor.theta_[:] = rng.normal(size=actor.theta_.shape)
    for _ in range(5):
        phi = rng.random(5)
        a = actor.sample(phi, rng)
        fd = _fd_grad(lambda: actor.log_prob(phi, a), actor.theta_)
        assert np.allclose(actor.score(phi, a), fd, rtol=1e-6, atol=1e-8)
        z = actor.theta_ @ phi / temperature
        p = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
        assert np.allclose(actor.probs(phi), p, atol=1e-14)


def test_gaussian_action_mapping_and_offset():
    actor = GaussianActor(GaussianActorConfig(low=0.0, high=32.0, integer=True, offset=15.0), 3)
    assert actor.mean(np.ones(3)) == 15.0          # theta_0 = 0: mean = offset
    assert actor.applied(14.4)[0] == 14.0
    assert actor.applied(14.6)[0] == 15.0
    assert actor.applied(-3.2)[0] == 0.0
    assert actor.applied(40.0)[0] == 32.0
    cont = GaussianActor(GaussianActorConfig(low=-1.0, high=1.0, integer=False), 3)
    assert cont.applied(0.37)[0] == 0.37
    assert cont.applied(1.7)[0] == 1.0


def test_gaussian_sampling_moments():
    rng = np.random.default_rng(2)
    actor = GaussianActor(GaussianActorConfig(sigma_a=2.5, offset=3.0), 2)
    actor.theta_[:] = [1.0, 2.0]
    phi = np.array([0.5, 0.25])
    a = np.array([actor.sample(phi, rng) for _ in range(20000)])
    assert abs(a.mean() - 4.0) < 0.06               # 4 sigma/sqrt(n) ~ 0.07
    assert abs(a.std() - 2.5) < 0.05


def test_gibbs_sampling_frequencies_and_action_table():
    rng = np.random.default_rng(3)
    actor = GibbsActor(GibbsActorConfig(), 2)
    actor.theta_[:] = [[1.0, 0.0], [0.0, 0.0], [-1.0, 0.5], [0.3, -0.2]]
    phi = np.array([1.0, 1.0])
    p = actor.probs(phi).copy()
    counts = np.bincount([actor.sample(phi, rng) for _ in range(20000)], minlength=4)
    assert np.abs(counts / 20000 - p).max() < 0.015
    assert np.array_equal(actor.applied(1), [1.0, -1.0])
    assert np.array_equal(actor.applied(2), [-1.0, 1.0])


def test_update_is_eq_43():
    actor = GaussianActor(GaussianActorConfig(alpha=0.3), 4)
    phi = np.array([1.0, 0.5, 0.0, 1.0])
    score = actor.score(phi, 2.0).copy()
    actor.update(-1.5, score)
    assert np.allclose(actor.theta_, 0.3 * -1.5 * score)
    g = GibbsActor(GibbsActorConfig(alpha=0.1), 2)
    sc = g.score(np.array([1.0, 2.0]), 3).copy()
    g.update(2.0, sc)
    assert np.allclose(g.theta_, 0.2 * sc)


def test_gaussian_one_call_step_equals_eq_43():
    rng = np.random.default_rng(5)
    a1 = GaussianActor(GaussianActorConfig(alpha=0.3, offset=2.0), 7)
    a2 = GaussianActor(GaussianActorConfig(alpha=0.3, offset=2.0), 7)
    for _ in range(10):
        phi = rng.random(7)
        a = a1.sample(phi, rng)
        td = rng.normal()
        a1.update(td, a1.score(phi, a).copy())
        a2.step(phi, a, a2.mean(phi), td)
        assert np.allclose(a1.theta_, a2.theta_, rtol=1e-13, atol=1e-15)
