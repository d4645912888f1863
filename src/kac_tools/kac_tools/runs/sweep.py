"""Sweeps: independent trials on Ray, locally or on a cluster.

    from kac_tools.runs import sweep
    for index, result in sweep.run(trial_fn, [args0, args1, ...], jobs=2):
        ...                                    # results as they complete

The sweep scripts run their trials through :func:`run`: compare_sb3.py, experiment_crawler.py,
experiment_tunnel.py (ROS cases and in-process studies), tune_learners.py, experiment_pareto.py,
tunnel_limit.py, diagnose_crawler.py and benchmark_gym.py, each with the options of
:func:`add_arguments`. By default it starts a local Ray in this process with ``jobs`` CPUs, so
nothing changes for a user on one machine; ``address="auto"`` or ``"HOST:PORT"`` (the scripts' ``--ray-address``)
runs the same trials on a running Ray cluster. ``jobs=1`` without an address runs the trials
in this process, in order, without Ray (debugging, and the reference the tests compare Ray
against). The scripts keep their caches (kac_tools.runs.trials), resume and progress display
(kac_tools.runs.progress) on the machine that runs them: a trial returns its result, and the script
stores it.

Workers import the project from the same paths as this process: ``src/*`` goes into their
``PYTHONPATH``. A trial function lives in a kac_tools module (kac_tools.experiments.crawler_trials,
tunnel_trials, tuning, benchmark, ...) or in the running script itself (sent by value), never
in another script. On a cluster every node needs the repository at the same path and its
``.venv`` (README, "Sweeps on a Ray cluster").

Ray is kept on this machine unless asked otherwise: a local Ray binds to 127.0.0.1, and usage
statistics (which Ray would send out) are off.
"""
from __future__ import annotations

import os
import sys
from typing import Any, Callable, Iterable, Iterator, Sequence

from kac_tools.paths import ROOT

PROJECT_PATHS = [ROOT / "src" / p for p in ("kac_controller", "tunnel_sim", "crawler_sim",
                                            "gym_sim", "kac_ros_common", "kac_tools")]
START_ATTEMPTS = 3   # local Ray starts tried before a sweep gives up (see init_ray)


def seeds_arg(text: str) -> list[int]:
    """A seed list on the command line: "1-10", "101-103,7" -> [1, ..., 10], [101, 102, 103, 7]."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def add_arguments(parser) -> None:
    """The sweep options every sweep script takes."""
    parser.add_argument("--jobs", type=int, default=2,
                        help="trials at a time on a local Ray (1: in this process, no Ray)")
    parser.add_argument("--ray-address", default=None, metavar="auto|HOST:PORT",
                        help="run the trials on this Ray cluster instead of a local Ray")


def init_ray(jobs: int, address: str | None):
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None:
        # single-node mode: every Ray process binds to the loopback address (Ray's own switch
        # for it, read when ray is imported; by default Ray binds to the machine's address)
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray
    if ray.is_initialized():
        return ray
    paths = [str(p) for p in PROJECT_PATHS]
    paths += [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p not in paths]
    env_vars = {"PYTHONPATH": os.pathsep.join(paths), "OPENBLAS_NUM_THREADS": "1",
                "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for name in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):   # the machine's BLAS settings
        if name in os.environ:
            env_vars[name] = os.environ[name]
    kwargs: dict[str, Any] = dict(runtime_env={"env_vars": env_vars}, log_to_driver=True,
                                  include_dashboard=False)
    if address is None:
        # "local": always a new Ray of our own, never a cluster that `ray start` runs on this
        # machine (or left its address behind), nor one that RAY_ADDRESS names
        kwargs.update(address="local", num_cpus=jobs)
    else:
        kwargs.update(address=address)
    for attempt in range(1, START_ATTEMPTS + 1):
        try:
            ray.init(**kwargs)
            return ray
        except Exception as exc:  # noqa: BLE001 - Ray raises a bare Exception for this
            # Ray gives its raylet a fixed 30 s to register; on a machine loaded far beyond
            # its cores that is not always enough, and a second start usually is
            if "timed out during startup" not in str(exc) or attempt == START_ATTEMPTS:
                raise
            ray.shutdown()
            print(f"sweep: Ray did not start ({exc}); starting it again "
                  f"({attempt + 1}/{START_ATTEMPTS})", file=sys.stderr, flush=True)
    raise AssertionError("unreachable")


class TrialFailed(RuntimeError):
    """A trial that raised: its index, its arguments and the exception (the worker's, when it
    ran on Ray). :func:`run` raises it, or yields it as the trial's result with
    ``errors="return"``."""

    def __init__(self, index: int, args: tuple, cause: BaseException | str):
        super().__init__(index, args, cause)
        self.index, self.args_, self.cause = index, args, cause

    def __str__(self) -> str:
        return f"trial {self.index} {self.args_!r} failed: {self.cause!r}"


def run(fn: Callable, arg_tuples: Sequence[tuple], jobs: int = 2, address: str | None = None,
        *, errors: str = "raise", tick: Callable[[], None] | None = None, tick_s: float = 5.0,
        stop_s: float = 10.0) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*args)`` for each tuple of ``arg_tuples``; yield ``(index, result)`` as the
    trials complete (in order when serial).

    ``errors``: "raise" (a trial that raises re-raises here; on Ray as :class:`TrialFailed`,
    naming it, and the other trials are stopped) or "return" (its result is the
    :class:`TrialFailed`, and the sweep goes on). ``tick()``, if given, is called every
    ``tick_s`` seconds while no trial completes (a progress display that reads files the trials
    write); when serial, from a second thread while a trial runs, never while this generator's
    caller runs. Stopping early (an exception in the caller, Ctrl-C, a failed trial) cancels the
    trials still on Ray: running ones get a KeyboardInterrupt and ``stop_s`` seconds to clean up
    (stop their child processes) before their workers are killed."""
    if errors not in ("raise", "return"):
        raise ValueError(f"errors={errors!r}: 'raise' or 'return'")
    arg_tuples = list(arg_tuples)
    if not arg_tuples:
        return
    if jobs <= 1 and address is None:
        yield from _run_serial(fn, arg_tuples, errors, tick, tick_s)
        return
    ray = init_ray(jobs, address)
    remote = ray.remote(num_cpus=1, max_retries=0)(_trial)
    pending = {remote.remote(fn, *args): i for i, args in enumerate(arg_tuples)}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1,
                               timeout=tick_s if tick is not None else None)
            if not done:
                tick()
                continue
            i = pending.pop(done[0])
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayError as exc:
                failed = TrialFailed(i, arg_tuples[i], getattr(exc, "cause", None) or exc)
                if errors == "raise":
                    raise failed from exc
                result = failed
            yield i, result
    finally:
        _cancel(ray, list(pending), stop_s)


def _trial(fn: Callable, *args):
    """``fn(*args)`` on a Ray worker, with SIGINT deliverable. Two things can keep SIGINT from
    the trial and the processes it starts, and both are undone for the trial's duration:

    - Ray starts its processes with SIGINT blocked, and a blocked signal stays blocked in every
      process a trial starts: a ROS run's nodes would then ignore the SIGINT that stops them.
    - A driver started in the background by a shell (``cmd &`` in a script, a CI runner) has
      SIGINT ignored, and Ray's processes inherit that. Ray's interrupt of a running task (the
      KeyboardInterrupt of a stop) is then a no-op (``_thread.interrupt_main`` does nothing
      for an ignored signal), and the trial's children inherit the ignored SIGINT across exec,
      so a stop ends in killing the worker and them. A handler instead (Python's own) is reset
      to the default in every child.
    """
    import signal
    old_mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return fn(*args)
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def _run_serial(fn, arg_tuples, errors, tick, tick_s):
    import threading
    for i, args in enumerate(arg_tuples):
        stop = threading.Event()
        ticker = None
        if tick is not None:
            def ticking():
                while not stop.wait(tick_s):
                    tick()
            ticker = threading.Thread(target=ticking, daemon=True)
            ticker.start()
        try:
            result = fn(*args)
        except Exception as exc:
            if errors == "raise":
                raise
            result = TrialFailed(i, args, exc)
        finally:
            stop.set()
            if ticker is not None:
                ticker.join()
        yield i, result


def _cancel(ray, refs: list, stop_s: float) -> None:
    """Cancel ``refs``: a KeyboardInterrupt in the running ones, then, after ``stop_s``
    seconds, kill the workers of those still running."""
    if not refs or not ray.is_initialized():
        return
    for ref in refs:
        ray.cancel(ref, force=False)
    _, running = ray.wait(refs, num_returns=len(refs), timeout=stop_s)
    for ref in running:
        ray.cancel(ref, force=True)


def shutdown() -> None:
    """Stop the local Ray this process started (a no-op without one)."""
    if "ray" in sys.modules:
        import ray
        if ray.is_initialized():
            ray.shutdown()


def run_all(fn: Callable, arg_tuples: Iterable[tuple], jobs: int = 2,
            address: str | None = None, **options) -> list:
    """:func:`run` (``options``: its keyword options), results in the order of ``arg_tuples``."""
    arg_tuples = list(arg_tuples)
    out: list = [None] * len(arg_tuples)
    for i, result in run(fn, arg_tuples, jobs, address, **options):
        out[i] = result
    return out


def episode_metrics(task: str, kind: str, steps: int, seed: int, values: dict | None = None,
                    plant_values: dict | None = None) -> dict:
    """A ready-made trial: one in-process episode (``kac_tools.runs.inprocess.run_episode``) and its
    metrics (Table 1's for the tunnel over the last 500 steps, the speed for the crawler)."""
    from kac_tools import tasks
    from kac_tools.runs.inprocess import run_episode
    analysis = tasks.get(task).analysis
    ep = run_episode(task, kind, steps, seed=seed, values=values,
                     plant_config=tasks.plant_config(task, plant_values) if plant_values else None)
    return analysis.summary(ep, min(analysis.window, steps))
