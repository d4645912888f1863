"""The PI's time-of-day feed-forward, the forecast-fed search and the predictive study's
front reading, against hand-computed values."""
import json
import math

import numpy as np
import pytest

from kac_controller.baselines import DailySourceProfile, PIController
from kac_controller.interface import Observation
from kac_tools.experiments.predictive import TrialCache, energy_at
from tunnel_sim import limit
from tunnel_sim.config import TunnelConfig
from tunnel_sim.forecast import ForecastSettings


def obs(co, src, minute):
    return Observation(np.array([0.0]), {"co_peak_ppm": co, "pollutant_source_total_ppm_s": src,
                                         "minute_of_day": minute})


def test_daily_source_profile_reads_nan_until_both_bins_are_seen():
    p = DailySourceProfile(60.0)
    p.add(30.0, 2.0)
    assert p.value(30.0) == 2.0
    assert math.isnan(p.value(60.0))           # bin 1 unseen
    p.add(90.0, 4.0)
    p.add(100.0, 6.0)
    assert p.value(60.0) == pytest.approx(0.5 * 2.0 + 0.5 * 5.0)


def test_pi_time_of_day_feed_forward_scales_the_source_by_the_profile_ratio():
    kw = dict(setpoint=24.0, kp=0.0, ki=0.0, k_ff=10.0, source_ref=2.0, q_hyst=0.0,
              tod_bin_min=60.0)
    pi = PIController(tod_lead_min=60.0, **kw)
    plain = PIController(**kw)
    # a day in which the source is 2 ppm/s in hour 0 and 3 ppm/s in hour 1
    pi.act(obs(24.0, 3.0, 90.0))
    # at 00:30 with source 2: the profile ratio 01:30 / 00:30 = 3 / 2 -> fed forward 3 ppm/s
    assert pi.act(obs(24.0, 2.0, 30.0)).applied[0] == 20       # 15 + 10 (3/2 - 1)
    assert plain.act(obs(24.0, 2.0, 30.0)).applied[0] == 15
    # unseen bins: ratio 1, the plain feed-forward
    fresh = PIController(tod_lead_min=60.0, **kw)
    assert fresh.act(obs(24.0, 3.0, 600.0)).applied[0] == 20


def test_pi_time_of_day_off_by_default_ignores_the_clock():
    pi = PIController()
    o = Observation(np.array([0.0]), {"co_peak_ppm": 25.0, "pollutant_source_total_ppm_s": 2.6})
    assert pi.act(o).applied[0] == PIController().act(o).applied[0]


def test_pi_refuses_a_bin_that_does_not_divide_the_day():
    with pytest.raises(ValueError, match="tod_bin_min"):
        PIController(tod_bin_min=7.0)


def test_forecast_search_runs_the_real_plant():
    cfg = TunnelConfig(traffic_mode="realistic")
    kw = dict(steps=700, window=40, lead_in=5, horizon=4)
    traj, cmds = limit.foresight_episode(cfg, 3, 6.0, forecast="profile",
                                         forecast_settings=ForecastSettings(bin_min=30.0),
                                         **kw)
    assert np.array_equal(limit.replay(cfg, 3, cmds).co_peak, traj.co_peak)


def test_forecast_search_equals_foresight_when_the_forecast_is_exact():
    # noise-free smooth traffic at a constant profile: the level is exactly 1, so a forecast
    # with one bin per day and no noise is the real future; natural pressure off
    cfg = TunnelConfig(traffic_noise_sigma=0.0, nat_dp_std_pa=0.0, start_hour=0.0)
    import tunnel_sim.traffic as tr
    flat = np.ones(24)
    old = tr.HOURLY_SHAPE.copy()
    tr.HOURLY_SHAPE[:] = flat
    try:
        kw = dict(steps=300, window=30, lead_in=5, horizon=4)
        a, _ = limit.foresight_episode(cfg, 1, 6.0, forecast="perfect", **kw)
        b, _ = limit.foresight_episode(cfg, 1, 6.0, forecast="profile",
                                       forecast_settings=ForecastSettings(bin_min=1440.0), **kw)
    finally:
        tr.HOURLY_SHAPE[:] = old
    np.testing.assert_allclose(a.co_peak, b.co_peak, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.fans_commanded, b.fans_commanded)


def test_energy_at_interpolates_and_refuses_extrapolation():
    front = [{"over_limit": 0.5, "energy_kwh": 3000.0}, {"over_limit": 0.1, "energy_kwh": 4000.0}]
    assert energy_at(front, "over_limit", 0.3) == pytest.approx(3500.0)
    assert energy_at(front, "over_limit", 0.6) is None
    assert energy_at([], "over_limit", 0.3) is None


def test_trial_cache_resumes_from_its_file(tmp_path):
    calls = []

    def fn(x):
        calls.append(x)
        return {"v": x * 2}

    c = TrialCache(tmp_path / "t.jsonl")
    assert c.get("a", fn, 3) == {"v": 6}
    assert TrialCache(tmp_path / "t.jsonl").get("a", fn, 99) == {"v": 6}
    assert calls == [3]
    assert json.loads((tmp_path / "t.jsonl").read_text())["key"] == "a"
