"""The altitude from the down ranger, for every localiser."""

from __future__ import annotations

import math

from companion.localisation.types import RangerInnovation

__all__ = ["DownRangerAltitude"]


class DownRangerAltitude:
    r"""The altitude from the down ranger over the map's surface under the estimate (both localisers use it).

    The paper takes the downward laser as exact; over the floor ``z = r_down cos(roll) cos(pitch)``, over furniture
    the map's surface height is added, which the ray cast down from the prior point gives::

        z = z_prior + (r_down - h_down) cos(roll) cos(pitch)

    A jump larger than ``jump_m`` (a surface the estimate does not place under the UAV, e.g. at a table's edge) is
    held off until it persists for ``persist`` readings. When the prior point is not free in the map (a wrong x, y
    puts it inside furniture, or z_prior is above the ceiling), h_down means nothing and z restarts from the
    column's highest surface s (floor or furniture top, cast down from just under the ceiling; the floor inside a
    pillar): ``z = s + r_down cos(roll) cos(pitch)``. Without that, h_down = 0 made z climb by r_down every reading.

    Parameters
    ----------
    known_map : KnownMap
    ranger_max_m : float
        A reading at or beyond it is no altitude.
    jump_m : float
    persist : int
    z_m : float
        The first guess (the first reading replaces it).

    Attributes
    ----------
    z_m : float
        The altitude, m.
    initialised : bool
        A reading has set z (until then any jump is taken).
    """

    def __init__(self, known_map: object, ranger_max_m: float, jump_m: float, persist: int, z_m: float = 0.0) -> None:
        self.known_map = known_map
        self.ranger_max_m = ranger_max_m
        self.jump_m, self.persist = jump_m, persist
        self.z_m, self.jumps, self.initialised = float(z_m), 0, False

    def update(self, x_m: float, y_m: float, meas: float, pred: float, roll_rad: float, pitch_rad: float
               ) -> RangerInnovation:
        """Fuse one down reading ``meas`` (m) with the map's prediction ``pred`` (m) cast from (x_m, y_m, z_m)."""
        if not math.isfinite(meas) or meas >= self.ranger_max_m - 1e-6:
            return RangerInnovation("down", meas, pred, math.nan, math.nan, math.nan, "not_used")
        vertical = math.cos(roll_rad) * math.cos(pitch_rad)
        km = self.known_map
        if not (math.isfinite(pred) and pred > 0.0) or not km.point_free(x_m, y_m, self.z_m):
            probe_m = km.upper_m[2] - 0.5 * km.voxel_m
            surface_m = 0.0
            if km.point_free(x_m, y_m, probe_m):
                surface_m = max(0.0, probe_m - km.raycast((x_m, y_m, probe_m), (0.0, 0.0, -1.0), probe_m + 1.0))
            self.z_m, self.jumps, self.initialised = surface_m + meas * vertical, 0, True
            return RangerInnovation("down", meas, pred, math.nan, 0.0, 0.0, "altitude")
        dz = (meas - pred) * vertical
        if self.initialised and abs(dz) > self.jump_m and self.jumps + 1 < self.persist:
            self.jumps += 1
            return RangerInnovation("down", meas, pred, meas - pred, 0.0, math.inf, "gated")
        self.jumps, self.initialised = 0, True
        self.z_m += dz
        return RangerInnovation("down", meas, pred, meas - pred, 0.0, 0.0, "altitude")
