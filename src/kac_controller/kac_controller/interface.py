"""The one interface every controller implements (learning or classical).

A control step, in the order the agent node and the in-process loop call it::

    obs_0 = profile.observe(plant_state_0)
    a_0 = controller.act(obs_0)                  # -> Action
    ...plant integrates a_0 for one step...
    obs_1 = profile.observe(plant_state_1)       # reward r_0 is computed by the profile
    info = controller.observe(r_0, obs_1)        # learn from (s_0, a_0, r_0, s_1) -> StepInfo
    a_1 = controller.act(obs_1)
    ...

``observe`` is always called with the observation that the next ``act`` receives, so a
controller may cache whatever it computed for ``obs_1`` (e.g. V(s_1)) between the two calls.

No rclpy import here, nor anywhere in the cores: anyone can run a controller without ROS.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Protocol, runtime_checkable

import numpy as np


class InvalidState(ValueError):
    """A plant state that must not be learned from; the message says why (a task profile's
    ``observe`` raises it)."""


@dataclass(frozen=True)
class Observation:
    """What a controller sees of the plant at one step.

    state:   the normalised state vector (about [0, 1] per dimension) that learning
             controllers use; its layout is defined by the task profile.
    signals: raw physical signals by name, in SI or the plant's units (e.g. ``co_peak_ppm``),
             for classical controllers that act on measurements rather than on features.
    terminated: the transition into this observation ended the plant's (environment's)
             episode in a terminal state (Gymnasium's ``terminated``): nothing follows it, so a
             learner does not bootstrap from it (its value is 0 by definition).
    episode_start: this observation begins a new environment episode inside the run (the
             previous one ended by termination or truncation): no transition leads into it, so
             the loop does not call ``observe`` for it, and a windowed critic links its window
             across the boundary instead of forgetting it.
    The paper's continuing tasks never set either flag. A truncated episode (a time limit)
    needs no flag: its last transition is learned with bootstrapping, as any other, and the
    observation after it has ``episode_start``.
    """

    state: np.ndarray
    signals: Mapping[str, float] = field(default_factory=dict)
    terminated: bool = False
    episode_start: bool = False


@dataclass(frozen=True)
class Action:
    """A controller's decision for one step.

    applied: what goes to the plant, in plant units (tunnel: fan count as a whole number;
             crawler: motor directions +1/-1 per joint).
    sample:  the raw policy sample the learning update uses (the unrounded Gaussian sample,
             or the Gibbs action index); equal to ``applied`` for classical controllers.
    """

    applied: np.ndarray
    sample: np.ndarray


@dataclass(frozen=True)
class StepInfo:
    """What a controller reports after learning from one transition (for LearnerStatus).

    Fields that do not apply to a controller are NaN (floats) or 0 (counts).
    """

    td_error: float = float("nan")
    value: float = float("nan")            # V(s_{t+1}) of the state just observed
    critic_solve_time_s: float = 0.0       # wall time of the critic update [s]
    window_fill: int = 0
    window_size: int = 0
    solve_failed: bool = False             # the critic solve failed; last good solution kept
    learning: bool = False


@runtime_checkable
class Controller(Protocol):
    """act(observation) -> Action, then observe(reward, next_observation) -> StepInfo."""

    #: short kind name, e.g. "kernel_ac_main", "nac_rls", "pi", "fixed"
    name: str

    def act(self, observation: Observation) -> Action:
        """Choose the action for the current observation."""
        ...

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        """Learn from the reward of the last action and the observation that followed."""
        ...

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (and, for learners, everything learned); reseed if given."""
        ...


@runtime_checkable
class Learner(Controller, Protocol):
    """A Controller that learns (the kernel actor-critics, the natural actor-critic, DQN, the
    wrappers around them): one switch for learning, and its learned state for persistence.
    The agent node sets ``learning`` and ``explore`` on every controller; a classical one
    has nothing that either changes."""

    #: True: ``observe`` updates the learned state; False: it only reports (evaluation)
    learning: bool

    def state_dict(self) -> dict:
        """Everything needed to continue exactly (weights, window, RNG, pending step)."""
        ...

    def load_state_dict(self, d: Mapping) -> None:
        """Continue from a :meth:`state_dict`."""
        ...
