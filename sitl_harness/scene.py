"""The team's 3-D scene in Foxglove's schemas: the map, and what each UAV does, as ``foxglove.SceneUpdate``.

Pure: nothing here holds a socket or knows the clock. :func:`map_update` draws a scenario's boxes (walls, door
lintels, pillars, furniture) as cubes coloured by kind, :func:`targets_update` the AprilTags on the floor, and a
:class:`TeamScene` keeps the latest state of each UAV (true pose, its companion's estimate with its covariance, the
reflex, collisions, explored cells, mesh deliveries) and draws it (all in the ``world`` frame, ENU, metres):

* ``team_update``: per UAV ``uav{i}`` its true body (a cube and a heading arrow, in its colour), its label,
  the camera footprint on the floor (the image corners' rays from the true pose, ray-plane ``P = C - C_z d / d_z``),
  a red sphere of the safety zone while the reflex fired within :data:`REFLEX_SHOW_S`, and a red cross where it
  collided; ``uav{i}/estimate`` the estimate (an arrow), its 2-sigma ellipse (the x, y block of the EKF covariance:
  axes ``2 sqrt(lambda_k)`` along its eigenvectors) and a line to the true position at the estimate's time.
* ``mesh_update``: a line from sender to receiver for every datagram delivered in the last :data:`MESH_FADE_S`, its
  alpha ``1 - age / MESH_FADE_S``.
* ``explored_update``: every explored cell as a flat tile, in the colour of the first UAV that explored it.

Times are simulated seconds; an estimate arriving late (read from a flight log as it is written) is drawn at
its own time, its error line to the truth of that instant (:meth:`TeamScene.truth_at`).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Vector3,
)

from companion.flightlog import quaternion, stamp
from companion.vision.geometry import CameraIntrinsics, camera_rotation, pixel_rays_world
from companion.world import ExplorationGrid, Scenario
from companion.world.scenario import Box, Target

__all__ = [
    "MESH_FADE_S",
    "REFLEX_SHOW_S",
    "WORLD",
    "Estimate",
    "TeamScene",
    "TruePose",
    "corner_rays",
    "footprint_corners",
    "map_update",
    "targets_update",
    "uav_color",
    "uav_hex",
]

#: The fixed frame of every entity.
WORLD = "world"
#: A mesh delivery's line fades out over this long, s of simulated time.
MESH_FADE_S = 1.0
#: The reflex's sphere shows this long after it fired, s.
REFLEX_SHOW_S = 1.0
#: Truth kept per UAV to place late estimates, s.
TRUTH_HISTORY_S = 30.0
#: Radius of the safety zone drawn when the reflex fires (the paper's d_c), m.
SAFETY_RADIUS_M = 0.3

_KIND_RGBA = {
    "wall": (0.55, 0.57, 0.62, 0.9),
    "lintel": (0.45, 0.47, 0.52, 0.9),
    "pillar": (0.35, 0.38, 0.45, 0.95),
}
_FURNITURE_RGBA = (0.72, 0.55, 0.35, 0.85)
_UAV_RGB = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74), (0.55, 0.34, 0.29),
            (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))
_RED = Color(r=0.9, g=0.1, b=0.1, a=0.9)
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def uav_color(uav: int, alpha: float = 1.0) -> Color:
    """UAV ``uav``'s colour (the same in every entity and the layout's plots)."""
    r, g, b = _UAV_RGB[uav % len(_UAV_RGB)]
    return Color(r=r, g=g, b=b, a=alpha)


def uav_hex(uav: int) -> str:
    """UAV ``uav``'s colour as ``#rrggbb`` (the layout's plots)."""
    return "#" + "".join(f"{round(255 * c):02x}" for c in _UAV_RGB[uav % len(_UAV_RGB)])


def _rgba(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(x: float, y: float, z: float, yaw_rad: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=quaternion(yaw_rad))


def _cube(lo: Sequence[float], hi: Sequence[float], color: Color) -> CubePrimitive:
    return CubePrimitive(pose=_pose((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2),
                         size=Vector3(x=hi[0] - lo[0], y=hi[1] - lo[1], z=hi[2] - lo[2]), color=color)


def _text(x: float, y: float, z: float, text: str, color: Color, size: float = 14.0) -> TextPrimitive:
    return TextPrimitive(pose=_pose(x, y, z), billboard=True, font_size=size, scale_invariant=True, color=color,
                         text=text)


def _line(points: Iterable[Sequence[float]], color: Color,
          kind: LinePrimitiveLineType = LinePrimitiveLineType.LineStrip, thickness: float = 2.0) -> LinePrimitive:
    return LinePrimitive(type=kind, pose=_pose(0.0, 0.0, 0.0), thickness=thickness, scale_invariant=True,
                         points=[Point3(x=p[0], y=p[1], z=p[2]) for p in points], color=color)


def map_update(boxes: Iterable[Box]) -> SceneUpdate:
    """The static map: one cube per box (walls, door lintels, pillars; any other kind is furniture)."""
    cubes = [_cube(b.min_m, b.max_m, _rgba(_KIND_RGBA.get(b.kind, _FURNITURE_RGBA))) for b in boxes]
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(0.0), frame_id=WORLD, id="map", cubes=cubes)])


def targets_update(targets: Mapping[str, Target]) -> SceneUpdate:
    """The AprilTags on the floor: a black square of the tag's size, a white border, the target's name."""
    cubes, texts = [], []
    for t in targets.values():
        h = t.tag_size_m / 2
        border = h * 1.25
        cubes.append(_cube((t.x_m - border, t.y_m - border, 0.0), (t.x_m + border, t.y_m + border, 0.004),
                           _rgba((1.0, 1.0, 1.0, 1.0))))
        cubes.append(_cube((t.x_m - h, t.y_m - h, 0.004), (t.x_m + h, t.y_m + h, 0.008), _rgba((0.0, 0.0, 0.0, 1.0))))
        texts.append(_text(t.x_m, t.y_m, 0.3, f"{t.name} (tag {t.tag_id})", _rgba((0.1, 0.1, 0.1, 1.0))))
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(0.0), frame_id=WORLD, id="targets", cubes=cubes,
                                             texts=texts)])


def corner_rays(intrinsics: CameraIntrinsics) -> np.ndarray:
    """The rays through the image's outer corners (top-left, top-right, bottom-right, bottom-left) in the camera
    frame, shape (4, 3), z = 1."""
    w, h = intrinsics.width_px - 0.5, intrinsics.height_px - 0.5
    return pixel_rays_world(np.array([(-0.5, -0.5), (w, -0.5), (w, h), (-0.5, h)]), np.eye(3), intrinsics)


def footprint_corners(x_m: float, y_m: float, z_m: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
                      rays_cam: np.ndarray) -> np.ndarray | None:
    """Where the downward camera's image corners meet the floor, world ENU.

    Parameters
    ----------
    x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad : float
        The camera's (the CG's) pose.
    rays_cam : ndarray, shape (4, 3)
        :func:`corner_rays` of the camera.

    Returns
    -------
    ndarray of float, shape (4, 2), or None
        The corners in image order (top-left, top-right, bottom-right, bottom-left); None when the camera is
        on the floor or a corner's ray does not point down.
    """
    if z_m <= 0.0:
        return None
    d = rays_cam @ camera_rotation(roll_rad, pitch_rad, yaw_rad).T
    if np.any(d[:, 2] >= -1e-6):
        return None
    lam = -z_m / d[:, 2]
    return np.array([x_m, y_m]) + lam[:, None] * d[:, :2]


@dataclass(frozen=True)
class TruePose:
    """A UAV's true pose at simulated time ``t_s``: world ENU position, ENU yaw, and roll and pitch as
    :class:`companion.vision.geometry.Pose` takes them (FRD / NED Euler)."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0


@dataclass(frozen=True)
class Estimate:
    """A companion's EKF estimate at ``t_s``: pose and the 3x3 covariance of (x_m, y_m, yaw_rad)."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    covariance: tuple[tuple[float, ...], ...]

    @classmethod
    def from_ekf(cls, record: Mapping[str, object]) -> Estimate | None:
        """From a flight log's ``uav_search.EkfState`` record; None when a value is missing (a lost filter)."""
        values = [record.get(k) for k in ("t_s", "x_m", "y_m", "z_m", "yaw_rad")]
        cov = record.get("covariance")
        if any(v is None for v in values) or cov is None:
            return None
        rows = tuple(tuple(float(c) if c is not None else math.nan for c in row) for row in cov)  # type: ignore[union-attr]
        return cls(*(float(v) for v in values), covariance=rows)  # type: ignore[arg-type]

    @functools.cached_property
    def ellipse_2sigma(self) -> tuple[float, float, float]:
        """(semi-axis a, semi-axis b, angle of a from +x) of the 2-sigma ellipse of (x, y), m, m, rad.

        With ``P_xy = V diag(lambda) V^T``: ``a = 2 sqrt(lambda_max)``, ``b = 2 sqrt(lambda_min)``, angle of the
        eigenvector of ``lambda_max``. A non-finite covariance gives (nan, nan, 0).
        """
        p = np.array([row[:2] for row in self.covariance[:2]], dtype=float)
        if not np.all(np.isfinite(p)):
            return math.nan, math.nan, 0.0
        lam, vec = np.linalg.eigh((p + p.T) / 2)
        lam = np.clip(lam, 0.0, None)
        return 2 * math.sqrt(lam[1]), 2 * math.sqrt(lam[0]), math.atan2(vec[1, 1], vec[0, 1])


@dataclass
class _Uav:
    truth: deque[TruePose] = field(default_factory=deque)
    estimate: Estimate | None = None
    reflex: tuple[float, str] | None = None  # (t_s, action)
    collisions: list[tuple[float, str, TruePose | None]] = field(default_factory=list)


class TeamScene:
    """The team's latest state, and its drawing (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
    n_uavs : int
    intrinsics : CameraIntrinsics
        The downward camera's, for the footprint.
    """

    def __init__(self, scenario: Scenario, n_uavs: int, intrinsics: CameraIntrinsics) -> None:
        self.scenario = scenario
        self.n_uavs = n_uavs
        self._rays = corner_rays(intrinsics)
        self.grid = ExplorationGrid(scenario)
        self._uavs = [_Uav() for _ in range(n_uavs)]
        self._mesh: deque[tuple[float, int, int]] = deque()
        self._explorer = np.full(self.grid.n_cells, -1, dtype=np.int64)
        self.explored_changed = False

    # ------------------------------------------------------------------ input
    def truth(self, uav: int, pose: TruePose) -> None:
        """UAV ``uav``'s true pose (in time order); the last :data:`TRUTH_HISTORY_S` are kept."""
        history = self._uavs[uav].truth
        history.append(pose)
        while history[0].t_s < pose.t_s - TRUTH_HISTORY_S:
            history.popleft()

    def estimate(self, uav: int, estimate: Estimate) -> None:
        """Its companion's latest estimate."""
        self._uavs[uav].estimate = estimate

    def action(self, uav: int, t_s: float, action: str, source: str) -> None:
        """An action its companion executed; the reflex's (``source`` 'reflex') are drawn."""
        if source == "reflex":
            self._uavs[uav].reflex = (t_s, action)

    def collision(self, uav: int, t_s: float, text: str, where: TruePose | None = None) -> None:
        """A collision of UAV ``uav`` (a truth-log event), drawn at ``where`` (default: where it was at ``t_s``)."""
        self._uavs[uav].collisions.append((t_s, text, where if where is not None else self.truth_at(uav, t_s)))

    def explored(self, uav: int, cells: Iterable[int]) -> None:
        """Cells UAV ``uav`` explored (its own; a cell keeps the first explorer's colour)."""
        ids = np.fromiter(cells, dtype=np.int64)
        ids = ids[(ids >= 0) & (ids < self.grid.n_cells)]
        new = ids[self._explorer[ids] < 0]
        if new.size:
            self._explorer[new] = uav
            self.explored_changed = True

    def delivery(self, t_s: float, sender: int, receiver: int) -> None:
        """A mesh datagram from ``sender`` delivered to ``receiver`` at ``t_s``."""
        self._mesh.append((t_s, sender, receiver))

    def truth_at(self, uav: int, t_s: float) -> TruePose | None:
        """The true pose at ``t_s``, linear in position between the two nearest samples (None: none kept)."""
        history = self._uavs[uav].truth
        if not history:
            return None
        if t_s >= history[-1].t_s:
            return history[-1]
        if t_s <= history[0].t_s:
            return history[0]
        lo, hi = 0, len(history) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if history[mid].t_s <= t_s:
                lo = mid
            else:
                hi = mid
        a, b = history[lo], history[hi]
        f = (t_s - a.t_s) / (b.t_s - a.t_s) if b.t_s > a.t_s else 0.0
        return TruePose(t_s, a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m), a.z_m + f * (b.z_m - a.z_m),
                        b.yaw_rad if f > 0.5 else a.yaw_rad, a.roll_rad, a.pitch_rad)

    def estimate_error(self, uav: int) -> dict[str, float] | None:
        """The latest estimate against the truth of its instant: ``t_s``, ``error_m`` (horizontal),
        ``error_yaw_deg``, ``sigma_x_m``, ``sigma_y_m``, ``sigma_yaw_deg``; None without both."""
        est = self._uavs[uav].estimate
        true = self.truth_at(uav, est.t_s) if est is not None else None
        if est is None or true is None:
            return None
        sigma = [math.sqrt(max(est.covariance[k][k], 0.0)) for k in range(3)]
        dyaw = math.remainder(est.yaw_rad - true.yaw_rad, math.tau)
        return {"t_s": est.t_s, "error_m": math.hypot(est.x_m - true.x_m, est.y_m - true.y_m),
                "error_yaw_deg": math.degrees(dyaw), "sigma_x_m": sigma[0], "sigma_y_m": sigma[1],
                "sigma_yaw_deg": math.degrees(sigma[2])}

    # ------------------------------------------------------------------ drawing
    def team_update(self, t_s: float) -> SceneUpdate:
        """Every UAV's body, footprint, reflex, collisions and estimate at simulated time ``t_s``."""
        entities = []
        for i, u in enumerate(self._uavs):
            true = u.truth[-1] if u.truth else None
            if true is not None:
                entities.append(self._body(i, u, true, t_s))
            if u.estimate is not None:
                entities.append(self._estimate(i, u.estimate, t_s))
        return SceneUpdate(entities=entities)

    def _body(self, i: int, u: _Uav, p: TruePose, t_s: float) -> SceneEntity:
        color = uav_color(i)
        cubes = [CubePrimitive(pose=_pose(p.x_m, p.y_m, p.z_m, p.yaw_rad), size=Vector3(x=0.3, y=0.3, z=0.08),
                               color=color)]
        arrows = [ArrowPrimitive(pose=_pose(p.x_m, p.y_m, p.z_m + 0.05, p.yaw_rad), shaft_length=0.3,
                                 shaft_diameter=0.04, head_length=0.12, head_diameter=0.1, color=color)]
        texts = [_text(p.x_m, p.y_m, p.z_m + 0.35, f"uav{i}", color)]
        lines, spheres = [], []
        corners = footprint_corners(p.x_m, p.y_m, p.z_m, p.roll_rad, p.pitch_rad, p.yaw_rad, self._rays)
        if corners is not None:
            lines.append(_line([(x, y, 0.02) for x, y in corners], uav_color(i, 0.8), LinePrimitiveLineType.LineLoop))
        if u.reflex is not None and 0.0 <= t_s - u.reflex[0] <= REFLEX_SHOW_S:
            d = 2 * SAFETY_RADIUS_M
            spheres.append(SpherePrimitive(pose=_pose(p.x_m, p.y_m, p.z_m), size=Vector3(x=d, y=d, z=d),
                                           color=Color(r=0.9, g=0.1, b=0.1, a=0.35)))
            texts.append(_text(p.x_m, p.y_m, p.z_m + 0.55, f"reflex: {u.reflex[1]}", _RED))
        for _, text, where in u.collisions:
            if where is not None:
                x, y, z, s = where.x_m, where.y_m, where.z_m, 0.25
                lines.append(_line([(x - s, y - s, z), (x + s, y + s, z), (x - s, y + s, z), (x + s, y - s, z)], _RED,
                                   LinePrimitiveLineType.LineList, thickness=4.0))
                texts.append(_text(x, y, z + 0.3, text, _RED))
        return SceneEntity(timestamp=stamp(t_s), frame_id=WORLD, id=f"uav{i}", cubes=cubes, arrows=arrows,
                           texts=texts, lines=lines, spheres=spheres)

    def _estimate(self, i: int, est: Estimate, t_s: float) -> SceneEntity:
        color = uav_color(i, 0.6)
        arrows = [ArrowPrimitive(pose=_pose(est.x_m, est.y_m, est.z_m, est.yaw_rad), shaft_length=0.3,
                                 shaft_diameter=0.03, head_length=0.12, head_diameter=0.09, color=color)]
        spheres, lines = [], []
        a, b, angle = est.ellipse_2sigma
        if math.isfinite(a):
            spheres.append(SpherePrimitive(pose=_pose(est.x_m, est.y_m, est.z_m, angle),
                                           size=Vector3(x=max(2 * a, 0.02), y=max(2 * b, 0.02), z=0.02),
                                           color=uav_color(i, 0.3)))
        true = self.truth_at(i, est.t_s)
        if true is not None:
            lines.append(_line([(est.x_m, est.y_m, est.z_m), (true.x_m, true.y_m, true.z_m)], color, thickness=1.5))
        return SceneEntity(timestamp=stamp(t_s), frame_id=WORLD, id=f"uav{i}/estimate", arrows=arrows,
                           spheres=spheres, lines=lines)

    def mesh_update(self, t_s: float) -> SceneUpdate:
        """Lines of the datagrams delivered within :data:`MESH_FADE_S` before ``t_s``, fading with age."""
        while self._mesh and self._mesh[0][0] < t_s - MESH_FADE_S:
            self._mesh.popleft()
        lines = []
        for t, sender, receiver in self._mesh:
            a, b = self.truth_at(sender, t), self.truth_at(receiver, t)
            if a is None or b is None:
                continue
            alpha = max(0.0, 1.0 - (t_s - t) / MESH_FADE_S)
            lines.append(_line([(a.x_m, a.y_m, a.z_m), (b.x_m, b.y_m, b.z_m)], uav_color(sender, alpha), thickness=3.0))
        return SceneUpdate(entities=[SceneEntity(timestamp=stamp(t_s), frame_id=WORLD, id="mesh", lines=lines)])

    def explored_update(self, t_s: float) -> SceneUpdate:
        """Every explored cell as a flat tile in its first explorer's colour (clears ``explored_changed``)."""
        self.explored_changed = False
        half = self.grid.cell_size_m / 2 * 0.9
        cubes = []
        for c in np.flatnonzero(self._explorer >= 0):
            x, y = self.grid.centers_m[c]
            cubes.append(_cube((x - half, y - half, 0.0), (x + half, y + half, 0.01),
                               uav_color(int(self._explorer[c]), 0.35)))
        return SceneUpdate(entities=[SceneEntity(timestamp=stamp(t_s), frame_id=WORLD, id="explored", cubes=cubes)])
