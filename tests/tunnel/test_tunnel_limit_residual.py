"""The physical limit (tunnel_sim.limit), the safety layer and the residual kernel actor-critic
(kac_controller.safety / residual), against independent truths."""
import copy

import numpy as np
import pytest

from kac_controller import factory
from kac_controller.baselines import PIController
from kac_controller.interface import Observation
from kac_controller.safety import SafetyLayer
from tunnel_sim import limit
from tunnel_sim.config import TunnelConfig
from tunnel_sim.plant import TunnelPlant


@pytest.mark.parametrize("mode", ["smooth", "realistic"])
def test_clone_has_the_same_future_as_deepcopy(mode):
    p = TunnelPlant(TunnelConfig(traffic_mode=mode), seed=3)
    for k in range(1000):
        p.step(10 + k % 9)
    q, d = limit.clone_plant(p), copy.deepcopy(p)
    cmds = [(5 * k) % 33 for k in range(1200)]      # crosses a traffic and a noise chunk
    a = [q.step(n) for n in cmds]
    b = [d.step(n) for n in cmds]
    c = [p.step(n) for n in cmds]
    for x, y, z in zip(a, b, c):
        assert x.co_peak_ppm == y.co_peak_ppm == z.co_peak_ppm
        assert x.energy_kwh == y.energy_kwh == z.energy_kwh


def test_causal_clone_is_exact_when_the_present_persists(tmp_path):
    """Constant traffic (a one-row CSV, cycled) and no natural-pressure noise: holding the
    present is the true future, so the causal copy's future equals the real plant's."""
    csv = tmp_path / "constant.csv"
    csv.write_text("step,car,bus,truck\n0,14,1,3\n")
    cfg = TunnelConfig(traffic_mode="csv", traffic_csv=str(csv), nat_dp_std_pa=0.0)
    p = TunnelPlant(cfg, seed=2)
    p.reset(2)
    for k in range(300):
        p.step(12 + k % 7)
    q = limit.causal_clone(p)
    for k in range(600):
        n = (7 * k) % 33
        a, b = q.step(n), p.step(n)
        assert a.co_peak_ppm == pytest.approx(b.co_peak_ppm, rel=1e-12, abs=1e-12)
        assert a.energy_kwh == b.energy_kwh


@pytest.mark.parametrize("mode", ["smooth", "realistic"])
def test_causal_clone_holds_the_present_and_leaves_the_plant_alone(mode):
    """The causal copy's source stays at the last step's, its natural pressure relaxes to the
    mean without noise (OU conditional mean), and stepping it does not touch the plant."""
    cfg = TunnelConfig(traffic_mode=mode)
    p = TunnelPlant(cfg, seed=4)
    p.reset(4)
    for k in range(700):
        r = p.step(15)
    ref = copy.deepcopy(p)
    q = limit.causal_clone(p)
    pnat0, source0 = p._pnat, r.pollutant_source_total_ppm_s
    for k in range(1, 200):
        assert q.step(15).pollutant_source_total_ppm_s == pytest.approx(source0, rel=1e-12)
        expected = cfg.nat_dp_mean_pa + (pnat0 - cfg.nat_dp_mean_pa) * p._nat_a ** k
        assert q._pnat == pytest.approx(expected, rel=1e-9, abs=1e-9)
    for n in (3, 20, 32):      # the plant's own future is unchanged by the look-ahead
        assert p.step(n).co_peak_ppm == ref.step(n).co_peak_ppm
    with pytest.raises(ValueError, match="at least one step"):
        fresh = TunnelPlant(cfg, seed=4)
        fresh.reset(4)
        limit.causal_clone(fresh)


def test_causal_search_runs_the_real_plant_and_unknown_forecasts_are_refused():
    cfg = TunnelConfig()
    kw = dict(steps=700, window=150, lead_in=20)
    lam = 10.0
    causal, cmds = limit.foresight_episode(cfg, 7, lam, forecast="persistence", **kw)
    # the causal search's trajectory is the real plant's under its commands
    assert np.array_equal(limit.replay(cfg, 7, cmds).co_peak, causal.co_peak)
    with pytest.raises(ValueError, match="forecast='psychic' is not one of perfect, persistence"):
        limit.foresight_episode(cfg, 7, lam, forecast="psychic", **kw)


def test_all_fans_is_pointwise_lowest_co():
    cfg = TunnelConfig(traffic_mode="realistic")
    floor = limit.all_fans_episode(cfg, 5, steps=1500).co_peak
    rng = np.random.default_rng(0)
    for cmds in ([15] * 1500, list(rng.integers(0, 33, 1500)), [31] * 1500):
        other = limit.replay(cfg, 5, cmds).co_peak
        assert np.all(floor <= other + 1e-9)


def _pi_commands(cfg, seed, steps, setpoint=24.75):
    """The PI's own commands on the plant (an independent feasible controller)."""
    from tunnel_sim.plant import result_signals
    pi = PIController(setpoint=setpoint)
    plant = TunnelPlant(cfg, seed=seed)
    r = plant.reset(seed)
    cmds = []
    for _ in range(steps):
        sig = result_signals(r)
        n = int(pi.act(Observation(np.zeros(2), sig)).applied[0])
        cmds.append(n)
        r = plant.step(n)
    return cmds


def test_foresight_beats_the_pi_on_its_own_cost():
    """On the same plant copy, the search's Lagrangian cost over the scored window is no worse
    than the PI's (a feasible controller), for a price that makes exceedance matter."""
    cfg = TunnelConfig()
    steps, window, lam = 900, 200, 10.0
    pi = limit.replay(cfg, 7, _pi_commands(cfg, 7, steps))
    traj, cmds = limit.foresight_episode(cfg, 7, lam, steps=steps, window=window, lead_in=30,
                                         prefix_commands=_pi_commands(cfg, 7, steps))
    # the search's trajectory is the plant's: replaying its commands gives the same CO
    assert np.array_equal(limit.replay(cfg, 7, cmds).co_peak, traj.co_peak)

    def cost(t):
        co, e = t.co_peak[-window:], t.energy[-window:]
        return e.sum() + lam * np.sum((co > 25.0) * (1.0 + 0.5 * (co - 25.0)))
    assert cost(traj) <= cost(pi)


def test_safety_rule_exact():
    s = SafetyLayer(co_hard_ppm=25.5, boost_fans=2, n_max=32)
    assert s(10, 25.4, 14) == 10          # below the hard limit: untouched
    assert s(10, 25.6, 14) == 16          # above: base + boost
    assert s(20, 25.6, 14) == 20          # more than base + boost: untouched
    assert s(10, 25.6, 31) == 32          # clipped to the fans installed
    assert s(10, float("nan"), 14) == 16  # an unknown CO counts as above
    assert (s.interventions, s.steps) == (3, 5)
    off = SafetyLayer(25.5, 2, 32, enabled=False)
    assert off(10, 40.0, 14) == 10 and off.interventions == 0


def _run_loop(ctl, seed, steps, mode="smooth"):
    from kac_controller.profiles import TunnelProfile
    from tunnel_sim.plant import result_signals
    prof = TunnelProfile()
    plant = TunnelPlant(TunnelConfig(traffic_mode=mode), seed=seed)
    r = plant.reset(seed)
    ctl.reset(seed)
    out = []

    def obs_of(r):
        sig = result_signals(r)
        state = np.array([min(1, max(0, (r.co_peak_ppm - 15) / 20)),
                          min(1, max(0, sig["pollutant_source_total_ppm_s"] / 5))])
        return Observation(state, sig), prof.reward(r.co_peak_ppm, r.energy_kwh)
    obs, _ = obs_of(r)
    for t in range(steps):
        n = int(ctl.act(obs).applied[0])
        out.append(n)
        r = plant.step(n)
        obs, rew = obs_of(r)
        ctl.observe(rew, obs)
    return out


def test_residual_with_theta_zero_and_no_exploration_is_the_base_exactly():
    ctl = factory.make_controller("kernel_ac_residual", "tunnel",
                                  {"base.setpoint": 24.5, "actor.alpha": 0.0}, seed=3)
    ctl.explore = False
    got = _run_loop(ctl, 11, 600, "realistic")
    base = PIController(setpoint=24.5)
    want = _run_loop(_Wrap(base), 11, 600, "realistic")
    assert got == want
    assert np.all(ctl.theta_ == 0.0)


class _Wrap:
    def __init__(self, c):
        self.c = c

    def act(self, o):
        return self.c.act(o)

    def observe(self, r, o):
        return None

    def reset(self, seed=None):
        self.c.reset(seed)


def test_residual_learns_and_stays_within_its_bounds():
    ctl = factory.make_controller("kernel_ac_residual", "tunnel",
                                  {"residual.residual_max_fans": 2.0}, seed=4)
    cmds = _run_loop(ctl, 12, 400)
    assert np.any(ctl.theta_ != 0.0)               # it learned online
    assert all(0 <= n <= 32 for n in cmds)
    assert abs(ctl.last_residual_) <= 2.0


def test_residual_never_below_base_above_the_hard_limit():
    ctl = factory.make_controller("kernel_ac_residual", "tunnel",
                                  {"residual.co_hard_ppm": 24.0, "residual.residual_max_fans": 6.0,
                                   "actor.theta0": -3.0}, seed=5)
    ctl.reset(5)
    sig = {"co_peak_ppm": 27.0, "pollutant_source_total_ppm_s": 2.6, "fans_running": 15.0}
    n = int(ctl.act(Observation(np.array([0.6, 0.5]), sig)).applied[0])
    assert n >= ctl.last_base_ and ctl.interventions_ == 1
    ctl.observe(-1.0, Observation(np.array([0.5, 0.5]), {**sig, "co_peak_ppm": 22.0}))
    n = int(ctl.act(Observation(np.array([0.5, 0.5]), {**sig, "co_peak_ppm": 22.0})).applied[0])
    assert n < ctl.last_base_ and ctl.interventions_ == 1    # below it, the learner cuts fans


def test_residual_parameters_are_declared():
    names = {s.name for s in factory.parameter_specs("kernel_ac_residual", "tunnel")}
    assert {"residual.co_hard_ppm", "base.setpoint", "critic.window", "actor.alpha"} <= names
    with pytest.raises(ValueError):
        factory.parameter_specs("kernel_ac_residual", "crawler")
