"""Geometry and physics of the crawler plant, checked with the tests' own forward kinematics.

The world frame: x forward along the ground, z up, ground at z = 0. The body pitches nose-up
by phi about its heel (rear-bottom corner) at (heel_x, 0); a body-frame point p maps to
world = (heel_x + p_x cos phi - p_z sin phi, p_x sin phi + p_z cos phi).
"""
import math

import numpy as np
import pytest

from crawler_sim import ACTIONS, CrawlerConfig, CrawlerPlant
from crawler_sim.kinematics import Geometry, trace_segment

CFG = CrawlerConfig()
PLANT = CrawlerPlant(CFG, seed=0)
TABLE = PLANT.table
N = CFG.n_states


def body_points(q1, q2, cfg=CFG):
    """Heel, front-bottom corner, shoulder, elbow, tip in the body frame (this test's own FK)."""
    L, h, l1, l2 = cfg.body_length, cfg.body_height, cfg.arm_length, cfg.hand_length
    shoulder = np.array([L, h])
    elbow = shoulder + l1 * np.array([math.cos(q1), math.sin(q1)])
    tip = elbow + l2 * np.array([math.cos(q1 + q2), math.sin(q1 + q2)])
    return {"heel": np.zeros(2), "front": np.array([L, 0.0]), "rear_top": np.array([0.0, h]),
            "shoulder": shoulder, "elbow": elbow, "tip": tip}


def to_world(p, heel_x, phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([heel_x + p[0] * c - p[1] * s, p[0] * s + p[1] * c])


def all_edges():
    for s in range(N):
        for a in range(4):
            s2 = int(TABLE.next_state[s, a])
            if s2 != s:
                yield s, a, s2


def test_start_is_all_links_horizontal():
    r = PLANT.reset(seed=0)
    assert r.joint_angle_true == (0.0, 0.0)
    assert r.step == 0 and r.plant_time == 0.0 and r.body_position == 0.0
    assert r.tip_z == pytest.approx(CFG.body_height)
    assert r.tip_x == pytest.approx(CFG.body_length + CFG.arm_length + CFG.hand_length)
    assert not r.tip_contact and r.body_pitch == 0.0


def test_nothing_below_ground_and_tip_on_ground_when_pitched():
    """In every lattice state no point of the robot is below the ground; a pitched body has
    its tip exactly on the ground; a flat body has its tip at or above it."""
    for s in range(N):
        q1, q2 = TABLE.angles[s]
        phi = TABLE.pitch[s]
        pts = {k: to_world(p, 0.0, phi) for k, p in body_points(q1, q2).items()}
        for name, p in pts.items():
            assert p[1] >= -1e-12, (s, name, p)
        if TABLE.contact[s]:
            assert abs(pts["tip"][1]) < 1e-12
            assert TABLE.tip_z[s] == 0.0
            assert TABLE.tip_x[s] == pytest.approx(pts["tip"][0], abs=1e-12)
        else:
            assert phi == 0.0
            assert TABLE.tip_z[s] == pytest.approx(pts["tip"][1], abs=1e-12) and pts["tip"][1] > 0


def test_tip_fixed_while_grounded_and_body_fixed_while_tip_in_air():
    """Dense trace of every step: while the tip is grounded its world position does not move;
    while it is in the air the heel does not move; the tip never goes below the ground."""
    geom = Geometry.from_config(CFG)
    n_grounded_steps = 0
    for s, a, s2 in all_edges():
        tr = trace_segment(geom, TABLE.angles[s], TABLE.angles[s2], n_points=121)
        tips = np.array([to_world(body_points(*q)["tip"], hx, phi)
                         for q, hx, phi in zip(tr["q"], tr["heel_x"], tr["pitch"])])
        assert np.all(tips[:, 1] >= -1e-12), (s, a)
        c = tr["contact"]
        assert np.all(np.abs(tips[c, 1]) < 1e-12) and np.all(tips[~c, 1] > 0.0), (s, a)
        # consecutive samples both grounded: tip did not move; both in the air: heel did not move
        both_g = c[1:] & c[:-1]
        both_a = ~c[1:] & ~c[:-1]
        dtip = np.abs(np.diff(tips[:, 0]))
        dheel = np.abs(np.diff(tr["heel_x"]))
        assert np.all(dtip[both_g] < 1e-12), (s, a, dtip[both_g].max())
        assert np.all(dheel[both_a] < 1e-15), (s, a)
        # the trace ends where the plant's step ends
        assert tr["heel_x"][-1] == pytest.approx(TABLE.displacement[s, a], abs=1e-12)
        n_grounded_steps += bool(c.any())
    assert n_grounded_steps > 20          # the lattice does exercise ground contact


def _brute_displacement(q0, q1, n=20001, cfg=CFG):
    """Independent crude integration: sample the path densely, accumulate -delta(tip distance)
    between consecutive grounded samples. Error O(1/n) at contact changes only."""
    s = np.linspace(0.0, 1.0, n)
    q = np.asarray(q0)[None, :] + s[:, None] * (np.asarray(q1) - np.asarray(q0))[None, :]
    px = cfg.body_length + cfg.arm_length * np.cos(q[:, 0]) + cfg.hand_length * np.cos(q.sum(1))
    pz = cfg.body_height + cfg.arm_length * np.sin(q[:, 0]) + cfg.hand_length * np.sin(q.sum(1))
    g = pz <= 0
    d = np.hypot(px, pz)
    both = g[1:] & g[:-1]
    return -np.sum(np.diff(d)[both])


def test_step_displacement_matches_independent_dense_integration():
    worst = 0.0
    for s, a, s2 in all_edges():
        ref = _brute_displacement(TABLE.angles[s], TABLE.angles[s2])
        worst = max(worst, abs(ref - TABLE.displacement[s, a]))
    assert worst < 1e-5          # |r| up to ~0.04 m; O(1/n) error at contact changes (seen 1.6e-6)


def test_body_never_moves_when_tip_in_air_for_the_whole_step():
    checked = 0
    for s, a, s2 in all_edges():
        q = np.linspace(TABLE.angles[s], TABLE.angles[s2], 2001)
        pz = (CFG.body_height + CFG.arm_length * np.sin(q[:, 0])
              + CFG.hand_length * np.sin(q.sum(1)))
        if pz.min() > 1e-9:
            assert TABLE.displacement[s, a] == 0.0
            checked += 1
    assert checked > 100


def test_full_stroke_in_the_air_gives_zero_net_motion():
    """From the start (links horizontal, tip high), sweep the arm down-up with the hand lifted
    and back: every step and the whole stroke earn exactly 0."""
    plant = CrawlerPlant(CFG, seed=0)
    plant.reset()
    seq = [(+1, +1), (-1, +1), (-1, +1), (-1, +1), (+1, +1), (+1, +1), (+1, +1), (-1, +1)]
    total = 0.0
    for d in seq:
        r = plant.step(d)
        assert not r.tip_contact
        assert r.displacement == 0.0
        total += r.displacement
    assert total == 0.0 and plant.body_position == 0.0


def test_any_back_and_forth_stroke_returns_the_body():
    """Quasi-static and reversible: a stroke followed by its exact reverse (grounded or not)
    brings the body back to where it was, step by step with opposite displacements."""
    rng = np.random.default_rng(3)
    plant = CrawlerPlant(CFG, seed=0)
    for _ in range(50):
        plant.reset()
        path_states = [plant.state_index]
        fwd = []
        for _ in range(int(rng.integers(1, 12))):
            a = int(rng.integers(4))
            r = plant.step_index(a)
            fwd.append(r.displacement)
            path_states.append(plant.state_index)
        x_mid = plant.body_position
        # walk the visited states back in reverse order
        back = []
        for k in range(len(path_states) - 1, 0, -1):
            s_from, s_to = path_states[k], path_states[k - 1]
            if s_from == s_to:
                back.append(0.0)
                continue
            a = next(a for a in range(4) if TABLE.next_state[s_from, a] == s_to)
            back.append(plant.step_index(a).displacement)
        assert plant.body_position == pytest.approx(0.0, abs=1e-12)
        assert np.allclose(back[::-1], [-d for d in fwd], atol=1e-12)
        assert x_mid == pytest.approx(sum(fwd))


def test_joint_limits_hold_for_any_action_sequence():
    rng = np.random.default_rng(11)
    plant = CrawlerPlant(CFG, seed=0)
    r = plant.reset()
    lo = np.array([CFG.arm_angle_min, CFG.hand_angle_min])
    hi = np.array([CFG.arm_angle_max, CFG.hand_angle_max])
    inc = np.array([CFG.arm_increment, CFG.hand_increment])
    prev = np.array(r.joint_angle_true)
    for a in rng.integers(0, 4, 5000):
        r = plant.step(ACTIONS[a])
        q = np.array(r.joint_angle_true)
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
        dq = q - prev
        want = np.clip(prev + np.array(ACTIONS[a]) * inc, lo, hi) - prev
        assert np.allclose(dq, want, atol=1e-12)          # fixed increment, clamped at limits
        prev = q
    # pushing at a limit does not move that joint
    plant.reset()
    for _ in range(30):
        r = plant.step((+1, +1))
    assert r.joint_angle_true == (CFG.arm_angle_max, CFG.hand_angle_max)
    for _ in range(30):
        r = plant.step((-1, -1))
    assert r.joint_angle_true == (CFG.arm_angle_min, CFG.hand_angle_min)


def test_substep_count_does_not_change_the_outcome():
    """Contact events are certified, so the initial sub-step grid only affects speed."""
    coarse = CrawlerPlant(CrawlerConfig(substeps=1)).table.displacement
    fine = CrawlerPlant(CrawlerConfig(substeps=64)).table.displacement
    assert np.allclose(coarse, TABLE.displacement, atol=1e-14, rtol=0)
    assert np.allclose(fine, TABLE.displacement, atol=1e-14, rtol=0)


def test_forward_push_stroke_moves_body_forward():
    """Sanity of the sign convention: with the tip grounded ahead of the heel, raising the arm
    pulls the tip closer to the heel, so the body moves forward (positive reward)."""
    # find a grounded state whose arm-up move keeps the tip grounded and shortens the reach
    found = False
    for s in range(N):
        if not TABLE.contact[s]:
            continue
        for a in (0, 1):
            s2 = int(TABLE.next_state[s, a])
            if s2 != s and TABLE.contact[s2] and TABLE.tip_x[s2] < TABLE.tip_x[s]:
                # fully grounded stroke -> displacement = reach shortening exactly
                q = np.linspace(TABLE.angles[s], TABLE.angles[s2], 501)
                pz = (CFG.body_height + CFG.arm_length * np.sin(q[:, 0])
                      + CFG.hand_length * np.sin(q.sum(1)))
                if pz.max() < 0:
                    assert TABLE.displacement[s, a] == pytest.approx(
                        TABLE.tip_x[s] - TABLE.tip_x[s2], abs=1e-12)
                    assert TABLE.displacement[s, a] > 0
                    found = True
    assert found


@pytest.mark.parametrize("x_deg", [76.0, 80.0, 90.0])
def test_touch_down_and_lift_off_inside_one_substep_are_resolved(x_deg):
    """A sweep whose tip starts and ends in the air but dips into the ground in between, with
    a single initial sub-step: both contact events are found and the displacement matches the
    dense independent integration."""
    from crawler_sim.kinematics import segment
    geom = Geometry.from_config(CFG)
    x = math.radians(x_deg)
    q0 = np.array([-math.pi / 6, -math.pi / 3 - x])
    q1 = np.array([-math.pi / 6, -math.pi / 3 + x])
    res = segment(geom, q0, q1, n_initial=1)
    assert len(res.events) == 2 and not res.contact_end
    ref = _brute_displacement(q0, q1, n=200001)
    assert res.displacement == pytest.approx(ref, abs=1e-6)
    assert res.displacement != 0.0
