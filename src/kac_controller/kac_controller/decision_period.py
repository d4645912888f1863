"""Wrappers around any Controller (beyond the paper; docs/tuning.md).

Three small wrappers, each implementing the Controller interface (interface.py) around an
``inner`` controller, composable (``wrap_controller`` builds the usual stack):

``DecisionPeriod(inner, period=k)``  -- a semi-MDP decision period. The inner controller is
    asked for an action only every ``k`` plant steps; the action (including its exploration
    noise) is held for the k steps; the inner learner sees one aggregated transition
    (s_t, a_t, R, s_{t+k}) with

        R = scale * sum_{j=0}^{k-1} reward_gamma^j r_{t+j},   scale = 1 (aggregate 'sum')
                                                               or 1/k  (aggregate 'mean')

    so with reward_gamma = g and the inner critic's gamma = g^k the macro-step Bellman equation
    is exactly the minute-level one sampled every k minutes (Sutton, Precup & Singh 1999,
    options / SMDP Q-learning). Why: exploration noise drawn afresh every minute makes the
    fan count jump every minute (the paper's sigma_a = 2.5 fans gives ~1.4 starts per minute),
    each start costs 30 % extra power and fights the allocator's 5-minute minimum on/off times,
    and the plant's CO answers an action only 2-8 minutes later: a one-minute transition
    carries almost no information about the action that caused it.

``ExplorationSchedule(inner, sigma_schedule=(start, end, steps), alpha_power=p,
    explore_off_after=T)`` -- anneals the Gaussian actor's sigma_a linearly from ``start`` to
    ``end`` over the first ``steps`` plant steps (optionally scaling the actor's alpha by
    (sigma/start)^p), and/or turns exploration off (mean action; the critic keeps learning)
    from plant step T on. For DQN, ``explore_off_after`` sets epsilon to 0 (learning goes on).
    Changes go through runtime_params.apply_runtime_value, the same path as a ROS parameter
    change; the values it sets refuse a user's runtime change, naming the schedule as owner.

``ActionHysteresis(inner, band=h)`` -- the applied fan count changes only when the raw policy
    sample is more than 0.5 + h away from the count applied last (the PI's quantisation
    hysteresis); the learner's gradient still uses its raw sample.

Each wrapper forwards ``name``, ``explore``, ``learning`` and any other public
attribute to the inner controller, and its ``state_dict`` is the inner's plus its own counters
under ``"<wrapper>."`` keys, so save -> load -> continue is exact.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Sequence

import numpy as np

from kac_ros_common import schema
from kac_ros_common.schema import Validated, setting

from .controller_base import renamed
from .interface import Action, Observation, StepInfo
from .runtime_params import apply_runtime_value

AGGREGATES = ("sum", "mean")


def _between_info(last: Optional[StepInfo]) -> StepInfo:
    """StepInfo of a plant step inside a decision period (no learning happened)."""
    if last is None:
        return StepInfo(learning=False)
    return StepInfo(td_error=float("nan"), value=float("nan"), critic_solve_time_s=0.0,
                    window_fill=last.window_fill, window_size=last.window_size,
                    solve_failed=False, learning=False)


class _Wrapper:
    """Attribute passthrough shared by the wrappers."""

    inner: Any

    @property
    def name(self) -> str:
        return self.inner.name

    # flags that the agent node / evaluation code set on the controller
    @property
    def explore(self):
        return self.inner.explore

    @explore.setter
    def explore(self, v) -> None:
        self.inner.explore = v

    @property
    def learning(self):
        return self.inner.learning

    @learning.setter
    def learning(self, v) -> None:
        self.inner.learning = v

    learning_enabled = renamed("learning")

    def __getattr__(self, item):
        # only called for attributes not found on the wrapper itself; a private name is the
        # inner's own business and is not forwarded
        if item == "inner" or item.startswith("_"):
            raise AttributeError(f"{type(self).__name__} has no attribute {item!r}")
        return getattr(self.inner, item)

    def owned_parameters(self) -> Dict[str, str]:
        """Runtime parameters a wrapper sets itself, by name, with the owner's description: a
        runtime change of one would be overwritten, so the agent refuses it (runtime_params)."""
        return dict(self.inner.owned_parameters())

    @property
    def unwrapped(self):
        """The innermost (non-wrapper) controller (Gymnasium's ``Wrapper.unwrapped``)."""
        c = self.inner
        while isinstance(c, _Wrapper):
            c = c.inner
        return c

    def _inner_state(self) -> Dict[str, object]:
        return dict(self.inner.state_dict())

    def _load_inner(self, d: Dict[str, object], own: str) -> None:
        self.inner.load_state_dict({k: v for k, v in d.items() if not k.startswith(own)})


# ------------------------------------------------------------------------- decision period
class DecisionPeriod(_Wrapper):
    """Hold the inner controller's action for ``period`` plant steps; learn from the
    aggregated k-step transition (see the module docstring).

    Episodic tasks (Observation flags, interface.py): a ``terminated`` observation ends the
    period early (the inner learner sees the partial transition, which has no bootstrap, so
    its shorter length does not matter); an ``episode_start`` observation always begins a new
    decision, and a period cut short by a time limit (truncation) is dropped: its bootstrap
    would need the discount of fewer than k steps, which the inner critic does not know.
    Observations are passed through unchanged, flags included.

    Args:
        inner:        any Controller (saving the stack needs its ``state_dict``, as every
                      learner has).
        period:       k >= 1 plant steps per decision (1 = transparent).
        aggregate:    'sum' (R = sum_j g^j r_j) or 'mean' (that sum / k: keeps the reward
                      scale of one minute, so learning rates tuned for k = 1 stay sensible).
        reward_gamma: g, the per-step discount inside the period (1 = plain sum).
    """

    _KEY = "decision_period."

    def __init__(self, inner, period: int = 1, aggregate: str = "sum",
                 reward_gamma: float = 1.0):
        # checked against the one declaration of these values (DecisionPeriodConfig)
        DecisionPeriodConfig(period=period, aggregate=aggregate, reward_gamma=reward_gamma)
        self.inner = inner
        self.period = int(period)
        self.aggregate = aggregate
        self.reward_gamma = float(reward_gamma)
        self._scale = 1.0 / self.period if aggregate == "mean" else 1.0
        self._clear()

    def _clear(self) -> None:
        self._k = 0                 # plant steps observed since the last inner decision
        self._acc = 0.0             # discounted reward sum of those steps
        self._disc = 1.0            # reward_gamma ** _k
        self._held: Optional[Action] = None
        self._pending = False       # act() called, observe() not yet
        self._last_info: Optional[StepInfo] = None
        self.steps_ = 0             # plant steps observed
        self.decisions_ = 0         # inner act() calls

    # --------------------------------------------------------------- interface
    def act(self, observation: Observation) -> Action:
        if self._held is None or self._k == 0 or getattr(observation, "episode_start", False):
            self._k = 0                 # a period cut by truncation is dropped (class doc)
            self._held = self.inner.act(observation)
            self.decisions_ += 1
            self._acc, self._disc = 0.0, 1.0
        self._pending = True
        return self._held

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        if not self._pending:
            raise RuntimeError("DecisionPeriod.observe() called without a preceding act(): "
                               "the interface order is act -> observe -> act ...")
        self._pending = False
        self.steps_ += 1
        self._acc += self._disc * float(reward)
        self._disc *= self.reward_gamma
        self._k += 1
        if self._k < self.period and not getattr(next_observation, "terminated", False):
            return _between_info(self._last_info)
        self._k = 0
        info = self.inner.observe(self._acc * self._scale, next_observation)
        self._last_info = info
        return info

    def reset(self, seed: Optional[int] = None) -> None:
        self.inner.reset(seed)
        self._clear()

    @property
    def macro_gamma(self) -> float:
        """The discount the inner critic should use per decision: reward_gamma ** period."""
        return self.reward_gamma ** self.period

    # --------------------------------------------------------------- persistence
    def state_dict(self) -> Dict[str, object]:
        d = self._inner_state()
        K = self._KEY
        held = self._held
        d.update({K + "period": self.period, K + "k": self._k, K + "acc": float(self._acc),
                  K + "disc": float(self._disc), K + "pending": bool(self._pending),
                  K + "steps": int(self.steps_), K + "decisions": int(self.decisions_),
                  K + "has_held": held is not None,
                  K + "held_applied": np.zeros(0) if held is None else np.array(held.applied),
                  K + "held_sample": np.zeros(0) if held is None else np.array(held.sample),
                  K + "last_info": json.dumps(None if self._last_info is None else
                                              dataclasses.asdict(self._last_info))})
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        K = self._KEY
        if int(d[K + "period"]) != self.period:
            raise ValueError(f"state_dict has decision period {int(d[K + 'period'])}, this "
                             f"wrapper has {self.period}")
        self._load_inner(d, K)
        self._k = int(d[K + "k"])
        self._acc = float(d[K + "acc"])
        self._disc = float(d[K + "disc"])
        self._pending = bool(d[K + "pending"])
        self.steps_ = int(d[K + "steps"])
        self.decisions_ = int(d[K + "decisions"])
        if bool(d[K + "has_held"]):
            self._held = Action(applied=np.array(d[K + "held_applied"]),
                                sample=np.array(d[K + "held_sample"]))
        else:
            self._held = None
        li = json.loads(str(d[K + "last_info"]))
        self._last_info = None if li is None else StepInfo(**li)


# ------------------------------------------------------------------- exploration schedule
class ExplorationSchedule(_Wrapper):
    """Anneal sigma_a (Gaussian actors) and/or switch exploration off after a step.

    Args:
        sigma_schedule:    (start, end, steps): sigma_a(t) = start + (end - start) min(1, t/steps),
                           t = plant steps acted so far; None = leave sigma_a alone.
        alpha_power:       actor alpha(t) = alpha_0 (sigma_a(t) / start)^p (0 = constant).
        explore_off_after: from this plant step on act with the mean (kernel/NAC: ``explore =
                           False``; DQN: epsilon 0); learning continues. None = never.
        update_every:      re-apply the schedule every this many steps (cheap either way).
    """

    _KEY = "exploration_schedule."

    def __init__(self, inner, sigma_schedule: Optional[Sequence[float]] = None,
                 alpha_power: float = 0.0, explore_off_after: Optional[int] = None,
                 update_every: int = 10):
        self.inner = inner
        if sigma_schedule is not None:
            s0, s1, n = sigma_schedule
            if not s0 > 0:
                raise ValueError(f"ExplorationSchedule.sigma_schedule = {sigma_schedule!r}: "
                                 "the start must be > 0 (None = no schedule)")
            # checked against the one declaration of these values (DecisionPeriodConfig)
            DecisionPeriodConfig(sigma_start=s0, sigma_end=s1, sigma_steps=n)
            sigma_schedule = (float(s0), float(s1), int(n))
        DecisionPeriodConfig(alpha_power=alpha_power, explore_off_after=(
            -1 if explore_off_after is None else explore_off_after))
        self.sigma_schedule = sigma_schedule
        self.alpha_power = float(alpha_power)
        self.explore_off_after = None if explore_off_after is None else int(explore_off_after)
        self.update_every = max(1, int(update_every))
        self._base = self._read_base()
        self.t_ = 0

    def owned_parameters(self) -> Dict[str, str]:
        owned = super().owned_parameters()
        if self.sigma_schedule is not None and "sigma_a" in self._base:
            owner = ("the exploration schedule decision_period.sigma_start/sigma_end/"
                     "sigma_steps (it sets sigma_a and alpha every few steps)")
            owned.update({"actor.sigma_a": owner, "actor.alpha": owner})
        if self.explore_off_after is not None and "eps_end" in self._base:
            owner = "decision_period.explore_off_after (it sets epsilon)"
            owned.update({"dqn.eps_start": owner, "dqn.eps_end": owner})
        return owned

    def _read_base(self) -> dict:
        ctl = self.unwrapped
        base = {}
        actor = getattr(ctl, "actor", None)
        if actor is not None and hasattr(actor.config, "sigma_a"):
            base["sigma_a"], base["alpha"] = actor.config.sigma_a, actor.config.alpha
        cfg = getattr(ctl, "config", None)
        if cfg is not None and hasattr(cfg, "eps_end"):
            base["eps_end"], base["eps_start"] = cfg.eps_end, cfg.eps_start
        return base

    def sigma_at(self, t: int) -> Optional[float]:
        if self.sigma_schedule is None:
            return None
        s0, s1, n = self.sigma_schedule
        return s0 + (s1 - s0) * min(1.0, t / n)

    def _apply(self, t: int) -> None:
        ctl = self.unwrapped
        off = self.explore_off_after is not None and t >= self.explore_off_after
        if "sigma_a" in self._base:
            sigma = self.sigma_at(t)
            if sigma is not None:
                alpha = self._base["alpha"] * (sigma / self.sigma_schedule[0]) ** self.alpha_power
                if ctl.actor.config.sigma_a != sigma:
                    apply_runtime_value(ctl, "actor.sigma_a", sigma)
                if ctl.actor.config.alpha != alpha:
                    apply_runtime_value(ctl, "actor.alpha", alpha)
            ctl.explore = not off
        elif "eps_end" in self._base:
            eps_end = 0.0 if off else self._base["eps_end"]
            eps_start = 0.0 if off else self._base["eps_start"]
            # the owner's path, in the order that keeps eps_end <= eps_start at every change
            order = (("eps_end", eps_end), ("eps_start", eps_start)) if off else \
                (("eps_start", eps_start), ("eps_end", eps_end))
            for name, value in order:
                if getattr(ctl.config, name) != value:
                    apply_runtime_value(ctl, f"dqn.{name}", value)

    def act(self, observation: Observation) -> Action:
        t = self.t_
        if t % self.update_every == 0 or (self.explore_off_after is not None
                                          and t == self.explore_off_after):
            self._apply(t)
        self.t_ += 1
        return self.inner.act(observation)

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        return self.inner.observe(reward, next_observation)

    def reset(self, seed: Optional[int] = None) -> None:
        self.inner.reset(seed)
        self._base = self._read_base()   # a reset rebuilds the inner from its own config
        self.t_ = 0
        self._restore_base()

    def _restore_base(self) -> None:
        ctl = self.unwrapped
        if "sigma_a" in self._base:
            if ctl.actor.config.sigma_a != self._base["sigma_a"]:
                apply_runtime_value(ctl, "actor.sigma_a", self._base["sigma_a"])
            if ctl.actor.config.alpha != self._base["alpha"]:
                apply_runtime_value(ctl, "actor.alpha", self._base["alpha"])

    def state_dict(self) -> Dict[str, object]:
        d = self._inner_state()
        d[self._KEY + "t"] = int(self.t_)
        d[self._KEY + "base"] = json.dumps(self._base)
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        self._load_inner(d, self._KEY)
        self._base = json.loads(str(d[self._KEY + "base"]))
        self.t_ = int(d[self._KEY + "t"])
        # the inner's config (sigma_a, alpha, epsilon) is not in its state_dict: re-derive it
        # from the step counter as act() last set it
        last = self.t_ - 1
        if last >= 0:
            self._apply(last - last % self.update_every if not (
                self.explore_off_after is not None and last >= self.explore_off_after)
                else last)


# ------------------------------------------------------------------------ action hysteresis
class ActionHysteresis(_Wrapper):
    """Applied count changes only if |raw sample - last applied| > 0.5 + band."""

    _KEY = "action_hysteresis."

    def __init__(self, inner, band: float = 0.5):
        if not (band >= 0 and math.isfinite(band)):
            raise ValueError(f"ActionHysteresis.band = {band!r}: valid range [0, inf)")
        self.inner = inner
        self.band = float(band)
        self._last: Optional[np.ndarray] = None

    def act(self, observation: Observation) -> Action:
        a = self.inner.act(observation)
        raw = float(np.asarray(a.sample, float).ravel()[0])
        if self._last is not None and abs(raw - float(self._last[0])) <= 0.5 + self.band:
            a = Action(applied=self._last.copy(), sample=a.sample)
        self._last = np.array(a.applied, dtype=float)
        return a

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        return self.inner.observe(reward, next_observation)

    def reset(self, seed: Optional[int] = None) -> None:
        self.inner.reset(seed)
        self._last = None

    def state_dict(self) -> Dict[str, object]:
        d = self._inner_state()
        d[self._KEY + "last"] = np.zeros(0) if self._last is None else self._last.copy()
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        self._load_inner(d, self._KEY)
        last = np.asarray(d[self._KEY + "last"], float)
        self._last = last.copy() if last.size else None


# ------------------------------------------------------------------------------ helpers
def wrap_controller(controller, period: int = 1, aggregate: str = "sum",
                    reward_gamma: float = 1.0, sigma_schedule=None, alpha_power: float = 0.0,
                    explore_off_after: Optional[int] = None, hysteresis: Optional[float] = None,
                    set_macro_gamma: bool = False):
    """The usual stack: ExplorationSchedule(DecisionPeriod(ActionHysteresis(controller))),
    each layer only if its settings ask for it. Returns ``controller`` unchanged if none do.

    ``set_macro_gamma``: documentation aid only; the inner critic's gamma is a constructor
    parameter (critic.gamma), set it to reward_gamma ** period yourself for the exact SMDP
    discount (see DecisionPeriod.macro_gamma).
    """
    c = controller
    if hysteresis is not None:
        c = ActionHysteresis(c, hysteresis)
    if int(period) > 1:
        c = DecisionPeriod(c, int(period), aggregate, reward_gamma)
    if sigma_schedule is not None or explore_off_after is not None:
        c = ExplorationSchedule(c, sigma_schedule, alpha_power, explore_off_after)
    return c


@dataclass(frozen=True)
class DecisionPeriodConfig(Validated):
    """The ``decision_period.*`` parameters of the kernel actor-critic (all off by default:
    the paper's one decision per minute, constant exploration). :func:`wrap_from_config`."""

    period: int = setting(1, "plant steps per decision; the action (and its exploration "
                          "noise) is held that long and the learner sees the aggregated "
                          "transition", unit="steps", min=1, max=1000)
    aggregate: str = setting("sum", "reward of a decision: 'sum' or 'mean' of the step rewards",
                             choices=AGGREGATES)
    reward_gamma: float = setting(1.0, "per-step discount inside a decision", min=0.0,
                                  min_exclusive=True, max=1.0)
    sigma_start: float = setting(0.0, "annealed sigma_a: start value, 0 = no schedule",
                                 unit="fans", min=0.0, max=1000.0)
    sigma_end: float = setting(0.0, "annealed sigma_a: end value", unit="fans", min=0.0,
                               max=1000.0)
    sigma_steps: int = setting(1, "annealed sigma_a: steps to go from start to end",
                               unit="steps", min=1, max=10**9)
    alpha_power: float = setting(0.0, "actor alpha scaled by (sigma/sigma_start)^p", min=0.0,
                                 max=10.0)
    explore_off_after: int = setting(-1, "act without exploration from this plant step on "
                                     "(-1 = never)", unit="steps", min=-1, max=10**12)
    hysteresis: float = setting(-1.0, "applied count changes only if the raw sample is more "
                                "than 0.5 + this from it (-1 = off)", unit="fans", min=-1.0,
                                max=1000.0)

    def _extra_checks(self) -> None:
        if self.sigma_start > 0 and not self.sigma_end > 0:
            raise ValueError(f"DecisionPeriodConfig.sigma_end = {self.sigma_end!r}: must be > 0 "
                             "when sigma_start > 0 (an annealed sigma_a)")


def wrap_from_config(controller, c: DecisionPeriodConfig):
    """Wrap ``controller`` as ``c`` asks (returns it unchanged with the defaults)."""
    sched = (c.sigma_start, c.sigma_end, c.sigma_steps) if c.sigma_start > 0 else None
    return wrap_controller(controller, period=c.period, aggregate=c.aggregate,
                           reward_gamma=c.reward_gamma, sigma_schedule=sched,
                           alpha_power=c.alpha_power,
                           explore_off_after=None if c.explore_off_after < 0
                           else c.explore_off_after,
                           hysteresis=None if c.hysteresis < 0 else c.hysteresis)


def wrap_from_values(controller, values: Mapping[str, Any]):
    """:func:`wrap_from_config` from flat ``decision_period.*`` values (others ignored)."""
    own = {k: v for k, v in values.items() if k.startswith("decision_period.")}
    return wrap_from_config(controller, schema.build(DecisionPeriodConfig, own,
                                                     "decision_period"))
