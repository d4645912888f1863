"""Checks the agent node applies before it trusts anything (plain functions, no rclpy).

- :func:`restore_learner`: load a learner state file for ``restore_state``; any unreadable file
  (missing, empty, truncated, CRC-damaged, random bytes, another controller's) becomes one
  :class:`RestoreError` line naming the file and the parameter.
- :func:`check_geometry`: a plant state whose geometry (tunnel cells) is not the plant's
  declared one is an :class:`~kac_controller.profiles.InvalidState`, raised before the agent
  does any bookkeeping with the state's episode and step.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

from kac_controller.persistence import load_controller_state
from kac_controller.profiles import InvalidState


class RestoreError(ValueError):
    """The learner state named by ``state_file`` cannot be restored; one line says why."""


def restore_learner(controller, path: str | os.PathLike) -> None:
    """Load ``path`` into ``controller`` (``restore_state: true``), or raise RestoreError."""
    p = Path(path)
    where = f"parameter 'state_file' = {str(p)!r} (restore_state: true)"
    if not p.exists():
        raise RestoreError(f"{where}: the file does not exist; start without restore_state "
                           "for a fresh learner")
    if not p.is_file():
        raise RestoreError(f"{where}: not a regular file")
    if p.stat().st_size == 0:
        raise RestoreError(f"{where}: the file is empty")
    with open(p, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":   # an .npz is a zip archive; numpy would hint at pickles
        raise RestoreError(f"{where}: not a learner state file (an .npz/zip archive starts "
                           f"with b'PK\\x03\\x04', this one with {magic!r})")
    try:
        # numpy reads a member only as far as its array and may not reach the CRC check
        with zipfile.ZipFile(p) as archive:
            bad = archive.testzip()
        if bad is not None:
            raise RestoreError(f"{where}: damaged (CRC mismatch in member {bad!r})")
        load_controller_state(controller, p)
    except RestoreError:
        raise
    except Exception as exc:  # noqa: BLE001 - numpy/zipfile/KeyError...: one line
        reason = " ".join(str(exc).split()) or "no detail"
        raise RestoreError(f"{where}: unreadable or damaged ({type(exc).__name__}: "
                           f"{reason[:300]})") from None


def check_geometry(msg, expected_cells: int) -> int:
    """A TunnelState's cell count, checked: every per-cell array has it, and it equals
    ``expected_cells`` (the plant's declared geometry) when that is > 0. Returns the count."""
    n = len(msg.cell_position)
    for name in ("co", "pollutant_source"):
        if len(getattr(msg, name)) != n:
            raise InvalidState(f"{name} has {len(getattr(msg, name))} cells but cell_position "
                               f"has {n}")
    if n == 0:
        raise InvalidState("the state has no cells")
    if expected_cells > 0 and n != expected_cells:
        raise InvalidState(f"{n} cells, the plant declares {expected_cells} (a foreign "
                           "publisher on the state topic?)")
    return n
