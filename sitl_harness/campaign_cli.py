"""The command lines of grids of missions: ``sitl-harness campaign`` and ``sitl-harness experiment``.

The campaign itself (grid, workers, results, summary) is :mod:`sitl_harness.campaign`, the experiment's sections
:mod:`sitl_harness.experiment` and its report :mod:`sitl_harness.experiment_report`.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

from sitl_harness.campaign import STRATEGIES, CampaignConfig, CampaignError, Grid, format_summary, run_campaign
from sitl_harness.experiment import (
    DEFAULT_BLACKOUT_S,
    DEFAULT_LOSSES,
    DEFAULT_SCENARIOS,
    DEFAULT_TEAM_SIZES,
    SECTION_GROUPS,
    SECTIONS,
    ExperimentConfig,
    collect,
    distinct_rows,
    expand_sections,
    run_experiment,
)
from sitl_harness.options import COUNT, POSITIVE, SEED, T_MAX_S, TEAM_SIZE, comma_separated, real, time_window

__all__ = ["add_campaign_parser", "add_execution_arguments", "add_experiment_parser", "command_line",
           "execution_config", "sigterm_interrupts"]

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
    """Add the ``campaign`` command to sitl-harness's ``subparsers`` (from ``add_subparsers``); return its parser."""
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


def _experiment_config(args: argparse.Namespace) -> ExperimentConfig:
    """The experiment of the command line (:class:`CampaignError` for a bad section name)."""
    return ExperimentConfig(
        sections=expand_sections(args.sections), out=Path(args.out),
        execution=execution_config(args, Grid(scenarios=(), runs=args.runs, base_seed=args.seed)),
        team_sizes=args.uavs, losses=tuple(p / 100.0 for p in args.loss), blackout_s=args.blackout,
        scenarios=Path(args.scenarios), bootstrap_seed=args.bootstrap_seed)


def command_line(config: ExperimentConfig) -> str:
    """The experiment's command with every option that changes its figures spelt out (the report quotes it).

    Parameters
    ----------
    config : ExperimentConfig

    Returns
    -------
    str
        ``sitl-harness experiment <sections> --runs N ...`` (how the missions were spread, ``--workers`` or
        ``--dask``, is left out: it changes no figure).
    """
    e, g = config.execution, config.execution.grid
    words = ["sitl-harness experiment", *config.sections, "--runs", str(g.runs), "--seed", str(g.base_seed),
             "--t-max-s", f"{e.t_max_s:g}", "--clock", e.clock]
    if "teams" in config.sections:
        words += ["--uavs", ",".join(map(str, config.team_sizes))]
    if "loss" in config.sections:
        words += ["--loss", ",".join(f"{100 * p:g}" for p in config.losses)]
    if "blackout" in config.sections:
        words += ["--blackout", ":".join(f"{t:g}" for t in config.blackout_s)]
    return " ".join([*words, "--bootstrap-seed", str(config.bootstrap_seed), "--out", str(config.out)])


def _experiment_command(args: argparse.Namespace) -> int:
    from sitl_harness.experiment_report import ReportContext, write_report

    name = "sitl-harness experiment"
    out = Path(args.out)
    if args.report_only and not (out / "campaigns").is_dir():
        print(f"{name}: --report-only: {out} holds no experiment (no campaigns/ folder)", file=sys.stderr)
        return 2
    interrupted = False
    try:
        config = _experiment_config(args)
        with sigterm_interrupts():
            if not args.report_only:
                interrupted = run_experiment(config).interrupted
        results = collect(config)
    except CampaignError as err:
        print(f"{name}: {err}", file=sys.stderr)
        return 2
    files = write_report(results, config, ReportContext.here(command_line(config)))
    print(f"wrote {', '.join(str(f) for f in files)}")
    rows = distinct_rows(results)
    if invalid := sum(1 for r in rows if r.status == "invalid"):
        print(f"{invalid} invalid run(s), counted apart (results.csv's reason says why); --retry-invalid redoes them",
              file=sys.stderr)
    if interrupted:
        print(f"interrupted: the same command resumes ({len(rows)} run(s) recorded)", file=sys.stderr)
        return 130
    return 1 if any(r.status != "ok" for r in rows) else 0


def add_experiment_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``experiment`` command to sitl-harness's ``subparsers`` (from ``add_subparsers``); return its parser."""
    groups = "; ".join(f"{g} = {' '.join(s)}" for g, s in SECTION_GROUPS.items())
    e = subparsers.add_parser(
        "experiment", help="the paper's Experiments One and Two (and beyond): campaigns, then DIR/report.md",
        description="Run the sections' campaigns (resumable: the same command continues), then write DIR/report.md "
                    "with the paper's figures beside ours and the box plots. Sections: one (Experiment One), two "
                    f"(Experiment Two), teams (--uavs), loss (--loss), blackout (--blackout); {groups}. Exit status: "
                    "0 every run ok, 1 some run failed, timed out or is invalid, 2 bad options, 130 interrupted.")
    e.add_argument("sections", nargs="+", choices=(*SECTIONS, *SECTION_GROUPS), metavar="SECTION",
                   help=f"one or more of {', '.join((*SECTIONS, *SECTION_GROUPS))}")
    add_execution_arguments(e)
    e.add_argument("--uavs", type=comma_separated(TEAM_SIZE), default=DEFAULT_TEAM_SIZES,
                   help="teams: the team sizes, comma-separated (default 1,2,3,4,5,6)")
    e.add_argument("--loss", type=comma_separated(real()), default=tuple(100 * p for p in DEFAULT_LOSSES),
                   help="loss: percentages of mesh datagrams lost per link, comma-separated (default 0,10,30,50)")
    e.add_argument("--blackout", type=time_window, default=DEFAULT_BLACKOUT_S, metavar="START:END",
                   help="blackout: every link down from START to END s of simulated time (default 10:190)")
    e.add_argument("--scenarios", default=str(DEFAULT_SCENARIOS),
                   help="folder of scenario_one.toml and scenario_two.toml (default the project's scenarios/)")
    e.add_argument("--bootstrap-seed", type=SEED, default=0, help="seeds the report's bootstrap intervals")
    e.add_argument("--report-only", action="store_true",
                   help="run nothing: write the report of the runs DIR holds")
    e.set_defaults(func=_experiment_command)
    return e
