"""Traffic generator, CSV loader and config validation."""
import numpy as np
import pytest

from tunnel_sim import TrafficCSVError, TunnelConfig, TunnelPlant, load_counts_csv
from kac_ros_common.schema import specs_of
from tunnel_sim.traffic import HOURLY_SHAPE, TrafficSource, profile_factor


def test_hourly_shape_sourced_points_and_mean():
    assert HOURLY_SHAPE[3] == pytest.approx(0.118)
    assert HOURLY_SHAPE[17] == pytest.approx(1.764)
    assert HOURLY_SHAPE.mean() == pytest.approx(1.0)
    week = profile_factor(np.arange(0, 168, 0.01))
    assert week.mean() == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("mode", ["smooth", "realistic"])
def test_generator_mean_and_mix(mode):
    cfg = TunnelConfig(traffic_mode=mode, start_hour=0.0)
    tr = TrafficSource(cfg, 3)
    c = np.array([tr.next()[0].copy() for _ in range(7 * 1440)])
    total = c.sum(axis=1)
    assert total.mean() == pytest.approx(1000 / 60, rel=0.06)
    mix = c.sum(axis=0) / c.sum()
    np.testing.assert_allclose(mix, [0.75, 0.05, 0.20], atol=0.01)
    if mode == "realistic":
        assert np.all(c == np.round(c))


def test_realistic_has_congestion_smooth_has_none():
    def slow_steps(mode):
        tr = TrafficSource(TunnelConfig(traffic_mode=mode), 1)
        return sum(tr.next()[1][0] < 40 / 3.6 for _ in range(5000))
    assert slow_steps("smooth") == 0
    assert slow_steps("realistic") > 10


GOOD = """# counts from a test
step,car,bus,truck
0,12,1,3
1,10,0,4

2,15,2,2
"""


def test_csv_good_file(tmp_path):
    p = tmp_path / "good.csv"
    p.write_text(GOOD)
    t = load_counts_csv(p)
    assert t.counts.shape == (3, 3) and t.counts[2].tolist() == [15, 2, 2]
    assert np.isnan(t.speeds).all()
    p2 = tmp_path / "speeds.csv"
    p2.write_text("step,car,bus,truck,car_speed_kmh,bus_speed_kmh,truck_speed_kmh\n"
                  "0,1,0,0,36,36,18\n")
    t2 = load_counts_csv(p2)
    np.testing.assert_allclose(t2.speeds[0], [10, 10, 5])
    # the plant runs on it and cycles the file
    cfg = TunnelConfig(traffic_mode="csv", traffic_csv=str(p))
    plant = TunnelPlant(cfg, 0)
    counts = [plant.step(15).vehicle_count.tolist() for _ in range(4)]
    assert counts[0] == [12, 1, 3] and counts[3] == [12, 1, 3]


@pytest.mark.parametrize("text,line,reason", [
    ("step,car,bus\n0,1,2\n", 1, "lacks column"),
    ("step,car,bus,truck\n0,1,2,3\n1,1,-2,3\n", 3, "negative"),
    ("step,car,bus,truck\n0,1,2.5,3\n", 2, "not an integer"),
    ("step,car,bus,truck\n0,1,2,3\n2,1,2,3\n", 3, "expected 1"),
    ("step,car,bus,truck\n0,1,2\n", 2, "3 fields"),
    ("step,car,bus,truck,car_speed_kmh\n0,1,2,3,50\n", 1, "all three speed"),
    ("step,car,bus,truck,car_speed_kmh,bus_speed_kmh,truck_speed_kmh\n0,1,2,3,50,0,20\n", 2,
     "outside"),
    ("step,car,bus,truck,lorry\n0,1,2,3,4\n", 1, "unknown column"),
    ("# nothing\n", 0, "empty"),
    ("step,car,bus,truck\n", 0, "no data"),
])
def test_csv_bad_files_refused_with_line_and_reason(tmp_path, text, line, reason):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(TrafficCSVError) as e:
        load_counts_csv(p)
    assert f"bad.csv:{line}:" in str(e.value) and reason in str(e.value)


def test_csv_missing_file():
    with pytest.raises(TrafficCSVError, match="cannot open"):
        load_counts_csv("/nonexistent/x.csv")


@pytest.mark.parametrize("kw,name", [
    ({"fans_installed": 0}, "fans_installed"),
    ({"cfl": 1.5}, "cfl"),
    ({"plant_seconds_per_step": float("nan")}, "plant_seconds_per_step"),
    ({"traffic_mode": "fast"}, "traffic_mode"),
    ({"fans_nominal": 40}, "fans_nominal"),
    ({"share_car": 0.5}, "share_car"),
    ({"fans_installed": 2.5}, "fans_installed"),
])
def test_config_validation_names_field_value_range(kw, name):
    with pytest.raises(ValueError) as e:
        TunnelConfig(**kw)
    msg = str(e.value)
    assert name in msg and ("range" in msg or "one of" in msg), msg


def test_every_field_is_declared_with_metadata():
    specs = specs_of(TunnelConfig)
    assert len(specs) > 30
    for s in specs:
        assert s.description and s.source
        if isinstance(s.default, (int, float)):
            assert s.min is not None and s.max is not None and s.min <= s.default <= s.max
