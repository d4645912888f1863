"""The task profile of the ``gym`` task: any Gymnasium environment hosted as a ROS plant
(``gym_sim``), seen by the learners as the tunnel and the crawler are seen through theirs
(profiles.py). Pure: numpy and gymnasium, no rclpy.

What the profile reads from the environment
-------------------------------------------
``GymProfile(config)`` makes the environment once (``gymnasium.make(env_id, **env_kwargs)``;
``env_id`` may be ``"module:Id"``, the module imported first so that it registers ``Id``),
reads its observation and action spaces and closes it. It refuses, with one ValueError that
names the problem and the parameter to change:

- an ``env_id`` that is not registered (naming the nearest registered ids);
- an observation or action space other than ``Box`` and ``Discrete``;
- a Box observation dimension that is unbounded (inf) while ``obs_low`` / ``obs_high`` are
  empty: the state must be scaled onto [0, 1] (the kernel width sigma of Eq. 13 and the RBF
  grid are in those units), and an infinite range has no scaling. The profile does not guess a
  range; the task's parameter file declares it (CartPole-v1's two velocities are unbounded);
- a Box action space with an infinite bound (a Gaussian actor needs the range it maps onto).

State (``Observation.state``, the learners' input)
---------------------------------------------------
- Box observation (flattened, C order), d = its size: component i is scaled piecewise-linearly
  from [low_i, high_i] onto [0, 1] and clipped, s_i = clip((x_i - low_i) / (high_i - low_i),
  0, 1), with [low_i, high_i] the Box's bounds, or ``obs_low[i]`` / ``obs_high[i]`` when those
  are given (then one value per dimension, replacing the Box's bounds in every dimension:
  restate the Box's own bound where it is wanted).
- Discrete(n, start) observation: the one-hot vector of x - start, state_dim = n.

The plant's message (kac_msgs/GymState, or any object with these attributes): ``observation``
(the environment's observation as floats, flattened; a Discrete one as ``[x]``), ``reward``,
``terminated``, ``truncated``, ``env_episode``, ``env_step`` (0 on the observation that reset
returned), ``env_return``, ``step``, ``episode``. ``observe`` returns
``Observation(state, signals, terminated=msg.terminated, episode_start=(msg.env_step == 0))``
(interface.py: a terminated transition is not bootstrapped; an episode start has no transition
into it) and the reward ``msg.reward * reward_scale`` of the transition that led to it.
``signals``: ``obs_<i>`` (the raw observation), ``reward`` (unscaled), ``env_episode``,
``env_step``, ``env_return``, ``truncated`` (0/1). A malformed message (wrong size, NaN/inf in
the observation or the reward, a Discrete value that is not one of the space's, an ``env_id``
other than the profile's when the message carries one) raises ``interface.InvalidState``.

Actions (``command(action)`` -> kac_msgs/GymCommand ``action``)
---------------------------------------------------------------
- Discrete(n, start): a Gibbs actor over the indices 0..n-1 (``actor_setup``: actions
  ((0.,), (1.,), ...)); the command is ``[index + start]``.
- Box(low, high), d = its size: a Gaussian actor (Eqs. 45-46, the vector form of actors.py for
  d > 1) that works in normalised units, [-1, 1] per component; the command maps u linearly
  onto the Box, low + (u + 1) (high - low) / 2 (computed as ((1 - u) low + (1 + u) high) / 2,
  exact at both ends), flattened in C order. ``actor.bound`` (clip or tanh) chooses how the raw
  Gaussian sample becomes u.

``actor_setup()`` gives the actor configuration class and the fields the profile fixes (the
factory fills them, as it fills ``RBFConfig.state_dim`` from ``state_dim``).
"""
from __future__ import annotations

import difflib
import importlib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kac_ros_common.schema import Validated, setting
from kac_controller.config import GaussianActorConfig, GibbsActorConfig
from kac_controller.interface import Action, Observation
from kac_controller.interface import InvalidState

SUPPORTED_SPACES = ("Box", "Discrete")


@dataclass(frozen=True)
class GymProfileConfig(Validated):
    """Which Gymnasium environment the ``gym`` task hosts and how its observation becomes the
    learner's state in [0, 1]^d (module docstring)."""

    env_id: str = setting("Pendulum-v1", "Gymnasium environment id (gymnasium.make), or "
                          "'module:Id' to import the module that registers Id first; "
                          "observation and action spaces must be Box or Discrete")
    env_kwargs: str = setting("{}", "keyword arguments of gymnasium.make as a JSON object, "
                              "e.g. '{\"g\": 9.81}'")
    obs_low: tuple = setting((), "observation value mapped to state 0, one per observation "
                             "dimension (replacing the Box's lower bounds); empty = the "
                             "Box's own bounds, which must then be finite; finite values",
                             unit="observation units")
    obs_high: tuple = setting((), "observation value mapped to state 1, one per observation "
                              "dimension (replacing the Box's upper bounds); empty = the "
                              "Box's own bounds; finite, each > obs_low",
                              unit="observation units")
    reward_scale: float = setting(1.0, "factor on the environment's reward: r = reward * "
                                  "reward_scale", min=0.0, max=1e6, min_exclusive=True)

    def _extra_checks(self) -> None:
        self.kwargs()                    # raises on malformed JSON
        for name in ("obs_low", "obs_high"):
            values = getattr(self, name)
            if not isinstance(values, (tuple, list)):
                raise ValueError(f"GymProfileConfig.{name} = {values!r} is not a list of "
                                 "numbers")
            for i, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                        not math.isfinite(float(v)):
                    raise ValueError(f"GymProfileConfig.{name}[{i}] = {v!r} is not a finite "
                                     "number: valid range (-inf, inf), finite")
            # one canonical form (a tuple of floats), whatever sequence was given
            object.__setattr__(self, name, tuple(float(v) for v in values))
        lo, hi = self.obs_low, self.obs_high
        if len(lo) != len(hi):
            raise ValueError(f"GymProfileConfig.obs_low has {len(lo)} values but obs_high has "
                             f"{len(hi)}: give both with one value per observation dimension, "
                             "or neither")
        for i, (a, b) in enumerate(zip(lo, hi)):
            if not float(b) > float(a):
                raise ValueError(f"GymProfileConfig.obs_high[{i}] = {b!r} must be > "
                                 f"obs_low[{i}] = {a!r}")

    def kwargs(self) -> dict[str, Any]:
        """``env_kwargs`` parsed: a dict (ValueError if it is not a JSON object)."""
        try:
            value = json.loads(self.env_kwargs)
        except json.JSONDecodeError as exc:
            raise ValueError(f"GymProfileConfig.env_kwargs = {self.env_kwargs!r} is not valid "
                             f"JSON ({exc}): write a JSON object, e.g. '{{}}' or "
                             "'{\"g\": 9.81}'") from None
        if not isinstance(value, dict):
            raise ValueError(f"GymProfileConfig.env_kwargs = {self.env_kwargs!r} is not a JSON "
                             "object: write keyword arguments as '{\"name\": value}'")
        return value


def _split_env_id(env_id: str) -> tuple[str | None, str]:
    """'module:Id' -> ('module', 'Id'); 'Id' -> (None, 'Id')."""
    if ":" in env_id:
        module, _, name = env_id.rpartition(":")
        return module, name
    return None, env_id


def resolve_env_id(env_id: str) -> str:
    """The registered id that ``env_id`` names, importing its module first for 'module:Id';
    ValueError naming the nearest registered ids if it is not registered."""
    import gymnasium
    module, name = _split_env_id(env_id)
    if module is not None:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"profile.env_id = {env_id!r}: cannot import module {module!r} "
                             f"({exc})") from None
    if name not in gymnasium.registry:
        near = difflib.get_close_matches(name, sorted(gymnasium.registry), n=5, cutoff=0.6)
        hint = (f"nearest registered ids: {', '.join(near)}" if near else
                f"no registered id is close ({len(gymnasium.registry)} are registered, see "
                "gymnasium.pprint_registry())")
        raise ValueError(f"profile.env_id = {env_id!r} is not a registered Gymnasium "
                         f"environment; {hint}")
    return name


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None, **make_kwargs):
    """``gymnasium.make`` of ``env_id`` ('Id' or 'module:Id') with ``env_kwargs``; every failure
    as one ValueError naming the id and the parameters (what the profile and a plant share)."""
    import gymnasium
    name = resolve_env_id(env_id)
    kwargs = dict(env_kwargs or {})
    try:
        return gymnasium.make(name, **{**make_kwargs, **kwargs})
    except Exception as exc:   # noqa: BLE001  (missing extras, bad kwargs, the env's own checks)
        raise ValueError(f"profile.env_id = {env_id!r} with profile.env_kwargs = {kwargs!r}: "
                         f"gymnasium.make failed: {type(exc).__name__}: {exc}") from None


class GymActorSetup(tuple):
    """``(config_class, fixed)``: the actor config class and the fields the profile fixes. A
    2-tuple (``cls, fixed = profile.actor_setup()``) that also reads as the factory's
    ``profiles.ActorSetup`` (``.config_class``, ``.fixed``, ``.defaults``; this profile sets no
    overridable defaults)."""

    def __new__(cls, config_class: type, fixed: dict[str, Any]):
        return super().__new__(cls, (config_class, dict(fixed)))

    @property
    def config_class(self) -> type:
        return self[0]

    @property
    def fixed(self) -> dict[str, Any]:
        return self[1]

    @property
    def defaults(self) -> dict[str, Any]:
        return {}


def _space_kind(space) -> str:
    from gymnasium import spaces
    if isinstance(space, spaces.Box):
        return "Box"
    if isinstance(space, spaces.Discrete):
        return "Discrete"
    return type(space).__name__


class GymProfile:
    """kac_msgs/GymState -> (Observation, reward); Action -> kac_msgs/GymCommand ``action``
    (module docstring). Attributes: ``env_id``, ``observation_space``, ``action_space``,
    ``obs_low_`` / ``obs_high_`` (the ranges in use, Box observations), ``action_low_`` /
    ``action_high_`` (Box actions, flattened), ``n_actions`` (Discrete actions)."""

    name = "gym"

    def __init__(self, config: GymProfileConfig | None = None):
        self.config = config or GymProfileConfig()
        c = self.config
        self.env_id = c.env_id
        self._env_name = _split_env_id(c.env_id)[1]
        env = make_env(c.env_id, c.kwargs(), disable_env_checker=True)
        try:
            self.observation_space = env.observation_space
            self.action_space = env.action_space
        finally:
            env.close()
        self._setup_observation()
        self._setup_action()

    # ------------------------------------------------------------------ spaces
    def _refuse_space(self, which: str, space) -> None:
        raise ValueError(f"{which} space {space} of {self.env_id} is not supported: the gym "
                         f"task takes {' and '.join(SUPPORTED_SPACES)} spaces (flatten or wrap "
                         "the environment, e.g. with a gymnasium wrapper registered as its "
                         "own id)")

    def _setup_observation(self) -> None:
        c, space = self.config, self.observation_space
        kind = _space_kind(space)
        self._discrete_obs = kind == "Discrete"
        if kind == "Discrete":
            if c.obs_low or c.obs_high:
                raise ValueError(f"observation space {space} of {self.env_id} is one-hot "
                                 "encoded: profile.obs_low and profile.obs_high do not apply; "
                                 "leave them empty")
            self._n_obs = int(space.n)
            self._obs_start = int(space.start)
            self._obs_size = 1
            self.obs_low_ = self.obs_high_ = None
            return
        if kind != "Box":
            self._refuse_space("observation", space)
        low = np.asarray(space.low, dtype=float).ravel()
        high = np.asarray(space.high, dtype=float).ravel()
        n = low.size
        self._obs_size = n
        if c.obs_low:
            if len(c.obs_low) != n:
                raise ValueError(f"profile.obs_low and profile.obs_high have {len(c.obs_low)} "
                                 f"values each, the observation space {space} of "
                                 f"{self.env_id} has {n} dimensions: give {n} values each")
            low = np.asarray(c.obs_low, dtype=float)
            high = np.asarray(c.obs_high, dtype=float)
        else:
            bad = [i for i in range(n) if not (math.isfinite(low[i]) and math.isfinite(high[i]))]
            if bad:
                i = bad[0]
                rest = ", ".join(map(str, bad[1:]))
                more = ("" if len(bad) == 1 else f" (so is dimension {rest})" if len(bad) == 2
                        else f" (so are dimensions {rest})")
                raise ValueError(f"observation dimension {i} of {self.env_id} is unbounded "
                                 f"({low[i]:g}, {high[i]:g}){more}: set profile.obs_low and "
                                 f"profile.obs_high ({n} values each)")
            flat = [i for i in range(n) if not high[i] > low[i]]
            if flat:
                i = flat[0]
                raise ValueError(f"observation dimension {i} of {self.env_id} has an empty "
                                 f"range [{low[i]:g}, {high[i]:g}]: set profile.obs_low and "
                                 f"profile.obs_high ({n} values each)")
        self.obs_low_, self.obs_high_ = low, high
        self._obs_span = high - low

    def _setup_action(self) -> None:
        space = self.action_space
        kind = _space_kind(space)
        self._discrete_act = kind == "Discrete"
        if kind == "Discrete":
            self.n_actions = int(space.n)
            self._act_start = int(space.start)
            if self.n_actions < 2:
                raise ValueError(f"action space {space} of {self.env_id} has a single action: "
                                 "nothing to learn")
            return
        if kind != "Box":
            self._refuse_space("action", space)
        low = np.asarray(space.low, dtype=float).ravel()
        high = np.asarray(space.high, dtype=float).ravel()
        bad = [i for i in range(low.size) if not (math.isfinite(low[i]) and
                                                  math.isfinite(high[i]))]
        if bad:
            i = bad[0]
            raise ValueError(f"action dimension {i} of {self.env_id} is unbounded "
                             f"({low[i]:g}, {high[i]:g}): the Gaussian actor needs a bounded "
                             "Box action space (wrap the environment, e.g. with "
                             "gymnasium.wrappers.RescaleAction, under its own id)")
        if low.size > 64:
            raise ValueError(f"action space {space} of {self.env_id} has {low.size} "
                             "components: the Gaussian actor takes at most 64")
        self.n_actions = 0
        self.action_low_, self.action_high_ = low, high
        self._act_shape = tuple(space.shape)

    @property
    def state_dim(self) -> int:
        """Length of ``Observation.state``: the Box's size, or n for Discrete(n) (one-hot)."""
        return self._n_obs if self._discrete_obs else self._obs_size

    @property
    def action_dim(self) -> int:
        """1 for a Discrete action space (an index), else the Box's size."""
        return 1 if self._discrete_act else self.action_low_.size

    # ------------------------------------------------------------------ state
    def observe(self, msg) -> tuple[Observation, float]:
        """One GymState -> (Observation, reward of the transition into it)."""
        plant_env = getattr(msg, "env_id", "")
        if plant_env and plant_env != self.env_id and \
                _split_env_id(plant_env)[1] != self._env_name:
            raise InvalidState(f"the plant hosts env_id {plant_env!r}, the agent's "
                               f"profile.env_id is {self.env_id!r}: the two must agree")
        try:
            x = np.asarray(msg.observation, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidState(f"observation is not a list of numbers ({exc})") from None
        if x.size != self._obs_size:
            raise InvalidState(f"observation has {x.size} values, the observation space "
                               f"{self.observation_space} of {self.env_id} has "
                               f"{self._obs_size}")
        if not math.isfinite(float(x.sum())):       # a sum is finite iff every term is
            bad = np.flatnonzero(~np.isfinite(x))
            where = f"dimension {int(bad[0])} = {x[bad[0]]}" if bad.size else "its sum"
            raise InvalidState(f"observation holds NaN/inf ({where})")
        reward = float(msg.reward)
        if not math.isfinite(reward):
            raise InvalidState(f"reward = {reward} is not finite")
        if self._discrete_obs:
            v = float(x[0])
            k = int(v) - self._obs_start if v.is_integer() else -1
            if not 0 <= k < self._n_obs:
                raise InvalidState(f"observation {v!r} is not a value of the observation "
                                   f"space {self.observation_space} of {self.env_id}")
            state = np.zeros(self._n_obs)
            state[k] = 1.0
        else:
            state = (x - self.obs_low_) / self._obs_span
            np.clip(state, 0.0, 1.0, out=state)
        signals = {f"obs_{i}": float(v) for i, v in enumerate(x)}
        signals.update(reward=reward, env_episode=float(msg.env_episode),
                       env_step=float(msg.env_step), env_return=float(msg.env_return),
                       truncated=float(bool(msg.truncated)))
        obs = Observation(state, signals, terminated=bool(msg.terminated),
                          episode_start=int(msg.env_step) == 0)
        return obs, reward * self.config.reward_scale

    # ------------------------------------------------------------------ action
    def command(self, action: Action) -> list[float]:
        """The GymCommand ``action``: ``[index + start]`` (Discrete) or the normalised
        u in [-1, 1]^d mapped onto the Box, flattened (values outside [-1, 1] are clipped)."""
        u = np.asarray(action.applied, dtype=float).reshape(-1)
        if self._discrete_act:
            if u.size != 1 or not math.isfinite(u[0]):
                raise ValueError(f"action {u.tolist()} is not one action index of "
                                 f"{self.action_space}")
            k = int(round(float(u[0])))
            if not 0 <= k < self.n_actions:
                raise ValueError(f"action index {k} is outside 0..{self.n_actions - 1} of "
                                 f"{self.action_space}")
            return [float(k + self._act_start)]
        d = self.action_low_.size
        if u.size != d:
            raise ValueError(f"action has {u.size} components, the action space "
                             f"{self.action_space} of {self.env_id} has {d}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action {u.tolist()} holds NaN/inf")
        u = np.clip(u, -1.0, 1.0)
        lo, hi = self.action_low_, self.action_high_
        out = 0.5 * (1.0 - u) * lo + 0.5 * (1.0 + u) * hi
        return np.clip(out, lo, hi).tolist()

    def actor_setup(self) -> GymActorSetup:
        """(actor config class, the fields this profile fixes): Discrete -> a Gibbs actor over
        the indices 0..n-1; Box -> a Gaussian actor in normalised units [-1, 1] per component
        (``action_dim`` = the Box's size; 1 keeps the paper's scalar actor)."""
        if self._discrete_act:
            return GymActorSetup(GibbsActorConfig, {"actions": self.discrete_actions()})
        return GymActorSetup(GaussianActorConfig, {"low": -1.0, "high": 1.0, "integer": False,
                                                   "offset": 0.0,
                                                   "action_dim": int(self.action_dim)})

    @staticmethod
    def parameter_defaults() -> dict:
        """No controller parameter follows the environment (the actor's fixed fields are in
        :meth:`actor_setup`)."""
        return {}

    def discrete_actions(self, step: int = 1) -> tuple[tuple[float, ...], ...]:
        """The discrete action set (deep RL agents, the Gibbs actor): ((0.,), (1.,), ...,
        (n - 1.,)), the indices ``command`` turns into index + start. ``step`` (the tunnel's
        fan-count step) does not apply and is ignored. ValueError for a Box action space."""
        if not self._discrete_act:
            raise ValueError(f"action space {self.action_space} of {self.env_id} is "
                             "continuous: it has no discrete action set (a controller that "
                             "needs one, such as DQN, runs on Discrete action spaces only)")
        return tuple((float(i),) for i in range(self.n_actions))

    @staticmethod
    def geometry(msg, expected: int) -> int:
        """No geometry to check (the observation size is checked by ``observe``)."""
        return 0
