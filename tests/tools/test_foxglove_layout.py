"""The Foxglove layout in the repository (src/kac_tools/foxglove/tunnel.json): valid JSON, every
panel of the layout tree configured, and every plotted message path a field of a topic that a
bag from scripts/run.sh holds; the README says how to open a bag with it."""
import json

import pytest

from ros_helpers import ROOT, require_ros

pytestmark = pytest.mark.ros

require_ros()

from kac_tools.bags.bag import read_metadata  # noqa: E402
from kac_tools.bags.recorder import _message_class  # noqa: E402

LAYOUT = ROOT / "src" / "kac_tools" / "foxglove" / "tunnel.json"


def _leaves(tree):
    if isinstance(tree, str):
        return [tree]
    return _leaves(tree["first"]) + _leaves(tree["second"])


def test_layout_plots_fields_the_bags_hold(recorded_runs):
    layout = json.loads(LAYOUT.read_text())
    panels = _leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    info = read_metadata(recorded_runs["main"] / "episode_000")["rosbag2_bagfile_information"]
    types = {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
             for t in info["topics_with_message_count"]}
    plotted = set()
    for panel in panels:
        assert panel.startswith("Plot!")
        for path in layout["configById"][panel]["paths"]:
            topic, field = path["value"].split(".", 1)
            assert topic in types, path
            assert field in _message_class(types[topic]).get_fields_and_field_types(), path
            plotted.add(path["value"])
    assert {"/tunnel/state.co_peak", "/tunnel/jet_fan_command.fan_count",
            "/agent/status.td_error"} <= plotted


def test_readme_says_how_to_open_a_bag_with_the_layout():
    readme = (ROOT / "README.md").read_text()
    assert "src/kac_tools/foxglove/tunnel.json" in readme
