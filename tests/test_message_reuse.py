"""The nodes refill one message object per topic instead of building a new one every step.
That is only correct if the fill functions set every field: a field left over from the last
step would go out on the wire. Truth: a refilled message equals a freshly built one, field by
field after a serialize/deserialize round trip (NaN equal to NaN). Raw CDR bytes are no truth
here: Fast CDR leaves alignment padding uninitialised, so equal messages can differ in bytes."""
from __future__ import annotations

import math

import numpy as np

import pytest

from ros_helpers import require_ros

pytestmark = pytest.mark.ros

require_ros()       # a missing ROS environment fails, never skips (as in every ROS test here)
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from kac_msgs.msg import CrawlerState, LearnerStatus, TunnelState  # noqa: E402


def _plain(value):
    """Nested plain Python values of a message; NaN as a marker so that NaN == NaN."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: _plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [_plain(v) for v in (value.tolist() if hasattr(value, "tolist") else value)]
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    return value


def _same_on_the_wire(a, b) -> bool:
    """The two messages carry the same values on the wire."""
    wire = [deserialize_message(serialize_message(m), type(m)) for m in (a, b)]
    return _plain(wire[0]) == _plain(wire[1])


def test_refilled_tunnel_state_equals_a_fresh_one():
    from tunnel_sim.plant import TunnelPlant
    from tunnel_sim.ros_conversions import fill_state

    plant = TunnelPlant(seed=3)
    first = plant.reset(3)
    for _ in range(30):
        first = plant.step(20)
    second = plant.step(4)
    reused = fill_state(TunnelState(), first, episode=1, stamp_ns=7_000_000_001, frame_id="a",
                        fail_safe=True, commands_rejected=9)
    fill_state(reused, second, episode=2, stamp_ns=8_000_000_000, frame_id="b",
               fail_safe=False, commands_rejected=10)
    fresh = fill_state(TunnelState(), second, episode=2, stamp_ns=8_000_000_000, frame_id="b",
                       fail_safe=False, commands_rejected=10)
    assert not _same_on_the_wire(reused, fill_state(TunnelState(), first, episode=1,
                                              stamp_ns=7_000_000_001, frame_id="a",
                                              fail_safe=True, commands_rejected=9))
    assert _same_on_the_wire(reused, fresh)


def test_refilled_crawler_state_equals_a_fresh_one():
    from crawler_sim.plant import ACTIONS, CrawlerPlant
    from crawler_sim.ros_conversions import fill_state

    plant = CrawlerPlant(seed=2)
    first = plant.reset(2)
    for k in range(5):
        first = plant.step(ACTIONS[k % 4])
    second = plant.step(ACTIONS[1])
    kw1 = dict(episode=1, stamp_ns=5, frame_id="w", fail_safe=True, commands_rejected=3)
    kw2 = dict(episode=4, stamp_ns=6_000_000_000, frame_id="world", fail_safe=False,
               commands_rejected=0)
    reused = fill_state(fill_state(CrawlerState(), first, **kw1), second, **kw2)
    assert _same_on_the_wire(reused, fill_state(CrawlerState(), second, **kw2))


def test_refilled_learner_status_equals_a_fresh_one():
    from kac_controller.interface import Action, Observation, StepInfo
    from kac_controller.status import fill_status

    state_a = fill_state_stub(episode=1, step=10, sec=10)
    state_b = fill_state_stub(episode=1, step=11, sec=11)
    learned = StepInfo(td_error=0.5, value=-2.0, critic_solve_time_s=1e-4, window_fill=60,
                       window_size=60, learning=True)
    obs_a = Observation(np.array([0.2, 0.4]), {})
    obs_b = Observation(np.array([0.3]), {})
    act_a = Action(applied=np.array([12.0]), sample=np.array([11.6]))
    act_b = Action(applied=np.array([3.0, 1.0]), sample=np.array([2.9, 1.2]))
    reused = fill_status(LearnerStatus(), state_a, "kernel_ac_main", obs_a, 1.5, learned, act_a,
                         1e-3, states_rejected=2, solve_failures=1)
    # the first step of a chain: no learning, NaN reward / TD error / value
    fill_status(reused, state_b, "pi", obs_b, 0.0, None, act_b, 2e-3)
    fresh = fill_status(LearnerStatus(), state_b, "pi", obs_b, 0.0, None, act_b, 2e-3)
    assert _same_on_the_wire(reused, fresh)


def fill_state_stub(episode: int, step: int, sec: int) -> TunnelState:
    msg = TunnelState()
    msg.episode, msg.step = episode, step
    msg.header.stamp.sec = sec
    return msg
