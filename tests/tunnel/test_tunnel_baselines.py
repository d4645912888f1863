"""Classical baselines: interface, PI anti-windup and quantisation, threshold hysteresis."""
import numpy as np
import pytest

from kac_controller.baselines import FixedFans, PIController, ThresholdController
from kac_controller.interface import Action, Controller, Observation, StepInfo
from kac_tools.reports.analysis import tunnel_metrics
from kac_tools.runs.inprocess import run_episode


def obs(co, src=2.89, running=None):
    s = {"co_peak_ppm": co, "pollutant_source_total_ppm_s": src, "air_velocity_m_s": 7.0}
    if running is not None:
        s["fans_running"] = running
    return Observation(state=np.zeros(0), signals=s)


@pytest.mark.parametrize("ctl", [FixedFans(), ThresholdController(), PIController()])
def test_interface(ctl):
    assert isinstance(ctl, Controller)
    a = ctl.act(obs(24.0))
    assert isinstance(a, Action) and a.applied.shape == (1,) and np.array_equal(a.applied, a.sample)
    assert isinstance(ctl.observe(0.0, obs(24.0)), StepInfo)
    ctl.reset(1)


def test_fixed():
    assert FixedFans().act(obs(99)).applied[0] == 15
    assert FixedFans(7).act(obs(0)).applied[0] == 7


def test_pi_antiwindup_integrator_bounded_and_recovers():
    pi = PIController(setpoint=23.0, kp=1.0, ki=0.5)
    lo, hi = pi.integral_bounds
    for _ in range(1000):
        a = pi.act(obs(60.0))
        assert lo <= pi.integral <= hi
    assert a.applied[0] == 32
    assert pi.integral <= hi
    # out of saturation as soon as the error reverses (no wind-down of a huge integral)
    steps = 0
    while pi.act(obs(20.0)).applied[0] == 32:
        steps += 1
        assert steps < 40
    for _ in range(2000):
        pi.act(obs(0.0))
        assert lo <= pi.integral <= hi
    assert pi.n == 0


def test_pi_does_not_integrate_when_allocator_holds_count():
    pi = PIController(setpoint=23.0, kp=0.0, ki=0.5)
    pi.act(obs(30.0, running=15))
    i1 = pi.integral
    for _ in range(20):
        pi.act(obs(30.0, running=15))     # commanded more, but only 15 run (locks)
    assert pi.integral == i1


def test_pi_quantised_integers_in_range():
    rng = np.random.default_rng(0)
    pi = PIController(setpoint=23.5, kp=2.0, ki=0.3, k_ff=10.0, n_min=2, n_max=30)
    for co in rng.uniform(0, 60, 3000):
        n = pi.act(obs(co, src=rng.uniform(0, 8))).applied[0]
        assert n == int(n) and 2 <= n <= 30


def test_pi_quantisation_hysteresis():
    pi = PIController(setpoint=20.0, kp=1.0, ki=0.0, k_ff=0.0, q_hyst=0.3, n_bias=15)
    assert pi.act(obs(20.7)).applied[0] == 15     # v = 15.7: within 0.5 + 0.3
    assert pi.act(obs(20.9)).applied[0] == 16     # v = 15.9 -> 16
    assert pi.act(obs(20.4)).applied[0] == 16     # v = 15.4: held
    assert pi.act(obs(20.1)).applied[0] == 15


def test_threshold_hysteresis():
    th = ThresholdController(co_high=24.0, co_low=22.0, step_up=2, step_down=1, dwell_up=1,
                             dwell_down=1, n_init=10)
    seq = [23.0, 24.5, 24.5, 23.0, 22.5, 21.0, 21.0, 23.9, 22.1]
    want = [10, 12, 14, 14, 14, 13, 12, 12, 12]
    assert [th.act(obs(c)).applied[0] for c in seq] == want


def test_threshold_dwell_and_limits():
    th = ThresholdController(co_high=24.0, co_low=22.0, step_up=5, dwell_up=3, n_init=30)
    out = [th.act(obs(30.0)).applied[0] for _ in range(4)]
    assert out == [32, 32, 32, 32]
    th = ThresholdController(co_high=24.0, co_low=22.0, step_down=1, dwell_down=3, n_init=3)
    out = [th.act(obs(0.0)).applied[0] for _ in range(10)]
    assert out == [2, 2, 2, 1, 1, 1, 0, 0, 0, 0]


def test_bad_args_refused():
    with pytest.raises(ValueError, match="co_low"):
        ThresholdController(co_high=20, co_low=22)
    with pytest.raises(ValueError, match="n"):
        FixedFans(40)


def test_tuned_baselines_beat_fixed_fans_on_the_plant():
    """Full episode, Table 1 window (Thursday daytime): PI and threshold reduce the CO spread
    and the peak of fixed fans (the tuned results are in docs/tunnel_plant.md)."""
    f, p, t = (tunnel_metrics(run_episode("tunnel", kind, 5000, seed=1), window=500)
               for kind in ("fixed", "pi", "threshold"))
    assert p["co_std"] < 0.5 * f["co_std"] and p["co_max"] < f["co_max"] - 1.0
    assert t["co_std"] < f["co_std"] and t["co_max"] < f["co_max"]
    assert 24.0 < p["co_mean"] < 25.5


def test_pi_feed_forward_direction_and_filter():
    raw = PIController(setpoint=24.0, kp=0.0, ki=0.0, k_ff=10.0, source_ref=2.0, q_hyst=0.0)
    filt = PIController(setpoint=24.0, kp=0.0, ki=0.0, k_ff=10.0, source_ref=2.0, q_hyst=0.0,
                        ff_filter_steps=4.0)
    for c in (raw, filt):
        assert c.act(obs(24.0, src=2.0)).applied[0] == 15
    assert raw.act(obs(24.0, src=3.0)).applied[0] == 20        # +50 % source -> +5 fans
    n = [filt.act(obs(24.0, src=3.0)).applied[0] for _ in range(40)]
    assert n[0] == 16 and n == sorted(n) and n[-1] == 20        # first-order approach
