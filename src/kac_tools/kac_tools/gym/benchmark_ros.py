"""One benchmark row per task through ROS, step for step against its in-process run
(``scripts/benchmark_gym.py --through-ros``, docs/benchmarks.md).

For one task, seed and budget of B env steps, three runs of the kernel actor-critic (main
critic, the shipped ``gym_<env>.yaml``):

1. the benchmark's own trial (:func:`kac_tools.gym.benchmark.kernel_trial`), online for B env
   steps and evaluated with the deterministic policy at B (the checkpoint protocol);
2. :func:`kac_tools.runs.inprocess.run_episode` for the same T control steps (T = B plus one
   plant step per env episode that ended before B: the step that starts the next one);
3. the same T steps through ROS: the gym_sim plant node, the agent node and the recorder
   (:func:`kac_tools.runs.orchestrate.run`, one MCAP bag), the agent saving its learner at the end.

Compared: every per-step array of the bag against run 2 (actions sampled and applied, env
and learner rewards, TD errors, values, env steps and returns, ...; the first step and array
where they differ), the env episodes of the bag (return, env step of the end, terminated)
against run 1's, and the deterministic evaluation of the learner the agent saved against run
1's checkpoint evaluation. Wall time and CPU of the in-process runs and wall time of the ROS
run, measured in the same call.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from kac_tools.gym import benchmark as bm

KIND = "kernel_ac_main"
# run_episode's arrays that are measurements of this machine, not of the run
TIMING = ("critic_solve_time",)


def control_steps(episodes: list, budget: int) -> int:
    """The control steps of a run that stops at ``budget`` env steps: one more per env episode
    that ended before it (``episodes``: kernel_trial's [env steps at the end, return,
    terminated])."""
    return int(budget + sum(1 for e in episodes if e[0] < budget))


def compared_keys(ros: dict, local: dict) -> list[str]:
    """The per-step arrays both runs have, timing excluded."""
    n = len(local["step"])
    return sorted(k for k, v in local.items() if isinstance(v, np.ndarray) and v.shape == (n,)
                  and k in ros and k not in TIMING and np.issubdtype(v.dtype, np.number))


def first_difference(ros: dict, local: dict, keys) -> dict | None:
    """The first step where an array differs (NaN equals NaN), with every array that differs
    there; None if all are identical bit for bit."""
    first, where = math.inf, []
    for k in keys:
        a, b = np.asarray(ros[k], dtype=float), np.asarray(local[k], dtype=float)
        if a.shape != b.shape:
            return {"step": 0, "arrays": [k], "why": f"{k}: {a.shape} vs {b.shape} steps"}
        bad = np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))))
        if bad.size and bad[0] <= first:
            where = ([] if bad[0] < first else where) + [(k, float(a[bad[0]]), float(b[bad[0]]))]
            first = int(bad[0])
    if not where:
        return None
    return {"step": first, "arrays": [w[0] for w in where],
            "why": "; ".join(f"{k}: ROS {a!r} vs in-process {b!r}" for k, a, b in where)}


def env_episode_list(ep: dict) -> list:
    """The finished env episodes of a run's arrays as kernel_trial lists them: [env steps at
    the end, return, terminated] (env steps: transitions, the reset steps not counted)."""
    env_steps = np.cumsum(np.asarray(ep["env_step"]) > 0)
    ended = (np.asarray(ep["env_terminated"]) > 0) | (np.asarray(ep["env_truncated"]) > 0)
    return [[int(env_steps[i]), float(ep["env_return"][i]), bool(ep["env_terminated"][i] > 0)]
            for i in np.flatnonzero(ended)]


def saved_learner_returns(env_id: str, values: dict, seed: int, state_file: Path) -> list:
    """The deterministic evaluation (the benchmark's episodes) of a learner saved by the agent."""
    import gymnasium
    from kac_controller import factory
    from kac_controller.persistence import load_controller_state
    run = factory.run_config(KIND, "gym", values, seed=seed)
    profile, ctrl = factory.build_profile(run), factory.build_controller(run)
    load_controller_state(ctrl, state_file)
    policy = bm.KernelPolicy(ctrl, profile, gymnasium.make(env_id).action_space)
    return [float(r) for r in bm.evaluate(env_id, policy)]


def stored_checkpoint(env_id: str, seed: int, budget: int, cache: Path) -> list | None:
    """The evaluation returns at ``budget`` of the benchmark's stored kernel AC main trial of
    this seed (the reported row, OUT/trials/), None if there is none or no such checkpoint."""
    values = bm.params_values(bm.TASKS[env_id].params_file)
    trial = bm.Trial("kernel AC main", env_id, seed, "kernel", (KIND, values),
                     bm.CHECKPOINTS[-1], bm.CHECKPOINTS)
    stored = bm.load_cached(trial, cache)
    got = [e["returns"] for e in (stored or {}).get("evals", []) if e["steps"] == budget]
    return got[0] if got else None


def compare_task(env_id: str, seed: int, budget: int, out: Path,
                 domain_id: int | None = None) -> dict:
    """The three runs of the module docstring for one task; a JSON-able record."""
    from kac_tools.reports import analysis
    from kac_tools.runs.inprocess import run_episode
    from kac_tools.runs.orchestrate import RunSpec, run
    task = bm.TASKS[env_id]
    values = bm.params_values(task.params_file)
    w0 = time.monotonic()
    trial = bm.kernel_trial(env_id, KIND, values, seed, budget, checkpoints=(budget,),
                            diagnose=False)
    trial_wall = time.monotonic() - w0
    trial_eval = trial["evals"][0]["eval_cpu_s"]
    steps = control_steps(trial["episodes"], budget)
    w0, c0 = time.monotonic(), time.process_time()
    local = run_episode("gym", KIND, steps, seed=seed, values=values, episode=1)
    local_wall, local_cpu = time.monotonic() - w0, time.process_time() - c0
    out = Path(out) / env_id
    state_file = out / "learner.npz"
    spec = RunSpec(task="gym", controller=KIND, episodes=1, steps=steps, seed=seed,
                   out_dir=out / "run", domain_id=domain_id,
                   agent_params_file=bm.CONFIG_DIR / task.params_file,
                   agent_params={"state_file": str(state_file)},
                   command_timeout_s=RunSpec.step_timeout_s, name=f"benchmark_{env_id}")
    stepping: list = []
    w0 = time.monotonic()
    bag = run(spec, progress=False, step_seconds=stepping)[0]
    ros_wall = time.monotonic() - w0
    ros = analysis.load_episode(bag, with_profiles=False)
    keys = compared_keys(ros, local)
    diff = first_difference(ros, local, keys)
    ros_episodes = env_episode_list(ros)
    ros_eval = saved_learner_returns(env_id, values, seed, state_file)
    want_eval = trial["evals"][0]["returns"]
    return {
        "env_id": env_id, "seed": seed, "env_steps": budget, "control_steps": steps,
        "bag": str(bag), "arrays": keys, "identical_steps": diff is None,
        "first_difference": diff,
        "env_episodes": len(ros_episodes),
        "identical_env_episodes": ros_episodes == trial["episodes"],
        "identical_to_run_episode_episodes": ros_episodes == env_episode_list(local),
        "eval_returns_ros": ros_eval, "eval_returns_in_process": want_eval,
        "identical_evaluation": ros_eval == want_eval,
        "wall_s": {"ros_run": ros_wall, "ros_stepping": float(sum(stepping)),
                   "in_process_run_episode": local_wall,
                   "in_process_trial": trial_wall, "in_process_trial_eval_cpu": trial_eval},
        "cpu_s": {"in_process_run_episode": local_cpu,
                  "in_process_trial_train": trial["cpu_train_s"]},
    }


def table(records: list[dict]) -> str:
    """The comparison as a markdown table."""
    lines = ["| task | seed | env steps (control steps) | per-step arrays identical | env "
             "episodes identical | evaluation of the agent's saved learner = checkpoint "
             "evaluation | = the stored benchmark trial's | wall s: ROS run (stepping) / "
             "in-process run_episode | ratio ROS / in process |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        d, w = r["first_difference"], r["wall_s"]
        same = "yes" if d is None else f"no: from step {d['step']} ({d['why']})"
        ev = (f"yes ({np.mean(r['eval_returns_ros']):.1f})" if r["identical_evaluation"] else
              f"no: {np.mean(r['eval_returns_ros']):.1f} vs "
              f"{np.mean(r['eval_returns_in_process']):.1f}")
        stored = r.get("eval_returns_stored_trial")
        vs = "-" if stored is None else "yes" if stored == r["eval_returns_ros"] else "no"
        lines.append(
            f"| {r['env_id']} | {r['seed']} | {r['env_steps']:,} ({r['control_steps']:,}) | "
            f"{same} ({len(r['arrays'])} arrays) | "
            f"{'yes' if r['identical_env_episodes'] else 'no'} ({r['env_episodes']}) | {ev} | "
            f"{vs} | "
            f"{w['ros_run']:.1f} ({w['ros_stepping']:.1f}) / {w['in_process_run_episode']:.1f} "
            f"| {w['ros_run'] / w['in_process_run_episode']:.1f}x "
            f"({w['ros_stepping'] / w['in_process_run_episode']:.1f}x) |")
    return "\n".join(lines)


def main(tasks, seed: int, budget: int, out: Path, run_now: bool = True) -> int:
    """Every task through ROS and in process; OUT/through_ros/{<env>.json, tables.md}, each
    beside the stored benchmark trial of that seed in OUT/trials/ where there is one.
    ``run_now`` false: the table from the records already stored (a task without one is left
    out). Exit 1 if any task is not identical."""
    out = Path(out) / "through_ros"
    out.mkdir(parents=True, exist_ok=True)
    records = []
    for env_id in tasks:
        path = out / f"{env_id}.json"
        if run_now:
            r = compare_task(env_id, seed, budget, out)
        else:
            r = json.loads(path.read_text()) if path.exists() else {}
            if (r.get("seed"), r.get("env_steps")) != (seed, budget):
                continue
        r["eval_returns_stored_trial"] = stored_checkpoint(env_id, seed, budget, out.parent)
        path.write_text(json.dumps(r, indent=1))
        records.append(r)
        print(table([r]).splitlines()[-1], flush=True)
    text = (f"# Through ROS vs in process: kernel AC main, seed {seed}, {budget:,} env steps "
            "per task\n\n" + table(records) + "\n")
    (out / "tables.md").write_text(text)
    print(text)
    ok = all(r["identical_steps"] and r["identical_env_episodes"] and
             r["identical_evaluation"] for r in records)
    return 0 if ok and records else 1
