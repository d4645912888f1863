"""The one parameter vocabulary (kac_ros_common.schema): declarations, checks, refusal of
unknown names with the nearest declared one, and the parameter-file flattening."""
from dataclasses import dataclass, field

import pytest

from kac_ros_common import schema
from kac_ros_common.schema import Spec, Validated, setting


@dataclass(frozen=True)
class Inner(Validated):
    width: float = setting(0.25, "bump width", min=0.0, min_exclusive=True)


@dataclass(frozen=True)
class Outer(Validated):
    window: int = setting(60, "window size", unit="transitions", min=2, max=100)
    gamma: float = setting(0.5, "discount", min=0.0, max=1.0, max_exclusive=True, runtime=True)
    mode: str = setting("grow", "fill mode", choices=("grow", "wait"))
    hidden: tuple = setting((64, 64), "layer widths", min=1, max=1024)
    inner: Inner = field(default_factory=Inner)

    def _extra_checks(self) -> None:
        if self.mode == "wait" and self.window > 50:
            raise ValueError("Outer.window must be <= 50 when mode = 'wait'")


def test_specs_name_nested_fields_with_dots_and_carry_the_declaration():
    specs = {s.name: s for s in schema.specs_of(Outer, "critic")}
    assert sorted(specs) == ["critic.gamma", "critic.hidden", "critic.inner.width",
                             "critic.mode", "critic.window"]
    w = specs["critic.window"]
    assert (w.default, w.unit, w.min, w.max, w.read_only, w.owner) == \
        (60, "transitions", 2, 100, True, "Outer")
    assert specs["critic.gamma"].runtime and not specs["critic.gamma"].read_only
    assert specs["critic.inner.width"].owner == "Inner"
    assert "[transitions]" in w.help() and "[2, 100]" in w.help()


@pytest.mark.parametrize("kwargs, text", [
    ({"window": 1}, "Outer.window = 1 is out of range: valid range [2, 100]"),
    ({"window": 2.5}, "Outer.window = 2.5 is not an integer"),
    ({"gamma": 1.0}, "Outer.gamma = 1.0 is out of range: valid range [0, 1)"),
    ({"gamma": float("nan")}, "Outer.gamma = nan is out of range"),
    ({"mode": "grwo"}, "Outer.mode = 'grwo' is invalid: must be one of ('grow', 'wait')"),
    ({"hidden": (64, 0)}, "Outer.hidden = (64, 0) is out of range"),
    ({"mode": "wait"}, "Outer.window must be <= 50"),
])
def test_construction_validates_ranges_choices_types_and_cross_field_rules(kwargs, text):
    with pytest.raises(ValueError) as exc:
        Outer(**kwargs)
    assert text in str(exc.value)


def test_inclusive_and_exclusive_bounds_are_as_declared():
    Outer(window=2, gamma=0.0)
    Outer(window=100)
    with pytest.raises(ValueError):
        Inner(width=0.0)


def test_build_from_flat_values_coerces_and_recurses():
    cfg = schema.build(Outer, {"critic.window": 40.0, "critic.gamma": 0, "critic.inner.width": 2,
                               "other.x": 1}, "critic")
    assert cfg == Outer(window=40, gamma=0.0, inner=Inner(width=2.0))
    assert type(cfg.window) is int and type(cfg.gamma) is float
    assert schema.build(Outer, {"critic.hidden": [8, 8]}, "critic").hidden == (8, 8)


def test_build_refuses_a_bad_value_naming_the_dotted_parameter():
    with pytest.raises(ValueError, match=r"parameter 'critic.window' = 1 is out of range"):
        schema.build(Outer, {"critic.window": 1}, "critic")
    with pytest.raises(ValueError, match=r"parameter 'critic.inner.width' = -1.0 is out of range"):
        schema.build(Outer, {"critic.inner.width": -1.0}, "critic")


def test_a_nested_config_is_checked_once_when_it_is_built(monkeypatch):
    """Construction checks the outer config's own fields; a nested Validated config was
    checked when it was built (its frozen values cannot have changed since), while
    :func:`schema.validate` called directly still checks everything."""
    checked = []
    original = Spec.check

    def spy(self, value, where=""):
        checked.append(self.name)
        return original(self, value, where)

    inner = Inner(width=2.0)
    monkeypatch.setattr(Spec, "check", spy)
    outer = Outer(inner=inner)
    assert "Inner.width" not in checked and "Outer.window" in checked
    checked.clear()
    schema.validate(outer)
    assert checked.count("Inner.width") == 1


def test_build_refuses_an_unknown_name_naming_the_nearest_one():
    with pytest.raises(ValueError, match=r"unknown parameter 'critic.widow' \(did you mean "
                                         r"'critic.window'\?\)"):
        schema.build(Outer, {"critic.widow": 40}, "critic")
    with pytest.raises(ValueError, match=r"'critic.inner.wdth' \(did you mean 'critic.inner.width'"):
        schema.build(Outer, {"critic.inner.wdth": 1.0}, "critic")
    with pytest.raises(ValueError, match=r"'zzz'; refused"):
        schema.refuse_unknown(["zzz"], ["window"], "here")


def test_coerce_refuses_wrong_types_with_the_parameter_name():
    spec = Spec("critic.window", 60, "window size", min=2, max=100)
    assert spec.coerce(3.0) == 3
    for bad in (True, "40", 2.5):
        with pytest.raises(ValueError, match="parameter 'critic.window'"):
            spec.coerce(bad)
    with pytest.raises(ValueError, match="expected true or false"):
        Spec("skip", False, "flag").coerce(1)


def test_flatten_and_node_parameters_read_a_ros_parameter_file(tmp_path):
    assert schema.flatten({"a": {"b": 1, "c": {"d": 2}}, "e": 3}) == {"a.b": 1, "a.c.d": 2, "e": 3}
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    seed: 3\n    critic: {window: 9}\n"
                    "kac_agent:\n  ros__parameters:\n    critic:\n      window: 40\n"
                    "other:\n  ros__parameters:\n    x: 1\n")
    assert schema.node_parameters(path, "kac_agent") == {"seed": 3, "critic.window": 40}
    assert schema.node_parameters(path, "other") == {"seed": 3, "critic.window": 9, "x": 1}


@dataclass(frozen=True)
class Flags(Validated):
    on: bool = setting(True, "switch")
    name: str = setting("a", "label")


@pytest.mark.parametrize("kwargs, text", [({"on": 1}, "Flags.on = 1 is not true or false"),
                                          ({"name": 3}, "Flags.name = 3 is not a string")])
def test_booleans_and_strings_are_type_checked(kwargs, text):
    with pytest.raises(ValueError, match=text):
        Flags(**kwargs)
