"""What a mission's logs say about it: every collision explained, and the trajectories figure.

Both read the same two sources once: the harness's truth log (:func:`sitl_harness.truthlog.read_truth`:
true poses and ``/events``) and each companion's flight log, reduced in one pass by
:func:`read_flight_track` to a :class:`FlightTrack` (the EKF's estimate and covariance, the flight phases,
the actions and who chose them, the six rangers, the planner's peak memory).

A collision is an ``/events`` entry whose text has "collision" or "crash" (the flight stack logs
``crashed: collision with <object>``, with the object the frame touched: a box of the scenario by name,
``hall wall``, ``ceiling`` or ``uav<j>``); a collision of two UAVs is two events, one per UAV.
:func:`collision_details` explains each one with what the companion believed and did at that time:
every value is the last one the companion logged at or before the collision's simulated time (the
companion's mission clock is the simulated time in lockstep).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.flightlog import RANGER_ORIENTATIONS, read_flight_log
from companion.world import ExplorationGrid, Scenario, render_top_view
from sitl_harness.truthlog import TruthPose, read_truth

__all__ = [
    "RANGER_ORDER",
    "SIGMA_BAND_MIN_M",
    "TRAJECTORIES_SIZE_PX",
    "FlightTrack",
    "MissionLogs",
    "collision_details",
    "estimate_errors_m",
    "is_collision",
    "plot_trajectories",
    "read_flight_track",
]

#: Order of ``rangers_m`` in a collision detail: the flight log's ranger names, in the companion's array order
#: (forward, back, left, right, up, down).
RANGER_ORDER: tuple[str, ...] = tuple(RANGER_ORIENTATIONS)
#: The trajectories figure draws the estimate's 2-sigma circle where 2 sigma exceeds this, m.
SIGMA_BAND_MIN_M = 0.3
#: ... from the search phase on (before, the prior of take-off and hover is metres wide) and in flight
#: (estimated height above this, m), at most this radius, m, so that one lost estimate does not cover the map.
_SIGMA_BAND_MIN_Z_M = 0.3
_SIGMA_BAND_MAX_M = 2.0
#: Size of ``trajectories.png``, pixels (width, height).
TRAJECTORIES_SIZE_PX = (1400, 1000)
_DPI = 100
_OBJECT = re.compile(r"collision with (?P<object>.+?)\s*$")


@dataclass
class FlightTrack:
    """One companion's flight log, reduced to what the summary and the figures need.

    Attributes
    ----------
    ekf : ndarray, shape (n, 8)
        Per EKF message: t_s, x_m, y_m, z_m, yaw_rad (world ENU), sigma_m (square root of the largest
        eigenvalue of the covariance's x, y block), yaw_sigma_rad, and 1 where the covariance was finite
        (NaN in the sigma columns otherwise). In time order, as every list and array here.
    phases : list of (t_s, phase)
        The ``/<uav>/phase`` channel (:data:`companion.flightlog.PHASES`).
    actions : list of (t_s, action, source, reason)
        The ``/<uav>/actions`` channel; ``source`` is ``reflex``, ``policy`` or ``planner``.
    rangers : dict of str to ndarray, shape (m, 2)
        Per ranger name (:data:`RANGER_ORDER`): (t_s, range_m) rows.
    peak_rss_bytes : int or None
        The largest ``peak_rss_bytes`` of the ``/<uav>/planner`` channel.
    faults : list of (t_s, kind, detail)
        The ``/<uav>/faults`` channel.
    """

    ekf: np.ndarray = field(default_factory=lambda: np.empty((0, 8)))
    phases: list[tuple[float, str]] = field(default_factory=list)
    actions: list[tuple[float, str, str, str]] = field(default_factory=list)
    rangers: dict[str, np.ndarray] = field(default_factory=dict)
    peak_rss_bytes: int | None = None
    faults: list[tuple[float, str, str]] = field(default_factory=list)


@dataclass
class MissionLogs:
    """A mission's logs, each read once: the truth log's poses and events, and every companion's track.

    Attributes
    ----------
    truth : dict of int to list of TruthPose
        True poses per UAV.
    events : list of dict
        The truth log's ``/events``.
    tracks : list of FlightTrack or None
        Per UAV, its flight log (None: none found).
    """

    truth: dict[int, list[TruthPose]]
    events: list[dict[str, Any]]
    tracks: list[FlightTrack | None]

    @classmethod
    def read(cls, out: Path, truth_log: Path | None, n_uavs: int) -> MissionLogs:
        """Read the truth log (if any) and ``out / "uav<i>"``'s flight log for each of ``n_uavs`` UAVs."""
        truth, events = read_truth(truth_log) if truth_log is not None else ({}, [])
        return cls(truth, events, [read_flight_track(out / f"uav{i}") for i in range(n_uavs)])


def _number(v: Any) -> float:
    return math.nan if v is None else float(v)


def read_flight_track(log_dir: Path) -> FlightTrack | None:
    """Read a companion's flight log once (the newest ``*.mcap`` of ``log_dir``) into a :class:`FlightTrack`.

    Parameters
    ----------
    log_dir : Path
        The companion's log folder (``DIR/uav<i>``).

    Returns
    -------
    FlightTrack or None
        None when the folder holds no flight log.
    """
    logs = sorted(log_dir.glob("*.mcap"))
    if not logs:
        return None
    ekf: list[tuple[float, ...]] = []
    rangers: dict[str, list[tuple[float, float]]] = {}
    track = FlightTrack()
    rss: list[int] = []
    for m in read_flight_log(logs[-1]).messages:
        topic = m.topic
        if topic.endswith("/ekf"):
            e = m.message
            cov = e.get("covariance") or [[None] * 3] * 3
            ekf.append((float(e["t_s"]), _number(e["x_m"]), _number(e["y_m"]), _number(e["z_m"]),
                        _number(e["yaw_rad"]), _number(cov[0][0]), _number(cov[0][1]), _number(cov[1][1]),
                        _number(cov[2][2])))
        elif "/ranger/" in topic:
            if m.message.ranges:
                rangers.setdefault(topic.rsplit("/", 1)[1], []).append((m.log_time_ns * 1e-9,
                                                                         float(m.message.ranges[0])))
        elif topic.endswith("/phase"):
            track.phases.append((float(m.message["t_s"]), str(m.message["phase"])))
        elif topic.endswith("/actions"):
            a = m.message
            track.actions.append((float(a["t_s"]), str(a["action"]), str(a["source"]), str(a.get("reason", ""))))
        elif topic.endswith("/planner") and "peak_rss_bytes" in m.message:
            rss.append(int(m.message["peak_rss_bytes"]))
        elif topic.endswith("/faults"):
            f = m.message
            track.faults.append((float(f["t_s"]), str(f["kind"]), str(f.get("detail", ""))))
    if ekf:
        raw = np.asarray(ekf, dtype=float)
        cxx, cxy, cyy, cyaw = raw[:, 5], raw[:, 6], raw[:, 7], raw[:, 8]
        # largest eigenvalue of [[cxx, cxy], [cxy, cyy]]: (a + c) / 2 + sqrt(((a - c) / 2)^2 + b^2)
        lam = (cxx + cyy) / 2 + np.sqrt(((cxx - cyy) / 2) ** 2 + cxy**2)
        with np.errstate(invalid="ignore"):
            sigma, yaw_sigma = np.sqrt(np.maximum(lam, 0.0)), np.sqrt(np.maximum(cyaw, 0.0))
        finite = np.isfinite(sigma) & np.isfinite(yaw_sigma)
        track.ekf = _by_time(np.column_stack([raw[:, :5], sigma, yaw_sigma, finite.astype(float)]))
    track.rangers = {name: _by_time(np.asarray(rows, dtype=float)) for name, rows in rangers.items()}
    track.phases.sort(key=lambda p: p[0])  # stable: file order within one time
    track.actions.sort(key=lambda a: a[0])
    track.faults.sort(key=lambda f: f[0])
    track.peak_rss_bytes = max(rss) if rss else None
    return track


def estimate_errors_m(track: FlightTrack, truth: Sequence[TruthPose]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The estimate's horizontal error against the truth, interpolated at the estimate's times.

    Parameters
    ----------
    track : FlightTrack
    truth : sequence of TruthPose
        The UAV's truth log (at least two poses), in time order.

    Returns
    -------
    inside : ndarray of bool, shape (n,)
        The rows of ``track.ekf`` with a finite estimate inside the truth log's time span.
    ex_m, ey_m : ndarray, shape (inside.sum(),)
        Estimate minus truth at those rows, world x and y, m.
    """
    t, x, y = track.ekf[:, 0], track.ekf[:, 1], track.ekf[:, 2]
    tt = np.asarray([p[0] for p in truth])
    inside = (t >= tt[0]) & (t <= tt[-1]) & np.isfinite(x) & np.isfinite(y)  # null: a non-finite estimate
    ex = x[inside] - np.interp(t[inside], tt, [p[1] for p in truth])
    ey = y[inside] - np.interp(t[inside], tt, [p[2] for p in truth])
    return inside, ex, ey


def _by_time(rows: np.ndarray) -> np.ndarray:
    """``rows`` sorted by their first column (stable; a log is written in time order, so usually as is)."""
    return rows if np.all(np.diff(rows[:, 0]) >= 0) else rows[np.argsort(rows[:, 0], kind="stable")]


def is_collision(event: Mapping[str, Any]) -> bool:
    """Whether a truth-log ``/events`` entry is a collision (its text has "collision" or "crash")."""
    text = str(event.get("event", ""))
    return "collision" in text or "crash" in text


def _collided_with(text: str) -> str:
    """What was hit, from the event text (``crashed: collision with pillar_sw`` -> ``pillar_sw``)."""
    m = _OBJECT.search(text)
    if m:
        return m["object"]
    return text.removeprefix("crashed:").strip() or "unknown"


def _last_at(times: Sequence[float] | np.ndarray, t_s: float) -> int | None:
    """Index of the last of the sorted ``times`` at or before ``t_s`` (None if all are later)."""
    i = int(np.searchsorted(np.asarray(times, dtype=float), t_s + 1e-9, side="right")) - 1
    return i if i >= 0 else None


def _r(v: float, digits: int = 3) -> float | None:
    return round(float(v), digits) if math.isfinite(float(v)) else None


def _pose(x: float, y: float, z: float, yaw_rad: float) -> dict[str, float | None]:
    return {"x_m": _r(x), "y_m": _r(y), "z_m": _r(z), "yaw_deg": _r(math.degrees(yaw_rad), 1)}


def collision_details(events: Sequence[Mapping[str, Any]], truth: Mapping[int, Sequence[TruthPose]],
                      tracks: Sequence[FlightTrack | None]) -> list[dict[str, Any]]:
    """One entry per collision event of the truth log, explained with the companion's flight log.

    Parameters
    ----------
    events : sequence of dict
        The truth log's ``/events`` entries (``t_s``, ``uav``, ``event``); those that are not collisions
        (:func:`is_collision`) are skipped.
    truth : mapping of int to sequence of TruthPose
        True poses per UAV, (t_s, x_m, y_m, z_m, yaw_enu_rad), in time order.
    tracks : sequence of FlightTrack or None
        Each UAV's flight log (None: none was found).

    Returns
    -------
    list of dict
        In event order, each with ``uav``, ``t_s``, ``phase`` (``unknown`` when none was logged yet),
        ``object``, ``true_pose`` and ``estimated_pose`` (``x_m``, ``y_m``, ``z_m``, ``yaw_deg``; the
        estimate None without one), ``sigma_m``, ``yaw_sigma_deg``, ``rangers_m`` (six values in
        :data:`RANGER_ORDER`, None where that ranger had no reading yet), ``last_action``, ``chosen_by``
        and ``last_action_reason`` (None without an action). Each value is the last logged at or before
        ``t_s``; the true pose is the last truth sample at or before ``t_s`` (the first one if none is).
    """
    out = []
    for e in events:
        if not is_collision(e):
            continue
        uav, t_s = int(e["uav"]), float(e["t_s"])
        d: dict[str, Any] = {"uav": uav, "t_s": round(t_s, 3), "phase": "unknown",
                             "object": _collided_with(str(e["event"])), "true_pose": None, "estimated_pose": None,
                             "sigma_m": None, "yaw_sigma_deg": None, "rangers_m": [None] * len(RANGER_ORDER),
                             "last_action": None, "chosen_by": None, "last_action_reason": None}
        poses = truth.get(uav, ())
        if poses:
            i = _last_at([p[0] for p in poses], t_s)
            d["true_pose"] = _pose(*poses[0 if i is None else i][1:])
        track = tracks[uav] if uav < len(tracks) else None
        if track is not None:
            if (i := _last_at([p[0] for p in track.phases], t_s)) is not None:
                d["phase"] = track.phases[i][1]
            if len(track.ekf) and (i := _last_at(track.ekf[:, 0], t_s)) is not None:
                _, x, y, z, yaw, sigma, yaw_sigma, _finite = track.ekf[i]
                d["estimated_pose"] = _pose(x, y, z, yaw)
                d["sigma_m"], d["yaw_sigma_deg"] = _r(sigma), _r(math.degrees(yaw_sigma), 2)
            for k, name in enumerate(RANGER_ORDER):
                rows = track.rangers.get(name)
                if rows is not None and len(rows) and (i := _last_at(rows[:, 0], t_s)) is not None:
                    d["rangers_m"][k] = _r(rows[i, 1])
            if (i := _last_at([a[0] for a in track.actions], t_s)) is not None:
                _, d["last_action"], d["chosen_by"], d["last_action_reason"] = track.actions[i]
        out.append(d)
    return out


def _subsample(n: int, at_most: int) -> np.ndarray:
    """Indices of at most ``at_most`` evenly spread samples of ``n``, the last one included."""
    if n <= at_most:
        return np.arange(n)
    return np.unique(np.r_[np.linspace(0, n - 1, at_most).astype(int), n - 1])


def plot_trajectories(path: Path, scenario: Scenario, truth: Mapping[int, Sequence[TruthPose]],
                      tracks: Sequence[FlightTrack | None], target: str | None,
                      detection: tuple[float, int, float, float] | None = None,
                      collisions: Sequence[Mapping[str, Any]] = (), title: str = "") -> Path:
    """Write the mission's top view with every UAV's true and estimated path (``trajectories.png``).

    Drawn over the scenario's own top view (:func:`companion.world.render_top_view`: walls, doors, boxes
    coloured by height, starts, targets): each UAV's true path (solid) and its EKF estimate (dashed, same
    colour), the estimate's 2-sigma circle where it is wider than :data:`SIGMA_BAND_MIN_M` (about one a
    second, in flight from the search phase on, at most 2 m in radius), the mission's target, the position
    the referee saw reported, and each collision as a red X at the true pose with a label. Paths are
    subsampled, so a 600 s mission draws in well under 2 s.

    Parameters
    ----------
    path : Path
        The PNG to write, :data:`TRAJECTORIES_SIZE_PX` in size.
    scenario : Scenario
    truth : mapping of int to sequence of TruthPose
        True poses per UAV.
    tracks : sequence of FlightTrack or None
        Each UAV's flight log.
    target : str or None
        The mission's target (a name of ``scenario.targets``).
    detection : tuple (t_s, uav, x_m, y_m), optional
        The first detection the referee saw.
    collisions : sequence of dict
        From :func:`collision_details`.
    title : str
        The figure's title.

    Returns
    -------
    Path
        ``path``.
    """
    from matplotlib import colors as mcolors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import EllipseCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from companion.world import render as _render

    hall = scenario.hall
    px_per_m = 40.0
    img = render_top_view(scenario, None, ExplorationGrid(scenario), px_per_m=px_per_m,
                          n_uavs=max(len(tracks), len(truth)) or None)
    # render's pixel layout (its module docstring): u = M_left + (x - x_min) s, v = M_top + (y_max - y) s
    h_px, w_px = img.shape[:2]
    left = hall.x_min_m - _render._M_LEFT / px_per_m
    top = hall.y_max_m + _render._M_TOP / px_per_m
    w, h = TRAJECTORIES_SIZE_PX
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.imshow(img[:, :, ::-1], extent=(left, left + w_px / px_per_m, top - h_px / px_per_m, top),
              interpolation="bilinear")
    margin = 0.2  # the outer wall band (0.15 m at this scale), not render's title above it
    ax.set_xlim(hall.x_min_m - margin, hall.x_max_m + margin)
    ax.set_ylim(hall.y_min_m - margin, hall.y_max_m + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    colours = [f"C{i}" for i in range(10)]
    handles: list[Line2D] = []
    for uav in range(max(len(tracks), max(truth, default=-1) + 1)):
        c = colours[uav % len(colours)]
        poses = truth.get(uav, ())
        if poses:
            p = np.asarray(poses, dtype=float)[_subsample(len(poses), 3000)]
            ax.plot(p[:, 1], p[:, 2], "-", color=c, linewidth=1.4, alpha=0.95)
        track = tracks[uav] if uav < len(tracks) else None
        if track is not None and len(track.ekf):
            e = track.ekf[_subsample(len(track.ekf), 3000)]
            ax.plot(e[:, 1], e[:, 2], "--", color=c, linewidth=1.1, alpha=0.9)
            # 2-sigma circles where wide, about one per second of the estimate
            span_s = float(track.ekf[-1, 0] - track.ekf[0, 0])
            s = track.ekf[_subsample(len(track.ekf), max(2, int(span_s)))]
            search_s = min((t for t, phase in track.phases if phase == "search"), default=-math.inf)
            wide = s[(np.nan_to_num(2 * s[:, 5]) > SIGMA_BAND_MIN_M) & (s[:, 3] > _SIGMA_BAND_MIN_Z_M)
                     & (s[:, 0] >= search_s)]
            if len(wide):
                d = 2 * np.minimum(2 * wide[:, 5], _SIGMA_BAND_MAX_M)  # diameter of the 2-sigma circle
                ax.add_collection(EllipseCollection(d, d, np.zeros(len(wide)), units="xy",
                                                    offsets=wide[:, 1:3], offset_transform=ax.transData,
                                                    facecolors=mcolors.to_rgba(c, 0.04),
                                                    edgecolors=mcolors.to_rgba(c, 0.35), linewidths=0.6))
        handles.append(Line2D([], [], color=c, label=f"uav{uav}"))
    handles += [Line2D([], [], color="k", linestyle="-", label="true path"),
                Line2D([], [], color="k", linestyle="--", label="estimate (2σ circles where > "
                                                                  f"{SIGMA_BAND_MIN_M:g} m)")]
    if target is not None and target in scenario.targets:
        t = scenario.targets[target]
        ax.plot(t.x_m, t.y_m, marker="*", markersize=20, color="gold", markeredgecolor="black", linestyle="none")
        handles.append(Line2D([], [], marker="*", markersize=12, color="gold", markeredgecolor="black",
                              linestyle="none", label=f"target {target}"))
    if detection is not None:
        t_s, by, x, y = detection
        ax.plot(x, y, marker="P", markersize=12, color="limegreen", markeredgecolor="black", linestyle="none")
        ax.annotate(f"reported by uav{by} at {t_s:.1f} s", (x, y), xytext=(8, -14), textcoords="offset points",
                    fontsize=8, color="darkgreen")
        handles.append(Line2D([], [], marker="P", markersize=10, color="limegreen", markeredgecolor="black",
                              linestyle="none", label="reported detection"))
    for k, col in enumerate(collisions):
        pose = col.get("true_pose")
        if not pose or pose.get("x_m") is None:
            continue
        x, y = pose["x_m"], pose["y_m"]
        ax.plot(x, y, marker="X", markersize=13, color="red", markeredgecolor="white", linestyle="none")
        ax.annotate(f"uav{col['uav']} {col['t_s']:.1f} s: {col['object']} ({col['phase']})", (x, y),
                    xytext=(14, 10 + 14 * (k % 3)), textcoords="offset points", fontsize=8, color="darkred",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7},
                    arrowprops={"arrowstyle": "-", "color": "darkred", "linewidth": 0.6, "shrinkB": 5})
    if collisions:
        handles.append(Line2D([], [], marker="X", markersize=10, color="red", linestyle="none", label="collision"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    ax.set_title(title or scenario.name, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
    return path
