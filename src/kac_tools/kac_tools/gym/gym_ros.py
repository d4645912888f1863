"""The Gymnasium API over the real ROS 2 plant nodes (``kac/TunnelRos-v0``,
``kac/CrawlerRos-v0``; kac_tools.gym.gym_envs registers them).

The env starts the plant node as its own process (``ros2 run tunnel_sim tunnel_sim`` in
lockstep, no autostart, no fail-safe timeout: the agent may think as long as it likes) on a
ROS domain of its own, and talks to it over DDS like the agent node does:

* ``reset(seed=s)`` calls the plant's reset service (``/tunnel_sim/reset``) with ``s`` and
  waits for step 0 of the new episode;
* ``step(a)`` publishes the command answering the current state (its ``step``, stamped with
  the state's sim time) and waits for the plant's next state; a state the plant republishes
  because our command was lost is answered again;
* observation and reward come from the same task profile as in-process (and as the agent
  node), so the same seed and actions give the same trajectory (tests/gym);
* ``info["sim_time_s"]`` is the state's /clock stamp: one second per step;
* a plant that dies raises :class:`PlantGone` naming its exit code and log; a plant that does
  not answer within ``step_timeout_s`` raises :class:`PlantTimeout`. Neither hangs.

``record_dir`` also starts the project's MCAP recorder: each episode goes to
``record_dir/episode_NNN/`` in the rosbag2 layout (state, command and /clock topics), closed
when every step of it is recorded. ``close()`` stops the processes and removes their Fast DDS
shared-memory files.

Keyword arguments: the plant's configuration fields (as ``kac/Tunnel-v0``; given to the node
as its ROS parameters), ``profile`` (the task profile's settings), ``domain_id`` (default: a
free one, held until ``close()``; a domain another run holds is refused), ``record_dir``, ``step_timeout_s``, ``log_dir`` (default: under
``record_dir``, else a temporary folder).
"""
from __future__ import annotations

import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym

from kac_tools.runs import orchestrate, shm
from kac_tools import tasks
from kac_tools.gym.gym_common import SEED_BOUND, ProfileSpaces

DISCOVERY_TIMEOUT_S = 60.0   # plant start-up and DDS matching on a busy machine [s]


class PlantGone(RuntimeError):
    """The plant process exited or its state publisher disappeared."""


class PlantTimeout(TimeoutError):
    """The plant did not answer within the env's step timeout."""


class RosPlantEnv(ProfileSpaces, gym.Env):
    """A plant node over DDS behind the Gymnasium API (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "tunnel", profile: Mapping[str, Any] | None = None,
                 domain_id: int | None = None, record_dir: str | Path | None = None,
                 step_timeout_s: float = 30.0, log_dir: str | Path | None = None,
                 **plant_values):
        config = tasks.plant_config(task, plant_values)    # refuses unknown names
        self._init_task(task, profile, config)
        self.plant_spec = orchestrate.PLANTS[task]
        self.step_timeout_s = float(step_timeout_s)
        # held until close(): no other run (orchestrator, test, env) may use this domain
        self._lease = orchestrate.reserve_domain(domain_id)
        self.domain_id = self._lease.domain
        self.record_dir = Path(record_dir) if record_dir is not None else None
        if log_dir is None:
            log_dir = (self.record_dir / "logs" if self.record_dir is not None
                       else Path(tempfile.mkdtemp(prefix=f"kac_{task}_env_")))
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._children: list[orchestrate.Child] = []
        self._dds_pids: list[int] = []
        self._dds_files: set[str] = set()
        self._context = None
        self._state = None            # the state the next command answers
        self._inbox: dict[tuple[int, int], Any] = {}
        self._episode = None
        self._episode_index = -1
        self._steps_in_bag = None
        try:
            self._start(plant_values)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ processes and DDS
    def _start(self, plant_values: Mapping[str, Any]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from kac_msgs import msg as kac_msg
        from kac_msgs.srv import ResetEpisode

        env = orchestrate.node_env(self.domain_id)
        if self.record_dir is not None:
            self._recorder = orchestrate.Child(
                "recorder", orchestrate.recorder_command(self.plant_spec, with_status=False),
                env, self.log_dir / "recorder.log", control=True)
            self._children.append(self._recorder)
            self._recorder.expect("ready", DISCOVERY_TIMEOUT_S)
        params = {"lockstep": True, "autostart": False, "command_timeout": 0.0,
                  "max_steps": 0, **plant_values}
        self._plant = orchestrate.Child("plant", orchestrate.plant_command(self.plant_spec, params),
                                        env, self.log_dir / "plant.log")
        self._children.append(self._plant)

        self._context = rclpy.Context()
        rclpy.init(context=self._context, domain_id=self.domain_id)
        self._node = rclpy.create_node("kac_gym_env", context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        # "kac_msgs/msg/TunnelState" -> kac_msgs.msg.TunnelState
        state_type = getattr(kac_msg, self.plant_spec["state_type"].rsplit("/", 1)[1])
        self._command_type = getattr(kac_msg, self.plant_spec["command_type"].rsplit("/", 1)[1])
        # the agent node's QoS: reliable states in, reliable keep-all commands out
        self._state_sub = self._node.create_subscription(
            state_type, self.plant_spec["state_topic"], self._on_state,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._command_pub = self._node.create_publisher(
            self._command_type, self.plant_spec["command_topic"],
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
        self._reset_client = self._node.create_client(ResetEpisode, f"/{self.plant_spec['node']}/reset")

        self._wait(lambda: (self._state_sub.get_publisher_count() >= 1
                            and self._command_pub.get_subscription_count() >= 1),
                   DISCOVERY_TIMEOUT_S, "the plant node to match our state and command topics")
        if self.record_dir is not None:
            must = (self.plant_spec["state_topic"], self.plant_spec["command_topic"], "/clock")
            self._wait(lambda: all(self._recorder_counts("matched").get(t, 0) >= 1 for t in must),
                       DISCOVERY_TIMEOUT_S, "the recorder to match the plant's and our topics",
                       poll_s=0.1)
        for c in self._children:
            self._dds_pids.extend(shm.group_pids(c.proc.pid))
        self._dds_files |= shm.owned_shm(self._dds_pids)

    @property
    def last_state(self):
        """The plant's last state message (kac_msgs), for analysis."""
        return self._state

    def _on_state(self, msg) -> None:
        self._inbox[(int(msg.episode), int(msg.step))] = msg

    def _check_plant(self) -> None:
        if not self._plant.alive():
            raise PlantGone(f"the plant node exited with code {self._plant.proc.returncode} "
                            f"(log: {self._plant.log_path}):\n{self._plant.tail()}")
        if self._state is not None and self._state_sub.get_publisher_count() == 0:
            raise PlantGone(f"the plant's state publisher on {self.plant_spec['state_topic']} "
                            f"is gone (log: {self._plant.log_path})")

    def _wait(self, predicate, timeout_s: float, what: str, poll_s: float = 0.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            self._check_plant()
            if time.monotonic() > deadline:
                raise PlantTimeout(f"timed out after {timeout_s:.0f} s waiting for {what} "
                                   f"(ROS_DOMAIN_ID {self.domain_id}; logs in {self.log_dir})")
            self._executor.spin_once(timeout_sec=0.05)
            if poll_s:
                time.sleep(poll_s)

    def _recorder_counts(self, what: str) -> dict[str, int]:
        # the recorder prints progress lines on its own while a bag is open: drop those queued
        # so far, so the answer read is the one to this request
        import queue
        while True:
            try:
                line = self._recorder.lines.get_nowait()
            except queue.Empty:
                break
            if line.startswith("error"):
                raise orchestrate.RunFailed(f"recorder: {line}")
        self._recorder.send(what)
        return orchestrate.recorder_counts(self._recorder.expect(what, 30))

    # ------------------------------------------------------------------ recording
    def _close_bag(self) -> None:
        if self._steps_in_bag is None:
            return
        n = self._steps_in_bag
        want = {self.plant_spec["state_topic"]: n + 1, "/clock": n + 1,
                self.plant_spec["command_topic"]: n}
        self._wait(lambda: all(self._recorder_counts("progress").get(t, 0) >= k
                               for t, k in want.items()),
                   self.step_timeout_s, f"the recorder to hold all {n} steps of the episode",
                   poll_s=0.05)
        self._recorder.send("close")
        self._recorder.expect("closed", 60)
        self._steps_in_bag = None

    def _open_bag(self, seed: int) -> None:
        import shlex
        bag = self.record_dir / f"episode_{self._episode_index:03d}"
        meta = {"task": self.task, "controller": "gymnasium", "episode": self._episode_index,
                "seed": seed}
        self._recorder.send("open " + " ".join([shlex.quote(str(bag))] +
                                               [shlex.quote(f"{k}={v}") for k, v in meta.items()]))
        self._recorder.expect("opened", 30)
        self._steps_in_bag = 0

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from kac_msgs.srv import ResetEpisode
        super().reset(seed=seed)
        plant_seed = seed if seed is not None else int(self.np_random.integers(SEED_BOUND))
        self._episode_index += 1
        if self.record_dir is not None:
            self._close_bag()
            self._open_bag(plant_seed)
        self._wait(lambda: self._reset_client.wait_for_service(timeout_sec=0.05),
                   DISCOVERY_TIMEOUT_S, f"the service {self._reset_client.srv_name}")
        # a request or its reply can be lost right after discovery: ask again every
        # RESET_RESEND_S (the plant answers a repeated reset without resetting twice)
        futures = [self._reset_client.call_async(ResetEpisode.Request(seed=plant_seed))]
        sent = [time.monotonic()]

        def answered():
            if time.monotonic() - sent[0] > orchestrate.RESET_RESEND_S:
                futures.append(self._reset_client.call_async(ResetEpisode.Request(seed=plant_seed)))
                sent[0] = time.monotonic()
            return any(f.done() for f in futures)
        self._wait(answered, max(self.step_timeout_s, 60.0), "the plant's reset answer")
        reply = next(f for f in futures if f.done()).result()
        if not reply.success:
            raise PlantGone(f"the plant refused the reset: {reply.message}")
        self._episode = int(reply.episode)
        # step 0 may have arrived before the reply; states of earlier episodes go
        self._inbox = {k: v for k, v in self._inbox.items() if k[0] == self._episode}
        self._state = None
        msg = self._next_state(0)
        obs, _, info = self._observe_msg(msg)
        return obs, dict(info, plant_seed=plant_seed)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        command = self._command(action)
        answered = self._state
        self._publish(command, answered)
        msg = self._next_state(int(answered.step) + 1, resend=(command, answered))
        if self._steps_in_bag is not None:
            self._steps_in_bag += 1
        obs, reward, info = self._observe_msg(msg)
        return obs, reward, False, False, info

    def _command(self, action):
        value = self._plant_action(action)
        cmd = self._command_type()
        setattr(cmd, self._command_field, value)
        return cmd

    def _publish(self, cmd, state) -> None:
        from kac_ros_common.runtime import publish_waiting
        cmd.header.stamp = state.header.stamp
        cmd.step = state.step
        publish_waiting(self._command_pub, cmd, self._node.get_logger())

    def _next_state(self, step: int, resend=None):
        """Wait for state ``step`` of the current episode; answer republished ones again."""
        key = (self._episode, step)
        deadline = time.monotonic() + self.step_timeout_s
        while key not in self._inbox:
            self._check_plant()
            if time.monotonic() > deadline:
                raise PlantTimeout(f"the plant sent no state for step {step} of episode "
                                   f"{self._episode} within {self.step_timeout_s:.0f} s "
                                   f"(log: {self._plant.log_path})")
            self._executor.spin_once(timeout_sec=0.05)
            if resend is not None and self._inbox.pop((self._episode, step - 1), None) is not None:
                self._publish(*resend)   # the plant republished: our command was lost
        msg = self._inbox.pop(key)
        self._inbox = {k: v for k, v in self._inbox.items() if k[1] > step}
        self._state = msg
        return msg

    def _observe_msg(self, msg):
        obs, reward, info = self._observe(msg)    # a malformed state raises InvalidState
        stamp = msg.header.stamp
        info["sim_time_s"] = stamp.sec + 1e-9 * stamp.nanosec
        return obs, reward, info

    def close(self) -> None:
        try:
            plant = getattr(self, "_plant", None)
            if self.record_dir is not None and plant is not None and plant.alive():
                try:
                    self._close_bag()
                except (PlantGone, PlantTimeout, orchestrate.RunFailed):
                    pass
            for c in reversed(self._children):
                if c.name == "recorder" and c.alive():
                    try:
                        c.send("quit")
                        c.proc.wait(15)
                    except Exception:  # noqa: BLE001 - stop() below ends it anyway
                        pass
                problem = c.stop()
                if problem:
                    warnings.warn(problem, RuntimeWarning, stacklevel=2)
            shm.wait_released(self._dds_pids, 5.0)
            shm.remove_unused(self._dds_files)
        finally:
            self._children = []
            if self._context is not None:
                import rclpy
                self._executor.shutdown()
                self._node.destroy_node()
                rclpy.try_shutdown(context=self._context)
                self._context = None
            self._lease.release()
        super().close()
