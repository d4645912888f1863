"""The plant against physics: closed-form steady state, mass balance, positivity, energy."""
import numpy as np
import pytest

from tunnel_sim import TunnelConfig, TunnelPlant

CSV_HEADER = "step,car,bus,truck\n"


def constant_traffic_csv(tmp_path, car=15, bus=1, truck=4, rows=10):
    p = tmp_path / "const.csv"
    p.write_text(CSV_HEADER + "".join(f"{k},{car},{bus},{truck}\n" for k in range(rows)))
    return str(p)


def momentum_residual(cfg, u, nfan, counts, speeds_ms, p_nat=0.0):
    """Pressure balance written from the model equations (independently of the plant code)."""
    A, L, rho = cfg.cross_section_m2, cfg.tunnel_length_m, cfg.air_density
    k = cfg.portal_loss_in + cfg.portal_loss_out + cfg.wall_friction * L / cfg.hydraulic_diameter_m
    dp_jf = nfan * cfg.fan_efficiency * cfg.fan_thrust_n * (1 - u / cfg.fan_jet_velocity_m_s) / A
    cda = np.array([cfg.cda_car_m2, cfg.cda_bus_m2, cfg.cda_truck_m2])
    n_in_tube = np.asarray(counts) / cfg.plant_seconds_per_step * L / speeds_ms
    w = speeds_ms - u
    dp_tr = rho / (2 * A) * np.sum(n_in_tube * cda * w * np.abs(w))
    return dp_jf + dp_tr + p_nat - 0.5 * rho * k * u * abs(u)


@pytest.mark.parametrize("nfan", [0, 15, 32])
def test_steady_state_matches_closed_form(tmp_path, nfan):
    cfg = TunnelConfig(traffic_mode="csv", traffic_csv=constant_traffic_csv(tmp_path),
                       nat_dp_std_pa=0.0, co_ambient_ppm=1.5, fan_min_on_time_s=0.0,
                       fan_min_off_time_s=0.0)
    plant = TunnelPlant(cfg, seed=3)
    for _ in range(60):
        r = plant.step(nfan)
    u = r.air_velocity_m_s
    speeds = r.vehicle_speed_m_s
    # momentum balance closes
    assert abs(momentum_residual(cfg, u, nfan, r.vehicle_count, speeds)) < 1e-6
    # emission [g/s] = sum_k flow_k [veh/s] * EF_k [g/(veh km)] * L [km] (speeds >= 60 km/h ->
    # no low-speed factor); c_out = c_in + emission / (u A), 1 ppm = 1.145 mg/m3
    ef = np.array([cfg.ef_car_g_km, cfg.ef_bus_g_km, cfg.ef_truck_g_km]) * cfg.emission_multiplier
    emission_g_s = np.sum(r.vehicle_count / cfg.plant_seconds_per_step * ef) * cfg.tunnel_length_m / 1000
    c_out = cfg.co_ambient_ppm + emission_g_s * 1000 / (u * cfg.cross_section_m2) / 1.145
    # first-order upwind is exact at steady state for a uniform source: the last cell holds the
    # outlet value; allow round-off and the residual transient only
    assert r.co_ppm[-1] == pytest.approx(c_out, rel=1e-6)
    assert r.co_peak_ppm == pytest.approx(c_out, rel=1e-6)
    # linear rise along the tube
    x_face = r.cell_position_m + 0.5 * plant.dx
    expected = cfg.co_ambient_ppm + (c_out - cfg.co_ambient_ppm) * x_face / cfg.tunnel_length_m
    np.testing.assert_allclose(r.co_ppm, expected, rtol=1e-6)


def test_fan_authority_and_lag(tmp_path):
    cfg = TunnelConfig(traffic_mode="csv", traffic_csv=constant_traffic_csv(tmp_path),
                       nat_dp_std_pa=0.0)
    co = {}
    for n in (0, 15, 32):
        plant = TunnelPlant(cfg, 1)
        for _ in range(60):
            r = plant.step(n)
        co[n] = r.co_peak_ppm
    assert co[0] > co[15] > co[32]


def _no_source_cfg(**kw):
    return TunnelConfig(emission_multiplier=0.0, co_ambient_ppm=0.0, **kw)


@pytest.mark.parametrize("nat_mean,nfan", [(0.0, 15), (-400.0, 0), (-60.0, 4)])
def test_mass_leaves_only_through_outlet(nat_mean, nfan):
    cfg = _no_source_cfg(nat_dp_mean_pa=nat_mean, nat_dp_std_pa=0.0)
    plant = TunnelPlant(cfg, seed=5)
    rng = np.random.default_rng(0)
    plant.co[:] = rng.uniform(0.0, 50.0, plant.n)
    m0 = plant.total_mass()
    for _ in range(3):
        r = plant.step(nfan)
    assert plant.mass_in == 0.0 and plant.mass_source == 0.0
    assert plant.mass_out > 0.0
    assert plant.total_mass() + plant.mass_out == pytest.approx(m0, rel=1e-12, abs=1e-9)
    if nat_mean < -100:
        assert r.air_velocity_m_s < 0          # reversed flow: leaves through the entry portal


def test_mass_balance_with_source_and_inflow():
    cfg = TunnelConfig(traffic_mode="realistic", nat_dp_std_pa=150.0, nat_dp_tau_s=600.0)
    plant = TunnelPlant(cfg, seed=11)
    m0 = plant.total_mass()
    rng = np.random.default_rng(1)
    for _ in range(300):
        plant.step(int(rng.integers(0, 33)))
    balance = m0 + plant.mass_in + plant.mass_source - plant.mass_out
    assert plant.total_mass() == pytest.approx(balance, rel=1e-10)


def test_stable_nonnegative_over_full_velocity_range_with_reversals():
    # strong, fast natural ventilation swings u through zero; congestion included
    cfg = TunnelConfig(traffic_mode="realistic", nat_dp_mean_pa=-150.0, nat_dp_std_pa=300.0,
                       nat_dp_tau_s=900.0, fan_min_on_time_s=0.0, fan_min_off_time_s=0.0)
    plant = TunnelPlant(cfg, seed=2)
    rng = np.random.default_rng(2)
    us, prev_max = [], plant.co.max()
    for _ in range(2000):
        r = plant.step(int(rng.integers(0, 33)))
        assert np.all(np.isfinite(r.co_ppm))
        assert r.co_ppm.min() >= 0.0
        # discrete maximum principle: no new extremum beyond inflow/old max plus the source
        bound = max(prev_max, cfg.co_ambient_ppm) + r.pollutant_source_ppm_s.max() * cfg.plant_seconds_per_step
        assert r.co_ppm.max() <= bound + 1e-9
        prev_max = r.co_ppm.max()
        us.append(r.air_velocity_m_s)
    us = np.array(us)
    assert us.min() < -2.0 and us.max() > 8.0
    assert np.sum(np.diff(np.sign(us)) != 0) >= 2


def test_extreme_velocities_respect_courant_limit():
    for nat in (-500.0, 500.0):
        cfg = TunnelConfig(nat_dp_mean_pa=nat, nat_dp_std_pa=0.0, cell_length_m=5.0)
        plant = TunnelPlant(cfg, 1)
        for _ in range(5):
            r = plant.step(32 if nat > 0 else 0)
        assert plant.last_substeps >= abs(r.air_velocity_m_s) * cfg.plant_seconds_per_step / plant.dx
        assert r.co_ppm.min() >= 0.0


def test_energy_is_fan_minutes_times_power_plus_starts():
    cfg = TunnelConfig()
    plant = TunnelPlant(cfg, seed=4)
    rng = np.random.default_rng(4)
    run_min = starts = 0
    energy = 0.0
    for _ in range(400):
        r = plant.step(int(rng.integers(0, 33)))
        run_min += r.fans_running
        starts += r.fans_started
        energy += r.energy_kwh
    assert starts > 0
    expected = 30.0 * run_min / 60.0 + 0.3 * 30.0 * starts / 60.0
    assert energy == pytest.approx(expected, rel=1e-12)
    assert starts == plant.allocator.starts.sum()


def test_fixed_15_fans_energy_matches_table1():
    plant = TunnelPlant(TunnelConfig(fan_rotation_threshold_h=0.0), 1)
    e = sum(plant.step(15).energy_kwh for _ in range(500))
    assert e == pytest.approx(3750.0)


def test_same_seed_same_episode_different_seed_differs():
    for mode in ("smooth", "realistic"):
        cfg = TunnelConfig(traffic_mode=mode)

        def run(seed):
            p = TunnelPlant(cfg, seed)
            rng = np.random.default_rng(9)
            return np.array([np.r_[p.step(int(rng.integers(0, 33))).co_ppm, p.u]
                             for _ in range(300)])
        a, b, c = run(7), run(7), run(8)
        assert np.array_equal(a, b)
        assert not np.allclose(a, c)
        # reset(seed) reproduces too
        p = TunnelPlant(cfg, 7)
        p.step(3)
        p.reset(7)
        rng = np.random.default_rng(9)
        d = np.array([np.r_[p.step(int(rng.integers(0, 33))).co_ppm, p.u] for _ in range(300)])
        assert np.array_equal(a, d)


def test_step_result_fields_and_step0():
    plant = TunnelPlant(TunnelConfig(), 1)
    r0 = plant.reset(1)
    assert r0.step == 0 and r0.plant_time_s == 0.0 and r0.energy_kwh == 0.0
    assert r0.fans_running == 15 and r0.fans_started == 0
    assert len(r0.co_ppm) == len(r0.cell_position_m) == len(r0.pollutant_source_ppm_s) == 66
    assert r0.vehicle_class == ("car", "bus", "truck")
    r1 = plant.step(20)
    assert r1.step == 1 and r1.plant_time_s == 60.0
    assert r1.fans_commanded == 20 and r1.fans_running == 20 and r1.fans_started == 5
    assert r1.co_peak_ppm == r1.co_ppm.max()
    r1.co_ppm[:] = -1     # results are copies
    assert plant.co.min() >= 0


def test_calibration_uncontrolled_row():
    """Table 1 uncontrolled row (24.48 / 2.23): one seed of the default smooth plant."""
    plant = TunnelPlant(TunnelConfig(), seed=1)
    co = np.array([plant.step(15).co_peak_ppm for _ in range(5000)])[-500:]
    assert 23.0 < co.mean() < 26.0
    assert 1.4 < co.std() < 3.2


def test_deepcopy_snapshot_continues_identically():
    import copy
    p = TunnelPlant(TunnelConfig(traffic_mode="realistic"), 3)
    for _ in range(50):
        p.step(12)
    q = copy.deepcopy(p)
    a = [p.step(20).co_ppm for _ in range(30)]
    b = [q.step(20).co_ppm for _ in range(30)]
    np.testing.assert_array_equal(a, b)
