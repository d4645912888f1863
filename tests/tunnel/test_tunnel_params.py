"""The tunnel plant's parameters (schema settings of TunnelConfig) and command validation
(pure, no ROS needed)."""
import math
from dataclasses import fields

import pytest

from kac_ros_common.schema import build, specs_of
from tunnel_sim.config import TunnelConfig
from tunnel_sim.ros_conversions import InvalidCommand, parse_fan_count


def test_every_config_field_is_a_read_only_setting_with_range():
    specs = specs_of(TunnelConfig)
    assert [s.name for s in specs] == [f.name for f in fields(TunnelConfig)]
    for s in specs:
        assert s.read_only and s.description and s.source, s.name
        if isinstance(s.default, (int, float)) and not isinstance(s.default, bool):
            assert s.min <= s.default <= s.max, s.name


@pytest.mark.parametrize("v,ok", [(0, True), (15.0, True), (32, True), (math.nan, False),
                                  (2.5, False), (-1, False), (33, False), (math.inf, False)])
def test_parse_fan_count(v, ok):
    if ok:
        assert parse_fan_count(v, 32) == int(v)
    else:
        with pytest.raises(InvalidCommand):
            parse_fan_count(v, 32)


def test_building_the_config_from_values_names_the_parameter():
    with pytest.raises(ValueError, match="'cfl'.*range"):
        build(TunnelConfig, {"cfl": 2.0})
    with pytest.raises(ValueError, match="traffic_mode"):
        build(TunnelConfig, {"traffic_mode": "fast"})
    with pytest.raises(ValueError, match="fans_nominal"):
        build(TunnelConfig, {"fans_nominal": 40})
    with pytest.raises(ValueError, match="did you mean 'traffic_mode'"):
        build(TunnelConfig, {"traffic_mod": "smooth"})
    assert build(TunnelConfig, {}) == TunnelConfig()
    assert build(TunnelConfig, {"fans_installed": 30.0}).fans_installed == 30   # ROS's 30.0
