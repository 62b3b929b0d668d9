"""Small helpers for the vision tests."""

from __future__ import annotations

import numpy as np

from companion.vision import Pose
from sitl_harness.camera import CameraRenderer, random_pose_seeing

__all__ = ["pose_seeing", "render"]

pose_seeing = random_pose_seeing


def render(renderer: CameraRenderer, pose: Pose, exposure: float = 1.0) -> np.ndarray:
    """The frame seen from a pose."""
    return renderer.render(pose.position_m, pose.roll_rad, pose.pitch_rad, pose.yaw_rad, exposure)
