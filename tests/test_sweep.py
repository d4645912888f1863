"""Sweeps on Ray (kac_tools.runs.sweep): a local Ray gives exactly the serial results, for the sweep
itself and for the trial function of every script that runs its trials through it."""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kac_tools.runs import sweep

TRIALS = [("crawler", "kernel_ac_main", 400, seed, {"critic.window": 15}) for seed in (1, 2)] + \
         [("tunnel", "pi", 300, seed, None, {"traffic_mode": "realistic"}) for seed in (3, 4)]


@pytest.fixture(scope="module", autouse=True)
def one_local_ray():
    """The tests share one local Ray (it takes seconds to start)."""
    yield
    sweep.shutdown()


def serial_and_ray(fn, arg_tuples, drop=()):
    """The trials run serially (no Ray) and on the local Ray with 2 CPUs; wall-time fields
    (``drop``) left out of dict results."""
    serial = sweep.run_all(fn, arg_tuples, jobs=1)
    on_ray = sweep.run_all(fn, arg_tuples, jobs=2)
    import ray
    assert ray.is_initialized(), "jobs=2 did not run on Ray"

    def strip(r):
        return {k: v for k, v in r.items() if k not in drop} if isinstance(r, dict) else r
    return [strip(r) for r in serial], [strip(r) for r in on_ray]


@pytest.mark.ray
@pytest.mark.slow
def test_four_trials_on_local_ray_equal_the_serial_run():
    serial, on_ray = serial_and_ray(sweep.episode_metrics, TRIALS)
    import ray
    # a local Ray stays on this machine's loopback address
    assert [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]
    assert on_ray == serial
    assert len({str(r) for r in serial}) == 4      # four different trials, not one repeated


@pytest.mark.ray
@pytest.mark.slow
def test_the_local_ray_is_our_own(tmp_path):
    """Without an address the sweep starts its own Ray, whatever RAY_ADDRESS (or a cluster that
    ``ray start`` runs on this machine) says."""
    code = ("from kac_tools.runs import sweep\n"
            "print(sweep.run_all(sweep.episode_metrics, [('crawler', 'kernel_ac_main', 50, 1)], "
            "jobs=2)[0] == sweep.episode_metrics('crawler', 'kernel_ac_main', 50, 1))\n"
            "sweep.shutdown()\n")
    env = dict(os.environ, RAY_ADDRESS="127.0.0.1:9", PYTHONPATH=os.pathsep.join(
        [str(p) for p in sweep.PROJECT_PATHS] + [os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.strip() == "True", out.stderr[-2000:]


@pytest.mark.ray
def test_a_failing_trial_is_named():
    with pytest.raises(RuntimeError, match="trial 1 .*no_such_kind"):
        sweep.run_all(sweep.episode_metrics, [TRIALS[0], ("crawler", "no_such_kind", 10, 1)],
                      jobs=2)


@pytest.mark.parametrize("jobs", [1, pytest.param(2, marks=pytest.mark.ray)])
def test_errors_return_keeps_the_sweep_going(jobs):
    out = sweep.run_all(sweep.episode_metrics, [("crawler", "no_such_kind", 10, 1), TRIALS[0]],
                        jobs=jobs, errors="return")
    assert isinstance(out[0], sweep.TrialFailed) and out[0].index == 0
    assert "no_such_kind" in str(out[0].cause)
    assert out[1] == sweep.episode_metrics(*TRIALS[0])


def _slow(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


@pytest.mark.parametrize("jobs", [1, pytest.param(2, marks=pytest.mark.ray)])
def test_tick_runs_while_no_trial_completes(jobs):
    from ray import cloudpickle
    cloudpickle.register_pickle_by_value(sys.modules[__name__])   # _slow: the workers have no tests/
    ticks = []
    out = sweep.run_all(_slow, [(1.5,), (0.0,)], jobs=jobs, tick=lambda: ticks.append(1),
                        tick_s=0.2)
    assert out == [1.5, 0.0]
    assert len(ticks) >= 3


# ------------------------------------------------------------- the scripts' trial functions

@pytest.mark.ray
def test_experiment_crawler_inprocess_trials():
    from kac_tools.experiments import crawler_trials as ct
    base = ct.yaml_params()
    opt = ct.references()["optimum_m_per_step"]
    jobs = [((m, 15, s, 300, ct.agent_values(m, 15, {}, base), opt),)
            for m in ("main", "alternative") for s in (3, 4)]
    serial, on_ray = serial_and_ray(ct.inprocess_trial, jobs, drop=("seconds",))
    assert on_ray == serial
    assert [(r["method"], r["seed"]) for r in serial] == [(m, s) for m in ("main", "alternative")
                                                          for s in (3, 4)]


@pytest.mark.ray
def test_tune_learners_trials():
    from kac_tools.experiments import tuning as tl
    cases = [tl.case("pi (paper)", "pi"), tl.case("fixed (paper)", "fixed")]
    todo = [(cases[0], 1), (cases[1], 2)]          # run_one: always 5,000 steps
    serial, on_ray = serial_and_ray(tl.run_one, todo, drop=("wall_s",))
    assert on_ray == serial
    assert serial[0]["co_std"] != serial[1]["co_std"]


@pytest.mark.ray
def test_experiment_pareto_trials():
    from kac_tools.experiments.tunnel_trials import pareto_episode
    jobs = [((name, kv, mode, 1, 600),) for name, kv in (("pi", 24.5), ("residual", 24.75))
            for mode in ("smooth", "realistic")]
    serial, on_ray = serial_and_ray(pareto_episode, jobs)
    assert on_ray == serial
    assert [r[:4] for r in serial] == [j[0][:4] for j in jobs]


@pytest.mark.ray
def test_diagnose_crawler_trials():
    from crawler_sim.gait import optimal_gait
    from kac_tools.experiments import crawler_diagnosis as dc
    opt = float(optimal_gait().speed)
    jobs = [((m, 15, s, 600, 200, opt),) for m in ("main", "alternative") for s in (101, 102)]
    serial, on_ray = serial_and_ray(dc.run_trial, jobs)
    assert on_ray == serial
    assert len(serial[0]["blocks"]) == 3


@pytest.mark.ray
@pytest.mark.slow
def test_experiment_tunnel_inprocess_and_settling_trials():
    from kac_tools.experiments import tunnel_trials as et
    jobs = [((name, et.CASES[name], 300, seed, {}),) for name in ("pi", "controller3_main")
            for seed in (1, 2)]
    serial, on_ray = serial_and_ray(et.inprocess_episode, jobs)
    for a, b in zip(serial, on_ray):
        assert a.keys() == b.keys()
        for key in set(a) - {"critic_solve_time"}:      # a wall time
            x, y = np.asarray(a[key]), np.asarray(b[key])
            same = np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")   # step 0 has no reward
            assert same, key
    assert "co" in serial[0]                     # with the CO profiles
    settling = [((unit, seed, 600),) for unit in (16.0, 1.0) for seed in (1, 2)]
    serial, on_ray = serial_and_ray(et.settling_peak, settling)
    assert on_ray == serial and len(set(serial)) == 4


@pytest.mark.ray
def test_experiment_tunnel_ros_case_runner(tmp_path):
    """The ROS cases' runner (a child process per case) returns the child's exit code, logs
    its output, and stops its child with SIGINT when the sweep stops early."""
    from kac_tools.experiments.tunnel_trials import ros_case
    from ros_case_stop import case, stop_a_running_case
    assert sweep.run_all(ros_case, [case(tmp_path, 0, 0), case(tmp_path, 3, 0)],
                         jobs=2) == [0, 3]
    assert (tmp_path / "case_3.log").read_text() == "case 3\n"
    assert stop_a_running_case(tmp_path) == "sigint", \
        "the child was killed, not stopped with SIGINT"


@pytest.mark.ray
@pytest.mark.slow
def test_a_ros_case_is_stopped_with_sigint_when_the_driver_ignores_sigint(tmp_path):
    """A driver started in the background by a shell (a CI runner) has SIGINT ignored, and its
    Ray inherits that; the stop must still reach the case's child as SIGINT."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(p) for p in sweep.PROJECT_PATHS] + [os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, str(Path(__file__).with_name("ros_case_stop.py")),
                          str(tmp_path), "--ignore-sigint"], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-1] == "sigint", "the child was killed, not stopped with SIGINT"


@pytest.mark.ray
@pytest.mark.slow
def test_tunnel_limit_trials():
    from kac_tools.experiments import tunnel_trials as tlim
    trials = [("all_fans", "smooth", 1, None, 540, 3), ("foresight", "smooth", 1, 30.0, 540, 3),
              ("cap", "realistic", 2, 0.5, 540, 3)]            # >= the scored 500 + lead-in
    serial, on_ray = serial_and_ray(tlim.limit_trial, trials)
    assert on_ray == serial
    assert "cap_ppm" in serial[2] and serial[0] != serial[1]


class _FlakyRay:
    """Stands in for the ray module: its first ``failures`` starts time out as Ray's do."""

    def __init__(self, failures: int, message: str = "The current node timed out during "
                 "startup. This could happen because some of the raylet failed to startup"):
        self.failures, self.message = failures, message
        self.inits = self.shutdowns = 0

    def is_initialized(self):
        return False

    def init(self, **kwargs):
        self.inits += 1
        if self.inits <= self.failures:
            raise Exception(self.message)

    def shutdown(self):
        self.shutdowns += 1


@pytest.mark.parametrize("failures,started", [(0, True), (sweep.START_ATTEMPTS - 1, True),
                                              (sweep.START_ATTEMPTS, False)])
def test_a_local_ray_that_times_out_at_start_is_started_again(monkeypatch, capsys, failures,
                                                               started):
    fake = _FlakyRay(failures)
    monkeypatch.setitem(sys.modules, "ray", fake)
    if started:
        assert sweep.init_ray(2, None) is fake
    else:
        with pytest.raises(Exception, match="timed out during startup"):
            sweep.init_ray(2, None)
    assert fake.inits == min(failures + 1, sweep.START_ATTEMPTS)
    assert fake.shutdowns == min(failures, sweep.START_ATTEMPTS - 1)
    assert capsys.readouterr().err.count("starting it again") == fake.shutdowns


def test_other_ray_start_errors_are_not_retried(monkeypatch):
    fake = _FlakyRay(1, message="address 10.0.0.9:6379 refused the connection")
    monkeypatch.setitem(sys.modules, "ray", fake)
    with pytest.raises(Exception, match="refused"):
        sweep.init_ray(2, "10.0.0.9:6379")
    assert fake.inits == 1 and fake.shutdowns == 0
