"""The trial cache of the experiment scripts: finished trials on disk, so a stopped run resumes.

A trial is stored once it is finished (on the machine that runs the script, never on a Ray
worker) and found again by a rerun only when its *key* (everything that decides its result:
settings, seed, steps) is the one stored; a changed setting runs the trial again. Two layouts:

- :class:`TrialCache`: one JSON file per trial under a directory, written atomically (a
  temporary file renamed over the old one, so a stopped run never leaves half a file). The
  file either holds ``{"key": KEY, FIELD: RESULT}`` (``field="result"`` or ``"metrics"``:
  kac_tools.gym.benchmark, compare_sb3.py) or is the result itself with its key among its fields
  (``field=None``: the crawler experiment's records carry their ``steps`` and
  ``params_hash``).
- :class:`TrialLog`: one JSON-lines file, a row per trial with its ``key`` (a hash) and
  ``metrics``, appended as trials finish (tune_learners.py's thousands of short episodes);
  a later row of one key wins.

A file that cannot be read or parsed is a trial not yet run.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path


def digest(value, length: int = 10) -> str:
    """The first ``length`` hex digits of the SHA-1 of ``value`` as sorted-key JSON."""
    return hashlib.sha1(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:length]


def slug(text: str) -> str:
    """``text`` with every character but letters and digits replaced by ``_`` (a file name)."""
    return "".join(c if c.isalnum() else "_" for c in text)


def read_json(path: Path):
    """The JSON value in ``path``; None when the file is missing, unreadable or not JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):        # json.JSONDecodeError is a ValueError
        return None


def write_json(path: Path, value, indent: int | None = None) -> None:
    """``value`` as JSON in ``path``, atomically: written next to it, then renamed over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(value, indent=indent))
    tmp.replace(path)


class TrialCache:
    """Finished trials as one JSON file each under ``root``; ``name`` is a trial's file name
    (a relative path), ``key`` what must match for the stored result to be reused.

    ``field`` names the stored result next to the key (``{"key": key, field: result}``); with
    ``field=None`` the file is the result, and ``key`` a dict of fields it must hold."""

    def __init__(self, root: Path, field: str | None = "result", indent: int | None = None):
        self.root, self.field, self.indent = Path(root), field, indent

    def path(self, name: str) -> Path:
        return self.root / name

    def get(self, name: str, key):
        """The stored result of trial ``name`` if it was stored with ``key``, else None."""
        stored = read_json(self.path(name))
        if not isinstance(stored, dict):
            return None
        if self.field is None:
            return stored if all(stored.get(k) == v for k, v in key.items()) else None
        return stored.get(self.field) if stored.get("key") == key else None

    def put(self, name: str, key, result) -> Path:
        """Store ``result`` of trial ``name`` under ``key``; returns the file."""
        if self.field is None:
            missing = {k: v for k, v in key.items() if result.get(k) != v}
            if missing:
                raise ValueError(f"trial {name}: the result does not hold its key {missing}")
            value = result
        else:
            value = {"key": key, self.field: result}
        path = self.path(name)
        write_json(path, value, self.indent)
        return path


class TrialLog:
    """Finished trials as rows of one JSON-lines file at ``path``: each row holds its ``key``
    (a string) and its ``metrics``, and any other fields the caller adds (for reading the
    log by eye). Rows are appended as trials finish; on loading, a later row of a key wins."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    row = json.loads(line)
                    self.rows[row["key"]] = row

    def get(self, key: str):
        """The stored metrics of ``key``, or None."""
        row = self.rows.get(key)
        return None if row is None else row["metrics"]

    def add(self, row: dict) -> None:
        """Append ``row`` (with ``key`` and ``metrics``)."""
        self.rows[row["key"]] = row
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
