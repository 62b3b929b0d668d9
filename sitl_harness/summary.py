"""A mission's result: who found the target, the figures of ``summary.json``, its validity, the printed outcome.

The :class:`Referee` reads every mesh datagram the relay passes, with the team key, and judges the mission as the
team sees it (success: a companion reports the target over the mesh within :data:`SUCCESS_RADIUS_M` of the truth
before t_max). When the mission has ended, :func:`summarise` builds the summary from the referee, the companions'
outcomes and their flight logs, with every collision explained (:func:`sitl_harness.report.collision_details`)
and the mission's validity (:func:`invalid_reasons`); :func:`print_summary` prints it as a person reads it. Kept
apart from :mod:`sitl_harness.run`, which flies the mission: this judges it and needs no process or socket.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from companion.flightlog import FAULT_AUTOPILOT, FAULT_CAMERA, FAULT_COMPILED_IN_FLIGHT, FAULT_LOCKSTEP_WAIT, FAULT_MESH
from companion.mesh_link import MeshDecodeError, decode
from companion.world import ExplorationGrid
from sitl_harness.companions import MissionSpec, UavOutcome
from sitl_harness.provenance import code_commit
from sitl_harness.report import FlightTrack, MissionLogs, collision_details, estimate_errors_m, is_collision
from sitl_harness.server import Harness, HarnessConfig
from sitl_harness.truthlog import TruthPose

__all__ = ["SUCCESS_RADIUS_M", "Referee", "invalid_reasons", "print_summary", "summarise"]

#: A reported target position counts as found within this distance of the truth, m (issue 5).
SUCCESS_RADIUS_M = 0.5


@dataclass
class Referee:
    """Reads every mesh datagram the relay passes (with the team key): the first detection, the coverage.

    Parameters
    ----------
    key : bytes
        The team key.
    grid : ExplorationGrid
        The team's exploration grid (message size check, coverage).
    mission : int
        The mission's identity (:func:`companion.mesh_link.mission_tag` of its ``mesh.mission_id``).
    """

    key: bytes
    grid: ExplorationGrid
    mission: int = 0
    detection: tuple[float, int, float, float] | None = None  # (t_s, detector, x_m, y_m): the first report
    explored: dict[int, frozenset[int]] = field(default_factory=dict)  # latest per sender
    messages: int = 0
    undecodable: int = 0

    def on_datagram(self, sender: int, data: bytes, t_s: float) -> None:
        """One datagram as it entered the relay from UAV ``sender`` at simulated time ``t_s``."""
        try:
            m = decode(data, self.key, grid_cells=self.grid.n_cells, mission=self.mission)
        except MeshDecodeError:
            self.undecodable += 1
            return
        self.messages += 1
        self.explored[m.sender_id] = m.explored | self.explored.get(m.sender_id, frozenset())
        if m.target_detected and self.detection is None and m.detector_id == m.sender_id:
            self.detection = (t_s, m.sender_id, m.target_x_m, m.target_y_m)

    def coverage_fraction(self) -> float:
        """Searchable cells any UAV reported explored, over all searchable cells."""
        team = frozenset().union(*self.explored.values())
        ids = np.fromiter(team, dtype=np.int64, count=len(team))
        return int(self.grid.searchable[ids].sum()) / max(1, self.grid.n_searchable)


def summarise(cfg: HarnessConfig, spec: MissionSpec, harness: Harness, referee: Referee, outcomes: list[UavOutcome],
              truth_log: Path | None, net: dict[str, Any], out: Path, logs: MissionLogs | None = None
              ) -> dict[str, Any]:
    """The figures of issue 5's summary.json (see the README for each key).

    ``logs`` are the truth log and the companions' flight logs, read here from ``truth_log`` and
    ``out / "uav<i>"`` when not given; each file is read once for the RMSE, the peak RSS and the collision
    details.
    """
    target = harness.scenario.targets[cfg.target]
    if logs is None:
        logs = MissionLogs.read(out, truth_log, cfg.n_uavs)
    truth, events, tracks = logs.truth, logs.events, logs.tracks
    det = referee.detection
    error = math.dist(det[2:], (target.x_m, target.y_m)) if det else None
    found = det is not None and error is not None and error <= SUCCESS_RADIUS_M and det[0] <= spec.t_max_s
    total = dict(net.get("total", {}))  # sent: datagrams the companions sent; lost: link copies dropped
    figures = [_flight_log_figures(t, truth.get(i, [])) for i, t in enumerate(tracks)]
    reasons = invalid_reasons(harness, tracks)
    return {
        "valid": not reasons,
        "invalid_reasons": reasons,
        "found": bool(found),
        "found_by": det[1] if found else None,
        "time_to_find_s": round(det[0], 2) if found else None,
        "target_error_m": round(error, 3) if error is not None else None,
        "reported_by": det[1] if det else None,
        "coverage_fraction": round(referee.coverage_fraction(), 4),
        "collisions": sum(1 for e in events if is_collision(e)),
        "collision_details": collision_details(events, truth, tracks),
        "messages_sent": int(total.get("received", 0)),
        "messages_lost": int(total.get("dropped_total", 0)),
        "network": total,
        "localisation_rmse_m": [f.rmse_m for f in figures],
        "localisation_max_error_m": [f.max_error_m for f in figures],
        "companion_peak_rss_mb": [f.peak_rss_mb for f in figures],
        "uavs": [asdict(o) for o in outcomes],
        "seed": cfg.seed,
        "commit": code_commit(),
        "config": {"scenario": str(cfg.scenario), "uavs": cfg.n_uavs, "target": cfg.target, "clock": cfg.clock,
                   **asdict(spec), "net": asdict(harness.relay.model.spec) if harness.relay else None},
        "truth_log": str(truth_log) if truth_log else None,
    }


def invalid_reasons(harness: Harness, tracks: Sequence[FlightTrack | None]) -> list[str]:
    """Why a mission is not a valid measurement; empty when it is.

    Valid: every companion stayed in the lockstep from its first commit to its end (a companion dropped and
    back later was away while the clock ran; one dropped while its process still ran, its heartbeats unheard or
    its step overdue, never came back: seen at a load of 17 on 2 cores, every companion "link lost" at t = 1 s),
    no step ran past its telemetry or camera wait (the companion's
    :data:`~companion.flightlog.FAULT_LOCKSTEP_WAIT` faults) and nothing was compiled once the clock ran (the
    companions' :data:`~companion.flightlog.FAULT_COMPILED_IN_FLIGHT` faults, and the harness's own), and, in
    lockstep, no autopilot command failed unexpectedly (:data:`~companion.flightlog.FAULT_AUTOPILOT`: MAVSDK
    retries a command on wall time, so a harness starved of CPU for a few seconds fails it; seen at a load of 16
    on 2 cores: a take-off altitude set five times without an answer, and every UAV "failed" at t = 1 s), and
    every companion opened its camera and its mesh link (:data:`~companion.flightlog.FAULT_CAMERA`,
    :data:`~companion.flightlog.FAULT_MESH`: seen, a mesh port another process on the machine took between the
    mission's choice of free ports and the companion's bind, and a UAV that searched alone). Each companion's
    faults of one kind are one reason: the first, with how many there were.

    Parameters
    ----------
    harness : Harness
        The harness after its run (its lockstep's drops and rejoins, its compilations).
    tracks : sequence of FlightTrack or None
        Every companion's flight log (None: none).

    Returns
    -------
    list of str
        E.g. ``uav1 dropped from the lockstep at t=3.2 s (back at t=41.0 s)``.
    """
    reasons = []
    lockstep, dt = harness.lockstep, harness.sim.dt_s
    if lockstep is not None:
        for uav, tick in lockstep.rejoins:
            dropped = max((t for u, t in lockstep.drops if u == uav and t <= tick), default=None)
            when = f"at t={dropped * dt:.1f} s" if dropped is not None else "before its first commit"
            reasons.append(f"uav{uav} dropped from the lockstep {when} (back at t={tick * dt:.1f} s)")
        back = {uav for uav, _ in lockstep.rejoins}
        for uav, t_s, why in harness.lockstep_drops:
            if why != "ended" and uav not in back:
                reasons.append(f"uav{uav} dropped from the lockstep at t={t_s:.1f} s while its process ran ({why})")
    for uav, track in enumerate(tracks):
        kinds = (FAULT_LOCKSTEP_WAIT, FAULT_COMPILED_IN_FLIGHT, FAULT_CAMERA, FAULT_MESH) + (
            (FAULT_AUTOPILOT,) if lockstep is not None else ())
        for kind in kinds:
            details = [d for _, k, d in track.faults if k == kind] if track is not None else []
            if details:
                more = f" ({len(details)} such steps)" if kind == FAULT_LOCKSTEP_WAIT else f" ({len(details)} times)"
                what = f"an autopilot command failed: {details[0]}" if kind == FAULT_AUTOPILOT else details[0]
                reasons.append(f"uav{uav}: {what}" + (more if len(details) > 1 else ""))
    for name, t_s, duration_s in harness.compiled_in_flight:
        reasons.append(f"harness: {name} compiled at t={t_s:.1f} s, after the clock started ({duration_s:.1f} s)")
    return reasons


class _LogFigures(NamedTuple):
    rmse_m: float | None  #: horizontal RMSE of the EKF against the truth at the same times
    peak_rss_mb: float | None  #: the companion's peak resident memory, from its planner statistics
    max_error_m: float | None = None  #: the estimate's largest horizontal error at those times


def _flight_log_figures(track: FlightTrack | None, truth: list[TruthPose]) -> _LogFigures:
    """A companion's figures from its flight log (already read): the estimate's horizontal RMSE and largest error
    against ``truth`` (interpolated at the estimate's times), peak RSS."""
    if track is None:
        return _LogFigures(None, None)
    peak_rss_mb = round(track.peak_rss_bytes / 2**20, 1) if track.peak_rss_bytes is not None else None
    if not len(track.ekf) or len(truth) < 2:
        return _LogFigures(None, peak_rss_mb)
    inside, ex, ey = estimate_errors_m(track, truth)
    if not inside.any():
        return _LogFigures(None, peak_rss_mb)
    e2 = ex * ex + ey * ey
    return _LogFigures(round(float(np.sqrt(np.mean(e2))), 3), peak_rss_mb, round(float(np.sqrt(np.max(e2))), 3))


def _per_uav(values: list[float | None], fmt: str) -> str:
    """``uav0 <value>, uav1 -, ...`` with ``fmt`` for each value present."""
    return ", ".join(f"uav{i} {fmt.format(v)}" if v is not None else f"uav{i} -" for i, v in enumerate(values))


def _explain(d: dict[str, Any]) -> str:
    """One collision detail in a line: who, when, what, in which phase, what it believed and did."""
    text = f"uav{d['uav']} hit {d['object']} at {d['t_s']:.1f} s in {d['phase']}"
    true, est = d.get("true_pose"), d.get("estimated_pose")
    if true and est and None not in (true["x_m"], true["y_m"], est["x_m"], est["y_m"]):
        off = math.dist((true["x_m"], true["y_m"]), (est["x_m"], est["y_m"]))
        sigma = f", sigma {d['sigma_m']:.2f} m" if d.get("sigma_m") is not None else ""
        text += f", estimate {off:.2f} m off{sigma}"
    if d.get("last_action") is not None:
        text += f", last action {d['last_action']} by the {d['chosen_by']}"
    return text


def print_summary(s: dict[str, Any]) -> None:
    """The outcome, as a person reads it."""
    c = s["config"]
    if s["found"]:
        print(f"outcome: target {c['target']} found by uav{s['found_by']} after {s['time_to_find_s']:.1f} s, "
              f"placed {s['target_error_m']:.2f} m from the truth")
    elif s["reported_by"] is not None:
        print(f"outcome: target {c['target']} not found: uav{s['reported_by']} reported it "
              f"{s['target_error_m']:.2f} m from the truth (> {SUCCESS_RADIUS_M} m)")
    else:
        print(f"outcome: target {c['target']} not found within {c['t_max_s']:g} s")
    print(f"  coverage {100 * s['coverage_fraction']:.1f} %, collisions {s['collisions']}, mesh messages sent "
          f"{s['messages_sent']}, lost {s['messages_lost']}")
    for d in s.get("collision_details", ()):
        print(f"  collision: {_explain(d)}")
    print(f"  localisation RMSE: {_per_uav(s['localisation_rmse_m'], '{:.2f} m')}")
    print(f"  localisation largest error: {_per_uav(s['localisation_max_error_m'], '{:.2f} m')}")
    print(f"  companion peak RSS: {_per_uav(s['companion_peak_rss_mb'], '{:.0f} MB')}")
    for o in s["uavs"]:
        print(f"  uav{o['uav']}: {o['outcome']}, {o['cells']} cells explored, exit {o['exit_code']}")
    if s["valid"]:
        print("  valid: every companion in the lockstep throughout, no step past its wait, nothing compiled in flight")
    else:
        print("  INVALID, not a measurement (a campaign counts it apart):")
        for reason in s["invalid_reasons"]:
            print(f"    {reason}")
    print(f"  wall time {s['wall_time_s']:.1f} s, seed {s['seed']}")
