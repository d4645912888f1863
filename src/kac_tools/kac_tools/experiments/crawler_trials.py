"""The crawling-robot experiment's machinery (scripts/experiment_crawler.py, paper Fig. 1): the
method table, each setting's agent parameters, one trial's record, the plan of trials, the two
backends that run them (in-process and ROS 2) with their trial cache, and the summary rows.

A *setting* is a method and a window size N (``critic.window``, Eqs. 27-29; N None for a method
without a window). Trial i of every setting uses seed ``seed + i`` for plant and agent. A trial
is scored by its mean forward speed over the last ``METRIC_WINDOW`` steps, in m/step and as a
fraction of the model's exact optimum (crawler_sim.gait.optimal_gait).

Finished trials are stored under ``OUT/trials/<backend>/<method>_N<N>/seed_NNNN.json`` (the
record itself, :class:`kac_tools.runs.trials.TrialCache` with ``field=None``) and reused when their
``steps`` and ``params_hash`` match.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from kac_tools.paths import ROOT
from kac_tools.runs.progress import Progress
from kac_tools.runs.trials import TrialCache, digest

TASK = "crawler"
METRIC_WINDOW = 1000     # steps at the end of a trial that the metric averages
GAIT_THRESHOLD = 0.5     # a trial "found a gait" above this fraction of the optimum
BLOCK = 100              # learning curves are stored as means over blocks of this many steps
CONFIG_DIR = ROOT / "src" / "kac_controller" / "config"
PARAMS_FILE = CONFIG_DIR / "crawler.yaml"

# Main (Eq. 27) runs with critic.rebuild_every = 0 (no periodic re-computation of the critic's
# matrices), so that every main trial of docs/results_crawler.md shares one configuration: the
# stored paper rows were made that way (docs/results_crawler.md says why). Without rebuilds the
# TD errors matched a correctly rebuilding critic to 3e-13 over 12,000 steps, so this changes
# nothing measurable; override with --set critic.rebuild_every=5000.
MAIN_FIX = {"critic.rebuild_every": 0}
# method key -> (label, controller kind, method's own agent parameters, uses the window)
METHODS = {
    "main": ("main", "kernel_ac_main", dict(MAIN_FIX), True),
    "alternative": ("alternative", "kernel_ac_alternative", {}, True),
    "main_skip": ("main + skip_repeats", "kernel_ac_main",
                  {**MAIN_FIX, "critic.skip_repeats": True}, True),
    "alternative_skip": ("alternative + skip_repeats", "kernel_ac_alternative",
                         {"critic.skip_repeats": True}, True),
    "dqn": ("DQN (numpy, peer)", "dqn", {}, False),
    # the tuned YAMLs as chosen on the tuning seeds, before skip_repeats was added to them
    "main_tuned": ("main, tuned", "kernel_ac_main", {"critic.skip_repeats": False}, True),
    "alternative_tuned": ("alternative, tuned", "kernel_ac_alternative",
                          {"critic.skip_repeats": False}, True),
    # the final configuration: the tuned YAMLs as shipped (skip_repeats on)
    "main_tuned_skip": ("main, tuned + skip_repeats", "kernel_ac_main",
                        {"critic.skip_repeats": True}, True),
    "alternative_tuned_skip": ("alternative, tuned + skip_repeats", "kernel_ac_alternative",
                               {"critic.skip_repeats": True}, True),
}
# Methods whose base parameters come from another agent YAML than crawler.yaml (the tuned
# crawler configurations, src/kac_controller/config/crawler_tuned_*.yaml; docs/results_crawler.md).
METHOD_CONFIG = {"main_tuned": "crawler_tuned_main", "alternative_tuned": "crawler_tuned_alternative",
                 "main_tuned_skip": "crawler_tuned_main",
                 "alternative_tuned_skip": "crawler_tuned_alternative"}
PAPER_METHODS = ("main", "alternative")
TUNED_METHODS = ("main_tuned", "alternative_tuned", "main_tuned_skip", "alternative_tuned_skip")


# ----------------------------------------------------------------------------- parameters

def yaml_params(path: Path = PARAMS_FILE) -> dict:
    """The flat agent parameters of the crawler YAML (what the ROS agent node is started with)."""
    from kac_ros_common.schema import node_parameters
    return node_parameters(path, "kac_agent")


def config_params(name: str) -> dict:
    """The flat agent parameters of src/kac_controller/config/<name>.yaml."""
    return yaml_params(CONFIG_DIR / f"{name}.yaml")


def agent_values(method: str, window: int | None, overrides: dict, base: dict) -> dict:
    """Flat parameters for ``method`` at window ``window``: YAML < method < --set < window,
    restricted to the names the controller kind declares (factory.parameter_specs). The YAML
    is ``base`` (crawler.yaml) unless the method names its own (METHOD_CONFIG)."""
    from kac_controller import factory
    kind = METHODS[method][1]
    if method in METHOD_CONFIG:
        base = config_params(METHOD_CONFIG[method])
    names = {s.name for s in factory.parameter_specs(kind, TASK)}
    values = {k: v for k, v in base.items() if k in names}
    values.update(METHODS[method][2])
    values.update({k: v for k, v in overrides.items() if k in names})
    if METHODS[method][3] and window is not None:
        values["critic.window"] = int(window)
    return dict(sorted(values.items()))


def check_overrides(overrides: dict, methods) -> None:
    """Exit with a message when an override is declared by none of ``methods``' controllers."""
    from kac_controller import factory
    from kac_ros_common.schema import refuse_unknown
    known = set()
    for m in methods:
        known |= {s.name for s in factory.parameter_specs(METHODS[m][1], TASK)}
    try:
        refuse_unknown(overrides, known, f"experiment_crawler: --set for the selected methods "
                                         f"({', '.join(methods)})")
    except ValueError as exc:
        raise SystemExit(str(exc)) from None


def params_hash(values: dict) -> str:
    return digest(values)


def settings(methods, windows) -> list:
    """(method, N) pairs; N is None for methods without a window."""
    out = []
    for m in methods:
        if METHODS[m][3]:
            out += [(m, int(n)) for n in windows]
        else:
            out.append((m, None))
    return out


def setting_name(method: str, window: int | None) -> str:
    return f"{method}_N{window}" if window is not None else method


def references() -> dict:
    """The exact optimum (speed [m/step] and its action cycle) and the random policy's speed."""
    from crawler_sim.gait import optimal_gait, random_policy_speed
    gait = optimal_gait()
    return {"optimum_m_per_step": float(gait.speed), "optimum_cycle_actions": list(gait.actions),
            "random_m_per_step": float(random_policy_speed())}


# ------------------------------------------------------------------------------ trials

def trial_record(ep: dict, method: str, window, seed: int, steps: int, values: dict,
                 optimum: float, backend: str, seconds: float, controller=None) -> dict:
    """The few numbers a trial contributes (speeds in m/step, learning curve in blocks)."""
    d = np.asarray(ep["displacement"], dtype=float)[1:]
    if len(d) != steps:
        raise ValueError(f"{setting_name(method, window)} seed {seed}: {len(d)} steps recorded, "
                         f"expected {steps}")
    last = d[-METRIC_WINDOW:]
    q = np.round(np.asarray(ep["joint_angle"], dtype=float)[1:][-METRIC_WINDOW:], 6)
    distinct = len({tuple(r) for r in q})
    nb = len(d) // BLOCK
    blocks = d[: nb * BLOCK].reshape(nb, BLOCK).mean(axis=1) if nb else np.zeros(0)
    rec = {"method": method, "label": METHODS[method][0], "kind": METHODS[method][1],
           "window": window, "seed": seed, "steps": steps, "backend": backend,
           "params": values, "params_hash": params_hash(values),
           "speed_last": float(last.mean()), "fraction_last": float(last.mean() / optimum),
           "speed_all": float(d.mean()), "distance": float(d.sum()),
           "distinct_states_last": distinct, "trapped": bool(distinct < 3),
           "final_joint_angle": [float(x) for x in np.asarray(ep["joint_angle"])[-1]],
           "block": BLOCK, "block_speed": [float(x) for x in blocks], "seconds": float(seconds)}
    if controller is not None and hasattr(controller, "window_"):
        try:
            w = np.round(np.asarray(controller.window_, dtype=float), 6)
            rec["window_distinct_states"] = len({tuple(r) for r in w})
        except Exception:  # pragma: no cover - informative only
            pass
    return rec


def inprocess_trial(job) -> dict:
    """One trial in-process (kac_tools.runs.inprocess.run_episode); ``job`` = (method, N, seed,
    steps, values, optimum [m/step])."""
    method, window, seed, steps, values, optimum = job
    from kac_tools.runs.inprocess import run_episode
    t0 = time.monotonic()
    ep = run_episode(TASK, METHODS[method][1], steps, seed, values=values)
    return trial_record(ep, method, window, seed, steps, values, optimum, "inprocess",
                        time.monotonic() - t0, controller=ep.get("controller"))


def batched_run(kind: str, seeds, steps: int, values: dict, record: bool = False) -> dict:
    """Trials of one setting (controller ``kind``, flat parameters ``values``), one per seed,
    stepped together in this process: the B learners as one kac_controller.batched.
    BatchedKernelAC, the B plants as look-ups in the plant's own transition table. Each trial
    is the loop of kac_tools.runs.inprocess.run_episode with that seed (plant reset, act, plant step,
    observe, act, ...); the observations, rewards and motor commands are those of the per-trial
    path, taken once per lattice state and action through the same adapter, message
    conversion and task profile. Returns ``displacement`` and ``joint_angle`` per trial (as in
    run_episode's result: step 0 is the reset), ``window`` (each trial's final window states)
    and, with ``record``, each step's ``action_sample``, ``td_error`` and ``value`` (NaN at
    step 0)."""
    from kac_controller import factory
    from kac_controller.batched import BatchedKernelAC
    from kac_controller.interface import Action
    from crawler_sim.plant import action_index
    from kac_tools import tasks
    from kac_tools.runs.inprocess import blank_message, command_message, make_plant
    seeds = [int(s) for s in seeds]
    plant_values, values = tasks.join(TASK, {}, values)
    plant_config = tasks.plant_config(TASK, plant_values)
    if plant_config.angle_noise_std > 0.0:
        raise ValueError("batched crawler trials need a noise-free plant (angle_noise_std 0): "
                         "the observation must be a function of the lattice state")
    runs = [factory.run_config(kind, TASK, values, seed=s) for s in seeds]
    profile = factory.build_profile(runs[0])
    controllers = [factory.build_controller(r) for r in runs]
    for c, s in zip(controllers, seeds):
        c.reset(s)
    learner = BatchedKernelAC(controllers, seeds)
    # the per-trial path's observation, reward and command, once per state and action
    plant = make_plant(TASK, seeds[0], plant_config)
    core = plant.core
    n_states = plant_config.n_states

    def observed(res):
        msg = plant.fill_state(blank_message(), res, episode=1, stamp_ns=0,
                               frame_id=plant.topics.frame_id, fail_safe=False,
                               commands_rejected=0)
        obs, reward = profile.observe(msg)
        return np.asarray(obs.state, dtype=float), float(reward), list(msg.joint_angle), \
            float(msg.displacement)

    obs_of = np.zeros((n_states, learner.d))
    angle_of = np.zeros((n_states, 2))
    for s in range(n_states):
        core.set_state(s)
        obs_of[s], _, angle_of[s], _ = observed(core.hold())
    plant_action = []
    for a in range(learner.n_actions):
        applied = controllers[0].actor.applied(a)
        cmd = command_message(TASK, 0, profile.command(Action(applied=applied,
                                                              sample=np.array([a]))))
        plant_action.append(action_index(tuple(plant.parse_command(cmd))))
    nxt = np.zeros((n_states, learner.n_actions), dtype=np.intp)
    rew = np.zeros((n_states, learner.n_actions))
    disp = np.zeros((n_states, learner.n_actions))
    for s in range(n_states):
        for a, pa in enumerate(plant_action):
            core.set_state(s)
            res = core.step_index(pa)
            nxt[s, a] = res.state_index
            _, rew[s, a], _, disp[s, a] = observed(res)
    start = plant.reset(seeds[0]).state_index
    B = len(seeds)
    state = np.full(B, start, dtype=np.intp)
    states = np.empty((steps + 1, B), dtype=np.intp)
    d_hist = np.zeros((steps + 1, B))
    states[0] = state
    if record:
        acts = np.zeros((steps + 1, B))
        tds = np.full((steps + 1, B), np.nan)
        vals = np.full((steps + 1, B), np.nan)
    a = learner.act(obs_of[state])
    if record:
        acts[0] = a
    for t in range(1, steps + 1):
        d_hist[t] = disp[state, a]
        r = rew[state, a]
        state = nxt[state, a]
        states[t] = state
        td, v = learner.observe(r, obs_of[state])
        a = learner.act(obs_of[state])
        if record:
            acts[t], tds[t], vals[t] = a, td, v
    out = {"displacement": d_hist.T.copy(), "joint_angle": angle_of[states.T],
           "window": [learner.window(b) for b in range(B)], "learner": learner}
    if record:
        out.update(action_sample=acts.T.copy(), td_error=tds.T.copy(), value=vals.T.copy())
    return out


def batched_setting(job) -> list[dict]:
    """The trials of one setting in one process, stepped together (:func:`batched_run`); ``job``
    = (method, N, seeds, steps, values, optimum [m/step]). Each record's ``seconds`` is the
    setting's wall time over its trials."""
    method, window, seeds, steps, values, optimum = job
    t0 = time.monotonic()
    run = batched_run(METHODS[method][1], seeds, steps, values)
    seconds = (time.monotonic() - t0) / len(seeds)
    recs = []
    for b, seed in enumerate(seeds):
        ep = {"displacement": run["displacement"][b], "joint_angle": run["joint_angle"][b]}
        rec = trial_record(ep, method, window, seed, steps, values, optimum, "inprocess",
                           seconds, controller=SimpleNamespace(window_=run["window"][b]))
        rec["batched"] = len(seeds)
        recs.append(rec)
    return recs


class Planned(NamedTuple):
    """One planned trial."""
    method: str
    window: int | None
    seed: int
    values: dict


def plan(methods, windows, trials: int, seed: int, overrides: dict, base: dict) -> list[Planned]:
    """Every setting's ``trials`` trials, seeds ``seed`` .. ``seed + trials - 1``."""
    jobs = []
    for method, window in settings(methods, windows):
        values = agent_values(method, window, overrides, base)
        jobs += [Planned(method, window, seed + i, values) for i in range(trials)]
    return jobs


def cache(out: Path, backend: str) -> TrialCache:
    """The trial records of ``backend`` under OUT/trials/<backend>/."""
    return TrialCache(Path(out) / "trials" / backend, field=None)


def trial_name(method: str, window, seed: int) -> str:
    return f"{setting_name(method, window)}/seed_{seed:04d}.json"


def trial_key(steps: int, values: dict) -> dict:
    """What a stored record must hold to be reused."""
    return {"steps": steps, "params_hash": params_hash(values)}


def load(store: TrialCache, job: Planned, steps: int):
    return store.get(trial_name(job.method, job.window, job.seed), trial_key(steps, job.values))


def save(store: TrialCache, rec: dict) -> None:
    store.put(trial_name(rec["method"], rec["window"], rec["seed"]),
              {"steps": rec["steps"], "params_hash": rec["params_hash"]}, rec)


def _where(jobs: int, ray_address, inprocess: bool) -> str:
    if ray_address:
        return f"on Ray at {ray_address}"
    if not inprocess:
        return f"{jobs} at a time"
    return f"{jobs} at a time ({'in this process' if jobs == 1 else 'local Ray'})"


def run_inprocess(jobs: list[Planned], out: Path, steps: int, optimum: float, n_jobs: int,
                  ray_address=None, batched: bool = False) -> None:
    """The planned trials not yet stored, in-process (kac_tools.runs.sweep): one Ray task per trial
    (kac_tools.runs.inprocess.run_episode), or with ``batched`` one task per setting that steps all
    of its trials together (:func:`batched_setting`; tested equal to the per-trial path, so its
    records go to the same store)."""
    from kac_tools.runs import sweep
    store = cache(out, "inprocess")
    todo = [j for j in jobs if load(store, j, steps) is None]
    unit = "settings batched" if batched else "trials"
    print(f"[crawler] {len(jobs)} trials planned, {len(jobs) - len(todo)} already done, "
          f"{len(todo)} to run x {steps:,} steps, {_where(n_jobs, ray_address, True)} "
          f"(in-process{', one task per setting, its trials batched' if batched else ''})",
          file=sys.stderr)
    if not todo:
        return
    if batched:
        groups: dict = {}
        for j in todo:
            groups.setdefault((j.method, j.window), (j.values, []))[1].append(j.seed)
        # the costliest first (main's factorisation grows with N), so the last task is short
        keys = sorted(groups, key=lambda k: (-(k[1] or 30) * (2 if k[0].startswith("main") else 1),
                                             k[0]))
        tasks = [((m, n, sorted(groups[(m, n)][1]), steps, groups[(m, n)][0], optimum),)
                 for m, n in keys]
        fn, names = batched_setting, [setting_name(m, n) for m, n in keys]
    else:
        # Seed-major order (all settings' trial 0, then trial 1, ...): a run stopped early
        # leaves every setting with the same number of trials (+-1). Within a seed, large N first.
        todo.sort(key=lambda j: (j.seed, -(j.window or 30)))
        tasks = [((j.method, j.window, j.seed, steps, j.values, optimum),) for j in todo]
        fn = inprocess_trial
        names = [f"{setting_name(j.method, j.window)} seed {j.seed}" for j in todo]
    bar = Progress(f"crawler in-process: {unit}", len(tasks))
    done = 0
    try:
        for i, result in sweep.run(fn, tasks, n_jobs, ray_address,
                                   tick=lambda: bar.advance(done, unit), tick_s=5.0):
            recs = result if batched else [result]
            for rec in recs:
                save(store, rec)
            done += 1
            fr = np.array([r["fraction_last"] for r in recs])
            bar.advance(done, f"{unit}; last {names[i]}: {fr.mean():.2f} of optimum"
                              f"{f' (mean of {len(recs)})' if batched else ''}")
    finally:
        sweep.shutdown()
    bar.finish()


def ros_setting(job) -> list[dict]:
    """One setting through real ROS 2 nodes, and its trials' records read back from the bags.
    It runs where the sweep puts it (a Ray worker's main thread, or this process's when
    serial): orchestrate.run installs signal handlers, which needs a main thread."""
    method, window, trials, steps, seed, values, out_dir, domain, optimum = job
    import yaml
    from kac_ros_common.schema import nest
    from kac_tools.reports import analysis
    from kac_tools.runs.orchestrate import RunSpec, run
    # The setting's parameters go in as a parameter file (the YAML's values merged with the
    # method's, --set and N), not as RunSpec.agent_params: orchestrate.run writes agent_params
    # as JSON into the recorder's space-separated, shlex-parsed "open" line, which breaks on
    # the spaces of any non-empty dict (see docs/results_crawler.md).
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / "agent_params.yaml"
    params_file.write_text(yaml.safe_dump({"kac_agent": {"ros__parameters": nest(values)}},
                                          sort_keys=True))
    spec = RunSpec(task=TASK, controller=METHODS[method][1], episodes=trials, steps=steps, seed=seed,
                   out_dir=out_dir, agent_params_file=params_file, agent_params={},
                   domain_id=domain, name=setting_name(method, window))
    t0 = time.monotonic()
    bags = run(spec, progress=False)
    seconds = time.monotonic() - t0
    recs = []
    for i, bag in enumerate(bags):
        ep = analysis.load_episode(bag, with_profiles=False)
        rec = trial_record(ep, method, window, seed + i, steps, values, optimum, "ros",
                           seconds / len(bags))
        rec["bag"] = str(Path(bag).resolve())
        recs.append(rec)
    return recs


def run_ros(jobs: list[Planned], out: Path, trials: int, steps: int, seed: int, optimum: float,
            n_jobs: int, ray_address=None, domain_id: int | None = None) -> None:
    """The settings with a trial not yet stored, each one orchestrate.run (episodes = trials)
    on a ROS domain of its own, one Ray task per setting; bags under OUT/bags/<setting>/."""
    from kac_tools.runs import sweep
    from kac_tools.runs.orchestrate import PLANTS, recorded_steps
    store = cache(out, "ros")
    groups: dict = {}
    for j in jobs:
        groups.setdefault((j.method, j.window), (j.values, []))[1].append(j)
    todo = [(m, n, v) for (m, n), (v, items) in groups.items()
            if any(load(store, j, steps) is None for j in items)]
    print(f"[crawler] {len(groups)} settings, {len(todo)} to run through ROS 2 "
          f"({trials} episodes x {steps:,} steps each, {_where(n_jobs, ray_address, False)})",
          file=sys.stderr)
    if not todo:
        return
    bar = Progress("crawler ros: steps", len(todo) * trials * steps)
    run_dirs = [Path(out) / "bags" / setting_name(m, n) for m, n, _ in todo]
    finished: set = set()
    failures = []

    def show():
        # the bags of running settings (on this machine), whole settings once they are done
        done = sum(trials * steps if i in finished else
                   recorded_steps(d, steps, PLANTS[TASK]["state_topic"]) for i, d in enumerate(run_dirs))
        bar.advance(done, "steps")

    settings_jobs = []
    for i, (m, n, v) in enumerate(todo):
        # each run reserves a free domain itself unless the first one is given
        domain = None if domain_id is None else domain_id + i
        settings_jobs.append(((m, n, trials, steps, seed, v, str(run_dirs[i]), domain, optimum),))
    try:
        for i, recs in sweep.run(ros_setting, settings_jobs, n_jobs, ray_address,
                                 errors="return", tick=show, tick_s=2.0, stop_s=60.0):
            m, n, _ = todo[i]
            if isinstance(recs, sweep.TrialFailed):   # RunFailed or a crash of the worker
                failures.append(f"{setting_name(m, n)}: {recs.cause}")
                continue
            finished.add(i)
            for rec in recs:
                save(store, rec)
            show()
    finally:
        sweep.shutdown()
    bar.finish()
    if failures:
        raise SystemExit("experiment_crawler: settings failed:\n  " + "\n  ".join(failures))


# ---------------------------------------------------------------------------- summary rows

def _stats(fr: np.ndarray) -> dict:
    return {"trials": int(len(fr)), "mean": float(fr.mean()),
            "sd": float(fr.std(ddof=1)) if len(fr) > 1 else 0.0, "median": float(np.median(fr)),
            "min": float(fr.min()), "max": float(fr.max()),
            "found_gait": float(np.mean(fr > GAIT_THRESHOLD))}


def collect(jobs: list[Planned], out: Path, backend: str, steps: int) -> tuple[dict, int]:
    """The stored records of the planned trials, {(method, N): [record]}, and how many of the
    planned trials are not stored."""
    store = cache(out, backend)
    recs: dict = {}
    missing = 0
    for j in jobs:
        rec = load(store, j, steps)
        if rec is None:
            missing += 1
            continue
        recs.setdefault((j.method, j.window), []).append(rec)
    return recs, missing


def setting_rows(recs: dict, optimum: float) -> list[dict]:
    """A summary row per setting: fraction-of-optimum statistics over its trials, speeds
    [m/step], trapped trials, and ``by_steps``: the mean fraction in each 1,000-step block."""
    rows = []
    for (m, n), rs in recs.items():
        rs = sorted(rs, key=lambda r: r["seed"])
        fr = np.array([r["fraction_last"] for r in rs])
        sp = np.array([r["speed_last"] for r in rs])
        row = {"method": m, "label": METHODS[m][0], "window": n, **_stats(fr),
               "speed_mean_m": float(sp.mean()), "speed_sd_m": float(sp.std(ddof=1)) if len(sp) > 1 else 0.0,
               "trapped": int(sum(r["trapped"] for r in rs)),
               "seeds": [r["seed"] for r in rs], "fractions": [float(x) for x in fr],
               "trial_seconds_mean": float(np.mean([r["seconds"] for r in rs]))}
        # learning over training: mean fraction of the optimum in 1,000-step blocks
        per = METRIC_WINDOW // BLOCK
        curves = np.array([r["block_speed"] for r in rs], dtype=float)
        nb = curves.shape[1] // per
        k = curves[:, : nb * per].reshape(len(rs), nb, per).mean(axis=2) / optimum
        row["by_steps"] = {int((i + 1) * METRIC_WINDOW): float(k[:, i].mean()) for i in range(nb)}
        rows.append(row)
    return rows


def reference_rows(reference: Path, steps: int, windows, have: set) -> list:
    """Rows of a stored summary.json (``--reference``) at the selected windows for settings
    that this run has no trials of, marked ``stored``; they must share steps and metric."""
    ref = json.loads(Path(reference).read_text())
    if ref.get("steps") != steps:
        raise SystemExit(f"experiment_crawler: --reference {reference} has {ref.get('steps')} "
                         f"steps per trial, this run {steps}")
    out = []
    for r in ref["rows"]:
        key = (r["method"], r["window"])
        if (r["window"] is None or r["window"] in windows) and key not in have:
            out.append({**r, "stored": str(reference),
                        "by_steps": {int(k): v for k, v in r.get("by_steps", {}).items()}})
    return out


def sort_rows(rows: list[dict]) -> list[dict]:
    """Rows in METHODS order, then by N."""
    order = {m: i for i, m in enumerate(METHODS)}
    return sorted(rows, key=lambda r: (order[r["method"]], r["window"] or 0))


def versions() -> dict:
    """The software a summary was made with (Python, numpy, scipy, matplotlib, the checkout)."""
    out = {"python": platform.python_version(), "numpy": np.__version__,
           "platform": platform.platform()}
    try:
        import scipy
        out["scipy"] = scipy.__version__
    except ImportError:
        pass
    try:
        import matplotlib
        out["matplotlib"] = matplotlib.__version__
    except ImportError:
        pass
    try:
        out["git_commit"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"],
                                           capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "src"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        out["git_dirty_src"] = bool(dirty)
    except (OSError, subprocess.SubprocessError):
        pass
    out["ros_distro"] = os.environ.get("ROS_DISTRO", "")
    return out
