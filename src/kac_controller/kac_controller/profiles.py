"""Task profiles: what a plant's message means to a controller, and what the controller's
action means to the plant. Pure Python (no rclpy); the agent node and the in-process loop share
them, so a ROS run and an in-process run see identical states and rewards.

A profile turns one plant state (a kac_msgs message, or any object with the same attribute
names, e.g. a plant core's step result) into

- ``Observation.state``: the normalised state vector (about [0, 1] per dimension, so the kernel
  width sigma = 0.3 of the paper means something),
- ``Observation.signals``: raw measurements for classical controllers,
- the reward of the transition that led to it,

and refuses states that are malformed (NaN/inf, wrong sizes) with :class:`InvalidState`, so
they never reach a learner. A user with a real plant that speaks the same messages only changes
these parameters (and topic remaps).

:data:`PROFILES` declares the agent's side of every task (tunnel and crawler here, the gym
task's profile in ``gym_profile.py``): one :class:`TaskProfile` entry each, looked up by the
``task`` parameter; ``kac_tools.tasks`` joins it with the plant's side.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kac_ros_common.schema import Spec, Validated, setting
from kac_controller.config import GaussianActorConfig, GibbsActorConfig
from kac_controller.gym_profile import GymProfile, GymProfileConfig
from kac_controller.interface import Action, InvalidState, Observation  # noqa: F401 (re-export)


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise InvalidState(f"{name} = {value} is not finite")
    return value


def _scale(x: float, lo: float, hi: float) -> float:
    """Piecewise-linear scaling of [lo, hi] onto [0, 1], clipped outside."""
    return min(1.0, max(0.0, (x - lo) / (hi - lo)))


# ------------------------------------------------------------------------------------ tunnel

@dataclass(frozen=True)
class TunnelProfileConfig(Validated):
    """How the tunnel's state becomes the learner's state and the reward of Eq. 47.

    State (in this order, each scaled piecewise-linearly to [0, 1] and clipped):
      1. peak CO along the tube, over [co_low, co_high] ppm;
      2. if use_source: the total traffic CO source (sum over cells) over [0, source_high] ppm/s;
         it acts as feed-forward: CO reaches the portal minutes after the traffic emits it;
      3. if use_fans: the fans running over [0, jet_fans_installed] (off by default: with it
         the policy learned period-2 flip-flops of the fan count);
      4. if use_time_of_day: the plant clock's hour as (1 + sin)/2 and (1 + cos)/2 of
         2 pi minute_of_day / 1440 (two inputs; the daily traffic pattern's phase);
      5. if use_weekday: the plant clock's day_of_week / 6 (0 = Monday).
    The clock (minute_of_day, day_of_week) is in Observation.signals whenever the state carries
    it (tunnel_sim's always does), for classical controllers.

    Reward, Eq. 47 with E_JF = energy / energy_unit_kwh:
      r = -((CO - CO_ref) + K E_JF)  if CO > CO_ref,   r = -E_JF  otherwise.
    The paper leaves the unit of E_JF open. energy_unit_kwh = 16 (the energy of all 32 fans
    for one minute, so E_JF is the fraction of full fan power) keeps the two branches
    continuous at CO_ref up to K; energy_unit_kwh = 1 (E_JF in kWh) makes exceeding the limit
    cheaper than ventilating and the learner settles above it (docs/results.md shows both).
    """

    co_ref: float = setting(25.0, "allowable CO level CO_ref of Eq. 47", unit="ppm", min=0.0,
                            max=1000.0, min_exclusive=True)
    k_weight: float = setting(0.045, "energy weight K of Eq. 47 above CO_ref", min=0.0,
                              max=1000.0)
    energy_unit_kwh: float = setting(16.0, "energy unit of E_JF in Eq. 47: E_JF = energy / unit",
                                     unit="kWh", min=0.0, max=1e6, min_exclusive=True)
    co_low: float = setting(15.0, "peak CO mapped to state 0", unit="ppm", min=0.0, max=1000.0)
    co_high: float = setting(35.0, "peak CO mapped to state 1", unit="ppm", min=0.0, max=1000.0)
    use_source: bool = setting(True, "put the total traffic CO source in the state")
    source_high: float = setting(5.0, "total CO source (sum over cells) mapped to state 1",
                                 unit="ppm/s", min=0.0, max=1e6, min_exclusive=True)
    use_fans: bool = setting(False, "put the fans running in the state")
    use_time_of_day: bool = setting(False, "put the plant clock's hour in the state (sine and "
                                    "cosine, two inputs)")
    use_weekday: bool = setting(False, "put the plant clock's weekday in the state")
    jet_fans_installed: int = setting(32, "number of jet fans (action upper bound)",
                                      unit="fans", min=1, max=255)

    def _extra_checks(self) -> None:
        if not self.co_high > self.co_low:
            raise ValueError(f"TunnelProfileConfig.co_high = {self.co_high!r} must be > "
                             f"co_low = {self.co_low!r}")


class TunnelProfile:
    """kac_msgs/TunnelState -> (Observation, reward); fan count -> JetFanCommand value."""

    name = "tunnel"

    def __init__(self, config: TunnelProfileConfig | None = None):
        self.config = config or TunnelProfileConfig()

    @property
    def state_dim(self) -> int:
        c = self.config
        return (1 + int(c.use_source) + int(c.use_fans) + 2 * int(c.use_time_of_day)
                + int(c.use_weekday))

    def reward(self, co_peak_ppm: float, energy_kwh: float) -> float:
        """Eq. 47."""
        c = self.config
        e_jf = energy_kwh / c.energy_unit_kwh
        if co_peak_ppm > c.co_ref:
            return -((co_peak_ppm - c.co_ref) + c.k_weight * e_jf)
        return -e_jf

    def observe(self, msg) -> tuple[Observation, float]:
        c = self.config
        co = np.asarray(msg.co, dtype=float)
        source = np.asarray(msg.pollutant_source, dtype=float)
        if co.size == 0 or co.size != len(msg.cell_position):
            raise InvalidState(f"co has {co.size} cells but cell_position has {len(msg.cell_position)}")
        if source.size != co.size:
            raise InvalidState(f"pollutant_source has {source.size} cells, co has {co.size}")
        # one reduction per array: a sum is finite iff every term is (or it overflowed, which
        # no real CO profile does); the element check runs only to name the bad value
        source_total = float(source.sum())
        if not (math.isfinite(float(co.sum())) and math.isfinite(source_total)):
            if not (np.all(np.isfinite(co)) and np.all(np.isfinite(source))):
                raise InvalidState("co or pollutant_source holds NaN/inf")
            raise InvalidState("co or pollutant_source sums to more than float64 holds")
        co_peak = _finite("co_peak", msg.co_peak)
        energy = _finite("energy", msg.energy)
        air = _finite("air_velocity", msg.air_velocity)
        if energy < 0:
            raise InvalidState(f"energy = {energy} kWh is negative")
        fans = int(msg.jet_fans_running)
        if int(msg.jet_fans_installed) != c.jet_fans_installed:
            raise InvalidState(f"the plant has jet_fans_installed = {int(msg.jet_fans_installed)}, "
                               f"the agent's profile.jet_fans_installed = "
                               f"{c.jet_fans_installed}: the two must agree")
        state = [_scale(co_peak, c.co_low, c.co_high)]
        if c.use_source:
            state.append(_scale(source_total, 0.0, c.source_high))
        if c.use_fans:
            state.append(fans / c.jet_fans_installed)
        signals = {"co_peak_ppm": co_peak, "pollutant_source_total_ppm_s": source_total,
                   "fans_running": float(fans), "air_velocity_m_s": air, "energy_kwh": energy}
        if c.use_time_of_day or c.use_weekday or hasattr(msg, "minute_of_day"):
            minute, day = self._clock(msg)
            signals.update(minute_of_day=minute, day_of_week=float(day))
            if c.use_time_of_day:
                phase = 2.0 * math.pi * minute / 1440.0
                state += [0.5 * (1.0 + math.sin(phase)), 0.5 * (1.0 + math.cos(phase))]
            if c.use_weekday:
                state.append(day / 6.0)
        return Observation(np.asarray(state), signals), self.reward(co_peak, energy)

    @staticmethod
    def _clock(msg) -> tuple[float, int]:
        """The state's plant clock (minute of day, day of week), checked."""
        if not hasattr(msg, "minute_of_day"):
            raise InvalidState("the state has no plant clock (minute_of_day, day_of_week), "
                               "which use_time_of_day / use_weekday need")
        minute = _finite("minute_of_day", msg.minute_of_day)
        day = int(msg.day_of_week)
        if not (0.0 <= minute < 1440.0 and 0 <= day <= 6):
            raise InvalidState(f"clock minute_of_day = {minute}, day_of_week = {day} outside "
                               f"[0, 1440) x [0, 6]")
        return minute, day

    def command(self, action: Action) -> float:
        """The fan count to send: a whole number in [0, jet_fans_installed]."""
        n = float(np.asarray(action.applied, dtype=float).ravel()[0])
        return float(min(self.config.jet_fans_installed, max(0, round(n))))

    @staticmethod
    def actor_setup() -> "ActorSetup":
        """A Gaussian policy over the fan count (bounded by :meth:`parameter_defaults`)."""
        return ActorSetup(GaussianActorConfig)

    def parameter_defaults(self) -> dict:
        """Every controller's action bound is the number of fans installed (a value given
        explicitly wins): the kernel actor-critic's ``actor.high`` and the classical
        baselines' ``baseline.n_max``."""
        fans = self.config.jet_fans_installed
        return {"actor.high": float(fans), "baseline.n_max": int(fans)}

    def discrete_actions(self, step: int) -> tuple[tuple[float, ...], ...]:
        """The deep RL agents' action set: fan counts 0, step, ..., jet_fans_installed."""
        from kac_controller.deep_rl.actions import tunnel_actions
        return tunnel_actions(self.config.jet_fans_installed, step)

    @staticmethod
    def geometry(msg, expected: int) -> int:
        """The state's cell count, checked against ``expected`` (> 0: the plant's)."""
        from kac_controller.checks import check_geometry
        return check_geometry(msg, expected)


# ------------------------------------------------------------------------------------ crawler

@dataclass(frozen=True)
class CrawlerProfileConfig(Validated):
    """The crawler: state = the two normalised joint angles the plant reports (its own
    piecewise-linear scaling to [0, 1]); reward = forward displacement of the body in the step
    times reward_per_m (the paper's reward is the distance moved; the gain only rescales it)."""

    reward_per_m: float = setting(100.0, "reward per metre of forward body motion", unit="1/m",
                                  min=0.0, max=1e6, min_exclusive=True)
    # the plant's joint limits (coupled with the plant's parameters of the same names,
    # kac_tools.tasks): a state whose joint_angle_normalized is not its joint_angle scaled by
    # them is refused
    arm_angle_min: float = setting(-math.pi / 6, "the plant's lower arm joint limit", unit="rad",
                                   min=-math.pi / 2, max=math.pi / 2)
    arm_angle_max: float = setting(math.pi / 6, "the plant's upper arm joint limit", unit="rad",
                                   min=-math.pi / 2, max=math.pi / 2)
    hand_angle_min: float = setting(-5 * math.pi / 6, "the plant's lower hand joint limit",
                                    unit="rad", min=-math.pi, max=math.pi)
    hand_angle_max: float = setting(0.0, "the plant's upper hand joint limit", unit="rad",
                                    min=-math.pi, max=math.pi)
    normalized_tolerance: float = setting(1e-6, "largest difference between a state's "
                                          "joint_angle_normalized and its joint_angle scaled "
                                          "by the joint limits", min=0.0, max=1.0)


class CrawlerProfile:
    """kac_msgs/CrawlerState -> (Observation, reward); motor directions -> MotorCommand value."""

    name = "crawler"
    state_dim = 2

    def __init__(self, config: CrawlerProfileConfig | None = None):
        self.config = config or CrawlerProfileConfig()

    def observe(self, msg) -> tuple[Observation, float]:
        q = np.asarray(msg.joint_angle_normalized, dtype=float)
        if q.size != 2:
            raise InvalidState(f"joint_angle_normalized has {q.size} values, expected 2")
        if not np.all(np.isfinite(q)):
            raise InvalidState("joint_angle_normalized holds NaN/inf")
        displacement = _finite("displacement", msg.displacement)
        angles = np.asarray(msg.joint_angle, dtype=float)
        if angles.size != 2 or not np.all(np.isfinite(angles)):
            raise InvalidState(f"joint_angle {angles.tolist()} is not two finite angles")
        c = self.config
        lo = np.array([c.arm_angle_min, c.hand_angle_min])
        hi = np.array([c.arm_angle_max, c.hand_angle_max])
        scaled = np.clip((angles - lo) / (hi - lo), 0.0, 1.0)   # the plant's normalize_angles
        if np.max(np.abs(scaled - q)) > c.normalized_tolerance:
            raise InvalidState(f"joint_angle_normalized {q.tolist()} is not joint_angle "
                               f"{angles.tolist()} scaled by the joint limits "
                               f"({np.round(scaled, 6).tolist()})")
        signals = {"displacement_m": displacement, "body_position_m": _finite("body_position", msg.body_position),
                   "tip_contact": float(bool(msg.tip_contact))}
        signals.update({f"joint_angle_{i}_rad": float(a) for i, a in enumerate(angles)})
        return Observation(np.clip(q, 0.0, 1.0), signals), displacement * self.config.reward_per_m

    @staticmethod
    def command(action: Action) -> list[int]:
        """Motor directions to send: +1/-1 per joint."""
        return [1 if d > 0 else -1 for d in np.asarray(action.applied, dtype=float).ravel()]

    @staticmethod
    def actor_setup() -> "ActorSetup":
        """A Gibbs policy over the four motor-direction pairs (GibbsActorConfig's default)."""
        return ActorSetup(GibbsActorConfig)

    @staticmethod
    def parameter_defaults() -> dict:
        return {}

    @staticmethod
    def discrete_actions(step: int) -> tuple[tuple[float, ...], ...]:
        from kac_controller.config import CRAWLER_ACTIONS
        return CRAWLER_ACTIONS

    @staticmethod
    def geometry(msg, expected: int) -> int:
        return 0


# ------------------------------------------------------------------------------ the table

@dataclass(frozen=True)
class ActorSetup:
    """The actor a profile needs: its config class and the fields the profile fixes (a value
    given for one of them that differs is refused)."""
    config_class: type
    fixed: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TaskProfile:
    """The agent's side of one task, looked up by the ``task`` parameter (:data:`PROFILES`).

    A profile class provides ``observe(msg) -> (Observation, reward)``, ``command(action)``
    (the value of the command message's ``command_field``), ``state_dim``,
    ``actor_setup() -> ActorSetup``, ``parameter_defaults()`` (controller parameters whose
    default the task's settings decide, e.g. the tunnel's action bounds: the fans installed),
    ``discrete_actions(step)`` (the deep RL agents' action set) and ``geometry(msg, expected)`` (a state's geometry, checked against the expected
    one when that is > 0; the first valid state of an episode fixes it otherwise).
    """
    name: str
    profile_class: type
    config_class: type
    command_field: str                       # the command message's field command() fills
    #: settings that differ from the config classes' defaults (the paper's tunnel settings)
    defaults: dict = field(default_factory=dict)
    #: controller kinds that run on it (None: every controller not declared for one task)
    controllers: tuple | None = None
    #: the agent's extra parameters for this task (the node declares them)
    node_specs: tuple = ()
    #: the name of the node parameter holding the plant's declared geometry ('' = none)
    geometry_param: str = ""


PROFILES: dict[str, TaskProfile] = {p.name: p for p in (
    TaskProfile(
        "tunnel", TunnelProfile, TunnelProfileConfig, command_field="fan_count",
        # controller 3 starts from the nominal 15 of 32 fans (offset + theta_0^T phi = 15);
        # controller 1 (the RLS natural actor-critic) takes natural-gradient steps of 0.05
        defaults={"actor.offset": 15.0, "nac.alpha": 0.05, "dqn.gamma": 0.9},
        controllers=("kernel_ac_main", "kernel_ac_alternative", "kernel_ac_lstd", "nac_rls",
                     "dqn", "fixed", "threshold", "pi", "kernel_ac_residual"),
        node_specs=(Spec("plant_cells", 0, "cells of the tunnel plant's states (its geometry; "
                         "states with another count are rejected); 0 = fixed by the first "
                         "valid state of each episode", unit="cells", min=0, max=1_000_000),),
        geometry_param="plant_cells"),
    # the crawler's settings are the ones of docs/results_crawler.md (Fig. 1 sweeps N)
    TaskProfile(
        "crawler", CrawlerProfile, CrawlerProfileConfig, command_field="direction",
        defaults={"critic.window": 25, "critic.gamma": 0.95, "actor.alpha": 0.005,
                  "features.per_dim": 7, "features.width": 0.1667, "nac.gamma": 0.95,
                  "nac.alpha": 0.05},
        controllers=("kernel_ac_main", "kernel_ac_alternative", "kernel_ac_lstd", "nac_rls",
                     "dqn")),
    # any Gymnasium environment hosted by gym_sim (gym_profile.py); the actor works in
    # normalised action units ([-1, 1] per Box dimension), so its sigma and step are small;
    # per-environment settings: config/gym_*.yaml
    TaskProfile(
        "gym", GymProfile, GymProfileConfig, command_field="action",
        defaults={"actor.sigma_a": 0.3, "actor.alpha": 0.002, "critic.gamma": 0.99,
                  "nac.gamma": 0.99},
        controllers=("kernel_ac_main", "kernel_ac_alternative", "kernel_ac_lstd", "nac_rls")),
)}
