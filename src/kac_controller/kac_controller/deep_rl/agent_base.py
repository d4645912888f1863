"""Shared plumbing of the replay-based deep RL agents (:class:`_ReplayAgent`)."""
from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict
from typing import Any, Mapping, Sequence

import numpy as np

from ..controller_base import saved_learning
from ..interface import Action, Observation, StepInfo
from .arrays import _plain
from .replay import ReplayBuffer


class _ReplayAgent:
    """Shared plumbing of the replay-based agents: action set, pending (s, a) between act and
    observe, n-step queue, replay, warm-up / update loop, train/eval mode, persistence.

    Subclasses define ``config_cls``, ``_build_nets(rng)``, ``_choose(s) -> int``,
    ``_td_error(s, a, r, s2, terminal)``, ``update()``, ``_value(s2)``, ``_nets_state()`` /
    ``_load_nets_state(d)`` and may override ``_invalidate()`` (drop caches).
    """

    name = "replay_agent"
    config_cls: type = object

    def __init__(self, state_dim: int, actions: Sequence[Sequence[float]] | Sequence[float],
                 config=None):
        if isinstance(state_dim, bool) or int(state_dim) != state_dim or state_dim < 1:
            raise ValueError(f"state_dim={state_dim!r} is invalid; valid range: integer >= 1")
        try:
            acts = np.array(actions, dtype=float)
        except (TypeError, ValueError):
            acts = np.zeros((0, 0))
        if acts.ndim == 1:
            acts = acts[:, None]
        if acts.ndim != 2 or acts.shape[0] < 1 or acts.shape[1] < 1 or not np.all(np.isfinite(acts)):
            raise ValueError(f"actions={actions!r} is invalid; need a non-empty list of "
                             "equal-length finite action vectors")
        self.config = config if config is not None else self.config_cls()
        if not isinstance(self.config, self.config_cls):
            raise ValueError(f"config={config!r} is invalid; expected a {self.config_cls.__name__}")
        self.state_dim = int(state_dim)
        self.actions = acts
        self.actions.setflags(write=False)
        self.n_actions = acts.shape[0]
        self.learning = True       # False: evaluation mode (the evaluation policy, no updates)
        self._seed = int(self.config.seed)
        self._build(np.random.default_rng(self._seed))

    # -- construction / reset ----------------------------------------------------------
    def _build(self, rng: np.random.Generator) -> None:
        c = self.config
        self.rng = rng
        self._build_nets(rng)
        self.replay = ReplayBuffer(c.replay_capacity, self.state_dim)
        self.steps = 0               # transitions observed (online steps)
        self.updates = 0             # gradient updates done
        self.last_grad_norm = float("nan")
        self._pending_s: np.ndarray | None = None   # state of the last act (awaiting observe)
        self._pending_a = -1
        self._nq: list[tuple[np.ndarray, int, float]] = []   # n-step queue (s, a, r)
        self._rows = np.arange(c.batch_size)
        self._invalidate()

    def _invalidate(self) -> None:
        pass

    def reset(self, seed: int | None = None) -> None:
        """Forget everything learned (weights, optimiser, replay, counters).

        With ``seed`` the generator is reseeded (the agent then behaves exactly like a new one
        built with that seed); without, a fresh init is drawn from the current generator.
        """
        if seed is not None:
            self._seed = int(seed)
            rng = np.random.default_rng(self._seed)
        else:
            rng = self.rng
        self._build(rng)

    def _state(self, observation: Observation | np.ndarray) -> np.ndarray:
        s = observation.state if isinstance(observation, Observation) else observation
        s = np.asarray(s, dtype=float).reshape(-1)
        if s.shape[0] != self.state_dim:
            raise ValueError(f"observation state has {s.shape[0]} dims; the agent expects "
                             f"state_dim={self.state_dim}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"observation state {s!r} is invalid; must be finite")
        return s

    # -- Controller protocol -----------------------------------------------------------
    def act(self, observation: Observation) -> Action:
        s = self._state(observation)
        a = self._choose(s)
        self._pending_s, self._pending_a = s.copy(), a
        return Action(applied=self.actions[a].copy(), sample=np.array([a]))

    def observe(self, reward: float, next_observation: Observation,
                terminal: bool = False) -> StepInfo:
        if self._pending_s is None:
            raise RuntimeError("observe() called before act()")
        t0 = time.perf_counter()
        c = self.config
        s, a = self._pending_s, self._pending_a
        s2 = self._state(next_observation)
        r = float(reward) * c.reward_scale
        if not math.isfinite(r):
            raise ValueError(f"reward={reward!r} is invalid; must be finite")
        td = self._td_error(s, a, r, s2, terminal)   # before learning from it
        self._store(s, a, r, s2, terminal)
        self.steps += 1
        self._pending_s, self._pending_a = None, -1
        if (self.learning and self.steps >= c.learning_starts
                and len(self.replay) >= c.batch_size):
            for _ in range(c.updates_per_step):
                self.update()
                self.updates += 1
            self._invalidate()
        return StepInfo(td_error=td, value=self._value(s2),
                        critic_solve_time_s=time.perf_counter() - t0,
                        window_fill=len(self.replay), window_size=self.replay.capacity,
                        learning=self.learning)

    def _store(self, s: np.ndarray, a: int, r: float, s2: np.ndarray, terminal: bool) -> None:
        """Push into replay via the n-step queue: once n steps are queued, store
        ``(s_t, a_t, sum_k gamma^k r_{t+k}, s_{t+n}, gamma^n)``; a terminal flushes the queue
        with disc 0."""
        c = self.config
        q = self._nq
        q.append((s, a, r))
        if terminal:
            while q:
                R = sum(c.gamma ** k * rk for k, (_, _, rk) in enumerate(q))
                self.replay.add(q[0][0], q[0][1], R, s2, 0.0)
                q.pop(0)
        elif len(q) == c.n_step:
            if c.n_step == 1:
                R = r
            else:
                R = sum(c.gamma ** k * rk for k, (_, _, rk) in enumerate(q))
            self.replay.add(q[0][0], q[0][1], R, s2, c.gamma ** c.n_step)
            q.pop(0)

    # -- runtime parameters ----------------------------------------------------------------
    def runtime_holder(self, group: str):
        """``<name>.*`` (``dqn.lr``, ``dqn.eps_*``) change this agent's config."""
        return self if group == self.name else None

    def set_config(self, config) -> None:
        """Swap the configuration (a runtime change); every step reads it (Adam's lr too)."""
        self.config = config

    def owned_parameters(self) -> dict:
        """Runtime parameters something besides the user sets (none here)."""
        return {}

    # -- evaluation mode -----------------------------------------------------------------
    def train(self, mode: bool = True):
        """Training mode (exploration, updates) or, with ``mode=False``, evaluation mode
        (evaluation policy, no updates; transitions are still stored)."""
        self.learning = bool(mode)
        return self

    def eval(self):
        return self.train(False)

    # -- persistence ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue identically: config, actions, weights, targets,
        Adam moments, replay buffer, RNG state, counters, pending transition, n-step queue."""
        d = {
            "kind": self.name,
            "config": asdict(self.config),
            "state_dim": self.state_dim,
            "actions": self.actions.copy(),
            "replay": self.replay.state_dict(),
            "rng": copy.deepcopy(self.rng.bit_generator.state),
            "seed": self._seed,
            "steps": self.steps,
            "updates": self.updates,
            "learning": self.learning,
            "pending_s": None if self._pending_s is None else self._pending_s.copy(),
            "pending_a": self._pending_a,
            # the n-step queue as plain arrays (no object arrays: savez without pickle works)
            "nstep_s": np.array([q[0] for q in self._nq]).reshape(len(self._nq), self.state_dim),
            "nstep_a": np.array([q[1] for q in self._nq], dtype=np.int64),
            "nstep_r": np.array([q[2] for q in self._nq], dtype=float),
        }
        d.update(self._nets_state())
        return d

    #: config fields that fix array shapes or the network; a state dict must agree on them
    STRUCTURAL = ("hidden", "activation", "batch_size", "replay_capacity")

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict`.

        The kind, state_dim, actions and the :attr:`STRUCTURAL` config fields must match (else
        ValueError naming them); the other config fields (e.g. a learning rate changed at run
        time) are taken from the state dict, so the agent continues exactly as saved.
        """
        if d.get("kind", self.name) != self.name:
            raise ValueError(f"state dict is of a {d['kind']!r} agent, not {self.name!r}")
        saved = {k: (tuple(int(h) for h in v) if k == "hidden" else _plain(v))
                 for k, v in d["config"].items()}
        cfg = self.config_cls(**saved)
        for k in self.STRUCTURAL:
            if getattr(cfg, k) != getattr(self.config, k):
                raise ValueError(f"state dict has config {k}={getattr(cfg, k)!r}, the agent "
                                 f"{k}={getattr(self.config, k)!r}")
        if int(d["state_dim"]) != self.state_dim:
            raise ValueError(f"state dict has state_dim={int(d['state_dim'])}, the agent "
                             f"state_dim={self.state_dim}")
        if not np.array_equal(np.asarray(d["actions"]), self.actions):
            raise ValueError("state dict actions do not match the agent's actions")
        self.config = cfg
        self._load_nets_state(d)
        self.replay.load_state_dict(d["replay"])
        bg = getattr(np.random, d["rng"]["bit_generator"])()
        bg.state = copy.deepcopy(d["rng"])
        self.rng = np.random.Generator(bg)
        self._seed = int(d["seed"])
        self.steps, self.updates = int(d["steps"]), int(d["updates"])
        self.learning = bool(saved_learning(d, "training"))
        ps = d["pending_s"]
        self._pending_s = None if ps is None else np.asarray(ps, dtype=float).copy()
        self._pending_a = int(d["pending_a"])
        ns = np.asarray(d["nstep_s"], dtype=float).reshape(-1, self.state_dim)
        na, nr = np.asarray(d["nstep_a"]).reshape(-1), np.asarray(d["nstep_r"]).reshape(-1)
        self._nq = [(ns[i].copy(), int(na[i]), float(nr[i])) for i in range(len(na))]
        self._invalidate()
