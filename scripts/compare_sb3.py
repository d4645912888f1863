"""Stable-Baselines3 agents beside the project's controllers on the tunnel, on the same footing.

The paper's online protocol for every agent: one episode of 5,000 one-minute steps on the
plant (``kac/Tunnel-v0``, the agent node's observation and Eq. 47 reward), learning while
controlling from the first minute, scored over the last 500 steps (Table 1's statistics,
``kac_tools.reports.analysis.tunnel_metrics``). Each SB3 algorithm (PPO, A2C, DQN) runs with its
library defaults and with one tuned setting; the project's controllers (the paper-settings
kernel actor-critic, controller 3; the tuned PI; the numpy DQN with ``tunnel.yaml`` and with
``tunnel_tuned.yaml``, which carries SB3's tuned DQN setting over) run in-process on the same
seeds and traffic.

    python scripts/compare_sb3.py --tune      # pick each algorithm's tuned setting (seeds 101-103)
    python scripts/compare_sb3.py             # evaluate (seeds 1-5, smooth and realistic traffic)
    python scripts/compare_sb3.py --smoke     # a short check (CI): 300 steps, seed 1, smooth

Needs the optional extra: ``KAC_EXTRAS=sb3 bash scripts/bootstrap.sh``. Trials run on a local
Ray, ``--jobs`` at a time, or on a cluster with ``--ray-address`` (kac_tools.runs.sweep). Each trial is cached
as JSON under ``OUT/trials/`` (reused when its settings match), so a stopped run resumes.
Outputs ``OUT/table.md`` and ``OUT/summary.json`` (default OUT: results/sb3, or
results/sb3_smoke with --smoke). Compute per episode: wall seconds and this process's CPU
seconds for the 5,000 steps, learning included.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/kac_controller", "src/tunnel_sim", "src/crawler_sim", "src/kac_tools"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

from kac_tools.reports.analysis import aggregate, tunnel_metrics  # noqa: E402
from kac_tools.runs.progress import Progress  # noqa: E402
from kac_tools.runs.trials import TrialCache, slug  # noqa: E402

STEPS = 5000
EVAL_SEEDS = (1, 2, 3, 4, 5)
TUNE_SEEDS = (101, 102, 103)
MODES = ("smooth", "realistic")

# Tuned settings: chosen by --tune on TUNE_SEEDS (smooth traffic) by the mean CO std of the
# scored window, among TUNE_CANDIDATES (results/sb3_tune/table.md; docs/results.md has the
# numbers). Short rollouts, a short horizon (Eq. 47's cost is immediate) and an early start
# of learning suit a 5,000-step budget.
TUNED = {
    "ppo": {"n_steps": 512, "batch_size": 64, "learning_rate": 1e-3, "gamma": 0.5},
    "a2c": {"n_steps": 5, "learning_rate": 7e-4, "gamma": 0.5},
    "dqn": {"learning_starts": 200, "buffer_size": 5000, "exploration_fraction": 0.2,
            "target_update_interval": 250, "learning_rate": 1e-3, "gamma": 0.9},
}
TUNE_CANDIDATES = {
    "ppo": [{"n_steps": 256, "batch_size": 64, "learning_rate": 1e-3, "gamma": 0.9},
            {"n_steps": 128, "batch_size": 32, "learning_rate": 3e-4, "gamma": 0.9},
            {"n_steps": 512, "batch_size": 64, "learning_rate": 1e-3, "gamma": 0.5}],
    "a2c": [{"n_steps": 8, "learning_rate": 1e-3, "gamma": 0.9},
            {"n_steps": 5, "learning_rate": 7e-4, "gamma": 0.5},
            {"n_steps": 16, "learning_rate": 3e-3, "gamma": 0.9}],
    "dqn": [{"learning_starts": 200, "buffer_size": 5000, "exploration_fraction": 0.2,
             "target_update_interval": 250, "learning_rate": 1e-3, "gamma": 0.9},
            {"learning_starts": 100, "buffer_size": 5000, "exploration_fraction": 0.1,
             "target_update_interval": 100, "learning_rate": 5e-4, "gamma": 0.5},
            {"learning_starts": 500, "buffer_size": 5000, "exploration_fraction": 0.3,
             "target_update_interval": 500, "learning_rate": 1e-3, "gamma": 0.9}],
}
# The project's controllers, in-process, with their shipped parameter files.
PROJECT = {"kernel AC main (paper settings)": ("kernel_ac_main", "tunnel.yaml"),
           "PI (tuned, feed-forward)": ("pi", "tunnel.yaml"),
           "numpy Double DQN (defaults)": ("dqn", "tunnel.yaml"),
           "numpy DQN (tuned)": ("dqn", "tunnel_tuned.yaml")}


def sb3_trial(algo: str, hp: dict, seed: int, mode: str, steps: int) -> dict:
    """One online episode of an SB3 agent; Table 1 metrics of its last 500 steps."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import A2C, DQN, PPO
    from stable_baselines3.common.logger import Logger

    import kac_tools.gym.gym_envs  # noqa: F401 - registers the ids
    torch.set_num_threads(1)   # one core per trial; the machine runs two at a time
    cls = {"ppo": PPO, "a2c": A2C, "dqn": DQN}[algo]

    log = {"co_peak": [], "energy": [], "fans_started": [], "fans_running": [], "fail_safe": []}

    class Log(gym.Wrapper):
        def _note(self):
            s = self.env.unwrapped.last_state
            log["co_peak"].append(s.co_peak)
            log["energy"].append(s.energy)
            log["fans_started"].append(s.jet_fans_started)
            log["fans_running"].append(s.jet_fans_running)
            log["fail_safe"].append(s.fail_safe)

        def reset(self, **kw):
            out = self.env.reset(**kw)
            if not log["co_peak"]:
                self._note()      # step 0; SB3 resets again at the episode's end
            return out

        def step(self, action):
            out = self.env.step(action)
            if len(log["co_peak"]) <= steps:
                self._note()
            return out

    env = Log(gym.make("kac/Tunnel-v0", traffic_mode=mode, max_episode_steps=steps))
    t0, c0 = time.perf_counter(), time.process_time()
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **hp)
    # A logger with no outputs: SB3's default makes an empty /tmp/SB3-<time> folder per learn().
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ep = {k: np.asarray(v[: steps + 1], dtype=float) for k, v in log.items()}
    return dict(tunnel_metrics(ep, window=min(500, steps)), wall_s=wall, cpu_s=cpu)


def project_trial(kind: str, params_file: str, seed: int, mode: str, steps: int) -> dict:
    from kac_tools.runs.inprocess import params_file_values, run_episode
    from tunnel_sim.config import TunnelConfig
    values = params_file_values(ROOT / "src" / "kac_controller" / "config" / params_file)
    values = {k: v for k, v in values.items() if k not in ("controller", "task", "seed")}
    t0, c0 = time.perf_counter(), time.process_time()
    ep = run_episode("tunnel", kind, steps, seed=seed, values=values,
                     plant_config=TunnelConfig(traffic_mode=mode))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return dict(tunnel_metrics(ep, window=min(500, steps)), wall_s=wall, cpu_s=cpu)


def run_cases(cases: dict, seeds, modes, steps: int, out: Path, jobs: int,
              ray_address: str | None) -> dict:
    """cases: name -> ("sb3", algo, hp) | ("project", kind, params_file). Returns
    {(name, mode): aggregate}."""
    from kac_tools.runs import sweep
    store = TrialCache(out / "trials", field="metrics", indent=1)
    todo = []
    for name, spec in cases.items():
        for mode in modes:
            for seed in seeds:
                key = {"case": name, "spec": list(spec), "seed": seed, "mode": mode, "steps": steps}
                fn = sb3_trial if spec[0] == "sb3" else project_trial
                todo.append((name, mode, (f"{slug(name)}_{mode}_seed{seed}.json", key, fn,
                                          (spec[1], spec[2], seed, mode, steps))))
    metrics_of = [store.get(file, key) for _, _, (file, key, _, _) in todo]   # resume
    missing = [(t, *trial) for t, (_, _, trial) in enumerate(todo) if metrics_of[t] is None]
    print(f"{len(todo)} trials, {len(todo) - len(missing)} cached", file=sys.stderr)
    bar = Progress("compare_sb3", len(missing))
    try:
        for done, (i, metrics) in enumerate(sweep.run(_call, [(m[3], m[4]) for m in missing],
                                                      jobs, ray_address), start=1):
            t, file, key, _, _ = missing[i]
            store.put(file, key, metrics)          # written here, not on a worker
            metrics_of[t] = metrics
            bar.advance(done, "trials")
    finally:
        sweep.shutdown()
    bar.finish()
    results: dict = {}          # seeds in order, whatever order the trials finished in
    for (name, mode, _), metrics in zip(todo, metrics_of):
        results.setdefault((name, mode), []).append(metrics)
    return {k: aggregate(v) for k, v in results.items()}


def _call(fn, args: tuple) -> dict:
    return fn(*args)


COLUMNS = (("co_mean", "CO mean"), ("co_std", "CO std"), ("co_max", "CO max"),
           ("energy_kwh", "energy kWh"), ("starts_per_min", "starts/min"),
           ("over_limit", "> 25 ppm"), ("cpu_s", "CPU s/episode"))


def table(rows: dict, modes) -> str:
    lines = []
    for mode in modes:
        lines += [f"**{mode} traffic**", "",
                  "| agent | episodes | " + " | ".join(t for _, t in COLUMNS) + " |",
                  "|---|---|" + "---|" * len(COLUMNS)]
        for (name, m), agg in rows.items():
            if m != mode:
                continue
            cells = []
            for key, _ in COLUMNS:
                v, sd = agg[key], agg[key + "_sd"]
                cells.append(f"{100 * v:.0f} %" if key == "over_limit" else
                             f"{v:.0f}" if key == "energy_kwh" else f"{v:.1f}" if key == "cpu_s" else f"{v:.2f} ± {sd:.2f}")
            lines.append(f"| {name} | {agg['episodes']} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tune", action="store_true", help="pick tuned settings on the tuning seeds")
    ap.add_argument("--smoke", action="store_true", help="300 steps, seed 1, smooth traffic")
    ap.add_argument("--seeds", type=int, nargs="+", default=None)
    ap.add_argument("--modes", nargs="+", choices=MODES, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--out", type=Path, default=None)
    from kac_tools.runs import sweep
    sweep.add_arguments(ap)
    args = ap.parse_args(argv)
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("compare_sb3: Stable-Baselines3 is not installed; run "
              "`KAC_EXTRAS=sb3 bash scripts/bootstrap.sh` first", file=sys.stderr)
        return 1
    steps = args.steps or (300 if args.smoke else STEPS)
    seeds = args.seeds or ((1,) if args.smoke else TUNE_SEEDS if args.tune else EVAL_SEEDS)
    modes = args.modes or (("smooth",) if args.smoke or args.tune else MODES)
    out = args.out or ROOT / "results" / ("sb3_smoke" if args.smoke else "sb3_tune" if args.tune else "sb3")
    if args.tune:
        cases = {f"{algo} candidate {i}": ("sb3", algo, hp)
                 for algo, cands in TUNE_CANDIDATES.items() for i, hp in enumerate(cands)}
    else:
        cases = {f"SB3 {algo.upper()} ({setting})": ("sb3", algo, hp)
                 for algo in TUNED for setting, hp in (("defaults", {}), ("tuned", TUNED[algo]))}
        cases.update({name: ("project", kind, pf) for name, (kind, pf) in PROJECT.items()})
    rows = run_cases(cases, seeds, modes, steps, out, args.jobs, args.ray_address)
    text = table(rows, modes)
    if args.tune:
        best = {}
        for (name, _), agg in rows.items():
            algo = name.split()[0]
            if algo not in best or agg["co_std"] < best[algo][1]:
                best[algo] = (name, agg["co_std"])
        text += "\nbest by CO std: " + ", ".join(f"{a}: {n} ({s:.2f})" for a, (n, s) in best.items()) + "\n"
    (out / "table.md").write_text(text)
    (out / "summary.json").write_text(json.dumps(
        {"steps": steps, "seeds": list(seeds), "modes": list(modes),
         "rows": {f"{n} | {m}": agg for (n, m), agg in rows.items()},
         "tuned": TUNED}, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
