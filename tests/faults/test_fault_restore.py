"""Fault injection, restoring a learner: every unreadable state file is one line naming the file
and the parameter, and a missing file with restore_state: true is an error (a real agent
process for each; the pure check for each kind of damage)."""
import os
import signal
import subprocess
import zipfile

import numpy as np
import pytest

from kac_controller import factory
from kac_controller.checks import RestoreError, restore_learner
from kac_controller.interface import Observation
from kac_controller.persistence import save_controller_state


def _defaults(kind="kernel_ac_main"):
    return {s.name: s.default for s in factory.parameter_specs(kind, "tunnel")}


def _learner(kind="kernel_ac_main"):
    c = factory.make_controller(kind, "tunnel", _defaults(kind), seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        c.act(Observation(rng.random(2)))
        c.observe(-rng.random(), Observation(rng.random(2)))
    return c


def _good_file(tmp_path):
    path = tmp_path / "learner.npz"
    save_controller_state(_learner(), path)
    return path


def _damage(kind, path):
    """Damage a good state file in one of the ways the issue tried."""
    data = path.read_bytes()
    if kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(np.random.default_rng(1).bytes(4096))
    elif kind == "crc":
        # flip bytes in the payload of the largest member (its numbers, not its .npy
        # header): only the zip CRC tells the values are wrong
        with zipfile.ZipFile(path) as z:
            info = max(z.infolist(), key=lambda i: i.file_size)
        b = bytearray(data)
        o = info.header_offset
        name_len, extra_len = int.from_bytes(b[o + 26:o + 28], "little"), int.from_bytes(b[o + 28:o + 30], "little")
        start = o + 30 + name_len + extra_len + info.compress_size // 2
        for i in range(start, start + 8):
            b[i] ^= 0xFF
        path.write_bytes(bytes(b))
    elif kind == "missing":
        path.unlink()
    elif kind == "other_controller":
        save_controller_state(_learner("nac_rls"), path)
    return path


KINDS = ["truncated", "empty", "random", "crc", "missing", "other_controller"]


@pytest.mark.parametrize("kind", KINDS)
def test_unreadable_state_file_is_one_line_naming_file_and_parameter(tmp_path, kind):
    path = _damage(kind, _good_file(tmp_path))
    with pytest.raises(RestoreError) as err:
        restore_learner(factory.make_controller("kernel_ac_main", "tunnel", _defaults(), seed=1), path)
    text = str(err.value)
    assert "\n" not in text
    assert str(path) in text and "state_file" in text
    assert "pickled" not in text            # numpy's misleading allow_pickle hint is not passed on


def test_good_state_file_restores(tmp_path):
    path = _good_file(tmp_path)
    fresh = factory.make_controller("kernel_ac_main", "tunnel", _defaults(), seed=1)
    restore_learner(fresh, path)
    assert np.array_equal(fresh.theta_, _learner().theta_)


@pytest.mark.ros
@pytest.mark.parametrize("kind", ["truncated", "random", "crc", "missing"])
def test_agent_process_refuses_to_start_on_an_unreadable_state_file(tmp_path, kind):
    from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env
    require_ros()
    path = _damage(kind, _good_file(tmp_path))
    before = path.read_bytes() if path.exists() else None
    cmd = ros2_command() + ["run", "kac_controller", "agent", "--ros-args",
                            "-p", f"state_file:={path}", "-p", "restore_state:=true"]
    # its own process group: an agent that wrongly starts is stopped with its `ros2` wrapper
    proc = subprocess.Popen(cmd, env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
    out = stdout + stderr
    assert proc.returncode == 1, out
    assert "Traceback" not in out, out
    lines = [line for line in out.splitlines() if "state_file" in line]
    assert len(lines) == 1 and str(path) in lines[0], out
    # nothing was written over the file (a fresh learner saved on shutdown would have)
    assert (path.read_bytes() if path.exists() else None) == before


def test_save_is_atomic_a_failed_save_leaves_the_old_file(tmp_path, monkeypatch):
    """A crash while saving never leaves a half file: the data goes to a temporary file that
    is renamed over the target only when complete."""
    path = _good_file(tmp_path)
    before = path.read_bytes()

    def crash(file, **arrays):
        with open(file, "wb") as fh:
            fh.write(b"PK\x03\x04 half")
        raise OSError("disk full (injected)")
    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(OSError):
        save_controller_state(_learner(), path)
    assert path.read_bytes() == before
    restore_learner(factory.make_controller("kernel_ac_main", "tunnel", _defaults(), seed=1), path)
    assert [p.name for p in tmp_path.iterdir() if p.name != path.name] in ([], [path.name + ".tmp.npz"])
    assert os.path.getsize(path) == len(before)


@pytest.mark.ros
def test_a_fresh_agent_keeps_an_existing_state_file_as_a_numbered_backup(tmp_path):
    """state_file given, restore_state false: the agent says at start that it keeps the
    existing file, and on shutdown the learned state is FILE.1, byte for byte, beside the
    fresh learner's FILE."""
    from ros_helpers import new_domain_id, read_until, require_ros, ros2_command, ros_env, stop
    require_ros()
    path = _good_file(tmp_path)
    (tmp_path / f"{path.name}.1").write_bytes(b"an older backup")     # taken: the next is .2
    learned = path.read_bytes()
    cmd = ros2_command() + ["run", "kac_controller", "agent", "--ros-args",
                            "-p", f"state_file:={path}"]
    proc = subprocess.Popen(cmd, env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    said = read_until(proc, "kernel_ac_main on tunnel", 60)
    assert f"kept as {path}.2" in said, said
    stop(proc)
    assert (tmp_path / f"{path.name}.2").read_bytes() == learned
    assert (tmp_path / f"{path.name}.1").read_bytes() == b"an older backup"
    assert path.exists() and path.read_bytes() != learned


@pytest.mark.ros
@pytest.mark.parametrize("node, parameter, value", [
    ("agent", "command_topic", "bad topic name"), ("tunnel_sim", "state_topic", "bad topic name"),
    ("agent", "status_topic", "bad//topic"),          # valid characters, invalid once expanded
    ("crawler_sim", "command_topic", "~bad")])
def test_a_bad_topic_name_is_refused_in_one_line_naming_the_parameter(node, parameter, value):
    from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env
    require_ros()
    package = "kac_controller" if node == "agent" else node
    cmd = ros2_command() + ["run", package, node, "--ros-args", "-p", f"{parameter}:={value}"]
    done = subprocess.run(cmd, env=ros_env(new_domain_id()), capture_output=True, text=True,
                          timeout=120)
    out = done.stdout + done.stderr
    assert done.returncode == 1 and "Traceback" not in out, out
    lines = [line for line in out.splitlines() if parameter in line]
    assert len(lines) == 1 and f"{value!r} is not a valid topic name" in lines[0], out


@pytest.mark.ros
@pytest.mark.parametrize("node", ["agent", "gym_sim"])
def test_ros_arguments_rcl_cannot_parse_are_refused_in_one_line(node):
    from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env
    require_ros()
    package = "kac_controller" if node == "agent" else node
    cmd = ros2_command() + ["run", package, node, "--ros-args", "-p", "env_kwargs:={bad"]
    done = subprocess.run(cmd, env=ros_env(new_domain_id()), capture_output=True, text=True,
                          timeout=120)
    out = done.stdout + done.stderr
    assert done.returncode == 1 and "Traceback" not in out, out
    assert "the ROS arguments were refused" in out and "env_kwargs:={bad" in out, out
