"""Configuration of the tunnel ventilation plant (frozen, validated dataclass).

Every field carries ``metadata`` with ``description`` and, for numbers, ``min``/``max`` (inclusive
unless ``min_exclusive``), for strings ``choices``; ``structural`` marks fields that fix array
sizes (a ROS node declares those read-only). ``source`` says where the default comes from
([paper], [src], [derived], [choice], [calibrated]); see docs/tunnel_plant.md.

Invalid values raise ``ValueError`` naming the field, the value and the valid range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any


def _f(default, description, lo=None, hi=None, *, source="[choice]", structural=False,
       min_exclusive=False, choices=None, unit=""):
    md = {"description": description + (f" [{unit}]" if unit else ""), "source": source,
          "structural": structural}
    if lo is not None:
        md["min"] = lo
    if hi is not None:
        md["max"] = hi
    if min_exclusive:
        md["min_exclusive"] = True
    if choices is not None:
        md["choices"] = tuple(choices)
    return field(default=default, metadata=md)


TRAFFIC_MODES = ("smooth", "realistic", "csv")


@dataclass(frozen=True)
class TunnelConfig:
    # --- geometry and resolution ---------------------------------------------------------
    tunnel_length_m: float = _f(3300.0, "length of the tube", 100.0, 20000.0, unit="m",
                                source="[src] Dunnae tunnel, 3.3 km per tube", structural=True)
    cell_length_m: float = _f(50.0, "finite-volume cell length (the tube length is divided into "
                              "round(L/dx) equal cells)", 5.0, 500.0, unit="m",
                              source="[choice] notes: ~50 m cells", structural=True)
    cross_section_m2: float = _f(70.0, "tube cross-section", 20.0, 200.0, unit="m2",
                                 source="[src] typical 2-lane tube")
    hydraulic_diameter_m: float = _f(8.5, "hydraulic diameter", 3.0, 20.0, unit="m",
                                     source="[src] typical 2-lane tube")
    wall_friction: float = _f(0.02, "Darcy wall friction coefficient lambda", 0.005, 0.1,
                              source="[src] typical")
    portal_loss_in: float = _f(0.5, "entry portal loss coefficient", 0.0, 5.0, source="[src]")
    portal_loss_out: float = _f(1.0, "exit portal loss coefficient", 0.0, 5.0, source="[src]")
    air_density: float = _f(1.15, "air density", 0.8, 1.4, unit="kg/m3", source="[src]")

    # --- jet fans --------------------------------------------------------------------------
    fans_installed: int = _f(32, "jet fans installed in the tube", 1, 255,
                             source="[paper]", structural=True)
    fans_nominal: int = _f(15, "nominal (uncontrolled / fail-safe) fan count", 0, 255,
                           source="[paper]")
    fan_thrust_n: float = _f(1100.0, "static thrust of one jet fan", 100.0, 5000.0, unit="N",
                             source="[src] 1000-1250 N")
    fan_efficiency: float = _f(0.75, "installation efficiency of the thrust", 0.1, 1.0,
                               source="[src] 0.7-0.8")
    fan_jet_velocity_m_s: float = _f(30.0, "jet velocity at the fan outlet", 5.0, 60.0,
                                     unit="m/s", source="[src] ~30 m/s")
    fan_power_kw: float = _f(30.0, "electrical power of one running fan", 0.0, 500.0, unit="kW",
                             source="[derived] 3750 kWh / (15 fans x 500 min)")
    fan_startup_surcharge: float = _f(0.3, "extra power fraction during a fan's first "
                                      "fan_startup_duration_s", 0.0, 5.0, source="[paper] ~30 %")
    fan_startup_duration_s: float = _f(60.0, "duration of the start-up surcharge", 0.0, 3600.0,
                                       unit="s", source="[paper] first minute")
    fan_min_on_time_s: float = _f(300.0, "minimum time a started fan stays on", 0.0, 86400.0,
                                  unit="s", source="[choice] notes: 5-10 min")
    fan_min_off_time_s: float = _f(300.0, "minimum time a stopped fan stays off", 0.0, 86400.0,
                                   unit="s", source="[choice] notes: 5-10 min")
    fan_rotation_threshold_h: float = _f(
        4.0, "rotate one running fan for an idle one when their run-hours differ by more than "
        "this (0 disables rotation)", 0.0, 1000.0, unit="h", source="[choice]")

    # --- numerics --------------------------------------------------------------------------
    plant_seconds_per_step: float = _f(60.0, "tunnel physics integrated per control step",
                                       1.0, 3600.0, unit="s", source="[paper] one minute")
    cfl: float = _f(0.9, "Courant number limit of the explicit upwind sub-steps", 0.05, 1.0,
                    source="[choice] notes: dt <= 0.9 dx/|u|")
    max_substep_s: float = _f(10.0, "largest sub-step (bounds the velocity integration step)",
                              0.1, 60.0, unit="s", source="[choice] << air time constant ~35 s")

    # --- pollutant -------------------------------------------------------------------------
    co_ambient_ppm: float = _f(1.0, "CO of the air entering at the upwind portal", 0.0, 20.0,
                               unit="ppm", source="[src] 1-3 ppm")
    ef_car_g_km: float = _f(1.5, "base CO emission factor, car", 0.0, 100.0, unit="g/(veh km)",
                            source="[src] fleet 1.1-4.2 g/(veh km)")
    ef_bus_g_km: float = _f(4.0, "base CO emission factor, bus", 0.0, 100.0, unit="g/(veh km)",
                            source="[src] fleet 1.1-4.2 g/(veh km)")
    ef_truck_g_km: float = _f(4.0, "base CO emission factor, truck", 0.0, 100.0,
                              unit="g/(veh km)", source="[src] fleet 1.1-4.2 g/(veh km)")
    emission_multiplier: float = _f(
        5.42, "calibration multiplier on all emission factors (15 fixed fans -> peak-CO mean "
        "~24.5 ppm in smooth mode)", 0.0, 100.0, source="[calibrated] docs/tunnel_plant.md")
    ef_speed_exponent: float = _f(0.7, "emission factor x (v_ref/v)^exponent below v_ref",
                                  0.0, 3.0, source="[choice]")
    ef_speed_ref_kmh: float = _f(60.0, "speed below which emissions per km rise", 1.0, 200.0,
                                 unit="km/h", source="[choice]")
    ef_speed_factor_max: float = _f(3.0, "cap of the low-speed emission factor", 1.0, 10.0,
                                    source="[choice]")

    # --- vehicles --------------------------------------------------------------------------
    cda_car_m2: float = _f(0.75, "drag area Cd*A, car", 0.0, 20.0, unit="m2", source="[src]")
    cda_bus_m2: float = _f(4.5, "drag area Cd*A, bus", 0.0, 20.0, unit="m2", source="[src]")
    cda_truck_m2: float = _f(5.7, "drag area Cd*A, truck", 0.0, 20.0, unit="m2", source="[src]")
    speed_car_kmh: float = _f(80.0, "free-flow speed, car", 5.0, 150.0, unit="km/h",
                              source="[choice] tunnel speed limit 80")
    speed_bus_kmh: float = _f(75.0, "free-flow speed, bus", 5.0, 150.0, unit="km/h",
                              source="[choice]")
    speed_truck_kmh: float = _f(70.0, "free-flow speed, truck", 5.0, 150.0, unit="km/h",
                                source="[choice]")
    share_car: float = _f(0.75, "share of cars in the traffic", 0.0, 1.0, source="[choice]")
    share_bus: float = _f(0.05, "share of buses in the traffic", 0.0, 1.0, source="[choice]")
    share_truck: float = _f(0.20, "share of trucks in the traffic", 0.0, 1.0, source="[choice]")

    # --- traffic ---------------------------------------------------------------------------
    traffic_mode: str = _f("smooth", "smooth: expected counts + slow AR noise, no congestion "
                           "(paper setting); realistic: Poisson counts + congestion; csv: counts "
                           "from traffic_csv", choices=TRAFFIC_MODES, source="[choice]")
    traffic_csv: str = _f("", "CSV file of counts (traffic_mode=csv), see traffic.load_counts_csv",
                          source="[choice]")
    traffic_mean_veh_h: float = _f(1000.0, "mean traffic over the week", 0.0, 10000.0,
                                   unit="veh/h", source="[choice] not public")
    traffic_noise_sigma: float = _f(0.1, "std of the slow log-normal traffic noise", 0.0, 2.0,
                                    source="[choice] notes: ~0.1")
    traffic_noise_tau_s: float = _f(1800.0, "correlation time of the traffic noise", 1.0, 1e6,
                                    unit="s", source="[choice]")
    start_weekday: int = _f(0, "weekday at plant time 0 (0 = Monday)", 0, 6, source="[choice]")
    start_hour: float = _f(5.5, "hour of day at plant time 0", 0.0, 24.0, unit="h",
                           source="[calibrated] evaluation window = Thursday 08:30-16:50")
    congestion_rate_per_day: float = _f(0.5, "mean congestion onsets per day at mean traffic "
                                        "(realistic mode; rate scales with load^2)", 0.0, 100.0,
                                        unit="1/day", source="[choice]")
    congestion_min_s: float = _f(600.0, "shortest congestion episode", 0.0, 86400.0, unit="s",
                                 source="[choice]")
    congestion_max_s: float = _f(1800.0, "longest congestion episode", 0.0, 86400.0, unit="s",
                                 source="[choice]")
    congestion_speed_min_kmh: float = _f(10.0, "slowest congestion speed", 1.0, 150.0,
                                         unit="km/h", source="[src] notes: 10-30 km/h")
    congestion_speed_max_kmh: float = _f(30.0, "fastest congestion speed", 1.0, 150.0,
                                         unit="km/h", source="[src] notes: 10-30 km/h")
    congestion_flow_factor: float = _f(0.8, "entering flow during congestion / normal flow",
                                       0.0, 1.0, source="[choice]")

    # --- natural ventilation ---------------------------------------------------------------
    nat_dp_mean_pa: float = _f(0.0, "mean natural ventilation pressure (+ = traffic direction)",
                               -500.0, 500.0, unit="Pa", source="[choice]")
    nat_dp_std_pa: float = _f(20.0, "std of the natural ventilation pressure "
                              "(Ornstein-Uhlenbeck)", 0.0, 500.0, unit="Pa",
                              source="[src] 20-140 Pa across Korean tunnels")
    nat_dp_tau_s: float = _f(14400.0, "correlation time of the natural ventilation pressure",
                             1.0, 1e7, unit="s", source="[choice] weather scale")

    # ------------------------------------------------------------------------------------
    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            md = f.metadata
            if f.type in ("int", int):
                if isinstance(v, bool) or not isinstance(v, (int,)) and not (
                        isinstance(v, float) and v.is_integer()):
                    raise ValueError(f"{f.name}={v!r}: must be an integer, valid range "
                                     f"[{md.get('min')}, {md.get('max')}]")
                object.__setattr__(self, f.name, int(v))
                v = int(v)
            elif f.type in ("float", float):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ValueError(f"{f.name}={v!r}: must be a number, valid range "
                                     f"[{md.get('min')}, {md.get('max')}]")
                v = float(v)
                object.__setattr__(self, f.name, v)
                if not math.isfinite(v):
                    raise ValueError(f"{f.name}={v!r}: must be finite, valid range "
                                     f"[{md.get('min')}, {md.get('max')}]")
            elif f.type in ("str", str):
                if not isinstance(v, str):
                    raise ValueError(f"{f.name}={v!r}: must be a string")
                if "choices" in md and v not in md["choices"]:
                    raise ValueError(f"{f.name}={v!r}: must be one of {list(md['choices'])}")
                continue
            lo, hi = md.get("min"), md.get("max")
            if lo is not None and hi is not None and not (lo <= v <= hi):
                raise ValueError(f"{f.name}={v!r}: out of range, valid range [{lo}, {hi}]")
        # cross-field checks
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
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown tunnel config field(s): {sorted(unknown)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def field_specs() -> list[dict]:
    """Name, type, default and metadata of every config field (for ROS parameter descriptors)."""
    out = []
    for f in fields(TunnelConfig):
        t = {"int": int, "float": float, "str": str}.get(f.type, f.type) if isinstance(
            f.type, str) else f.type
        out.append({"name": f.name, "type": t, "default": f.default, **dict(f.metadata)})
    return out
