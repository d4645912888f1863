#!/usr/bin/env python3
"""Replay a recorded episode's plant states into an agent in evaluation mode and record its
decisions: a learned policy compared open loop with the commands the run actually sent.

    python scripts/replay_agent.py results/bags/tunnel_kernel_ac_main/episode_000
    python scripts/replay_agent.py BAG --state-file results/learner.npz --rate 200 --out DIR
    python scripts/replay_agent.py BAG --controller pi       # another controller on the same states

On a ROS domain of its own it starts three processes, each through ``ros2 run``:

- the agent node in evaluation mode: ``learning:=false`` and, unless ``--explore``,
  ``explore:=false`` (the policy's mean or most probable action), with the parameters the bag
  recorded (``effective_params``, else its parameter file and overrides), restored from
  ``--state-file`` (default: the ``state_file`` the run saved its learner to, when it set one;
  the learner as the run left it, i.e. after its last episode). Without a state file the agent
  starts untrained, which suits the baselines (``--controller pi``);
- a recorder of the agent's commands and learner statuses (``OUT/decisions/``, a bag);
- ``kac_tools play BAG --topics STATE_TOPIC --clock --wait-for-subscribers 1 --rate R
  --answered-by COMMAND_TOPIC``: the recorded states, with the bag's time on /clock, each
  sent once the agent has answered the previous one (at most R times the recorded pace), so
  an agent slower than the rate skips none.

Then, step by step, it compares the commands the policy gave with those the run sent
(``OUT/comparison.json``, ``OUT/comparison.csv``, ``OUT/replay_commands.png``) and prints a
summary. A state the agent did not answer is reported, not hidden. Exit 1 if a node failed or
a state went unanswered, 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import json
import math
import queue
import shlex
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "kac_tools"))

from kac_ros_common import schema  # noqa: E402
from kac_tools.runs import orchestrate, shm  # noqa: E402
from kac_ros_common.topics import AGENT_NODE, STATUS_TOPIC, STATUS_TYPE  # noqa: E402
from kac_tools.runs.orchestrate import PLANTS, Child, RunFailed  # noqa: E402

NO_PROGRESS_S = 30.0     # no new decision for this long after the player finished: stop waiting
OURS = ("learning", "explore", "state_file", "restore_state", "save_on_shutdown")


def agent_command(meta: dict, args, out: Path) -> list[str]:
    """``ros2 run kac_controller agent`` in evaluation mode with the bag's parameters."""
    import yaml

    task = meta["task"]
    controller = args.controller or meta.get("controller")
    overrides = json.loads(meta.get("agent_params") or "{}")
    params_file = None
    if meta.get("effective_params") and controller == meta.get("controller"):
        params_file = out / "agent_params.yaml"
        params_file.write_text(yaml.safe_dump(
            {AGENT_NODE: {"ros__parameters": schema.nest(json.loads(meta["effective_params"]))}},
            sort_keys=True))
    elif meta.get("agent_params_file") and Path(meta["agent_params_file"]).exists():
        params_file = Path(meta["agent_params_file"])
    else:
        params_file = orchestrate.ROOT / "src" / "kac_controller" / "config" / f"{task}.yaml"
    spec = orchestrate.RunSpec(task=task, plant_params=json.loads(meta.get("plant_params") or "{}"))
    values = {"controller": controller, "task": task, "seed": int(meta.get("seed", 0) or 0),
              **{k: v for k, v in overrides.items() if k not in OURS and k != "controller"},
              **orchestrate.coupled_params(spec, params_file)[1],
              "learning": False, "explore": bool(args.explore), "save_on_shutdown": False}
    state_file = args.state_file or overrides.get("state_file") or None
    if state_file:
        values.update(state_file=str(state_file), restore_state=True)
    cmd = [orchestrate.ros2_executable(), "run", "kac_controller", "agent", "--ros-args"]
    if params_file is not None and params_file.exists():
        cmd += ["--params-file", str(params_file)]
    for k, v in values.items():
        cmd += ["-p", f"{k}:={orchestrate.ros_value(v)}"]
    return cmd


def replay(bag: Path, args, out: Path) -> dict:
    """Run the three processes; returns the comparison (analysis.compare_commands)."""
    from kac_tools.reports import analysis
    from kac_tools.bags.bag import read_metadata

    meta = dict((read_metadata(bag).get("rosbag2_bagfile_information") or {}).get("custom_data") or {})
    if meta.get("task") not in PLANTS:
        raise RunFailed(f"{bag}: its metadata.yaml names no task: not a bag "
                        "of an orchestrated run")
    plant = PLANTS[meta["task"]]
    (out / "logs").mkdir(parents=True, exist_ok=True)
    decisions = out / "decisions"
    if decisions.exists():
        raise RunFailed(f"{decisions} exists: pick another --out or remove it")
    lease = orchestrate.reserve_domain(args.domain_id)
    env = orchestrate.node_env(lease.domain)
    ros2 = orchestrate.ros2_executable()
    agent_cmd = agent_command(meta, args, out)
    recorder_cmd = [ros2, "run", "kac_tools", "recorder",
                    "--topic", f"{plant['command_topic']}={plant['command_type']}",
                    "--topic", f"{STATUS_TOPIC}={STATUS_TYPE}"]
    player_cmd = [ros2, "run", "kac_tools", "play", str(bag), "--topics", plant["state_topic"],
                  "--clock", "--rate", str(args.rate), "--wait-for-subscribers", "1",
                  "--answered-by", f"{plant['command_topic']}={plant['command_type']}"]
    children: list[Child] = []
    pids: list[int] = []
    files: set[str] = set()
    try:
        recorder = Child("recorder", recorder_cmd, env, out / "logs" / "recorder.log", control=True)
        children.append(recorder)
        recorder.expect("ready", 60)
        custom = {"source_bag": str(bag), "task": meta["task"],
                  "controller": args.controller or meta.get("controller", ""),
                  "learning": "false", "explore": str(bool(args.explore)).lower(),
                  "state_file": str(args.state_file or json.loads(meta.get("agent_params") or "{}")
                                    .get("state_file", "")),
                  "commit": orchestrate.source_commit()}
        recorder.send("open " + " ".join([shlex.quote(str(decisions))] +
                                         [shlex.quote(f"{k}={v}") for k, v in custom.items()]))
        recorder.expect("opened", 30)
        agent = Child("agent", agent_cmd, env, out / "logs" / "agent.log")
        children.append(agent)

        def check(c: Child) -> None:
            if not c.alive() and c.proc.returncode != 0:
                raise RunFailed(f"{c.name} exited with code {c.proc.returncode} "
                                f"(log: {c.log_path}):\n{c.tail()}")
        # the recorder's subscriptions matched the agent's publishers before any decision
        deadline = time.monotonic() + 60
        while True:
            check(agent)
            recorder.send("matched")
            counts = orchestrate.recorder_counts(recorder.expect("matched", 30))
            if all(counts.get(t, 0) >= 1 for t in (plant["command_topic"], STATUS_TOPIC)):
                break
            if time.monotonic() > deadline:
                raise RunFailed(f"the recorder did not match the agent within 60 s ({counts})")
            time.sleep(0.1)
        player = Child("player", player_cmd, env, out / "logs" / "player.log")
        children.append(player)
        for c in children:
            pids.extend(shm.group_pids(c.proc.pid))
        files.update(shm.owned_shm(pids))
        states = played = None
        counts: dict = {}
        last_change, last_total = time.monotonic(), -1
        while True:
            check(agent)
            check(player)
            try:
                line = recorder.lines.get(timeout=0.2)
            except queue.Empty:
                line = ""
            if line.startswith("progress"):
                counts = orchestrate.recorder_counts(line)
                total = counts.get(STATUS_TOPIC, 0)
                if total != last_total:
                    last_total, last_change = total, time.monotonic()
            if played is None and not player.alive():
                text = player.log_path.read_text(errors="replace")
                found = [w for w in text.split("\n") if w.startswith("played ")]
                if not found:
                    raise RunFailed(f"the player ended without playing (log: {player.log_path}):"
                                    f"\n{player.tail()}")
                played = int(found[-1].split()[1])
                states = played
                last_change = time.monotonic()
            # one status per new state (a state sent again is answered with a command only)
            if states is not None and counts.get(STATUS_TOPIC, 0) >= states:
                break
            if states is not None and time.monotonic() - last_change > NO_PROGRESS_S:
                break      # some states went unanswered: the comparison says which
        recorder.send("close")
        recorder.expect("closed", 60)
    finally:
        for c in reversed(children):
            if c.name == "recorder" and c.alive():
                try:
                    c.send("quit")
                    c.proc.wait(15)
                except Exception:  # noqa: BLE001 - stopped below in any case
                    pass
            problem = c.stop()
            if problem:
                print(f"replay_agent: {problem}", file=sys.stderr)
        shm.wait_released(pids, 5.0)
        shm.remove_unused(files)
        lease.release()
    sent = analysis.commands_by_step(bag)
    policy = analysis.commands_by_step(decisions)
    result = analysis.compare_commands(sent, policy)
    result.update(bag=str(bag), decisions=str(decisions), states_played=states,
                  controller=custom["controller"], explore=bool(args.explore),
                  state_file=custom["state_file"])
    ep = analysis.load_episode(bag, with_profiles=False)
    with open(out / "comparison.csv", "w") as fh:
        co = dict(zip(ep["step"].tolist(), ep.get("co_peak", [])))   # the tunnel's CO, if any
        fh.write("step,co_peak,sent,policy\n" if co else "step,sent,policy\n")
        for s in sorted(set(sent) | set(policy)):
            cells = [" ".join(f"{v:g}" for v in c) if c else "" for c in (sent.get(s), policy.get(s))]
            fh.write(",".join([str(s)] + ([f"{co[s]:.4f}" if s in co else ""] if co else [])
                              + cells) + "\n")
    from kac_tools.reports import figures
    result["figure"] = str(figures.fig_replay(
        ep, sent, policy, out / "replay_commands.png",
        label=f"{custom['controller']} replayed (learning off, explore {str(bool(args.explore)).lower()})"))
    (out / "comparison.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def summary(result: dict) -> str:
    lines = [f"replayed {result['states_played']} states of {result['bag']} into "
             f"{result['controller']} (learning off, explore {str(result['explore']).lower()}"
             + (f", learner from {result['state_file']}" if result["state_file"] else
                ", no learner restored") + ")",
             f"decisions: {result['steps_replayed']} steps answered of {result['steps_sent']} "
             f"commands sent; compared {result['steps_compared']}"]
    if result["missing"]:
        shown = ", ".join(map(str, result["missing"][:10])) + (" ..." if len(result["missing"]) > 10 else "")
        lines.append(f"unanswered steps ({len(result['missing'])}): {shown}")
    if result["steps_compared"]:
        lines.append(f"identical commands: {result['identical']:.1%}; mean |difference| "
                     f"{' '.join(f'{v:.2f}' for v in result['mean_abs_diff'])}, largest "
                     f"{' '.join(f'{v:g}' for v in result['max_abs_diff'])}; mean sent "
                     f"{' '.join(f'{v:.2f}' for v in result['mean_sent'])}, policy "
                     f"{' '.join(f'{v:.2f}' for v in result['mean_replayed'])}")
    lines.append(f"decisions bag: {result['decisions']}; figure: {result['figure']}")
    return "\n".join(lines)


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 1e-3 <= value <= 1e6):
        raise argparse.ArgumentTypeError(f"{value} must be in [0.001, 1000000]")
    return value


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("bag", type=Path, metavar="BAG", help="an episode bag of an orchestrated run")
    p.add_argument("--state-file", type=Path, help="learner state to restore (.npz; default: the "
                   "run's state_file, if it set one)")
    p.add_argument("--controller", help="another controller on the same states (default: the bag's)")
    p.add_argument("--explore", action="store_true", help="sample from the policy instead of "
                   "acting with its mean / most probable action")
    p.add_argument("--rate", type=_rate, default=1000.0,
                   help="fastest playback speed, recorded seconds per wall second; the agent's "
                        "answers set the actual pace (default 1000)")
    p.add_argument("--out", type=Path, help="output folder (default results/replay/RUN_EPISODE)")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: a free one)")
    args = p.parse_args(argv)
    bag = args.bag
    if not bag.is_dir() or not any(bag.glob("*.mcap")):
        print(f"replay_agent: {bag}: not a bag (no .mcap file in it)", file=sys.stderr)
        return 1
    if args.state_file is not None and not args.state_file.is_file():
        print(f"replay_agent: --state-file {args.state_file}: no such file", file=sys.stderr)
        return 1
    out = args.out or orchestrate.ROOT / "results" / "replay" / f"{bag.resolve().parent.name}_{bag.name}"
    out.mkdir(parents=True, exist_ok=True)
    try:
        result = replay(bag, args, out)
    except RunFailed as exc:
        print(f"replay_agent: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nreplay_agent: interrupted; nodes stopped", file=sys.stderr)
        return 130
    print(summary(result))
    return 1 if result["missing"] else 0


if __name__ == "__main__":
    sys.exit(main())
