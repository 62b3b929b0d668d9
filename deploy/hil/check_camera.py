#!/usr/bin/env python3
"""HIL check of the downward camera, with the companion's own camera sources and tag detector.

Opens the configured ``[camera]`` (``device``: cv2.VideoCapture on the board; ``sim``: the harness's
frame stream), waits for the first frame, then reads frames for ``--seconds`` and prints the frame rate,
the frame size, the detector's time per frame and the AprilTag 36h11 targets it saw. Hold a printed
target tag under the camera to see it detected. Exit status 0 and a last line ``PASS`` when frames of
the configured size arrive at ``camera.rate_hz`` or faster (and, with ``--expect-tag``, a target tag was
detected), else 1 and ``FAIL: <what>``.

    check_camera.py --config /etc/uav-search/uav0.toml --expect-tag
    check_camera.py --config deploy/config/sim-uav0.toml      # against `sitl-harness serve`
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from companion.assembly import load_scenario, target_tag_ids
from companion.config import CompanionConfig, load_config
from companion.vision import Camera, CameraIntrinsics, SimCameraSource, TagDetector, VideoCaptureSource

from _common import config_parser, exit_status, verdict


def open_camera(cfg: CompanionConfig) -> Camera:
    """The configured camera source, as the mission opens it."""
    cam = cfg.camera
    intrinsics = CameraIntrinsics.from_hfov(cam.width_px, cam.height_px, cam.hfov_deg)
    if cam.source == "sim":
        print(f"camera: the simulator's stream tcp://{cam.host}:{cam.port}, {cam.width_px}x{cam.height_px}")
        return SimCameraSource(cam.host, cam.port, intrinsics)
    print(f"camera: device {cam.device!r} through cv2.VideoCapture, {cam.width_px}x{cam.height_px}")
    return VideoCaptureSource(cam.device, intrinsics)


def check(config_path: Path, seconds: float, tag_ids: list[int] | None, expect_tag: bool) -> bool:
    """The whole check; True when it passed."""
    cfg = load_config(config_path)
    if cfg.camera.source == "none":
        print("FAIL: camera.source = none: the companion flies without a camera")
        return False
    ids = tag_ids if tag_ids else target_tag_ids(cfg, load_scenario(cfg))
    detector = TagDetector(ids)
    print(f"target tags (36h11 ids): {', '.join(map(str, ids))}")
    problems: list[str] = []
    try:
        camera = open_camera(cfg)
    except OSError as err:
        print(f"FAIL: {err}")
        return False
    with camera:
        first = camera.read(timeout_s=5.0)
        if first is None:
            print("FAIL: no frame within 5 s" + (f" ({camera.last_error})" if isinstance(camera, SimCameraSource)
                                                   and camera.last_error else ""))
            return False
        frames, seen, detect_s = 0, {}, []
        t0, last = time.monotonic(), first
        while (left := seconds - (time.monotonic() - t0)) > 0:
            frame = camera.read(timeout_s=left)
            if frame is None:
                continue
            frames += 1
            last = frame
            t = time.perf_counter()
            for det in detector.detect(frame.image):
                seen[det.tag_id] = det
            detect_s.append(time.perf_counter() - t)
        wall_s = time.monotonic() - t0
    fps = frames / wall_s
    h, w = last.image.shape
    mean = float(np.mean(last.image))
    print(f"  {frames} frames in {wall_s:.1f} s: {fps:.1f} frames/s (the companion uses {cfg.camera.rate_hz:g}); "
          f"{w}x{h}, mean grey {mean:.0f}")
    if detect_s:
        print(f"  detector: {1e3 * float(np.mean(detect_s)):.1f} ms per frame (max {1e3 * max(detect_s):.1f} ms)")
    for tag_id, det in sorted(seen.items()):
        cx, cy = det.center_px
        print(f"  tag {tag_id} detected at pixel ({cx:.0f}, {cy:.0f}), side {det.min_side_px:.0f} px")
    if not seen:
        print("  no target tag seen" + (f" ({detector.unexpected} tags of other ids)" if detector.unexpected else ""))
    if fps < 0.9 * cfg.camera.rate_hz:
        problems.append(f"{fps:.1f} frames/s < camera.rate_hz = {cfg.camera.rate_hz:g}")
    if mean < 5 or mean > 250:
        problems.append(f"the image is {'black' if mean < 5 else 'white'} (mean grey {mean:.0f}): lens cap, exposure?")
    if expect_tag and not seen:
        problems.append("no target tag detected")
    return verdict(problems)


def main(argv: list[str] | None = None) -> int:
    """Command line; exit status 0 on PASS, 1 on FAIL, 2 for a bad configuration."""
    p = config_parser(__doc__)
    p.add_argument("--seconds", type=float, default=3.0, help="measuring window, s (default 3)")
    p.add_argument("--tag-id", type=int, action="append", help="accept this 36h11 id (repeatable; "
                   "default: the configured targets)")
    p.add_argument("--expect-tag", action="store_true", help="fail unless a target tag is detected")
    args = p.parse_args(argv)
    return exit_status(lambda: check(args.config, args.seconds, args.tag_id, args.expect_tag))


if __name__ == "__main__":
    sys.exit(main())
