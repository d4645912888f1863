"""Configuration of the tunnel ventilation plant (frozen, validated dataclass).

Every field is declared with ``kac_ros_common.schema.setting``: description, unit, range
(``min``/``max``, inclusive) or ``choices``, and ``source``, where the default comes from
([paper], [src], [derived], [choice], [calibrated]; see docs/tunnel_plant.md). ``structural``
marks the fields that fix array sizes. None may change while a node runs: the plant is built
from them at start (the tunnel_sim node declares every field read-only).

Invalid values raise ``ValueError`` naming the field, the value and the valid range
(``schema.validate``; the cross-field rules are ``TunnelConfig._extra_checks``).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from kac_ros_common.schema import Validated, refuse_unknown, setting

TRAFFIC_MODES = ("smooth", "realistic", "csv")


@dataclass(frozen=True)
class TunnelConfig(Validated):
    # --- geometry and resolution ---------------------------------------------------------
    tunnel_length_m: float = setting(3300.0, "length of the tube", unit="m", min=100.0,
                                     max=20000.0, structural=True,
                                     source="[src] Dunnae tunnel, 3.3 km per tube")
    cell_length_m: float = setting(50.0, "finite-volume cell length (the tube length is divided "
                                   "into round(L/dx) equal cells)", unit="m", min=5.0, max=500.0,
                                   structural=True, source="[choice] ~50 m cells")
    cross_section_m2: float = setting(70.0, "tube cross-section", unit="m2", min=20.0, max=200.0,
                                      source="[src] typical 2-lane tube")
    hydraulic_diameter_m: float = setting(8.5, "hydraulic diameter", unit="m", min=3.0, max=20.0,
                                          source="[src] typical 2-lane tube")
    wall_friction: float = setting(0.02, "Darcy wall friction coefficient lambda", min=0.005,
                                   max=0.1, source="[src] typical")
    portal_loss_in: float = setting(0.5, "entry portal loss coefficient", min=0.0, max=5.0,
                                    source="[src]")
    portal_loss_out: float = setting(1.0, "exit portal loss coefficient", min=0.0, max=5.0,
                                     source="[src]")
    air_density: float = setting(1.15, "air density", unit="kg/m3", min=0.8, max=1.4,
                                 source="[src]")

    # --- jet fans --------------------------------------------------------------------------
    fans_installed: int = setting(32, "jet fans installed in the tube", min=1, max=255,
                                  structural=True, source="[paper]")
    fans_nominal: int = setting(15, "nominal (uncontrolled / fail-safe) fan count", min=0, max=255,
                                source="[paper]")
    fan_thrust_n: float = setting(1100.0, "static thrust of one jet fan", unit="N", min=100.0,
                                  max=5000.0, source="[src] 1000-1250 N")
    fan_efficiency: float = setting(0.75, "installation efficiency of the thrust", min=0.1,
                                    max=1.0, source="[src] 0.7-0.8")
    fan_jet_velocity_m_s: float = setting(30.0, "jet velocity at the fan outlet", unit="m/s",
                                          min=5.0, max=60.0, source="[src] ~30 m/s")
    fan_power_kw: float = setting(30.0, "electrical power of one running fan", unit="kW", min=0.0,
                                  max=500.0, source="[derived] 3750 kWh / (15 fans x 500 min)")
    fan_startup_surcharge: float = setting(0.3, "extra power fraction during a fan's first "
                                           "fan_startup_duration_s", min=0.0, max=5.0,
                                           source="[paper] ~30 %")
    fan_startup_duration_s: float = setting(60.0, "duration of the start-up surcharge", unit="s",
                                            min=0.0, max=3600.0, source="[paper] first minute")
    fan_min_on_time_s: float = setting(300.0, "minimum time a started fan stays on", unit="s",
                                       min=0.0, max=86400.0, source="[choice] typical 5-10 min")
    fan_min_off_time_s: float = setting(300.0, "minimum time a stopped fan stays off", unit="s",
                                        min=0.0, max=86400.0, source="[choice] typical 5-10 min")
    fan_rotation_threshold_h: float = setting(4.0, "rotate one running fan for an idle one when "
                                              "their run-hours differ by more than this (0 "
                                              "disables rotation)", unit="h", min=0.0, max=1000.0,
                                              source="[choice]")

    # --- numerics --------------------------------------------------------------------------
    plant_seconds_per_step: float = setting(60.0, "tunnel physics integrated per control step",
                                            unit="s", min=1.0, max=3600.0,
                                            source="[paper] one minute")
    cfl: float = setting(0.9, "Courant number limit of the explicit upwind sub-steps", min=0.05,
                         max=1.0, source="[choice] CFL stability: dt <= 0.9 dx/|u|")
    max_substep_s: float = setting(10.0, "largest sub-step (bounds the velocity integration "
                                   "step)", unit="s", min=0.1, max=60.0,
                                   source="[choice] << air time constant ~35 s")

    # --- pollutant -------------------------------------------------------------------------
    co_ambient_ppm: float = setting(1.0, "CO of the air entering at the upwind portal", unit="ppm",
                                    min=0.0, max=20.0, source="[src] 1-3 ppm")
    ef_car_g_km: float = setting(1.5, "base CO emission factor, car", unit="g/(veh km)", min=0.0,
                                 max=100.0, source="[src] fleet 1.1-4.2 g/(veh km)")
    ef_bus_g_km: float = setting(4.0, "base CO emission factor, bus", unit="g/(veh km)", min=0.0,
                                 max=100.0, source="[src] fleet 1.1-4.2 g/(veh km)")
    ef_truck_g_km: float = setting(4.0, "base CO emission factor, truck", unit="g/(veh km)",
                                   min=0.0, max=100.0, source="[src] fleet 1.1-4.2 g/(veh km)")
    emission_multiplier: float = setting(5.42, "calibration multiplier on all emission factors "
                                         "(15 fixed fans -> peak-CO mean ~24.5 ppm in smooth "
                                         "mode)", min=0.0, max=100.0,
                                         source="[calibrated] docs/tunnel_plant.md")
    ef_speed_exponent: float = setting(0.7, "emission factor x (v_ref/v)^exponent below v_ref",
                                       min=0.0, max=3.0, source="[choice]")
    ef_speed_ref_kmh: float = setting(60.0, "speed below which emissions per km rise", unit="km/h",
                                      min=1.0, max=200.0, source="[choice]")
    ef_speed_factor_max: float = setting(3.0, "cap of the low-speed emission factor", min=1.0,
                                         max=10.0, source="[choice]")

    # --- vehicles --------------------------------------------------------------------------
    cda_car_m2: float = setting(0.75, "drag area Cd*A, car", unit="m2", min=0.0, max=20.0,
                                source="[src]")
    cda_bus_m2: float = setting(4.5, "drag area Cd*A, bus", unit="m2", min=0.0, max=20.0,
                                source="[src]")
    cda_truck_m2: float = setting(5.7, "drag area Cd*A, truck", unit="m2", min=0.0, max=20.0,
                                  source="[src]")
    speed_car_kmh: float = setting(80.0, "free-flow speed, car", unit="km/h", min=5.0, max=150.0,
                                   source="[choice] tunnel speed limit 80")
    speed_bus_kmh: float = setting(75.0, "free-flow speed, bus", unit="km/h", min=5.0, max=150.0,
                                   source="[choice]")
    speed_truck_kmh: float = setting(70.0, "free-flow speed, truck", unit="km/h", min=5.0,
                                     max=150.0, source="[choice]")
    share_car: float = setting(0.75, "share of cars in the traffic", min=0.0, max=1.0,
                               source="[choice]")
    share_bus: float = setting(0.05, "share of buses in the traffic", min=0.0, max=1.0,
                               source="[choice]")
    share_truck: float = setting(0.20, "share of trucks in the traffic", min=0.0, max=1.0,
                                 source="[choice]")

    # --- traffic ---------------------------------------------------------------------------
    traffic_mode: str = setting("smooth", "smooth: expected counts + slow AR noise, no "
                                "congestion (paper setting); realistic: Poisson counts + "
                                "congestion; csv: counts from traffic_csv", choices=TRAFFIC_MODES,
                                source="[choice]")
    traffic_csv: str = setting("", "CSV file of counts (traffic_mode=csv), see "
                               "traffic.load_counts_csv", source="[choice]")
    traffic_mean_veh_h: float = setting(1000.0, "mean traffic over the week", unit="veh/h",
                                        min=0.0, max=10000.0, source="[choice] not public")
    traffic_noise_sigma: float = setting(0.1, "std of the slow log-normal traffic noise", min=0.0,
                                         max=2.0, source="[choice] ~0.1")
    traffic_noise_tau_s: float = setting(1800.0, "correlation time of the traffic noise", unit="s",
                                         min=1.0, max=1e6, source="[choice]")
    start_weekday: int = setting(0, "weekday at plant time 0 (0 = Monday)", min=0, max=6,
                                 source="[choice]")
    start_hour: float = setting(5.5, "hour of day at plant time 0", unit="h", min=0.0, max=24.0,
                                source="[calibrated] evaluation window = Thursday 08:30-16:50")
    congestion_rate_per_day: float = setting(0.5, "mean congestion onsets per day at mean "
                                             "traffic (realistic mode; rate scales with load^2)",
                                             unit="1/day", min=0.0, max=100.0, source="[choice]")
    congestion_min_s: float = setting(600.0, "shortest congestion episode", unit="s", min=0.0,
                                      max=86400.0, source="[choice]")
    congestion_max_s: float = setting(1800.0, "longest congestion episode", unit="s", min=0.0,
                                      max=86400.0, source="[choice]")
    congestion_speed_min_kmh: float = setting(10.0, "slowest congestion speed", unit="km/h",
                                              min=1.0, max=150.0, source="[choice] congested flow 10-30 km/h")
    congestion_speed_max_kmh: float = setting(30.0, "fastest congestion speed", unit="km/h",
                                              min=1.0, max=150.0, source="[choice] congested flow 10-30 km/h")
    congestion_flow_factor: float = setting(0.8, "entering flow during congestion / normal flow",
                                            min=0.0, max=1.0, source="[choice]")

    # --- natural ventilation ---------------------------------------------------------------
    nat_dp_mean_pa: float = setting(0.0, "mean natural ventilation pressure (+ = traffic "
                                    "direction)", unit="Pa", min=-500.0, max=500.0,
                                    source="[choice]")
    nat_dp_std_pa: float = setting(20.0, "std of the natural ventilation pressure "
                                   "(Ornstein-Uhlenbeck)", unit="Pa", min=0.0, max=500.0,
                                   source="[src] 20-140 Pa across Korean tunnels")
    nat_dp_tau_s: float = setting(14400.0, "correlation time of the natural ventilation pressure",
                                  unit="s", min=1.0, max=1e7, source="[choice] weather scale")

    # ------------------------------------------------------------------------------------
    def _extra_checks(self) -> None:
        if self.fans_nominal > self.fans_installed:
            raise ValueError(f"fans_nominal={self.fans_nominal}: out of range, valid range "
                             f"[0, fans_installed={self.fans_installed}]")
        s = self.share_car + self.share_bus + self.share_truck
        if abs(s - 1.0) > 1e-6:
            raise ValueError(f"share_car+share_bus+share_truck={s!r}: must sum to 1 "
                             f"(valid range [1, 1])")
        if self.cell_length_m > self.tunnel_length_m / 2:
            raise ValueError(f"cell_length_m={self.cell_length_m!r}: out of range, valid range "
                             f"[5.0, tunnel_length_m/2={self.tunnel_length_m / 2}]")
        if self.congestion_max_s < self.congestion_min_s:
            raise ValueError(f"congestion_max_s={self.congestion_max_s!r}: out of range, valid "
                             f"range [congestion_min_s={self.congestion_min_s}, 86400.0]")
        if self.congestion_speed_max_kmh < self.congestion_speed_min_kmh:
            raise ValueError(f"congestion_speed_max_kmh={self.congestion_speed_max_kmh!r}: out "
                             f"of range, valid range [congestion_speed_min_kmh="
                             f"{self.congestion_speed_min_kmh}, 150.0]")
        if self.traffic_mode == "csv" and not self.traffic_csv:
            raise ValueError("traffic_csv='': traffic_mode='csv' needs a file path")

    # ------------------------------------------------------------------------------------
    @property
    def n_cells(self) -> int:
        return max(2, int(round(self.tunnel_length_m / self.cell_length_m)))

    @property
    def dx(self) -> float:
        return self.tunnel_length_m / self.n_cells

    def replace(self, **kw: Any) -> "TunnelConfig":
        return replace(self, **kw)

    @classmethod
    def from_dict(cls, d: dict) -> "TunnelConfig":
        """The config from field values; a name that is not a field is refused (with the
        nearest field name)."""
        refuse_unknown(d, [f.name for f in fields(cls)], cls.__name__)
        return cls(**d)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}
