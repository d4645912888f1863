"""Machinery of the standard-benchmark comparison (scripts/benchmark_gym.py, docs/benchmarks.md):
the tasks, the protocol constants, one trial per learner (kernel actor-critic through the
system's own gym plant and profile; Stable-Baselines3; the random policy), checkpoint
evaluation, a per-trial JSON cache and the summaries. Pure Python (gymnasium, numpy; torch and
stable_baselines3 only inside :func:`sb3_trial`), no rclpy.

Protocol
--------
- Online learning from the first env step; one run of ``budget`` env steps spans many env
  episodes. "Env steps" count ``env.step`` calls (the plant's extra control step that starts
  a new env episode after a terminal or truncated state is not one).
- At each checkpoint (``CHECKPOINTS``, env steps) the learner is evaluated with its
  deterministic policy: kernel AC on a deep copy of the controller with learning and
  exploration off (``greedy_action``: the Gaussian mean, the most probable Gibbs action);
  SB3 with ``predict(deterministic=True)`` (observations normalised with the frozen
  VecNormalize statistics where the zoo normalises). ``EVAL_EPISODES`` episodes on a fresh
  env, episode k reset with seed ``EVAL_ENV_SEED + k`` (the same for every learner,
  checkpoint and run seed, and apart from the training env's seed stream). Score: mean return
  over those episodes (SB3's ``evaluate_policy`` convention).
- Steps to threshold: the first checkpoint whose evaluation mean reaches the task's threshold
  (None if none does), and the env step at which the mean of the last 10 finished training
  episodes first reaches it (the online, exploring policy).
- Compute: process CPU seconds of the training part (evaluations excluded) per 1,000 env
  steps, learning included.
"""
from __future__ import annotations

import copy
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from kac_tools.paths import ROOT
from kac_tools.runs.trials import TrialCache, digest, slug

CHECKPOINTS = (5_000, 20_000, 50_000, 100_000)
TUNE_SEEDS = (101, 102, 103)          # settings are chosen on these only
EVAL_SEEDS = tuple(range(1, 11))      # the reported runs (training seed = env seed stream)
EVAL_EPISODES = 10
EVAL_ENV_SEED = 1_000_000             # evaluation episode k: env.reset(seed=EVAL_ENV_SEED + k)
CURVE_WINDOW = 10                     # training episodes in the moving mean of the curve
CONFIG_DIR = ROOT / "src" / "kac_controller" / "config"
KERNEL_KINDS = ("kernel_ac_main", "kernel_ac_alternative", "kernel_ac_lstd")


@dataclass(frozen=True)
class Task:
    env_id: str
    threshold: float
    discrete: bool
    params_file: str                     # src/kac_controller/config/<file>
    zoo_score: tuple                     # (algo, mean, std, training steps): RL Zoo benchmark.md
    sb3_algos: tuple = ()


# Published scores: RL Baselines3 Zoo, benchmark.md (the best listed row per env id).
TASKS = {
    "CartPole-v1": Task("CartPole-v1", 475.0, True, "gym_cartpole.yaml",
                        ("DQN", 500.0, 0.0, 50_000), ("ppo", "a2c", "dqn")),
    "Acrobot-v1": Task("Acrobot-v1", -100.0, True, "gym_acrobot.yaml",
                       ("DQN", -76.6, 11.8, 100_000), ("ppo", "a2c", "dqn")),
    "Pendulum-v1": Task("Pendulum-v1", -200.0, False, "gym_pendulum.yaml",
                        ("SAC", -157.0, 88.7, 20_000), ("ppo", "a2c", "sac", "td3")),
    "MountainCarContinuous-v0": Task("MountainCarContinuous-v0", 90.0, False,
                                     "gym_mountaincarcontinuous.yaml",
                                     ("SAC", 94.7, 1.1, 50_000), ("ppo", "a2c", "sac", "td3")),
}
# Every zoo row of benchmark.md for these ids (algo -> (mean, std, training steps)).
ZOO_SCORES = {
    "CartPole-v1": {"DQN": (500.0, 0.0, 50_000), "PPO": (500.0, 0.0, 100_000),
                    "A2C": (500.0, 0.0, 500_000)},
    "Acrobot-v1": {"DQN": (-76.6, 11.8, 100_000), "PPO": (-73.5, 18.2, 1_000_000),
                   "A2C": (-83.4, 17.2, 500_000)},
    "Pendulum-v1": {"SAC": (-157.0, 88.7, 20_000), "TD3": (-151.9, 90.2, 20_000),
                    "PPO": (-172.2, 104.2, 100_000), "A2C": (-163.0, 103.2, 1_000_000)},
    "MountainCarContinuous-v0": {"SAC": (94.7, 1.1, 50_000), "PPO": (88.3, 2.6, 20_000),
                                 "A2C": (91.2, 0.3, 100_000), "TD3": (93.5, 0.1, 300_000)},
}

# RL Zoo's tuned hyperparameters for these ids: rl-baselines3-zoo, hyperparams/{ppo,a2c,dqn,
# sac,td3}.yml (commit 22e3ff2450fd92033f7f032915e1f64894a09584), without n_timesteps and
# policy ('MlpPolicy'). Zoo conventions kept: n_envs (vectorised envs), normalize
# (VecNormalize of observations and rewards, gamma = the algorithm's), lin_X = a linear
# schedule from X to 0, policy_kwargs as the zoo's Python expression, noise_type/noise_std
# (TD3's action noise).
ZOO = {
    ("ppo", "CartPole-v1"): dict(n_envs=8, n_steps=32, batch_size=256, gae_lambda=0.8,
                                 gamma=0.98, n_epochs=20, ent_coef=0.0,
                                 learning_rate="lin_0.001", clip_range="lin_0.2"),
    ("ppo", "Acrobot-v1"): dict(normalize=True, n_envs=16, n_steps=256, gae_lambda=0.94,
                                gamma=0.99, n_epochs=4, ent_coef=0.0),
    ("ppo", "Pendulum-v1"): dict(n_envs=4, n_steps=1024, gae_lambda=0.95, gamma=0.9,
                                 n_epochs=10, ent_coef=0.0, learning_rate=1e-3, clip_range=0.2,
                                 use_sde=True, sde_sample_freq=4),
    ("ppo", "MountainCarContinuous-v0"): dict(
        normalize=True, n_envs=1, batch_size=256, n_steps=8, gamma=0.9999,
        learning_rate=7.77e-05, ent_coef=0.00429, clip_range=0.1, n_epochs=10, gae_lambda=0.9,
        max_grad_norm=5, vf_coef=0.19, use_sde=True,
        policy_kwargs="dict(log_std_init=-3.29, ortho_init=False)"),
    ("a2c", "CartPole-v1"): dict(n_envs=8, ent_coef=0.0),
    ("a2c", "Acrobot-v1"): dict(normalize=True, n_envs=16, ent_coef=0.0),
    ("a2c", "Pendulum-v1"): dict(
        normalize=True, n_envs=8, ent_coef=0.0, max_grad_norm=0.5, n_steps=8, gae_lambda=0.9,
        vf_coef=0.4, gamma=0.9, use_rms_prop=True, normalize_advantage=False,
        learning_rate="lin_7e-4", use_sde=True,
        policy_kwargs="dict(log_std_init=-2, ortho_init=False)"),
    ("a2c", "MountainCarContinuous-v0"): dict(
        normalize=True, n_envs=4, n_steps=100, ent_coef=0.0, use_sde=True, sde_sample_freq=16,
        policy_kwargs="dict(log_std_init=0.0, ortho_init=False)"),
    ("dqn", "CartPole-v1"): dict(
        learning_rate=2.3e-3, batch_size=64, buffer_size=100000, learning_starts=1000,
        gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
        exploration_fraction=0.16, exploration_final_eps=0.04,
        policy_kwargs="dict(net_arch=[256, 256])"),
    ("dqn", "Acrobot-v1"): dict(
        learning_rate=6.3e-4, batch_size=128, buffer_size=50000, learning_starts=0, gamma=0.99,
        target_update_interval=250, train_freq=4, gradient_steps=-1, exploration_fraction=0.12,
        exploration_final_eps=0.1, policy_kwargs="dict(net_arch=[256, 256])"),
    ("sac", "Pendulum-v1"): dict(learning_rate=1e-3),
    ("sac", "MountainCarContinuous-v0"): dict(
        learning_rate=3e-4, buffer_size=50000, batch_size=512, ent_coef=0.1, train_freq=32,
        gradient_steps=32, gamma=0.9999, tau=0.01, learning_starts=0, use_sde=True,
        policy_kwargs="dict(log_std_init=-3.67, net_arch=[64, 64])"),
    ("td3", "Pendulum-v1"): dict(
        gamma=0.98, buffer_size=200000, learning_starts=10000, noise_type="normal",
        noise_std=0.1, gradient_steps=1, train_freq=1, learning_rate=1e-3,
        policy_kwargs="dict(net_arch=[400, 300])"),
    ("td3", "MountainCarContinuous-v0"): dict(
        noise_type="ornstein-uhlenbeck", noise_std=0.5, gradient_steps=1, train_freq=1,
        learning_rate=1e-3, batch_size=256, policy_kwargs="dict(net_arch=[400, 300])"),
}


# ------------------------------------------------------------------------------ evaluation

def evaluate(env_id: str, policy: Callable[[np.ndarray], Any], episodes: int = EVAL_EPISODES,
             seed0: int = EVAL_ENV_SEED, env_kwargs: Mapping | None = None) -> list[float]:
    """Returns of ``episodes`` episodes of ``policy(observation) -> env action`` on a fresh
    ``gymnasium.make(env_id)``, episode k reset with seed ``seed0 + k``."""
    import gymnasium
    env = gymnasium.make(env_id, **dict(env_kwargs or {}))
    out = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed0 + k)
            total, done = 0.0, False
            while not done:
                obs, r, term, trunc, _ = env.step(policy(obs))
                total += float(r)
                done = term or trunc
            out.append(total)
    finally:
        env.close()
    return out


def _eval_record(steps: int, returns: list[float], seconds: float) -> dict:
    return {"steps": int(steps), "mean": float(np.mean(returns)), "std": float(np.std(returns)),
            "returns": [float(r) for r in returns], "eval_cpu_s": float(seconds)}


def random_trial(env_id: str, seed: int, episodes: int = EVAL_EPISODES,
                 seed0: int = EVAL_ENV_SEED) -> dict:
    """The uniformly random policy (``action_space.sample()``, the space seeded with ``seed``)
    on the evaluation episodes; no learning, so one evaluation stands for every checkpoint."""
    import gymnasium
    space = gymnasium.make(env_id).action_space
    space.seed(int(seed))
    c0 = time.process_time()
    returns = evaluate(env_id, lambda obs: space.sample(), episodes, seed0)
    rec = _eval_record(0, returns, time.process_time() - c0)
    return {"evals": [rec], "episodes": [], "cpu_train_s": 0.0, "steps": 0}


# ------------------------------------------------------------------------------ kernel AC

def params_values(params_file: str | Path) -> dict:
    """The agent parameters of a shipped gym_*.yaml (node ``kac_agent``) without the node's
    selectors (controller, task, seed)."""
    from kac_tools.runs.inprocess import params_file_values
    path = Path(params_file)
    if not path.is_absolute():
        path = CONFIG_DIR / path
    values = params_file_values(path)
    return {k: v for k, v in values.items() if k not in ("controller", "task", "seed")}


class KernelPolicy:
    """The deterministic policy of a frozen copy of a project controller, as an env policy:
    observation -> the profile's state -> ``greedy_action`` -> the command -> the env action."""

    def __init__(self, controller, profile, action_space):
        self.controller = copy.deepcopy(controller)
        self.controller.learning_enabled = False
        self.controller.explore = False
        self.profile = profile
        self.space = action_space
        self._discrete = hasattr(action_space, "n")

    def state(self, obs) -> np.ndarray:
        from types import SimpleNamespace
        x = np.asarray(obs, dtype=float).reshape(-1)
        msg = SimpleNamespace(observation=x, reward=0.0, terminated=False, truncated=False,
                              env_episode=0, env_step=1, env_return=0.0, step=0, episode=0)
        return self.profile.observe(msg)[0]

    def __call__(self, obs):
        o = self.state(obs)
        cmd = self.profile.command(self.controller.greedy_action(o))
        if self._discrete:
            return int(round(cmd[0]))
        return np.asarray(cmd, dtype=self.space.dtype).reshape(self.space.shape)


def value_check(policy: KernelPolicy, env_id: str, episodes: int = 3,
                seed0: int = EVAL_ENV_SEED) -> dict:
    """The critic against the truth on the deterministic policy's own episodes (the first
    ``episodes`` evaluation episodes): V(s_t) of the frozen critic beside the discounted return
    G_t = sum_k gamma^k r_{t+k} actually collected (reward scaled as the learner sees it), over
    the first half of each episode (where the cut-off at the episode's end weighs least).
    Returns their correlation, means and RMS difference."""
    import gymnasium
    ctrl, gamma = policy.controller, policy.controller.critic.gamma
    scale = policy.profile.config.reward_scale
    env = gymnasium.make(env_id)
    vs, gs = [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed0 + k)
        v, r, done = [], [], False
        while not done:
            v.append(ctrl.value(np.asarray(policy.state(obs).state, dtype=float)))
            obs, rew, term, trunc, _ = env.step(policy(obs))
            r.append(scale * float(rew))
            done = term or trunc
        g, acc = np.zeros(len(r)), 0.0
        for i in range(len(r) - 1, -1, -1):
            acc = r[i] + gamma * acc
            g[i] = acc
        half = max(1, len(r) // 2)
        vs += v[:half]
        gs += g[:half].tolist()
    env.close()
    vs, gs = np.asarray(vs), np.asarray(gs)
    corr = float(np.corrcoef(vs, gs)[0, 1]) if vs.std() > 0 and gs.std() > 0 else float("nan")
    return {"corr": corr, "v_mean": float(vs.mean()), "g_mean": float(gs.mean()),
            "v_min": float(vs.min()), "v_max": float(vs.max()), "g_min": float(gs.min()),
            "g_max": float(gs.max()), "rms": float(np.sqrt(np.mean((vs - gs) ** 2)))}


def kernel_trial(env_id: str, kind: str, values: Mapping, seed: int, budget: int,
                 checkpoints: Sequence[int] = CHECKPOINTS, episodes: int = EVAL_EPISODES,
                 diagnose: bool = True) -> dict:
    """One online run of a project controller on the gym task, in the system's own loop (the
    plant adapter, its state messages, the profile, act -> observe as in
    kac_tools.runs.inprocess.run_episode), for ``budget`` env steps, evaluated at ``checkpoints``.
    ``diagnose``: also return per-1,000-step TD-error RMS, value range and action saturation."""
    import gymnasium
    from kac_controller import factory
    from kac_tools import tasks
    from kac_tools.runs.inprocess import blank_message, command_message, make_plant
    plant_values, values = tasks.join("gym", {}, {**values, "profile.env_id": env_id})
    plant = make_plant("gym", seed, tasks.plant_config("gym", plant_values))
    run = factory.run_config(kind, "gym", values, seed=seed)
    profile, ctrl = factory.build_profile(run), factory.build_controller(run)
    space = gymnasium.make(env_id).action_space
    marks = sorted(c for c in checkpoints if c <= budget)
    ctrl.reset(seed)
    frame = plant.topics.frame_id
    result = plant.reset(seed)
    msg = plant.fill_state(blank_message(), result, episode=1, stamp_ns=0, frame_id=frame,
                           fail_safe=False, commands_rejected=0)
    obs, _ = profile.observe(msg)
    evals, episodes_out, diag = [], [], []
    block = {"td2": 0.0, "n": 0, "vmin": math.inf, "vmax": -math.inf, "sat": 0}
    t = k = 0
    eval_cpu = 0.0
    c0 = time.process_time()
    while t < budget:
        action = ctrl.act(obs)
        command = command_message("gym", k, profile.command(action))
        result = plant.step(plant.parse_command(command))
        k += 1
        msg = plant.fill_state(blank_message(), result, episode=1, stamp_ns=k, frame_id=frame,
                               fail_safe=False, commands_rejected=0)
        obs, reward = profile.observe(msg)
        if obs.episode_start:          # a new env episode: no transition leads into it
            continue
        t += 1
        info = ctrl.observe(reward, obs)
        if diagnose:
            td, v = info.td_error, info.value
            if td == td:
                block["td2"] += td * td
                block["n"] += 1
            if v == v:
                block["vmin"], block["vmax"] = min(block["vmin"], v), max(block["vmax"], v)
            if not hasattr(space, "n"):
                block["sat"] += int(np.any(np.abs(np.asarray(action.sample)) >= 1.0))
            if t % 1000 == 0:
                diag.append({"steps": t, "td_rms": math.sqrt(block["td2"] / max(block["n"], 1)),
                             "v_min": block["vmin"], "v_max": block["vmax"],
                             "saturated": block["sat"] / 1000.0})
                block = {"td2": 0.0, "n": 0, "vmin": math.inf, "vmax": -math.inf, "sat": 0}
        if result.terminated or result.truncated:
            episodes_out.append([t, float(result.env_return), bool(result.terminated)])
        if marks and t == marks[0]:
            marks.pop(0)
            e0 = time.process_time()
            policy = KernelPolicy(ctrl, profile, space)
            returns = evaluate(env_id, policy, episodes)
            record = _eval_record(t, returns, time.process_time() - e0)
            if diagnose and not marks and hasattr(ctrl, "value"):   # the last checkpoint
                record["value_check"] = value_check(policy, env_id)
            eval_cpu += time.process_time() - e0
            evals.append(record)
    cpu = time.process_time() - c0 - eval_cpu
    out = {"evals": evals, "episodes": episodes_out, "cpu_train_s": cpu, "steps": t,
           "diagnostics": diag}
    if diagnose and not hasattr(space, "n"):
        theta = np.asarray(ctrl.actor.theta_)
        out["theta_abs_max"] = float(np.max(np.abs(theta))) if theta.size else 0.0
    return out


# ------------------------------------------------------------------------------ SB3

def sb3_hyperparams(algo: str, env_id: str, setting: str) -> dict:
    """The zoo's tuned hyperparameters (``setting='zoo'``) or {} (``'defaults'``)."""
    if setting == "defaults":
        return {}
    if setting != "zoo":
        raise ValueError(f"setting {setting!r}: 'zoo' or 'defaults'")
    return dict(ZOO[(algo, env_id)])


def _sb3_kwargs(hp: dict, action_dim: int):
    """Zoo conventions -> (SB3 constructor kwargs, n_envs, normalize)."""
    import torch.nn as nn  # noqa: F401 - the zoo's policy_kwargs expressions may name nn
    hp = dict(hp)
    n_envs = int(hp.pop("n_envs", 1))
    normalize = bool(hp.pop("normalize", False))
    for key in ("learning_rate", "clip_range"):
        v = hp.get(key)
        if isinstance(v, str) and v.startswith("lin_"):
            x0 = float(v[4:])
            hp[key] = (lambda x: (lambda progress: progress * x))(x0)
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = eval(hp["policy_kwargs"], {"nn": nn, "dict": dict})  # noqa: S307
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if noise_type is not None:
        from stable_baselines3.common.noise import (NormalActionNoise,
                                                    OrnsteinUhlenbeckActionNoise)
        cls = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
        hp["action_noise"] = cls(np.zeros(action_dim), noise_std * np.ones(action_dim))
    return hp, n_envs, normalize


def sb3_trial(env_id: str, algo: str, setting: str, seed: int, budget: int,
              checkpoints: Sequence[int] = CHECKPOINTS, episodes: int = EVAL_EPISODES) -> dict:
    """One online SB3 run of ``budget`` env steps (summed over the zoo's n_envs), evaluated at
    ``checkpoints`` with the deterministic policy (module docstring)."""
    import gymnasium
    import torch
    from stable_baselines3 import A2C, DQN, PPO, SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize
    torch.set_num_threads(1)
    space = gymnasium.make(env_id).action_space
    hp, n_envs, normalize = _sb3_kwargs(sb3_hyperparams(algo, env_id, setting),
                                        int(np.prod(getattr(space, "shape", ()) or (1,))))
    env = make_vec_env(env_id, n_envs=n_envs, seed=seed)
    if normalize:
        env = VecNormalize(env, gamma=hp.get("gamma", 0.99))
    cls = {"ppo": PPO, "a2c": A2C, "dqn": DQN, "sac": SAC, "td3": TD3}[algo]
    state = {"marks": sorted(c for c in checkpoints if c <= budget), "evals": [],
             "episodes": [], "eval_cpu": 0.0}

    def policy(obs):
        x = np.asarray(obs, dtype=np.float32)
        if normalize:
            x = env.normalize_obs(x)
        a, _ = model.predict(x, deterministic=True)
        return int(a) if hasattr(space, "n") else a

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            n = self.num_timesteps
            for info in self.locals.get("infos", ()):
                if "episode" in info:
                    state["episodes"].append([n, float(info["episode"]["r"]), False])
            while state["marks"] and n >= state["marks"][0]:
                state["marks"].pop(0)
                e0 = time.process_time()
                returns = evaluate(env_id, policy, episodes)
                dt = time.process_time() - e0
                state["eval_cpu"] += dt
                state["evals"].append(_eval_record(n, returns, dt))
            return True

    c0 = time.process_time()
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **hp)
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=budget, callback=Checkpoints())
    cpu = time.process_time() - c0 - state["eval_cpu"]
    return {"evals": state["evals"], "episodes": state["episodes"], "cpu_train_s": cpu,
            "steps": int(model.num_timesteps), "hyperparams": sb3_hyperparams(algo, env_id,
                                                                               setting)}


# ------------------------------------------------------------------------------ trials

@dataclass(frozen=True)
class Trial:
    """One run: ``row`` (its label in the tables), the function name and its arguments."""
    row: str
    env_id: str
    seed: int
    fn: str                         # "kernel" | "sb3" | "random"
    args: tuple = ()
    budget: int = 0
    checkpoints: tuple = CHECKPOINTS

    def key(self) -> dict:
        return {"row": self.row, "env_id": self.env_id, "seed": self.seed, "fn": self.fn,
                "args": json.loads(json.dumps(self.args)), "budget": self.budget,
                "checkpoints": list(self.checkpoints), "eval_episodes": EVAL_EPISODES,
                "eval_env_seed": EVAL_ENV_SEED}

    def file_name(self) -> str:
        """The trial's file in the cache (OUT/trials/): row, seed and a digest of its key."""
        return f"{slug(f'{self.env_id}_{self.row}')}_seed{self.seed}_{digest(self.key())}.json"

    def path(self, out: Path) -> Path:
        return trial_cache(out).path(self.file_name())


def trial_cache(out: Path) -> TrialCache:
    """The benchmark's finished trials, ``{"key": Trial.key(), "result": ...}`` files under
    OUT/trials/ (kac_tools.runs.trials)."""
    return TrialCache(Path(out) / "trials", field="result")


def run_trial(trial: Trial) -> dict:
    """Run one trial (on a Ray worker or here)."""
    if trial.fn == "kernel":
        kind, values = trial.args
        return kernel_trial(trial.env_id, kind, values, trial.seed, trial.budget,
                            trial.checkpoints)
    if trial.fn == "sb3":
        algo, setting = trial.args
        return sb3_trial(trial.env_id, algo, setting, trial.seed, trial.budget,
                         trial.checkpoints)
    if trial.fn == "random":
        return random_trial(trial.env_id, trial.seed)
    raise ValueError(f"unknown trial function {trial.fn!r}")


def load_cached(trial: Trial, out: Path) -> dict | None:
    """The stored result of ``trial`` if its file holds exactly this trial's key."""
    return trial_cache(out).get(trial.file_name(), trial.key())


def run_trials(trials: Sequence[Trial], out: Path, jobs: int = 2,
               address: str | None = None, runner: Callable = run_trial) -> list[dict]:
    """Every trial's result, in order: cached ones read back, the others run through
    kac_tools.runs.sweep (Ray, ``jobs`` at a time; ``jobs=1`` in this process) and stored as each
    completes, with a progress line on stderr."""
    from kac_tools.runs import sweep
    results: list = [load_cached(t, out) for t in trials]
    todo = [i for i, r in enumerate(results) if r is None]
    print(f"[benchmark] {len(trials)} trials, {len(trials) - len(todo)} cached, "
          f"{len(todo)} to run", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    try:
        for done, (j, result) in enumerate(
                sweep.run(runner, [(trials[i],) for i in todo], jobs, address), start=1):
            i = todo[j]
            trial_cache(out).put(trials[i].file_name(), trials[i].key(), result)
            results[i] = result
            rate = done / max(time.monotonic() - t0, 1e-9)
            print(f"[benchmark] {done}/{len(todo)} done ({trials[i].env_id} {trials[i].row} "
                  f"seed {trials[i].seed}), ETA {(len(todo) - done) / rate / 60:.1f} min",
                  file=sys.stderr, flush=True)
    finally:
        sweep.shutdown()
    return results


# ------------------------------------------------------------------------------ summaries

def steps_to_threshold_online(episodes: list, threshold: float,
                              window: int = CURVE_WINDOW) -> int | None:
    """The env step at which the mean return of the last ``window`` finished training episodes
    first reaches ``threshold`` (None if it never does)."""
    rs = [e[1] for e in episodes]
    for i in range(window - 1, len(rs)):
        if np.mean(rs[i - window + 1: i + 1]) >= threshold:
            return int(episodes[i][0])
    return None


def nominal(steps: int) -> int:
    """The checkpoint an evaluation at ``steps`` stands for: the largest of CHECKPOINTS at or
    below it (a vectorised SB3 run is evaluated at the first update boundary at or after a
    checkpoint, e.g. 8,192 for 16 envs x 256 steps); 0 stays 0 (the random policy)."""
    return max([c for c in CHECKPOINTS if c <= steps] or [int(steps)])


def summarize(results: list[dict], threshold: float) -> dict:
    """One row over its seeds: mean/sd of the evaluation mean at each checkpoint, steps to
    threshold, CPU seconds per 1,000 training steps."""
    by_step: dict = {}
    for r in results:
        for e in r["evals"]:
            by_step.setdefault(nominal(e["steps"]), []).append(e["mean"])
    first_ckpt, online = [], []
    for r in results:
        hit = [nominal(e["steps"]) for e in r["evals"] if e["mean"] >= threshold]
        first_ckpt.append(hit[0] if hit else None)
        online.append(steps_to_threshold_online(r["episodes"], threshold))
    steps = [r["steps"] for r in results]
    cpu = [1000.0 * r["cpu_train_s"] / r["steps"] for r in results if r["steps"]]
    return {"seeds": len(results),
            "eval": {int(s): {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1))
                              if len(v) > 1 else 0.0, "n": len(v),
                              "values": [float(x) for x in v]}
                     for s, v in sorted(by_step.items())},
            "first_checkpoint_at_threshold": first_ckpt,
            "online_steps_to_threshold": online,
            "budget": int(max(steps)) if steps else 0,
            "cpu_s_per_1k": float(np.mean(cpu)) if cpu else float("nan")}


def learning_curve(results: list[dict], budget: int, bin_steps: int = 2500):
    """(x, per-seed matrix) of the training-episode return, the moving mean of the last
    ``CURVE_WINDOW`` finished episodes sampled every ``bin_steps`` env steps (NaN before the
    first episode ends)."""
    x = np.arange(bin_steps, budget + 1, bin_steps)
    rows = []
    for r in results:
        ends = np.array([e[0] for e in r["episodes"]], dtype=float)
        rs = np.array([e[1] for e in r["episodes"]], dtype=float)
        row = np.full(x.size, np.nan)
        for j, s in enumerate(x):
            n = int(np.searchsorted(ends, s, side="right"))
            if n:
                row[j] = rs[max(0, n - CURVE_WINDOW): n].mean()
        rows.append(row)
    return x, np.array(rows)


def seed_mean_first(s: dict, threshold: float):
    """The first checkpoint at which the mean over seeds reaches the threshold."""
    for step, e in s["eval"].items():
        if step and e["mean"] >= threshold:
            return int(step)
    return None


def figures(results: dict, summary: dict, out: Path, budget: int) -> list[Path]:
    """``learning_curves.png`` (training return, moving mean of 10 episodes, min-max band over
    seeds) and ``eval_checkpoints.png`` (deterministic evaluation at the checkpoints, mean ±
    sd over seeds), one panel per task, with the threshold and RL Zoo's published scores."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    envs = list(summary)
    names = list(dict.fromkeys(n for e in envs for n in results[e]))   # one colour per row
    paths = []
    for kind in ("learning_curves", "eval_checkpoints"):
        fig, axes = plt.subplots(1, len(envs), figsize=(5.0 * len(envs), 4.2), squeeze=False)
        for ax, env_id in zip(axes[0], envs):
            task = TASKS[env_id]
            for name, rs in results[env_id].items():
                color = plt.cm.tab20(names.index(name) % 20)
                ls = "-" if name.startswith("kernel") else "--"
                if kind == "learning_curves":
                    if name == "random":
                        continue
                    x, m = learning_curve(rs, max(r["steps"] for r in rs))
                    with np.errstate(all="ignore"):
                        mean = np.nanmean(m, axis=0)
                    ax.plot(x, mean, ls, color=color, lw=1.3, label=name)
                    if len(rs) > 1:
                        ax.fill_between(x, np.nanmin(m, axis=0), np.nanmax(m, axis=0),
                                        color=color, alpha=0.12)
                else:
                    ev = summary[env_id][name]["eval"]
                    if name == "random":
                        ax.axhline(ev[0]["mean"], color="gray", ls=":", lw=1, label=name)
                        continue
                    st = [s for s in ev if s]
                    mean = np.array([ev[s]["mean"] for s in st])
                    sd = np.array([ev[s]["sd"] for s in st])
                    ax.errorbar(st, mean, yerr=sd, fmt="o" + ls, color=color, lw=1.2,
                                capsize=3, ms=4, label=name)
            for algo, (score, _, steps) in ZOO_SCORES[env_id].items():
                if steps <= budget:
                    ax.plot([steps], [score], "k*", ms=9)
                    ax.annotate(f"Zoo {algo}", (steps, score), fontsize=7,
                                textcoords="offset points", xytext=(3, 3))
            ax.axhline(task.threshold, color="k", ls=":", lw=0.8)
            ax.set_title(env_id, fontsize=10)
            ax.set_xlabel("env steps")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, loc="lower right")
        axes[0][0].set_ylabel("training return, mean of last 10 episodes (band: min-max "
                              "over seeds)" if kind == "learning_curves" else
                              "deterministic return, 10 eval episodes (mean ± sd over seeds)",
                              fontsize=8)
        fig.tight_layout()
        path = out / f"{kind}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


# ------------------------------------------------------------------------------ tables

def fmt_steps(x) -> str:
    return "-" if x is None else f"{x / 1000:g}k"


def task_table(env_id: str, rows: dict, checkpoints) -> str:
    task = TASKS[env_id]
    head = ("| row | seeds | " + " | ".join(f"{fmt_steps(c)}" for c in checkpoints) +
            f" | first checkpoint >= {task.threshold:g} (seed mean) | seeds at threshold "
            "(first checkpoint) | online steps to threshold (median) | CPU s / 1k steps |")
    lines = [head, "|---|---|" + "---|" * (len(checkpoints) + 4)]
    for name, s in rows.items():
        cells = []
        for c in checkpoints:
            e = s["eval"].get(c) or (s["eval"].get(0) if name == "random" else None)
            cells.append("" if e is None else f"{e['mean']:.1f} ± {e['sd']:.1f}")
        hit = [h for h in s["first_checkpoint_at_threshold"] if h is not None]
        online = [h for h in s["online_steps_to_threshold"] if h is not None]
        cpu = "-" if name == "random" else f"{s['cpu_s_per_1k']:.3f}"
        lines.append(f"| {name} | {s['seeds']} | " + " | ".join(cells) +
                     f" | {fmt_steps(s['mean_first'])} | {len(hit)}/{s['seeds']} | "
                     f"{fmt_steps(int(np.median(online))) if online else '-'} "
                     f"({len(online)}/{s['seeds']}) | {cpu} |")
    for algo, (mean, sd, steps) in ZOO_SCORES[env_id].items():
        lines.append(f"| RL Zoo {algo} (published) | 1 | " + " | ".join(
            f"{mean:.1f} ± {sd:.1f} at {fmt_steps(steps)}" if i == 0 else ""
            for i in range(len(checkpoints))) + " | | | | |")
    return "\n".join(lines)


def _fewer(k_steps, others: list) -> bool:
    """k_steps (not None) is fewer than each other row's: it reached later, or not at all
    within a budget of at least k_steps."""
    return bool(others) and all((o is None and budget >= k_steps) or
                                (o is not None and o > k_steps) for o, budget in others)


def targets(summary: dict, kernel_rows) -> str:
    """The issue's targets, per kernel AC row (``kernel_rows``: their names), computed from
    the rows."""
    out = []
    for name in kernel_rows:
        got = {k: [] for k in ("reached", "best", "any", "fewer", "online", "cpu")}
        for env_id, rows in summary.items():
            if name not in rows:
                continue
            k, task = rows[name], TASKS[env_id]
            if k["mean_first"] is not None:
                got["reached"].append(env_id)
            for key, scores in (("best", [task.zoo_score[1:]]),
                                ("any", ZOO_SCORES[env_id].values())):
                if any(max([e["mean"] for st, e in k["eval"].items() if 0 < st <= steps] or
                           [-np.inf]) >= score for score, _, steps in scores):
                    got[key].append(env_id)
            sb3 = [s for r, s in rows.items() if r.startswith("SB3")]
            if k["mean_first"] is not None and _fewer(
                    k["mean_first"], [(s["mean_first"], s["budget"]) for s in sb3]):
                got["fewer"].append(env_id)
            mine = [h for h in k["online_steps_to_threshold"] if h is not None]
            if len(mine) == k["seeds"] and _fewer(float(np.median(mine)), [
                    (float(np.median(h)) if None not in h else None, s["budget"])
                    for s in sb3 for h in [s["online_steps_to_threshold"]]]):
                got["online"].append(env_id)
            solved = [s["cpu_s_per_1k"] for s in sb3 if s["mean_first"] is not None]
            if solved and k["mean_first"] is not None:
                got["cpu"].append(f"{env_id} {min(solved) / k['cpu_s_per_1k']:.2f}x")
        n = {key: f"{len(v)} ({', '.join(v)})" for key, v in got.items()}
        out.append(f"- {name}: threshold reached within 100k on {n['reached']}; RL Zoo's "
                   f"best published score within its budget on {n['best']}, any published "
                   f"zoo score within that row's budget on {n['any']}; fewer env steps to "
                   f"threshold than every SB3 row run: first checkpoint {n['fewer']}, online "
                   f"(median) {n['online']}; CPU per 1k steps of the cheapest SB3 row that "
                   f"reaches the threshold / kernel AC's: {', '.join(got['cpu']) or 'none'}")
    return "\n".join(out)


# ------------------------------------------------------------------------------ compute

SESSION_CPU_H = 5.0          # what one session on the project's shared 2-core machine offers


def cost_probes(trials: Sequence[Trial], results: Sequence, steps: int) -> list[Trial]:
    """A short measurement per row that has no result at all: seed 1, ``steps`` env steps,
    one evaluation at the end (its CPU measured as well)."""
    have = {(t.env_id, t.row) for t, r in zip(trials, results) if r is not None}
    firsts = {(t.env_id, t.row): t for t in trials}
    return [Trial(t.row, t.env_id, 1, t.fn, t.args, steps, (steps,))
            for key, t in firsts.items() if key not in have]


def protocol_cost(results: Mapping[str, Mapping[str, list]], seeds: int = len(EVAL_SEEDS),
                  budget: int = CHECKPOINTS[-1]) -> list[dict]:
    """Per row: the CPU seconds per 1,000 training steps and per evaluation measured in its
    stored runs (``results``: env id -> row -> trial results), the CPU-hours ``seeds`` runs of
    ``budget`` steps with ``len(CHECKPOINTS)`` evaluations need, and those of its stored runs
    that already are full-protocol runs (``budget`` steps)."""
    rows = []
    for env_id, by_row in results.items():
        for row, rs in by_row.items():
            steps = sum(r["steps"] for r in rs)
            evals = [e["eval_cpu_s"] for r in rs for e in r["evals"]]
            per_1k = 1000.0 * sum(r["cpu_train_s"] for r in rs) / steps if steps else 0.0
            per_eval = float(np.mean(evals)) if evals else 0.0
            n_eval = len(CHECKPOINTS) if steps else 1         # the random row: one
            one = per_1k * (budget / 1000.0 if steps else 0.0) + per_eval * n_eval
            full = [r for r in rs if r["steps"] >= budget or not steps]
            rows.append({"env_id": env_id, "row": row, "measured_runs": len(rs),
                         "measured_steps": steps, "cpu_s_per_1k": per_1k,
                         "eval_cpu_s": per_eval, "cpu_h_per_run": one / 3600.0,
                         "cpu_h_full": seeds * one / 3600.0, "full_runs_done": len(full),
                         "cpu_h_left": max(seeds - len(full), 0) * one / 3600.0})
    return rows


def cost_table(rows: list[dict], seeds: int = len(EVAL_SEEDS),
               budget: int = CHECKPOINTS[-1], session_h: float = SESSION_CPU_H) -> str:
    """The full protocol's compute per row and in total, beside one session's CPU-hours."""
    lines = [f"| task | row | measured (runs, env steps) | CPU s / 1k steps | CPU s / evaluation "
             f"| CPU-h for {seeds} seeds x {budget:,} steps | full runs stored | CPU-h left |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['env_id']} | {r['row']} | {r['measured_runs']}, "
                     f"{r['measured_steps']:,} | {r['cpu_s_per_1k']:.3f} | "
                     f"{r['eval_cpu_s']:.2f} | {r['cpu_h_full']:.2f} | "
                     f"{r['full_runs_done']}/{seeds} | {r['cpu_h_left']:.2f} |")
    full, left = sum(r["cpu_h_full"] for r in rows), sum(r["cpu_h_left"] for r in rows)
    lines.append(f"| all | {len(rows)} rows | | | | **{full:.1f}** | | **{left:.1f}** "
                 f"({left / session_h:.1f} sessions of {session_h:g} CPU-h) |")
    return "\n".join(lines)
