#!/usr/bin/env python3
"""Benchmark the numpy DQN agent: wall time per online step (act + observe incl. updates).

    .venv/bin/python scripts/bench_deep_rl.py [--steps 3000] [--hidden 64 64]

Prints us/step for the tunnel-sized (33 actions) and crawler-sized (4 actions) agents, split
into act and observe, with learning on (after warm-up; one minibatch update per step), timed in
blocks of 250 steps: the best block (least disturbed by other load on a shared machine) and the
median block, plus one update on its own.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("kac_controller", "kac_ros_common"):   # the pure packages, no ROS build needed
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402

from kac_controller.deep_rl import CRAWLER_ACTIONS, DQNAgent, DQNConfig, tunnel_actions  # noqa: E402
from kac_controller.interface import Observation  # noqa: E402


def bench(label: str, agent_cls, state_dim: int, actions, cfg, steps: int) -> None:
    agent = agent_cls(state_dim, actions, cfg)
    rng = np.random.default_rng(1)
    states = rng.random((steps + cfg.learning_starts + 1, state_dim))
    rewards = rng.standard_normal(len(states))
    # warm-up (no updates) so the timed part is all learning steps
    obs = Observation(states[0])
    for t in range(cfg.learning_starts):
        agent.act(obs)
        obs = Observation(states[t + 1])
        agent.observe(rewards[t], obs)
    pc = time.perf_counter
    block = 250
    per_block = []            # (act, observe) seconds per step, per block
    t = cfg.learning_starts
    while t < cfg.learning_starts + steps:
        t_act = t_obs = 0.0
        for _ in range(block):
            t0 = pc()
            agent.act(obs)
            t1 = pc()
            obs = Observation(states[t + 1])
            agent.observe(rewards[t], obs)
            t_act += t1 - t0
            t_obs += pc() - t1
            t += 1
        per_block.append((t_act / block, t_obs / block))
    pb = np.array(per_block) * 1e6
    tot = pb.sum(axis=1)
    k = int(np.argmin(tot))
    # one update in isolation, best of 5 blocks
    upd = []
    for _ in range(5):
        t0 = pc()
        for _ in range(100):
            agent.update()
        upd.append((pc() - t0) / 100 * 1e6)
    print(f"{label:<34s} best block: act {pb[k, 0]:6.1f} + observe {pb[k, 1]:6.1f} = "
          f"{tot[k]:6.1f} us/step | median {np.median(tot):6.1f} us/step | one update "
          f"{min(upd):6.1f} us")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--hidden", type=int, nargs="+", default=[64, 64])
    ap.add_argument("--batch", type=int, default=32)
    args = ap.parse_args()
    cfg = DQNConfig(hidden=tuple(args.hidden), batch_size=args.batch)
    print(f"numpy {np.__version__}, OMP/OPENBLAS threads: "
          f"{os.environ.get('OMP_NUM_THREADS', '-')}/{os.environ.get('OPENBLAS_NUM_THREADS', '-')}, "
          f"hidden {cfg.hidden}, batch {cfg.batch_size}, updates/step {cfg.updates_per_step}, "
          f"{args.steps} learning steps")
    bench("DQN tunnel  (state 3, 33 actions)", DQNAgent, 3, tunnel_actions(32), cfg, args.steps)
    bench("DQN crawler (state 2, 4 actions)", DQNAgent, 2, CRAWLER_ACTIONS, cfg, args.steps)


if __name__ == "__main__":
    main()
