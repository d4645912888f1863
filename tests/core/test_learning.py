"""Each controller's policy improves on its starting policy, on small tasks with a known best
action, for several seeds (with a real margin).

Tasks (contextual; the state s ~ U[0, 1] is drawn afresh each step, gamma = 0.5):
* continuous (Gaussian actor, fan-count-like): r = -((n - n*(s)) / 4)^2 with the applied
  integer action n and the known best n*(s) = 8 + 12 s. Quality = mean |mu(s) - n*(s)| over a
  grid; the start (theta_0 = 0, offset 0) has 14.0. Required: < 3.0 (a 4.7x reduction).
* discrete (Gibbs actor, the 4 crawler actions): r = 1 if the action is the known best one
  (index 0 for s < 0.5, index 3 otherwise) else 0. Quality = mean pi(best|s) over a grid;
  the start (uniform) has 0.25. Required: > 0.6.
"""
import numpy as np
import pytest

from kac_controller.config import (CriticConfig, GaussianActorConfig, GibbsActorConfig,
                                   KernelACConfig, NACConfig, RBFConfig)
from kac_controller.interface import Observation
from kac_controller.kernel_ac import KernelActorCritic
from kac_controller.nac import RLSNaturalActorCritic

FEATS = RBFConfig(state_dim=1, per_dim=5, width=0.25)
GRID = np.linspace(0.0, 1.0, 11)
STEPS = 1500


def best_count(s):
    return 8.0 + 12.0 * s


def best_index(s):
    return 0 if s < 0.5 else 3


def quality(ctl, actor):
    vals = []
    for g in GRID:
        phi = ctl.features(np.array([g]))
        if actor == "gauss":
            vals.append(abs(ctl.actor.mean(phi) - best_count(g)))
        else:
            vals.append(ctl.actor.probs(phi)[best_index(g)])
    return float(np.mean(vals))


def make(kind, actor, seed):
    if actor == "gauss":
        a = GaussianActorConfig(alpha=0.005 if kind == "nac" else 0.05, sigma_a=2.5)
    else:
        a = GibbsActorConfig(alpha=0.3)
    if kind == "nac":
        return RLSNaturalActorCritic(NACConfig(alpha=a.alpha, gamma=0.5, actor=a,
                                               features=FEATS, critic_features=FEATS,
                                               seed=seed))
    return KernelActorCritic(KernelACConfig(critic=CriticConfig(method=kind, window=20,
                                                                gamma=0.5),
                                            actor=a, features=FEATS, seed=seed))


@pytest.mark.parametrize("kind", ["main", "alternative", "lstd", "nac"])
@pytest.mark.parametrize("actor", ["gauss", "gibbs"])
def test_policy_improves(kind, actor):
    for seed in range(3):
        ctl = make(kind, actor, seed)
        rng = np.random.default_rng(100 + seed)
        q0 = quality(ctl, actor)
        s = rng.random(1)
        for _ in range(STEPS):
            a = ctl.act(Observation(state=s))
            if actor == "gauss":
                r = -((a.applied[0] - best_count(s[0])) / 4.0) ** 2
            else:
                r = 1.0 if int(a.sample[0]) == best_index(s[0]) else 0.0
            s = rng.random(1)
            ctl.observe(r, Observation(state=s))
        q1 = quality(ctl, actor)
        if actor == "gauss":
            assert q0 == pytest.approx(14.0)
            assert q1 < 3.0, (seed, q0, q1)
        else:
            assert q0 == pytest.approx(0.25)
            assert q1 > 0.6, (seed, q0, q1)
