"""Controller 1 (RLS natural actor-critic): the recursive solution equals the batch LSTD-Q
solution computed directly from the same transitions."""
import numpy as np
import pytest

from kac_controller.config import GaussianActorConfig, GibbsActorConfig, NACConfig, RBFConfig
from kac_controller.interface import Observation
from kac_controller.nac import RLSNaturalActorCritic


@pytest.mark.parametrize("actor_cfg", [GaussianActorConfig(alpha=0.0, offset=2.0),
                                       GibbsActorConfig(alpha=0.0)])
@pytest.mark.parametrize("mu, lam", [(1.0, 0.0), (0.98, 0.6)])
def test_rls_equals_batch_lstdq(actor_cfg, mu, lam):
    gamma, p0 = 0.9, 50.0
    feats = RBFConfig(state_dim=1, per_dim=4, width=0.3)
    cfg = NACConfig(alpha=0.0, gamma=gamma, lam=lam, mu=mu, p0=p0, actor=actor_cfg,
                    features=feats, critic_features=feats, seed=4)
    ctl = RLSNaturalActorCritic(cfg)
    rng = np.random.default_rng(0)
    s = rng.random(1)
    zs, ds, rs = [], [], []
    z = np.zeros(ctl.n_v + ctl.n_w)
    T = 150
    for _ in range(T):
        act = ctl.act(Observation(state=s))
        s2 = np.clip(s + 0.1 * rng.normal(size=1), 0, 1)
        r = float(np.sin(3 * s[0]) + 0.1 * act.sample[0])
        phi_hat = np.concatenate([ctl.critic_features(s).copy(),
                                  ctl.actor.score(ctl.features(s).copy(),
                                                  act.sample[0]).reshape(-1)])
        phi_tilde = np.concatenate([ctl.critic_features(s2).copy(), np.zeros(ctl.n_w)])
        z = lam * z + phi_hat
        zs.append(z.copy())
        ds.append(phi_hat - gamma * phi_tilde)
        rs.append(r)
        ctl.observe(r, Observation(state=s2))
        s = s2
    w = mu ** np.arange(T - 1, -1, -1)
    A = mu ** T / p0 * np.eye(len(z)) + sum(wi * np.outer(zi, di)
                                             for wi, zi, di in zip(w, zs, ds))
    b = sum(wi * zi * ri for wi, zi, ri in zip(w, zs, rs))
    w_batch = np.linalg.solve(A, b)
    assert np.allclose(ctl.w_all_, w_batch, rtol=1e-6, atol=1e-8 * np.abs(w_batch).max())
    assert np.array_equal(ctl.natural_gradient_, ctl.w_all_[ctl.n_v:])
