"""The crawling robot plant: joint lattice, motor directions in, body displacement out.

One control step (``CrawlerPlant.step``):

1. the controller sets a turning direction d_k in {+1, -1} for each joint motor;
2. each joint moves by its fixed increment in that direction, clamped at its limits
   (a joint commanded beyond a limit stays there): q' = clip(q + d * increment, min, max);
   both joints move simultaneously at constant rate (q(s) = q + s (q' - q), s in [0, 1]);
3. contact is resolved exactly along that path (``kinematics.segment``): the body moves only
   while the tip is grounded, by the change of the tip's distance ahead of the heel;
4. reward = the body's forward displacement in the step [m]; the agent observes the joint
   angles (optionally with seeded Gaussian sensor noise), normalised to [0, 1].

Because the joints always sit on the lattice {min + k * increment}, the outcome of a step
depends only on (lattice state, action); the plant computes that table once, exactly, at
construction (``transition_table``) and a step is a table look-up plus the measurement. The
same table defines the graph on which ``gait.optimal_gait`` finds the exact optimum.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from kac_ros_common.topics import CRAWLER_ACTIONS

from .config import CrawlerConfig
from .kinematics import Geometry, pose, segment

__all__ = ["ACTIONS", "CrawlerPlant", "CrawlerStepResult", "TransitionTable",
           "normalize_angles", "action_index"]

#: The four joint actions (arm direction, hand direction), indexed 0..3: the MotorCommand
#: interface's table (kac_ros_common.topics.CRAWLER_ACTIONS).
ACTIONS: Tuple[Tuple[int, int], ...] = CRAWLER_ACTIONS


_ACTION_OF = {d: k for k, d in enumerate(ACTIONS)}


def action_index(directions: Sequence[int]) -> int:
    """Index into ACTIONS of a pair of motor directions; ValueError if not two values of +-1."""
    if type(directions) is tuple:                       # fast path for the common case
        k = _ACTION_OF.get(directions)
        if k is not None and type(directions[0]) is int and type(directions[1]) is int:
            return k
    try:
        if isinstance(directions, (str, bytes)) or any(isinstance(v, bool) for v in directions):
            raise ValueError
        d = tuple(int(v) for v in directions)
        if len(d) != 2 or any(float(v) != float(w) for v, w in zip(directions, d)):
            raise ValueError
        return ACTIONS.index(d)
    except (TypeError, ValueError):
        raise ValueError(f"directions = {list(directions) if hasattr(directions, '__iter__') else directions!r}: "
                         "need exactly two values, each +1 or -1") from None


def normalize_angles(config: CrawlerConfig, angles) -> np.ndarray:
    """Piecewise-linear scaling of joint angles to [0, 1]:

        n(q) = 0 for q <= q_min,  (q - q_min) / (q_max - q_min) for q_min < q < q_max,
               1 for q >= q_max,

    per joint (arm, hand). Only noisy measurements can fall outside the limits.
    """
    a = np.asarray(angles, dtype=float)
    lo = np.array([config.arm_angle_min, config.hand_angle_min])
    hi = np.array([config.arm_angle_max, config.hand_angle_max])
    return np.clip((a - lo) / (hi - lo), 0.0, 1.0)


@dataclass(frozen=True)
class CrawlerStepResult:
    """Everything kac_msgs/CrawlerState carries from the plant (plus a few extras).

    Units: angles [rad], positions and displacements [m], time [s].
    """

    step: int                                   # control step in the episode (0 after reset)
    plant_time: float                           # sum of step_duration since reset [s]
    joint_angle: Tuple[float, float]            # measured [arm, hand] (noise included) [rad]
    joint_angle_normalized: Tuple[float, float] # measured, scaled to [0, 1] [-]
    joint_angle_true: Tuple[float, float]       # noise-free [arm, hand] [rad]
    lattice_index: Tuple[int, int]              # (i_arm, j_hand) of the true angles
    state_index: int                            # i_arm * hand_levels + j_hand
    body_position: float                        # heel position along the ground [m]
    displacement: float                         # heel displacement in this step = reward [m]
    tip_x: float                                # tip ahead of the heel, along the ground [m]
    tip_z: float                                # tip height above the ground [m]
    tip_contact: bool                           # tip on the ground at the end of the step
    body_pitch: float                           # nose-up pitch of the body about the heel [rad]
    action: int                                 # index into ACTIONS applied in the step (-1 at reset)

    @property
    def reward(self) -> float:
        """The paper's reward: forward displacement of the body in the step [m]."""
        return self.displacement


@dataclass(frozen=True)
class TransitionTable:
    """Exact step outcomes for every (lattice state, action), computed by the plant.

    Arrays indexed [state, action] with state = i_arm * hand_levels + j_hand.
    """

    next_state: np.ndarray          # int (n_states, 4)
    displacement: np.ndarray        # float (n_states, 4) [m]
    angles: np.ndarray              # float (n_states, 2): true joint angles of each state [rad]
    contact: np.ndarray             # bool (n_states,): tip grounded in that state
    tip_x: np.ndarray               # float (n_states,) [m]
    tip_z: np.ndarray               # float (n_states,) [m]
    pitch: np.ndarray               # float (n_states,) [rad]


def _build_table(config: CrawlerConfig) -> TransitionTable:
    geom = Geometry.from_config(config)
    na, nh = config.arm_levels, config.hand_levels
    i = np.repeat(np.arange(na), nh)
    j = np.tile(np.arange(nh), na)
    angles = np.stack([config.arm_angle_min + i * config.arm_increment,
                       config.hand_angle_min + j * config.hand_increment], axis=1)
    # exact limit values at the ends of the lattice (no rounding drift)
    angles[i == na - 1, 0] = config.arm_angle_max
    angles[j == nh - 1, 1] = config.hand_angle_max
    contact, pitch, ahead, height = pose(geom, angles[:, 0], angles[:, 1])
    n = na * nh
    nxt = np.empty((n, 4), dtype=np.int64)
    disp = np.empty((n, 4), dtype=float)
    for s in range(n):
        for a, (d1, d2) in enumerate(ACTIONS):
            i2 = min(max(i[s] + d1, 0), na - 1)
            j2 = min(max(j[s] + d2, 0), nh - 1)
            s2 = i2 * nh + j2
            nxt[s, a] = s2
            disp[s, a] = 0.0 if s2 == s else segment(geom, angles[s], angles[s2],
                                                     config.substeps).displacement
    for arr in (nxt, disp, angles, contact, ahead, height, pitch):
        arr.setflags(write=False)
    return TransitionTable(nxt, disp, angles, np.asarray(contact), ahead, height, pitch)


class CrawlerPlant:
    """The two-link crawling robot (see module docstring and docs/crawler.md).

    >>> plant = CrawlerPlant(CrawlerConfig(), seed=0)
    >>> r0 = plant.reset(seed=1)          # step 0: links horizontal
    >>> r1 = plant.step((+1, -1))         # arm up, hand down
    >>> r1.displacement                   # reward [m]

    ``seed`` (constructor and ``reset``) seeds the sensor noise (the only random source).
    ``reset(seed=None)`` keeps the current noise stream.
    """

    def __init__(self, config: Optional[CrawlerConfig] = None, seed: Optional[int] = 0):
        self.config = config if config is not None else CrawlerConfig()
        self.table = _build_table(self.config)
        # plain-Python copies of the table for a cheap step (numpy scalar indexing is slow)
        t, c = self.table, self.config
        self._nxt = t.next_state.tolist()
        self._disp = t.displacement.tolist()
        self._per_state = [
            ((float(t.angles[s, 0]), float(t.angles[s, 1])), divmod(s, c.hand_levels),
             float(t.tip_x[s]), float(t.tip_z[s]), bool(t.contact[s]), float(t.pitch[s]))
            for s in range(c.n_states)]
        self._noise: list = []
        self._noise_pos = 0
        self._rng = np.random.default_rng(seed)
        self._seed = seed
        self._state = 0
        self._x = 0.0
        self._t = 0.0
        self._step = 0
        self._last: Optional[CrawlerStepResult] = None
        self.reset(seed)

    # -- public API -----------------------------------------------------------------------------
    @property
    def state_index(self) -> int:
        return self._state

    @property
    def step_count(self) -> int:
        return self._step

    @property
    def body_position(self) -> float:
        return self._x

    @property
    def last_result(self) -> CrawlerStepResult:
        return self._last

    def reset(self, seed: Optional[int] = None) -> CrawlerStepResult:
        """Start an episode: joints at the initial lattice point, heel at x = 0, step 0."""
        if seed is not None:
            self._seed = seed
            self._rng = np.random.default_rng(seed)
            self._noise = []
            self._noise_pos = 0
        i, j = self.config.initial_index
        self._state = i * self.config.hand_levels + j
        self._x = 0.0
        self._t = 0.0
        self._step = 0
        self._last = self._result(0.0, -1)
        return self._last

    def step(self, directions: Sequence[int]) -> CrawlerStepResult:
        """Apply motor directions (arm, hand), each +1 or -1, for one step."""
        return self.step_index(action_index(directions))

    def step_index(self, action: int) -> CrawlerStepResult:
        """Apply ACTIONS[action] for one step."""
        if not 0 <= action < 4:
            raise ValueError(f"action = {action!r}: need an index 0..3 into ACTIONS")
        return self._advance(int(action))

    def hold(self) -> CrawlerStepResult:
        """One step with both motors held still (fail-safe): no motion, time advances."""
        return self._advance(-1)

    def set_state(self, state_index: int, body_position: float = 0.0) -> None:
        """Place the joints at a lattice state (for analysis); does not change step count."""
        if not 0 <= state_index < self.config.n_states:
            raise ValueError(f"state_index = {state_index!r}: need 0..{self.config.n_states - 1}")
        self._state = int(state_index)
        self._x = float(body_position)

    def set_noise(self, angle_noise_std: float) -> None:
        """Change the sensor noise std [rad] (validated like the config field)."""
        from dataclasses import replace
        self.config = replace(self.config, angle_noise_std=angle_noise_std)

    def set_step_duration(self, step_duration: float) -> None:
        from dataclasses import replace
        self.config = replace(self.config, step_duration=step_duration)

    # -- internals ------------------------------------------------------------------------------
    def _advance(self, action: int) -> CrawlerStepResult:
        if action >= 0:
            dx = self._disp[self._state][action]
            self._state = self._nxt[self._state][action]
            self._x += dx
        else:
            dx = 0.0
        self._step += 1
        self._t += self.config.step_duration
        self._last = self._result(dx, action)
        return self._last

    def _standard_normal_pair(self):
        """Two standard normal draws; drawn from the seeded generator in blocks of 2048."""
        if self._noise_pos >= len(self._noise):
            self._noise = self._rng.standard_normal(2048).tolist()
            self._noise_pos = 0
        k = self._noise_pos
        self._noise_pos = k + 2
        return self._noise[k], self._noise[k + 1]

    def _result(self, dx: float, action: int) -> CrawlerStepResult:
        c = self.config
        s = self._state
        true, lattice, tip_x, tip_z, contact, pitch = self._per_state[s]
        sd = c.angle_noise_std
        if sd > 0.0:
            e0, e1 = self._standard_normal_pair()
            meas = (true[0] + sd * e0, true[1] + sd * e1)
        else:
            meas = true
        lo0, lo1 = c.arm_angle_min, c.hand_angle_min
        n0 = min(max((meas[0] - lo0) / (c.arm_angle_max - lo0), 0.0), 1.0)
        n1 = min(max((meas[1] - lo1) / (c.hand_angle_max - lo1), 0.0), 1.0)
        return CrawlerStepResult(
            step=self._step,
            plant_time=self._t,
            joint_angle=meas,
            joint_angle_normalized=(n0, n1),
            joint_angle_true=true,
            lattice_index=lattice,
            state_index=s,
            body_position=self._x,
            displacement=dx,
            tip_x=tip_x,
            tip_z=tip_z,
            tip_contact=contact,
            body_pitch=pitch,
            action=action,
        )
