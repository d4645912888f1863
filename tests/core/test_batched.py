"""kac_controller.batched.BatchedKernelAC against its reference, one KernelActorCritic per
trial (the unbatched per-trial learner) with the same configuration and seed, fed the same
states and rewards: every trial's actions are identical at every step, and its TD errors and
values V(s') agree within 1e-9 (the alternative's bit for bit), through window filling, sliding, forgetting (beta < 1),
periodic rebuilds and the alternative's recoveries."""
from __future__ import annotations

import numpy as np
import pytest

from kac_controller import factory
from kac_controller.batched import BatchedKernelAC, check_supported
from kac_controller.interface import Observation

TOL = 1e-9


def _controllers(kind: str, values: dict, seeds):
    out = []
    for s in seeds:
        c = factory.build_controller(factory.run_config(kind, "crawler", values, seed=s))
        c.reset(s)
        out.append(c)
    return out


def _lattice_walk(rng, steps: int, B: int, levels: int = 5):
    """States on a small lattice in [0, 1]^2 (repeated states, as the crawler's), one walk per
    trial, and rewards; the walks do not depend on the actions (the learners are compared,
    not a plant)."""
    idx = np.zeros((B, 2), dtype=int)
    states = np.empty((steps + 1, B, 2))
    states[0] = idx / (levels - 1)
    for t in range(1, steps + 1):
        idx = np.clip(idx + rng.integers(-1, 2, size=(B, 2)), 0, levels - 1)
        states[t] = idx / (levels - 1)
    rewards = rng.normal(size=(steps, B))
    return states, rewards


def _compare(kind: str, values: dict, steps: int, seeds=(1, 2, 3), walk_seed: int = 0,
             tol: float = TOL):
    rng = np.random.default_rng(walk_seed)
    states, rewards = _lattice_walk(rng, steps, len(seeds))
    refs = _controllers(kind, values, seeds)
    batch = BatchedKernelAC(_controllers(kind, values, seeds), list(seeds))
    a_b = batch.act(states[0])
    obs = [Observation(states[0, b].copy()) for b in range(len(seeds))]
    a_r = [int(c.act(o).sample[0]) for c, o in zip(refs, obs)]
    assert list(a_b) == a_r
    worst = 0.0
    for t in range(1, steps + 1):
        td_b, v_b = batch.observe(rewards[t - 1], states[t])
        a_b = batch.act(states[t])
        for b, c in enumerate(refs):
            o = Observation(states[t, b].copy())
            info = c.observe(rewards[t - 1, b], o)
            a = int(c.act(o).sample[0])
            assert a == a_b[b], f"trial {b} step {t}: action {a_b[b]}, reference {a}"
            err = max(abs(info.td_error - td_b[b]), abs(info.value - v_b[b]))
            assert err <= tol, f"trial {b} step {t}: TD/value differ by {err:.3g}"
            worst = max(worst, err)
    for b, c in enumerate(refs):
        np.testing.assert_array_equal(batch.window(b), c.window_)
        np.testing.assert_allclose(batch.theta[b], c.actor.theta_, rtol=0, atol=TOL)
    return refs, batch, worst


@pytest.mark.parametrize("kind", ["kernel_ac_main", "kernel_ac_alternative"])
def test_filling_sliding_forgetting(kind):
    values = {"critic.window": 6, "critic.beta": 0.99, "critic.gamma": 0.95,
              "critic.sigma": 0.3, "actor.alpha": 0.05, "critic.rebuild_every": 0}
    _compare(kind, values, steps=120)


@pytest.mark.parametrize("kind", ["kernel_ac_main", "kernel_ac_alternative"])
def test_periodic_rebuilds(kind):
    values = {"critic.window": 5, "critic.beta": 0.999, "critic.rebuild_every": 17,
              "actor.alpha": 0.05}
    _compare(kind, values, steps=100)


def test_alternative_recoveries_per_trial():
    # a tiny c on a lattice walk with repeated states: the recursion breaks down or drifts
    # and is recomputed directly in every trial, at steps of its own. The recursion's rounding
    # is amplified up to 1/c here, so the batched alternative repeats critic.py's operations
    # trial by trial: the fits are equal bit for bit, and so are the recovery decisions.
    values = {"critic.window": 8, "critic.inverse_reg": 1e-9, "actor.alpha": 0.05}
    refs, batch, worst = _compare("kernel_ac_alternative", values, steps=150, tol=0.0)
    assert worst == 0.0
    ref_rec = [c.critic.recoveries_ for c in refs]
    assert min(ref_rec) > 0, "the configuration no longer exercises the recoveries"
    assert list(batch.recoveries_) == ref_rec
    assert list(batch.drift_recoveries_) == [c.critic.drift_recoveries_ for c in refs]


def test_unsupported_configurations_are_refused():
    for kind, values in (("kernel_ac_main", {"critic.skip_repeats": True}),
                         ("kernel_ac_main", {"critic.solver": "incremental"}),
                         ("kernel_ac_main", {"critic.fill": "wait"}),
                         ("kernel_ac_lstd", {})):
        (c,) = _controllers(kind, values, [1])
        with pytest.raises(ValueError, match="not supported"):
            check_supported(c)
