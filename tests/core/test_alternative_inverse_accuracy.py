"""The alternative critic (Eq. 29) keeps its values accurate for every accepted regulariser c.

Truth: the coefficients solved directly, A* = (K + cI)^-1 H^+ R with K from the window's states
(a Cholesky solve, backward stable) and H^+ R from the window's rewards; V* = K A* at the window
states. The recursive inverse (Eqs. 33-38) loses accuracy like 1/c on windows with repeated
states (a crawler-like walk on a 9 x 13 lattice); the critic must notice and recompute.
"""
import numpy as np
import pytest
from scipy.linalg import cho_factor, cho_solve

from kac_controller.config import CriticConfig
from kac_controller.critic import SlidingWindowCritic, min_norm_bellman_solution
from kac_controller.kernels import gaussian_kernel_matrix

# values at the window states, relative to ||H^+ R||_2 (the critic promises 1e-6; the direct
# solution itself is accurate to about cond * 1e-16 <= 1e-6 at c = 1e-9)
TOL = 1e-5


def _lattice_walk(steps, seed):
    """States of a random walk on the crawler's normalised 9 x 13 joint lattice (clamped at the
    limits, so a corner repeats states) and standard normal rewards."""
    rng = np.random.default_rng(seed)
    i, j = 4, 6
    states = [np.array([i / 8, j / 12])]
    for _ in range(steps):
        i = min(max(i + rng.choice([-1, 1]), 0), 8)
        j = min(max(j + rng.choice([-1, 1]), 0), 12)
        states.append(np.array([i / 8, j / 12]))
    return states, rng.normal(size=steps)


def _direct_values(critic, c, sigma, gamma):
    X = critic.window_
    K = gaussian_kernel_matrix(X, sigma=sigma)
    Y = min_norm_bellman_solution(critic.rewards_, gamma)
    A = cho_solve(cho_factor(K + c * np.eye(len(X))), Y)
    return K @ A, Y


@pytest.mark.parametrize("c", [1e-5, 1e-6, 1e-9])
@pytest.mark.parametrize("window", [25, 60])
def test_values_match_the_direct_solution_for_small_c(c, window):
    sigma, gamma = 0.3, 0.95
    critic = SlidingWindowCritic(CriticConfig(method="alternative", window=window, gamma=gamma,
                                              sigma=sigma, inverse_reg=c), 2)
    states, rewards = _lattice_walk(1500, seed=7)
    critic.start(states[0])
    worst = 0.0
    for t in range(len(rewards)):
        critic.push(states[t], rewards[t], states[t + 1])
        v_direct, Y = _direct_values(critic, c, sigma, gamma)
        err = np.linalg.norm(critic.values(critic.window_) - v_direct) / np.linalg.norm(Y)
        worst = max(worst, err)
    assert worst < TOL


def test_injected_drift_of_the_inverse_is_detected_and_recovered():
    """A perturbed (K + cI)^-1 (as accumulated rounding would leave it) must not reach V."""
    sigma, gamma, c = 0.3, 0.95, 1e-3
    critic = SlidingWindowCritic(CriticConfig(method="alternative", window=25, gamma=gamma,
                                              sigma=sigma, inverse_reg=c), 2)
    states, rewards = _lattice_walk(200, seed=3)
    critic.start(states[0])
    for t in range(100):
        critic.push(states[t], rewards[t], states[t + 1])
    rng = np.random.default_rng(0)
    E = rng.normal(size=critic._Kinv.shape) * 1e-2 * np.abs(critic._Kinv).max()
    critic._Kinv += 0.5 * (E + E.T)                     # a 1 % symmetric error of the inverse
    before = critic.recoveries_
    critic.push(states[100], rewards[100], states[101])
    v_direct, Y = _direct_values(critic, c, sigma, gamma)
    assert critic.recoveries_ == before + 1
    assert np.linalg.norm(critic.values(critic.window_) - v_direct) <= TOL * np.linalg.norm(Y)


def test_default_c_needs_no_recovery_on_the_lattice_walk():
    """At the default c = 1e-3 the recursion alone meets the accuracy bound (so the check does
    not change the paper-setting trajectories)."""
    critic = SlidingWindowCritic(CriticConfig(method="alternative", window=60, gamma=0.95,
                                              sigma=0.3), 2)
    states, rewards = _lattice_walk(3000, seed=11)
    critic.start(states[0])
    for t in range(len(rewards)):
        critic.push(states[t], rewards[t], states[t + 1])
    assert critic.drift_recoveries_ == 0
