"""The camera stream: frame codec, malformed input, server and client over real loopback TCP."""

from __future__ import annotations

import select
import socket
import struct
import time
import zlib

import numpy as np
import pytest

from companion.vision import CameraIntrinsics, SimCameraSource
from companion.vision.stream_protocol import (
    ENCODING_GRAY8,
    ENCODING_JPEG,
    HEADER_SIZE,
    MAGIC,
    FrameDecoder,
    encode_frame,
)
from sitl_harness.camera_stream import CameraStreamServer

INTR = CameraIntrinsics.from_hfov(64, 48, 70.0)


def image(seed: int, w: int = 64, h: int = 48) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(h, w), dtype=np.uint8)


def test_gray8_roundtrip_byte_by_byte() -> None:
    img = image(0)
    data = encode_frame(1_234_567, 42, img) + encode_frame(2_000_000, 43, image(1))
    assert len(data) == 2 * (HEADER_SIZE + 64 * 48)
    dec = FrameDecoder()
    out = []
    for k in range(len(data)):
        out += dec.feed(data[k : k + 1])
    assert [(f.timestamp_us, f.sequence) for f in out] == [(1_234_567, 42), (2_000_000, 43)]
    assert np.array_equal(out[0].image, img) and dec.malformed == 0


def test_jpeg_roundtrip() -> None:
    img = np.tile(np.linspace(0, 255, 64, dtype=np.uint8), (48, 1))
    (f,) = FrameDecoder().feed(encode_frame(5, 6, img, ENCODING_JPEG))
    assert f.encoding == ENCODING_JPEG and f.image.shape == (48, 64)
    assert np.abs(f.image.astype(int) - img).max() < 12


def _with_header(data: bytes, **patch: int) -> bytes:
    """Re-pack a frame's header with some fields changed (and a valid CRC)."""
    fields = list(struct.unpack("<4sBBHQIHHII", data[:HEADER_SIZE]))
    names = ["magic", "version", "encoding", "flags", "timestamp_us", "sequence", "width", "height", "payload_len"]
    for k, v in patch.items():
        fields[names.index(k)] = v
    head = struct.pack("<4sBBHQIHHI", *fields[:9])
    return head + struct.pack("<I", zlib.crc32(head)) + data[HEADER_SIZE:]


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        (b"garbage!" * 10, "bad magic"),
        (_with_header(encode_frame(1, 1, image(2)), version=9), "version"),
        (_with_header(encode_frame(1, 1, image(2)), encoding=7), "encoding"),
        (_with_header(encode_frame(1, 1, image(2)), width=65), "GRAY8 payload"),
        (_with_header(encode_frame(1, 1, image(2), ENCODING_JPEG)[:HEADER_SIZE] + b"\xff\xd8 not a jpeg",
                      payload_len=len(b"\xff\xd8 not a jpeg")), "JPEG"),
        (encode_frame(1, 1, image(2))[:HEADER_SIZE - 1] + b"\x00" + encode_frame(1, 1, image(2))[HEADER_SIZE:],
         "CRC"),
    ],
)
def test_malformed_frames_are_dropped_and_counted(bad: bytes, reason: str) -> None:
    good = encode_frame(7, 8, image(3))
    dec = FrameDecoder()
    out = dec.feed(bad + good)
    assert [f.sequence for f in out] == [8]  # the good frame after the bad one survives
    assert dec.malformed >= 1 and reason in dec.last_error


def test_absurd_payload_length_resynchronises() -> None:
    dec = FrameDecoder()
    bad = _with_header(encode_frame(1, 1, image(2)), payload_len=2**31)
    out = dec.feed(bad + encode_frame(9, 10, image(4)))
    assert [f.sequence for f in out] == [10] and dec.malformed == 1


def test_server_to_sim_camera_source_over_loopback() -> None:
    with CameraStreamServer("127.0.0.1", 0) as srv, SimCameraSource("127.0.0.1", srv.port, INTR) as cam:
        assert srv.port > 0 and not srv.has_clients
        assert cam.read(0.05) is None  # connects; nothing sent yet
        deadline = time.monotonic() + 2.0
        while not srv.has_clients and time.monotonic() < deadline:
            srv.poll()
        assert srv.has_clients and cam.connected
        img = image(5)
        assert srv.publish(12.5, 100, img) == 1
        f = cam.read(2.0)
        assert f is not None and f.seq == 100 and f.t_s == pytest.approx(12.5)
        assert np.array_equal(f.image, img) and f.intrinsics == INTR
        # several frames in flight: read returns the newest, the older are counted as skipped
        for k in range(3):
            srv.publish(13.0 + k, 101 + k, image(10 + k), ENCODING_GRAY8 if k else ENCODING_JPEG)
        time.sleep(0.1)
        f = cam.read(1.0)
        assert f is not None and f.seq == 103 and cam.skipped == 2
        assert cam.read(0.05) is None
        # a frame of the wrong size is dropped as malformed, the stream goes on
        srv.publish(20.0, 200, image(6, 32, 24))
        srv.publish(21.0, 201, image(7))
        time.sleep(0.1)
        f = cam.read(1.0)
        assert f is not None and f.seq == 201 and cam.malformed == 1 and "does not match" in cam.last_error


def test_client_reconnects_after_server_restart() -> None:
    with CameraStreamServer("127.0.0.1", 0) as srv:
        port = srv.port
        cam = SimCameraSource("127.0.0.1", port, INTR)
        cam.read(0.05)
        srv.poll()
        srv.publish(1.0, 1, image(1))
        assert cam.read(1.0) is not None
    assert cam.read(0.1) is None and not cam.connected
    with CameraStreamServer("127.0.0.1", port) as srv2:
        cam.read(0.1)
        deadline = time.monotonic() + 2.0
        while not srv2.has_clients and time.monotonic() < deadline:
            srv2.poll()
        srv2.publish(2.0, 2, image(2))
        f = cam.read(1.0)
        assert f is not None and f.seq == 2 and cam.connects == 2
    cam.close()


def test_garbage_from_the_wire_is_counted_not_raised() -> None:
    with socket.socket() as lst:
        lst.bind(("127.0.0.1", 0))
        lst.listen(1)
        cam = SimCameraSource("127.0.0.1", lst.getsockname()[1], INTR)
        cam.read(0.05)
        conn, _ = lst.accept()
        with conn:
            conn.sendall(b"\x00" * 100 + MAGIC + b"\x01" * 40 + encode_frame(3_000_000, 77, image(9)))
            f = cam.read(1.0)
        assert f is not None and f.seq == 77 and f.t_s == pytest.approx(3.0)
        assert cam.malformed >= 1
        cam.close()


def test_slow_client_never_blocks_the_server() -> None:
    big = image(0, 640, 480)
    with CameraStreamServer("127.0.0.1", 0) as srv, socket.create_connection(("127.0.0.1", srv.port)) as slow:
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 65536)
        deadline = time.monotonic() + 2.0
        while not srv.has_clients and time.monotonic() < deadline:
            srv.poll()
        t0 = time.monotonic()
        for k in range(60):  # 18 MB to a client that never reads
            srv.publish(k * 0.1, k, big)
            srv.poll()
        assert time.monotonic() - t0 < 2.0
        assert srv.drops > 0 and srv.published == 60 and srv.has_clients
        # the client reads what it got: whole frames, in order, never interleaved
        slow.setblocking(False)
        dec, got = FrameDecoder(), []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            srv.poll()
            try:
                data = slow.recv(1 << 20)
            except BlockingIOError:
                time.sleep(0.005)
                continue
            got += [f.sequence for f in dec.feed(data)]
            if srv.sent == len(got) and srv.n_clients and srv._clients[0].pending is None:
                break
        assert dec.malformed == 0 and got == sorted(got) and len(got) == srv.sent
        assert len(got) + srv.drops == 60


def test_poll_with_a_ready_set_reads_only_the_ready_sockets() -> None:
    with CameraStreamServer("127.0.0.1", 0) as srv, socket.create_connection(("127.0.0.1", srv.port)) as client:
        srv.poll(set())  # select found nothing readable: the waiting client is not accepted yet
        assert srv.n_clients == 0
        ready, _, _ = select.select(srv.fds(), [], [], 2.0)
        srv.poll(set(ready))
        assert srv.n_clients == 1
        client.close()
        srv.poll(set())  # its close is not read until select reports it
        assert srv.n_clients == 1
        deadline = time.monotonic() + 2.0
        while srv.n_clients and time.monotonic() < deadline:
            ready, _, _ = select.select(srv.fds(), [], [], 0.1)
            srv.poll(set(ready))
        assert srv.n_clients == 0
