"""Shared plumbing of the learning controllers: seeding, the pending (s_t, a_t) between act and
observe, the action mapping and state_dict persistence (including the RNG state).

Three actor paths in ``_policy_act``: Gibbs (an index), the scalar Gaussian (the paper's; a
float, its code unchanged) and the vector Gaussian (``action_dim`` d > 1; arrays of d). For
the vector actor the pending sample and mean (``pending_a``, ``pending_mu`` in the state dict)
are (d,) arrays; for the scalar one they stay 0-d, so state files saved before the vector
actor existed load unchanged."""
from __future__ import annotations

import json
from typing import Dict, Optional

import numpy as np

from .actors import GibbsActor, VectorGaussianActor
from .interface import Action, Observation, StepInfo

_STEPINFO_FIELDS = ("td_error", "value", "critic_solve_time_s", "window_fill", "window_size",
                    "solve_failed", "learning")


def fast_step_info(td_error: float = float("nan"), value: float = float("nan"),
                   critic_solve_time_s: float = 0.0, window_fill: int = 0,
                   window_size: int = 0, solve_failed: bool = False,
                   learning: bool = False) -> StepInfo:
    """StepInfo(...) without the frozen-dataclass __init__ overhead (~2 us per step at these
    sizes). The result is an ordinary, equal StepInfo instance."""
    info = object.__new__(StepInfo)
    info.__dict__.update(td_error=td_error, value=value,
                         critic_solve_time_s=critic_solve_time_s, window_fill=window_fill,
                         window_size=window_size, solve_failed=solve_failed,
                         learning=learning)
    return info


if tuple(StepInfo.__dataclass_fields__) != _STEPINFO_FIELDS:   # interface changed: be safe
    fast_step_info = StepInfo  # noqa: F811


def fast_action(applied: np.ndarray, sample: np.ndarray) -> Action:
    """Action(applied, sample) without the frozen-dataclass __init__ overhead."""
    a = object.__new__(Action)
    a.__dict__.update(applied=applied, sample=sample)
    return a


def make_rng(seed: Optional[int]) -> np.random.Generator:
    """The one RNG of an agent: PCG64 seeded with ``seed`` (None = OS entropy)."""
    return np.random.Generator(np.random.PCG64(seed))


def rng_state_json(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def set_rng_state(rng: np.random.Generator, s) -> None:
    rng.bit_generator.state = json.loads(str(s))


def renamed(new: str) -> property:
    """The deprecated name of the attribute ``new``: reads and writes it."""
    return property(lambda self: getattr(self, new),
                    lambda self, value: setattr(self, new, value),
                    doc=f"deprecated name of ``{new}``")


def saved_learning(d: Dict[str, object], old: str = "learning_enabled"):
    """The ``learning`` switch of a state dict (the key ``old`` in files saved before the
    switch had that name)."""
    return d["learning"] if "learning" in d else d[old]


class PolicyControllerBase:
    """act() for an actor over features; subclasses implement ``_learn``.

    Attributes: ``explore`` (sample from the policy; False = act with the mean / argmax),
    ``learning`` (False = observe() does not change any learned state except the RNG).
    """

    name = "policy"
    learning_enabled = renamed("learning")

    def _init_policy(self, actor, features, seed: Optional[int]) -> None:
        self.actor = actor
        self._gibbs = isinstance(actor, GibbsActor)
        self._vector = isinstance(actor, VectorGaussianActor)
        self.features = features
        self.seed = seed
        self.rng = make_rng(seed)
        self.explore = True
        self.learning = True
        self._phi_t = np.zeros(features.n_features)
        self._s_t: Optional[np.ndarray] = None
        self._a_t = 0.0
        self._mu_t = 0.0
        if self._vector:
            self._a_t = np.zeros(actor.action_dim)
            self._mu_t = np.zeros(actor.action_dim)
        self._pending = False
        self._obs_state_ref = None
        self._next_state_ref = None
        self.steps_ = 0

    @property
    def theta_(self) -> np.ndarray:
        """The actor parameters (view)."""
        return self.actor.theta_

    # ------------------------------------------------------------------ runtime parameters
    def runtime_holder(self, group: str):
        """The object whose frozen ``config`` the runtime parameters ``<group>.*`` change
        (``runtime_params``; it has ``set_config``), None if this controller has no such
        group."""
        return self.actor if group == "actor" else None

    def owned_parameters(self) -> Dict[str, str]:
        """Runtime parameters something besides the user sets, with the owner's description
        (none here; an exploration schedule wrapped around the controller owns some)."""
        return {}

    def _policy_act(self, observation: Observation) -> Action:
        s = np.array(observation.state, dtype=float)
        if s.ndim != 1:
            s = s.reshape(-1)
        self._obs_state_ref = observation.state
        phi = self.features(s)
        np.copyto(self._phi_t, phi)
        actor = self.actor
        if self._gibbs:
            a = actor.sample(self._phi_t, self.rng) if self.explore else \
                actor.greedy(self._phi_t)
        elif self._vector:                         # mu(s) + sigma_a z, z ~ N(0, I_d)
            mu = actor.mean(self._phi_t)
            self._mu_t = mu
            a = (mu + actor.sigma_a * self.rng.standard_normal(actor.action_dim)
                 if self.explore else mu.copy())
        else:
            mu = actor.mean(self._phi_t)           # cached for the Eq. 43 step in observe
            self._mu_t = mu
            a = mu + actor.sigma_a * self.rng.standard_normal() if self.explore else mu
        self._s_t = s
        self._a_t = a
        self._pending = True
        if self._gibbs:
            return fast_action(actor.applied(a), np.array([a], dtype=np.int64))
        if self._vector:
            return fast_action(actor.applied(a), a.copy())
        return fast_action(actor.applied(a), np.array([a], dtype=float))

    def greedy_action(self, observation: Observation) -> Action:
        """The action without exploration (mean / argmax); changes no state."""
        s = np.asarray(observation.state, dtype=float).reshape(-1)
        a = self.actor.greedy(self.features(s))
        if isinstance(self.actor, GibbsActor):
            return Action(applied=self.actor.applied(a), sample=np.array([a], dtype=np.int64))
        if isinstance(self.actor, VectorGaussianActor):
            return Action(applied=self.actor.applied(a), sample=np.array(a, dtype=float))
        return Action(applied=self.actor.applied(a), sample=np.array([a], dtype=float))

    def _require_pending(self) -> None:
        if not self._pending:
            raise RuntimeError(f"{type(self).__name__}.observe() called without a preceding "
                               "act(): the interface order is act -> observe -> act ...")

    # ------------------------------------------------------------------ persistence
    def _base_state(self) -> Dict[str, object]:
        d: Dict[str, object] = {
            "rng_state": rng_state_json(self.rng),
            "steps": int(self.steps_),
            "pending": bool(self._pending),
            "pending_phi": self._phi_t.copy(),
            "pending_a": np.array(self._a_t, dtype=float),      # 0-d, or (d,) for a vector
            "pending_mu": np.array(self._mu_t, dtype=float),
            "explore": bool(self.explore),
            "learning": bool(self.learning),
        }
        d["pending_s"] = (np.zeros(0) if self._s_t is None else self._s_t.copy())
        for k, v in self.actor.state_dict().items():
            d["actor." + k] = v
        return d

    def _load_base_state(self, d: Dict[str, object]) -> None:
        set_rng_state(self.rng, d["rng_state"])
        self.steps_ = int(d["steps"])
        self._pending = bool(d["pending"])
        self._phi_t[:] = np.asarray(d["pending_phi"])
        if isinstance(self.actor, VectorGaussianActor):
            dim = self.actor.action_dim
            a_t, mu_t = (np.asarray(d[k], dtype=float) for k in ("pending_a", "pending_mu"))
            if a_t.size != dim or mu_t.size != dim:
                raise ValueError(f"state has a pending action of {a_t.size} components, this "
                                 f"actor has action_dim {dim}")
            self._a_t, self._mu_t = a_t.reshape(dim).copy(), mu_t.reshape(dim).copy()
        else:
            a = float(np.asarray(d["pending_a"]))
            self._a_t = int(a) if isinstance(self.actor, GibbsActor) else a
            self._mu_t = float(np.asarray(d["pending_mu"]))
        ps = np.asarray(d["pending_s"], dtype=float)
        self._s_t = ps.copy() if ps.size else None
        self.explore = bool(d["explore"])
        self.learning = bool(saved_learning(d))
        self.actor.load_state_dict({k[len("actor."):]: v for k, v in d.items()
                                    if k.startswith("actor.")})
