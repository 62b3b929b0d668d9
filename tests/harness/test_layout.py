"""The shipped Foxglove layout (docs/foxglove_layout.json) is the one sitl_harness.layout builds."""

from __future__ import annotations

import json

from sitl_harness.layout import layout_json
from tests.conftest import ROOT


def _panels(node: dict) -> list[dict]:
    if node.get("type") == "panel":
        return [node]
    children = [i["content"] for i in node.get("items", [])] + [t["content"] for t in node.get("tabs", [])]
    return [p for c in children for p in _panels(c)]


def test_the_shipped_layout_is_up_to_date() -> None:
    assert (ROOT / "docs" / "foxglove_layout.json").read_text() == layout_json(3)


def test_the_layout_has_the_team_in_3d_the_error_and_mesh_plots_and_every_log() -> None:
    panels = _panels(json.loads(layout_json(3))["content"])
    (three_d,) = [p for p in panels if p["panelType"] == "ThreeDee"]
    topics = three_d["config"]["topics"]
    assert all(topics[t]["visible"] for t in ("/map", "/live/team", "/live/mesh", "/live/explored", "/targets"))
    assert topics["/uav2/ranger/down"]["visible"] and topics["/uav1/odometry"]["showCovariance"]
    plotted = {s["value"] for p in panels if p["panelType"] == "Plot" for s in p["config"]["paths"]}
    assert {"/live/uav0/error.error_m", "/live/uav2/error.sigma_x_m", "/uav1/mesh.counters.received"} <= plotted
    assert {p["config"]["topicToRender"] for p in panels if p["panelType"] == "Log"} == {
        "/uav0/log", "/uav1/log", "/uav2/log"}
