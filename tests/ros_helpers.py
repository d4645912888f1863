"""Helpers for tests that start real ROS 2 nodes (rclpy + Fast DDS) in separate processes.

The test command (scripts/test.sh) sources scripts/env.sh first, so os.environ already holds the
venv, the built workspace and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Every helper here gives
each test its own ROS_DOMAIN_ID so tests, parallel runs and a developer's shell never cross-talk.
"""
from __future__ import annotations

import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from kac_tools.runs import shm

ROOT = Path(__file__).resolve().parents[1]
NODES = Path(__file__).resolve().parent / "ros_nodes"

# Domain IDs 101..199 for tests (0..99 are left to shells, see scripts/env.sh, 200.. to
# experiments). Each is held with the orchestrator's domain lock (an flock per domain, so
# exclusive between processes) for the rest of its test, so concurrent test runs (other
# worktrees, a soak, pytest-xdist workers) never share one.
TEST_DOMAINS = range(101, 200)
_leases: list = []

# The test being run, (node id, names of its markers), set by tests/conftest.py around each
# test; None outside a test (collection, session teardown).
running: tuple[str, set[str]] | None = None


def needs_marker(marker: str, what: str) -> None:
    """Fail the running test if it does ``what`` without the ``marker`` that pytest.ini
    defines for it: ``scripts/test.sh --fast`` (-m "not ros and not ray") relies on every test
    that needs ROS or Ray saying so."""
    if running is not None and marker not in running[1]:
        pytest.fail(f"{running[0]} {what} but is not marked `{marker}`: add "
                    f"`pytestmark = pytest.mark.{marker}` to its module or "
                    f"`@pytest.mark.{marker}` to the test (markers: pytest.ini)", pytrace=False)


def _test_domains() -> range:
    """The domains this process scans. Under pytest-xdist worker i of n takes every n-th one
    from 101 + i, so the workers never scan into each other's domains: a domain lent with
    ``hold=False`` (released for a child that reserves it itself a moment later) is never
    picked up by the other worker in that moment. The locks alone keep held domains apart."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")            # gw0, gw1, ...
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if worker[:2] == "gw" and worker[2:].isdigit() and count > 1:
        index = int(worker[2:]) % count
        return range(TEST_DOMAINS.start + index, TEST_DOMAINS.stop, count)
    return TEST_DOMAINS


def require_ros():
    """Skip-free guard: a missing ROS environment is a setup failure, never a silent skip."""
    needs_marker("ros", "needs ROS 2 (require_ros)")
    try:
        import rclpy  # noqa: F401
        import kac_msgs  # noqa: F401
    except ImportError as exc:  # pragma: no cover - only on a broken setup
        pytest.fail(f"ROS 2 environment missing ({exc}); run the tests via scripts/test.sh")


def new_domain_id(hold: bool = True) -> int:
    """A ROS_DOMAIN_ID no other process holds, held until the test ends (release_domains).
    ``hold=False``: released at once, for a child process that reserves it itself (a run of
    scripts/run_experiment.py given ``--domain-id``)."""
    from kac_tools.runs.orchestrate import reserve_domain
    needs_marker("ros", "takes a ROS domain (new_domain_id)")
    lease = reserve_domain(domains=_test_domains())
    if hold:
        _leases.append(lease)
    else:
        lease.release()
    return lease.domain


def release_domains() -> None:
    while _leases:
        _leases.pop().release()


def ros_env(domain_id: int, **extra: str) -> dict[str, str]:
    needs_marker("ros", "starts a process on a ROS domain (ros_env)")
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def ros2_command() -> list[str]:
    """The `ros2` on PATH (a real ros2cli or the project's stand-in from scripts/env.sh)."""
    needs_marker("ros", "runs `ros2`")
    exe = shutil.which("ros2")
    if exe is None:
        pytest.fail("no `ros2` on PATH: run the tests via scripts/test.sh")
    return [exe]


class _DdsFiles:
    """The Fast DDS shared-memory files of the test process and every process it starts, and
    which of them were new in the running test (and which Ray processes were: the markers'
    check in tests/conftest.py).

    Fast DDS leaves some of a participant's files in /dev/shm when its process ends (all of
    them after a SIGKILL; port files and their semaphores even after a clean exit). A thread
    notes, every POLL_S, which files this process and its descendants own (by pid: the lock
    files they hold, kac_tools.runs.shm), so :meth:`clean` can remove those whose lock no live
    process holds any more. Processes that live shorter than POLL_S without creating a
    participant are the only ones it can miss."""

    POLL_S = 0.2
    RAY_PROCESSES = ("raylet", "gcs_server")      # /proc/PID/comm of a running local Ray

    def __init__(self):
        self._lock = threading.Lock()
        self.names: set[str] = set()
        self.pids: set[int] = set()
        self._thread = None
        self._before: tuple[set[str], set[int]] = (set(), set())
        self._test_names: set[str] = set()
        self._test_ray: set[int] = set()
        self._test_no = 0

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._poll, daemon=True)
            self._thread.start()

    def _poll(self) -> None:
        while True:
            self._look()
            time.sleep(self.POLL_S)

    def _look(self) -> tuple[set[str], set[int]]:
        with self._lock:
            test_no = self._test_no
        root = os.getpid()
        pids = _descendants(root)
        owned = shm.owned_shm(pids)
        ray = {p for p in pids if p != root and _comm(p) in self.RAY_PROCESSES}
        with self._lock:
            self.pids.update(p for p in pids if p != root)
            self.names |= owned
            if test_no == self._test_no:      # not a look begun before this test began
                self._test_names |= owned
                self._test_ray |= ray
        return owned, ray

    def begin_test(self) -> None:
        with self._lock:
            self._test_no += 1
            self._test_names, self._test_ray = set(), set()
        self._before = self._look()

    def end_test(self) -> tuple[set[str], set[int]]:
        """What the test's processes started since :meth:`begin_test`: Fast DDS files (a ROS
        participant) and Ray processes (pids), besides those that ran already before."""
        self._look()
        with self._lock:
            return self._test_names - self._before[0], self._test_ray - self._before[1]

    def clean(self, wait_live_s: float = 0.0) -> list[str]:
        """Remove the files of ended processes. Waits (5 s at most) for the processes that hold
        Fast DDS files and are on their way out (exiting, or a SIGKILL/SIGTERM/SIGINT pending),
        and ``wait_live_s`` for those that run on (a module fixture's nodes hold theirs on
        purpose: their files go in a later clean, the one at the session's end at the latest).
        Only Fast DDS holders count: a local Ray's object store keeps its own /dev/shm file
        open for as long as Ray runs."""
        with self._lock:
            pids, names = set(self.pids), set(self.names)
        holders = {p for p in pids if shm.owned_shm([p])}
        shm.wait_released({p for p in holders if _exiting(p)}, 5.0)
        if wait_live_s > 0:
            shm.wait_released(holders, wait_live_s)
        removed = shm.remove_unused(names)
        with self._lock:
            self.names -= set(removed)
            self.pids = {p for p in self.pids if Path(f"/proc/{p}").exists()}
        return removed


def _descendants(pid: int) -> list[int]:
    """``pid`` and its live descendants, as kac_tools.runs.shm.descendants, from the kernel's
    per-thread child lists: a fraction of a millisecond instead of a read of every process's
    stat (the look runs around every test)."""
    if not Path(f"/proc/{pid}/task/{pid}/children").exists():
        return shm.descendants(pid)        # a kernel without CONFIG_PROC_CHILDREN
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for task in tasks:
            try:
                todo.extend(int(c) for c in Path(f"/proc/{p}/task/{task}/children").read_text().split())
            except (OSError, ValueError):
                pass
    return out


_STOPPING = (1 << (signal.SIGKILL - 1)) | (1 << (signal.SIGTERM - 1)) | (1 << (signal.SIGINT - 1))


def _exiting(pid: int) -> bool:
    """The process is exiting (PF_EXITING, a zombie) or has a stopping signal pending."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False                                   # gone: nothing to wait for
    fields = stat[stat.rfind(")") + 2:].split()
    if fields[0] in ("Z", "X", "x") or int(fields[6]) & 0x4:      # state; flags & PF_EXITING
        return True
    pending = 0
    for line in status.splitlines():
        if line.startswith(("SigPnd:", "ShdPnd:")):
            pending |= int(line.split()[1], 16)
    return bool(pending & _STOPPING)


def _comm(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


dds_files = _DdsFiles()


def spawn(cmd: list[str], domain_id: int, **extra: str) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=ros_env(domain_id, **extra), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def spawn_python(script: str | Path, args: list[str], domain_id: int, **extra: str) -> subprocess.Popen:
    return spawn([sys.executable, str(script), *args], domain_id, **extra)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> str:
    """Ctrl-C the process, wait for it, return everything it printed."""
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    out = proc.stdout.read() if proc.stdout else ""
    return out


def wait_for(predicate, timeout: float, spin=None, what: str = "condition") -> None:
    """Spin (if given) until predicate() is true or fail after timeout wall seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        if spin is not None:
            spin()
        else:
            time.sleep(0.01)


SERVICE_RESEND_S = 10.0   # a service request unanswered this long is sent again [s]


def call_service(client, request, spin, timeout: float = 60.0):
    """One service call that survives a lost request or reply: a call made right after the
    service is discovered can go unanswered (the orchestrator saw it too, NOTES.md), so the
    request is sent again every SERVICE_RESEND_S until one reply arrives. For requests that
    are safe to repeat: parameter services, and resets (a plant answers a repeated reset
    without resetting twice)."""
    name = client.srv_name
    wait_for(lambda: client.wait_for_service(timeout_sec=0.05), timeout, spin=spin,
             what=f"service {name}")
    futures = [client.call_async(request)]
    sent = [time.monotonic()]

    def answered():
        if time.monotonic() - sent[0] > SERVICE_RESEND_S:
            futures.append(client.call_async(request))
            sent[0] = time.monotonic()
        return any(f.done() for f in futures)
    wait_for(answered, timeout, spin=spin, what=f"the reply of {name} ({len(futures)} requests)")
    return next(f for f in futures if f.done()).result()


def own_lines(text: str) -> list[str]:
    """A process's output lines without Fast DDS's own log lines (``[RTPS_TRANSPORT_SHM Error]
    Failed init_port ...`` when the shared-memory port of a busy machine is locked: the
    middleware's notes, printed before any line of ours, not a line the node wrote)."""
    return [line for line in text.splitlines() if "RTPS_" not in line]


def read_until(proc: subprocess.Popen, text: str, timeout: float = 60.0) -> str:
    """Read a spawned process's output until ``text`` appears (or it exits, or the timeout).
    Returns what was read; start-up can take seconds on a loaded machine, so never sleep-and-hope."""
    import selectors
    out = []
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not sel.select(timeout=0.2):
            if proc.poll() is not None:
                break
            continue
        line = proc.stdout.readline()
        if not line:
            break
        out.append(line)
        if text in line:
            break
    sel.close()
    return "".join(out)


class RecorderProcess:
    """The recorder (``ros2 run kac_tools recorder ARGS``) under stdin/stdout control. Its
    output is read by a thread, so every wait for a line is bounded and fails naming what it
    waited for (a hung or dead recorder fails the test instead of blocking it)."""

    def __init__(self, domain, *args):
        # through `ros2 run`, as the orchestrator starts it; its own session, so a kill
        # reaches the recorder behind the `ros2 run` process too
        self.proc = subprocess.Popen(
            ros2_command() + ["run", "kac_tools", "recorder", *args], env=ros_env(domain),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        self.lines: queue.Queue = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)                      # end of output: the recorder exited

    def line(self, prefix: str, what: str, timeout: float = 60.0) -> str:
        """The next output line starting with ``prefix`` (others are skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                line = self.lines.get(timeout=max(left, 0.0))
            except queue.Empty:
                pytest.fail(f"timed out after {timeout} s waiting for the recorder's {what} "
                            f"(a line starting {prefix!r}); its last lines: {self.seen[-5:]}")
            if line is None:
                self.lines.put(None)
                pytest.fail(f"the recorder exited (code {self.proc.wait()}) before its {what}; "
                            f"its last lines: {self.seen[-5:]}")
            self.seen.append(line.rstrip())
            assert not line.startswith("error"), f"the recorder refused: {line.strip()}"
            if line.startswith(prefix):
                return line.strip()

    def ask(self, command: str, prefix: str, timeout: float = 60.0) -> str:
        """Send one control line and return its first reply starting with prefix."""
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self.line(prefix, f"reply to {command!r}", timeout)

    def wait_matched(self, topics, timeout: float = 60.0) -> None:
        """Until the recorder's own subscriptions have matched a publisher on every topic:
        our publisher matching first does not mean the recorder's side has (NOTES.md)."""
        wait_for(lambda: all(f"{t}=0" not in self.ask("matched", "matched").split()
                             for t in topics), timeout=timeout,
                 what=f"the recorder's subscriptions matched on {', '.join(topics)}")

    def wait_progress(self, counts: dict[str, int], what: str, timeout: float = 60.0) -> None:
        """Until the recorder's progress line counts at least ``counts[topic]`` per topic."""
        last = [""]

        class Last:                  # read when wait_for fails: the last progress line then
            def __str__(self):
                return f"{what} (at least {counts}; the recorder's last report: {last[0]!r})"

        def reached():
            last[0] = self.ask("progress", "progress")
            have = dict(w.split("=", 1) for w in last[0].split()[1:])
            return all(int(have.get(t, 0)) >= n for t, n in counts.items())
        wait_for(reached, timeout=timeout, what=Last())

    def quit(self):
        try:
            if self.proc.poll() is None:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
            self.proc.wait(30)
        except (subprocess.TimeoutExpired, BrokenPipeError, OSError):
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            raise
