"""The command lines of grids of missions: ``sitl-harness campaign``, and the options it shares with ``experiment``.

The campaign itself (grid, workers, results, summary) is :mod:`sitl_harness.campaign`.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

from sitl_harness.campaign import STRATEGIES, CampaignConfig, CampaignError, Grid, format_summary, run_campaign
from sitl_harness.options import COUNT, POSITIVE, SEED, T_MAX_S

__all__ = ["add_campaign_parser", "add_execution_arguments", "execution_config", "sigterm_interrupts"]

#: the mission options that the campaign sets itself, so they may not be passed after ``--``
_OWNED_OPTIONS = ("--scenario", "--uavs", "--target", "--strategy", "--reward", "--seed", "--out", "--clock",
                  "--t-max-s")


def _split(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _campaign_command(args: argparse.Namespace) -> int:
    mission_args = list(args.mission_args)
    if mission_args and mission_args[0] == "--":
        mission_args = mission_args[1:]
    elif mission_args:
        print(f"sitl-harness campaign: put mission options after --, not {mission_args[0]!r}", file=sys.stderr)
        return 2
    if owned := [a.split("=")[0] for a in mission_args if a.split("=")[0] in _OWNED_OPTIONS]:
        print(f"sitl-harness campaign: {owned[0]} is set by the campaign itself, not after --", file=sys.stderr)
        return 2
    try:
        grid = Grid(scenarios=tuple(Path(p) for p in _split(args.scenario)),
                    uavs=tuple(int(u) for u in _split(args.uavs)), strategies=_split(args.strategy),
                    rewards=_split(args.reward), targets=_split(args.target), runs=args.runs, base_seed=args.seed)
    except ValueError as err:
        print(f"sitl-harness campaign: --uavs {args.uavs}: {err}", file=sys.stderr)
        return 2
    try:
        with sigterm_interrupts():
            result = run_campaign(execution_config(args, grid, tuple(mission_args)))
    except CampaignError as err:
        print(f"sitl-harness campaign: {err}", file=sys.stderr)
        return 2
    print(format_summary(result.summary))
    print(f"wrote {', '.join(str(f) for f in result.files)}")
    if invalid := sum(s.invalid for s in result.summary):
        print(f"{invalid} invalid run(s), counted apart (results.csv's reason says why); --retry-invalid redoes them",
              file=sys.stderr)
    if result.interrupted:
        print(f"interrupted: {result.ran} run(s) recorded this time; the same command resumes", file=sys.stderr)
        return 130
    return 1 if any(r.status != "ok" for r in result.rows) else 0


def add_execution_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of how a grid's missions run (``campaign``'s, shared by ``experiment``).

    ``--runs``, ``--seed``, ``--workers``, ``--dask``, ``--clock``, ``--t-max-s``, ``--timeout-s``,
    ``--retry-failed``, ``--retry-invalid`` and ``--out``, with the attributes :func:`execution_config` reads.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("--runs", type=COUNT, default=40, help="runs per configuration (default 40)")
    parser.add_argument("--seed", type=SEED, default=0, help="base seed: run k flies seed + k in every configuration")
    parser.add_argument("--workers", type=COUNT, default=2, help="missions at once on this machine (default 2)")
    parser.add_argument("--dask", default=None, metavar="ADDRESS",
                        help="run on this Dask scheduler, e.g. tcp://HOST:8786 (needs the dask extra)")
    parser.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--t-max-s", type=T_MAX_S, default=600.0, help="mission time limit t_max, s (default 600)")
    parser.add_argument("--timeout-s", type=POSITIVE, default=None,
                        help="kill a mission after this wall time, s (default 2 t_max + 120)")
    parser.add_argument("--retry-failed", action="store_true", help="redo runs recorded as failed or timeout")
    parser.add_argument("--retry-invalid", action="store_true",
                        help="redo runs recorded as invalid (a companion out of the lockstep, a step past its wait, "
                             "...)")
    parser.add_argument("--out", required=True, help="the folder written; the same folder resumes")


def execution_config(args: argparse.Namespace, grid: Grid, mission_args: tuple[str, ...] = ()) -> CampaignConfig:
    """The campaign of ``grid`` run as the options of :func:`add_execution_arguments` say.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser with :func:`add_execution_arguments`.
    grid : Grid
        The configurations and runs.
    mission_args : tuple of str
        Further options for every mission.

    Returns
    -------
    CampaignConfig
    """
    return CampaignConfig(grid=grid, out=Path(args.out), workers=args.workers, clock=args.clock,
                          t_max_s=args.t_max_s, timeout_s=args.timeout_s, mission_args=mission_args,
                          dask_address=args.dask, retry_failed=args.retry_failed, retry_invalid=args.retry_invalid)


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """Within the context SIGTERM stops as Ctrl-C does (:class:`KeyboardInterrupt`), so a campaign ends cleanly."""
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def add_campaign_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``campaign`` command to ``sitl-harness``'s subcommands.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``ArgumentParser.add_subparsers``.

    Returns
    -------
    argparse.ArgumentParser
        The ``campaign`` parser.
    """
    c = subparsers.add_parser(
        "campaign", help="run a grid of seeded missions concurrently; write results.csv, summaries, box plots",
        description="Run scenario x uavs x strategy x reward x target x runs missions (`sitl-harness run`), "
                    "resumable; options after -- go to every mission. Exit status: 0 every run ok, 1 some run "
                    "failed, timed out or is invalid, 2 bad options, 130 interrupted (the same command resumes).")
    c.add_argument("--scenario", required=True, help="scenario file(s), comma-separated")
    c.add_argument("--uavs", default="3", help="team sizes, comma-separated (default 3)")
    c.add_argument("--strategy", default="informed", help=f"comma-separated, of {', '.join(STRATEGIES)}")
    c.add_argument("--reward", default="B", help="reward options, comma-separated, of A, B (default B)")
    c.add_argument("--target", default="P1", help="targets, comma-separated; each scenario flies those it has")
    add_execution_arguments(c)
    c.add_argument("mission_args", nargs=argparse.REMAINDER, help="-- then options for every `sitl-harness run`")
    c.set_defaults(func=_campaign_command)
    return c
