"""The companion's vision: camera sources, AprilTag 36h11 detection, tag world position, footprint.

Pure with respect to the simulator: nothing here imports ``sitl_harness``; the harness imports the
stream protocol (:mod:`companion.vision.stream_protocol`) and the camera geometry from here.

Pipeline per frame::

    frame = camera.read(timeout_s)                      # SimCameraSource | VideoCaptureSource
    for det in detector.detect(frame.image):            # TagDetector (cv2.aruco, SUBPIX)
        fix = tag_world_position(det, pose_at(frame.t_s), frame.intrinsics, pose_cov_xy_yaw)
    cells = footprint_cells(pose_at(frame.t_s), frame.intrinsics, grid, known_map)
"""

from companion.vision.camera import Camera, Frame, SimCameraSource, VideoCaptureSource
from companion.vision.detector import TagDetection, TagDetector, quad_center
from companion.vision.footprint import footprint_cells
from companion.vision.geometry import (
    R_BODY_CAM,
    CameraIntrinsics,
    Pose,
    camera_rotation,
    pixel_rays_world,
    project_points,
    rot_world_body,
)
from companion.vision.localise import TagFix, floor_intersection, tag_world_position

__all__ = [
    "R_BODY_CAM",
    "Camera",
    "CameraIntrinsics",
    "Frame",
    "Pose",
    "SimCameraSource",
    "TagDetection",
    "TagDetector",
    "TagFix",
    "VideoCaptureSource",
    "camera_rotation",
    "floor_intersection",
    "footprint_cells",
    "pixel_rays_world",
    "project_points",
    "quad_center",
    "rot_world_body",
    "tag_world_position",
]
