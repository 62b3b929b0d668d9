"""The network emulator's command-line options, applied over the scenario's ``[network]`` table.

:func:`add_net_arguments` adds the ``--net-*`` options (and ``--relay-base-port``, ``--mesh-base-port``) to
``sitl-harness serve`` and ``run``; :func:`net_config_from_args` applies the ones given over the scenario's
``[network]`` table (:func:`sitl_harness.netspec.scenario_network`; a list option replaces the scenario's list),
naming the option in every error. Kept apart from the emulator (:mod:`sitl_harness.netem`), which takes a
:class:`~sitl_harness.netspec.NetworkSpec` and knows nothing of where it came from.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from sitl_harness.netspec import NetworkSpec, NetworkSpecError, Partition
from sitl_harness.options import PORT, PORT_OR_ZERO

__all__ = ["add_net_arguments", "net_config_from_args"]

_SCALAR_OPTIONS: tuple[tuple[str, type, str, str], ...] = (  # field, type, metavar, help
    ("loss", float, "P", "loss probability per link, 0..1"),
    ("latency_ms", float, "MS", "one-way latency, ms of simulated time"),
    ("jitter_ms", float, "MS", "uniform jitter +-J on the latency, ms (reorders datagrams closer than 2 J)"),
    ("duplicate", float, "P", "probability a delivered datagram arrives twice"),
    ("reorder", float, "P", "probability a datagram is held back by --net-reorder-delay-ms"),
    ("reorder_delay_ms", float, "MS", "extra delay of a reordered datagram, ms (default 100)"),
    ("bandwidth_kbps", float, "KBPS", "rate cap per link, kbit/s of payload (0: unlimited)"),
    ("queue_limit", int, "N", "datagrams waiting on a capped link before tail drop (default 64)"),
    ("distance_ref_m", float, "M", "distance loss starts beyond this, m"),
    ("distance_scale_m", float, "M", "delivery decays as exp(-(d - ref) / scale) beyond ref, m (0: off)"),
    ("wall_loss", float, "P", "each obstacle between two UAVs multiplies delivery by (1 - this)"),
)


def _option(key: str) -> str:
    """The command-line option of a :class:`NetworkSpec` field or error key (``blackouts[0]`` -> --net-blackout)."""
    name = key.split("[")[0].split(".")[0]
    name = {"blackouts": "blackout", "partitions": "partition"}.get(name, name)
    return "--net-" + name.replace("_", "-")


def _window(text: str) -> tuple[float, float]:
    """``START:END`` (simulated seconds) -> (start, end)."""
    try:
        t0, t1 = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END in seconds, e.g. 30:40") from None
    return t0, t1


def _partition(text: str) -> Partition:
    """``START:END:0,1/2`` -> a partition of groups {0, 1} and {2} from START to END s."""
    try:
        t0, t1, groups = text.split(":")
        parsed = tuple(tuple(int(u) for u in g.split(",")) for g in groups.split("/"))
        return Partition(float(t0), float(t1), parsed)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END:GROUPS, e.g. 30:40:0,1/2") from None


def add_net_arguments(parser: argparse.ArgumentParser, free_ports: bool = False) -> None:
    """Add the network emulator's options (``--net-*``, ``--relay-base-port``, ``--mesh-base-port``).

    The ``--net-*`` options default to None (not given): the scenario's ``[network]`` value applies.
    With ``free_ports`` (``sitl-harness run``) the relay is always on and a port 0 means a free one.
    """
    g = parser.add_argument_group("mesh network emulator (override the scenario's [network] table)")
    g.add_argument("--relay-base-port", type=PORT_OR_ZERO, default=0, metavar="PORT",
                   help="relay UAV i's mesh datagrams from UDP this + i (companion i's mesh peer); 0: "
                   + ("free ports" if free_ports else "no relay"))
    g.add_argument("--mesh-base-port", type=PORT_OR_ZERO if free_ports else PORT, default=0 if free_ports else 15000,
                   metavar="PORT",
                   help="companion i listens for mesh datagrams on UDP this + i (default "
                   + ("free ports)" if free_ports else "15000)"))
    for key, kind, metavar, text in _SCALAR_OPTIONS:
        g.add_argument(_option(key), type=kind, default=None, metavar=metavar, help=text)
    g.add_argument("--net-blackout", type=_window, action="append", default=None, metavar="START:END",
                   help="all links down from START to END s of simulated time (repeatable)")
    g.add_argument("--net-partition", type=_partition, action="append", default=None, metavar="START:END:GROUPS",
                   help="links between groups down, e.g. 30:40:0,1/2 (repeatable); a UAV in no group is cut off")


def net_config_from_args(args: argparse.Namespace, base: NetworkSpec | None, n_uavs: int | None = None
                         ) -> NetworkSpec | None:
    """The scenario's ``[network]`` with the options given on the command line applied over it.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser with :func:`add_net_arguments`.
    base : NetworkSpec or None
        The scenario's ``[network]`` table (:func:`sitl_harness.netspec.scenario_network`); None: it has none.
    n_uavs : int, optional
        The team size: a ``--net-partition`` naming a UAV beyond it is an error (the scenario's own
        partitions may name more UAVs than a small team has).

    Returns
    -------
    NetworkSpec or None
        None when neither the scenario nor the command line sets anything (a perfect network).

    Raises
    ------
    ValueError
        For a value out of range, or a partition naming a UAV beyond ``n_uavs``, naming the option.
    """
    given: dict[str, Any] = {key: getattr(args, "net_" + key) for key, _, _, _ in _SCALAR_OPTIONS
                             if getattr(args, "net_" + key) is not None}
    if args.net_blackout is not None:
        given["blackouts"] = tuple(args.net_blackout)
    if args.net_partition is not None:
        given["partitions"] = tuple(args.net_partition)
        for part in args.net_partition:
            if n_uavs is not None and (beyond := [u for g in part.groups for u in g if u >= n_uavs]):
                groups = "/".join(",".join(map(str, g)) for g in part.groups)
                raise ValueError(f"--net-partition {part.t_start_s:g}:{part.t_end_s:g}:{groups}: the team has no "
                                 f"UAV {beyond[0]} (--uavs {n_uavs}: UAVs 0 .. {n_uavs - 1})")
    if not given:
        return base
    try:
        return dataclasses.replace(base or NetworkSpec(), **given)
    except NetworkSpecError as err:
        raise ValueError(f"{_option(err.key)} {err.value!r}: {err.problem}") from None
