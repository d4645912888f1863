"""Issue 4: the tunnel_sim node over real DDS (separate processes, own ROS_DOMAIN_ID each).

Run through scripts/test.sh (it sources the built workspace); every process gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID from tests/ros_helpers.py.
"""
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env, spawn, stop, wait_for

pytestmark = pytest.mark.ros

require_ros()

import rclpy  # noqa: E402
import rclpy.executors  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from kac_msgs.msg import JetFanCommand, TunnelState  # noqa: E402

from tunnel_sim import TunnelConfig, TunnelPlant  # noqa: E402

HERE = Path(__file__).resolve().parent
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def sim_cmd(*params: str, params_file: str | None = None) -> list:
    args = []
    if params_file:
        args += ["--params-file", params_file]
    for p in params:
        args += ["-p", p]
    return ros2_command() + ["run", "tunnel_sim", "tunnel_sim", "--ros-args", *args]


def run_commander(domain, out, *args, timeout=180):
    """Run tunnel_commander.py to its end. It bounds its own waits (--timeout, 120 s) and says
    on a failure what it was waiting for; ``timeout`` only catches a hung process."""
    cmd = spawn([sys.executable, str(HERE / "tunnel_commander.py"), "--out", str(out), *args],
                domain)
    try:
        cmd.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        cmd.kill()
        cmd.wait()
        pytest.fail(f"tunnel_commander hung for {timeout} s: {cmd.stdout.read()}")
    text = cmd.stdout.read()
    assert cmd.returncode == 0, f"tunnel_commander exited {cmd.returncode}:\n{text}"
    return json.loads(Path(out).read_text())


@pytest.mark.parametrize("executor", ["events", "single_threaded"])
def test_lockstep_episode_with_scripted_commander(tmp_path, executor):
    """States equal the in-process plant step for step (realistic traffic, same seed), nothing
    beyond max_steps, 4 invalid commands counted, /clock 1 s per step while plant_time advances
    60 s, reset starts episode 1 from the new seed."""
    fans = [15, 22, 30, 8, 0, 32, 17]
    steps = 20
    domain = new_domain_id()
    sim = spawn(sim_cmd(f"max_steps:={steps}", "seed:=5", "traffic_mode:=realistic",
                        "command_timeout:=0.0", f"executor:={executor}"), domain)
    try:
        data = run_commander(domain, tmp_path / "s.json", "--fans", ",".join(map(str, fans)),
                             "--steps", str(steps), "--invalid-at", "3", "--reset-seed", "11")
    finally:
        sim_out = stop(sim)
    assert "rejected command for step 3" in sim_out, sim_out
    states = data["states"]
    ep0 = [s for s in states if s["episode"] == 0]
    ep1 = [s for s in states if s["episode"] == 1]
    assert [s["step"] for s in ep0] == list(range(steps + 1))
    assert "max_steps = 20 reached" in sim_out

    cfg = TunnelConfig(traffic_mode="realistic")
    plant = TunnelPlant(cfg, seed=5)
    ref = [plant.reset(5)] + [plant.step(fans[k % len(fans)]) for k in range(steps)]
    for s, r in zip(ep0, ref):
        assert s["co"] == r.co_ppm.tolist()
        assert s["co_peak"] == r.co_peak_ppm
        assert s["pollutant_source"] == r.pollutant_source_ppm_s.tolist()
        assert s["cell_position"] == r.cell_position_m.tolist()
        assert s["air_velocity"] == r.air_velocity_m_s and s["energy"] == r.energy_kwh
        assert s["vehicle_count"] == [int(round(c)) for c in r.vehicle_count]
        assert s["vehicle_speed"] == r.vehicle_speed_m_s.tolist()
        assert s["vehicle_class"] == ["car", "bus", "truck"]
        assert (s["commanded"], s["running"], s["started"]) == \
            (r.fans_commanded, r.fans_running, r.fans_started)
        assert s["installed"] == 32 and not s["fail_safe"] and s["frame_id"] == "tunnel"
        assert s["plant_time"] == 60.0 * s["step"] and s["stamp"] == float(s["step"])
        assert s["commands_rejected"] == (0 if s["step"] <= 3 else 4)
    clocks = data["clocks"]
    assert clocks == sorted(clocks) and max(clocks) == float(steps)
    assert data["reset_reply"]["success"] and data["reset_reply"]["episode"] == 1
    assert ep1 and ep1[0]["step"] == 0 and ep1[0]["plant_time"] == 0.0
    assert ep1[0]["stamp"] == float(steps)            # the clock does not go back
    r0 = TunnelPlant(cfg, seed=0).reset(11)
    assert ep1[0]["co"] == r0.co_ppm.tolist()


def test_fail_safe_on_silent_commander(tmp_path):
    """The commander answers steps 0..2 with 25 fans and falls silent: the node keeps stepping
    at the timeout pace with the nominal 15 fans and flags fail_safe.

    command_timeout is 1 s so that a commander slowed by a loaded machine still answers in time
    (a late answer would rightly give a fail-safe step); the commander waits for the fail-safe
    states themselves (4 of them), not for a fixed time. The node is armed once the commander
    is there, and its wait starts with the first state published after it appeared: the
    republish period of 0.2 s gives the commander five copies of that state within the
    timeout, so one published before its subscription matched cannot fail it."""
    timeout = 1.0
    domain = new_domain_id()
    sim = spawn(sim_cmd("seed:=2", f"command_timeout:={timeout}", "republish_period:=0.2"),
                domain)
    try:
        data = run_commander(domain, tmp_path / "f.json", "--fans", "25", "--steps", "100",
                             "--silent-after", "2", "--safe-steps", "4")
    finally:
        sim_out = stop(sim)
    ep0 = [s for s in data["states"] if s["episode"] == 0]
    normal = [s for s in ep0 if 1 <= s["step"] <= 3]
    assert len(normal) == 3 and all(s["commanded"] == 25 and not s["fail_safe"]
                                    for s in normal), ep0
    safe = [s for s in ep0 if s["step"] > 3]
    assert len(safe) >= 4, ep0
    assert all(s["fail_safe"] and s["commanded"] == 15 for s in safe), safe
    # stepping at the timeout pace (lower bounds: a loaded node is late, never early). The
    # gaps are measured on arrival here, so one late arrival shortens the next gap: each gap
    # must exceed a quarter of the timeout and their mean half of it (a node stepping on every
    # 20 ms watchdog tick gives 0.02 s).
    walls = [s["wall"] for s in safe]
    gaps = np.diff(walls)
    assert np.all(gaps > 0.25 * timeout), gaps
    assert (walls[-1] - walls[0]) / len(gaps) > 0.5 * timeout, gaps
    assert "fail-safe" in sim_out, sim_out


@pytest.mark.parametrize("param,expect", [
    ("command_timeout:=-1.0", "command_timeout"),
    ("cfl:=1.5", "cfl"),
    ("fans_nominal:=40", "fans_nominal"),
    ("traffic_mode:=fast", "traffic_mode"),
    ("max_steps:=-3", "max_steps"),
    ("lockstep:=3", "lockstep"),
    ("executor:=multi_threaded", "executor"),
])
def test_bad_parameter_exits_1_naming_it(param, expect):
    result = subprocess.run(sim_cmd(param), env=ros_env(new_domain_id()), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert expect in result.stderr, result.stderr


def test_bad_params_file_and_bad_csv_exit_1(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("tunnel_sim:\n  ros__parameters:\n    emission_multiplier: -2.0\n")
    r = subprocess.run(sim_cmd(params_file=str(bad)), env=ros_env(new_domain_id()),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "emission_multiplier" in r.stderr, r.stderr
    csv = tmp_path / "counts.csv"
    csv.write_text("step,car,bus,truck\n0,1,2,3\n1,1,x,3\n")
    r = subprocess.run(sim_cmd("traffic_mode:=csv", f"traffic_csv:={csv}"),
                       env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "counts.csv:3:" in r.stderr, r.stderr


def test_config_yaml_is_accepted_and_matches_defaults():
    import yaml
    from kac_ros_common.lockstep import parameter_specs
    from tunnel_sim.node import TunnelAdapter
    path = HERE.parents[1] / "src" / "tunnel_sim" / "config" / "tunnel_sim.yaml"
    values = yaml.safe_load(path.read_text())["tunnel_sim"]["ros__parameters"]
    node_specs, plant_specs = parameter_specs(TunnelAdapter)
    specs = {s.name: s for s in node_specs + plant_specs}
    assert set(values) == set(specs)
    for k, v in values.items():
        assert v == specs[k].default and type(v) is type(specs[k].default), k


def test_free_running_holds_last_command():
    domain = new_domain_id()
    sim = spawn(sim_cmd("lockstep:=false", "real_time_factor:=20.0", "command_timeout:=0.0"),
                domain)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("tunnel_test_peer", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        states = []
        node.create_subscription(TunnelState, "/tunnel/state", states.append, QOS)
        pub = node.create_publisher(JetFanCommand, "/tunnel/jet_fan_command", QOS)
        spin = lambda: ex.spin_once(timeout_sec=0.02)  # noqa: E731
        wait_for(lambda: len(states) >= 3, 60, spin, "free-running states")
        assert all(s.jet_fans_commanded == 15 for s in states)     # nominal before a command
        wait_for(lambda: pub.get_subscription_count() > 0, 60, spin, "command subscriber")
        # Our side matching first does not mean the node's side has matched: resend the one
        # command (step ignored when free) every 0.5 s until a state shows it, then send nothing.
        last_sent = [-1.0]

        def command_applied() -> bool:
            if any(s.jet_fans_commanded == 21 for s in states):
                return True
            if time.monotonic() - last_sent[0] > 0.5:
                pub.publish(JetFanCommand(step=0, fan_count=21.0))
                last_sent[0] = time.monotonic()
            return False
        wait_for(command_applied, 30, spin, "a state with the commanded 21 fans")
        first = next(i for i, s in enumerate(states) if s.jet_fans_commanded == 21)
        wait_for(lambda: len(states) > first + 10, 30, spin, "10 free-running steps after it")
        assert all(s.jet_fans_commanded == 21 for s in states[first:]), \
            [s.jet_fans_commanded for s in states[first:]]          # held, never reverted
        steps = [s.step for s in states]
        assert steps == sorted(steps) and not any(s.fail_safe for s in states)
    finally:
        rclpy.try_shutdown(context=ctx)
        out = stop(sim)
    assert "free-running" in out
