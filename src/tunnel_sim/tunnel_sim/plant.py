"""Road-tunnel ventilation plant: traffic -> CO source, air velocity, CO along the tube, energy.

Pure Python/numpy (no rclpy). Model and parameters: docs/tunnel_plant.md.

    plant = TunnelPlant(TunnelConfig(), seed=1)
    r0 = plant.reset(seed=1)          # state right after reset (step 0, steady state)
    r1 = plant.step(15)               # integrate one control step with 15 fans commanded

Conventions: x = 0 at the entry portal, +x (and + air velocity) = traffic direction. One
control step integrates ``plant_seconds_per_step`` seconds. Step k's result covers the interval
[(k-1)T, kT]; its traffic, source, fan counts and energy are those of that interval, its CO
profile and air velocity are the values at its end.

Physics per step
----------------
* traffic record of the step (counts by class, speeds) -> flow Q_k [veh/s], vehicles in the
  tube N_k = Q_k L / v_k (quasi-steady), uniform CO source
  S = sum_k Q_k EF_k f(v_k) m / (A * 1.145)  [ppm/s]   (EF in g/(veh km), 1 ppm = 1.145 mg/m3)
* the allocator sets the running fans (min on/off, rotation), energy
  E = P (n_run T + surcharge n_started t_start) / 3600  [kWh]
* explicit sub-steps dt <= min(cfl dx/|u|, max_substep_s):
  - air: rho L du/dt = dp_jf + dp_tr + dp_nat - rho/2 Kloss u|u|, linearly implicit Euler
  - CO: first-order upwind finite volumes, direction by the sign of u (reversal safe), ambient CO
    enters at the upwind portal, zero-gradient outflow; Courant number <= 1 so every update is a
    convex combination (non-negative, bounded). The uniform source is added lazily (the cells
    hold c - K, K = source added so far in the step, with the ghost shifted by -K): upwinding
    commutes with adding a constant, so this is the same scheme with one array op less.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from .allocator import JetFanAllocator
from .config import TunnelConfig
from .traffic import KMH, VEHICLE_CLASSES, TrafficSource

PPM_PER_MG_M3 = 1.0 / 1.145   # CO at 25 C


@dataclass
class TunnelStepResult:
    """Everything kac_msgs/TunnelState carries (arrays are copies, safe to keep)."""

    step: int
    plant_time_s: float
    cell_position_m: np.ndarray        # cell centres [m] (shared, read-only)
    co_ppm: np.ndarray                 # CO per cell at the end of the step [ppm]
    co_peak_ppm: float                 # max of co_ppm [ppm]
    pollutant_source_ppm_s: np.ndarray  # traffic CO source per cell during the step [ppm/s]
    vehicle_class: tuple               # ("car", "bus", "truck")
    vehicle_count: np.ndarray          # vehicles entering in the step per class (float; smooth
                                       # mode gives expected values) [-]
    vehicle_speed_m_s: np.ndarray      # mean speed per class [m/s]
    air_velocity_m_s: float            # air velocity at the end of the step [m/s]
    fans_installed: int
    fans_commanded: int                # count asked for (after clipping to [0, installed])
    fans_running: int                  # running during the step (after the allocator)
    fans_started: int                  # switched on at the start of the step
    energy_kwh: float                  # fan energy of the step [kWh]
    natural_pressure_pa: float = 0.0   # natural ventilation pressure during the step [Pa]
    air_velocity_mean_m_s: float = 0.0  # time mean of u over the step [m/s]
    minute_of_day: float = 0.0         # clock time at the end of the step [min since 00:00]
    day_of_week: int = 0               # weekday at the end of the step (0 = Monday)

    @property
    def pollutant_source_total_ppm_s(self) -> float:
        """Sum of the per-cell source over all cells [ppm/s] (see result_signals)."""
        return float(self.pollutant_source_ppm_s.sum())


def result_signals(r: TunnelStepResult) -> dict:
    """Raw signals for Observation.signals (the keys the classical baselines read).

    pollutant_source_total_ppm_s is the SUM over cells of the per-cell source [ppm/s]
    (66 cells at the default resolution); pollutant_source_mean_ppm_s is the mean.
    """
    s = r.pollutant_source_ppm_s
    return {
        "co_peak_ppm": r.co_peak_ppm,
        "pollutant_source_total_ppm_s": float(s.sum()),
        "pollutant_source_mean_ppm_s": float(s.mean()),
        "fans_running": float(r.fans_running),
        "fans_commanded": float(r.fans_commanded),
        "air_velocity_m_s": r.air_velocity_m_s,
        "energy_kwh": r.energy_kwh,
        "fans_installed": float(r.fans_installed),
        "minute_of_day": r.minute_of_day,
        "day_of_week": float(r.day_of_week),
    }


class TunnelPlant:
    """The plant. ``reset(seed)`` then ``step(fan_count)``; deterministic for a seed."""

    CHUNK = 1024

    def __init__(self, config: TunnelConfig | None = None, seed: int = 0,
                 traffic: TrafficSource | None = None):
        self.cfg = cfg = config if config is not None else TunnelConfig()
        self.n = n = cfg.n_cells
        self.dx = cfg.dx
        self.T = cfg.plant_seconds_per_step
        self.cell_position = (np.arange(n) + 0.5) * self.dx
        self.cell_position.flags.writeable = False
        # lumped constants
        self.A = cfg.cross_section_m2
        self.L = cfg.tunnel_length_m
        self.rhoL = cfg.air_density * self.L
        self.kloss = cfg.portal_loss_in + cfg.portal_loss_out + \
            cfg.wall_friction * self.L / cfg.hydraulic_diameter_m
        self.half_rho_k = 0.5 * cfg.air_density * self.kloss
        self.fan_dp0 = cfg.fan_efficiency * cfg.fan_thrust_n / self.A   # Pa per fan at u = 0
        self.inv_uj = 1.0 / cfg.fan_jet_velocity_m_s
        self.ef = np.array([cfg.ef_car_g_km, cfg.ef_bus_g_km, cfg.ef_truck_g_km]) \
            * cfg.emission_multiplier
        self.cda = np.array([cfg.cda_car_m2, cfg.cda_bus_m2, cfg.cda_truck_m2])
        self.src_coef = PPM_PER_MG_M3 / self.A          # (g/s per km of tube... see docstring)
        self.start_energy_kwh = cfg.fan_power_kw * cfg.fan_startup_surcharge * \
            cfg.fan_startup_duration_s / 3600.0
        self.run_energy_kwh = cfg.fan_power_kw * self.T / 3600.0
        self.allocator = JetFanAllocator(cfg.fans_installed, cfg.fan_min_on_time_s,
                                         cfg.fan_min_off_time_s, self.T,
                                         cfg.fan_rotation_threshold_h)
        self.traffic = traffic if traffic is not None else TrafficSource(cfg, seed)
        # buffers
        self._g = np.zeros(n + 2)          # CO with ghost cells at both ends
        self._c = self._g[1:n + 1]         # view: CO per cell
        self._d = np.zeros(n)
        self._src = np.zeros(n)
        self.mass_in = 0.0                 # cumulative CO entering / leaving [ppm m3]
        self.mass_out = 0.0
        self.mass_source = 0.0
        self.reset(seed)

    # -------------------------------------------------------------------------------------
    def _traffic_terms(self, counts: np.ndarray, speeds: np.ndarray):
        """Uniform source [ppm/s], piston coefficients [Pa/(m/s)^2] and speeds, vectorised.

        counts, speeds: (..., 3). Returns s (...), a (..., 3), v (..., 3).
        """
        cfg = self.cfg
        q = counts / self.T                                       # veh/s
        v = speeds
        fac = np.minimum(np.maximum((cfg.ef_speed_ref_kmh * KMH / v) ** cfg.ef_speed_exponent,
                                    1.0), cfg.ef_speed_factor_max)
        s = (q * self.ef * fac).sum(axis=-1) * self.src_coef     # ppm/s, uniform
        nveh = q * self.L / v                                     # vehicles in the tube
        a = 0.5 * cfg.air_density / self.A * nveh * self.cda
        return s, a, v

    def _set_traffic_row(self, j: int) -> None:
        tr = self.traffic
        if self._chunk_id != tr.chunk_id:
            s, a, v = self._traffic_terms(tr._counts, tr._speeds)
            self._chunk_s = s.tolist()
            self._chunk_a = a.tolist()
            self._chunk_v = v.tolist()
            self._chunk_id = tr.chunk_id
        self._s = self._chunk_s[j]
        self._pa = self._chunk_a[j]
        self._pv = self._chunk_v[j]

    def _force(self, u: float, nfan: int) -> tuple[float, float]:
        """Net pressure [Pa] on the air column and its derivative d/du."""
        au = abs(u)
        f = nfan * self.fan_dp0 * (1.0 - u * self.inv_uj) + self._pnat - self.half_rho_k * u * au
        df = -nfan * self.fan_dp0 * self.inv_uj - 2.0 * self.half_rho_k * au
        for a, v in zip(self._pa, self._pv):
            w = v - u
            aw = abs(w)
            f += a * w * aw
            df -= 2.0 * a * aw
        return f, df

    def steady_velocity(self, nfan: int) -> float:
        """Air velocity where the net pressure vanishes, for the current traffic and p_nat."""
        u = 5.0
        for _ in range(100):
            f, df = self._force(u, nfan)
            du = -f / df if df != 0.0 else 0.0
            u += du
            if abs(du) < 1e-12:
                break
        return u

    # -------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> TunnelStepResult:
        cfg = self.cfg
        if seed is not None:
            self.seed = int(seed)
        self.traffic.reset(self.seed)
        self.rng_nat = np.random.default_rng(np.random.SeedSequence([self.seed, 0x4E47]))
        self._nat_a = math.exp(-self.T / cfg.nat_dp_tau_s)
        self._nat_b = cfg.nat_dp_std_pa * math.sqrt(1.0 - self._nat_a ** 2)
        self._nat_eps = self.rng_nat.standard_normal(self.CHUNK)
        self._nat_j = 0
        self._pnat = cfg.nat_dp_mean_pa + cfg.nat_dp_std_pa * float(self.rng_nat.standard_normal())
        self.step_index = 0
        self.plant_time = 0.0
        self.allocator.reset(cfg.fans_nominal)
        # step-0 traffic (peeked, not consumed) sets the initial steady state
        tr = self.traffic
        counts, speeds = tr._counts[0], tr._speeds[0]
        self._chunk_id = -1
        self._set_traffic_row(0)
        self.u = self.steady_velocity(cfg.fans_nominal)
        self._src.fill(self._s)
        c_in = cfg.co_ambient_ppm
        if abs(self.u) > 1e-9:
            cs = np.cumsum(self._src) * self.dx / abs(self.u)
            self._c[:] = c_in + (cs if self.u > 0 else cs[::-1])
        else:
            self._c[:] = c_in
        self.mass_in = self.mass_out = self.mass_source = 0.0
        self.last_substeps = 0
        return self._result(counts, speeds, cfg.fans_nominal, cfg.fans_nominal, 0, 0.0, self.u)

    def clock(self, plant_time_s: float) -> tuple[float, int]:
        """(minute of day [min], day of week 0 = Monday) at ``plant_time_s`` after the episode
        start, which is the config's ``start_weekday`` at ``start_hour``."""
        t_min = self.cfg.start_weekday * 1440.0 + self.cfg.start_hour * 60.0 + plant_time_s / 60.0
        day, minute = divmod(t_min, 1440.0)
        return minute, int(day) % 7

    def _result(self, counts, speeds, commanded, running, started, energy, umean):
        c = self._c.copy()
        minute, day = self.clock(self.plant_time)
        return TunnelStepResult(
            step=self.step_index, plant_time_s=self.plant_time,
            cell_position_m=self.cell_position, co_ppm=c, co_peak_ppm=float(c.max()),
            pollutant_source_ppm_s=self._src.copy(), vehicle_class=VEHICLE_CLASSES,
            vehicle_count=counts.copy(), vehicle_speed_m_s=speeds.copy(),
            air_velocity_m_s=self.u, fans_installed=self.cfg.fans_installed,
            fans_commanded=int(commanded), fans_running=int(running), fans_started=int(started),
            energy_kwh=float(energy), natural_pressure_pa=self._pnat,
            air_velocity_mean_m_s=float(umean), minute_of_day=minute, day_of_week=day)

    # -------------------------------------------------------------------------------------
    def clone(self) -> "TunnelPlant":
        """A copy whose future equals this plant's for the same commands (the look-ahead of
        tunnel_sim.limit).

        About 10 times cheaper than copy.deepcopy: the read-only arrays (cell positions, traffic
        chunk arrays, which the plant and traffic replace and never change in place) are
        shared; the CO buffers, the allocator and both random generators are copied
        (tests/tunnel/test_tunnel_limit_residual.py checks it against deepcopy over chunk
        boundaries)."""
        q = copy.copy(self)
        q._g = self._g.copy()
        q._c = q._g[1:self.n + 1]
        q._d = self._d.copy()
        q._src = self._src.copy()
        q.allocator = copy.deepcopy(self.allocator)
        q.rng_nat = copy.deepcopy(self.rng_nat)
        q.traffic = self.traffic.clone()
        return q

    def clone_with(self, traffic, natural_noise: bool = True) -> "TunnelPlant":
        """:meth:`clone` driven by another traffic source (anything with ``next``, ``clone``,
        ``step_index`` and ``chunk_id``); with ``natural_noise`` False the natural pressure
        relaxes to its mean without noise, the conditional mean of its Ornstein-Uhlenbeck
        process (a forecast's copy)."""
        q = self.clone()
        q.traffic = traffic
        if not natural_noise:
            q._nat_b = 0.0
        return q

    def step(self, fan_count: int) -> TunnelStepResult:
        """Integrate one control step with ``fan_count`` fans commanded (clipped to range)."""
        cfg = self.cfg
        nreq = min(max(int(fan_count), 0), cfg.fans_installed)
        tr = self.traffic
        counts, speeds = tr.next()
        self._set_traffic_row(tr.step_index - 1 - tr._chunk_start)
        # natural ventilation (exact OU discretisation)
        j = self._nat_j
        if j >= self.CHUNK:
            self._nat_eps = self.rng_nat.standard_normal(self.CHUNK)
            j = 0
        self._pnat = cfg.nat_dp_mean_pa + (self._pnat - cfg.nat_dp_mean_pa) * self._nat_a + \
            self._nat_b * self._nat_eps[j]
        self._nat_j = j + 1
        nrun, nstart = self.allocator.allocate(nreq)
        energy = nrun * self.run_energy_kwh + nstart * self.start_energy_kwh
        s = self._s
        self._src.fill(s)

        # sub-steps
        g, d, n = self._g, self._d, self.n
        dx, cflmax, dtmax = self.dx, cfg.cfl, cfg.max_substep_s
        c_in = cfg.co_ambient_ppm
        rhoL = self.rhoL
        u = self.u
        rem = self.T
        usum = 0.0
        m_in = m_out = 0.0
        nsub = 0
        gc, gup, gdn = self._c, g[0:n], g[2:n + 2]
        # force terms constant over the step (fans, natural pressure, losses, piston coeffs)
        fan0 = nrun * self.fan_dp0
        fan1 = fan0 * self.inv_uj
        f0 = fan0 + self._pnat
        hrk = self.half_rho_k
        (a0, a1, a2), (v0, v1, v2) = self._pa, self._pv
        cfl_dx = cflmax * dx
        K = 0.0
        while rem > 1e-9:
            au = u if u >= 0.0 else -u
            dt = rem if rem < dtmax else dtmax
            if au * dt > cfl_dx:
                dt = cfl_dx / au
            while True:
                w0 = v0 - u
                w1 = v1 - u
                w2 = v2 - u
                aw0 = w0 if w0 >= 0.0 else -w0
                aw1 = w1 if w1 >= 0.0 else -w1
                aw2 = w2 if w2 >= 0.0 else -w2
                f = f0 - fan1 * u - hrk * u * au + a0 * w0 * aw0 + a1 * w1 * aw1 + a2 * w2 * aw2
                df = -fan1 - 2.0 * (hrk * au + a0 * aw0 + a1 * aw1 + a2 * aw2)
                un = u + dt * f / (rhoL - dt * df)
                aun = un if un >= 0.0 else -un
                if aun * dt <= dx:                  # guarantee Courant <= 1
                    break
                dt = cfl_dx / aun
            u = un
            C = aun * dt / dx
            # uniform source added lazily: the cells hold c - K (K = source added so far in
            # the step); upwinding commutes with adding a constant when the ghost is shifted too
            if u >= 0.0:
                g[0] = c_in - K
                m_out += C * (float(g[n]) + K)
                np.subtract(gup, gc, out=d)
            else:
                g[n + 1] = c_in - K
                m_out += C * (float(g[1]) + K)
                np.subtract(gdn, gc, out=d)
            m_in += C
            d *= C
            gc += d
            K += s * dt
            usum += u * dt
            rem -= dt
            nsub += 1
        gc += K
        m_in *= c_in
        vol = dx * self.A
        self.mass_in += m_in * vol
        self.mass_out += m_out * vol
        self.mass_source += s * n * vol * self.T
        self.u = u
        self.last_substeps = nsub
        self.step_index += 1
        self.plant_time += self.T
        return self._result(counts, speeds, nreq, nrun, nstart, energy, usum / self.T)

    # -------------------------------------------------------------------------------------
    def __getstate__(self):
        st = self.__dict__.copy()
        del st["_c"]                        # a view into _g; rebuilt on unpickle / deepcopy
        return st

    def __setstate__(self, st):
        self.__dict__.update(st)
        self._c = self._g[1:self.n + 1]

    @property
    def co(self) -> np.ndarray:
        return self._c

    def total_mass(self) -> float:
        """CO in the tube [ppm m3]."""
        return float(self._c.sum()) * self.dx * self.A
