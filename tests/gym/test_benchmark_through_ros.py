"""A benchmark row through ROS (gym_sim plant node, agent node, recorder, MCAP bag) is its
in-process run (scripts/benchmark_gym.py --through-ros, kac_tools.gym.benchmark_ros): every
per-step array of the bag equals kac_tools.runs.inprocess.run_episode's, the env episodes equal the
benchmark's own trial's, and the learner the agent saved evaluates like the trial's checkpoint."""
import numpy as np
import pytest

from kac_tools.reports import analysis
from kac_tools.gym import benchmark as bm
from kac_tools.gym import benchmark_ros as br
from kac_tools.runs.inprocess import run_episode

from ros_helpers import new_domain_id


@pytest.mark.ros
@pytest.mark.slow
def test_a_pendulum_row_through_ros_is_its_in_process_run(tmp_path):
    env_id, seed, budget = "Pendulum-v1", 2, 450      # two truncations at 200 and 400
    r = br.compare_task(env_id, seed, budget, tmp_path, domain_id=new_domain_id())
    assert r["control_steps"] == budget + 2
    # the independent truth, read here again: the in-process loop and the benchmark's trial
    ros = analysis.load_episode(r["bag"], with_profiles=False)
    values = bm.params_values(bm.TASKS[env_id].params_file)
    local = run_episode("gym", br.KIND, budget + 2, seed=seed, values=values, episode=1)
    for key in ("action_sample", "action_applied", "env_reward", "reward", "td_error",
                "value", "env_return", "env_step", "env_truncated", "window_fill"):
        np.testing.assert_array_equal(ros[key], local[key], err_msg=key)
    trial = bm.kernel_trial(env_id, br.KIND, values, seed, budget, checkpoints=(budget,),
                            diagnose=False)
    assert br.env_episode_list(ros) == trial["episodes"] and len(trial["episodes"]) == 2
    assert r["eval_returns_ros"] == trial["evals"][0]["returns"]
    assert r["identical_steps"] and r["first_difference"] is None
    assert r["identical_env_episodes"] and r["identical_evaluation"]
