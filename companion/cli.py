"""``companion``: the onboard process of one UAV.

    companion run --config deploy/config/sim-uav0.toml
    companion warm-up --config deploy/config/sim-uav0.toml   # build the compiled planner now, then exit
    companion config-reference        # every configuration key, as Markdown

``run`` ends with a line saying how the mission ended and, when ``log.result_file`` is set, writes the same as a
JSON result file (:class:`companion.outcome.MissionReport`); exit status 0 when the mission ran to its end
(:attr:`companion.outcome.Outcome.normal`), 1 when a fault ended it, 2 for a bad configuration, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

__all__ = ["main"]


def _run(args: argparse.Namespace) -> int:
    from companion.config import ConfigError, load_config

    try:
        config = load_config(Path(args.config))
    except ConfigError as err:
        print(f"companion: {err}", file=sys.stderr)
        return 2
    logging.basicConfig(level=config.log.level, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from mavsdk.logging import LogLevel, log_subscribe

    log_subscribe(lambda level, *_: level < LogLevel.WARN)  # MAVSDK's own chatter: warnings and errors only
    from companion.mission import Mission
    from companion.outcome import MissionReport
    from companion.service import ServiceNotifier

    notifier = ServiceNotifier()  # systemd readiness and watchdog; a no-op from a shell
    try:
        mission = Mission(config, notifier=notifier)
    except ConfigError as err:  # names the file itself
        print(f"companion: {err}", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"companion: {args.config}: {err}", file=sys.stderr)
        return 2

    async def fly() -> int:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        try:
            result = await mission.run()
        except asyncio.CancelledError:
            notifier.stopping("interrupted")
            print("companion: interrupted; the autopilot's offboard-loss failsafe takes over", file=sys.stderr)
            return 130
        report = MissionReport(config.uav.name, result)
        print(report.line(), flush=True)
        if config.log.result_file is not None:
            try:
                report.write(config.log.result_file)
            except OSError as err:  # the console line stands; whoever reads the file finds none
                print(f"companion: {config.log.result_file}: result file not written: {err}", file=sys.stderr)
        return 0 if result.outcome.normal else 1

    with notifier:
        return asyncio.run(fly())


def _warm_up(args: argparse.Namespace) -> int:
    """Build the mission's compiled code into numba's cache (``NUMBA_CACHE_DIR``), as ``run`` does first."""
    from companion.config import ConfigError, load_config

    try:
        config = load_config(Path(args.config))
        from companion.jit import CompileWatch
        from companion.mission import Mission

        mission = Mission(config)
    except (ConfigError, ValueError) as err:
        print(f"companion: {args.config}: {err}", file=sys.stderr)
        return 2
    with CompileWatch() as watch:
        elapsed_s = mission.warm_up()
    built = f"{watch.compiled} function(s) compiled" if watch.compiled else "all from the cache"
    print(f"warm-up: compiled code ready in {elapsed_s:.1f} s ({built})", flush=True)
    return 0


def _reference(_: argparse.Namespace) -> int:
    from companion.config import config_reference_markdown

    print(config_reference_markdown())
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``companion`` console script."""
    p = argparse.ArgumentParser(prog="companion", description="onboard process of one search UAV")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="fly one mission")
    r.add_argument("--config", required=True, help="configuration file (TOML), see deploy/config/")
    r.set_defaults(func=_run)
    w = sub.add_parser("warm-up", help="build the compiled planner (numba cache) for this configuration, then exit")
    w.add_argument("--config", required=True, help="configuration file (TOML), see deploy/config/")
    w.set_defaults(func=_warm_up)
    c = sub.add_parser("config-reference", help="print every configuration key as Markdown")
    c.set_defaults(func=_reference)
    args = p.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
