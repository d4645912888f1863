"""Task profiles (Eq. 47, state scaling, refusal of bad states), the controller factory and the
learner's save/restore - the pure parts of the agent node."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from kac_controller import factory, runtime_params
from kac_controller.interface import Action, Controller, Observation
from kac_controller.persistence import load_controller_state, save_controller_state
from kac_controller.profiles import (CrawlerProfile, InvalidState, TunnelProfile,
                                     TunnelProfileConfig)


def tunnel_msg(co_peak=24.0, energy=7.5, cells=4, **kw):
    co = np.linspace(co_peak - 3, co_peak, cells)
    fields = dict(co=list(co), cell_position=[50.0 * i for i in range(cells)], co_peak=co_peak,
                  pollutant_source=[0.005] * cells, energy=energy, air_velocity=2.0,
                  jet_fans_running=15, jet_fans_installed=32)
    fields.update(kw)
    return SimpleNamespace(**fields)


def test_eq47_reward_both_branches():
    p = TunnelProfile(TunnelProfileConfig(co_ref=25.0, k_weight=0.045, energy_unit_kwh=16.0))
    # below the limit: -E_JF with E_JF = 8 kWh / 16 kWh
    assert p.reward(24.0, 8.0) == pytest.approx(-0.5)
    # above: -((CO - CO_ref) + K E_JF)
    assert p.reward(27.0, 8.0) == pytest.approx(-(2.0 + 0.045 * 0.5))
    # the unit decides the size of the step at CO_ref (notes): kWh makes exceeding cheap
    p_kwh = TunnelProfile(TunnelProfileConfig(energy_unit_kwh=1.0))
    assert p_kwh.reward(25.01, 7.5) > p_kwh.reward(24.99, 7.5) + 6.0


def test_tunnel_state_is_scaled_and_signals_are_raw():
    p = TunnelProfile(TunnelProfileConfig(co_low=15.0, co_high=35.0, source_high=0.04))
    obs, reward = p.observe(tunnel_msg(co_peak=30.0, energy=8.0))
    assert obs.state.tolist() == pytest.approx([0.75, 0.5])
    assert obs.signals["co_peak_ppm"] == 30.0
    assert obs.signals["pollutant_source_total_ppm_s"] == pytest.approx(0.02)
    assert reward == pytest.approx(-(5.0 + 0.045 * 0.5))
    clipped, _ = p.observe(tunnel_msg(co_peak=50.0))
    assert clipped.state[0] == 1.0


@pytest.mark.parametrize("bad", [dict(co_peak=math.nan), dict(energy=math.inf),
                                 dict(co=[1.0, math.nan, 2.0, 3.0]),
                                 dict(co=[1.0, -math.inf, 2.0, 3.0]),
                                 dict(pollutant_source=[0.1, 0.2, math.inf, 0.0]),
                                 dict(co=[1e308, 1e308, 2.0, 3.0]),   # finite, sum overflows
                                 dict(pollutant_source=[0.1, 0.2]), dict(cell_position=[0.0]),
                                 dict(energy=-1.0)])
def test_tunnel_profile_refuses_bad_states(bad):
    with pytest.raises(InvalidState):
        TunnelProfile().observe(tunnel_msg(**bad))


def test_crawler_profile():
    from crawler_sim.config import CrawlerConfig
    from crawler_sim.plant import normalize_angles
    p = CrawlerProfile()
    angles = [0.1, -0.2]
    normalized = normalize_angles(CrawlerConfig(), angles).tolist()    # the plant's own scaling
    msg = SimpleNamespace(joint_angle_normalized=normalized, joint_angle=angles,
                          displacement=0.004, body_position=1.0, tip_contact=True)
    obs, reward = p.observe(msg)
    assert obs.state.tolist() == normalized and reward == pytest.approx(0.4)
    # normalised angles that are not the measured ones scaled: refused (a forged state)
    for forged in ([normalized[0] + 0.01, normalized[1]], [0.25, 1.0]):
        with pytest.raises(InvalidState, match="not joint_angle"):
            p.observe(SimpleNamespace(**{**vars(msg), "joint_angle_normalized": forged}))
    assert p.command(Action(np.array([1.0, -1.0]), np.array([1]))) == [1, -1]
    for bad in ([0.5], [0.5, math.nan]):
        with pytest.raises(InvalidState):
            p.observe(SimpleNamespace(**{**vars(msg), "joint_angle_normalized": bad}))
    # the measured angles are read too (signals): a NaN there is refused like one in the state
    for bad in ([0.1], [0.1, math.nan]):
        with pytest.raises(InvalidState, match="joint_angle"):
            p.observe(SimpleNamespace(**{**vars(msg), "joint_angle": bad}))


@pytest.mark.parametrize("task", factory.TASKS)
@pytest.mark.parametrize("kind", factory.CONTROLLERS)
def test_every_controller_builds_from_declared_defaults_and_steps(kind, task):
    if kind not in factory.controllers_for(task):
        # refused when built, naming the combination, not at the first step
        with pytest.raises(ValueError, match=f"controller = '{kind}' runs on task .* only, not on '{task}'"):
            factory.make_controller(kind, task, seed=3)
        return
    specs = factory.parameter_specs(kind, task)
    assert specs and all(s.description for s in specs)
    values = {s.name: s.default for s in specs}
    controller = factory.make_controller(kind, task, values, seed=3)
    assert isinstance(controller, Controller)
    run_steps(controller, task, 20)


def run_steps(controller, task, n):
    rng = np.random.default_rng(0)
    dim = factory.make_profile(task).state_dim
    for _ in range(n):
        obs = Observation(rng.random(dim), {"co_peak_ppm": 24.0, "pollutant_source_total_ppm_s": 2.0,
                                            "fans_running": 15.0, "air_velocity_m_s": 2.0})
        a = controller.act(obs)
        assert np.all(np.isfinite(a.applied))
        controller.observe(-1.0, obs)


def test_bad_parameter_is_refused_naming_it():
    with pytest.raises(ValueError, match="window"):
        factory.make_controller("kernel_ac_main", "tunnel", {"critic.window": 1})
    with pytest.raises(ValueError, match="beta"):
        factory.make_controller("kernel_ac_alternative", "tunnel", {"critic.beta": 1.5})
    with pytest.raises(ValueError, match="controller"):
        factory.parameter_specs("no_such", "tunnel")


def test_runtime_learning_rate_and_exploration_change():
    c = factory.make_controller("kernel_ac_main", "tunnel", seed=1)
    runtime_params.apply_runtime_value(c, "actor.alpha", 0.01)
    runtime_params.apply_runtime_value(c, "actor.sigma_a", 0.5)
    assert c.actor.config.alpha == 0.01 and c.actor.config.sigma_a == 0.5
    # the score uses the new sigma_a: grad = (a - mu) phi / sigma_a^2
    phi = c.features(np.array([0.5, 0.5]))
    score = c.actor.score(phi, c.actor.mean(phi) + 1.0)
    assert score == pytest.approx(phi / 0.25)
    # and the exploration noise actually drawn has the new std
    samples = np.array([c.actor.sample(phi, c.rng) for _ in range(4000)]) - c.actor.mean(phi)
    assert samples.std() == pytest.approx(0.5, rel=0.05)
    with pytest.raises(ValueError, match="sigma_a"):
        runtime_params.check_runtime_value(c, "actor.sigma_a", 0.0)


@pytest.mark.parametrize("kind", ["kernel_ac_main", "kernel_ac_alternative", "nac_rls", "dqn"])
def test_saved_learner_continues_exactly_where_it_stopped(kind, tmp_path):
    rng = np.random.default_rng(5)
    states = rng.random((60, 2))
    rewards = -rng.random(60)

    def drive(c, lo, hi):
        out = []
        for t in range(lo, hi):
            out.append(float(c.act(Observation(states[t])).sample[0]))
            c.observe(float(rewards[t]), Observation(states[t + 1]))
        return out

    straight = factory.make_controller(kind, "tunnel", seed=9)
    expected = drive(straight, 0, 59)
    first = factory.make_controller(kind, "tunnel", seed=9)
    got = drive(first, 0, 30)
    save_controller_state(first, tmp_path / "learner.npz")
    second = factory.make_controller(kind, "tunnel", seed=9)  # fresh: RNG at its start again
    load_controller_state(second, tmp_path / "learner.npz")
    got += drive(second, 30, 59)
    assert got == expected


def test_state_of_another_controller_is_refused(tmp_path):
    save_controller_state(factory.make_controller("kernel_ac_main", "tunnel", seed=1), tmp_path / "s.npz")
    with pytest.raises(ValueError, match="kernel_ac_main"):
        load_controller_state(factory.make_controller("nac_rls", "tunnel", seed=1), tmp_path / "s.npz")


def test_crawler_profile_joint_limits_default_to_the_plants():
    """The agent's copy of the joint limits (coupled with the plant's in every run the task
    table builds) defaults to the plant's, so a hand-wired agent checks against the right ones."""
    from crawler_sim.config import CrawlerConfig
    from kac_controller.profiles import CrawlerProfileConfig
    plant, agent = CrawlerConfig(), CrawlerProfileConfig()
    for limit in ("arm_angle_min", "arm_angle_max", "hand_angle_min", "hand_angle_max"):
        assert getattr(agent, limit) == getattr(plant, limit)
