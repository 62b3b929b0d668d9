"""The scenario file: its format, the rules it is checked against, and :func:`load_scenario`.

A scenario is a TOML file (read with :mod:`tomllib`) in the world frame (ENU, metres, z = 0 on
the floor). Its schema, every key checked (unknown keys are errors)::

    name = "scenario_one"                  # required, str
    description = "..."                    # optional, str
    tag_family = "tag36h11"                # optional, only "tag36h11" is supported

    [hall]                                 # required; outside these bounds everything is solid
    x_min_m, x_max_m, y_min_m, y_max_m, ceiling_m   # required floats

    [grid]                                 # optional
    cell_size_m = 1.0                      # exploration cell edge (default 1.0)
    voxel_m = 0.05                         # known-map voxel edge (default 0.05; at most MAX_VOXELS voxels)

    [[walls]]                              # optional, axis-aligned segments
    name, start_m = [x, y], end_m = [x, y], thickness_m, height_m (default: ceiling)
    [[walls.doors]]                        # optional, gaps cut out of the wall
    name (optional), center_m = [x, y] on the wall line, width_m, lintel_m (optional: wall
    strip kept from lintel_m up to the wall's height; omitted = full-height opening)

    [[pillars]]                            # optional
    name, center_m = [x, y], size_m = [sx, sy], height_m (default: ceiling)

    [[furniture]]                          # optional (sofas, tables, desks, shelves ...)
    name, kind, center_m = [x, y], size_m = [sx, sy], height_m

    [[starts]]                             # required, at least one
    position_m = [x, y, z], yaw_deg (default 90 = facing +y)

    [[targets]]                            # required, at least one
    name, position_m = [x, y] (or [x, y, 0.0]), tag_id (AprilTag 36h11 id), tag_size_m (default 0.3)

    [network]                              # optional: the emulated mesh network, kept as it is in
                                           # Scenario.network_table (the simulator harness reads it)

Every obstacle becomes one or more axis-aligned :class:`~companion.world.scenario.Box` in
:attr:`~companion.world.scenario.Scenario.boxes`; walls are split into solid pieces around their doors
(plus a lintel box over a door with ``lintel_m``).

Errors are :class:`~companion.world.scenario.ScenarioError` whose message reads
``"<file>: <key> = <value>: <problem>"`` with a dotted key path such as ``targets.P1.tag_id``, ``starts[2]``
or ``walls.cross_wall.doors[1].width_m``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from companion.tags import TAG36H11_COUNT
from companion.world.scenario import _EPS, Box, Door, Hall, Scenario, ScenarioError, StartPose, Target, Wall
from companion.world.scenario_tables import TableReader

__all__ = ["MAX_VOXELS", "START_OBSTACLE_MIN_M", "START_SEPARATION_MIN_M", "load_scenario"]

#: A start closer than this to an obstacle (3-D point-to-box distance) is rejected by the loader.
START_OBSTACLE_MIN_M = 0.15
#: Two starts closer than this (3-D distance) are rejected by the loader.
START_SEPARATION_MIN_M = 0.6
#: Most voxels a scenario's known map may have (scenario two: 10.5 million at 0.05 m; the harness's clearance field
#: takes about 14 bytes a voxel, so this bound is about 1.4 GB).
MAX_VOXELS = 100_000_000


def _label(items: list[dict[str, Any]], i: int, group: str) -> str:
    """``group.NAME`` when the i-th item has a string name, else ``group[i]``."""
    name = items[i].get("name")
    return f"{group}.{name}" if isinstance(name, str) and name else f"{group}[{i}]"


def _wall_boxes(wall: Wall) -> list[Box]:
    """Split a wall into solid boxes around its doors (and lintels over doors that have one)."""
    a = wall.axis
    across = wall.start_m[1 - a]
    lo = min(wall.start_m[a], wall.end_m[a])
    hi = max(wall.start_m[a], wall.end_m[a])
    half_t = 0.5 * wall.thickness_m

    def make(name: str, s0: float, s1: float, z0: float, z1: float, kind: str) -> Box:
        mn = [0.0, 0.0, z0]
        mx = [0.0, 0.0, z1]
        mn[a], mx[a] = s0, s1
        mn[1 - a], mx[1 - a] = across - half_t, across + half_t
        return Box(name, (mn[0], mn[1], mn[2]), (mx[0], mx[1], mx[2]), kind)

    boxes: list[Box] = []
    cursor = lo
    piece = 0
    for door in sorted(wall.doors, key=lambda d: d.center_m[a]):
        g0 = door.center_m[a] - 0.5 * door.width_m
        g1 = door.center_m[a] + 0.5 * door.width_m
        if g0 - cursor > _EPS:
            boxes.append(make(f"{wall.name}[{piece}]", cursor, g0, 0.0, wall.height_m, "wall"))
            piece += 1
        if door.lintel_m is not None:
            boxes.append(
                make(f"{wall.name}.{door.name}.lintel", g0, g1, door.lintel_m, wall.height_m, "lintel")
            )
        cursor = g1
    if hi - cursor > _EPS:
        boxes.append(make(f"{wall.name}[{piece}]", cursor, hi, 0.0, wall.height_m, "wall"))
    return boxes


def _footprint_box(name: str, kind: str, center: tuple[float, ...], size: tuple[float, ...], h: float) -> Box:
    cx, cy = center
    sx, sy = size
    return Box(name, (cx - sx / 2, cy - sy / 2, 0.0), (cx + sx / 2, cy + sy / 2, h), kind)


def _check_voxel_count(r: TableReader, hall: Hall, voxel_m: float) -> None:
    """The known map's grid, shaped as :class:`companion.world.KnownMap` shapes it, within :data:`MAX_VOXELS`."""
    extent_m = (hall.width_m, hall.depth_m, hall.ceiling_m)
    shape = [math.ceil(e / voxel_m - 1e-9) for e in extent_m]
    if math.prod(shape) > MAX_VOXELS:
        smallest_m = math.ceil(1000.0 * (math.prod(extent_m) / MAX_VOXELS) ** (1.0 / 3.0)) / 1000.0
        raise r.fail("grid.voxel_m", voxel_m, f"the known map would have {' x '.join(map(str, shape))} = "
                     f"{math.prod(shape):.3g} voxels, more than {MAX_VOXELS:,}: this hall needs "
                     f"grid.voxel_m >= {smallest_m:g}")


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The TOML scenario file.

    Returns
    -------
    Scenario
        The validated scenario, obstacles expanded into boxes.

    Raises
    ------
    ScenarioError
        On unreadable TOML, unknown / missing / mistyped keys, non-positive sizes, starts or
        targets outside the hall or inside (starts: within 0.15 m of) an obstacle, starts closer
        than 0.6 m to each other, duplicate target names or tag ids, malformed walls or doors, a known
        map of more than :data:`MAX_VOXELS` voxels; and on a folder or a file that is not UTF-8.
    """
    source = Path(path)
    r = TableReader(source)
    try:
        with source.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ScenarioError(source, "<file>", str(source), "file not found") from exc
    except IsADirectoryError as exc:
        raise ScenarioError(source, "<file>", str(source), "a folder, not a scenario file") from exc
    except OSError as exc:
        raise ScenarioError(source, "<file>", str(source), f"cannot read it: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "<toml>", f"{exc.reason} at byte {exc.start}", "not valid TOML: not UTF-8"
                            ) from exc
    except ValueError as exc:  # tomllib.TOMLDecodeError, and an integer beyond Python's digit limit
        raise ScenarioError(source, "<toml>", str(exc), "not valid TOML") from exc

    r.keys(
        doc,
        "",
        {"name", "hall", "starts", "targets"},
        {"description", "tag_family", "grid", "walls", "pillars", "furniture", "network"},
    )
    name = r.string(doc, "name", "")
    description = r.string(doc, "description", "", default="-") if "description" in doc else ""
    tag_family = r.string(doc, "tag_family", "", default="tag36h11")
    if tag_family != "tag36h11":
        raise r.fail("tag_family", tag_family, "only 'tag36h11' is supported")

    # hall
    ht = r.table(doc["hall"], "hall")
    hall_keys = {"x_min_m", "x_max_m", "y_min_m", "y_max_m", "ceiling_m"}
    r.keys(ht, "hall", hall_keys, set())
    xmn, xmx = r.number(ht, "x_min_m", "hall"), r.number(ht, "x_max_m", "hall")
    ymn, ymx = r.number(ht, "y_min_m", "hall"), r.number(ht, "y_max_m", "hall")
    ceil = r.number(ht, "ceiling_m", "hall", positive=True)
    if xmx <= xmn:
        raise r.fail("hall.x_max_m", xmx, f"must exceed hall.x_min_m = {xmn}")
    if ymx <= ymn:
        raise r.fail("hall.y_max_m", ymx, f"must exceed hall.y_min_m = {ymn}")
    hall = Hall(xmn, xmx, ymn, ymx, ceil)

    # grid
    cell, voxel = 1.0, 0.05
    if "grid" in doc:
        gt = r.table(doc["grid"], "grid")
        r.keys(gt, "grid", set(), {"cell_size_m", "voxel_m"})
        cell = r.number(gt, "cell_size_m", "grid", default=1.0, positive=True)
        voxel = r.number(gt, "voxel_m", "grid", default=0.05, positive=True)
        if voxel > cell:
            raise r.fail("grid.voxel_m", voxel, f"must not exceed grid.cell_size_m = {cell}")
    _check_voxel_count(r, hall, voxel)

    boxes: list[Box] = []
    names: dict[str, str] = {}

    def register(obj_name: str, key: str) -> None:
        if obj_name in names:
            raise r.fail(f"{key}.name", obj_name, f"duplicate obstacle name (first at {names[obj_name]})")
        names[obj_name] = key

    def check_height(h: float, key: str) -> None:
        if h > ceil + _EPS:
            raise r.fail(key, h, f"exceeds hall.ceiling_m = {ceil}")

    # walls
    walls: list[Wall] = []
    wall_items = r.array_of_tables(doc.get("walls", []), "walls")
    for i, wt in enumerate(wall_items):
        p = _label(wall_items, i, "walls")
        r.keys(wt, p, {"name", "start_m", "end_m", "thickness_m"}, {"height_m", "doors"})
        wname = r.string(wt, "name", p)
        register(wname, p)
        s = r.vector(wt, "start_m", p, (2,))
        e = r.vector(wt, "end_m", p, (2,))
        thick = r.number(wt, "thickness_m", p, positive=True)
        height = r.number(wt, "height_m", p, default=ceil, positive=True)
        check_height(height, f"{p}.height_m")
        if abs(s[0] - e[0]) > _EPS and abs(s[1] - e[1]) > _EPS:
            raise r.fail(f"{p}.end_m", list(e), f"wall must be axis-aligned (start_m = {list(s)})")
        length = math.hypot(e[0] - s[0], e[1] - s[1])
        if length <= _EPS:
            raise r.fail(f"{p}.end_m", list(e), "wall length must be > 0")
        a = 0 if abs(s[1] - e[1]) <= _EPS else 1
        lo, hi = min(s[a], e[a]), max(s[a], e[a])
        doors: list[Door] = []
        door_items = r.array_of_tables(wt.get("doors", []), f"{p}.doors")
        for j, dt in enumerate(door_items):
            dp = f"{p}.doors[{j}]"
            r.keys(dt, dp, {"center_m", "width_m"}, {"name", "lintel_m"})
            dname = r.string(dt, "name", dp, default=f"door{j}")
            c = r.vector(dt, "center_m", dp, (2,))
            w = r.number(dt, "width_m", dp, positive=True)
            lintel = None
            if "lintel_m" in dt:
                lintel = r.number(dt, "lintel_m", dp, positive=True)
                if lintel >= height:
                    raise r.fail(f"{dp}.lintel_m", lintel, f"must be below the wall height {height}")
            if abs(c[1 - a] - s[1 - a]) > _EPS:
                raise r.fail(f"{dp}.center_m", list(c), "door centre is not on the wall line")
            if c[a] - w / 2 < lo - _EPS or c[a] + w / 2 > hi + _EPS:
                raise r.fail(f"{dp}.width_m", w, "door extends beyond the wall's ends")
            for other in doors:
                if abs(other.center_m[a] - c[a]) < (other.width_m + w) / 2 - _EPS:
                    raise r.fail(f"{dp}.center_m", list(c), f"door overlaps door {other.name!r}")
            doors.append(Door(dname, (c[0], c[1]), w, lintel))
        wall = Wall(wname, (s[0], s[1]), (e[0], e[1]), thick, height, tuple(doors))
        walls.append(wall)
        boxes.extend(_wall_boxes(wall))

    # pillars
    pillar_items = r.array_of_tables(doc.get("pillars", []), "pillars")
    for i, pt in enumerate(pillar_items):
        p = _label(pillar_items, i, "pillars")
        r.keys(pt, p, {"name", "center_m", "size_m"}, {"height_m"})
        pname = r.string(pt, "name", p)
        register(pname, p)
        c = r.vector(pt, "center_m", p, (2,))
        sz = r.vector(pt, "size_m", p, (2,), positive=True)
        h = r.number(pt, "height_m", p, default=ceil, positive=True)
        check_height(h, f"{p}.height_m")
        boxes.append(_footprint_box(pname, "pillar", c, sz, h))

    # furniture
    furn_items = r.array_of_tables(doc.get("furniture", []), "furniture")
    for i, ft in enumerate(furn_items):
        p = _label(furn_items, i, "furniture")
        r.keys(ft, p, {"name", "kind", "center_m", "size_m", "height_m"}, set())
        fname = r.string(ft, "name", p)
        register(fname, p)
        kind = r.string(ft, "kind", p)
        c = r.vector(ft, "center_m", p, (2,))
        sz = r.vector(ft, "size_m", p, (2,), positive=True)
        h = r.number(ft, "height_m", p, positive=True)
        check_height(h, f"{p}.height_m")
        boxes.append(_footprint_box(fname, kind, c, sz, h))

    # starts
    start_items = r.array_of_tables(doc["starts"], "starts")
    if not start_items:
        raise r.fail("starts", [], "at least one start is required")
    starts: list[StartPose] = []
    for i, st in enumerate(start_items):
        p = f"starts[{i}]"
        r.keys(st, p, {"position_m"}, {"yaw_deg"})
        x, y, z = r.vector(st, "position_m", p, (3,))
        yaw_deg = r.number(st, "yaw_deg", p, default=90.0)
        if not hall.contains(x, y, z):
            raise r.fail(p, [x, y, z], "start is outside the hall")
        for b in boxes:
            d = b.distance_m((x, y, z))
            if d < START_OBSTACLE_MIN_M:
                where = "inside" if d == 0.0 else f"{d:.3f} m from"
                raise r.fail(
                    p, [x, y, z], f"start is {where} obstacle {b.name!r} (minimum {START_OBSTACLE_MIN_M} m)"
                )
        for j, other in enumerate(starts):
            d = math.dist((x, y, z), (other.x_m, other.y_m, other.z_m))
            if d < START_SEPARATION_MIN_M:
                raise r.fail(
                    p, [x, y, z], f"start overlaps starts[{j}] ({d:.3f} m < {START_SEPARATION_MIN_M} m)"
                )
        starts.append(StartPose(x, y, z, math.radians(yaw_deg)))

    # targets
    target_items = r.array_of_tables(doc["targets"], "targets")
    if not target_items:
        raise r.fail("targets", [], "at least one target is required")
    targets: dict[str, Target] = {}
    tag_owner: dict[int, str] = {}
    for i, tt in enumerate(target_items):
        p = _label(target_items, i, "targets")
        r.keys(tt, p, {"name", "position_m", "tag_id"}, {"tag_size_m"})
        tname = r.string(tt, "name", f"targets[{i}]")
        if tname in targets:
            raise r.fail(f"targets[{i}].name", tname, "duplicate target name")
        pos = r.vector(tt, "position_m", p, (2, 3))
        if len(pos) == 3 and abs(pos[2]) > _EPS:
            raise r.fail(f"{p}.position_m", list(pos), "targets lie on the floor: z must be 0")
        tx, ty = pos[0], pos[1]
        tag_id = r.integer(tt, "tag_id", p)
        if not 0 <= tag_id < TAG36H11_COUNT:
            raise r.fail(f"{p}.tag_id", tag_id, f"not a tag36h11 id (0..{TAG36H11_COUNT - 1})")
        if tag_id in tag_owner:
            raise r.fail(f"{p}.tag_id", tag_id, f"duplicate tag id (also targets.{tag_owner[tag_id]})")
        tag_size = r.number(tt, "tag_size_m", p, default=0.3, positive=True)
        if not hall.contains(tx, ty):
            raise r.fail(p, [tx, ty], "target is outside the hall")
        for b in boxes:
            if b.on_floor and b.distance_xy_m(tx, ty) <= 0.0:
                raise r.fail(p, [tx, ty], f"target is inside obstacle {b.name!r}")
        targets[tname] = Target(tname, tx, ty, tag_id, tag_size)
        tag_owner[tag_id] = tname

    return Scenario(
        name=name,
        source=source,
        hall=hall,
        boxes=tuple(boxes),
        starts=tuple(starts),
        targets=targets,
        cell_size_m=cell,
        voxel_m=voxel,
        walls=tuple(walls),
        description=description,
        tag_family=tag_family,
        network_table=r.table(doc["network"], "network") if "network" in doc else None,
    )
