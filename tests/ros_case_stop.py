"""The stop of a tunnel ROS case (``kac_tools.experiments.tunnel_trials.ros_case``, as experiment_tunnel.py
runs it) on a local Ray, as a function for tests/test_sweep.py and as a script that runs it
with SIGINT ignored, the way a driver started in the background by a shell (a CI runner,
``cmd &``) has it.

    python tests/ros_case_stop.py TMP_DIR [--ignore-sigint]   # prints "sigint" or "killed"
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

# A stand-in for run_experiment.py: its pid file appears (written, then renamed) only inside
# the try, so a SIGINT sent once the file exists always meets the handler.
CHILD = ("import os, sys, time\nprint('case', sys.argv[1], flush=True)\n"
         "try:\n    open(sys.argv[2] + '.tmp', 'w').write(str(os.getpid()))\n"
         "    os.replace(sys.argv[2] + '.tmp', sys.argv[2])\n"
         "    time.sleep(float(sys.argv[3]))\n"
         "except KeyboardInterrupt:\n    open(sys.argv[2] + '.sigint', 'w').write('')\n"
         "    raise\n"
         "sys.exit(int(sys.argv[1]))")


def case(tmp: Path, code: int, seconds: float) -> tuple[list[str], str]:
    """The arguments of ``ros_case`` for a stand-in child exiting with ``code`` after
    ``seconds``."""
    return ([sys.executable, "-c", CHILD, str(code), str(tmp / f"pid_{code}"), str(seconds)],
            str(tmp / f"case_{code}.log"))


def stop_a_running_case(tmp: Path) -> str:
    """Start a quick and a 600 s case, stop the sweep once the long one's child runs; "sigint"
    if that child was stopped with SIGINT, "killed" if it ended otherwise. Raises if the child
    does not start within 60 s or still runs 30 s after the stop."""
    from kac_tools.runs import sweep
    from kac_tools.experiments.tunnel_trials import ros_case
    trials = sweep.run(ros_case, [case(tmp, 0, 0), case(tmp, 7, 600)], jobs=2, stop_s=30)
    if next(trials) != (0, 0):
        raise AssertionError("the quick case did not finish first with exit code 0")
    pid_file = tmp / "pid_7"
    deadline = time.monotonic() + 60
    while not pid_file.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    if not pid_file.exists():
        raise AssertionError("the long case's child did not start within 60 s")
    pid = int(pid_file.read_text())
    trials.close()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        os.kill(pid, signal.SIGKILL)
        raise AssertionError("the long case's child still runs 30 s after the sweep stopped")
    return "sigint" if (tmp / "pid_7.sigint").exists() else "killed"


if __name__ == "__main__":
    if "--ignore-sigint" in sys.argv:
        signal.signal(signal.SIGINT, signal.SIG_IGN)     # before Ray starts: it inherits this
    from kac_tools.runs import sweep
    try:
        print(stop_a_running_case(Path(sys.argv[1])))
    finally:
        sweep.shutdown()
