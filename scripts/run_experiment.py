#!/usr/bin/env python3
"""Run controllers online against a plant through real ROS 2 nodes, recording MCAP bags.

    python scripts/run_experiment.py                                  # default tunnel scenario
    python scripts/run_experiment.py --task crawler --controller kernel_ac_alternative \
        --episodes 3 --steps 2000 --set critic.window=25
    python scripts/run_experiment.py --controller fixed pi kernel_ac_main --episodes 2
    python scripts/run_experiment.py --task gym --set env_id=Pendulum-v1 --steps 20000

Each controller is one run: a plant node, an agent node and a recorder on their own
ROS_DOMAIN_ID, E episodes of T lockstep steps; episode e uses seed + e for the plant and the
agent, so every controller sees the same traffic. Bags land in OUT/<task>_<controller>/
episode_NNN/ (rosbag2 layout), node logs in OUT/<task>_<controller>/logs/. At the end a
summary table (the task's ``analyze`` row: the tunnel's last 500 steps, the crawler's last
1000, the gym's environment-episode returns) is printed and written next to the bags. A
coupled parameter (the tunnel's fans_installed, the gym's env_id: kac_tools.tasks) may be set
on either side, --set or --plant-set, and the other side takes it.
Use scripts/env.sh first, or scripts/run.sh, which bootstraps and then calls this.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "kac_tools"))

from kac_tools import tasks  # noqa: E402
from kac_tools.runs.cli import parse_pairs  # noqa: E402
from kac_tools.runs.orchestrate import ROOT, RunFailed, RunSpec, run  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--task", default="tunnel", choices=tuple(tasks.TASKS))
    p.add_argument("--controller", nargs="+", default=["kernel_ac_main"],
                   help="one or more of kernel_ac_main kernel_ac_alternative kernel_ac_lstd nac_rls "
                        "dqn fixed threshold pi")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--steps", type=int, default=5000, help="control steps per episode")
    p.add_argument("--seed", type=int, default=1, help="seed of episode 0 (episode e: seed + e)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bags",
                   help="output folder (default results/bags)")
    p.add_argument("--params-file", type=Path, help="agent parameter YAML "
                   "(default src/kac_controller/config/<task>.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="agent parameter override, e.g. critic.window=25 (repeatable)")
    p.add_argument("--plant-set", action="append", default=[], metavar="NAME=VALUE",
                   help="plant node parameter override, e.g. traffic_mode=realistic")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the first run (default: picked)")
    p.add_argument("--name", help="run directory name under OUT (one controller only; "
                   "default <task>_<controller>)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-summary", action="store_true", help="skip the summary table at the end")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.steps < 1:
        p.error("--episodes and --steps must be >= 1")
    if args.name and len(args.controller) != 1:
        p.error("--name needs exactly one --controller")

    agent_params = parse_pairs(args.set, "--set")
    plant_params = parse_pairs(args.plant_set, "--plant-set")
    # a coupled pair may be named by the plant's name in --set (--set env_id=Pendulum-v1):
    # it is the agent's coupled parameter, and the plant takes it (tasks.join)
    for c in tasks.get(args.task).couplings:
        if c.plant in agent_params:
            agent_params[c.agent] = agent_params.pop(c.plant)
    # the agent would refuse these at start; say so before anything is started
    from kac_controller import factory
    from kac_ros_common import schema
    from kac_ros_common.topics import AGENT_NODE
    params_file = args.params_file or (ROOT / "src" / "kac_controller" / "config" /
                                       f"{args.task}.yaml")
    try:
        file_values = schema.node_parameters(params_file, AGENT_NODE)
    except (OSError, ValueError) as exc:   # yaml's errors are ValueErrors
        p.error(f"--params-file {params_file}: {exc}")
    try:
        tasks.check_plant_params(args.task, plant_params)
        _, agent_values = tasks.join(args.task, tasks.plant_config_values(args.task, plant_params),
                                     {**file_values, **agent_params})
        for controller in args.controller:
            factory.run_config(controller, args.task, agent_values)
    except ValueError as exc:
        p.error(f"{exc}")
    results = {}
    t0 = time.monotonic()
    for i, controller in enumerate(args.controller):
        spec = RunSpec(task=args.task, controller=controller, episodes=args.episodes, steps=args.steps,
                       seed=args.seed, out_dir=args.out / (args.name or f"{args.task}_{controller}"),
                       name=args.name or "",
                       agent_params_file=args.params_file, agent_params=agent_params,
                       plant_params=plant_params,
                       # none given: each run reserves a free domain itself (orchestrate.reserve_domain)
                       domain_id=None if args.domain_id is None else (args.domain_id + i) % 232)
        started, stepping = time.monotonic(), []
        try:
            bags = run(spec, progress=not args.no_progress, step_seconds=stepping)
        except RunFailed as exc:
            print(f"run_experiment: {spec.run_name()} failed: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("\nrun_experiment: interrupted; nodes stopped, bags closed", file=sys.stderr)
            return 130
        seconds = time.monotonic() - started
        steps = args.episodes * args.steps
        stepped = sum(x for x in stepping if math.isfinite(x))   # an empty bag has no span
        rate = f"{steps / stepped:,.0f}" if stepped > 0 else "?"
        print(f"{spec.run_name()}: {len(bags)} bag(s) in {spec.out_dir} ({steps} steps in "
              f"{seconds:.1f} s with start-up; stepping {stepped:.1f} s, {rate} steps/s)",
              file=sys.stderr)
        results[controller] = bags
    if args.no_summary:
        return 0
    from kac_tools.reports import analysis
    try:
        table = analysis.summarize_runs(args.task, results)
    except (ValueError, OSError) as exc:     # BagRefused, PartialEpisode, an unreadable bag
        print(f"run_experiment: the runs finished, but their summary was refused: {exc} "
              f"(ros2 run kac_tools analyze {args.out} --allow-partial shows what was kept)",
              file=sys.stderr)
        return 1
    print(table)
    (args.out / f"summary_{args.task}.md").write_text(table + "\n")
    print(f"total {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
