"""Helpers of the agents' plain-array state dicts (what the project's .npz persistence stores)."""
from __future__ import annotations

import numpy as np


def _assign(dst: np.ndarray, src, what: str) -> None:
    src = np.asarray(src)
    if src.shape != dst.shape:
        raise ValueError(f"{what}: shape {src.shape} does not match {dst.shape}")
    dst[...] = src


def _plain(v):
    """0-d numpy values (e.g. from an .npz) -> Python scalars."""
    return v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else \
        (v.item() if isinstance(v, np.generic) else v)
