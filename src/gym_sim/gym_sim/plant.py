"""A registered Gymnasium environment as a plant: one plant episode spans many env episodes.

``GymPlant(config, seed=S)`` builds the environment with ``gymnasium.make`` and keeps a step
counter that runs across the environment's episodes:

- ``reset(S)`` starts plant episode with seed S: step 0 is the first state of env episode 0,
  the environment reset with ``env_seed(S, 0)``.
- ``step(action)`` validates the action against the action space (``parse_action``:
  InvalidCommand saying why) and steps the environment. The result carries the reward of that
  step, ``terminated`` / ``truncated``, the env episode's index, its length so far
  (``env_step``) and its undiscounted return (``env_return``).
- after a terminated or truncated state the next ``step`` does not apply its action: it resets
  the environment with ``env_seed(S, j)`` for the next env episode j, and its result is that
  episode's first state (``env_step`` 0, ``reward`` 0). The plant's ``step`` still advances by
  one, so the lockstep pairing of states and commands never breaks.

The seed stream is stateless: env episode j of a plant episode reset with seed S is reset with
``env_seed(S, j)``, so the same seed and actions give the same states, and any env episode can
be reproduced with ``gymnasium.make(id).reset(seed=env_seed(S, j))``.

Spaces: Box (any shape and dtype; observations and actions flattened, row-major) and Discrete
(its ``start`` honoured: the observation is the index as the environment gives it, the action
an index in [start, start + n - 1]). Any other space is refused when the plant is built.

The fail-safe action (``safe_action``): ``config.safe_action`` if given, else Box: 0 clipped
into the bounds, Discrete: the space's start.

An environment that raises inside ``step`` or ``reset`` raises :class:`EnvFailure`, whose
one-line message names the env id, the plant step and the exception.
"""
from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from kac_ros_common.plant_state import InvalidCommand

from .config import GymConfig

__all__ = ["EnvFailure", "GymPlant", "GymStepResult", "InvalidCommand", "env_seed",
           "make_env", "resolve_env_id", "space_text"]


def env_seed(seed: int, env_episode: int) -> int:
    """The reset seed of env episode ``env_episode`` (0-based) of a plant episode reset with
    ``seed``: ``int(numpy.random.SeedSequence([seed, env_episode]).generate_state(1,
    numpy.uint64)[0])``. Stateless, so tests and users can reproduce any env episode."""
    return int(np.random.SeedSequence([int(seed), int(env_episode)])
               .generate_state(1, np.uint64)[0])


class EnvFailure(RuntimeError):
    """The environment raised inside ``step`` or ``reset``; the message (one line) names the
    env id, the plant step and the exception."""


@dataclass(frozen=True, slots=True)
class GymStepResult:
    """Everything kac_msgs/GymState carries from the plant (plus the env seed and action)."""

    step: int                # control step in the plant episode (0 after reset), across env episodes
    plant_time: float        # step x step_duration [s]
    env_id: str              # the config's env_id
    observation: np.ndarray  # float64, flattened (Box) or the index (Discrete); read-only
    reward: float            # reward of the env step that led here; 0 at an env episode's start
    terminated: bool         # Gymnasium's terminated
    truncated: bool          # Gymnasium's truncated (e.g. the time limit)
    env_episode: int         # env episode index in the plant episode, 0-based
    env_step: int            # env steps into the env episode (0 = right after its reset)
    env_return: float        # undiscounted return of the env episode so far
    env_seed: int            # the seed the current env episode was reset with
    action: Any              # the env action applied in the step (None: none was applied)

    @property
    def done(self) -> bool:
        """The env episode ended here (terminated or truncated): the next step starts a new one."""
        return self.terminated or self.truncated


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def space_text(space) -> str:
    """A short description: ``Discrete(2)``, ``Discrete(3, start=-1)``, ``Box(4,) float32``."""
    from gymnasium import spaces
    if isinstance(space, spaces.Discrete):
        start = int(space.start)
        return f"Discrete({int(space.n)}{f', start={start}' if start else ''})"
    if isinstance(space, spaces.Box):
        return f"Box{tuple(space.shape)} {space.dtype}"
    return _one_line(repr(space))


def resolve_env_id(env_id: str) -> str:
    """The registered id of ``env_id`` ("EnvId" or "module:EnvId"; the module is imported
    first, which registers its environments). ValueError in one line if the module cannot be
    imported or the id is not registered, naming the nearest registered ids."""
    import gymnasium
    module, _, name = env_id.rpartition(":")
    if module:
        try:
            importlib.import_module(module)
        except Exception as exc:  # noqa: BLE001 - any import failure is a bad env_id
            raise ValueError(f"env_id '{env_id}': cannot import module '{module}': "
                             f"{type(exc).__name__}: {_one_line(exc)}") from None
    registry = gymnasium.registry
    if name in registry:
        return name
    lowered = {}
    for key in sorted(registry):
        lowered.setdefault(key.lower(), key)
    near = [lowered[k] for k in difflib.get_close_matches(name.lower(), list(lowered), n=3,
                                                          cutoff=0.6)]
    hint = (f"nearest: {', '.join(near)}" if near
            else f"no registered id is close ({len(registry)} registered)")
    raise ValueError(f"env_id '{env_id}' is not a registered Gymnasium environment; {hint}")


def make_env(config: GymConfig):
    """``gymnasium.make`` of the config's environment, its spaces checked (Box or Discrete).
    ValueError in one line for an unknown id, an environment that cannot be made with the
    config's arguments, or a space the plant does not support."""
    import gymnasium
    from gymnasium import spaces
    name = resolve_env_id(config.env_id)
    kwargs = dict(config.kwargs)
    if config.max_episode_steps > 0:
        kwargs["max_episode_steps"] = config.max_episode_steps
    try:
        env = gymnasium.make(name, **kwargs)
    except Exception as exc:  # noqa: BLE001 - the env's own refusal, in one line
        raise ValueError(f"env_id '{config.env_id}' with env_kwargs {config.env_kwargs}: "
                         f"gymnasium.make failed: {type(exc).__name__}: {_one_line(exc)}") \
            from None
    for role, space in (("observation", env.observation_space), ("action", env.action_space)):
        if not isinstance(space, (spaces.Box, spaces.Discrete)):
            env.close()
            raise ValueError(f"{role} space {space_text(space)} of '{config.env_id}' is not "
                             "supported: Box or Discrete")
    return env


def _step_duration(config: GymConfig, env) -> float:
    """The sim time of one control step [s]: the config's, else the env's dt, else
    1 / render_fps, else 1 s."""
    if config.step_duration > 0.0:
        return config.step_duration
    dt = getattr(env.unwrapped, "dt", None)
    if isinstance(dt, (int, float, np.floating)) and np.isfinite(dt) and dt > 0:
        return float(dt)
    fps = (env.metadata or {}).get("render_fps")
    if isinstance(fps, (int, float, np.floating)) and np.isfinite(fps) and fps > 0:
        return 1.0 / float(fps)
    return 1.0


class GymPlant:
    """A Gymnasium environment as a plant (module docstring).

        >>> plant = GymPlant(GymConfig(env_id="CartPole-v1"), seed=1)
        >>> r = plant.step([1])          # Discrete: one value, the index
        >>> r.observation, r.reward, r.terminated

    ``seed`` (constructor and ``reset``) is the plant episode's seed S; env episode j is reset
    with ``env_seed(S, j)``. ``reset(None)`` restarts env episode 0 with the current seed.
    """

    def __init__(self, config: Optional[GymConfig] = None, seed: Optional[int] = 0):
        from gymnasium import spaces
        self.config = config if config is not None else GymConfig()
        self.env_id = self.config.env_id
        self.env = make_env(self.config)
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.step_duration = _step_duration(self.config, self.env)
        self.time_limit = getattr(self.env.spec, "max_episode_steps", None)
        act = self.action_space
        self._discrete = isinstance(act, spaces.Discrete)
        self._obs_discrete = isinstance(self.observation_space, spaces.Discrete)
        self._obs_size = 1 if self._obs_discrete else int(np.prod(self.observation_space.shape))
        if self._discrete:
            self._start, self._n = int(act.start), int(act.n)
            self._size = 1
        else:
            self._shape, self._dtype = tuple(act.shape), act.dtype
            self._size = int(np.prod(self._shape))
            self._low = np.asarray(act.low, dtype=np.float64).reshape(-1)
            self._high = np.asarray(act.high, dtype=np.float64).reshape(-1)
            self._whole = bool(np.issubdtype(self._dtype, np.integer)
                               or np.issubdtype(self._dtype, np.bool_))
        self.safe_action = self._safe_action()
        self._seed = 0
        self._env_episode = 0
        self._last: Optional[GymStepResult] = None
        self.reset(0 if seed is None else seed)

    # -- public API ---------------------------------------------------------------------------
    @property
    def last_result(self) -> GymStepResult:
        return self._last

    @property
    def seed(self) -> int:
        """The current plant episode's seed S."""
        return self._seed

    def reset(self, seed: Optional[int] = None) -> GymStepResult:
        """Start a plant episode: step 0 is env episode 0's first state, reset with
        ``env_seed(seed, 0)``."""
        if seed is not None:
            if isinstance(seed, bool) or int(seed) != seed or seed < 0:
                raise ValueError(f"seed = {seed!r}: need a whole number >= 0")
            self._seed = int(seed)
        self._env_episode = 0
        self._last = self._begin_env_episode(0)
        return self._last

    def step(self, action) -> GymStepResult:
        """One control step with ``action`` (Box: the flattened values; Discrete: one value or
        an int, the index). InvalidCommand if the action space refuses it. After a terminated
        or truncated state the action is validated, not applied: a new env episode starts."""
        return self.apply(self.parse_action(action))

    def apply(self, action) -> GymStepResult:
        """``step`` with an action ``parse_action`` already returned (no second check)."""
        last = self._last
        k = last.step + 1
        if last.terminated or last.truncated:
            self._env_episode += 1
            self._last = self._begin_env_episode(k)
            return self._last
        try:
            obs, reward, terminated, truncated, _ = self.env.step(action)
        except Exception as exc:  # noqa: BLE001 - the env's failure, named in one line
            raise EnvFailure(self._failure("step", k, last.env_step + 1, exc)) from exc
        reward = float(reward)
        self._last = GymStepResult(
            k, k * self.step_duration, self.env_id, self._observation(obs, k), reward,
            bool(terminated), bool(truncated), self._env_episode, last.env_step + 1,
            last.env_return + reward, last.env_seed, action)
        return self._last

    def safe_step(self) -> GymStepResult:
        """One step with the fail-safe action."""
        return self.apply(self.safe_action)

    def parse_action(self, values):
        """The env action of a command's values (a sequence of numbers, or one number for a
        Discrete space): Discrete -> int, Box -> an array of the space's shape and dtype.
        InvalidCommand if the size is wrong, a value is NaN/inf, a Discrete index is
        fractional or outside [start, start + n - 1], or a Box value is outside the bounds (or
        fractional for an integer Box)."""
        if isinstance(values, (int, float, np.integer, np.floating)) \
                and not isinstance(values, bool):
            values = (values,)
        try:
            n = len(values)
        except TypeError:
            raise InvalidCommand(f"action {values!r} is not a list of numbers") from None
        if n != self._size:
            raise InvalidCommand(f"action has {n} values, expected {self._size} "
                                 f"({space_text(self.action_space)} of '{self.env_id}')")
        if self._discrete:
            v = values[0]
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)):
                raise InvalidCommand(f"action {v!r} is not a number")
            x = float(v)
            if x != x or x in (float("inf"), float("-inf")):
                raise InvalidCommand(f"action {x} is not finite")
            if not x.is_integer():
                raise InvalidCommand(f"action {x:g} is not a whole number (an index of "
                                     f"{space_text(self.action_space)})")
            i = int(x)
            if not self._start <= i < self._start + self._n:
                raise InvalidCommand(f"action {i} outside {space_text(self.action_space)}'s "
                                     f"[{self._start}, {self._start + self._n - 1}]")
            return i
        try:
            a = np.asarray(values, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InvalidCommand(f"action {list(values)!r} is not a list of numbers") from None
        if not np.isfinite(a).all():
            k = int(np.flatnonzero(~np.isfinite(a))[0])
            raise InvalidCommand(f"action[{k}] = {a[k]} is not finite")
        bad = (a < self._low) | (a > self._high)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InvalidCommand(f"action[{k}] = {a[k]:g} outside the bounds "
                                 f"[{self._low[k]:g}, {self._high[k]:g}] of "
                                 f"{space_text(self.action_space)}")
        if self._whole and not (a == np.round(a)).all():
            k = int(np.flatnonzero(a != np.round(a))[0])
            raise InvalidCommand(f"action[{k}] = {a[k]:g} is not a whole number "
                                 f"({space_text(self.action_space)})")
        return a.reshape(self._shape).astype(self._dtype)

    def describe_safe_action(self) -> str:
        """What the fail-safe action is, for the log."""
        a = self.safe_action
        values = [a] if self._discrete else np.asarray(a, dtype=np.float64).reshape(-1).tolist()
        where = "safe_action" if self.config.safe_action else (
            "the space's start" if self._discrete else "0 clipped into the bounds")
        return f"action {values} ({where})"

    def close(self) -> None:
        self.env.close()

    # -- internals ----------------------------------------------------------------------------
    def _safe_action(self):
        given = self.config.safe_action
        if given:
            try:
                return self.parse_action(list(given))
            except InvalidCommand as exc:
                raise ValueError(f"safe_action {list(given)!r} does not fit the action space "
                                 f"of '{self.env_id}': {exc}") from None
        if self._discrete:
            return self._start
        zero = np.clip(np.zeros(self._size), self._low, self._high)
        return zero.reshape(self._shape).astype(self._dtype)

    def _begin_env_episode(self, k: int) -> GymStepResult:
        s = env_seed(self._seed, self._env_episode)
        try:
            obs, _ = self.env.reset(seed=s)
        except Exception as exc:  # noqa: BLE001 - the env's failure, named in one line
            raise EnvFailure(self._failure("reset", k, 0, exc)) from exc
        return GymStepResult(k, k * self.step_duration, self.env_id, self._observation(obs, k),
                             0.0, False, False, self._env_episode, 0, 0.0, s, None)

    def _observation(self, obs, k: int) -> np.ndarray:
        if self._obs_discrete:
            out = np.array([float(obs)])
        else:
            out = np.array(obs, dtype=np.float64).reshape(-1)
            if out.size != self._obs_size:
                raise EnvFailure(f"env '{self.env_id}' returned an observation of {out.size} "
                                 f"values at step {k}; its space "
                                 f"{space_text(self.observation_space)} has {self._obs_size}")
        out.setflags(write=False)
        return out

    def _failure(self, where: str, k: int, env_step: int, exc: BaseException) -> str:
        return (f"env '{self.env_id}' raised in {where} at step {k} (env episode "
                f"{self._env_episode}, env step {env_step}): {type(exc).__name__}: "
                f"{_one_line(exc)}")
