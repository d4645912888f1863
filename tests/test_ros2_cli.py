"""`ros2 topic|node|param|service|interface|bag ...` (scripts/bin/ros2, kac_tools.ros2cli) against
a running graph: one tunnel plant and one agent, shared by the tests of this module.

The plant runs free (lockstep off, 20 steps per wall second) so that its topics always carry
messages without burning the cores; the agent is the kernel actor-critic with an annealed
sigma_a (a decision_period.sigma_start schedule), which owns actor.sigma_a and actor.alpha and
refuses runtime changes to them, naming itself. Every wait for an event (discovery, a message,
a line of output) is bounded and fails naming what it waited for."""
import os
import re
import shutil
import signal
import subprocess
import time

import pytest
import yaml

from ros_helpers import ROOT, TEST_DOMAINS, dds_files, own_lines, read_until, require_ros, ros_env

pytestmark = pytest.mark.ros
if os.environ.get("PYTEST_XDIST_WORKER"):
    # one worker runs them all, on one graph (scripts/test.sh: --dist loadgroup); the marker is
    # xdist's, known only where xdist runs
    pytestmark = [pytest.mark.ros, pytest.mark.xdist_group("ros2_cli")]

require_ros()

ROS2 = str(ROOT / "scripts" / "bin" / "ros2")
RATE_HZ = 20.0
SIGMA_SCHEDULE = {"decision_period.sigma_start": "2.5", "decision_period.sigma_end": "0.5",
                  "decision_period.sigma_steps": "1000000"}


class Graph:
    def __init__(self, domain: int, logs):
        self.domain, self.logs = domain, logs
        self.env = ros_env(domain)
        self.procs = {}

    def start(self, name: str, args: list[str]) -> None:
        log = open(self.logs / f"{name}.log", "w")
        self.procs[name] = subprocess.Popen([ROS2, "run", *args], env=self.env, stdout=log,
                                            stderr=subprocess.STDOUT, start_new_session=True)

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def ros2(self, *args, timeout: float = 120.0, check: bool = True) -> subprocess.CompletedProcess:
        """One `ros2 ...` on the graph's domain; ``check``: it must exit 0."""
        for name, proc in self.procs.items():
            assert proc.poll() is None, f"{name} exited ({proc.returncode}):\n{self.log(name)[-2000:]}"
        result = subprocess.run([ROS2, *args], env=self.env, capture_output=True, text=True,
                                timeout=timeout)
        assert "Traceback" not in result.stderr + result.stdout, result.stderr
        if check:
            assert result.returncode == 0, (args, result.stdout, result.stderr)
        return result

    def until(self, args, ok, what: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
        """Run `ros2 ARGS` again until ``ok(result)`` (discovery on a loaded machine can take
        seconds), at most ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            result = self.ros2(*args, check=False)
            if ok(result):
                return result
            if time.monotonic() > deadline:
                pytest.fail(f"timed out after {timeout} s waiting for {what}; last `ros2 "
                            f"{' '.join(args)}`: rc {result.returncode}\n{result.stdout}\n"
                            f"{result.stderr}")

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import ros_helpers
    from kac_tools.runs.orchestrate import reserve_domain
    # held for the whole module (new_domain_id's leases end with each test); under xdist from
    # this worker's share of the test domains where ros_helpers splits them
    domains = getattr(ros_helpers, "_test_domains", lambda: TEST_DOMAINS)()
    lease = reserve_domain(domains=domains)
    g = Graph(lease.domain, tmp_path_factory.mktemp("ros2_cli_logs"))
    try:
        g.start("plant", ["tunnel_sim", "tunnel_sim", "--ros-args", "-p", "lockstep:=false",
                          "-p", f"real_time_factor:={RATE_HZ}"])
        agent = ["kac_controller", "agent", "--ros-args", "--params-file",
                 str(ROOT / "src" / "kac_controller" / "config" / "tunnel.yaml")]
        for k, v in SIGMA_SCHEDULE.items():
            agent += ["-p", f"{k}:={v}"]
        g.start("agent", agent)
        # up: the agent has acted on a state of the plant (its status says so)
        g.until(["topic", "echo", "/agent/status", "--once", "--field", "step", "--timeout", "30"],
                lambda r: r.returncode == 0 and "---" in r.stdout,
                "a LearnerStatus of the agent acting on the plant's states")
        yield g
    finally:
        g.stop()
        dds_files.clean()
        lease.release()


@pytest.mark.slow
def test_lists_and_infos_show_the_running_graph(graph):
    nodes = graph.until(["node", "list", "--spin-time", "1"],
                        lambda r: {"/kac_agent", "/tunnel_sim"} <= set(r.stdout.split()),
                        "node list with /kac_agent and /tunnel_sim")
    assert not any(n.startswith("/_") for n in nodes.stdout.split()), "hidden nodes are not listed"
    want = {"/tunnel/state [kac_msgs/msg/TunnelState]", "/clock [rosgraph_msgs/msg/Clock]",
            "/tunnel/jet_fan_command [kac_msgs/msg/JetFanCommand]",
            "/agent/status [kac_msgs/msg/LearnerStatus]"}
    graph.until(["topic", "list", "-t", "--spin-time", "1"],
                lambda r: want <= set(r.stdout.splitlines()), f"topic list -t with {want}")
    plain = graph.ros2("topic", "list").stdout.splitlines()
    assert "/tunnel/state" in plain and all(" " not in line for line in plain)
    graph.until(["service", "list", "-t"],
                lambda r: "/tunnel_sim/reset [kac_msgs/srv/ResetEpisode]" in r.stdout.splitlines()
                and "/kac_agent/set_parameters [rcl_interfaces/srv/SetParameters]" in r.stdout,
                "service list -t with the plant's reset and the agent's parameter services")

    # an endpoint can be discovered seconds after its participant on a loaded machine
    graph.until(["topic", "info", "/tunnel/state"],
                lambda r: r.stdout.splitlines()[:2] == ["Type: kac_msgs/msg/TunnelState",
                                                         "Publisher count: 1"]
                and re.fullmatch(r"Subscription count: [1-9]\d*\n", r.stdout.split("\n", 2)[2]),
                "topic info: the plant's publisher and the agent's subscription")
    verbose = graph.until(["topic", "info", "/tunnel/state", "-v"],
                          lambda r: "Endpoint type: SUBSCRIPTION" in r.stdout,
                          "topic info -v with the agent's subscription").stdout
    assert verbose.startswith("Type: kac_msgs/msg/TunnelState\n\nPublisher count: 1\n\n"
                              "Node name: tunnel_sim\nNode namespace: /\n")
    for line in ("Endpoint type: PUBLISHER", "Endpoint type: SUBSCRIPTION", "Node name: kac_agent",
                 "  Reliability: RELIABLE", "  Durability: VOLATILE"):
        assert line in verbose.splitlines(), line

    agent = graph.ros2("node", "info", "/kac_agent").stdout.splitlines()
    assert agent[0] == "/kac_agent"
    sections = [line for line in agent if not line.startswith("    ")]
    assert sections == ["/kac_agent", "  Subscribers:", "  Publishers:", "  Service Servers:",
                        "  Service Clients:", "", "  Action Servers:", "", "  Action Clients:", ""]
    for line in ("    /tunnel/state: kac_msgs/msg/TunnelState",
                 "    /tunnel/jet_fan_command: kac_msgs/msg/JetFanCommand",
                 "    /agent/status: kac_msgs/msg/LearnerStatus",
                 "    /kac_agent/reset: kac_msgs/srv/ResetEpisode"):
        assert line in agent, line
    assert graph.ros2("topic", "type", "/agent/status").stdout == "kac_msgs/msg/LearnerStatus\n"


def test_echo_once_prints_the_state_as_yaml_that_parses_back(graph):
    from kac_msgs.msg import TunnelState
    out = graph.ros2("topic", "echo", "/tunnel/state", "--once", "--full-length").stdout
    assert out.endswith("\n---\n") and out.count("\n---\n") == 1
    state = yaml.safe_load(out[: -len("---\n")])
    assert list(state) == list(TunnelState.get_fields_and_field_types()), "fields in .msg order"
    assert set(state["header"]) == {"stamp", "frame_id"} and state["header"]["frame_id"] == "tunnel"
    assert isinstance(state["step"], int) and isinstance(state["co_peak"], float)
    n = len(state["cell_position"])
    assert n > 1 and len(state["co"]) == n and all(isinstance(c, float) for c in state["co"])
    assert state["co_peak"] == pytest.approx(max(state["co"]))
    assert state["vehicle_class"] and all(isinstance(v, str) for v in state["vehicle_class"])
    # the YAML fills a message again (rosidl_runtime_py's round trip)
    from kac_tools.ros2cli import set_message_fields
    msg = TunnelState()
    set_message_fields(msg, state)
    assert msg.step == state["step"] and list(msg.co) == state["co"]

    # one field, and a QoS asked for explicitly
    step = graph.ros2("topic", "echo", "/tunnel/state", "--once", "--field", "header.stamp.sec",
                      "--qos-reliability", "best_effort").stdout
    assert re.fullmatch(r"\d+\n---\n", step), step
    csv = graph.ros2("topic", "echo", "/agent/status", "--once", "--csv").stdout
    assert csv.count(",") > 10 and "kernel_ac_main" in csv


def test_hz_prints_the_rate_until_ctrl_c(graph):
    proc = subprocess.Popen([ROS2, "topic", "hz", "/tunnel/state", "--window", "20"], env=graph.env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = read_until(proc, "window: 20", timeout=90)
    finally:
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out + rest
    rates = [float(r) for r in re.findall(r"^average rate: (\d+\.\d{3})$", out, re.M)]
    assert rates, out
    assert re.search(r"^\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: \d+$",
                     out, re.M), out
    # the plant steps on a wall timer at RATE_HZ; a loaded machine only slows it down
    assert 1.0 < rates[-1] < 1.5 * RATE_HZ, rates
    assert "Traceback" not in out + rest


@pytest.mark.slow
def test_param_set_goes_through_the_nodes_validation(graph):
    agent = "/kac_agent"
    names = graph.ros2("param", "list", agent).stdout.splitlines()
    assert "  actor.sigma_a" in names and "  explore" in names
    assert graph.ros2("param", "get", agent, "explore").stdout == "Boolean value is: True\n"
    # a runtime parameter nobody else owns: changed
    assert graph.ros2("param", "set", agent, "explore", "false").stdout == "Set parameter successful\n"
    assert graph.ros2("param", "get", agent, "explore").stdout == "Boolean value is: False\n"
    # one the exploration schedule owns: refused with the node's reason, value unchanged
    refused = graph.ros2("param", "set", agent, "actor.sigma_a", "1.0")
    assert refused.stdout == ""
    assert own_lines(refused.stderr)[0].startswith("Setting parameter failed: parameter 'actor.sigma_a' is owned "
                                     "by the exploration schedule decision_period.sigma_start"), refused.stderr
    assert len(own_lines(refused.stderr)) == 1
    sigma = graph.ros2("param", "get", agent, "actor.sigma_a").stdout
    assert sigma.startswith("Double value is: ") and float(sigma.split()[-1]) != 1.0
    # rclpy's own checks (type) answer through the same service
    wrong = graph.ros2("param", "set", agent, "explore", "3")
    assert wrong.stderr.startswith("Setting parameter failed: "), wrong.stderr

    described = graph.ros2("param", "describe", agent, "actor.sigma_a", "seed").stdout.splitlines()
    assert described[:2] == ["Parameter name: actor.sigma_a", "  Type: double"]
    assert "  Constraints:" in described and "Parameter name: seed" in described
    assert "    Read only: true" in described[described.index("Parameter name: seed"):]

    dump = yaml.safe_load(graph.ros2("param", "dump", agent).stdout)
    params = dump[agent]["ros__parameters"]
    assert params["explore"] is False and params["controller"] == "kernel_ac_main"
    assert params["decision_period"]["sigma_start"] == 2.5 and "sigma_a" in params["actor"]

    # load: a file in ros2's parameter format, each parameter through the same validation
    file = graph.logs / "params.yaml"
    file.write_text("/kac_agent:\n  ros__parameters:\n    explore: true\n    actor:\n"
                    "      alpha: 0.1\n")
    loaded = graph.ros2("param", "load", agent, str(file))
    assert "Set parameter explore successful" in loaded.stdout.splitlines()
    assert loaded.stderr.startswith("Set parameter actor.alpha failed: parameter 'actor.alpha' is "
                                    "owned by the exploration schedule"), loaded.stderr
    assert graph.ros2("param", "get", agent, "explore").stdout == "Boolean value is: True\n"


def test_service_call_resets_the_plant(graph):
    def episode():
        out = graph.ros2("topic", "echo", "/tunnel/state", "--once", "--field", "episode").stdout
        return int(out.split()[0])
    before = episode()
    out = graph.ros2("service", "call", "/tunnel_sim/reset", "kac_msgs/srv/ResetEpisode",
                     "{seed: 5}").stdout
    # ros2cli says it waits when the server has not matched its client at the first look
    out = out.removeprefix("waiting for service to become available...\n")
    assert out.startswith("requester: making request: kac_msgs.srv.ResetEpisode_Request(seed=5)\n\n"
                          "response:\nkac_msgs.srv.ResetEpisode_Response(success=True, "), out
    answered = int(re.search(r"episode=(\d+)\)", out).group(1))
    assert answered == before + 1
    graph.until(["topic", "echo", "/tunnel/state", "--once", "--field", "episode"],
                lambda r: r.returncode == 0 and int(r.stdout.split()[0]) == answered,
                f"a state of episode {answered}")


def test_topic_pub_reaches_an_echo(graph):
    echo = subprocess.Popen([ROS2, "topic", "echo", "/kac_cli/chatter", "std_msgs/msg/String",
                             "--once"], env=graph.env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        # the echo's subscription first (its process starts slowly on a loaded machine), then
        # the publisher: 5 times a second for 10 s
        deadline = time.monotonic() + 90
        while "Subscription count: 1" not in graph.ros2("topic", "info", "/kac_cli/chatter",
                                                        check=False).stdout:
            assert echo.poll() is None and time.monotonic() < deadline, "no echo subscription"
        pub = graph.ros2("topic", "pub", "/kac_cli/chatter", "std_msgs/msg/String",
                         "{data: hello}", "-r", "5", "-t", "50")
        out, _ = echo.communicate(timeout=90)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    # ros2cli says it waits (once a second) only while the subscription has not matched yet
    text = pub.stdout
    while text.startswith("Waiting for at least 1 matching subscription(s)...\n"):
        text = text.removeprefix("Waiting for at least 1 matching subscription(s)...\n")
    assert text.startswith("publisher: beginning loop\n"
                           "publishing #1: std_msgs.msg.String(data='hello')\n\n"), pub.stdout
    assert "publishing #50: " in text
    assert out == "data: hello\n---\n"


def _bag_info_counts(text: str) -> dict:
    found = re.findall(r"Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \| Serialization Format: cdr",
                       text)
    return {topic: int(n) for topic, _, n in found}


@pytest.mark.slow
def test_bag_record_then_info_counts_like_the_projects_tools(graph, tmp_path):
    bag = tmp_path / "recorded"
    rec = subprocess.Popen([ROS2, "bag", "record", "/tunnel/state", "/clock", "/agent/status",
                            "-o", str(bag)], env=graph.env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        started = read_until(rec, "Recording", timeout=90)
        assert f"to '{bag}'" in started, started

        def messages():
            try:
                info = yaml.safe_load((bag / "metadata.yaml").read_text())
                return info["rosbag2_bagfile_information"]["message_count"]
            except (OSError, yaml.YAMLError, KeyError, TypeError):
                return 0
        deadline = time.monotonic() + 90
        while messages() < 60:      # the recorder rewrites metadata.yaml every 0.5 s
            assert time.monotonic() < deadline, "the recorder wrote no 60 messages in 90 s"
            assert rec.poll() is None, "the recorder exited"
            time.sleep(0.1)
    finally:
        rec.send_signal(signal.SIGINT)
        rest, _ = rec.communicate(timeout=60)
    assert rec.returncode == 0, started + rest
    stopped = re.search(r"^Recording stopped: (\d+) messages in ", rest, re.M)
    assert stopped, rest

    info = graph.ros2("bag", "info", str(bag)).stdout
    counts = _bag_info_counts(info)
    assert set(counts) == {"/tunnel/state", "/clock", "/agent/status"} and min(counts.values()) > 0
    # rosbag2's layout of the text
    lines = info.splitlines()
    assert lines[0] == "" and lines[1] == f"Files:             {bag.name}_0.mcap"
    for label in ("Bag size:          ", "Storage id:        mcap", "ROS Distro:        ",
                  "Duration:          ", "Start:             ", "End:               ",
                  f"Messages:          {sum(counts.values())}", "Topic information: Topic: ",
                  "Service:           0", "Service information: "):
        assert any(line.startswith(label) for line in lines), label
    assert sum(counts.values()) == int(stopped.group(1))
    # the same counts as the project's own reader of the file
    own = graph.ros2("run", "kac_tools", "bag", "info", str(bag)).stdout
    assert dict((t, int(n)) for t, n in re.findall(r"(/\S+)=(\d+)", own)) == counts
    assert graph.ros2("bag", "info", str(bag), "-t").stdout.splitlines() == sorted(counts)
    sizes = re.findall(r"Count: \d+ \| Size Contribution: (\d+(?:\.\d)?) (B|KiB|MiB) \|",
                       graph.ros2("bag", "info", str(bag), "-v").stdout)
    assert len(sizes) == 3 and all(float(n) > 0 for n, _ in sizes), sizes
    # and back onto the graph with the project's player, under another name (rosbag2's -m)
    played = graph.ros2("bag", "play", str(bag), "--rate", "100", "--topics", "/agent/status",
                        "-m", "/agent/status:=/kac_cli/replayed_status").stdout
    assert f"played {counts['/agent/status']} messages" in played, played
    missing = graph.ros2("bag", "info", str(tmp_path / "nope"), check=False)
    assert missing.returncode == 1 and missing.stderr.strip() == \
        f"Bag path {tmp_path / 'nope'} does not exist."


def test_interface_show_prints_the_definition(graph):
    share = ROOT / "ros2_ws" / "install" / "kac_msgs" / "share" / "kac_msgs"
    srv = graph.ros2("interface", "show", "kac_msgs/srv/ResetEpisode").stdout
    assert srv.splitlines() == (share / "srv" / "ResetEpisode.srv").read_text().splitlines()
    msg = graph.ros2("interface", "show", "kac_msgs/msg/TunnelState").stdout.splitlines()
    text = (share / "msg" / "TunnelState.msg").read_text().splitlines()
    assert [line for line in msg if not line.startswith("\t")] == [line.rstrip() for line in text]
    header = msg.index(next(line for line in msg if line.startswith("std_msgs/Header header")))
    assert msg[header + 1:header + 5] == ["\tbuiltin_interfaces/Time stamp", "\t\tint32 sec",
                                          "\t\tuint32 nanosec", "\tstring frame_id"]


@pytest.mark.slow
def test_unknown_and_missing_names_are_one_line(graph):
    def one_line(result, code, text):
        assert result.returncode == code, (result.stdout, result.stderr)
        assert len(own_lines(result.stderr)) == 1 and text in result.stderr, result.stderr
    unknown = graph.ros2("frobnicate", check=False)
    one_line(unknown, 2, "unknown command 'frobnicate'")
    for verb in ("topic", "node", "param", "service", "interface", "bag", "run", "pkg"):
        assert verb in unknown.stderr
    one_line(graph.ros2("topic", "bw", "/tunnel/state", check=False), 2,
             "unknown verb 'bw'; this stand-in provides: list, info, echo, hz, pub, type")
    one_line(graph.ros2("topic", "info", "/no/such/topic", check=False), 1,
             "Unknown topic '/no/such/topic'")
    one_line(graph.ros2("topic", "echo", "/no/such/topic", "--once", check=False), 1,
             "Could not determine the type for the passed topic '/no/such/topic'")
    one_line(graph.ros2("node", "info", "/no_such_node", check=False), 1,
             "Unable to find node '/no_such_node'")
    one_line(graph.ros2("param", "get", "/no_such_node", "x", check=False), 1, "Node not found")
    one_line(graph.ros2("interface", "show", "kac_msgs/msg/NoSuch", check=False), 1,
             "Could not find the interface")
    help_text = graph.ros2("-h").stdout
    assert "`ros2 daemon` is not needed" in help_text
    daemon = graph.ros2("daemon", "stop")
    assert daemon.stdout.startswith("The daemon is not running")


def test_the_stand_in_steps_aside_for_a_sourced_ros2(tmp_path):
    """A sourced ROS 2 puts its own `ros2` on PATH: the stand-in runs that one, wherever it is
    on PATH, with the same arguments; another copy of the stand-in is not taken for one."""
    fake = tmp_path / "ros" / "bin"
    fake.mkdir(parents=True)
    (fake / "ros2").write_text("#!/bin/sh\necho \"real ros2: $*\"\n")
    (fake / "ros2").chmod(0o755)
    copy = tmp_path / "other_checkout" / "bin"
    copy.mkdir(parents=True)
    shutil.copy(ROS2, copy / "ros2")
    path = os.environ["PATH"]
    for order in ([str(fake), str(ROOT / "scripts" / "bin")], [str(ROOT / "scripts" / "bin"), str(fake)]):
        env = dict(os.environ, PATH=os.pathsep.join(order + [path]))
        result = subprocess.run([ROS2, "topic", "list", "-t"], env=env, capture_output=True,
                                text=True, timeout=60)
        assert result.stdout == "real ros2: topic list -t\n", (order, result.stdout, result.stderr)
        assert result.returncode == 0
    first = shutil.which("ros2", path=path)
    if first is not None and os.path.realpath(first) != os.path.realpath(ROS2):
        pytest.skip(f"a real ros2 is on PATH already ({first})")
    env = dict(os.environ, PATH=os.pathsep.join([str(copy), str(ROOT / "scripts" / "bin"), path]))
    result = subprocess.run([ROS2, "-h"], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "stand-in" in result.stdout, result.stderr
