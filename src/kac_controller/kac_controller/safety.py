"""A CO safety layer for the tunnel (beyond the paper; shielding in the sense of Alshiekh et al.,
AAAI 2018, "Safe Reinforcement Learning via Shielding").

Rule, applied to a proposed fan count ``n`` given the peak CO ``co`` [ppm] and the base
controller's count ``n_base``::

    if co > co_hard:   n_safe = max(n, n_base + boost)      (never fewer fans than the base + boost)
    else:              n_safe = n
    n_safe = clip(n_safe, 0, n_max)

So above the hard limit the learner may add fans but never ventilate less than the base
controller would (plus ``boost`` fans). Every step where ``n_safe != n`` counts as one
intervention; a shield that intervenes all the time is the controller, so the count is reported.
Pure Python, no rclpy.
"""
from __future__ import annotations

import math


class SafetyLayer:
    """The override rule of the module docstring, with its intervention counter."""

    def __init__(self, co_hard_ppm: float = 25.5, boost_fans: int = 0, n_max: int = 32,
                 enabled: bool = True):
        if not math.isfinite(co_hard_ppm):
            raise ValueError(f"co_hard_ppm={co_hard_ppm!r}: must be finite")
        if not (0 <= int(boost_fans) <= n_max):
            raise ValueError(f"boost_fans={boost_fans!r}: out of range, valid range [0, {n_max}]")
        self.co_hard_ppm = float(co_hard_ppm)
        self.boost_fans = int(boost_fans)
        self.n_max = int(n_max)
        self.enabled = bool(enabled)
        self.interventions = 0
        self.steps = 0

    def reset(self) -> None:
        self.interventions = 0
        self.steps = 0

    def rule(self, n: int, co_ppm: float, n_base: int) -> int:
        """The override alone (no counting): the fan count the shield lets through."""
        n = int(n)
        if self.enabled and (co_ppm > self.co_hard_ppm or not math.isfinite(co_ppm)):
            n = max(n, int(n_base) + self.boost_fans)
        return min(max(n, 0), self.n_max)

    def __call__(self, n: int, co_ppm: float, n_base: int) -> int:
        out = self.rule(n, co_ppm, n_base)
        self.steps += 1
        if out != int(n):
            self.interventions += 1
        return out

    @property
    def intervention_rate(self) -> float:
        """Share of steps in which the shield changed the proposed count."""
        return self.interventions / self.steps if self.steps else 0.0
