"""``sitl-harness``: serve a simulated UAV team over MAVLink, or render a scenario's map."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from companion.strategy import STRATEGIES, Strategy
from sitl_harness.options import (
    LIVE_PORT,
    MAX_PORT,
    NON_NEGATIVE,
    PORT,
    PORT_OR_ZERO,
    POSITIVE,
    SEED,
    T_MAX_S,
    TEAM_SIZE,
    image_file,
    integer,
    real,
)

if TYPE_CHECKING:
    from sitl_harness.companions import MissionSpec
    from sitl_harness.live_sinks import LiveOptions, LiveServer
    from sitl_harness.server import HarnessConfig

__all__ = ["OptionError", "build_parser", "check_run_options", "main"]

#: Camera image sides, px (the companion's ``camera.width_px`` and ``height_px`` range).
_IMAGE_PX = integer(ge=16, le=8192)
_RAYS = integer(ge=1, le=99)


def _fan_rays(text: str) -> int:
    """A ranger fan's sub-rays: odd (one on the axis), 1 .. 99."""
    n = _RAYS(text)
    if n % 2 == 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be odd (one sub-ray on the axis)")
    return n


def _harness_config(args: argparse.Namespace) -> HarnessConfig:
    """Options -> HarnessConfig.

    Raises
    ------
    ValueError
        Naming the option, or the scenario file and key, and the value (:class:`ScenarioError` is one).
    """
    from companion.world import BeamFan, load_scenario
    from sitl_harness.camera import CameraModel
    from sitl_harness.net_options import net_config_from_args
    from sitl_harness.netspec import scenario_network
    from sitl_harness.sensors import TRUTH_FAN, OdometryNoise
    from sitl_harness.server import HarnessConfig
    from sitl_harness.sim import SimConfig

    scenario = load_scenario(Path(args.scenario))
    scenario_net = scenario_network(scenario)
    scenario.starts_for(args.uavs)
    for option in ("base_port", "camera_base_port", "relay_base_port", "mesh_base_port"):
        if (base := getattr(args, option)) and base + args.uavs - 1 > MAX_PORT:
            raise ValueError(f"--{option.replace('_', '-')} {base}: UAV {args.uavs - 1} would need port "
                             f"{base + args.uavs - 1} (ports end at {MAX_PORT})")
    params = _parse_params(args.param)
    net = net_config_from_args(args, scenario_net, n_uavs=args.uavs)
    if args.target is not None and args.target not in scenario.targets:
        raise ValueError(f"--target {args.target}: the scenario's targets are {sorted(scenario.targets)}")
    noise = OdometryNoise(args.odom_init_sigma_m, args.odom_drift_sigma_m, args.odom_drift_yaw_sigma_deg)
    sim = SimConfig(physics=args.physics, odometry=noise, ranger_max_m=args.ranger_max_m,
                    ranger_noise_m=args.ranger_noise_m, ranger_fan=BeamFan(
                        TRUTH_FAN.fov_deg if args.ranger_fov_deg is None else args.ranger_fov_deg,
                        TRUTH_FAN.rays if args.ranger_fan_rays is None else args.ranger_fan_rays),
                    params=params)
    return HarnessConfig(
        scenario=Path(args.scenario), n_uavs=args.uavs, clock=args.clock, seed=args.seed,
        log_dir=Path(args.log_dir) if getattr(args, "log_dir", None) else None, base_port=args.base_port,
        gcs_port=args.gcs_port, speed=args.speed, step_timeout_s=args.step_timeout_s,
        join_timeout_s=args.join_timeout_s, camera_base_port=args.camera_base_port, camera_hz=args.camera_hz,
        camera=CameraModel(width_px=args.camera_width_px, height_px=args.camera_height_px,
                           hfov_deg=args.camera_hfov_deg),
        camera_frames=args.camera_frames, target=args.target, sim=sim, net=net, relay_base_port=args.relay_base_port,
        mesh_base_port=args.mesh_base_port,
    )


def _checked_config(args: argparse.Namespace) -> HarnessConfig | int:
    """:func:`_harness_config`, or exit code 2 after its message."""
    try:
        return _harness_config(args)
    except ValueError as err:
        print(f"sitl-harness: {err}", file=sys.stderr)
        return 2


def _live(args: argparse.Namespace) -> LiveOptions | None:
    """``--live [PORT]`` / ``--live-host`` -> the live view's options (None: no live view; a host that is not
    loopback is warned about when the server starts)."""
    from sitl_harness.live_sinks import LiveOptions

    if args.live is None:
        return None
    return LiveOptions(host=args.live_host, port=args.live)


def _serve(args: argparse.Namespace) -> int:
    import contextlib

    from sitl_harness.live import LiveMission
    from sitl_harness.server import Harness

    config = _checked_config(args)
    if isinstance(config, int):
        return config
    live = _live(args)
    with Harness(config) as harness, (LiveMission(harness, live, [Path(d) for d in args.live_logs]) if live
                                      else contextlib.nullcontext()) as view:
        signal.signal(signal.SIGINT, lambda *_: harness.stop())
        signal.signal(signal.SIGTERM, lambda *_: harness.stop())
        print(f"sitl-harness: scenario {harness.scenario.name}, {args.uavs} UAV(s), clock {args.clock}, "
              f"seed {args.seed}")
        for sysid, port in harness.endpoints():
            print(f"  uav{sysid - 1}: sysid {sysid}, companion udpin://{config.host}:{port}")
        if config.gcs_port:
            print(f"  GCS view on udp {config.host}:{config.gcs_port}")
        for i, port in enumerate(harness.camera_ports()):
            cam = config.camera
            print(f"  uav{i}: downward camera tcp://{config.host}:{port} ({cam.width_px}x{cam.height_px}, "
                  f"HFOV {cam.hfov_deg:g} deg, {config.camera_hz:g} Hz)")
        for i, (relay, mesh) in enumerate(harness.relay_endpoints()):
            print(f"  uav{i}: mesh relay udp {config.host}:{relay} -> companion mesh port {mesh} "
                  f"(mesh.peers = [\"{config.host}:{relay}\"], mesh.port = {mesh})")
        if harness.log is not None:
            print(f"  truth log {harness.log.path}")
        if view is not None:
            print(f"  live view {view.server.url} (Foxglove WebSocket)")
        print("ready", flush=True)
        harness.run(until_sim_s=args.duration_s if args.duration_s else float("inf"))
    print("sitl-harness: stopped, log closed", flush=True)
    return 0


def _run(args: argparse.Namespace) -> int:
    from sitl_harness.companions import NO_REPORT
    from sitl_harness.run import run_mission
    from sitl_harness.summary import print_summary

    config = _checked_config(args)
    if isinstance(config, int):
        return config
    out = Path(args.out) if args.out else Path("logs") / f"run-{time.strftime('%Y%m%d-%H%M%S')}-seed{args.seed}"
    try:
        summary = run_mission(config, _mission_spec(args, config), out, warm=not args.skip_warm_up, live=_live(args))
    except (ValueError, OSError) as err:
        print(f"sitl-harness: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # the warm-up failed: the companions would not start either
        print(f"sitl-harness: {err}", file=sys.stderr)
        return 1
    print_summary(summary)
    print(f"summary: {out / 'summary.json'}")
    if not summary["valid"]:
        return 3
    return 0 if all(o["outcome"] != NO_REPORT for o in summary["uavs"]) else 1  # a crash is an outcome


def _mission_spec(args: argparse.Namespace, config: HarnessConfig) -> MissionSpec:
    """`run`'s options for the companions, checked (:func:`~sitl_harness.companions.check_companion_set`)."""
    from sitl_harness.companions import MissionSpec, check_companion_set

    spec = MissionSpec(strategy=args.strategy, reward=args.reward, policy=args.policy, t_max_s=args.t_max_s,
                       localiser=args.localiser, companion_set=tuple(args.companion_set))
    check_companion_set(config, spec)
    return spec


def _replay(args: argparse.Namespace) -> int:
    from sitl_harness.replay import render_scene, replay

    if args.mcap:
        try:
            path = render_scene(Path(args.dir))
        except (OSError, ValueError) as err:
            print(f"sitl-harness: {err}", file=sys.stderr)
            return 2
        print(f"wrote {path}: open it with the run's other MCAP files in Foxglove for the live view's picture")
        return 0
    options = _live(args)
    assert options is not None

    def ready(server: LiveServer) -> None:
        print(f"replay of {args.dir} at {args.speed:g}x: open {server.url} in Foxglove (WebSocket); playing when a "
              "client subscribes", flush=True)

    try:
        played = replay(Path(args.dir), options, args.speed, wait_s=args.wait_s or None, on_ready=ready)
    except (OSError, ValueError) as err:
        print(f"sitl-harness: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print("replay: done" if played else f"replay: no client within {args.wait_s:g} s", flush=True)
    return 0 if played else 1


def _live_options(p: argparse.ArgumentParser, always: bool = False) -> None:
    """``--live [PORT]`` and ``--live-host`` (``always``: the command always serves, --live only picks the port)."""
    p.add_argument("--live", type=PORT_OR_ZERO, nargs="?", const=LIVE_PORT, default=LIVE_PORT if always else None,
                   metavar="PORT", help=f"serve the live 3-D view to Foxglove on this TCP port (default {LIVE_PORT}; "
                   "0: a free port, printed)")
    p.add_argument("--live-host", default="127.0.0.1",
                   help="address of the live view (default loopback; another is served with a warning)")


def _parse_params(pairs: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` pairs -> overrides, checked against the emulator's parameter table."""
    from sitl_harness.params import ParamTable

    params: dict[str, float] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            params[name] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"--param {pair!r}: expected NAME=VALUE with a numeric value")
    ParamTable(params)  # raises naming the parameter
    return params


def _map(args: argparse.Namespace) -> int:
    from companion.world import ExplorationGrid, KnownMap, ScenarioError, load_scenario, render_top_view
    from sitl_harness.netspec import scenario_network

    try:
        scenario = load_scenario(Path(args.scenario))
        scenario_network(scenario)  # the harness refuses a bad [network] table whatever the command
    except ScenarioError as err:
        print(f"sitl-harness: {err}", file=sys.stderr)
        return 2
    try:
        render_top_view(scenario, KnownMap(scenario), ExplorationGrid(scenario), args.png)
    except OSError as err:
        print(f"sitl-harness: --png {args.png}: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.png}")
    return 0


def _world_options(s: argparse.ArgumentParser, clock: str, ports: int | None = None) -> None:
    """Options shared by `serve` and `run` (``ports=0``: free ports chosen for each mission, no GCS link)."""
    from sitl_harness.net_options import add_net_arguments

    s.add_argument("--scenario", required=True, help="scenario file (TOML)")
    s.add_argument("--uavs", type=TEAM_SIZE, default=3, help="team size, 1 .. 255 (default 3)")
    s.add_argument("--clock", choices=("realtime", "lockstep"), default=clock)
    s.add_argument("--seed", type=SEED, default=0, help="seeds every noise stream, >= 0")
    s.add_argument("--target", default=None, help="lay only this target's tag on the floor (e.g. P1); default all")
    s.add_argument("--base-port", type=PORT if ports is None else PORT_OR_ZERO,
                   default=14540 if ports is None else ports,
                   help="UAV i's companion listens on this + i" + ("" if ports is None else " (0: free ports)"))
    s.add_argument("--gcs-port", type=PORT_OR_ZERO, default=14550 if ports is None else 0,
                   help="GCS link port, 0 to disable")
    s.add_argument("--physics", choices=("jsbsim", "python"), default="jsbsim")
    s.add_argument("--speed", type=POSITIVE, default=1.0, help="realtime: sim seconds per wall second")
    s.add_argument("--step-timeout-s", type=POSITIVE, default=10.0 if ports is None else 60.0,
                   help="lockstep: drop a companion silent this long, wall s (a drop ends the seed's repeatability)")
    s.add_argument("--join-timeout-s", type=POSITIVE, default=60.0, help="lockstep: wait for a first commit")
    s.add_argument("--odom-init-sigma-m", type=NON_NEGATIVE, default=0.5)
    s.add_argument("--odom-drift-sigma-m", type=NON_NEGATIVE, default=0.2, help="per sqrt(s) of flight")
    s.add_argument("--odom-drift-yaw-sigma-deg", type=NON_NEGATIVE, default=5.0, help="per sqrt(s) of flight")
    s.add_argument("--ranger-max-m", type=real(gt=0.0, le=100.0), default=4.0,
                   help="ranger range, m: > 0 and <= 100, as the companion's localisation.ranger_max_m")
    s.add_argument("--ranger-noise-m", type=NON_NEGATIVE, default=0.01)
    s.add_argument("--ranger-fov-deg", type=real(ge=0.0, lt=180.0), default=None,
                   help="each horizontal ranger's field of view, deg (default: the VL53L1X's 27; 0: a single ray), "
                        "as the companion's localisation.ranger_fov_deg")
    s.add_argument("--ranger-fan-rays", type=_fan_rays, default=None,
                   help="sub-rays sampling it, odd (default 7); the reading is their nearest return")
    s.add_argument("--camera-base-port", type=PORT_OR_ZERO, default=5600 if ports is None else 0,
                   help="UAV i's camera on TCP this + i (serve: 0 turns them off; run: 0 picks free ports)")
    s.add_argument("--camera-hz", type=real(gt=0.0, le=120.0), default=10.0,
                   help="camera rate, Hz of simulated time (at most 120, as the companion's)")
    s.add_argument("--camera-width-px", type=_IMAGE_PX, default=640)
    s.add_argument("--camera-height-px", type=_IMAGE_PX, default=480)
    s.add_argument("--camera-hfov-deg", type=real(gt=1.0, lt=179.0), default=70.0)
    s.add_argument("--camera-frames", choices=("tags", "full"), default="tags",
                   help="tags: a frame no tag can show in is sent uniform grey, not rendered (the same detections, "
                        "grey thumbnails); full: render every frame")
    s.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="PX4 parameter override, e.g. COM_OF_LOSS_T=0.5 (repeatable)")
    add_net_arguments(s, free_ports=ports is not None)


def _run_options(r: argparse.ArgumentParser) -> None:
    """The options of `run` (and of every mission of a campaign)."""
    _world_options(r, clock="lockstep", ports=0)
    r.add_argument("--strategy", choices=STRATEGIES, default=Strategy.INFORMED.value)
    r.add_argument("--reward", choices=("A", "B"), default="B", help="the paper's reward option")
    r.add_argument("--t-max-s", type=T_MAX_S, default=600.0, help="mission time limit t_max, s (at least 1)")
    r.add_argument("--policy", choices=("lawnmower", "abt"), default="abt", help="the companions' planner.policy")
    r.add_argument("--localiser", choices=("mcl", "ekf"), default="mcl", help="the companions' localisation.method")
    r.add_argument("--companion-set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="another key of every companion's configuration, VALUE in TOML (e.g. "
                        "mission.reflex_latency_s=0.5; repeatable); recorded in summary.json's config")
    r.add_argument("--out", default=None, help="folder for summary.json and the logs (default logs/run-<time>-seed<N>)")
    r.add_argument("--skip-warm-up", action="store_true",
                   help="do not build the compiled code first (a campaign builds it once for all its missions)")
    r.set_defaults(func=_run, target="P1")


class _RaisingParser(argparse.ArgumentParser):
    """An argument parser that raises :class:`OptionError` where argparse would print the usage and exit 2."""

    def error(self, message: str) -> NoReturn:
        raise OptionError(message)


class OptionError(ValueError):
    """A mission option that argparse refused, in its words (``argument --t-max-s: '-5': must be >= 1``)."""


def check_run_options(argv: Sequence[str]) -> None:
    """Check the options of one `sitl-harness run` as the mission would, without starting anything.

    Parameters
    ----------
    argv : sequence of str
        The options after ``run``.

    Raises
    ------
    ValueError
        Naming the option, or the scenario file and key, and the value: :class:`OptionError` for what
        argparse refuses, :class:`companion.world.ScenarioError` for the scenario.
    """
    r = _RaisingParser(prog="sitl-harness run")
    _run_options(r)
    args = r.parse_args(list(argv))
    _mission_spec(args, _harness_config(args))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used to print the CLI reference)."""
    p = argparse.ArgumentParser(prog="sitl-harness", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="run the simulated team behind PX4-like MAVLink endpoints")
    _world_options(s, clock="realtime")
    s.add_argument("--duration-s", type=NON_NEGATIVE, default=0.0, help="stop after this simulated time (0: never)")
    s.add_argument("--log-dir", default=None, help="write the ground-truth MCAP here")
    _live_options(s)
    s.add_argument("--live-logs", action="append", default=[], metavar="DIR",
                   help="with --live: a folder of a companion's flight logs (its log.dir) to show too (repeatable)")
    s.set_defaults(func=_serve)
    r = sub.add_parser("run", help="fly one mission: the harness plus one companion process per UAV")
    _run_options(r)
    _live_options(r)
    rp = sub.add_parser("replay", help="stream a finished run's logs (DIR/*.mcap) into the live view")
    rp.add_argument("dir", help="the run's folder (its --out)")
    _live_options(rp, always=True)
    rp.add_argument("--speed", type=POSITIVE, default=1.0, help="simulated seconds per wall second (default 1)")
    rp.add_argument("--wait-s", type=NON_NEGATIVE, default=0.0,
                    help="give up when no client subscribed this long, wall s (0: wait forever)")
    rp.add_argument("--mcap", action="store_true",
                    help="instead of serving, write the view's own topics (/live/*) to DIR/scene.mcap")
    rp.set_defaults(func=_replay)
    m = sub.add_parser("map", help="render a scenario's top view to PNG")
    m.add_argument("scenario")
    m.add_argument("--png", required=True, type=image_file, help="the image to write (.png, .jpg ...)")
    m.set_defaults(func=_map)
    from sitl_harness.campaign_cli import add_campaign_parser, add_experiment_parser

    add_campaign_parser(sub)
    add_experiment_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``sitl-harness`` console script."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
