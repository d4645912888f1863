"""Save and load a controller's learned state (``state_dict()``) as one .npz file.

Nested dicts are flattened with '/' in the keys; every value is stored as a numpy array
(no pickle), and 0-d arrays come back as Python scalars/strings; integers beyond int64 (RNG
states) are stored as tagged strings. The file is written to a
temporary name and renamed, so a crash during saving never leaves a half-written state.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .interface import Learner

_BIGINT = "__bigint__:"
_NONE = "__none__"


def _flatten(d: dict, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for key, value in d.items():
        name = f"{prefix}{key}"
        if "/" in str(key):
            raise ValueError(f"state key {name!r} contains '/'")
        if isinstance(value, dict):
            out.update(_flatten(value, name + "/"))
        elif isinstance(value, int) and not isinstance(value, bool) and not -2**63 <= value < 2**63:
            out[name] = np.asarray(_BIGINT + str(value))  # e.g. PCG64's 128-bit state
        elif value is None:
            out[name] = np.asarray(_NONE)
        else:
            arr = np.asarray(value)
            if arr.dtype == object:
                raise TypeError(f"state entry {name!r} is not numeric or string data")
            out[name] = arr
    return out


def _unflatten(flat: dict[str, np.ndarray]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, arr in flat.items():
        node = out
        *parents, leaf = name.split("/")
        for p in parents:
            node = node.setdefault(p, {})
        value = arr.item() if arr.ndim == 0 else arr
        if isinstance(value, str) and value.startswith(_BIGINT):
            value = int(value[len(_BIGINT):])
        elif isinstance(value, str) and value == _NONE:
            value = None
        node[leaf] = value
    return out


def save_controller_state(controller, path: str | os.PathLike) -> None:
    if not isinstance(controller, Learner):
        raise TypeError(f"{type(controller).__name__} has no learned state to save")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flat = _flatten(controller.state_dict())
    flat["__controller__"] = np.asarray(getattr(controller, "name", type(controller).__name__))
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **flat)
    os.replace(tmp, path)


def load_controller_state(controller, path: str | os.PathLike) -> None:
    with np.load(path, allow_pickle=False) as data:
        flat = {k: data[k] for k in data.files}
    saved = str(flat.pop("__controller__", ""))
    name = getattr(controller, "name", type(controller).__name__)
    if saved and saved != name:
        raise ValueError(f"{path} holds the state of a '{saved}' controller, not '{name}'")
    controller.load_state_dict(_unflatten(flat))
