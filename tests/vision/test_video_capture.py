"""VideoCaptureSource on a real video file (the same code path as a V4L2 device or a stream URL)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.vision import Camera, CameraIntrinsics, SimCameraSource, VideoCaptureSource


def test_reads_frames_of_a_video_file(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (160, 120))
    assert writer.isOpened(), "no MJPG writer in this OpenCV build (the opencv-python wheels have one)"
    for k in range(5):
        frame = np.full((120, 160, 3), 40 * k + 20, dtype=np.uint8)
        writer.write(frame)
    writer.release()
    intr = CameraIntrinsics.from_hfov(160, 120, 70.0)
    with VideoCaptureSource(str(path), intr) as cam:
        assert isinstance(cam, Camera)
        got = []
        while (f := cam.read(1.0)) is not None:
            got.append(f)
        assert cam.ended and got
        assert all(f.image.shape == (120, 160) and f.image.dtype == np.uint8 for f in got)
        assert [f.seq for f in got] == sorted({f.seq for f in got})
        assert got[-1].seq + 1 == 5 and abs(float(got[-1].image.mean()) - 180) < 6
        assert len(got) + cam.skipped == 5
    wrong = CameraIntrinsics.from_hfov(320, 240, 70.0)
    with VideoCaptureSource(str(path), wrong) as cam:
        assert cam.read(0.5) is None
    assert cam.malformed == 5


def test_missing_device_raises(tmp_path: Path) -> None:
    with pytest.raises(OSError, match="cannot open"):
        VideoCaptureSource(str(tmp_path / "nope.avi"), CameraIntrinsics.from_hfov(64, 48, 70.0))
    assert isinstance(SimCameraSource("127.0.0.1", 9, CameraIntrinsics.from_hfov(64, 48, 70.0)), Camera)
