"""Plant API: config validation, normalisation, seeding, the action list, step bookkeeping."""
import dataclasses
import math

import numpy as np
import pytest

from crawler_sim import ACTIONS, CrawlerConfig, CrawlerPlant, action_index, normalize_angles
from kac_ros_common.schema import specs_of

CFG = CrawlerConfig()


def test_actions_order():
    assert list(ACTIONS) == [(+1, +1), (+1, -1), (-1, +1), (-1, -1)]
    for k, d in enumerate(ACTIONS):
        assert action_index(d) == k
        assert action_index(np.array(d, dtype=np.int8)) == k


@pytest.mark.parametrize("bad", [(1,), (1, 1, 1), (0, 1), (2, -1), (1.5, 1), (True, True), "ab", None, 3])
def test_invalid_directions_rejected(bad):
    plant = CrawlerPlant(CFG)
    with pytest.raises(ValueError):
        plant.step(bad)
    with pytest.raises(ValueError):
        plant.step_index(4)


def test_every_field_has_metadata_and_default_in_range():
    specs = {s.name: s for s in specs_of(CrawlerConfig)}
    assert list(specs) == [f.name for f in dataclasses.fields(CrawlerConfig)]
    for name, spec in specs.items():
        assert spec.description and spec.min <= spec.default <= spec.max, name
        assert isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool)
    assert {n for n, s in specs.items() if s.runtime} == {"angle_noise_std", "step_duration"}


@pytest.mark.parametrize("name,value", [("body_length", -1.0), ("arm_levels", 1),
                                        ("angle_noise_std", 2.0), ("substeps", 0),
                                        ("hand_length", float("nan"))])
def test_out_of_range_field_names_field_value_and_range(name, value):
    with pytest.raises(ValueError) as exc:
        CrawlerConfig(**{name: value})
    msg = str(exc.value)
    assert name in msg and repr(value) in msg
    spec = {s.name: s for s in specs_of(CrawlerConfig)}[name]
    assert spec.range_text() in msg


def test_cross_field_validation():
    with pytest.raises(ValueError, match="arm_angle_min"):
        CrawlerConfig(arm_angle_min=0.5, arm_angle_max=0.4)
    with pytest.raises(ValueError, match="initial_arm_angle"):
        CrawlerConfig(initial_arm_angle=0.01)            # not a lattice point
    with pytest.raises(ValueError, match="integer"):
        CrawlerConfig(arm_levels=9.0)
    with pytest.raises(ValueError, match="behind the heel"):
        CrawlerConfig(body_length=0.05, hand_length=0.4, arm_length=0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        CFG.body_length = 1.0


def test_normalisation_maps_limits_to_0_and_1_and_is_piecewise_linear():
    lo = np.array([CFG.arm_angle_min, CFG.hand_angle_min])
    hi = np.array([CFG.arm_angle_max, CFG.hand_angle_max])
    assert np.allclose(normalize_angles(CFG, lo), 0.0)
    assert np.allclose(normalize_angles(CFG, hi), 1.0)
    t = np.linspace(0, 1, 11)
    inside = lo[None, :] + t[:, None] * (hi - lo)[None, :]
    assert np.allclose(normalize_angles(CFG, inside), np.stack([t, t], 1), atol=1e-12)
    # outside the limits (only noisy measurements get there): clamped
    assert np.allclose(normalize_angles(CFG, lo - 0.3), 0.0)
    assert np.allclose(normalize_angles(CFG, hi + 0.3), 1.0)
    # the plant reports exactly this map of the measured angles
    plant = CrawlerPlant(dataclasses.replace(CFG, angle_noise_std=0.2), seed=4)
    for _ in range(200):
        r = plant.step(ACTIONS[int(plant.step_count) % 4])
        assert np.allclose(r.joint_angle_normalized, normalize_angles(CFG, r.joint_angle),
                           atol=1e-15)
        assert all(0.0 <= v <= 1.0 for v in r.joint_angle_normalized)


def _trajectory(plant, seed, actions):
    out = [plant.reset(seed)]
    out += [plant.step_index(int(a)) for a in actions]
    return out


def test_same_seed_same_trajectory_with_noise():
    cfg = dataclasses.replace(CFG, angle_noise_std=0.02)
    actions = np.random.default_rng(0).integers(0, 4, 300)
    a = _trajectory(CrawlerPlant(cfg, seed=1), 7, actions)
    b = _trajectory(CrawlerPlant(cfg, seed=99), 7, actions)
    assert a == b                                  # frozen dataclasses compare by value
    c = _trajectory(CrawlerPlant(cfg, seed=1), 8, actions)
    assert [r.joint_angle for r in a] != [r.joint_angle for r in c]
    # noise affects only the measurement, never the physics
    assert [r.body_position for r in a] == [r.body_position for r in c]
    assert [r.joint_angle_true for r in a] == [r.joint_angle_true for r in c]
    noisy = np.array([r.joint_angle for r in a]) - np.array([r.joint_angle_true for r in a])
    assert 0.01 < noisy.std() < 0.03


def test_noise_free_measurement_equals_truth():
    plant = CrawlerPlant(CFG)
    for a in range(4):
        r = plant.step_index(a)
        assert r.joint_angle == r.joint_angle_true


def test_step_bookkeeping_and_hold():
    plant = CrawlerPlant(dataclasses.replace(CFG, step_duration=0.5))
    r = plant.reset()
    assert (r.step, r.plant_time, r.action) == (0, 0.0, -1)
    x = 0.0
    for k in range(1, 20):
        r = plant.step_index(k % 4)
        x += r.displacement
        assert r.step == k and r.plant_time == pytest.approx(0.5 * k) and r.action == k % 4
        assert r.body_position == pytest.approx(x)
        assert r.reward == r.displacement
        i, j = r.lattice_index
        assert r.state_index == i * CFG.hand_levels + j
    before = plant.last_result
    h = plant.hold()
    assert h.step == before.step + 1 and h.displacement == 0.0
    assert h.joint_angle_true == before.joint_angle_true and h.body_position == before.body_position
    r = plant.reset()
    assert r.step == 0 and r.body_position == 0.0


def test_lattice_angles_and_increment():
    plant = CrawlerPlant(CFG)
    assert CFG.arm_increment == pytest.approx(math.pi / 24)           # 7.5 deg
    assert CFG.hand_increment == pytest.approx(5 * math.pi / 72)      # 12.5 deg
    assert plant.table.angles.shape == (CFG.n_states, 2)
    assert plant.table.angles[:, 0].min() == CFG.arm_angle_min
    assert plant.table.angles[:, 1].max() == CFG.hand_angle_max
