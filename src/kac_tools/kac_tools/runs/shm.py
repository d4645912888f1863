"""Fast DDS shared-memory files left by processes that were killed (SIGKILL).

Fast DDS's shared-memory transport keeps each participant's segment and each listening port as a
file in /dev/shm: ``fastdds_<id>`` (segment) or ``fastdds_port<n>`` (port), each with a lock
file ``<name>_el`` that the owning process holds open while it lives, and for ports a POSIX
semaphore ``sem.<name>_mutex``. A participant that exits normally removes what it owns; one
killed with SIGKILL cannot, and Fast DDS does not remove another process's files.

So the rule here is by process, never by name pattern: before killing, read which lock files
the processes hold (:func:`owned_shm`); after they are gone, remove those of their files whose
lock no live process holds (:func:`remove_unused`). A file still used by a live process (a shared
discovery port) is left alone; call :func:`remove_unused` again once that process has stopped
too.

Linux only (reads /proc); elsewhere every function finds nothing and removes nothing.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIX = "fastdds_"
LOCK_SUFFIX = "_el"


def live_pids() -> list[int]:
    try:
        return [int(p) for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return []


def _parents() -> list[tuple[int, int, int]]:
    """(pid, parent pid, process group) of every live process."""
    out = []
    for pid in live_pids():
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        # fields after the command name, which is in parentheses and may contain spaces
        fields = stat[stat.rfind(")") + 2:].split()
        out.append((pid, int(fields[1]), int(fields[2])))
    return out


def group_pids(pgid: int) -> list[int]:
    """Live processes whose process group is ``pgid``."""
    return [pid for pid, _, group in _parents() if group == pgid]


def descendants(pid: int) -> list[int]:
    """``pid`` and its live descendants (``ros2 run`` starts the node as a child)."""
    children: dict[int, list[int]] = {}
    for other, parent, _ in _parents():
        children.setdefault(parent, []).append(other)
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def _open_shm(pid: int) -> set[str]:
    """Names of the /dev/shm files a process has open."""
    names = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return names
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith(f"{SHM_DIR}/"):
            names.add(target[len(str(SHM_DIR)) + 1:])
    return names


def owned_shm(pids) -> set[str]:
    """Fast DDS files owned by ``pids``: the names whose ``_el`` lock file one of them holds."""
    owned = set()
    for pid in pids:
        for name in _open_shm(pid):
            if name.startswith(PREFIX) and name.endswith(LOCK_SUFFIX):
                owned.add(name[: -len(LOCK_SUFFIX)])
    return owned


def files_of(name: str) -> list[Path]:
    """The files that make up one Fast DDS segment or port."""
    return [SHM_DIR / name, SHM_DIR / f"{name}{LOCK_SUFFIX}", SHM_DIR / f"sem.{name}_mutex"]


def remove_unused(names) -> list[str]:
    """Remove the files of ``names`` whose lock file no live process holds; return the names
    removed.

    The lock file is what marks a live owner or listener (every participant of a domain holds
    the lock of a shared discovery port). Another live process may still map a dead writer's
    segment or push into a dead reader's port: unlinking does not disturb its mapping, and Fast
    DDS itself treats a port whose lock nobody holds as dead and recreates it."""
    names = set(names)
    if not names:
        return []
    held = owned_shm(live_pids())
    removed = []
    for name in sorted(names):
        if name in held:
            continue
        parts = files_of(name)
        gone = False
        for path in parts:
            try:
                path.unlink()
                gone = True
            except FileNotFoundError:
                pass
            except OSError:
                continue
        if gone:
            removed.append(name)
    return removed


def kill_group(pgid: int, timeout_s: float = 10.0) -> set[str]:
    """SIGKILL process group ``pgid``, wait (bounded) until its processes have released their
    files, and return the Fast DDS names they owned, for :func:`remove_unused`.

    A killed process's files stay open until it has exited; a zombie holds none, so waiting for
    its /proc fd table to empty is enough (its parent may reap it later)."""
    pids = group_pids(pgid)
    owned = owned_shm(pids)
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        return owned
    wait_released(pids, timeout_s)
    return owned


def wait_released(pids, timeout_s: float = 10.0) -> bool:
    """Wait (bounded) until none of ``pids`` holds a /dev/shm file; True if none does.

    A killed process keeps its files open until the kernel has finished its exit; a zombie
    holds none, so this does not depend on anyone reaping it."""
    deadline = time.monotonic() + timeout_s
    while any(_open_shm(pid) for pid in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True
