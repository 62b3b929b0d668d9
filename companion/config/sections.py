"""The configuration's sections: one frozen dataclass per TOML table, every key declared with its rules.

Each key is an :func:`~companion.config.options.opt` field: its unit in its name (``_s``, ``_m``, ``_deg``,
``_hz`` ...), a default (the paper's value where the paper gives one, see ``docs``/DESIGN.md), a range and,
where a range does not say enough, a check function of this module (a MAVSDK URL, a ``host:port`` peer, a
log folder ...). :data:`SECTIONS` names the tables in their order: the order of the loaded configuration, of
a written file and of the reference.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from companion.config.options import opt
from companion.strategy import STRATEGIES
from companion.tags import TAG36H11_COUNT

__all__ = [
    "SECTIONS",
    "AutopilotConfig",
    "CameraConfig",
    "ClockConfig",
    "LocalisationConfig",
    "LogConfig",
    "MeshConfig",
    "MissionConfig",
    "PlannerConfig",
    "ScenarioConfig",
    "UavConfig",
]

#: MAVSDK connection URL schemes accepted in ``autopilot.url``.
AUTOPILOT_SCHEMES = ("udpin", "udpout", "udp", "tcpin", "tcpout", "tcp", "serial")
_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9_.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")


def _check_url(url: str) -> str | None:
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in AUTOPILOT_SCHEMES or not rest:
        return f"must be a MAVSDK connection URL <scheme>://<address> with scheme one of {list(AUTOPILOT_SCHEMES)}"
    if scheme == "serial":
        dev, _, baud = rest.rpartition(":")
        if not dev.startswith("/") or not baud.isdigit():
            return "a serial URL reads serial://<device>:<baud>, e.g. serial:///dev/ttyAMA0:921600"
    else:
        m = _HOST_PORT.match(rest)
        if m is None or not 0 < int(m["port"]) < 65536:
            return f"a {scheme} URL reads {scheme}://<host>:<port> with port 1..65535"
    return None


def _check_peer(peer: str) -> str | None:
    m = _HOST_PORT.match(peer)
    if m is None or not 0 < int(m["port"]) < 65536:
        return 'must read "host:port" with port 1..65535'
    return None


def _check_device(device: int | str) -> str | None:
    if isinstance(device, int):
        return None if device >= 0 else "a device index must be >= 0"
    return None if device.strip() else "a device URL / path must not be empty"


def _check_odd(n: int) -> str | None:
    return None if n % 2 == 1 else "must be odd (one sub-ray on the axis)"


def _check_host(host: str) -> str | None:
    return None if re.fullmatch(r"[A-Za-z0-9.\-:]+", host) else "must be a host name or IP address"


def _check_log_dir(path: Path) -> str | None:
    """A folder that exists or can be made: no file in its place or on its way (a path ending in ``.mcap``
    names the flight log itself, as :class:`companion.flightlog.FlightLog` takes it: only its folders count)."""
    for p in path.parents if path.suffix == ".mcap" else (path, *path.parents):
        if p.exists():
            if p.is_dir():
                return None
            return "a file, not a folder" if p == path else f"{p} is a file, not a folder"
    return None


def _check_name(name: str) -> str | None:
    if not re.fullmatch(r"[A-Za-z0-9_\-]+", name):
        return "must be non-empty letters, digits, '_' or '-' (it names log topics and files)"
    return None


# ---------------------------------------------------------------------------------------------------------
# sections


@dataclass(frozen=True)
class UavConfig:
    """``[uav]``: which UAV of the team this companion flies."""

    index: int = opt(0, "0-based UAV index i in the team (ports, start pose, mesh id derive from it)", ge=0, le=254)
    sysid: int = opt(None, "MAVLink system id of the autopilot", ge=1, le=255, auto="uav.index + 1")
    name: str = opt(None, "name in logs and log topics", check=_check_name, auto='"uav" + uav.index, e.g. "uav0"')


@dataclass(frozen=True)
class ScenarioConfig:
    """``[scenario]``: the known map and the start pose."""

    path: Path = opt(Path("scenario.toml"), "scenario (map) file; relative to the config file's folder",  # noqa: RUF009
                      relative_to_config=True)
    start_index: int = opt(None, "index into the scenario's starts_for(mesh.team_size)", ge=0, auto="uav.index")
    start_x_m: float | None = opt(None, "override of the start x, m (world ENU)", auto="the scenario start's")
    start_y_m: float | None = opt(None, "override of the start y, m (world ENU)", auto="the scenario start's")
    start_yaw_deg: float | None = opt(None, "override of the start yaw, deg (0 = +x/east, 90 = +y/north)",
                                       ge=-360.0, le=360.0, auto="the scenario start's")


@dataclass(frozen=True)
class AutopilotConfig:
    """``[autopilot]``: the MAVLink link to PX4 (or the harness's emulator) through MAVSDK."""

    url: str = opt("udpin://127.0.0.1:14540", "MAVSDK connection URL (udpin://host:port, serial:///dev/tty:baud)",
                    check=_check_url)
    connect_timeout_s: float = opt(10.0, "give up connecting after this long, s", gt=0.0, le=600.0)
    mavsdk_compid: int = opt(196, "MAVLink component id of the companion (196 = MAV_COMP_ID_ONBOARD_COMPUTER2)",
                              ge=1, le=255)
    link_loss_timeout_s: float = opt(3.0, "no heartbeat for this long = link lost, s", gt=0.0, le=60.0)
    on_link_loss: str = opt("wait", "on link loss: wait for the link to come back, or exit", choices=("wait", "exit"))
    reconnect_wait_s: float = opt(60.0, "with on_link_loss = wait: exit after waiting this long, s", gt=0.0)
    offboard_retry_max: int = opt(5, "attempts to start offboard mode before giving up", ge=1, le=100)
    offboard_retry_backoff_s: float = opt(0.5, "wait between offboard attempts (doubled each time), s",
                                           gt=0.0, le=10.0)
    setpoint_stream_lead_s: float = opt(1.0, "stream setpoints this long before starting offboard (PX4 rule), s",
                                         ge=0.5, le=10.0)
    position_gain_1_s: float = opt(0.95, "the autopilot's horizontal position gain (PX4 MPC_XY_P): it commands the "
                                    "reference's velocity plus this times the reference's lead over the odometry, "
                                    "which the reflex counts as closing speed, 1/s", ge=0.0, le=10.0)


@dataclass(frozen=True)
class ClockConfig:
    """``[clock]``: wall-clock or lockstep time."""

    mode: str = opt("auto", "auto: probe the lockstep commit, UNSUPPORTED => realtime; realtime; lockstep",
                     choices=("auto", "realtime", "lockstep"))
    probe_timeout_s: float = opt(2.0, "auto: wait this long for the probe's answer (silence => realtime), s",
                                  gt=0.0, le=60.0)


@dataclass(frozen=True)
class MissionConfig:
    """``[mission]``: the search mission (the paper's parameters, Sec. V)."""

    t_f_s: float = opt(1.0, "decision period t_f: one action per step, s", gt=0.0, le=10.0)
    t_max_s: float = opt(600.0, "mission time limit t_max (failure when the target is not found), s", gt=0.0)
    search_altitude_m: float = opt(1.5, "take-off and search altitude above the floor, m", gt=0.0)
    hover_init_s: float = opt(5.0, "hover after take-off to initialise localisation and the mesh, s", ge=0.0)
    init_sweep_deg: float = opt(45.0, "during that hover the heading turns this far and back (a triangle over "
                                "hover_init_s, within v_psi), so that the beams see the walls at several angles: "
                                "one beam on one wall fixes neither the heading nor the distance, the range's "
                                "change as the beam turns fixes both; 0: hold the heading, deg", ge=0.0, le=90.0)
    takeoff_stagger_s: float = opt(2.0, "UAV i of the team takes off i times this after the first, s (each climb done "
                                   "before the next starts: the estimates are still off by the start's N(0, 0.5 m) "
                                   "and the peers' shared positions with them)", ge=0.0, le=60.0)
    takeoff_altitude_step_m: float = opt(0.5, "the team's take-off altitudes, one step apart around "
                                         "search_altitude_m, the first UAV highest (inside the planner's band), m",
                                         ge=0.0, le=2.0)
    setpoint_hz: float = opt(10.0, "send the reference and check the avoidance reflex this often, in every phase "
                              "of flight, Hz", gt=0.0, le=50.0)
    brake_m_s2: float = opt(1.5, "deceleration of the reference when an action stops the UAV (a turn or hover "
                             "after Forward), and the largest acceleration of any reference, m/s^2", gt=0.0,
                             le=10.0)
    v_x_m_s: float = opt(0.8, "forward speed v_x (Forward moves v_x t_f; Backward -v_x t_f / 2), m/s",
                          gt=0.0, le=5.0)
    v_y_m_s: float = opt(0.4, "sideways speed v_y (Go-left / Go-right), m/s", gt=0.0, le=5.0)
    v_z_m_s: float = opt(0.5, "vertical speed v_z (Go-up / Go-down), m/s", gt=0.0, le=3.0)
    v_psi_deg_s: float = opt(30.0, "yaw rate v_psi (Turn-left / Turn-right), deg/s", gt=0.0, le=180.0)
    d_c_m: tuple[float, ...] = opt((0.3, 0.3, 0.3), "safety zone d_c (x, y, z) that triggers avoidance, m",
                                    gt=0.0, le=5.0, length=3)
    reflex_latency_s: float = opt(0.3, "from a ranger reading to the airframe braking: the step, the setpoint and "
                                   "the attitude's reversal (the reflex fires when the range less the stopping "
                                   "distance at the closing speed is inside d_c; 0.31 s measured on the simulated "
                                   "quadrotor from 0.8 m/s), s",
                                   ge=0.0, le=2.0)
    min_altitude_m: float = opt(0.5, "lowest altitude the planner may choose, m", gt=0.0)
    max_altitude_m: float = opt(2.5, "highest altitude the planner may choose, m", gt=0.0)
    target_tag_ids: tuple[int, ...] | None = opt(None, "AprilTag 36h11 ids that count as the target",
                                                  ge=0, le=TAG36H11_COUNT - 1, auto="the scenario's targets")
    seed: int = opt(0, "random seed of the planner and every stochastic choice", ge=0, le=2**63 - 1)


@dataclass(frozen=True)
class LocalisationConfig:
    """``[localisation]``: odometry fused with the rangers against the known map (particles by default, or the EKF)."""

    initial_sigma_m: float = opt(0.5, "initial x, y standard deviation (paper: N(0, 0.5 m)), m", gt=0.0, le=10.0)
    initial_yaw_sigma_deg: float = opt(3.0, "initial yaw standard deviation, deg", gt=0.0, le=180.0)
    odom_drift_sigma_m: float = opt(0.2, "odometry x, y random walk in flight (paper: 0.2 m), m per sqrt(s)",
                                     ge=0.0, le=5.0)
    odom_drift_yaw_sigma_deg: float = opt(5.0, "odometry yaw random walk in flight (paper: 5 deg), deg per sqrt(s)",
                                           ge=0.0, le=90.0)
    ranger_sigma_m: float = opt(0.03, "ranger noise used in the update (sensor + model error), m", gt=0.0, le=1.0)
    gate_sigma: float = opt(3.0, "Mahalanobis gate on ranger innovations, standard deviations", gt=0.0, le=100.0)
    ranger_max_m: float = opt(4.0, "ranger maximum range: a reading at or beyond it means nothing in range, m",
                               gt=0.0, le=100.0)
    ranger_fov_deg: float = opt(27.0, "each horizontal ranger's field of view, as the sensor's (the VL53L1X's 27 deg): "
                                "the range model is the nearest return over it; 0: a single ray along the axis, deg",
                                ge=0.0, lt=180.0)
    ranger_fan_rays: int = opt(3, "sub-rays sampling that field of view in the range model, odd", ge=1, le=99,
                               check=_check_odd)
    method: str = opt("mcl", "mcl: Monte Carlo localisation (particles scored on the rangers against the map); "
                       "ekf: the map-based EKF with its relocaliser (docs/LOCALISATION.md)", choices=("mcl", "ekf"))
    particles: int = opt(1000, "method = mcl: number of particles", ge=10, le=100_000)


@dataclass(frozen=True)
class CameraConfig:
    """``[camera]``: the downward camera."""

    source: str = opt("sim", "sim: the harness's frame stream; device: cv2.VideoCapture; none: no camera",
                       choices=("sim", "device", "none"))
    host: str = opt("127.0.0.1", "source = sim: host of the frame stream")
    port: int = opt(None, "source = sim: TCP port of the frame stream", ge=1, le=65535, auto="5600 + uav.index")
    device: int | str = opt(0, "source = device: cv2.VideoCapture index (int) or URL / GStreamer pipeline (str)",
                             check=_check_device)
    width_px: int = opt(640, "image width, px", ge=16, le=8192)
    height_px: int = opt(480, "image height, px", ge=16, le=8192)
    hfov_deg: float = opt(70.0, "horizontal field of view, deg", gt=1.0, lt=179.0)
    rate_hz: float = opt(10.0, "frames processed per second, Hz", gt=0.0, le=120.0)


@dataclass(frozen=True)
class PlannerConfig:
    """``[planner]``: the motion planner (ABT on the Ob-Dec-POMDP, or the lawnmower baseline)."""

    policy: str = opt("lawnmower", "lawnmower: coverage baseline; abt: ABT on the Ob-Dec-POMDP (docs/PLANNER.md)",
                       choices=("lawnmower", "abt"))
    reward_option: str = opt("A", "reward table of the paper, option A or B", choices=("A", "B"))
    strategy: str = opt("independent", "team strategy: independent, divided (split the hall) or informed (shared)",
                         choices=STRATEGIES)
    episodes_per_step: int = opt(2000, "ABT episodes per decision step (the budget in lockstep)", ge=1,
                                  le=10_000_000)
    time_budget_s: float = opt(None, "ABT wall-time budget per decision step in realtime (< mission.t_f_s), s",
                                gt=0.0, auto="0.5 * mission.t_f_s")
    discount: float = opt(0.95, "discount factor gamma", gt=0.0, lt=1.0)
    ucb_c: float = opt(30.0, "UCB exploration constant c (rewards are in the hundreds)", ge=0.0, le=1000.0)
    max_depth: int = opt(90, "longest simulated history, steps", ge=1, le=100_000)
    share_confidence: float = opt(0.9, "lambda: fraction of particles removed on a peer's explored cell",
                                   ge=0.0, le=1.0)


@dataclass(frozen=True)
class MeshConfig:
    """``[mesh]``: observation sharing with the team over UDP (companion.mesh_link)."""

    enabled: bool = opt(False, "share observations with the team (every strategy reports a detection; only "
                         "'informed' uses peers' explored cells)")
    team_size: int = opt(3, "number of UAVs in the team", ge=1, le=255)
    host: str = opt("0.0.0.0", "address the mesh socket binds (127.0.0.1 in simulation)", check=_check_host)
    port: int = opt(None, "UDP port this companion listens on", ge=1, le=65535, auto="15000 + uav.index")
    mode: str = opt("unicast", "how peers are addressed: unicast (peer list), broadcast or multicast (groups)",
                     choices=("unicast", "broadcast", "multicast"))
    peers: tuple[str, ...] = opt((), 'peers as "host:port" (in simulation: the harness relay)', check=_check_peer)
    key_file: Path | None = opt(  # noqa: RUF009
        None, "file holding the HMAC key (relative to the config file's folder)",
        relative_to_config=True, auto="none: unauthenticated (refused when enabled)")
    mission_id: str = opt("", "the mission's identity, the same for the whole team and new for every mission (the "
                           "harness draws one per run; on boards the launch sets it): messages of any other mission "
                           "under the same key are rejected; empty: none (a recording of an earlier mission is then "
                           "told apart only by its timestamps)")
    peer_timeout_s: float = opt(3.0, "a peer not heard for this long is lost, s", gt=0.0)
    max_age_s: float = opt(5.0, "messages older than this (mission time) are stale and dropped, s", gt=0.0)
    detection_repeat_s: float = opt(0.25, "repeat a detection this often until every live peer acknowledged it, s",
                                     gt=0.0)
    ack_wait_s: float = opt(5.0, "after a detection, hold at most this long for the peers' acknowledgements "
                             "before landing, s", ge=0.0)
    peer_safety_m: float = opt(1.0, "a peer's shared position closer than this (horizontally, at about the same "
                                "altitude) triggers the avoidance reflex, m", gt=0.0)
    peer_altitude_band_m: float = opt(0.5, "a peer counts as at the same altitude within this, m", gt=0.0)


@dataclass(frozen=True)
class LogConfig:
    """``[log]``: the flight log (one MCAP per mission) and its retention."""

    dir: Path = opt(Path("logs"), "folder of the MCAP flight logs (relative to the working directory)",  # noqa: RUF009
                     check=_check_log_dir)
    keep_n: int = opt(20, "keep at most this many flight logs (oldest deleted first)", ge=1)
    keep_gb: float = opt(2.0, "keep at most this many gigabytes of flight logs, GB", gt=0.0)
    camera_jpeg_hz: float = opt(1.0, "camera frames written to the log per second (0: none), Hz", ge=0.0, le=120.0)
    flush_s: float = opt(1.0, "flush the log at least this often (wall time; crash loses at most this), s",
                          gt=0.0, le=1.0)
    level: str = opt("INFO", "Python logging level forwarded to the console and the flight log",
                      choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    result_file: Path | None = opt(  # noqa: RUF009
        None, "write how the mission ended here as JSON (companion.outcome; relative to the working directory)",
        auto="none: not written")


#: The TOML tables of a configuration file, in order, and their dataclasses.
SECTIONS: dict[str, type] = {
    "uav": UavConfig,
    "scenario": ScenarioConfig,
    "autopilot": AutopilotConfig,
    "clock": ClockConfig,
    "mission": MissionConfig,
    "localisation": LocalisationConfig,
    "camera": CameraConfig,
    "planner": PlannerConfig,
    "mesh": MeshConfig,
    "log": LogConfig,
}
