"""Config validation: a bad value raises ValueError naming the field, the value and the range."""
import dataclasses

import pytest

from kac_controller.config import (CriticConfig, GaussianActorConfig, GibbsActorConfig,
                                   KernelACConfig, NACConfig, RBFConfig, validate)
from kac_ros_common.schema import specs_of


@pytest.mark.parametrize("cls, field, value, range_text", [
    (CriticConfig, "window", 1, "[2, 100000]"),
    (CriticConfig, "beta", 0.0, "(0, 1]"),
    (CriticConfig, "beta", 1.5, "(0, 1]"),
    (CriticConfig, "gamma", 1.0, "[0, 1)"),
    (CriticConfig, "gamma", -0.1, "[0, 1)"),
    (CriticConfig, "sigma", 0.0, "(0, inf)"),
    (CriticConfig, "epsilon", -1e-3, "(0, inf)"),
    (CriticConfig, "inverse_reg", 0.0, "(0, inf)"),
    (CriticConfig, "rebuild_every", -1, "[0, inf)"),
    (GaussianActorConfig, "sigma_a", 0.0, "(0, inf)"),
    (GaussianActorConfig, "alpha", -0.3, "[0, inf)"),
    (GibbsActorConfig, "temperature", 0.0, "(0, inf)"),
    (RBFConfig, "per_dim", 0, "[1, 100]"),
    (RBFConfig, "width", -1.0, "(0, inf)"),
    (NACConfig, "mu", 0.0, "(0, 1]"),
    (NACConfig, "lam", 1.2, "[0, 1]"),
])
def test_bad_value_names_field_value_and_range(cls, field, value, range_text):
    with pytest.raises(ValueError) as exc:
        cls(**{field: value})
    msg = str(exc.value)
    assert f"{cls.__name__}.{field}" in msg
    assert repr(value) in msg
    assert range_text in msg


def test_choices_and_types():
    with pytest.raises(ValueError, match=r"CriticConfig.method = 'mian'.*one of"):
        CriticConfig(method="mian")
    with pytest.raises(ValueError, match=r"CriticConfig.window = 2.5 is not an integer"):
        CriticConfig(window=2.5)
    with pytest.raises(ValueError, match="nan"):
        CriticConfig(beta=float("nan"))


def test_boundaries_are_inclusive_or_exclusive_as_declared():
    CriticConfig(window=2, beta=1.0, gamma=0.0)          # all valid edges
    GaussianActorConfig(alpha=0.0)
    with pytest.raises(ValueError):
        CriticConfig(beta=0.0)


def test_nested_configs_are_validated_and_frozen():
    cfg = KernelACConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.critic.window = 3
    # validate() recurses: bypass __post_init__ via replace on a nested object
    bad = object.__new__(CriticConfig)
    for f in dataclasses.fields(CriticConfig):
        object.__setattr__(bad, f.name, f.default)
    object.__setattr__(bad, "sigma", -1.0)
    outer = object.__new__(KernelACConfig)
    object.__setattr__(outer, "critic", bad)
    object.__setattr__(outer, "actor", GaussianActorConfig())
    object.__setattr__(outer, "features", RBFConfig())
    object.__setattr__(outer, "seed", None)
    with pytest.raises(ValueError, match=r"CriticConfig.sigma = -1.0"):
        validate(outer)
    with pytest.raises(ValueError, match="KernelACConfig.actor"):
        KernelACConfig(actor=RBFConfig())


def test_cross_field_checks():
    with pytest.raises(ValueError, match="GaussianActorConfig.high"):
        GaussianActorConfig(low=5.0, high=1.0)
    with pytest.raises(ValueError, match="GibbsActorConfig.actions"):
        GibbsActorConfig(actions=((1.0,),))
    with pytest.raises(ValueError, match="RBFConfig.high"):
        RBFConfig(low=1.0, high=0.0)


def test_every_field_is_declared_with_description_and_bounds():
    for cls in (CriticConfig, GaussianActorConfig, GibbsActorConfig, RBFConfig, NACConfig):
        specs = specs_of(cls)
        assert specs
        for spec in specs:
            assert spec.description, spec.name
            assert spec.owner == cls.__name__ or "." in spec.name, spec.name
    window = {s.name: s for s in specs_of(CriticConfig)}["window"]
    assert (window.min, window.max, window.unit) == (2, 100000, "transitions")
    assert {s.name: s for s in specs_of(CriticConfig)}["beta"].min_exclusive is True


def test_code_defaults_are_the_papers_settings():
    """Section 3 of the paper: alpha 0.3, gamma 0.5, kernel sigma 0.3, N 60, beta 0.999,
    theta_0 = 0, sigma_a 2.5 fans, 32 fans, starting from the nominal 15 (controller 3)."""
    from kac_controller import factory
    run = factory.run_config("kernel_ac_main", "tunnel", seed=1)
    c, a = run["critic"], run["actor"]
    assert (c.method, c.window, c.gamma, c.sigma, c.beta) == ("main", 60, 0.5, 0.3, 0.999)
    assert (a.alpha, a.sigma_a, a.theta0, a.offset, a.low, a.high) == \
        (0.3, 2.5, 0.0, 15.0, 0.0, 32.0)
    assert run["features"].state_dim == 2                   # peak CO and the traffic source
    assert run["profile"].co_ref == 25.0 and run["profile"].k_weight == 0.045
    crawler = factory.run_config("kernel_ac_alternative", "crawler", seed=1)
    assert crawler["critic"].method == "alternative" and crawler["critic"].window == 25
    assert len(crawler["actor"].actions) == 4 and crawler["features"].state_dim == 2
