"""One control step -> kac_msgs/LearnerStatus fields (shared by the agent node and the
in-process runner, so a bag and an in-process log say the same thing). No message import: it
fills the object it is given."""
from __future__ import annotations

import math

import numpy as np

from kac_controller.interface import Action, Observation, StepInfo


def fill_status(msg, state_msg, controller_name: str, obs: Observation, reward: float,
                info: StepInfo | None, action: Action, elapsed_s: float, *,
                states_rejected: int = 0, solve_failures: int = 0):
    """``info`` is None for a step the controller did not learn from (the first of a chain):
    then reward, td_error and value are NaN."""
    msg.header.stamp = state_msg.header.stamp
    msg.episode, msg.step, msg.controller = state_msg.episode, state_msg.step, controller_name
    msg.reward = float(reward) if info is not None else math.nan
    msg.state = np.asarray(obs.state, dtype=float).ravel().tolist()
    msg.action_sample = np.asarray(action.sample, dtype=float).ravel().tolist()
    msg.action_applied = np.asarray(action.applied, dtype=float).ravel().tolist()
    if info is not None:
        msg.td_error, msg.value = float(info.td_error), float(info.value)
        msg.critic_solve_time = float(info.critic_solve_time_s) or float(elapsed_s)
        msg.window_fill, msg.window_size = int(info.window_fill), int(info.window_size)
        msg.learning = bool(info.learning)
    else:
        msg.td_error = msg.value = math.nan
        msg.critic_solve_time = 0.0
        msg.window_fill = msg.window_size = 0
        msg.learning = False
    msg.states_rejected, msg.solve_failures = int(states_rejected), int(solve_failures)
    return msg
