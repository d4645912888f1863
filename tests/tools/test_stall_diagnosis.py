"""A stalled episode names the node it waits for (orchestrate.silent_node), from the counts of
the per-step topics the recorder reports: the plant sends a state and /clock per step, the
agent a command and a status per state it acts on."""
import pytest

from kac_ros_common.topics import PLANTS
from kac_tools.runs.orchestrate import silent_node

P = PLANTS["tunnel"].as_dict()


def counts(states, commands, statuses, clock):
    return {P["state_topic"]: states, P["command_topic"]: commands, "/agent/status": statuses,
            "/clock": clock}


@pytest.mark.parametrize("c, who", [
    (counts(5, 5, 5, 5), "the plant was silent: its last state (step 4) was answered"),
    (counts(5, 4, 4, 5), "the agent was silent: state 4 got no command"),
    (counts(11, 11, 9, 11), "2 status(es) fewer than states"),
    (counts(11, 11, 11, 10), "/clock is behind its states (10 of 11)"),
    (counts(11, 11, 11, 11), "the recorder did not record them all"),
])
def test_the_silent_node_is_named_from_the_per_step_counts(c, who):
    assert who in silent_node(c, P, 11)
