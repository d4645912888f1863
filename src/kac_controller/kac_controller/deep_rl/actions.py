"""Discrete action sets of the deep RL agents: ``actions[i]`` is the ``applied`` vector of
action index ``i``."""
from __future__ import annotations

from kac_controller.config import CRAWLER_ACTIONS  # noqa: F401  (the crawler's, declared once)


def tunnel_actions(n_max: int = 32, step: int = 1) -> tuple[tuple[float], ...]:
    """Fan-count action set ``0, step, 2*step, ..., n_max`` (``n_max`` always included).

    ``tunnel_actions()`` gives the 33 counts 0..32; ``tunnel_actions(step=4)`` gives
    0, 4, ..., 32 (9 actions).
    """
    if int(n_max) != n_max or n_max < 1:
        raise ValueError(f"n_max={n_max!r} is invalid; valid range: integer >= 1")
    if int(step) != step or not 1 <= step <= n_max:
        raise ValueError(f"step={step!r} is invalid; valid range: integer in [1, {n_max}]")
    counts = list(range(0, int(n_max) + 1, int(step)))
    if counts[-1] != n_max:
        counts.append(int(n_max))
    return tuple((float(c),) for c in counts)
