"""The node's parameter table and command validation (pure, no ROS needed)."""
import math

import pytest

from dataclasses import fields

from tunnel_sim.config import TunnelConfig
from tunnel_sim.params import (NODE_PARAMS, PLANT_PARAMS, InvalidCommand, check_value,
                               parse_fan_count, plant_config_from_values)


def test_every_config_field_is_a_parameter_with_range():
    names = {p.name for p in PLANT_PARAMS}
    assert names == {f.name for f in fields(TunnelConfig)}
    for p in PLANT_PARAMS:
        assert p.read_only and p.description
        if isinstance(p.default, (int, float)) and not isinstance(p.default, bool):
            assert p.min <= p.default <= p.max
    assert not names & {p.name for p in NODE_PARAMS}


@pytest.mark.parametrize("v,ok", [(0, True), (15.0, True), (32, True), (math.nan, False),
                                  (2.5, False), (-1, False), (33, False), (math.inf, False)])
def test_parse_fan_count(v, ok):
    if ok:
        assert parse_fan_count(v, 32) == int(v)
    else:
        with pytest.raises(InvalidCommand):
            parse_fan_count(v, 32)


def test_check_value_names_parameter():
    spec = next(p for p in PLANT_PARAMS if p.name == "cfl")
    with pytest.raises(ValueError, match="'cfl'.*range"):
        check_value(spec, 2.0)
    spec = next(p for p in PLANT_PARAMS if p.name == "traffic_mode")
    with pytest.raises(ValueError, match="traffic_mode"):
        check_value(spec, "fast")
    with pytest.raises(ValueError, match="fans_nominal"):
        plant_config_from_values({"fans_nominal": 40})
    assert plant_config_from_values({}) == TunnelConfig()
