"""What a flight log holds: its JSON channels' schemas, the flight phases, the fault kinds other processes
read, and the rangers' beam directions (the module :mod:`companion.flightlog` lists the channels)."""

from __future__ import annotations

import math
from typing import Any

from companion.localisation.rangers import RANGER_GEOMETRY

__all__ = [
    "ACTION_SCHEMA",
    "AUTOPILOT_SCHEMA",
    "EKF_SCHEMA",
    "FAULT_AUTOPILOT",
    "FAULT_CAMERA",
    "FAULT_COMPILED_IN_FLIGHT",
    "FAULT_LOCKSTEP_WAIT",
    "FAULT_MESH",
    "FAULT_SCHEMA",
    "MESH_SCHEMA",
    "PHASES",
    "PHASE_SCHEMA",
    "PLANNER_SCHEMA",
    "RANGER_ORIENTATIONS",
]

#: Ranger names and their beam direction in the body frame (FLU: x forward, y left, z up) as (yaw, pitch), rad.
RANGER_ORIENTATIONS: dict[str, tuple[float, float]] = {
    "forward": (0.0, 0.0),
    "back": (math.pi, 0.0),
    "left": (math.pi / 2, 0.0),
    "right": (-math.pi / 2, 0.0),
    "up": (0.0, -math.pi / 2),
    "down": (0.0, math.pi / 2),
}
#: The rangers in the order of the six-range arrays.
RANGER_ORDER = tuple(g.name for g in RANGER_GEOMETRY)

_COV3 = {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
         "minItems": 3, "maxItems": 3}

#: JSON schema of ``p/ekf``.
EKF_SCHEMA: dict[str, Any] = {
    "title": "uav_search.EkfState",
    "description": "EKF state after an update: pose in world ENU, covariance of (x, y, yaw), ranger innovations",
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "mission time, s"},
        "x_m": {"type": "number"}, "y_m": {"type": "number"}, "z_m": {"type": "number"},
        "yaw_rad": {"type": "number", "description": "ENU yaw (0 = +x), rad"},
        "covariance": {**_COV3, "description": "3x3 covariance of (x_m, y_m, yaw_rad)"},
        "innovations": {"type": "array", "items": {"type": "object"}, "description": "one entry per ranger reading"},
    },
    "required": ["t_s", "x_m", "y_m", "z_m", "yaw_rad", "covariance"],
}
#: JSON schema of ``p/autopilot``.
AUTOPILOT_SCHEMA: dict[str, Any] = {
    "title": "uav_search.AutopilotOdometry",
    "description": "The autopilot's own odometry (LOCAL_POSITION_NED and ATTITUDE's yaw, in its drifting NED frame) "
                   "as it stood at a ranger set: what its position and velocity loops hold, beside the estimate",
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "mission time of the ranger set, s"},
        "odom_t_s": {"type": "number", "description": "the odometry sample's own time, s"},
        "n_m": {"type": "number"}, "e_m": {"type": "number"}, "d_m": {"type": "number"},
        "vn_m_s": {"type": "number"}, "ve_m_s": {"type": "number"}, "vd_m_s": {"type": "number"},
        "yaw_ned_rad": {"type": "number", "description": "NED yaw (0 = north, clockwise), rad"},
    },
    "required": ["t_s", "odom_t_s", "n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "vd_m_s", "yaw_ned_rad"],
}
#: JSON schema of ``p/actions``.
ACTION_SCHEMA: dict[str, Any] = {
    "title": "uav_search.Action",
    "description": "The action executed at a decision step and who chose it",
    "type": "object",
    "properties": {
        "t_s": {"type": "number"},
        "step": {"type": "integer"},
        "action": {"type": "string"},
        "source": {"type": "string", "enum": ["planner", "reflex", "policy"]},
        "reason": {"type": "string"},
    },
    "required": ["t_s", "step", "action", "source"],
}
#: JSON schema of ``p/faults``.
FAULT_SCHEMA: dict[str, Any] = {
    "title": "uav_search.Fault",
    "description": "A fault seen by the companion (link loss, offboard rejected, sensor timeout, ...)",
    "type": "object",
    "properties": {"t_s": {"type": "number"}, "kind": {"type": "string"}, "detail": {"type": "string"}},
    "required": ["t_s", "kind"],
}
#: Fault kind of a lockstep step that went on without its telemetry or camera frame after waiting for them.
FAULT_LOCKSTEP_WAIT = "lockstep wait"
#: Fault kind of a numba compilation once the mission's clock runs (it stalled a step).
FAULT_COMPILED_IN_FLIGHT = "compiled in flight"
#: Fault kind of an autopilot command that failed in a way the mission does not expect (MAVSDK's errors: e.g. a
#: parameter it set again and again within its wall-time retries without an answer).
FAULT_AUTOPILOT = "autopilot"
#: Fault kinds of a camera and a mesh link that could not be opened: the UAV flies without them.
FAULT_CAMERA = "camera"
FAULT_MESH = "mesh"
#: JSON schema of ``p/planner``.
PLANNER_SCHEMA: dict[str, Any] = {
    "title": "uav_search.PlannerStep",
    "description": "One planner step: free-form statistics (episodes, values, belief summary)",
    "type": "object",
    "properties": {"t_s": {"type": "number"}},
    "required": ["t_s"],
}
#: The phases of a flight, in order (``p/phase``): from arming to the end of the take-off climb, the hover that
#: initialises localisation, the search, the hold until the team acknowledged a detection, and the landing
#: (the move to the spot, the floor check and the descent).
PHASES = ("take-off", "init hover", "search", "ack hold", "landing")
#: JSON schema of ``p/phase``.
PHASE_SCHEMA: dict[str, Any] = {
    "title": "uav_search.Phase",
    "description": "The flight phase the mission entered",
    "type": "object",
    "properties": {"t_s": {"type": "number"}, "phase": {"type": "string", "enum": list(PHASES)}},
    "required": ["t_s", "phase"],
}
MESH_SCHEMA: dict[str, Any] = {
    "title": "uav_search.MeshStatus",
    "description": "Observation sharing: counters, peer table, cells applied from peers, team detection",
    "type": "object",
    "properties": {"t_s": {"type": "number"}, "counters": {"type": "object"}, "peers": {"type": "object"},
                   "applied_cells": {"type": "integer"}, "team_detection": {"type": ["array", "null"]}},
    "required": ["t_s"],
}
#: Who may choose an action (``p/actions`` source).
ACTION_SOURCES = ("planner", "reflex", "policy")
