"""The benchmark machinery (kac_tools.gym.benchmark, scripts/benchmark_gym.py) against independent
truth: the random-policy row against Gymnasium run directly with the same seeds, the cache,
checkpoint evaluation leaving the learner alone, the shipped gym_*.yaml files."""
from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest

from kac_tools.gym import benchmark as bm


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_random_row_equals_gymnasium_run_directly(env_id):
    row = bm.random_trial(env_id, seed=7, episodes=3)
    env = gymnasium.make(env_id)
    env.action_space.seed(7)
    want = []
    for k in range(3):
        env.reset(seed=bm.EVAL_ENV_SEED + k)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total += r
            done = term or trunc
        want.append(total)
    assert row["evals"][0]["returns"] == pytest.approx(want, abs=1e-9)
    assert row["evals"][0]["mean"] == pytest.approx(np.mean(want))


def _cartpole_values():
    return bm.params_values("gym_cartpole.yaml")


def test_checkpoint_evaluation_does_not_change_the_learner():
    values = _cartpole_values()
    with_eval = bm.kernel_trial("CartPole-v1", "kernel_ac_main", values, seed=5, budget=900,
                                checkpoints=(300, 600), episodes=2)
    without = bm.kernel_trial("CartPole-v1", "kernel_ac_main", values, seed=5, budget=900,
                              checkpoints=(), episodes=2)
    assert [e["steps"] for e in with_eval["evals"]] == [300, 600]
    assert without["evals"] == []
    # the same training run, episode by episode, whether or not it was evaluated on the way
    assert with_eval["episodes"] == without["episodes"]
    assert with_eval["steps"] == without["steps"] == 900


def test_kernel_policy_is_a_frozen_copy():
    from kac_controller import factory
    values = {**_cartpole_values(), "profile.env_id": "CartPole-v1"}
    run = factory.run_config("kernel_ac_main", "gym", values, seed=3)
    profile, ctrl = factory.build_profile(run), factory.build_controller(run)
    env = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    before = {k: np.array(v, copy=True) for k, v in ctrl.state_dict().items()}
    policy = bm.KernelPolicy(ctrl, profile, env.action_space)
    bm.evaluate("CartPole-v1", policy, episodes=2)
    after = ctrl.state_dict()
    assert set(before) == set(after)
    for k in before:
        assert np.array_equal(before[k], np.asarray(after[k])), k
    assert ctrl.learning_enabled and ctrl.explore
    assert not policy.controller.learning_enabled and not policy.controller.explore
    assert policy(obs) in (0, 1)


def test_cache_resumes_without_rerunning(tmp_path):
    calls = []

    def runner(trial):
        calls.append(trial.seed)
        return {"evals": [], "episodes": [], "cpu_train_s": 0.0, "steps": trial.seed}

    trials = [bm.Trial("row", "CartPole-v1", s, "random", (), 0, ()) for s in (1, 2)]
    first = bm.run_trials(trials, tmp_path, jobs=1, runner=runner)
    assert calls == [1, 2]
    again = bm.run_trials(trials, tmp_path, jobs=1, runner=runner)
    assert calls == [1, 2] and again == first
    # a trial whose settings changed is not taken from the cache
    changed = [trials[0], bm.Trial("row", "CartPole-v1", 2, "random", (), 10, ())]
    bm.run_trials(changed, tmp_path, jobs=1, runner=runner)
    assert calls == [1, 2, 2]
    stored = json.loads(trials[0].path(tmp_path).read_text())
    assert stored["key"] == trials[0].key()


def test_online_steps_to_threshold():
    eps = [[10 * (i + 1), float(r), True] for i, r in enumerate([1, 1, 5, 5, 5])]
    assert bm.steps_to_threshold_online(eps, 4.0, window=2) == 40
    assert bm.steps_to_threshold_online(eps, 6.0, window=2) is None


@pytest.mark.parametrize("env_id", list(bm.TASKS))
def test_shipped_parameter_files_build_the_controller(env_id):
    from kac_controller import factory
    from kac_tools.runs.inprocess import params_file_values
    raw = params_file_values(bm.CONFIG_DIR / bm.TASKS[env_id].params_file)
    assert raw["task"] == "gym" and raw["profile.env_id"] == env_id
    values = bm.params_values(bm.TASKS[env_id].params_file)
    for kind in bm.KERNEL_KINDS:
        factory.build_controller(factory.run_config(kind, "gym", values, seed=1))


def test_default_gym_parameter_file_is_pendulum():
    from kac_tools.runs.inprocess import params_file_values
    raw = params_file_values(bm.CONFIG_DIR / "gym.yaml")
    assert raw["task"] == "gym" and raw["profile.env_id"] == "Pendulum-v1"


@pytest.mark.slow          # imports torch and Stable-Baselines3
def test_zoo_conventions():
    pytest.importorskip("stable_baselines3")
    hp, n_envs, normalize = bm._sb3_kwargs(bm.ZOO[("ppo", "CartPole-v1")], 1)
    assert n_envs == 8 and not normalize
    assert hp["learning_rate"](1.0) == pytest.approx(1e-3)
    assert hp["learning_rate"](0.5) == pytest.approx(5e-4)
    hp, n_envs, normalize = bm._sb3_kwargs(bm.ZOO[("td3", "Pendulum-v1")], 1)
    assert hp["policy_kwargs"] == {"net_arch": [400, 300]}
    assert "action_noise" in hp and "noise_type" not in hp
    assert bm.sb3_hyperparams("dqn", "Acrobot-v1", "defaults") == {}


def test_through_ros_helpers_count_steps_and_find_the_first_difference():
    from kac_tools.gym import benchmark_ros as br
    from kac_tools.runs.inprocess import run_episode
    values = _cartpole_values()
    trial = bm.kernel_trial("CartPole-v1", br.KIND, values, seed=3, budget=400, checkpoints=(),
                            diagnose=False)
    steps = br.control_steps(trial["episodes"], 400)
    ep = run_episode("gym", br.KIND, steps, seed=3, values=values, episode=1)
    # T control steps hold exactly the trial's 400 env steps and its env episodes
    assert int(np.sum(ep["env_step"] > 0)) == 400 and steps > 400
    assert br.env_episode_list(ep) == trial["episodes"]
    keys = br.compared_keys(ep, ep)
    assert "action_sample" in keys and "critic_solve_time" not in keys
    assert br.first_difference(ep, ep, keys) is None
    other = {k: np.array(v, copy=True) if isinstance(v, np.ndarray) else v
             for k, v in ep.items()}
    at = int(np.flatnonzero(np.isfinite(ep["td_error"]))[50])
    other["td_error"][at] += 1e-12 * max(1.0, abs(ep["td_error"][at]))
    other["value"][at + 30] = 0.5
    d = br.first_difference(other, ep, keys)
    assert d["step"] == at and d["arrays"] == ["td_error"]
