"""Jet-fan allocator: even use, minimum on/off times, conflict policy."""
import numpy as np

from tunnel_sim import JetFanAllocator


def run(alloc, commands):
    hist = []
    for c in commands:
        n, started = alloc.allocate(c)
        assert n == alloc.running.sum()
        hist.append(alloc.running.copy())
    return np.array(hist)


def intervals(col):
    """(state, length, is_first, is_last) of each constant run in a boolean series."""
    out, start = [], 0
    for k in range(1, len(col) + 1):
        if k == len(col) or col[k] != col[start]:
            out.append((bool(col[start]), k - start, start == 0, k == len(col)))
            start = k
    return out


def test_min_on_off_times_never_violated_and_hours_balanced():
    alloc = JetFanAllocator(32, min_on_s=300, min_off_s=600, step_s=60, rotation_threshold_h=1.0)
    alloc.reset(15)
    rng = np.random.default_rng(0)
    commands = np.clip(np.round(15 + np.cumsum(rng.normal(0, 3, 6000))) % 33, 0, 32).astype(int)
    hist = run(alloc, commands)
    for i in range(32):
        for state, length, first, last in intervals(hist[:, i]):
            if first or last:
                continue
            assert length >= (5 if state else 10), (i, state, length)
    h = alloc.run_hours
    assert h.max() - h.min() <= 1.0 + 10 * 60 / 3600 + 1e-9
    np.testing.assert_allclose(h.sum(), hist.sum() / 60.0)
    assert alloc.starts.sum() == np.sum(np.diff(hist.astype(int), axis=0) == 1)


def test_rotation_balances_a_constant_count():
    alloc = JetFanAllocator(32, 300, 300, 60, rotation_threshold_h=2.0)
    alloc.reset(15)
    hist = run(alloc, [15] * 5000)
    assert np.all(hist.sum(axis=1) == 15)
    h = alloc.run_hours
    assert h.min() > 0 and h.max() - h.min() <= 2.0 + 10 / 60 + 1e-9
    # steady state: a stint lasts about 2-4 h, so ~15 / 3 swaps per hour
    assert 5000 / 60 < alloc.starts.sum() < 5000 / 10


def test_no_rotation_keeps_fans():
    alloc = JetFanAllocator(32, 300, 300, 60, rotation_threshold_h=0.0)
    alloc.reset(15)
    hist = run(alloc, [15] * 500)
    assert alloc.starts.sum() == 0 and hist[:, :15].all() and not hist[:, 15:].any()


def test_conflict_min_times_win_then_command_met():
    alloc = JetFanAllocator(4, min_on_s=300, min_off_s=300, step_s=60)
    alloc.reset(0)
    assert alloc.allocate(4) == (4, 4)
    # stop request while all are locked on: nothing stops
    for k in range(4):
        assert alloc.allocate(0)[0] == 4
    assert alloc.allocate(0) == (0, 0)       # 5 minutes on: now they may stop
    assert alloc.allocate(2)[0] == 0         # locked off
    for k in range(3):
        alloc.allocate(2)
    assert alloc.allocate(2) == (2, 2)


def test_picks_least_used_to_start_and_most_used_to_stop():
    alloc = JetFanAllocator(4, 0, 0, 3600)
    alloc.reset(0)
    alloc.allocate(2)       # fans 0,1 -> 1 h each
    alloc.allocate(1)       # stops fan 0 (most hours, tie -> lowest index)
    assert list(alloc.running) == [False, True, False, False]
    alloc.allocate(3)       # starts 2 and 3 (0 h) rather than 0
    assert list(alloc.running) == [False, True, True, True]


def test_clips_requests():
    alloc = JetFanAllocator(32, 0, 0, 60)
    alloc.reset(15)
    assert alloc.allocate(99)[0] == 32
    assert alloc.allocate(-5)[0] == 0
