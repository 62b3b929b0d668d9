"""Shared helpers of the localisation tests: noise-free ranges at a true pose, a filter from flat configuration
names, a spinning hover."""

from __future__ import annotations

import math

import numpy as np

from companion.localisation import EkfConfig, RangerEkf, beam_dirs_enu
from companion.world import KnownMap
from sitl_harness.sensors import TRUTH_FAN

MAX_R = 4.0


def truth_ranges(km: KnownMap, x: float, y: float, z: float, yaw: float, roll: float = 0.0,
                 pitch: float = 0.0) -> np.ndarray:
    """Noise-free six ranges at a true pose (what the harness's rangers read, their fan included, without peers)."""
    dirs = beam_dirs_enu(roll, pitch, yaw)[0]
    return TRUTH_FAN.cast(km.raycast_batch, np.repeat([[x, y, z]], 6, axis=0), dirs, MAX_R)


def make_ekf(km: KnownMap, xy: tuple[float, float], yaw: float, z: float = 1.3, **cfg: float) -> RangerEkf:
    """A filter at (xy, yaw, z); ``cfg``: EkfConfig fields by their flat names (``reloc_window``, ...)."""
    return RangerEkf(km, xy, yaw, z, EkfConfig.from_flat(**cfg))


def hover(ekf: RangerEkf, km: KnownMap, truth: tuple[float, float, float, float], seconds: float,
          rng: np.random.Generator | None, spin_deg_s: float = 30.0, yaw_drift_rad_s: float = 0.0) -> int:
    """Hover spinning at a true position (as the benchmark flies): odometry at 30 Hz (exact increments but for
    a NED yaw drifting at ``yaw_drift_rad_s``), rangers at 10 Hz (noisy with ``rng``, exact without); returns the
    number of relocalisations."""
    tx, ty, tz, yaw0 = truth
    n = 0
    for k in range(round(seconds * 30)):
        t = k / 30.0
        tyaw = yaw0 + math.radians(spin_deg_s) * t
        ekf.predict_odometry(t, 0.0, 0.0, math.pi / 2 - tyaw + yaw_drift_rad_s * t, True)
        if k % 3 == 0:
            ranges = truth_ranges(km, tx, ty, tz, tyaw)
            if rng is not None:
                ranges[:4] = np.where(ranges[:4] < MAX_R, ranges[:4] + rng.normal(0.0, 0.01, 4), MAX_R)
            n += ekf.update_rangers(t, ranges, 0.0, 0.0).relocalised
    return n
