"""Replay memory of the deep RL agents."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .arrays import _assign


class ReplayBuffer:
    """Ring buffer of ``(s, a, R, s', disc)``; once full the oldest transition is overwritten.

    ``R`` is the (possibly n-step) return and ``disc`` the discount applied to the bootstrap
    value of ``s'`` (``gamma**n``, or 0 if the transition ended in a terminal state), so the
    learning target is ``R + disc * Q_target(s', .)``.
    """

    def __init__(self, capacity: int, state_dim: int):
        if capacity < 1:
            raise ValueError(f"capacity={capacity!r} is invalid; valid range: >= 1")
        self.capacity = int(capacity)
        self.state_dim = int(state_dim)
        self.s = np.zeros((capacity, state_dim))
        self.s2 = np.zeros((capacity, state_dim))
        self.a = np.zeros(capacity, dtype=np.int64)
        self.r = np.zeros(capacity)
        self.disc = np.zeros(capacity)
        self.pos = 0        # next slot to write
        self.size = 0       # number of valid transitions

    def __len__(self) -> int:
        return self.size

    def add(self, s, a: int, r: float, s2, disc: float) -> None:
        i = self.pos
        self.s[i] = s
        self.a[i] = a
        self.r[i] = r
        self.s2[i] = s2
        self.disc[i] = float(disc)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def ordered_indices(self) -> np.ndarray:
        """Slot indices of the stored transitions, oldest first."""
        if self.size < self.capacity:
            return np.arange(self.size)
        return (np.arange(self.capacity) + self.pos) % self.capacity

    def sample(self, rng: np.random.Generator, batch: int):
        """Uniform sample with replacement: ``(s, a, r, s2, disc)`` arrays of length ``batch``."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch)
        return self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.disc[idx]

    def state_dict(self) -> dict:
        return {"s": self.s.copy(), "s2": self.s2.copy(), "a": self.a.copy(), "r": self.r.copy(),
                "disc": self.disc.copy(), "pos": int(self.pos), "size": int(self.size)}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        for k in ("s", "s2", "a", "r", "disc"):
            _assign(getattr(self, k), d[k], f"replay.{k}")
        self.pos, self.size = int(d["pos"]), int(d["size"])
