"""Nothing outlives its run: an orchestrator killed with SIGKILL takes its plant, agent and
recorder with it, the domain stays locked until the last of them is gone, and a domain held
by live processes is refused naming them (pid and command)."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ros_helpers import ROOT, new_domain_id, require_ros, ros_env, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]
require_ros()

from kac_tools.runs.orchestrate import RunFailed, reserve_domain  # noqa: E402

def _processes_on(domain: int) -> list[tuple[int, str]]:
    """(pid, command) of every live process whose environment has ROS_DOMAIN_ID=domain."""
    out = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            env = (proc / "environ").read_bytes().split(b"\0")
            if f"ROS_DOMAIN_ID={domain}".encode() in env:
                state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
                if state != "Z":
                    out.append((int(proc.name), (proc / "cmdline").read_bytes()
                                .replace(b"\0", b" ").decode()))
        except OSError:
            continue
    return out


def _free(domain: int, lock) -> bool:
    try:
        reserve_domain(domain, lock_dir=lock).release()
        return True
    except RunFailed:
        return False


def test_a_killed_orchestrator_leaves_no_node_behind_and_frees_the_domain_last(tmp_path):
    DOMAIN = new_domain_id()
    lock = tmp_path / "locks"
    env = ros_env(DOMAIN, KAC_DOMAIN_LOCK_DIR=str(lock))
    run = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "run_experiment.py"),
                            "--controller", "fixed", "--steps", "100000", "--domain-id",
                            str(DOMAIN), "--out", str(tmp_path / "out"), "--no-summary"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        # stepping: the plant's log says an episode started
        log = tmp_path / "out" / "tunnel_fixed" / "logs" / "plant.log"
        wait_for(lambda: log.exists() and "episode 1 started" in log.read_text(), 120,
                 what="the run's first episode")
        nodes = [p for p in _processes_on(DOMAIN) if p[0] != run.pid]
        agent = [pid for pid, c in nodes if "lib/kac_controller/agent" in c]
        assert any("tunnel_sim" in c for _, c in nodes) and len(agent) == 1, nodes
        # a frozen agent cannot end yet: while it lives, the domain must stay locked
        os.kill(agent[0], signal.SIGSTOP)
        run.kill()                                   # SIGKILL: no cleanup code runs
        run.wait(30)
        with pytest.raises(RunFailed, match=rf"ROS_DOMAIN_ID {DOMAIN} is in use .*held by pid"):
            reserve_domain(DOMAIN, lock_dir=lock)
        os.kill(agent[0], signal.SIGCONT)
        # every node ends by itself, bounded, and then the domain is free
        wait_for(lambda: not _processes_on(DOMAIN), 60, what="the run's nodes to end")
        # the last holder's exit releases the lock (it may still be on its way out when its
        # environment can no longer be read): then the domain is free
        wait_for(lambda: _free(DOMAIN, lock), 30, what="the domain's lock to be released")
    finally:
        if run.poll() is None:
            run.kill()
        for pid, _ in _processes_on(DOMAIN):
            os.kill(pid, signal.SIGKILL)


def test_a_domain_held_by_live_processes_is_refused_naming_them(tmp_path):
    """A process that inherited the lock (a node of a run whose orchestrator is gone) keeps
    the domain: a new run is refused with its pid and command."""
    DOMAIN = new_domain_id()
    holder = subprocess.Popen([sys.executable, "-c", f"""
import subprocess, sys, os
sys.path.insert(0, {str(ROOT / 'src' / 'kac_tools')!r})
from kac_tools.runs.orchestrate import reserve_domain
from pathlib import Path
lease = reserve_domain({DOMAIN}, lock_dir=Path({str(tmp_path)!r}))
child = subprocess.Popen(["sleep", "120"], pass_fds=lease.fds())
print(child.pid, flush=True)
os._exit(0)
"""], stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT / "src" / "kac_ros_common")))
    sleeper = int(holder.stdout.readline())
    holder.wait(30)
    try:
        with pytest.raises(RunFailed, match=rf"held by pid {sleeper} \(sleep 120\)"):
            reserve_domain(DOMAIN, lock_dir=tmp_path)
    finally:
        os.kill(sleeper, signal.SIGKILL)
    wait_for(lambda: not Path(f"/proc/{sleeper}").exists() or
             (Path(f"/proc/{sleeper}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"),
             30, what="the sleeper to end")
