"""The plant clock, the tunnel profile's time-of-day inputs and the causal traffic forecast,
against hand-computed values."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from kac_controller.profiles import InvalidState, TunnelProfile, TunnelProfileConfig
from tunnel_sim.config import TunnelConfig
from tunnel_sim.forecast import DailyProfile, ForecastSettings, ProfileForecast, forecast_error
from tunnel_sim.plant import TunnelPlant, result_signals
from tunnel_sim.ros_conversions import fill_state
from tunnel_sim.traffic import CountTable


def test_clock_counts_minutes_and_days_from_the_configured_start():
    plant = TunnelPlant(TunnelConfig(start_weekday=3, start_hour=23.0), seed=1)
    r = plant.reset(1)
    assert (r.minute_of_day, r.day_of_week) == (1380.0, 3)        # Thursday 23:00
    for _ in range(59):
        r = plant.step(15)
    assert (r.minute_of_day, r.day_of_week) == (1439.0, 3)
    r = plant.step(15)
    assert (r.minute_of_day, r.day_of_week) == (0.0, 4)           # Friday 00:00
    assert result_signals(r)["day_of_week"] == 4.0


def test_clock_wraps_sunday_to_monday():
    plant = TunnelPlant(TunnelConfig(start_weekday=6, start_hour=23.5), seed=1)
    plant.reset(1)
    for _ in range(30):
        r = plant.step(15)
    assert (r.minute_of_day, r.day_of_week) == (0.0, 0)


def _state(plant_result):
    msg = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0),
                                                 frame_id=""))
    return fill_state(msg, plant_result, episode=1, stamp_ns=0, frame_id="tunnel",
                      fail_safe=False, commands_rejected=0)


def test_profile_time_inputs_are_off_by_default_and_on_when_asked():
    r = TunnelPlant(TunnelConfig(start_hour=6.0, start_weekday=2), seed=1).reset(1)
    msg = _state(r)
    assert msg.minute_of_day == 360.0 and msg.day_of_week == 2
    base = TunnelProfile()
    obs, _ = base.observe(msg)
    assert base.state_dim == 2 == obs.state.size
    assert obs.signals["minute_of_day"] == 360.0 and obs.signals["day_of_week"] == 2.0
    prof = TunnelProfile(TunnelProfileConfig(use_time_of_day=True, use_weekday=True))
    obs2, _ = prof.observe(msg)
    assert prof.state_dim == 5 == obs2.state.size
    np.testing.assert_array_equal(obs2.state[:2], obs.state)
    # 06:00: phase pi/2, sin 1 -> 1.0, cos 0 -> 0.5; Wednesday = 2 -> 2/6
    np.testing.assert_allclose(obs2.state[2:], [1.0, 0.5, 2.0 / 6.0], atol=1e-12)


def test_profile_refuses_a_bad_clock():
    msg = _state(TunnelPlant(TunnelConfig(), seed=1).reset(1))
    msg.minute_of_day = 1440.0
    with pytest.raises(InvalidState):
        TunnelProfile().observe(msg)
    del msg.minute_of_day
    TunnelProfile().observe(msg)          # no clock: fine unless a time input is on
    with pytest.raises(InvalidState):
        TunnelProfile(TunnelProfileConfig(use_time_of_day=True)).observe(msg)


def test_daily_profile_interpolates_between_bin_centres():
    p = DailyProfile(bin_min=60.0)
    p.add(30.0, [2, 0, 0])         # bin 0, centre 00:30
    p.add(100.0, [4, 2, 0])        # bin 1, centre 01:30
    p.add(80.0, [4, 0, 0])         # bin 1 again: mean [4, 1, 0]
    np.testing.assert_allclose(p.value(30.0), [2, 0, 0])
    np.testing.assert_allclose(p.value(60.0), [3, 0.5, 0])
    # empty bins read the mean of all counts seen: [10/3, 2/3, 0]
    fill = np.array([10 / 3, 2 / 3, 0])
    np.testing.assert_allclose(p.value(600.0), fill)
    # periodic: 23:50 lies a third of the way from bin 23's centre (empty) to bin 0's
    np.testing.assert_allclose(p.value(1430.0), (2 / 3) * fill + (1 / 3) * np.array([2, 0, 0]))
    np.testing.assert_allclose(p.value(np.array([30.0, 60.0])), [[2, 0, 0], [3, 0.5, 0]])


def test_daily_profile_from_a_table_of_other_days():
    tab = CountTable(np.array([[1, 0, 0], [3, 0, 0], [5, 0, 0]], float), np.full((3, 3), np.nan),
                     "mem")
    p = DailyProfile(bin_min=1.0)
    p.add_table(tab, start_minute=1439.0, step_s=60.0)      # rows at 23:59.5, 00:00.5, 00:01.5
    assert p.n[1439] == 1 and p.n[0] == 1 and p.n[1] == 1
    np.testing.assert_allclose(p.means()[[1439, 0, 1], 0], [1, 3, 5])


def test_forecast_scales_the_profile_by_a_decaying_level():
    prior = DailyProfile(bin_min=60.0)
    for b in range(24):
        prior.add(60.0 * b + 30.0, [8, 1, 1])        # 10 vehicles per step all day
    fc = ProfileForecast(ForecastSettings(bin_min=60.0, smooth_min=0.0, level_tau_min=10.0),
                         prior)
    fc.observe(630.0, [16, 2, 2], [20.0, 20.0, 20.0])    # twice the profile
    assert fc.level == pytest.approx(math.log(2.0))
    counts, speeds = fc.predict(600.5, 3)
    # bin 10 (10:00-11:00) now holds [8, 1, 1] and [16, 2, 2]: mean [12, 1.5, 1.5]
    prof10 = np.array([12.0, 1.5, 1.5])
    w = np.array([0.0, 1 / 60, 2 / 60]) + 0.5 / 60      # 600.5 .. 602.5 against centre 630
    prof = (1 - (0.5 + w))[:, None] * np.array([8, 1, 1]) + (0.5 + w)[:, None] * prof10
    scale = 2.0 ** np.exp(-np.arange(1, 4) / 10.0)
    np.testing.assert_allclose(counts, prof * scale[:, None])
    np.testing.assert_array_equal(speeds, np.full((3, 3), 20.0))


def test_forecast_error_is_measured_on_realised_counts():
    cfg = TunnelConfig(traffic_mode="smooth", traffic_noise_sigma=0.0)
    e = forecast_error(cfg, 1, ForecastSettings(bin_min=15.0), steps=3000, window=300)
    # noise-free smooth traffic repeats daily (Mon-Thu share one day factor): after two days
    # the profile forecast's error is the interpolation error only, and below persistence's
    assert e["profile"][10] < 0.01 < e["persistence"][10]
