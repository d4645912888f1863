"""The one ``learning`` switch of the controller protocol: it stops learning, it is saved,
and state files that name it by its earlier keys (``learning_enabled``, deep RL's
``training``) still load."""
import numpy as np
import pytest

from kac_controller import factory
from kac_controller.interface import Learner, Observation
from kac_controller.persistence import load_controller_state, save_controller_state


def _run(ctl, steps=300, seed=0):
    rng = np.random.default_rng(seed)
    s = Observation(rng.random(2))
    ctl.act(s)
    for _ in range(steps):
        s = Observation(rng.random(2))
        ctl.observe(-float(rng.random()), s)
        ctl.act(s)


@pytest.mark.parametrize("kind", ["kernel_ac_main", "nac_rls"])
def test_learning_off_freezes_the_policy(kind):
    on = factory.make_controller(kind, "tunnel", {"critic.window": 5}, seed=2)
    off = factory.make_controller(kind, "tunnel", {"critic.window": 5}, seed=2)
    off.learning = False
    theta0 = np.array(off.theta_, copy=True)
    _run(on), _run(off)
    assert np.array_equal(off.theta_, theta0)
    assert not np.array_equal(on.theta_, theta0)       # the same run with learning on moves it


@pytest.mark.parametrize("kind, old", [("kernel_ac_main", "learning_enabled"),
                                       ("nac_rls", "learning_enabled"), ("dqn", "training")])
def test_state_saved_under_the_old_key_loads(kind, old, tmp_path):
    ctl = factory.make_controller(kind, "tunnel", {}, seed=2)
    _run(ctl, 5)
    ctl.learning = False
    path = tmp_path / "state.npz"
    save_controller_state(ctl, path)
    with np.load(path) as data:
        flat = {k: data[k] for k in data.files}
    assert "learning" in flat
    flat[old] = flat.pop("learning")           # the file as the earlier code wrote it
    old_path = tmp_path / "old.npz"
    np.savez(old_path, **flat)
    fresh = factory.make_controller(kind, "tunnel", {}, seed=9)
    assert fresh.learning
    load_controller_state(fresh, old_path)
    assert fresh.learning is False


def test_learners_declare_the_protocol_and_baselines_have_nothing_to_save(tmp_path):
    for kind in ("kernel_ac_main", "kernel_ac_residual", "nac_rls", "dqn"):
        assert isinstance(factory.make_controller(kind, "tunnel", {}, seed=1), Learner), kind
    wrapped = factory.make_controller("kernel_ac_main", "tunnel",
                                      {"decision_period.period": 2}, seed=1)
    assert isinstance(wrapped, Learner) and isinstance(wrapped.unwrapped, Learner)
    pi = factory.make_controller("pi", "tunnel", {}, seed=1)
    pi.learning = False                     # as the agent node sets it on every controller
    assert not isinstance(pi, Learner)
    with pytest.raises(TypeError, match="no learned state"):
        save_controller_state(pi, tmp_path / "pi.npz")
