"""The companion's one typed configuration, loaded from a TOML file.

Every parameter of the system lives here, with its unit in its name (``_s``, ``_m``, ``_deg``, ``_hz`` ...),
a default (the paper's value where the paper gives one, see ``docs``/DESIGN.md) and a range. A file
names only what it changes::

    [uav]
    index = 1

    [autopilot]
    url = "udpin://127.0.0.1:14541"

Sections are frozen dataclasses (:class:`UavConfig`, :class:`ScenarioConfig`, ...), gathered in a
:class:`CompanionConfig`. :func:`load_config` checks every key: an unknown section or key, a wrongly
typed, out-of-range or not-allowed value raises :class:`ConfigError`, whose message reads::

    deploy/config/sim-uav0.toml: mission.t_f_s = -1.0: must be > 0

Defaults that depend on other keys (``uav.sysid = uav.index + 1``, ``camera.port = 5600 + uav.index``,
``mesh.port = 15000 + uav.index``, ``scenario.start_index = uav.index``, ``planner.time_budget_s =
0.5 * mission.t_f_s``) are filled in when the configuration is built, so
a loaded configuration holds concrete values only, except ``mission.target_tag_ids`` (``None``: the
scenario's targets, see :func:`companion.assembly.target_tag_ids`), the optional start
overrides and ``log.result_file``. Relative paths of ``scenario.path`` and ``mesh.key_file`` are resolved against
the config file's folder; ``log.dir`` and ``log.result_file`` are taken as given (relative to the working
directory).

:func:`dump_config` writes a configuration (the keys to set, or a whole one) as TOML, checked as a loaded file is:
the harness writes its companions' files with it. :func:`config_reference_markdown` renders the reference of every
key (type, default, unit and range). This module parses and checks only: it does not import the world model. The
scenario, map and start pose it names are loaded by :mod:`companion.assembly`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.errors import FileKeyError
from companion.strategy import STRATEGIES

__all__ = [
    "AutopilotConfig",
    "CameraConfig",
    "ClockConfig",
    "CompanionConfig",
    "ConfigError",
    "LocalisationConfig",
    "LogConfig",
    "MeshConfig",
    "MissionConfig",
    "PlannerConfig",
    "ScenarioConfig",
    "UavConfig",
    "config_reference_markdown",
    "dump_config",
    "load_config",
]

#: Number of tags in the AprilTag 36h11 family (valid ids 0 .. 586).
_TAG36H11_COUNT = 587
#: MAVSDK connection URL schemes accepted in ``autopilot.url``.
AUTOPILOT_SCHEMES = ("udpin", "udpout", "udp", "tcpin", "tcpout", "tcp", "serial")
_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9_.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")


class ConfigError(FileKeyError):
    """An invalid configuration file or override (the source is ``"<overrides>"`` for
    :meth:`CompanionConfig.with_overrides`)."""


# ---------------------------------------------------------------------------------------------------------
# field description


def _opt(
    default: Any,
    doc: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
    check: Callable[[Any], str | None] | None = None,
    relative_to_config: bool = False,
    auto: str | None = None,
) -> Any:
    """A dataclass field with its documentation and validation rules.

    Parameters
    ----------
    default : Any
        Default value (``None`` with ``auto`` for a default that depends on other keys).
    doc : str
        Unit and meaning, one line.
    gt, ge, lt, le : float, optional
        Bounds (of each element, for a list).
    choices : tuple, optional
        Allowed values.
    length : int, optional
        Exact length of a list.
    check : callable, optional
        Extra check of the converted value: returns a problem or ``None``.
    relative_to_config : bool
        A path resolved against the config file's folder.
    auto : str, optional
        Description of the default when it depends on other keys (shown in the reference).
    """
    meta = {
        "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "length": length,
        "check": check, "relative_to_config": relative_to_config, "auto": auto,
    }
    return field(default=default, metadata=meta)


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

    index: int = _opt(0, "0-based UAV index i in the team (ports, start pose, mesh id derive from it)", ge=0, le=254)
    sysid: int = _opt(None, "MAVLink system id of the autopilot", ge=1, le=255, auto="uav.index + 1")
    name: str = _opt(None, "name in logs and log topics", check=_check_name, auto='"uav" + uav.index, e.g. "uav0"')


@dataclass(frozen=True)
class ScenarioConfig:
    """``[scenario]``: the known map and the start pose."""

    path: Path = _opt(Path("scenario.toml"), "scenario (map) file; relative to the config file's folder",  # noqa: RUF009
                      relative_to_config=True)
    start_index: int = _opt(None, "index into the scenario's starts_for(mesh.team_size)", ge=0, auto="uav.index")
    start_x_m: float | None = _opt(None, "override of the start x, m (world ENU)", auto="the scenario start's")
    start_y_m: float | None = _opt(None, "override of the start y, m (world ENU)", auto="the scenario start's")
    start_yaw_deg: float | None = _opt(None, "override of the start yaw, deg (0 = +x/east, 90 = +y/north)",
                                       ge=-360.0, le=360.0, auto="the scenario start's")


@dataclass(frozen=True)
class AutopilotConfig:
    """``[autopilot]``: the MAVLink link to PX4 (or the harness's emulator) through MAVSDK."""

    url: str = _opt("udpin://127.0.0.1:14540", "MAVSDK connection URL (udpin://host:port, serial:///dev/tty:baud)",
                    check=_check_url)
    connect_timeout_s: float = _opt(10.0, "give up connecting after this long, s", gt=0.0, le=600.0)
    mavsdk_compid: int = _opt(196, "MAVLink component id of the companion (196 = MAV_COMP_ID_ONBOARD_COMPUTER2)",
                              ge=1, le=255)
    link_loss_timeout_s: float = _opt(3.0, "no heartbeat for this long = link lost, s", gt=0.0, le=60.0)
    on_link_loss: str = _opt("wait", "on link loss: wait for the link to come back, or exit", choices=("wait", "exit"))
    reconnect_wait_s: float = _opt(60.0, "with on_link_loss = wait: exit after waiting this long, s", gt=0.0)
    offboard_retry_max: int = _opt(5, "attempts to start offboard mode before giving up", ge=1, le=100)
    offboard_retry_backoff_s: float = _opt(0.5, "wait between offboard attempts (doubled each time), s",
                                           gt=0.0, le=10.0)
    setpoint_stream_lead_s: float = _opt(1.0, "stream setpoints this long before starting offboard (PX4 rule), s",
                                         ge=0.5, le=10.0)
    position_gain_1_s: float = _opt(0.95, "the autopilot's horizontal position gain (PX4 MPC_XY_P): it commands the "
                                    "reference's velocity plus this times the reference's lead over the odometry, "
                                    "which the reflex counts as closing speed, 1/s", ge=0.0, le=10.0)


@dataclass(frozen=True)
class ClockConfig:
    """``[clock]``: wall-clock or lockstep time."""

    mode: str = _opt("auto", "auto: probe the lockstep commit, UNSUPPORTED => realtime; realtime; lockstep",
                     choices=("auto", "realtime", "lockstep"))
    probe_timeout_s: float = _opt(2.0, "auto: wait this long for the probe's answer (silence => realtime), s",
                                  gt=0.0, le=60.0)


@dataclass(frozen=True)
class MissionConfig:
    """``[mission]``: the search mission (the paper's parameters, Sec. V)."""

    t_f_s: float = _opt(1.0, "decision period t_f: one action per step, s", gt=0.0, le=10.0)
    t_max_s: float = _opt(600.0, "mission time limit t_max (failure when the target is not found), s", gt=0.0)
    search_altitude_m: float = _opt(1.5, "take-off and search altitude above the floor, m", gt=0.0)
    hover_init_s: float = _opt(5.0, "hover after take-off to initialise localisation and the mesh, s", ge=0.0)
    setpoint_hz: float = _opt(10.0, "send the reference and check the avoidance reflex this often, in every phase "
                              "of flight, Hz", gt=0.0, le=50.0)
    brake_m_s2: float = _opt(1.5, "deceleration of the reference when an action stops the UAV (a turn or hover "
                             "after Forward), and the largest acceleration of any reference, m/s^2", gt=0.0,
                             le=10.0)
    v_x_m_s: float = _opt(0.8, "forward speed v_x (Forward moves v_x t_f; Backward -v_x t_f / 2), m/s",
                          gt=0.0, le=5.0)
    v_y_m_s: float = _opt(0.4, "sideways speed v_y (Go-left / Go-right), m/s", gt=0.0, le=5.0)
    v_z_m_s: float = _opt(0.5, "vertical speed v_z (Go-up / Go-down), m/s", gt=0.0, le=3.0)
    v_psi_deg_s: float = _opt(30.0, "yaw rate v_psi (Turn-left / Turn-right), deg/s", gt=0.0, le=180.0)
    d_c_m: tuple[float, ...] = _opt((0.3, 0.3, 0.3), "safety zone d_c (x, y, z) that triggers avoidance, m",
                                    gt=0.0, le=5.0, length=3)
    reflex_latency_s: float = _opt(0.3, "from a ranger reading to the airframe braking: the step, the setpoint and "
                                   "the attitude's reversal (the reflex fires when the range less the stopping "
                                   "distance at the closing speed is inside d_c; 0.31 s measured on the simulated "
                                   "quadrotor from 0.8 m/s), s",
                                   ge=0.0, le=2.0)
    min_altitude_m: float = _opt(0.5, "lowest altitude the planner may choose, m", gt=0.0)
    max_altitude_m: float = _opt(2.5, "highest altitude the planner may choose, m", gt=0.0)
    target_tag_ids: tuple[int, ...] | None = _opt(None, "AprilTag 36h11 ids that count as the target",
                                                  ge=0, le=_TAG36H11_COUNT - 1, auto="the scenario's targets")
    seed: int = _opt(0, "random seed of the planner and every stochastic choice", ge=0, le=2**63 - 1)


@dataclass(frozen=True)
class LocalisationConfig:
    """``[localisation]``: odometry fused with the rangers against the known map (particles by default, or the EKF)."""

    initial_sigma_m: float = _opt(0.5, "initial x, y standard deviation (paper: N(0, 0.5 m)), m", gt=0.0, le=10.0)
    initial_yaw_sigma_deg: float = _opt(3.0, "initial yaw standard deviation, deg", gt=0.0, le=180.0)
    odom_drift_sigma_m: float = _opt(0.2, "odometry x, y random walk in flight (paper: 0.2 m), m per sqrt(s)",
                                     ge=0.0, le=5.0)
    odom_drift_yaw_sigma_deg: float = _opt(5.0, "odometry yaw random walk in flight (paper: 5 deg), deg per sqrt(s)",
                                           ge=0.0, le=90.0)
    ranger_sigma_m: float = _opt(0.03, "ranger noise used in the update (sensor + model error), m", gt=0.0, le=1.0)
    gate_sigma: float = _opt(3.0, "Mahalanobis gate on ranger innovations, standard deviations", gt=0.0, le=100.0)
    ranger_max_m: float = _opt(4.0, "ranger maximum range: a reading at or beyond it means nothing in range, m",
                               gt=0.0, le=100.0)
    method: str = _opt("mcl", "mcl: Monte Carlo localisation (particles scored on the rangers against the map); "
                       "ekf: the map-based EKF with its relocaliser (docs/LOCALISATION.md)", choices=("mcl", "ekf"))
    particles: int = _opt(1000, "method = mcl: number of particles", ge=10, le=100_000)


@dataclass(frozen=True)
class CameraConfig:
    """``[camera]``: the downward camera."""

    source: str = _opt("sim", "sim: the harness's frame stream; device: cv2.VideoCapture; none: no camera",
                       choices=("sim", "device", "none"))
    host: str = _opt("127.0.0.1", "source = sim: host of the frame stream")
    port: int = _opt(None, "source = sim: TCP port of the frame stream", ge=1, le=65535, auto="5600 + uav.index")
    device: int | str = _opt(0, "source = device: cv2.VideoCapture index (int) or URL / GStreamer pipeline (str)",
                             check=_check_device)
    width_px: int = _opt(640, "image width, px", ge=16, le=8192)
    height_px: int = _opt(480, "image height, px", ge=16, le=8192)
    hfov_deg: float = _opt(70.0, "horizontal field of view, deg", gt=1.0, lt=179.0)
    rate_hz: float = _opt(10.0, "frames processed per second, Hz", gt=0.0, le=120.0)


@dataclass(frozen=True)
class PlannerConfig:
    """``[planner]``: the motion planner (ABT on the Ob-Dec-POMDP, or the lawnmower baseline)."""

    policy: str = _opt("lawnmower", "lawnmower: coverage baseline; abt: ABT on the Ob-Dec-POMDP (docs/PLANNER.md)",
                       choices=("lawnmower", "abt"))
    reward_option: str = _opt("A", "reward table of the paper, option A or B", choices=("A", "B"))
    strategy: str = _opt("independent", "team strategy: independent, divided (split the hall) or informed (shared)",
                         choices=STRATEGIES)
    episodes_per_step: int = _opt(2000, "ABT episodes per decision step (the budget in lockstep)", ge=1,
                                  le=10_000_000)
    time_budget_s: float = _opt(None, "ABT wall-time budget per decision step in realtime (< mission.t_f_s), s",
                                gt=0.0, auto="0.5 * mission.t_f_s")
    discount: float = _opt(0.95, "discount factor gamma", gt=0.0, lt=1.0)
    ucb_c: float = _opt(30.0, "UCB exploration constant c (rewards are in the hundreds)", ge=0.0, le=1000.0)
    max_depth: int = _opt(90, "longest simulated history, steps", ge=1, le=100_000)
    share_confidence: float = _opt(0.9, "lambda: fraction of particles removed on a peer's explored cell",
                                   ge=0.0, le=1.0)


@dataclass(frozen=True)
class MeshConfig:
    """``[mesh]``: observation sharing with the team over UDP (companion.mesh_link)."""

    enabled: bool = _opt(False, "share observations with the team (every strategy reports a detection; only "
                         "'informed' uses peers' explored cells)")
    team_size: int = _opt(3, "number of UAVs in the team", ge=1, le=255)
    host: str = _opt("0.0.0.0", "address the mesh socket binds (127.0.0.1 in simulation)", check=_check_host)
    port: int = _opt(None, "UDP port this companion listens on", ge=1, le=65535, auto="15000 + uav.index")
    mode: str = _opt("unicast", "how peers are addressed: unicast (peer list), broadcast or multicast (groups)",
                     choices=("unicast", "broadcast", "multicast"))
    peers: tuple[str, ...] = _opt((), 'peers as "host:port" (in simulation: the harness relay)', check=_check_peer)
    key_file: Path | None = _opt(  # noqa: RUF009
        None, "file holding the HMAC key (relative to the config file's folder)",
        relative_to_config=True, auto="none: unauthenticated (refused when enabled)")
    mission_id: str = _opt("", "the mission's identity, the same for the whole team and new for every mission (the "
                           "harness draws one per run; on boards the launch sets it): messages of any other mission "
                           "under the same key are rejected; empty: none (a recording of an earlier mission is then "
                           "told apart only by its timestamps)")
    peer_timeout_s: float = _opt(3.0, "a peer not heard for this long is lost, s", gt=0.0)
    max_age_s: float = _opt(5.0, "messages older than this (mission time) are stale and dropped, s", gt=0.0)
    detection_repeat_s: float = _opt(0.25, "repeat a detection this often until every live peer acknowledged it, s",
                                     gt=0.0)
    ack_wait_s: float = _opt(5.0, "after a detection, hold at most this long for the peers' acknowledgements "
                             "before landing, s", ge=0.0)
    peer_safety_m: float = _opt(1.0, "a peer's shared position closer than this (horizontally, at about the same "
                                "altitude) triggers the avoidance reflex, m", gt=0.0)
    peer_altitude_band_m: float = _opt(0.5, "a peer counts as at the same altitude within this, m", gt=0.0)


@dataclass(frozen=True)
class LogConfig:
    """``[log]``: the flight log (one MCAP per mission) and its retention."""

    dir: Path = _opt(Path("logs"), "folder of the MCAP flight logs (relative to the working directory)",  # noqa: RUF009
                     check=_check_log_dir)
    keep_n: int = _opt(20, "keep at most this many flight logs (oldest deleted first)", ge=1)
    keep_gb: float = _opt(2.0, "keep at most this many gigabytes of flight logs, GB", gt=0.0)
    camera_jpeg_hz: float = _opt(1.0, "camera frames written to the log per second (0: none), Hz", ge=0.0, le=120.0)
    flush_s: float = _opt(1.0, "flush the log at least this often (wall time; crash loses at most this), s",
                          gt=0.0, le=1.0)
    level: str = _opt("INFO", "Python logging level forwarded to the console and the flight log",
                      choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    result_file: Path | None = _opt(  # noqa: RUF009
        None, "write how the mission ended here as JSON (companion.outcome; relative to the working directory)",
        auto="none: not written")


_SECTIONS: dict[str, type] = {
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


@dataclass(frozen=True)
class CompanionConfig:
    """The whole configuration: one attribute per TOML section.

    Attributes
    ----------
    source : str
        The file it was loaded from (``"<defaults>"`` when built in code).
    """

    uav: UavConfig = field(default_factory=UavConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    localisation: LocalisationConfig = field(default_factory=LocalisationConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    log: LogConfig = field(default_factory=LogConfig)
    source: str = "<defaults>"

    def __post_init__(self) -> None:
        # defaults that depend on other keys
        i = self.uav.index
        rp = dataclasses.replace
        if self.uav.sysid is None or self.uav.name is None:
            uav = rp(self.uav, sysid=i + 1 if self.uav.sysid is None else self.uav.sysid,
                     name=f"uav{i}" if self.uav.name is None else self.uav.name)
            object.__setattr__(self, "uav", uav)
        if self.scenario.start_index is None:
            object.__setattr__(self, "scenario", rp(self.scenario, start_index=i))
        if self.camera.port is None:
            object.__setattr__(self, "camera", rp(self.camera, port=5600 + i))
        if self.mesh.port is None:
            object.__setattr__(self, "mesh", rp(self.mesh, port=15000 + i))
        if self.planner.time_budget_s is None:
            object.__setattr__(self, "planner", rp(self.planner, time_budget_s=0.5 * self.mission.t_f_s))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict ``{section: {key: value}}`` (paths and tuples as str / list), for logging."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: _plain(getattr(sec, f.name)) for f in dataclasses.fields(sec)}
        return out

    def flat(self) -> dict[str, str]:
        """``{"section.key": str(value)}`` for every key (``None`` as ``""``), e.g. for MCAP metadata."""
        return {
            f"{s}.{k}": "" if v is None else (v if isinstance(v, str) else _json_str(v))
            for s, sec in self.to_dict().items()
            for k, v in sec.items()
        }

    def with_overrides(self, overrides: Mapping[str, Any] | None = None, /, **dotted: Any) -> CompanionConfig:
        """A copy with some keys replaced, validated as in a file.

        Keys are dotted (``{"mission.t_f_s": 0.5}``) or, as keyword arguments, use ``__`` for the dot
        (``mission__t_f_s=0.5``). Derived defaults (sysid, ports, start index, name) follow a changed
        ``uav.index`` unless they were set explicitly in the file or the overrides.

        Raises
        ------
        ConfigError
            As :func:`load_config`, with source ``"<overrides>"``.
        """
        items = dict(overrides or {})
        items.update({k.replace("__", "."): v for k, v in dotted.items()})
        raw = {s: dict(v) for s, v in self._raw.items()} if hasattr(self, "_raw") else {}
        for key, value in items.items():
            section, dot, name = key.partition(".")
            if not dot or not name:
                raise ConfigError("<overrides>", key, value, 'override keys read "section.key"')
            raw.setdefault(section, {})[name] = value
        base = Path(self._base_dir) if hasattr(self, "_base_dir") else Path.cwd()
        return _build(raw, source="<overrides>", base_dir=base)


def _plain(v: Any) -> Any:
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _json_str(v: Any) -> str:
    return json.dumps(v)


# ---------------------------------------------------------------------------------------------------------
# loading


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, globalns={**globals(), "Path": Path})


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        return " | ".join(_type_name(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is tuple:
        return f"list[{_type_name(typing.get_args(tp)[0])}]"
    if tp is Path:
        return "path"
    return getattr(tp, "__name__", str(tp))


def _convert_scalar(tp: Any, value: Any) -> tuple[bool, Any]:
    """Convert ``value`` to the scalar type ``tp``; (ok, converted)."""
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and _is_finite(value)
        return ok, float(value) if ok else value
    if tp is str:
        return isinstance(value, str), value
    if tp is Path:
        ok = isinstance(value, str | Path) and str(value) != ""
        return ok, Path(value) if ok else value
    raise TypeError(f"unsupported config type {tp!r}")  # pragma: no cover


def _is_finite(value: float) -> bool:
    """Whether a TOML number is a finite float (an integer of 309 digits or more is not: it overflows)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _convert(tp: Any, value: Any) -> tuple[bool, Any]:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        for arg in typing.get_args(tp):
            if arg is type(None):
                continue
            ok, v = _convert(arg, value)
            if ok:
                return True, v
        return False, value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False, value
        elem = typing.get_args(tp)[0]
        out = []
        for x in value:
            ok, v = _convert_scalar(elem, x)
            if not ok:
                return False, value
            out.append(v)
        return True, tuple(out)
    return _convert_scalar(tp, value)


def _range_problem(meta: Mapping[str, Any], v: Any) -> str | None:
    if meta["gt"] is not None and not v > meta["gt"]:
        return f"must be > {meta['gt']}"
    if meta["ge"] is not None and not v >= meta["ge"]:
        return f"must be >= {meta['ge']}"
    if meta["lt"] is not None and not v < meta["lt"]:
        return f"must be < {meta['lt']}"
    if meta["le"] is not None and not v <= meta["le"]:
        return f"must be <= {meta['le']}"
    return None


def _field_value(source: str, key: str, f: dataclasses.Field, tp: Any, value: Any, base_dir: Path) -> Any:
    meta = f.metadata
    ok, v = _convert(tp, value)
    if not ok:
        number = isinstance(value, int | float) and not isinstance(value, bool)
        finite = " a finite" if number and _type_name(tp) == "float" else ""  # nan, inf, or a 309-digit integer
        raise ConfigError(source, key, value, f"must be{finite} {_type_name(tp)}")
    if meta["choices"] is not None and v not in meta["choices"]:
        raise ConfigError(source, key, value, f"must be one of {list(meta['choices'])}")
    if isinstance(v, tuple):
        if meta["length"] is not None and len(v) != meta["length"]:
            raise ConfigError(source, key, value, f"must have exactly {meta['length']} elements")
        for i, x in enumerate(v):
            problem = (_range_problem(meta, x) if isinstance(x, int | float) else None) or (
                meta["check"](x) if meta["check"] else None
            )
            if problem:
                raise ConfigError(source, f"{key}[{i}]", x, problem)
    else:
        problem = _range_problem(meta, v) if isinstance(v, int | float) and not isinstance(v, bool) else None
        if problem is None and meta["check"] is not None:
            problem = meta["check"](v)
        if problem:
            raise ConfigError(source, key, value, problem)
    if meta["relative_to_config"] and isinstance(v, Path):
        try:
            home = v.expanduser()
        except RuntimeError:  # ~user of no such user, or ~ without a home folder
            raise ConfigError(source, key, value, f"{v.parts[0]}: no such user's home folder") from None
        v = home if home.is_absolute() else (base_dir / home).resolve()
    return v


def _build_section(source: str, name: str, cls: type, table: Any, base_dir: Path) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(source, name, table, "must be a table [" + name + "]")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = _hints(cls)
    for key in table:
        if key not in fields:
            raise ConfigError(source, f"{name}.{key}", table[key], f"unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for key, value in table.items():
        kwargs[key] = _field_value(source, f"{name}.{key}", fields[key], hints[key], value, base_dir)
    return cls(**kwargs)


def _build(raw: dict[str, Any], source: str, base_dir: Path) -> CompanionConfig:
    for name, table in raw.items():
        if name not in _SECTIONS:
            raise ConfigError(source, name, table, f"unknown section (known: {', '.join(_SECTIONS)})")
    secs = {name: _build_section(source, name, cls, raw.get(name, {}), base_dir) for name, cls in _SECTIONS.items()}

    if "path" not in raw.get("scenario", {}):
        secs["scenario"] = dataclasses.replace(secs["scenario"], path=(base_dir / secs["scenario"].path).resolve())
    cfg = CompanionConfig(**secs, source=source)  # fills the derived defaults
    _cross_checks(source, {name: getattr(cfg, name) for name in _SECTIONS})
    object.__setattr__(cfg, "_raw", {k: dict(v) for k, v in raw.items()})
    object.__setattr__(cfg, "_base_dir", str(base_dir))
    return cfg


def _cross_checks(source: str, s: dict[str, Any]) -> None:
    m, uav, mesh, sc, pl = s["mission"], s["uav"], s["mesh"], s["scenario"], s["planner"]
    if uav.sysid > 255:
        raise ConfigError(source, "uav.sysid", uav.sysid, "must be <= 255 (default uav.index + 1)")
    if m.t_f_s > m.t_max_s:
        raise ConfigError(source, "mission.t_f_s", m.t_f_s, f"must be <= mission.t_max_s = {m.t_max_s}")
    if not m.min_altitude_m < m.max_altitude_m:
        raise ConfigError(source, "mission.min_altitude_m", m.min_altitude_m,
                          f"must be < mission.max_altitude_m = {m.max_altitude_m}")
    if not m.min_altitude_m <= m.search_altitude_m <= m.max_altitude_m:
        raise ConfigError(source, "mission.search_altitude_m", m.search_altitude_m,
                          f"must be within [mission.min_altitude_m, mission.max_altitude_m] = "
                          f"[{m.min_altitude_m}, {m.max_altitude_m}]")
    if uav.index >= mesh.team_size:
        raise ConfigError(source, "uav.index", uav.index, f"must be < mesh.team_size = {mesh.team_size}")
    if sc.start_index >= mesh.team_size:
        raise ConfigError(source, "scenario.start_index", sc.start_index,
                          f"must be < mesh.team_size = {mesh.team_size}")
    if pl.time_budget_s >= m.t_f_s:
        raise ConfigError(source, "planner.time_budget_s", pl.time_budget_s, f"must be < mission.t_f_s = {m.t_f_s}")
    if mesh.enabled and mesh.key_file is None:
        raise ConfigError(source, "mesh.key_file", None, "required when mesh.enabled = true")


def load_config(path: str | Path) -> CompanionConfig:
    """Load and validate a companion configuration file.

    Parameters
    ----------
    path : str or Path
        TOML file; missing sections and keys take their defaults.

    Returns
    -------
    CompanionConfig

    Raises
    ------
    ConfigError
        For a missing or unparsable file, an unknown section or key, or a wrongly typed, out-of-range or
        not-allowed value; the message names the file, the dotted key and the value.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(path, "<file>", str(path), "no such file") from None
    except IsADirectoryError:
        raise ConfigError(path, "<file>", str(path), "a folder, not a configuration file") from None
    except OSError as e:
        raise ConfigError(path, "<file>", str(path), f"cannot read it: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(path, "<file>", str(path), f"not valid TOML: not UTF-8 ({e.reason} at byte {e.start})"
                          ) from None
    except ValueError as e:  # tomllib.TOMLDecodeError, and an integer beyond Python's digit limit
        raise ConfigError(path, "<file>", str(path), f"not valid TOML: {e}") from None
    return _build(raw, source=str(path), base_dir=path.resolve().parent)


def dump_config(sections: Mapping[str, Mapping[str, Any]]) -> str:
    """The TOML text of a configuration given as ``{section: {key: value}}``, checked as :func:`load_config` checks
    a file.

    ``sections`` holds the keys to set (every other takes its default when the text is loaded) or a whole
    configuration (:meth:`CompanionConfig.to_dict`). Sections and keys are written in the order of the
    dataclasses; a ``None`` value is left out (TOML has no null: the key takes its default, which must then be
    ``None``). Paths are written as given: a relative ``scenario.path`` or ``mesh.key_file`` is read against the
    folder of the file the text goes to, a relative ``log.dir`` against the companion's working directory.

    Parameters
    ----------
    sections : mapping of str to mapping of str to Any
        Values of the TOML types: bool, int, float, str, Path, lists and tuples of them.

    Returns
    -------
    str
        One ``[section]`` table per non-empty section.

    Raises
    ------
    ConfigError
        With source ``"<dump>"``, for an unknown section or key or a wrongly typed, out-of-range or not-allowed
        value, as :func:`load_config` would raise it for the written file; and for ``None`` where the default is
        not.
    """
    raw: dict[str, dict[str, Any]] = {}
    for name, table in sections.items():
        cls = _SECTIONS.get(name)
        raw[name] = {}
        for key, value in table.items():
            f = next((f for f in dataclasses.fields(cls) if f.name == key), None) if cls is not None else None
            if value is None and f is not None:
                if f.default is not None:
                    raise ConfigError("<dump>", f"{name}.{key}", None, f"TOML has no null, and the default is "
                                      f"{_fmt_default(f)}")
                continue
            raw[name][key] = value
    _build(raw, source="<dump>", base_dir=Path.cwd())  # every check of a loaded file
    blocks = []
    for name, cls in _SECTIONS.items():
        lines = [f"{key} = {_toml_value(raw[name][key])}" for key in (f.name for f in dataclasses.fields(cls))
                 if key in raw.get(name, {})]
        if lines:
            blocks.append("\n".join([f"[{name}]", *lines]) + "\n")
    return "\n".join(blocks)


def _toml_value(v: Any) -> str:
    """One TOML value: a float in its shortest exact form, a string as a basic string."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(int(v))
    if isinstance(v, float):
        return repr(float(v))  # finite (checked): TOML reads back the same double
    if isinstance(v, str | Path):
        # a JSON string is a TOML basic string once DEL, which TOML forbids raw and JSON does not escape, is escaped
        return json.dumps(str(v), ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__} {v!r}")  # pragma: no cover (the checks come first)


# ---------------------------------------------------------------------------------------------------------
# reference


def _fmt_default(f: dataclasses.Field) -> str:
    if f.metadata.get("auto") and f.default is None:
        return f.metadata["auto"]
    d = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str | Path):
        return f'"{d}"'
    if isinstance(d, tuple):
        return "[" + ", ".join(repr(x) if not isinstance(x, str) else f'"{x}"' for x in d) + "]"
    return repr(d)


def _fmt_range(meta: Mapping[str, Any]) -> str:
    parts = []
    for k, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(k) is not None:
            parts.append(f"{sym} {meta[k]}")
    if meta.get("choices"):
        parts.append("one of " + ", ".join(f'"{c}"' if isinstance(c, str) else repr(c) for c in meta["choices"]))
    if meta.get("length"):
        parts.append(f"{meta['length']} elements")
    return ", ".join(parts)


def config_reference_markdown() -> str:
    """The reference of every configuration key as Markdown (one table per section).

    Returns
    -------
    str
        ``## [section]`` headings with the section's docstring and a table
        ``| key | type | default | unit, meaning | range |``.
    """
    lines = ["# Companion configuration reference", "",
             "Every key is optional; units are in the key names. Generated by "
             "`companion.config.config_reference_markdown()`.", ""]
    for name, cls in _SECTIONS.items():
        hints = _hints(cls)
        summary = (cls.__doc__ or "").strip().split("\n")[0].split(": ", 1)[-1]
        lines += [f"## [{name}]", "", summary, "",
                  "| key | type | default | unit, meaning | range |", "|---|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            doc = f.metadata["doc"].replace("|", "\\|")
            cells = [f"`{name}.{f.name}`", _type_name(hints[f.name]), _fmt_default(f), doc, _fmt_range(f.metadata)]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
