"""The controllers behind the interface: conformance, persistence (save -> load -> continue
gives the identical trajectory), reset/seed, chain breaks."""
import numpy as np
import pytest

from kac_controller.config import (CriticConfig, GaussianActorConfig, GibbsActorConfig,
                                   KernelACConfig, NACConfig, RBFConfig)
from kac_controller.interface import Action, Controller, Observation, StepInfo
from kac_controller.kernel_ac import KernelActorCritic
from kac_controller.nac import RLSNaturalActorCritic

FEATS = RBFConfig(state_dim=2, per_dim=3, width=0.3)


def _make(kind, actor, seed=11):
    actor_cfg = (GaussianActorConfig(alpha=0.05, offset=15.0) if actor == "gauss"
                 else GibbsActorConfig(alpha=0.05))
    if kind == "nac":
        return RLSNaturalActorCritic(NACConfig(actor=actor_cfg, features=FEATS,
                                               critic_features=FEATS, seed=seed, warmup=3))
    return KernelActorCritic(KernelACConfig(critic=CriticConfig(method=kind, window=7),
                                            actor=actor_cfg, features=FEATS, seed=seed))


KINDS = ["main", "alternative", "lstd", "nac"]


class Plant:
    """A toy plant: the state drifts with the action; reward prefers the middle."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.s = np.array([0.5, 0.5])

    def step(self, applied):
        u = np.tanh(np.sum(applied) / 10.0)
        self.s = np.clip(self.s + 0.1 * u * np.array([1.0, -1.0])
                         + 0.05 * self.rng.normal(size=2), 0.0, 1.0)
        return -float(np.sum((self.s - 0.5) ** 2)), Observation(state=self.s.copy())


def _rollout(ctl, plant, obs, steps, record):
    for _ in range(steps):
        a = ctl.act(obs)
        r, obs = plant.step(a.applied)
        info = ctl.observe(r, obs)
        record.append((a.applied.copy(), a.sample.copy(), info.td_error))
    return obs


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("actor", ["gauss", "gibbs"])
def test_interface_conformance(kind, actor):
    ctl = _make(kind, actor)
    assert isinstance(ctl, Controller)
    assert ctl.name == ("nac_rls" if kind == "nac" else f"kernel_ac_{kind}")
    plant = Plant(0)
    obs = Observation(state=plant.s.copy())
    for t in range(12):
        a = ctl.act(obs)
        assert isinstance(a, Action)
        if actor == "gauss":
            assert a.applied.shape == (1,) and a.applied[0] == np.clip(np.rint(a.sample[0]), 0, 32)
        else:
            assert a.sample.dtype.kind == "i"
            assert tuple(a.applied) == GibbsActorConfig().actions[int(a.sample[0])]
        r, obs = plant.step(a.applied)
        info = ctl.observe(r, obs)
        assert isinstance(info, StepInfo)
        assert np.isfinite(info.td_error) and np.isfinite(info.value)
        if kind != "nac":
            assert info.window_size == 7 and info.window_fill == min(t + 1, 7)
            assert info.learning
    with pytest.raises(RuntimeError):
        ctl.observe(0.0, obs)                          # observe without act


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("actor", ["gauss", "gibbs"])
@pytest.mark.parametrize("split", ["after_observe", "after_act"])
def test_save_load_continue_is_identical(kind, actor, split):
    ref = _make(kind, actor)
    plant = Plant(1)
    obs = Observation(state=plant.s.copy())
    rec_ref = []
    obs = _rollout(ref, plant, obs, 30, rec_ref)
    # the reference keeps going
    plant_ref = Plant(1)
    plant_ref.rng.bit_generator.state = plant.rng.bit_generator.state
    plant_ref.s = plant.s.copy()
    obs_ref = obs
    # a copy saved now, restored into a fresh controller with a different seed
    a = None
    if split == "after_act":
        a = ref.act(obs)
    saved = {k: (v.copy() if isinstance(v, np.ndarray) else v)
             for k, v in ref.state_dict().items()}
    for v in saved.values():
        assert isinstance(v, (np.ndarray, int, float, bool, str, np.generic))
    restored = _make(kind, actor, seed=999)
    restored.load_state_dict(saved)
    if split == "after_act":
        r, obs_ref = plant_ref.step(a.applied)
        ref.observe(r, obs_ref)
        restored.observe(r, obs_ref)
        obs = obs_ref
        plant.rng.bit_generator.state = plant_ref.rng.bit_generator.state
        plant.s = plant_ref.s.copy()
    rec_a, rec_b = [], []
    _rollout(ref, plant_ref, obs_ref, 40, rec_a)
    _rollout(restored, plant, obs, 40, rec_b)
    for (ap, sp, td), (bp, sb, tdb) in zip(rec_a, rec_b):
        assert np.array_equal(ap, bp) and np.array_equal(sp, sb) and td == tdb
    assert np.array_equal(ref.theta_, restored.theta_)


@pytest.mark.parametrize("kind", KINDS)
def test_reset_with_seed_reproduces_and_forgets(kind):
    ctl = _make(kind, "gauss")
    runs = []
    for _ in range(2):
        ctl.reset(seed=5)
        assert np.all(ctl.theta_ == 0.0)
        rec = []
        _rollout(ctl, Plant(2), Observation(state=np.array([0.5, 0.5])), 25, rec)
        runs.append(rec)
    assert all(np.array_equal(x[1], y[1]) for x, y in zip(*runs))
    other = _make(kind, "gauss", seed=6)
    rec = []
    _rollout(other, Plant(2), Observation(state=np.array([0.5, 0.5])), 25, rec)
    assert not all(np.array_equal(x[1], y[1]) for x, y in zip(runs[0], rec))


def test_chain_break_starts_a_new_window():
    ctl = _make("main", "gauss")
    plant = Plant(3)
    obs = Observation(state=plant.s.copy())
    obs = _rollout(ctl, plant, obs, 10, [])
    assert ctl.critic.n_transitions == 7
    ctl.act(Observation(state=np.array([0.9, 0.1])))   # not the state observe() received
    assert ctl.critic.n_transitions == 0 and ctl.critic.n_states == 1
    ctl.observe(0.0, Observation(state=np.array([0.8, 0.2])))
    assert np.array_equal(ctl.window_, [[0.9, 0.1], [0.8, 0.2]])
    # an equal (not identical) array continues the chain
    ctl.act(Observation(state=np.array([0.8, 0.2])))
    ctl.observe(0.0, Observation(state=np.array([0.7, 0.3])))
    assert ctl.critic.n_transitions == 2


def test_exploration_off_and_learning_off():
    ctl = _make("main", "gauss")
    ctl.explore = False
    obs = Observation(state=np.array([0.2, 0.4]))
    a = ctl.act(obs)
    assert a.sample[0] == 15.0 and a.applied[0] == 15.0     # offset, theta_0 = 0
    ctl.learning = False
    theta = ctl.theta_.copy()
    info = ctl.observe(-1.0, obs)
    assert not info.learning and np.array_equal(ctl.theta_, theta)
    assert ctl.critic.n_transitions == 0
    # the window did not advance while learning was off: re-enabling starts a new chain
    ctl.learning = True
    ctl.act(Observation(state=np.array([0.3, 0.3])))
    ctl.observe(-1.0, Observation(state=np.array([0.35, 0.3])))
    ctl.act(Observation(state=np.array([0.5, 0.5])))     # a jump while learning is off ...
    ctl.learning = False
    nxt = Observation(state=np.array([0.6, 0.5]))
    ctl.observe(-1.0, nxt)
    ctl.learning = True
    ctl.act(nxt)                                         # ... is not taken as consecutive
    ctl.observe(-1.0, Observation(state=np.array([0.7, 0.5])))
    assert np.array_equal(ctl.window_, [[0.6, 0.5], [0.7, 0.5]])


def test_fast_constructors_make_ordinary_equal_instances():
    from kac_controller.controller_base import fast_action, fast_step_info
    info = fast_step_info(td_error=0.5, value=1.0, window_fill=3, window_size=7, learning=True)
    assert info == StepInfo(td_error=0.5, value=1.0, window_fill=3, window_size=7,
                            learning=True)
    assert type(info) is StepInfo and info.solve_failed is False
    a = fast_action(np.array([1.0]), np.array([1.2]))
    assert type(a) is Action and a.applied[0] == 1.0 and a.sample[0] == 1.2


@pytest.mark.parametrize("method", ["main", "alternative", "lstd"])
def test_presets_run(method):
    from kac_controller import factory
    tun = factory.make_controller(f"kernel_ac_{method}", "tunnel", seed=0)
    cra = factory.make_controller(f"kernel_ac_{method}", "crawler", seed=0)
    rng = np.random.default_rng(0)
    for ctl, d in ((tun, 2), (cra, 2)):
        obs = Observation(state=rng.random(d))
        for _ in range(5):
            assert np.all(np.isfinite(ctl.act(obs).applied))
            obs = Observation(state=rng.random(d))
            info = ctl.observe(-1.0, obs)
            assert np.isfinite(info.td_error)
    assert tun.actor.applied(tun._a_t)[0] in range(0, 33)
    assert cra.theta_.shape == (4, 50)


@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_survives_np_savez(kind, tmp_path):
    ref = _make(kind, "gibbs")
    plant = Plant(4)
    obs = _rollout(ref, plant, Observation(state=plant.s.copy()), 20, [])
    np.savez(tmp_path / "agent.npz", **ref.state_dict())
    with np.load(tmp_path / "agent.npz", allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    other = _make(kind, "gibbs", seed=123)
    other.load_state_dict(loaded)
    plant2 = Plant(4)
    plant2.rng.bit_generator.state = plant.rng.bit_generator.state
    plant2.s = plant.s.copy()
    rec_a, rec_b = [], []
    _rollout(ref, plant, obs, 15, rec_a)
    _rollout(other, plant2, obs, 15, rec_b)
    assert all(np.array_equal(x[1], y[1]) and x[2] == y[2] for x, y in zip(rec_a, rec_b))
