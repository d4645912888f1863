"""Config validation: a bad value raises ValueError naming the field, the value and the range."""
import dataclasses

import pytest

from kac_controller.config import (CriticConfig, GaussianActorConfig, GibbsActorConfig,
                                   KernelACConfig, NACConfig, RBFConfig, describe, validate)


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


def test_describe_table_has_description_and_bounds_for_every_field():
    for cls in (CriticConfig, GaussianActorConfig, GibbsActorConfig, RBFConfig, NACConfig):
        table = describe(cls)
        assert table
        for name, md in table.items():
            assert md["description"], name
            assert "min" in md and "max" in md and "default" in md
    assert describe(CriticConfig)["window"]["min"] == 2
    assert describe(CriticConfig)["beta"]["min_exclusive"] is True


def test_presets_are_valid_and_match_the_paper():
    from kac_controller.config import crawler_config, tunnel_paper_config
    t = tunnel_paper_config(state_dim=3, seed=1)
    assert (t.critic.window, t.critic.gamma, t.critic.sigma, t.critic.beta) == (60, 0.5, 0.3, 0.999)
    assert (t.actor.alpha, t.actor.sigma_a, t.actor.theta0, t.actor.offset) == (0.3, 2.5, 0.0, 0.0)
    assert tunnel_paper_config(window=25, gamma=0.9).critic.window == 25
    assert not crawler_config(skip_repeats=False).critic.skip_repeats
    c = crawler_config(method="alternative")
    assert c.critic.method == "alternative" and c.critic.skip_repeats
    assert len(c.actor.actions) == 4 and c.features.state_dim == 2
