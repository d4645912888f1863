"""A runtime parameter change (runtime_params, the agent node's set_parameters path) reaches
the object each learner names for its group, and is refused where the controller has none."""
import pytest

from kac_controller import factory
from kac_controller.runtime_params import apply_runtime_value, check_runtime_value

CASES = [  # (kind, task, parameter, new value, where the value must land)
    ("kernel_ac_main", "tunnel", "actor.alpha", 0.123, lambda c: c.actor.config.alpha),
    ("kernel_ac_main", "tunnel", "actor.sigma_a", 1.7, lambda c: c.actor.sigma_a),
    ("kernel_ac_alternative", "crawler", "actor.temperature", 0.5,
     lambda c: c.actor.config.temperature),
    ("kernel_ac_residual", "tunnel", "actor.alpha", 0.02, lambda c: c.actor.config.alpha),
    ("nac_rls", "tunnel", "nac.alpha", 0.05, lambda c: c.config.alpha),
    ("nac_rls", "tunnel", "actor.alpha", 0.07, lambda c: c.actor.config.alpha),
    ("dqn", "tunnel", "dqn.lr", 3e-4, lambda c: c.config.lr),
]


@pytest.mark.parametrize("kind, task, name, value, read", CASES)
def test_a_runtime_change_lands_in_the_config_it_names(kind, task, name, value, read):
    ctl = factory.make_controller(kind, task, {}, seed=1)
    check_runtime_value(ctl, name, value)
    apply_runtime_value(ctl, name, value)
    assert read(ctl) == value


def test_a_wrapped_learner_takes_the_change_and_bad_values_are_refused():
    ctl = factory.make_controller("kernel_ac_main", "tunnel", {"decision_period.period": 2},
                                  seed=1)
    apply_runtime_value(ctl, "actor.alpha", 0.25)
    assert ctl.unwrapped.actor.config.alpha == 0.25
    with pytest.raises(ValueError, match="actor.alpha"):
        check_runtime_value(ctl, "actor.alpha", -1.0)
    with pytest.raises(ValueError, match="cannot change on a 'dqn' controller"):
        check_runtime_value(factory.make_controller("dqn", "tunnel", {}, seed=1),
                            "actor.alpha", 0.1)
