"""The batched crawler trials (kac_tools.experiments.crawler_trials.batched_run / batched_setting) against
the per-trial in-process path (kac_tools.runs.inprocess.run_episode / inprocess_trial), the
reference: same seeds and parameters, every trial's actions identical at every step, its TD
errors and values within 1e-9, its plant trajectory equal, and its stored record equal
(except the wall time)."""
from __future__ import annotations

import numpy as np
import pytest

from kac_tools.experiments import crawler_trials as ct
from kac_tools.runs.inprocess import run_episode

SEEDS = [1, 2, 3]
TOL = 1e-9


@pytest.fixture(scope="module")
def base():
    return ct.yaml_params()


@pytest.mark.parametrize("method,window", [("main", 5), ("alternative", 5), ("main", 25),
                                           ("alternative", 25)])
def test_batched_run_equals_per_trial_runs(base, method, window):
    # N = 5 slides the window from step 6 on; beta = 0.999 (crawler.yaml) ages the rows
    values = ct.agent_values(method, window, {}, base)
    steps = 400
    run = ct.batched_run(ct.METHODS[method][1], SEEDS, steps, values, record=True)
    for b, seed in enumerate(SEEDS):
        ep = run_episode("crawler", ct.METHODS[method][1], steps, seed, values=values)
        np.testing.assert_array_equal(run["action_sample"][b], ep["action_sample"])
        np.testing.assert_array_equal(run["displacement"][b], ep["displacement"])
        np.testing.assert_array_equal(run["joint_angle"][b], ep["joint_angle"])
        for name in ("td_error", "value"):
            np.testing.assert_allclose(run[name][b], ep[name], rtol=0, atol=TOL,
                                       equal_nan=True, err_msg=f"{name}, seed {seed}")
        np.testing.assert_array_equal(run["window"][b], ep["controller"].window_)


def test_batched_setting_records_equal_the_per_trial_records(base):
    values = ct.agent_values("main", 10, {}, base)
    opt = ct.references()["optimum_m_per_step"]
    steps = 1500          # the metric's last 1,000 steps and 15 learning-curve blocks
    recs = ct.batched_setting(("main", 10, SEEDS[:2], steps, values, opt))
    for rec, seed in zip(recs, SEEDS[:2]):
        ref = ct.inprocess_trial(("main", 10, seed, steps, values, opt))
        assert rec.pop("batched") == 2
        rec.pop("seconds")
        ref.pop("seconds")
        assert rec == ref


def test_batched_refuses_what_it_does_not_run(base):
    with pytest.raises(ValueError, match="not supported"):
        ct.batched_run("kernel_ac_main", [1], 10, ct.agent_values("main_skip", 5, {}, base))


def test_run_inprocess_batched_stores_the_per_trial_records(base, tmp_path):
    # the experiment's --batched backend (one task per setting, in this process with jobs=1)
    # and the per-trial backend write the same records to their stores
    opt = ct.references()["optimum_m_per_step"]
    jobs = ct.plan(["main", "alternative"], [5], 2, 7, {}, base)
    steps = 1000
    ct.run_inprocess(jobs, tmp_path / "batched", steps, opt, 1, batched=True)
    ct.run_inprocess(jobs, tmp_path / "per_trial", steps, opt, 1)
    got, missing = ct.collect(jobs, tmp_path / "batched", "inprocess", steps)
    ref, _ = ct.collect(jobs, tmp_path / "per_trial", "inprocess", steps)
    assert missing == 0 and set(got) == set(ref)
    for key in ref:
        for a, b in zip(got[key], ref[key]):
            assert a.pop("batched") == 2
            a.pop("seconds")
            b.pop("seconds")
            assert a == b
