"""The Foxglove layout of the live view (``docs/foxglove_layout.json``), built with ``foxglove.layouts``.

A 3-D panel with the team (:mod:`sitl_harness.live`'s scene, the ranger beams, the detections, the poses),
plots of each estimate's error and sigma and of the mesh counters, and each companion's log. It suits the live
view, its replay, and a run's ``DIR/*.mcap`` opened together (without the ``/live/*`` topics drawn by the view,
the poses and ``/uav{i}/odometry`` with its covariance still show the team).

Run ``python -m sitl_harness.layout [--uavs N] > docs/foxglove_layout.json`` after changing it.
"""

from __future__ import annotations

import argparse
import json

import foxglove.layouts as fl

from companion.flightlog import RANGER_ORIENTATIONS
from sitl_harness.scene import uav_hex

__all__ = ["team_layout"]


def _three_d(n_uavs: int) -> fl.ThreeDeePanel:
    topics: dict[str, object] = {t: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
                                 for t in ("/map", "/targets", "/live/team", "/live/mesh", "/live/explored")}
    for i in range(n_uavs):
        color = uav_hex(i)
        topics[f"/truth/uav{i}/pose"] = fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=0.4)
        topics[f"/uav{i}/odometry"] = fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color=color,
                                                                       show_covariance=True, covariance_color=color)
        topics[f"/uav{i}/pose"] = fl.BaseRendererPoseTopicSettings(visible=False)
        topics[f"/uav{i}/detections"] = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
        topics[f"/uav{i}/explored"] = fl.BaseRendererGridTopicSettings(visible=False)
        for name in RANGER_ORIENTATIONS:
            topics[f"/uav{i}/ranger/{name}"] = fl.BaseRendererLaserScanTopicSettings(visible=True, point_size=6,
                                                                                     flat_color=color)
    camera = fl.ThreeDeeCameraState(distance=22.0, perspective=True, phi=50.0, theta_offset=0.0,
                                    target=(0.0, 4.0, 0.0), target_offset=(0.0, 0.0, 0.0),
                                    target_orientation=(0.0, 0.0, 0.0, 1.0), fovy=45.0, near=0.05, far=500.0)
    return fl.ThreeDeePanel(title="team", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-none", camera_state=camera, topics=topics))


def _plot(title: str, series: list[tuple[str, str, str]]) -> fl.PlotPanel:
    """(path, label, colour) per series, against the message time (its log time: simulated)."""
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label, color=color, enabled=True, timestamp_method="receiveTime")
               for path, label, color in series],
        show_legend=True, legend_display="top", is_synced=True, x_axis_val="timestamp"))


def team_layout(n_uavs: int = 3) -> fl.Layout:
    """The layout for a team of ``n_uavs``."""
    uavs = range(n_uavs)
    errors = _plot("estimate error and sigma, m", [
        s for i in uavs for s in ((f"/live/uav{i}/error.error_m", f"uav{i} error", uav_hex(i)),
                                  (f"/live/uav{i}/error.sigma_x_m", f"uav{i} sigma x", uav_hex(i)))])
    mesh = _plot("mesh messages received / dropped", [
        s for i in uavs for s in ((f"/uav{i}/mesh.counters.received", f"uav{i} received", uav_hex(i)),
                                  (f"/uav{i}/mesh.counters.dropped", f"uav{i} dropped", uav_hex(i)))])
    logs = fl.TabContainer(tabs=[fl.TabItem(title=f"uav{i} log", content=fl.LogPanel(
        config=fl.LogConfig(topic_to_render=f"/uav{i}/log", min_log_level=1))) for i in uavs])
    side = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=errors), fl.SplitItem(content=mesh),
                                                         fl.SplitItem(content=logs)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=_three_d(n_uavs)), fl.SplitItem(proportion=1, content=side)]))


def layout_json(n_uavs: int = 3) -> str:
    """:func:`team_layout` as the indented JSON of ``docs/foxglove_layout.json``."""
    return json.dumps(json.loads(team_layout(n_uavs).to_json()), indent=1) + "\n"


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", type=int, default=3)
    print(layout_json(p.parse_args().uavs), end="")
