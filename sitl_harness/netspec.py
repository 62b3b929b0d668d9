"""The emulated mesh network's specification: the scenario file's ``[network]`` table, read by the harness.

The companion never emulates a network: its scenario loader only keeps the table as it is
(:attr:`companion.world.Scenario.network_table`), and :func:`scenario_network` reads it here, every key checked
(unknown keys are errors) and every error naming the file and ``network.<key>``, as the loader names the rest::

    [network]                              # optional: the emulated mesh network (see NetworkSpec)
    loss, duplicate, reorder, wall_loss    # probabilities 0 .. 1 (default 0)
    latency_ms, jitter_ms, reorder_delay_ms (default 100), bandwidth_kbps (0 = unlimited),
    distance_ref_m, distance_scale_m (0 = no distance loss)   # floats >= 0
    queue_limit = 64                       # int >= 1
    blackouts = [[t_start_s, t_end_s], ...]   # all links down, simulated seconds
    [[network.partitions]]                 # links between groups down
    t_start_s, t_end_s, groups = [[0, 1], [2]]

:mod:`sitl_harness.netem` applies a :class:`NetworkSpec` to every link, and its ``--net-*`` options override
the table's values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from companion.errors import FileKeyError
from companion.world import Scenario
from companion.world.scenario_tables import TableReader

__all__ = ["NETWORK_NON_NEGATIVE", "NETWORK_PROBABILITIES", "NetworkSpec", "NetworkSpecError", "Partition",
           "scenario_network"]


class NetworkSpecError(FileKeyError):
    """An invalid :class:`NetworkSpec` field; ``key`` is its dotted path within the spec (``blackouts[1]``)."""

    def __init__(self, key: str, value: Any, problem: str) -> None:
        super().__init__("<network>", key, value, problem)


@dataclass(frozen=True)
class Partition:
    """A scheduled partition of the mesh: while ``t_start_s <= t < t_end_s`` (simulated seconds) only UAVs of
    the same group hear each other; a UAV named in no group hears no one. Indices beyond the team are ignored.
    """

    t_start_s: float
    t_end_s: float
    groups: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class NetworkSpec:
    """The emulated mesh network between the UAVs: the scenario's ``[network]`` table, plain data.

    ``sitl_harness.netem`` applies it to every directed link i -> j; the equations are there. The default
    is a perfect network (no loss, no delay). Times are simulated time.

    Attributes
    ----------
    loss : float
        Probability that a datagram is lost on a link, 0 .. 1.
    latency_ms : float
        Fixed one-way delay, ms.
    jitter_ms : float
        Each datagram's delay is latency + U(-jitter, +jitter) (at least 0), independently, ms.
    duplicate : float
        Probability that a delivered datagram arrives twice, 0 .. 1.
    reorder : float
        Probability that a datagram is held back by a further ``reorder_delay_ms``, 0 .. 1.
    reorder_delay_ms : float
        Extra delay of a reordered datagram, ms.
    bandwidth_kbps : float
        Rate cap of each link, kbit/s of datagram payload (0: unlimited).
    queue_limit : int
        With a rate cap: datagrams waiting on a link beyond which a new one is dropped (tail drop).
    distance_ref_m : float
        Distance up to which distance costs nothing, m.
    distance_scale_m : float
        Beyond ``distance_ref_m`` delivery decays as exp(-(d - d_ref) / scale), m (0: no distance loss).
    wall_loss : float
        Each obstacle between the two UAVs multiplies the delivery probability by (1 - wall_loss), 0 .. 1.
    blackouts : tuple of (float, float)
        Windows ``(t_start_s, t_end_s)``, half-open, in which every link is down, s.
    partitions : tuple of Partition

    Raises
    ------
    NetworkSpecError
        For a value out of range, naming the field.
    """

    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay_ms: float = 100.0
    bandwidth_kbps: float = 0.0
    queue_limit: int = 64
    distance_ref_m: float = 0.0
    distance_scale_m: float = 0.0
    wall_loss: float = 0.0
    blackouts: tuple[tuple[float, float], ...] = ()
    partitions: tuple[Partition, ...] = ()

    def __post_init__(self) -> None:
        for k in NETWORK_PROBABILITIES:
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise NetworkSpecError(k, v, "must be a probability within 0 .. 1")
        for k in NETWORK_NON_NEGATIVE:
            v = getattr(self, k)
            if not 0.0 <= v < math.inf:
                raise NetworkSpecError(k, v, "must be finite and >= 0")
        if isinstance(self.queue_limit, bool) or not isinstance(self.queue_limit, int) or self.queue_limit < 1:
            raise NetworkSpecError("queue_limit", self.queue_limit, "must be an integer >= 1")
        for i, (t0, t1) in enumerate(self.blackouts):
            _check_window(f"blackouts[{i}]", t0, t1)
        for i, part in enumerate(self.partitions):
            _check_window(f"partitions[{i}]", part.t_start_s, part.t_end_s)
            members = [u for g in part.groups for u in g]
            if not part.groups or not all(part.groups):
                raise NetworkSpecError(f"partitions[{i}].groups", part.groups, "expected non-empty groups")
            if any(isinstance(u, bool) or not isinstance(u, int) or u < 0 for u in members):
                raise NetworkSpecError(f"partitions[{i}].groups", part.groups, "UAV indices are integers >= 0")
            if len(set(members)) != len(members):
                raise NetworkSpecError(f"partitions[{i}].groups", part.groups, "a UAV is in more than one group")


#: :class:`NetworkSpec` fields that are probabilities, and those that are non-negative quantities.
NETWORK_PROBABILITIES = ("loss", "duplicate", "reorder", "wall_loss")
NETWORK_NON_NEGATIVE = ("latency_ms", "jitter_ms", "reorder_delay_ms", "bandwidth_kbps", "distance_ref_m",
                        "distance_scale_m")


def _check_window(key: str, t_start_s: float, t_end_s: float) -> None:
    if not (0.0 <= t_start_s < t_end_s < math.inf):
        raise NetworkSpecError(key, [t_start_s, t_end_s], "expected 0 <= t_start_s < t_end_s (finite, s)")


def scenario_network(scenario: Scenario) -> NetworkSpec | None:
    """The scenario file's ``[network]`` table as a :class:`NetworkSpec`.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario; its :attr:`~companion.world.Scenario.network_table` is read.

    Returns
    -------
    NetworkSpec or None
        None when the file has no ``[network]`` table.

    Raises
    ------
    companion.world.ScenarioError
        For a bad key or value, naming the file and ``network.<key>``.
    """
    if scenario.network_table is None:
        return None
    return _load_network(TableReader(scenario.source), scenario.network_table)


def _load_network(r: TableReader, value: Any) -> NetworkSpec:
    """The ``[network]`` table: types checked here, ranges by :class:`NetworkSpec` (errors name ``network.*``)."""
    nt = r.table(value, "network")
    scalars = NETWORK_PROBABILITIES + NETWORK_NON_NEGATIVE
    r.keys(nt, "network", set(), {*scalars, "queue_limit", "blackouts", "partitions"})
    fields: dict[str, Any] = {k: r.number(nt, k, "network") for k in scalars if k in nt}
    if "queue_limit" in nt:
        fields["queue_limit"] = r.integer(nt, "queue_limit", "network")
    blackouts = nt.get("blackouts", [])
    if not isinstance(blackouts, list):
        raise r.fail("network.blackouts", blackouts, "expected an array of [t_start_s, t_end_s] arrays")
    for i, w in enumerate(blackouts):
        numbers = isinstance(w, list) and all(isinstance(t, int | float) and not isinstance(t, bool) for t in w)
        if not numbers or len(w) != 2:
            raise r.fail(f"network.blackouts[{i}]", w, "expected [t_start_s, t_end_s]")
    fields["blackouts"] = tuple((float(t0), float(t1)) for t0, t1 in blackouts)
    partitions = []
    items = r.array_of_tables(nt.get("partitions", []), "network.partitions")
    for i, pt in enumerate(items):
        p = f"network.partitions[{i}]"
        r.keys(pt, p, {"t_start_s", "t_end_s", "groups"}, set())
        groups = pt["groups"]
        ok = isinstance(groups, list) and all(
            isinstance(g, list) and all(isinstance(u, int) and not isinstance(u, bool) for u in g) for g in groups
        )
        if not ok:
            raise r.fail(f"{p}.groups", groups, "expected an array of arrays of UAV indices, e.g. [[0, 1], [2]]")
        partitions.append(Partition(r.number(pt, "t_start_s", p), r.number(pt, "t_end_s", p),
                                    tuple(tuple(g) for g in groups)))
    fields["partitions"] = tuple(partitions)
    try:
        return NetworkSpec(**fields)
    except NetworkSpecError as err:
        raise r.fail(f"network.{err.key}", err.value, err.problem) from None
