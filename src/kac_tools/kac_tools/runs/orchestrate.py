"""Run an experiment through real ROS 2 nodes: plant, agent and recorder as separate processes.

One run = one plant node + one agent node + one recorder on a ROS_DOMAIN_ID of its own, for
E episodes of T lockstep steps. Per episode the orchestrator opens a new bag (one directory per
episode, rosbag2 layout), resets the agent (a fresh learner, seeded) and then the plant (same
seed: traffic / noise), waits until the recorder has T+1 messages of every per-step topic
(plant state, /clock, command, learner status: declared once, with the node that publishes
each, in ``kac_ros_common.topics.step_topics``), and closes the bag. Nodes stay up across
episodes, so start-up and discovery are paid once.

``run`` drives a :class:`Run` through its phases: ``start`` (domain, processes),
``await_matched`` (the recorder's subscriptions matched with every per-step publisher), per
episode ``audit_graph`` and ``episode``, and ``close`` (teardown). What the phases decide from
what they see (which publishers belong to the run, whether the graph can be judged, whether an
episode is complete or stalled, who went silent, the recorder's replies) are plain functions
of plain data, tested without DDS (tests/tools/test_run_phases.py).

Every child's output goes to ``OUT/logs/``. If a node dies the run stops, every other process
is stopped cleanly, and :class:`RunFailed` says which node, with what exit code, at which step,
and whether the plant had fallen back to its fail-safe; a bag the recorder could not close is
recovered and the report says how many steps it saved. Ctrl-C stops everything the same way
(the open bag is closed and stays readable). At the end every node gets Ctrl-C and
``STOP_TIMEOUT_S`` to exit; one that must be killed, or exits non-zero while stopping (the agent
saves its learner then), fails the run after its bags are complete.

Provenance: every bag's metadata.yaml (``custom_data``) says what made it: ``task``,
``controller``, ``episode``, ``plant_episode`` (the plant's episode number, which its reset
reply confirms: the analysis keeps that episode's states and drops any other's), ``seed`` (the
episode's), ``steps``, ``run``, ``agent_params`` and
``plant_params`` (the overrides, JSON), ``agent_params_file``, ``effective_params`` (every
parameter of the controller with the value it ran with, JSON) and ``commit`` (the checkout's
HEAD, ``+dirty`` with uncommitted changes). ``ros2 run kac_tools analyze`` prints them.

Domains: a run holds its ROS_DOMAIN_ID with a lock file (``reserve_domain``) for as long as it
runs, so two runs never share one: a run given a domain that another holds fails at once, and
a run given none takes a free one. Before every episode the ROS graph must hold nothing
foreign: only the run's own publishers on its topics, no other subscribers, no second node of
one name; anything else stops the run with a message naming the foreign participant.
"""
from __future__ import annotations

import json
import os
import queue
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from kac_ros_common import topics as _topics
from kac_ros_common.topics import AGENT_NODE, STATUS_KEY, StepTopic
from kac_tools.runs import shm
from kac_tools.paths import ROOT
from kac_tools.runs.progress import Progress

# the plants' nodes and interfaces (kac_ros_common.topics), as dicts
PLANTS = {task: plant.as_dict() for task, plant in _topics.PLANTS.items()}
RECORDER_NODE = "kac_recorder"
ORCHESTRATOR_NODE = "kac_orchestrator"


RESET_RESEND_S = 10.0   # a reset request unanswered this long is sent again [s]
STOP_TIMEOUT_S = 60.0   # a node still running this long after Ctrl-C is killed [s]


class RunFailed(RuntimeError):
    """The run could not finish; the message says which process failed, where and why."""


@dataclass
class RunSpec:
    task: str = "tunnel"
    controller: str = "kernel_ac_main"
    episodes: int = 1
    steps: int = 5000
    seed: int = 1                      # episode e (0-based) uses seed + e, plant and agent alike
    out_dir: Path = ROOT / "results" / "bags" / "default"
    agent_params_file: Path | None = None   # default: src/kac_controller/config/<task>.yaml
    agent_params: dict = field(default_factory=dict)   # -p overrides, name -> value
    plant_params: dict = field(default_factory=dict)
    domain_id: int | None = None
    step_timeout_s: float = 30.0       # no recorded progress for this long = the run is stuck
    # plant fail-safe after this long (wall s) without a command; None: the plant's own default
    # (kac_ros_common.lockstep.LockstepSettings). On a busy host a lockstep agent can pause for
    # seconds, and a fail-safe step changes the episode, so runs keep the plant's 10 s.
    command_timeout_s: float | None = None
    name: str = ""

    def run_name(self) -> str:
        return self.name or f"{self.task}_{self.controller}"


def ros_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(ros_value(v) for v in value) + "]"
    if isinstance(value, str):   # quoted: rcl reads the value as YAML ('{}' is no mapping)
        return "'" + value.replace("'", "''") + "'"
    return str(value)


EXPERIMENT_DOMAINS = range(200, 230)   # tests use 101..199, shells 0..99
LOCK_DIR = Path(os.environ.get("KAC_DOMAIN_LOCK_DIR", "/tmp/kac_ros_domains"))


class DomainLease:
    """A ROS_DOMAIN_ID held by this process: an exclusive flock on LOCK_DIR/domain_N.lock,
    released by ``release()`` or when the process ends (a killed run frees it too). A lease
    taken on a domain this process already holds borrows it: its release does nothing."""

    def __init__(self, domain: int, fh, key=None):
        self.domain, self._fh, self._key = domain, fh, key
        if key is not None:
            _HELD[key] = self

    def fds(self) -> tuple[int, ...]:
        """The lock's file descriptor, for a child process to hold the lock with us (an
        flock is released when the last process holding its file closes it)."""
        return (self._fh.fileno(),) if self._fh is not None else ()

    def release(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            _HELD.pop(self._key, None)


_HELD: dict[tuple, DomainLease] = {}   # (lock dir, domain) -> this process's lease


def _die_with_parent() -> None:
    """Popen's preexec_fn: SIGTERM to the child when the orchestrator dies (PR_SET_PDEATHSIG)."""
    if _LIBC is not None:
        _LIBC.prctl(1, signal.SIGTERM, 0, 0, 0)


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    import ctypes
    return ctypes.CDLL(None, use_errno=True)


_LIBC = _libc()     # loaded before any fork: the child only calls it


def lock_holders(path: Path) -> list[str]:
    """'pid P (command)' of every live process holding ``path`` open: the processes of the
    run that holds a domain lock."""
    out = []
    target = str(path.resolve())
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            held = any(os.readlink(fd) == target for fd in (proc / "fd").iterdir())
            if held:
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
                out.append(f"pid {proc.name} ({cmd[:120]})")
        except OSError:
            continue
    return out


def _try_lock(domain: int, lock_dir: Path):
    """(file handle, None) if ``domain`` was free and is now ours, else (None, holder pid)."""
    import fcntl

    lock_dir.mkdir(parents=True, exist_ok=True)
    path = lock_dir / f"domain_{domain}.lock"
    fh = open(path, "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "?"
        fh.close()
        return None, holder
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh, None


def reserve_domain(domain: int | None = None, domains: range = EXPERIMENT_DOMAINS,
                   lock_dir: Path | None = None, allow_own: bool = True) -> DomainLease:
    """Hold a ROS_DOMAIN_ID for this process so that no other run (orchestrator or test using
    this function, in any worktree on this machine) uses it at the same time. ``domain`` given:
    that one or RunFailed naming the process that holds it (a domain this process holds
    already is lent, unless ``allow_own`` is false: a test helper may hold the domain of the
    run it starts); None: the first free one of ``domains``, starting at an offset from the
    pid."""
    lock_dir = lock_dir or LOCK_DIR
    if domain is not None:
        own = _HELD.get((str(lock_dir), domain))
        if own is not None and own._fh is not None and allow_own:
            return DomainLease(domain, None)     # borrowed: released by its owner
        fh, holder = _try_lock(domain, lock_dir)
        if fh is None:
            path = lock_dir / f"domain_{domain}.lock"
            live = lock_holders(path)
            raise RunFailed(f"ROS_DOMAIN_ID {domain} is in use by another run (pid {holder}, "
                            f"lock {path}"
                            + (f"; held by {', '.join(live)}" if live else "")
                            + "); two runs on one domain corrupt each other: pick another "
                            "--domain-id or none")
        return DomainLease(domain, fh, (str(lock_dir), domain))
    ids = list(domains)
    start = os.getpid() % len(ids)
    for d in ids[start:] + ids[:start]:
        fh, _ = _try_lock(d, lock_dir)
        if fh is not None:
            return DomainLease(d, fh, (str(lock_dir), d))
    raise RunFailed(f"no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]} (locks in {lock_dir})")


def pick_domain_id() -> int:
    """A domain of EXPERIMENT_DOMAINS that no run holds right now (not reserved: ``run``
    reserves the one it uses and refuses one that another run holds)."""
    lease = reserve_domain()
    lease.release()
    return lease.domain


#: node-name prefix of the ros2 command line's hidden nodes (ros2cli's and the stand-in's)
OBSERVER = "_ros2cli"
#: the node name rmw gives an endpoint whose participant's node info has not arrived yet
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def foreign_participants(nodes: list[str], publishers: dict[str, list[str]],
                         subscribers: dict[str, list[str]], own: dict[str, set[str]],
                         expected_publishers: dict[str, list[str]]) -> list[str]:
    """What in a ROS graph snapshot does not belong to this run, one line each (empty: none).

    ``nodes``: every node name seen (with duplicates); ``publishers`` / ``subscribers``: node
    names per topic; ``own``: the run's node names -> role; ``expected_publishers``: per topic,
    the node names that must publish it; any other publisher is foreign."""
    out = []
    seen: dict[str, int] = {}
    for name in nodes:
        if name.startswith("_"):
            continue   # a participant whose node info has not arrived yet: checked by topic
        seen[name] = seen.get(name, 0) + 1
    for name, n in sorted(seen.items()):
        if name not in own:
            out.append(f"foreign node {name} on this ROS_DOMAIN_ID")
        elif n > 1:
            out.append(f"{n} nodes named {name} on this ROS_DOMAIN_ID (another run?)")
    for topic, want in expected_publishers.items():
        extra = list(publishers.get(topic, []))
        for w in want:
            if w in extra:
                extra.remove(w)
        if extra:
            out.append(f"{topic} has publisher(s) {sorted(extra)} besides the expected {want}")
    for topic, subs in subscribers.items():
        # a `ros2 topic echo|hz` or `ros2 bag record` watching the run only reads: allowed
        extra = sorted({s for s in subs if s not in own and not s.lstrip("/").startswith(OBSERVER)})
        if extra:
            out.append(f"{topic} has foreign subscriber(s) {extra}")
    return out


def source_commit(root: Path = ROOT) -> str:
    """The commit the run's code comes from, ``+dirty`` if tracked files differ from it, or
    ``unknown`` outside a git checkout (a bag's provenance)."""
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=30)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "diff", "--quiet", "HEAD", "--"],
                               capture_output=True, timeout=30).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty else "")


def effective_agent_params(controller: str, task: str, params_file: Path | None,
                           overrides: dict) -> dict:
    """Every parameter the agent's controller takes, with the value the run gives it: the
    declared default, else the parameter file's value, else the override (a bag's
    provenance; runtime changes through set_parameters are not in it). Empty if the
    controller or task is unknown or the file unreadable (the agent then refuses to start,
    naming it)."""
    from kac_controller import factory
    from kac_tools.runs.inprocess import params_file_values

    try:
        specs = factory.parameter_specs(controller, task)
        from_file = params_file_values(params_file) if params_file and Path(params_file).exists() else {}
    except Exception:  # noqa: BLE001 - an unknown controller, an unreadable file: the agent says so
        return {}
    values = {s.name: from_file.get(s.name, s.default) for s in specs}
    values.update({k: v for k, v in overrides.items() if k in values})
    return values


def coupled_params(spec: RunSpec, params_file) -> tuple[dict, dict]:
    """(plant config values, agent overrides) of a run with its couplings applied
    (``tasks.join``: the tunnel's fans, the gym's env) and the plant's geometry the agent
    checks states against; an explicit agent value (file or override) that disagrees with
    the plant's is refused naming both (RunFailed)."""
    from kac_tools import tasks
    from kac_tools.runs.inprocess import params_file_values

    task = tasks.get(spec.task)
    plant_values = tasks.plant_config_values(spec.task, spec.plant_params)
    from_file = params_file_values(params_file) if params_file and Path(params_file).exists() \
        else {}
    given = {**from_file, **spec.agent_params}
    try:
        plant, agent = tasks.join(spec.task, plant_values, given)
        out = {c.agent: agent[c.agent] for c in task.couplings}
        param = task.profile.geometry_param
        if param:
            out[param] = task.plant.geometry(tasks.plant_config(spec.task, plant))
    except ValueError as exc:
        raise RunFailed(str(exc)) from None
    return plant, out


def step_topics(plant: dict) -> tuple[StepTopic, ...]:
    """The per-step topics of a run with ``plant`` (one of PLANTS), declared once in
    ``kac_ros_common.topics.step_topics``: what the recorder records, what its subscriptions
    must be matched with, who may publish each, and when an episode is complete."""
    return _topics.step_topics(_topics.PlantTopics(**plant))


def node_names(plant: dict) -> dict[str, str]:
    """The run's nodes: role -> node name."""
    return {"agent": AGENT_NODE, "plant": plant["node"], "recorder": RECORDER_NODE,
            "orchestrator": ORCHESTRATOR_NODE}


def expected_publishers(steps: tuple[StepTopic, ...], names: dict[str, str]) -> dict[str, list[str]]:
    """Per step topic, the node names that must publish it (its publisher role's node), and
    no other: ``foreign_participants``' ``expected_publishers``."""
    return {t.topic: [names[t.publisher]] for t in steps}


def all_matched(counts: dict[str, int], topics: tuple[str, ...]) -> bool:
    """Whether the recorder's 'matched' reply shows a matched publisher on every topic."""
    return all(counts.get(t, 0) >= 1 for t in topics)


def silent_node(counts: dict, plant: dict, want: int) -> str:
    """Who a stalled episode waits for, from the recorder's counts of the per-step topics:
    the plant publishes a state and /clock per step, the agent a command and a status per
    state it acts on."""
    n = {t.key: counts.get(t.topic, 0) for t in step_topics(plant)}
    states, commands, statuses, clock = n["state"], n["command"], n[STATUS_KEY], n["clock"]
    if states < want and commands >= states:
        return (f"the plant was silent: its last state (step {states - 1}) was answered, no "
                "next state came")
    if commands < states:
        return f"the agent was silent: state {commands} got no command"
    if statuses < states:
        return (f"the agent sent commands but {states - statuses} status(es) fewer than "
                "states (commands repeated for refused states, which carry no decision)")
    if clock < states:
        return f"the plant's /clock is behind its states ({clock} of {states})"
    return "every node published each step: the recorder did not record them all"


def node_env(domain: int) -> dict[str, str]:
    """The environment of a node process on ``domain`` (DDS stays on this machine)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0",
               # three processes share two cores: threaded BLAS only adds contention here
               OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    return env


def recorder_topics(plant: dict, with_status: bool) -> list[str]:
    """The recorder's ``--topic TOPIC=TYPE`` values: ``plant``'s per-step topics, without the
    learner status unless ``with_status`` (a run without a learning agent has none)."""
    return [f"{t.topic}={t.type}" for t in step_topics(plant)
            if with_status or t.key != STATUS_KEY]


def recorder_command(plant: dict, with_status: bool) -> list[str]:
    """``ros2 run kac_tools recorder`` recording ``plant``'s per-step topics (and the agent's
    status)."""
    cmd = [ros2_executable(), "run", "kac_tools", "recorder", "--discover"]
    for topic in recorder_topics(plant, with_status):
        cmd += ["--topic", topic]
    return cmd


def plant_command(plant: dict, params: dict) -> list[str]:
    """``ros2 run`` of ``plant``'s node with ``params`` as ``-p`` overrides."""
    cmd = [ros2_executable(), "run", plant["package"], plant["executable"], "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={ros_value(v)}"]
    return cmd


def agent_command(ros2: str, params_file: Path | None, params: dict) -> list[str]:
    """``ros2 run kac_controller agent`` with ``params_file`` (if it exists) and ``params``
    as ``-p`` overrides."""
    cmd = [ros2, "run", "kac_controller", "agent", "--ros-args"]
    if params_file and Path(params_file).exists():
        cmd += ["--params-file", str(params_file)]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={ros_value(v)}"]
    return cmd


def plant_args(spec: RunSpec) -> dict:
    """The plant node's parameters for ``spec`` before the couplings (``coupled_params``):
    lockstep, started by the orchestrator's reset, ``spec.steps`` per episode."""
    args = {"lockstep": True, "autostart": False, "max_steps": spec.steps, "seed": spec.seed}
    if spec.command_timeout_s is not None:
        args["command_timeout"] = spec.command_timeout_s
    args.update(spec.plant_params)
    return args


def ros2_executable() -> str:
    exe = shutil.which("ros2")
    if exe is None:
        raise RunFailed("no `ros2` on PATH: source scripts/env.sh (or run via scripts/run.sh)")
    return exe


class Child:
    """A node process with its output in a log file (and, for the recorder, a line queue)."""

    def __init__(self, name: str, cmd: list[str], env: dict, log_path: Path, control: bool = False,
                 lease: "DomainLease | None" = None):
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "w")
        self.lines: queue.Queue[str] = queue.Queue()
        self.proc = subprocess.Popen(
            cmd, env=env, text=True, bufsize=1,
            stdin=subprocess.PIPE if control else subprocess.DEVNULL,
            stdout=subprocess.PIPE if control else self._log,
            stderr=self._log if control else subprocess.STDOUT,
            start_new_session=True,  # our Ctrl-C handling decides when children stop
            # nothing outlives the run: the child gets SIGTERM if this process dies (even by
            # SIGKILL), and it holds the domain lock with us until it has ended
            preexec_fn=_die_with_parent, pass_fds=lease.fds() if lease is not None else ())
        if control:
            threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            self.lines.put(line.rstrip("\n"))

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            if self.proc.poll() is not None and self.lines.empty():
                raise RunFailed(f"{self.name} exited with code {self.proc.returncode} "
                                f"(log: {self.log_path}):\n{self.tail()}")
            try:
                line = self.lines.get(timeout=max(0.01, min(0.2, deadline - time.monotonic())))
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise RunFailed(f"{self.name} did not answer '{prefix}' within {timeout:.0f} s")
                continue
            if line.startswith("error"):
                raise RunFailed(f"{self.name}: {line}")
            if line.startswith(prefix):
                return line

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, n: int = 15) -> str:
        self._log.flush()
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()[-n:]
        except OSError:
            return ""
        return "\n".join("    " + line for line in lines)

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> str:
        """Ctrl-C the process group and wait; SIGKILL after ``timeout`` seconds. Returns ''
        when it had exited cleanly or now exits 0, else what went wrong (a node that must be
        killed, or fails while it shuts down, may have lost what it saves then: the agent's
        learner state)."""
        problem = ""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
                problem = f"{self.name} did not stop within {timeout:.0f} s of Ctrl-C and was killed"
            else:
                if self.proc.returncode != 0:
                    problem = f"{self.name} exited with code {self.proc.returncode} while stopping"
        self._log.flush()
        return problem + (f" (log: {self.log_path}):\n{self.tail()}" if problem else "")



def recorded_steps(run_dir: Path, steps: int, state_topic: str) -> int:
    """Control steps done so far by a (possibly still running) run, read from its recorder's
    log: closed bags count ``steps`` each, the open one its recorded states minus step 0."""
    log = Path(run_dir) / "logs" / "recorder.log"
    if not log.exists():
        return 0
    done, current = 0, 0
    text = log.read_text(errors="replace")
    # the recorder may be writing the last line right now: use complete lines only
    for line in text[: text.rfind("\n") + 1].splitlines():
        if line.startswith("closed"):
            done, current = done + 1, 0
        elif line.startswith("progress"):
            current = max(0, recorder_counts(line).get(state_topic, 0) - 1)
    return done * steps + min(current, steps)


def recorder_counts(line: str) -> dict[str, int]:
    """'progress /a=3 /b=4' -> {'/a': 3, '/b': 4}; items that are not TOPIC=COUNT are skipped."""
    out = {}
    for item in line.split()[1:]:
        topic, _, n = item.rpartition("=")
        if n.isdigit():
            out[topic] = int(n)
    return out



def graph_verdict(publishers: dict[str, list[str]], subscribers: dict[str, list[str]],
                  expected: dict[str, list[str]], timed_out: bool) -> str:
    """What to do with a ROS graph snapshot of the run's topics (node names per topic):

    ``"judge"``: the run's own publishers show and every endpoint has its node name: look for
    foreign participants; ``"wait"``: not yet, and there is time left; after the time is up,
    ``"by count"``: endpoints still without node names (on a saturated machine rmw's discovery
    info can lag the endpoints by more than a minute) but each topic has as many publishers as
    expected, which still shows a second run or a rogue publisher: accepted without judging;
    ``"missing"``: the run's own publishers never showed; else ``"judge"`` (an endpoint that
    never got a node name is judged foreign), and so when a publisher the graph names is not
    the run's own, even if the run's own endpoints are still unnamed."""
    named = not any(n.startswith(UNKNOWN_NODE)
                    for v in (*publishers.values(), *subscribers.values()) for n in v)
    present = all(all(w in publishers.get(t, []) for w in want) for t, want in expected.items())
    if named and present:
        return "judge"
    if not timed_out:
        return "wait"
    # a named publisher that is not the run's own is foreign, whatever the others' names
    if any(n not in want and not n.startswith(UNKNOWN_NODE)
           for t, want in expected.items() for n in publishers.get(t, [])):
        return "judge"
    if not named and all(len(publishers.get(t, [])) == len(want) for t, want in expected.items()):
        return "by count"
    return "judge" if present else "missing"


def refusal_is_final(message: str, retry: bool, past_deadline: bool) -> bool:
    """Whether a refused reset fails the run: always without ``retry``, after the deadline,
    or when the node refuses because of a foreign participant; else it is asked again (the
    agent refuses until it is matched with the plant)."""
    return not retry or past_deadline or message.startswith("foreign")


@dataclass
class EpisodeProgress:
    """An episode's recording as the recorder reports it ('progress' lines): the latest
    counts of the per-step ``topics``, and when and at how many states they last grew."""
    topics: tuple[str, ...]
    state_topic: str
    want: int                   # messages per topic of a complete episode (steps + 1)
    since: float                # time.monotonic() of the last growth (or of the start)
    counts: dict = field(default_factory=dict)
    states: int = -1            # states recorded at the last growth (-1: none reported)
    total: int = -1

    def update(self, counts: dict[str, int], now: float) -> None:
        self.counts = counts
        total = sum(counts.get(t, 0) for t in self.topics)
        if total != self.total:
            self.states, self.total, self.since = counts.get(self.state_topic, 0), total, now

    def complete(self) -> bool:
        """Every per-step topic complete, not only the states: the recorder can lag behind on
        one topic, and closing early would put that topic's last messages into the next
        episode's bag."""
        return all(self.counts.get(t, 0) >= self.want for t in self.topics)

    def stalled(self, now: float, timeout_s: float) -> bool:
        return now - self.since > timeout_s


def no_progress_message(progress: EpisodeProgress, episode: int, timeout_s: float,
                        plant: dict, logs: Path) -> str:
    """The failure of an episode whose recording stopped growing for ``timeout_s``."""
    recorded = ", ".join(f"{t} {progress.counts.get(t, 0)}" for t in progress.topics)
    return (f"no progress for {timeout_s:.0f} s in episode {episode} "
            f"(recorded {progress.states} of {progress.want} states; of each per-step "
            f"topic: {recorded}; "
            f"{silent_node(progress.counts, plant, progress.want)}); logs in {logs}")


def episode_meta(spec: RunSpec, episode: int, provenance: dict) -> dict:
    """An episode bag's custom_data: the run's settings, the episode's seed and the plant's
    episode number (the plant counts its episodes from 1, one per reset, and only this run
    resets it: the bag says which episode is the plant's, the analysis needs no vote), and
    ``provenance``."""
    return {"task": spec.task, "controller": spec.controller, "episode": episode,
            "plant_episode": episode + 1,
            "seed": spec.seed + episode, "steps": spec.steps, "run": spec.run_name(),
            "agent_params": json.dumps(spec.agent_params, sort_keys=True),
            "plant_params": json.dumps(spec.plant_params, sort_keys=True),
            **provenance}


def open_line(bag_dir: Path, meta: dict) -> str:
    """The recorder's 'open BAG KEY=VALUE...' command (it splits the line with shlex: JSON
    values hold spaces, so every word is quoted)."""
    return "open " + " ".join([shlex.quote(str(bag_dir))] +
                              [shlex.quote(f"{k}={v}") for k, v in meta.items()])


def closed_fields(line: str) -> dict[str, str]:
    """The recorder's 'closed KEY=VALUE...' reply as a dict (``span_s``, ``first_s``,
    ``last_s``: the episode's stepping time and its first and last message's monotonic time)."""
    return dict(w.split("=", 1) for w in line.split() if "=" in w)


class Run:
    """One orchestrated run, phase by phase (``run`` calls them in this order):

    - ``start()``: the domain lease, the orchestrator's own node, the recorder (until it is
      ready), the plant and the agent;
    - ``await_matched()``: the recorder's subscriptions matched (DDS level) with the plant's
      and the agent's publishers of every per-step topic;
    - per episode ``audit_graph()`` (nothing foreign on the domain) and ``episode(i)`` (one
      bag, recorded until every per-step topic is complete);
    - ``close()``: every process stopped, the domain released; safe after any phase failed.

    Constructing a Run starts nothing: it holds the run's declarations (its plant, per-step
    topics, nodes and the publishers expected on each topic)."""

    def __init__(self, spec: RunSpec, progress: bool = True, on_started=None,
                 step_seconds: list | None = None, step_windows: list | None = None):
        if spec.task not in PLANTS:
            raise RunFailed(f"task {spec.task!r} is not one of {', '.join(PLANTS)}")
        self.spec = spec
        self.plant = PLANTS[spec.task]
        self.topics = tuple(t.topic for t in step_topics(self.plant))
        names = node_names(self.plant)
        self.own = {name: role for role, name in names.items()}   # node name -> role
        self.expected = expected_publishers(step_topics(self.plant), names)
        self.out = Path(spec.out_dir)
        self.logs = self.out / "logs"
        self.params_file = spec.agent_params_file or \
            ROOT / "src" / "kac_controller" / "config" / f"{spec.task}.yaml"
        self.show_progress, self.on_started = progress, on_started
        self.step_seconds, self.step_windows = step_seconds, step_windows
        self.bags: list[Path] = []
        self.lease: DomainLease | None = None
        self.domain: int | None = None
        self.children: list[Child] = []
        self.recorder: Child | None = None
        self.provenance: dict = {}
        self.bar: Progress | None = None
        self.command_timeout_s = 0.0
        self._dds_files: set[str] = set()
        self._dds_pids: list[int] = []
        self._interrupted = threading.Event()
        self._previous_sigint = None
        self._ros = None            # (context, node, executor) of the orchestrator's node
        self._resets: dict = {}     # "plant" / "agent" -> ResetEpisode client
        self._request = None        # ResetEpisode.Request

    # ------------------------------------------------------------------ phases

    def start(self) -> None:
        """Hold the domain, start the orchestrator's node, the recorder (until it is ready),
        the plant and the agent; then ``on_started`` gets their pids."""
        spec = self.spec
        self.logs.mkdir(parents=True, exist_ok=True)
        self.lease = reserve_domain(spec.domain_id)   # RunFailed if another run holds it
        self.domain = self.lease.domain
        env = node_env(self.domain)
        recorder_cmd = recorder_command(self.plant, with_status=True)
        args = plant_args(spec)
        coupled_plant, coupled_agent = coupled_params(spec, self.params_file)
        args.update(coupled_plant)
        plant_cmd = plant_command(self.plant, args)
        agent_args = {"controller": spec.controller, "task": spec.task, "seed": spec.seed,
                      **spec.agent_params, **coupled_agent}
        agent_cmd = agent_command(plant_cmd[0], self.params_file, agent_args)
        # where the run comes from, in every bag's metadata beside the run's own settings
        params_file = self.params_file if Path(self.params_file).exists() else None
        self.provenance = {
            "commit": source_commit(),
            "agent_params_file": str(params_file or ""),
            "effective_params": json.dumps(effective_agent_params(
                spec.controller, spec.task, self.params_file, agent_args), sort_keys=True)}

        import rclpy
        from kac_msgs.srv import ResetEpisode
        from kac_ros_common.lockstep import LockstepSettings
        from rclpy.executors import SingleThreadedExecutor
        self.command_timeout_s = args.get("command_timeout", LockstepSettings().command_timeout)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=self.domain)
        node = rclpy.create_node(ORCHESTRATOR_NODE, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        self._ros = (context, node, executor)
        self._previous_sigint = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, lambda *_: self._interrupted.set())
        signal.signal(signal.SIGTERM, lambda *_: self._interrupted.set())

        self.recorder = Child("recorder", recorder_cmd, env, self.logs / "recorder.log",
                              control=True, lease=self.lease)
        self.children.append(self.recorder)
        self.recorder.expect("ready", 60)
        self.children.append(Child("plant", plant_cmd, env, self.logs / "plant.log",
                                   lease=self.lease))
        self.children.append(Child("agent", agent_cmd, env, self.logs / "agent.log",
                                   lease=self.lease))
        if self.on_started is not None:
            self.on_started({c.name: c.proc.pid for c in self.children})
        self._request = ResetEpisode.Request
        self._resets = {"plant": node.create_client(ResetEpisode, self.plant_reset_service),
                        "agent": node.create_client(ResetEpisode, f"/{AGENT_NODE}/reset")}
        if self.show_progress:
            self.bar = Progress(spec.run_name(), spec.episodes * spec.steps)

    @property
    def plant_reset_service(self) -> str:
        return f"/{self.plant['node']}/reset"

    def await_matched(self, timeout_s: float = 60.0) -> None:
        """Nothing may be lost: the recorder's subscriptions must be matched (DDS level) with
        the plant's and the agent's publishers before the first state of an episode is
        published. (Plant <-> agent need no such wait: the plant republishes an unanswered
        state.) Then every participant exists: their Fast DDS shared-memory files are noted,
        so those of a node that dies without cleaning up (SIGKILL, a crash) are removed at
        the end."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._check_children()
            self.recorder.send("matched")
            counts = recorder_counts(self.recorder.expect("matched", 30))
            if all_matched(counts, self.topics):
                break
            if time.monotonic() > deadline:
                raise RunFailed(f"nodes did not discover each other within {timeout_s:.0f} s "
                                f"(ROS_DOMAIN_ID {self.domain}; recorder matched {counts}); "
                                f"see {self.logs}")
            time.sleep(0.1)
        for c in self.children:
            self._dds_pids.extend(shm.group_pids(c.proc.pid))
        self._dds_files.update(shm.owned_shm(self._dds_pids))

    def audit_graph(self, timeout_s: float = 60.0) -> None:
        """Nothing foreign on the domain: exactly the run's own publishers on its per-step
        topics, no other subscriber, no second node of a name (a second run on the same
        domain). Waits until the graph shows the run's own publishers and names every endpoint
        (a participant's node names arrive a moment after its endpoints), then judges it
        (``graph_verdict``, ``foreign_participants``)."""
        _, node, executor = self._ros
        deadline = time.monotonic() + timeout_s
        while True:
            self._check_children()
            executor.spin_once(timeout_sec=0.05)
            pubs = {t: [i.node_name for i in node.get_publishers_info_by_topic(t)]
                    for t in self.expected}
            subs = {t: [i.node_name for i in node.get_subscriptions_info_by_topic(t)]
                    for t in self.expected}
            verdict = graph_verdict(pubs, subs, self.expected, time.monotonic() > deadline)
            if verdict == "wait":
                continue
            if verdict == "by count":
                return
            if verdict == "missing":
                raise RunFailed(f"the run's own publishers did not show in the ROS graph "
                                f"within {timeout_s:.0f} s (ROS_DOMAIN_ID {self.domain}: {pubs})")
            break
        nodes = [name for name, _ in node.get_node_names_and_namespaces()]
        problems = foreign_participants(nodes, pubs, subs, self.own, self.expected)
        if problems:
            raise RunFailed(f"refusing to start an episode: foreign participants on "
                            f"ROS_DOMAIN_ID {self.domain}: " + "; ".join(problems))

    def episode(self, episode: int) -> Path:
        """Record episode ``episode`` (0-based) into OUT/episode_NNN: open the bag, reset the
        agent (a fresh learner) and then the plant (same seed), wait until the recorder has
        T+1 messages of every per-step topic (RunFailed after ``step_timeout_s`` without
        progress), close the bag. Returns the bag's directory."""
        spec = self.spec
        seed = spec.seed + episode
        bag_dir = self.out / f"episode_{episode:03d}"
        if bag_dir.exists():
            shutil.rmtree(bag_dir)
        self.recorder.send(open_line(bag_dir, episode_meta(spec, episode, self.provenance)))
        self.recorder.expect("opened", 30)
        self._reset("agent", seed, retry=True)
        if episode == 0:
            time.sleep(0.3)  # matched on one side may precede the other side by a moment
        started = self._reset("plant", seed).episode
        if started != episode + 1:
            raise RunFailed(f"the plant started its episode {started}, not {episode + 1}: "
                            "something else reset it (another run on this domain?)")
        state_topic = self.plant["state_topic"]
        progress = EpisodeProgress(self.topics, state_topic, spec.steps + 1, time.monotonic())
        executor = self._ros[2]
        while True:
            self._check_children()
            try:
                line = self.recorder.lines.get(timeout=0.2)
            except queue.Empty:
                line = ""
            if line.startswith("error"):
                raise RunFailed(f"recorder: {line}")
            if line.startswith("progress"):
                progress.update(recorder_counts(line), time.monotonic())
                if self.bar:
                    states = progress.counts.get(state_topic, 0)
                    self.bar.update(episode, spec.episodes, states,
                                    episode * spec.steps + max(0, states - 1))
                if progress.complete():
                    break
            if progress.stalled(time.monotonic(), spec.step_timeout_s):
                raise RunFailed(no_progress_message(progress, episode, spec.step_timeout_s,
                                                    self.plant, self.logs))
            executor.spin_once(timeout_sec=0)
        self.recorder.send("close")
        fields = closed_fields(self.recorder.expect("closed", 60))
        if self.step_seconds is not None:
            self.step_seconds.append(float(fields.get("span_s", "nan")))
        if self.step_windows is not None:
            self.step_windows.append((float(fields.get("first_s", "nan")),
                                      float(fields.get("last_s", "nan"))))
        self.bags.append(bag_dir)
        return bag_dir

    def failure(self, message: str) -> str:
        """``message`` of a failed phase, with what the last open bag says about the plant's
        fail-safe once the recorder runs (``_with_fail_safe_note``)."""
        if self.recorder is None:
            return message
        return _with_fail_safe_note(message, self.recorder, self.out, self.spec.steps)

    def close(self) -> list[str]:
        """Stop every process (the recorder first: it closes its bag; then agent and plant get
        Ctrl-C and ``STOP_TIMEOUT_S``), remove the shared-memory files dead nodes left, shut the
        orchestrator's node down and release the domain. Returns what went wrong while
        stopping (a node that had to be killed or exited non-zero), empty if nothing."""
        if self.recorder is not None and self.recorder.alive():
            try:
                self.recorder.send("quit")
                self.recorder.proc.wait(15)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                pass
        problems = [problem for c in reversed(self.children) if (problem := c.stop())]
        self.children = []
        shm.wait_released(self._dds_pids, 5.0)
        shm.remove_unused(self._dds_files)
        if self._ros is not None:
            import rclpy
            context, node, executor = self._ros
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            self._ros = None
        if self.lease is not None:
            self.lease.release()
        if self._previous_sigint is not None:
            signal.signal(signal.SIGINT, self._previous_sigint)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            self._previous_sigint = None
        return problems

    # ------------------------------------------------------------------ helpers

    def _check_children(self) -> None:
        """RunFailed naming the first node that exited (KeyboardInterrupt after Ctrl-C). When
        the agent died and the plant runs, the plant's fail-safe is recorded first."""
        if self._interrupted.is_set():
            raise KeyboardInterrupt
        by_name = {c.name: c for c in self.children}
        for c in self.children:
            if not c.alive():
                plant = by_name.get("plant")
                if c.name == "agent" and plant is not None and plant.alive():
                    # let the plant show what it does without commands (its fail-safe)
                    # and the recorder record it before everything is stopped
                    _await_fail_safe_recorded(plant, self.recorder, self.plant["state_topic"],
                                              self.command_timeout_s + 30.0)
                raise RunFailed(f"{c.name} exited with code {c.proc.returncode} "
                                f"(log: {c.log_path}):\n{c.tail()}")

    def _reset(self, who: str, seed: int, retry: bool = False, timeout_s: float = 60.0):
        """Reset ``who`` ("plant" or "agent") with ``seed``; returns the reply. A request (or
        its reply) sent right after discovery can be lost: it is sent again every
        RESET_RESEND_S (the plants answer a repeated reset without resetting twice); a
        refused reset is asked again with ``retry`` (``refusal_is_final``)."""
        client, executor = self._resets[who], self._ros[2]
        deadline = time.monotonic() + timeout_s
        while not client.wait_for_service(timeout_sec=0.2):
            self._check_children()
            if time.monotonic() > deadline:
                raise RunFailed(f"{who} service {client.srv_name} not available after "
                                f"{timeout_s:.0f} s")
        while True:
            futures = [client.call_async(self._request(seed=seed))]
            sent = time.monotonic()
            while not any(f.done() for f in futures):
                self._check_children()
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() > deadline:
                    raise RunFailed(f"{who} reset did not answer within {timeout_s:.0f} s "
                                    f"({len(futures)} requests)")
                if time.monotonic() - sent > RESET_RESEND_S:
                    futures.append(client.call_async(self._request(seed=seed)))
                    sent = time.monotonic()
            reply = next(f for f in futures if f.done()).result()
            if reply.success:
                return reply
            if refusal_is_final(reply.message, retry, time.monotonic() > deadline):
                raise RunFailed(f"{who} refused the reset: {reply.message}")
            time.sleep(0.1)  # e.g. the agent is not matched with the plant yet


def run(spec: RunSpec, progress: bool = True, on_started=None,
        step_seconds: list | None = None, step_windows: list | None = None) -> list[Path]:
    """Run ``spec``; returns the bag directories (one per episode). Raises RunFailed.

    ``on_started(pids)`` is called with {"recorder": pid, "plant": pid, "agent": pid} once all
    processes run (tests use it to kill a node on purpose). ``step_seconds``, if given, gets
    each episode's stepping time [s]: wall time from its first to its last recorded per-step
    message; ``step_windows`` gets the same as (first, last) ``time.monotonic()`` pairs, which
    other processes on the machine can compare with their own clock readings."""
    the_run = Run(spec, progress, on_started, step_seconds, step_windows)
    try:
        the_run.start()
        the_run.await_matched()
        for episode in range(spec.episodes):
            the_run.audit_graph()
            the_run.episode(episode)
        if the_run.bar:
            the_run.bar.finish()
    except RunFailed as exc:
        raise RunFailed(the_run.failure(str(exc))) from None
    finally:
        stop_problems = the_run.close()
    if stop_problems:   # the episodes were recorded, but not what the nodes save at the end
        raise RunFailed("; ".join(stop_problems))
    return the_run.bags


FAIL_SAFE_LOGGED = re.compile(r"no valid command for .* s at step (\d+):")


def _await_fail_safe_recorded(plant: Child, recorder: Child, state_topic: str,
                              timeout_s: float) -> bool:
    """After the agent died: wait until the plant has logged its fail-safe at step N and the
    recorder has received the fail-safe state that follows (states 0..N+1), or ``timeout_s``
    passes, or the plant or recorder exits. Returns whether it was recorded."""
    deadline = time.monotonic() + timeout_s
    first_fail_safe = None
    while time.monotonic() < deadline and plant.alive() and recorder.alive():
        if first_fail_safe is None:
            found = FAIL_SAFE_LOGGED.search(plant.log_path.read_text(errors="replace"))
            first_fail_safe = int(found.group(1)) + 1 if found else None
        try:
            line = recorder.lines.get(timeout=0.2)
        except queue.Empty:
            continue
        if (first_fail_safe is not None and line.startswith("progress")
                and recorder_counts(line).get(state_topic, 0) > first_fail_safe):
            return True
    return False


def _with_fail_safe_note(message: str, recorder, out: Path, steps: int | None = None) -> str:
    """Add what the last open bag says about the plant's fail-safe (it is closed by now), and,
    if the recorder could not close it, how many steps it saved (the bag is then recovered
    into a finished file, see ``kac_tools.bags.bag.recover_bag``)."""
    if recorder is not None and recorder.alive():
        try:
            recorder.send("close")
            recorder.expect("closed", 30)
        except RunFailed:
            pass
    bags = sorted(out.glob("episode_*"))
    if not bags:
        return message
    try:
        from kac_tools.bags.bag import iter_bag, recover_bag
        first_fail_safe, last_step = None, None
        status: dict = {}
        saved: set = set()
        for m in iter_bag(bags[-1], status=status):
            if m.topic.endswith("/state"):
                saved.add(m.message.step)
                last_step = m.message.step
                if m.message.fail_safe and first_fail_safe is None:
                    first_fail_safe = m.message.step
        if first_fail_safe is not None:
            message += (f"\nplant fail-safe engaged at step {first_fail_safe} of {bags[-1].name} "
                        f"(last recorded step {last_step}); bag: {bags[-1]}")
        elif last_step is not None:
            message += f"\nlast recorded plant step {last_step} in {bags[-1]}"
        if status.get("truncated") or status.get("damaged"):
            report = recover_bag(bags[-1])
            of = f" of {steps + 1}" if steps is not None else ""
            message += (f"\n{bags[-1]}: truncated (the recorder did not close it): {len(saved)}"
                        f"{of} steps saved; recovered into a finished MCAP file "
                        f"({report['messages']} messages; original kept as .mcap.orig)")
    except Exception as exc:  # noqa: BLE001 - the note is a courtesy; never mask the failure
        message += f"\n(could not read {bags[-1]}: {exc})"
    return message
