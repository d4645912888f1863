#!/usr/bin/env python3
"""The crawling-robot experiment of the paper (Fig. 1): average speed vs window size N.

    python scripts/experiment_crawler.py                       # 20 trials x 20,000 steps, main + alternative
    python scripts/experiment_crawler.py --methods main alternative main_skip alternative_skip dqn
    python scripts/experiment_crawler.py --trials 2 --windows 5 25 --steps 300 --out /tmp/c   # a quick look
    python scripts/experiment_crawler.py --analyze-only        # tables and figures from finished trials
    python scripts/experiment_crawler.py --seed 21 --methods main_tuned_skip alternative_tuned_skip dqn \
        --windows 15 25 40 60 --reference docs/figures/crawler/summary.json   # the final Fig. 1
    python scripts/experiment_crawler.py --backend ros --trials 2 --windows 25 --steps 500 --out /tmp/cr

Settings: method x window size N (default N in 5 10 15 25 40 60). Methods: ``main``
(kernel_ac_main, Eq. 27) and ``alternative`` (kernel_ac_alternative, Eq. 29) as in the paper;
beyond the paper ``main_skip`` / ``alternative_skip`` (the same with critic.skip_repeats=true, the
corner-trap remedy of docs/learning_core.md), ``dqn`` (the project's numpy DQN; it has no
window, so it is one setting), and the tuned crawler configurations, whose base parameters are
src/kac_controller/config/crawler_tuned_main.yaml and crawler_tuned_alternative.yaml instead of
crawler.yaml (docs/results_crawler.md): ``main_tuned_skip`` / ``alternative_tuned_skip`` are those
files as shipped (the final configuration, critic.skip_repeats=true), ``main_tuned`` /
``alternative_tuned`` the same with critic.skip_repeats=false (as chosen on the tuning seeds). ``--reference
SUMMARY`` adds the rows of a stored summary.json (same steps) for selected settings that have no
trials in this run, marked "(stored)" in the tables, e.g. the published 20-trial paper rows. Each setting runs ``--trials`` independent trials; trial i uses
seed ``--seed`` + i for plant and agent, the same seeds for every setting; every trial starts with
all links horizontal (the plant's reset) and a fresh learner. Agent parameters: the crawler YAML
(src/kac_controller/config/crawler.yaml: gamma 0.95, 7 x 7 RBF actor features of width 1/6 + bias,
actor alpha 0.005, reward in cm), then the method's own settings, then ``--set`` overrides, then
critic.window = N.

Metric: the average forward speed over the last 1,000 steps of a trial, in m/step and as a
fraction of the model's exact optimum (crawler_sim.gait.optimal_gait, 0.0123631 m/step); the
uniformly random policy's exact speed (crawler_sim.gait.random_policy_speed) is 0. A trial
"found a gait" when it reaches > 50 % of the optimum; it is "trapped" when it visited fewer than
3 distinct joint states in its last 1,000 steps (the corner trap: the arm held at a joint limit).

Backends. ``--backend inprocess`` (default) runs kac_tools.inprocess.run_episode: the exact
control loop of the ROS system (same factory, profile, message conversion and learner status),
one trial per Ray task (kac_tools.sweep: ``--jobs`` at a time on a local Ray, or on a cluster
with ``--ray-address``; ``--jobs 1`` runs them in this process). It is the default because the
full experiment is 240 trials x 20,000 steps = 4.8 million lockstep steps: through DDS (plant,
agent and recorder as ROS 2 processes, about 400-1000 steps/s on this shared 2-core machine)
that would take well over an hour (2-3 h), in-process about 15-25 min. ``--backend ros`` runs each setting through
kac_tools.orchestrate.run (one run per setting, episodes = trials, seed = --seed, one Ray task per
setting, each run on a ROS domain of its own) and records one MCAP bag per trial under
OUT/bags/<method>_N<N>/episode_NNN; the task reads the metrics back from its bags. Use it for
small configurations or to spot-check the in-process numbers. On a cluster the bags stay on the
node that ran the setting (the trial JSONs come back to this machine).

Every finished trial is stored as JSON under OUT/trials/<backend>/ (so an interrupted run
resumes and ``--analyze-only`` works); a stored trial is reused only if its steps and parameters
match. Outputs in OUT (default results/crawler): table.md, table.csv, table_by_steps.md (mean
fraction of the optimum in 1,000-step blocks at several points of training: is T long enough?),
summary.json, fig1_speed_vs_window.png (paper methods), fig1_all_methods.png (when the
extra methods ran), fig_learning_curves.png.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # tiny matrices: threads only oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
for _pkg in ("kac_controller", "crawler_sim", "tunnel_sim", "kac_tools"):  # fallback when not sourced
    sys.path.append(str(ROOT / "src" / _pkg))

import numpy as np  # noqa: E402

TASK = "crawler"
WINDOWS = (5, 10, 15, 25, 40, 60)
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
LEARNING_CURVE_N = (15, 25, 60)  # settings shown in the learning-curve figure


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
    from kac_controller import factory
    known = set()
    for m in methods:
        known |= {s.name for s in factory.parameter_specs(METHODS[m][1], TASK)}
    from kac_ros_common.schema import refuse_unknown
    try:
        refuse_unknown(overrides, known, f"experiment_crawler: --set for the selected methods "
                                         f"({', '.join(methods)})")
    except ValueError as exc:
        raise SystemExit(str(exc)) from None


def params_hash(values: dict) -> str:
    return hashlib.sha1(json.dumps(values, sort_keys=True).encode()).hexdigest()[:10]


def settings(methods, windows):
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


# ------------------------------------------------------------------------- references

def references() -> dict:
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


def _inprocess_job(job):
    method, window, seed, steps, values, optimum = job
    from kac_tools.inprocess import run_episode
    t0 = time.monotonic()
    ep = run_episode(TASK, METHODS[method][1], steps, seed, values=values)
    return trial_record(ep, method, window, seed, steps, values, optimum, "inprocess",
                        time.monotonic() - t0, controller=ep.get("controller"))


def trial_path(out: Path, backend: str, method: str, window, seed: int) -> Path:
    return out / "trials" / backend / setting_name(method, window) / f"seed_{seed:04d}.json"


def load_trial(path: Path, steps: int, values: dict):
    if not path.exists():
        return None
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if rec.get("steps") != steps or rec.get("params_hash") != params_hash(values):
        return None
    return rec


def save_trial(path: Path, rec: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(rec))
    tmp.replace(path)


def plan(args, base: dict, overrides: dict, optimum: float):
    """All trials: (method, N, seed, values, cache path)."""
    jobs = []
    for method, window in settings(args.methods, args.windows):
        values = agent_values(method, window, overrides, base)
        for i in range(args.trials):
            seed = args.seed + i
            jobs.append((method, window, seed, values,
                         trial_path(args.out, args.backend, method, window, seed)))
    return jobs


class Bar:
    def __init__(self, total: int, label: str):
        self.total, self.label, self.t0 = total, label, time.monotonic()
        self.tty = sys.stderr.isatty()
        self._last = -1.0

    def show(self, done: float, note: str = "", force: bool = False) -> None:
        el = time.monotonic() - self.t0
        rate = done / el if el > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        text = (f"[{self.label}] {done:,.0f}/{self.total:,} {note} | {el / 60:.1f} min, "
                f"ETA {eta / 60:.1f} min")
        if self.tty:
            sys.stderr.write("\r" + text.ljust(110))
        elif force or el - self._last >= 30 or done >= self.total:
            self._last = el
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def finish(self) -> None:
        if self.tty:
            sys.stderr.write("\n")


def run_inprocess(args, jobs, optimum: float) -> None:
    from kac_tools import sweep
    todo = [j for j in jobs if load_trial(j[4], args.steps, j[3]) is None]
    where = f"on Ray at {args.ray_address}" if args.ray_address else \
        f"{args.jobs} at a time ({'in this process' if args.jobs == 1 else 'local Ray'})"
    print(f"[crawler] {len(jobs)} trials planned, {len(jobs) - len(todo)} already done, "
          f"{len(todo)} to run x {args.steps:,} steps, {where} (in-process)", file=sys.stderr)
    if not todo:
        return
    # Seed-major order (all settings' trial 0, then trial 1, ...): a run stopped early leaves
    # every setting with the same number of trials (+-1). Within a seed, large N first.
    todo.sort(key=lambda j: (j[2], -(j[1] or 30)))
    bar = Bar(len(todo), "crawler in-process: trials")
    done = 0
    trials = [((m, n, s, args.steps, v, optimum),) for m, n, s, v, _ in todo]
    try:
        for i, rec in sweep.run(_inprocess_job, trials, args.jobs, args.ray_address,
                                tick=lambda: bar.show(done, "trials"), tick_s=5.0):
            m, n, s, _, p = todo[i]
            save_trial(p, rec)
            done += 1
            bar.show(done, f"trials; last {setting_name(m, n)} seed {s}: "
                           f"{rec['fraction_last']:.2f} of optimum")
    finally:
        sweep.shutdown()
    bar.finish()


def _ros_job(job):
    """One setting through real ROS 2 nodes, and its trials' records read back from the bags.
    It runs where the sweep puts it (a Ray worker's main thread, or this process's when
    serial): orchestrate.run installs signal handlers, which needs a main thread."""
    method, window, trials, steps, seed, values, out_dir, domain, optimum = job
    import yaml
    from kac_tools import analysis
    from kac_tools.orchestrate import RunSpec, run
    # The setting's parameters go in as a parameter file (the YAML's values merged with the
    # method's, --set and N), not as RunSpec.agent_params: orchestrate.run writes agent_params
    # as JSON into the recorder's space-separated, shlex-parsed "open" line, which breaks on
    # the spaces of any non-empty dict (see docs/results_crawler.md).
    from kac_ros_common.schema import nest
    nested = nest(values)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / "agent_params.yaml"
    params_file.write_text(yaml.safe_dump({"kac_agent": {"ros__parameters": nested}}, sort_keys=True))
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


def run_ros(args, jobs, optimum: float) -> None:
    from kac_tools import sweep
    from kac_tools.orchestrate import PLANTS, recorded_steps
    groups: dict = {}
    for m, n, s, v, p in jobs:
        groups.setdefault((m, n), (v, []))[1].append((s, p))
    todo = [(m, n, v) for (m, n), (v, items) in groups.items()
            if any(load_trial(p, args.steps, v) is None for _, p in items)]
    where = f"on Ray at {args.ray_address}" if args.ray_address else f"{args.jobs} at a time"
    print(f"[crawler] {len(groups)} settings, {len(todo)} to run through ROS 2 "
          f"({args.trials} episodes x {args.steps:,} steps each, {where})", file=sys.stderr)
    if not todo:
        return
    bar = Bar(len(todo) * args.trials * args.steps, "crawler ros: steps")
    run_dirs = [args.out / "bags" / setting_name(m, n) for m, n, _ in todo]
    finished: set = set()
    failures = []

    def show():
        # the bags of running settings (on this machine), whole settings once they are done
        done = sum(args.trials * args.steps if i in finished else
                   recorded_steps(d, args.steps, PLANTS[TASK]["state_topic"]) for i, d in enumerate(run_dirs))
        bar.show(done, "steps")

    settings_jobs = []
    for i, (m, n, v) in enumerate(todo):
        # each run reserves a free domain itself unless the first one is given
        domain = None if args.domain_id is None else args.domain_id + i
        settings_jobs.append(((m, n, args.trials, args.steps, args.seed, v, str(run_dirs[i]),
                               domain, optimum),))
    try:
        for i, recs in sweep.run(_ros_job, settings_jobs, args.jobs, args.ray_address,
                                 errors="return", tick=show, tick_s=2.0, stop_s=60.0):
            m, n, _ = todo[i]
            if isinstance(recs, sweep.TrialFailed):   # RunFailed or a crash of the worker
                failures.append(f"{setting_name(m, n)}: {recs.cause}")
                continue
            finished.add(i)
            for rec in recs:
                save_trial(trial_path(args.out, "ros", m, n, rec["seed"]), rec)
            show()
    finally:
        sweep.shutdown()
    bar.finish()
    if failures:
        raise SystemExit("experiment_crawler: settings failed:\n  " + "\n  ".join(failures))


# ---------------------------------------------------------------------------- analysis

def _stats(fr: np.ndarray) -> dict:
    return {"trials": int(len(fr)), "mean": float(fr.mean()),
            "sd": float(fr.std(ddof=1)) if len(fr) > 1 else 0.0, "median": float(np.median(fr)),
            "min": float(fr.min()), "max": float(fr.max()),
            "found_gait": float(np.mean(fr > GAIT_THRESHOLD))}


def collect(args, jobs):
    recs: dict = {}
    missing = 0
    for m, n, s, v, p in jobs:
        rec = load_trial(p, args.steps, v)
        if rec is None:
            missing += 1
            continue
        recs.setdefault((m, n), []).append(rec)
    return recs, missing


def analyze(args, jobs, refs: dict, runtime_s: float | None) -> dict:
    opt, rnd = refs["optimum_m_per_step"], refs["random_m_per_step"]
    recs, missing = collect(args, jobs)
    if not recs:
        raise SystemExit(f"experiment_crawler: no finished trials in {args.out / 'trials' / args.backend}")
    if missing:
        print(f"[crawler] note: {missing} planned trials are not finished; the table uses what exists",
              file=sys.stderr)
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
        k = curves[:, : nb * per].reshape(len(rs), nb, per).mean(axis=2) / opt
        row["by_steps"] = {int((i + 1) * METRIC_WINDOW): float(k[:, i].mean()) for i in range(nb)}
        rows.append(row)
    if getattr(args, "reference", None):
        rows += reference_rows(args, {(r["method"], r["window"]) for r in rows})
    order = {m: i for i, m in enumerate(METHODS)}
    rows.sort(key=lambda r: (order[r["method"]], r["window"] or 0))

    # tables
    head = ("| method | N | trials | mean fraction of optimum | sd | median | found a gait (> 50 %) "
            "| trapped | mean speed [mm/step] |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']}{' (stored)' if r.get('stored') else ''} | "
                     f"{r['window'] if r['window'] is not None else '-'} | {r['trials']} | "
                     f"{r['mean']:.3f} | {r['sd']:.3f} | {r['median']:.3f} | "
                     f"{round(r['found_gait'] * r['trials'])}/{r['trials']} | {r['trapped']}/{r['trials']} | "
                     f"{1000 * r['speed_mean_m']:.2f} ± {1000 * r['speed_sd_m']:.2f} |")
    table = "\n".join(lines)
    (args.out / "table.md").write_text(
        f"Crawler, {args.steps:,} steps per trial, metric = mean speed over the last {METRIC_WINDOW:,} "
        f"steps as a fraction of the exact optimum {opt:.7f} m/step (random policy: {rnd:.2g} m/step); "
        f"backend {args.backend}; seeds {args.seed}..{args.seed + args.trials - 1}.\n\n" + table + "\n")
    csv = ["method,label,window,trials,mean_fraction,sd_fraction,median_fraction,min_fraction,"
           "max_fraction,found_gait,trapped,speed_mean_m_per_step,speed_sd_m_per_step"]
    for r in rows:
        csv.append(",".join(str(x) for x in (
            r["method"], f"\"{r['label']}\"", r["window"] if r["window"] is not None else "",
            r["trials"], f"{r['mean']:.6f}", f"{r['sd']:.6f}", f"{r['median']:.6f}", f"{r['min']:.6f}",
            f"{r['max']:.6f}", f"{r['found_gait']:.4f}", r["trapped"], f"{r['speed_mean_m']:.8f}",
            f"{r['speed_sd_m']:.8f}")))
    (args.out / "table.csv").write_text("\n".join(csv) + "\n")
    marks = sorted({s for r in rows for s in r["by_steps"]})
    show = [s for s in marks if s in (1000, 2000, 5000, 10000, 15000, 20000, 30000, 40000)] or marks
    if marks and marks[-1] not in show:
        show.append(marks[-1])
    bl = ["| method | N | " + " | ".join(f"steps {s - METRIC_WINDOW + 1:,}-{s:,}" for s in show) + " |",
          "|---|---|" + "---|" * len(show)]
    for r in rows:
        bl.append(f"| {r['label']}{' (stored)' if r.get('stored') else ''} | {r['window'] if r['window'] is not None else '-'} | " +
                  " | ".join(f"{r['by_steps'].get(s, float('nan')):.3f}" for s in show) + " |")
    by_steps = "\n".join(bl) if show else "(trials shorter than 1,000 steps: no blocks)"
    (args.out / "table_by_steps.md").write_text(
        "Mean fraction of the optimum in 1,000-step blocks during training (all trials).\n\n"
        + by_steps + "\n")

    # figures
    results = {}
    for r in rows:
        if r["window"] is not None:
            results.setdefault(r["label"], {})[r["window"]] = [f * opt for f in r["fractions"]]
    paper = {METHODS[m][0]: results[METHODS[m][0]] for m in PAPER_METHODS if METHODS[m][0] in results}
    figs = []
    if paper:
        figs.append(fig_window(paper, args.out / "fig1_speed_vs_window.png", opt, rnd))
    if len(results) > len(paper):
        figs.append(fig_window(results, args.out / "fig1_all_methods.png", opt, rnd))
    tuned = {METHODS[m][0]: results[METHODS[m][0]] for m in PAPER_METHODS + TUNED_METHODS
             if METHODS[m][0] in results}
    if any(METHODS[m][0] in results for m in TUNED_METHODS):
        peer = next((r for r in rows if r["method"] == "dqn"), None)
        figs.append(fig_tuned(tuned, args.out / "fig1_tuned_vs_paper.png", opt,
                              peer["mean"] if peer else None, args.steps))
    figs.append(fig_learning_curves(recs, args.out / "fig_learning_curves.png", opt))

    summary = {
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]) if sys.argv else "",
        "backend": args.backend, "trials": args.trials, "steps": args.steps,
        "windows": list(args.windows), "methods": list(args.methods),
        "seeds": list(range(args.seed, args.seed + args.trials)),
        "metric": f"mean displacement per step over the last {METRIC_WINDOW} steps",
        "gait_threshold": GAIT_THRESHOLD, "references": refs,
        "agent_params": {setting_name(m, n): agent_values(m, n, args.overrides, args.base)
                         for m, n in settings(args.methods, args.windows)},
        "rows": rows, "missing_trials": missing, "runtime_s": runtime_s,
        "versions": versions(), "figures": [str(Path(f).name) for f in figs],
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(table)
    print()
    print(by_steps)
    return summary


def reference_rows(args, have: set) -> list:
    """Rows of a stored summary.json (``--reference``) at the selected windows for settings
    that this run has no trials of, marked ``stored``; they must share steps and metric."""
    ref = json.loads(Path(args.reference).read_text())
    if ref.get("steps") != args.steps:
        raise SystemExit(f"experiment_crawler: --reference {args.reference} has {ref.get('steps')} "
                         f"steps per trial, this run {args.steps}")
    out = []
    for r in ref["rows"]:
        key = (r["method"], r["window"])
        if (r["window"] is None or r["window"] in args.windows) and key not in have:
            out.append({**r, "stored": str(args.reference),
                        "by_steps": {int(k): v for k, v in r.get("by_steps", {}).items()}})
    return out


def fig_window(results: dict, path: Path, optimum: float, random_speed: float) -> Path:
    """Fig. 1 (figures.fig_crawler_window)."""
    from kac_tools import figures
    return figures.fig_crawler_window(results, path, optimum, random_speed)


def fig_tuned(results: dict, path: Path, optimum: float, peer_fraction, steps: int) -> Path:
    """Fig. 1 with the paper-setting and the tuned rows: mean fraction of the optimum vs N
    (markers), interquartile range (bars), every trial (dots), the DQN peer's mean (dashed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    styles = {"main": ("C0", "o", ":"), "alternative": ("C1", "s", ":"),
              "main, tuned": ("C0", "o", "-"), "alternative, tuned": ("C1", "s", "-"),
              "main, tuned + skip_repeats": ("C2", "o", "--"),
              "alternative, tuned + skip_repeats": ("C4", "s", "--")}
    for k, (label, by_n) in enumerate(results.items()):
        color, marker, ls = styles.get(label, (f"C{k + 2}", "^", "-"))
        ns = sorted(by_n)
        fr = [np.asarray(by_n[n]) / optimum for n in ns]
        mean = np.array([f.mean() for f in fr])
        q1 = np.array([np.percentile(f, 25) for f in fr])
        q3 = np.array([np.percentile(f, 75) for f in fr])
        off = (k - (len(results) - 1) / 2) * 0.5
        x = np.array(ns, float) + off
        ax.errorbar(x, mean, yerr=[np.clip(mean - q1, 0, None), np.clip(q3 - mean, 0, None)],
                    color=color, marker=marker, ls=ls, lw=1.4, capsize=3,
                    label=f"{label} (mean, IQR; {len(fr[0])} trials)")
        for xi, f in zip(x, fr):
            ax.plot(np.full(len(f), xi), f, ".", color=color, alpha=0.25, ms=3)
    if peer_fraction is not None:
        ax.axhline(peer_fraction, color="C3", ls="--", lw=1.2,
                   label=f"DQN (numpy, peer): {peer_fraction:.2f}")
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label="exact optimum")
    ax.axhline(0.0, color="gray", ls=":", lw=0.8)
    ax.set_xlabel("window size N [transitions]")
    ax.set_ylabel(f"speed / optimum, last 1,000 of {steps:,} steps")
    ax.set_title("Crawler, Fig. 1: paper setting (dotted), tuned (solid), tuned + skip_repeats (dashed)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_learning_curves(recs: dict, path: Path, optimum: float, smooth: int = 10) -> Path:
    """Moving-average speed over training (fraction of the optimum), mean over trials with the
    interquartile band, for a few settings."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from kac_tools.figures import moving_average
    chosen = []
    for (m, n) in recs:
        if n is None or n in LEARNING_CURVE_N:
            chosen.append((m, n))
    if not chosen:  # small configurations: show whatever exists
        chosen = list(recs)
    methods = [m for m in METHODS if any(c[0] == m for c in chosen)]
    fig, axes = plt.subplots(1, len(methods), figsize=(5.2 * len(methods), 4.2), squeeze=False,
                             sharey=True)
    for ax, m in zip(axes[0], methods):
        for (mm, n) in sorted((c for c in chosen if c[0] == m), key=lambda c: c[1] or 0):
            rs = recs[(mm, n)]
            curves = np.array([moving_average(np.asarray(r["block_speed"]) / optimum, smooth)
                               for r in rs])
            block = rs[0]["block"]
            x = (np.arange(curves.shape[1]) + 1) * block
            label = f"N = {n}" if n is not None else "all"
            ax.plot(x, np.nanmean(curves, axis=0), lw=1.3, label=f"{label} (mean of {len(rs)})")
            if len(rs) > 1:
                with np.errstate(all="ignore"):
                    lo, hi = np.nanpercentile(curves, 25, axis=0), np.nanpercentile(curves, 75, axis=0)
                ax.fill_between(x, lo, hi, alpha=0.15)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="exact optimum")
        ax.axhline(0.0, color="gray", ls=":", lw=1, label="random policy")
        ax.set_title(METHODS[m][0], fontsize=10)
        ax.set_xlabel("control step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel(f"speed / optimum ({smooth * BLOCK}-step moving mean; IQR band)")
    fig.suptitle("Crawler learning curves (mean over trials)", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def versions() -> dict:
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


# --------------------------------------------------------------------------------- main

def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--trials", type=int, default=20, help="independent trials per setting")
    p.add_argument("--steps", type=int, default=20000, help="control steps per trial (T)")
    p.add_argument("--seed", type=int, default=1, help="trial i uses seed SEED + i (every setting)")
    p.add_argument("--windows", type=int, nargs="+", default=list(WINDOWS), help="window sizes N")
    p.add_argument("--methods", nargs="+", default=list(PAPER_METHODS), choices=list(METHODS))
    p.add_argument("--backend", choices=("inprocess", "ros"), default="inprocess")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "crawler")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="agent parameter override for every setting, e.g. critic.gamma=0.9")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the first ROS run")
    p.add_argument("--analyze-only", action="store_true", help="no new trials: tables and figures")
    p.add_argument("--reference", type=Path, help="a stored summary.json whose rows fill in "
                   "selected settings that have no trials here (e.g. the published paper rows)")
    from kac_tools import sweep
    sweep.add_arguments(p)
    args = p.parse_args(argv)
    if args.trials < 1 or args.steps < METRIC_WINDOW // 10 or args.jobs < 1:
        p.error("--trials and --jobs must be >= 1, --steps >= 100")
    if any(n < 1 for n in args.windows):
        p.error("--windows must be >= 1")
    from run_experiment import _pairs
    args.overrides = _pairs(args.set, "--set")
    check_overrides(args.overrides, args.methods)
    args.base = yaml_params()
    args.out.mkdir(parents=True, exist_ok=True)
    refs = references()
    jobs = plan(args, args.base, args.overrides, refs["optimum_m_per_step"])
    t0 = time.monotonic()
    runtime = None
    if not args.analyze_only:
        if args.backend == "inprocess":
            run_inprocess(args, jobs, refs["optimum_m_per_step"])
        else:
            run_ros(args, jobs, refs["optimum_m_per_step"])
        runtime = time.monotonic() - t0
        print(f"[crawler] trials finished in {runtime / 60:.1f} min", file=sys.stderr)
    analyze(args, jobs, refs, runtime)
    print(f"[crawler] tables and figures in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
