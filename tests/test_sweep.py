"""Sweeps on Ray (kac_tools.sweep): a local Ray gives exactly the serial results."""
import pytest

from kac_tools import sweep

TRIALS = [("crawler", "kernel_ac_main", 400, seed, {"critic.window": 15}) for seed in (1, 2)] + \
         [("tunnel", "pi", 300, seed, None, {"traffic_mode": "realistic"}) for seed in (3, 4)]


@pytest.fixture(scope="module", autouse=True)
def one_local_ray():
    """The tests share one local Ray (it takes seconds to start)."""
    yield
    sweep.shutdown()


def test_four_trials_on_local_ray_equal_the_serial_run():
    serial = sweep.run_all(sweep.episode_metrics, TRIALS, jobs=1)
    on_ray = sweep.run_all(sweep.episode_metrics, TRIALS, jobs=2)
    import ray
    assert ray.is_initialized(), "jobs=2 did not run on Ray"
    # a local Ray stays on this machine's loopback address
    assert [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]
    assert on_ray == serial
    assert len({str(r) for r in serial}) == 4      # four different trials, not one repeated


def test_a_failing_trial_is_named():
    with pytest.raises(RuntimeError, match="trial 1 .*no_such_kind"):
        sweep.run_all(sweep.episode_metrics, [TRIALS[0], ("crawler", "no_such_kind", 10, 1)],
                      jobs=2)
