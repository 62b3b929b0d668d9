"""Rangers that may be reading a peer are not scored against the map (the map has no peers in it)."""

from __future__ import annotations

import math

import numpy as np

from companion.localisation import beams_on_peers, ranger_index
from companion.world import MODEL_FAN

HALF_FOV = math.radians(MODEL_FAN.fov_deg) / 2.0
LEFT, RIGHT, FORWARD = ranger_index("left"), ranger_index("right"), ranger_index("forward")


def _ranges(**by_name: float) -> np.ndarray:
    r = np.full(6, 4.0)
    for name, value in by_name.items():
        r[ranger_index(name)] = value
    return r


def test_the_seen_case_two_peers_in_the_side_fans_on_the_ground() -> None:
    """uav1 facing north between uav0 (2.76 m, 14 deg off its left axis) and uav2 (3.88 m, 8 deg off its right
    axis), all on the ground: its left and right rangers read the peers (2.61 and 3.75 m) and are set aside; the
    back ranger on the south wall is not."""
    peers = np.array([[-0.46 - 2.76 * math.cos(math.radians(14.0)), -0.33 - 2.76 * math.sin(math.radians(14.0)), 0.1],
                      [-0.46 + 3.88 * math.cos(math.radians(8.0)), -0.33 - 3.88 * math.sin(math.radians(8.0)), 0.1]])
    r = _ranges(back=2.17, left=2.61, right=3.75)
    on = beams_on_peers(r, -0.46, -0.33, math.pi / 2, 0.1, peers, HALF_FOV, 0.3, 0.3)
    assert on.tolist() == [False, False, True, True, False, False]


def test_a_beam_that_reads_past_the_peer_or_a_peer_elsewhere_is_kept() -> None:
    peer = np.array([[0.0, 2.0, 1.5]])  # 2 m ahead of a UAV facing north at 1.5 m
    assert beams_on_peers(_ranges(forward=1.9), 0.0, 0.0, math.pi / 2, 1.5, peer, HALF_FOV, 0.3, 0.3)[FORWARD]
    assert not beams_on_peers(_ranges(forward=3.0), 0.0, 0.0, math.pi / 2, 1.5, peer, HALF_FOV, 0.3, 0.3)[FORWARD]
    assert not beams_on_peers(_ranges(forward=1.9), 0.0, 0.0, math.pi / 2, 2.5, peer, HALF_FOV, 0.3, 0.3).any()
    beside = np.array([[1.2, 2.0, 1.5]])  # 31 deg off the axis: outside the fan and the margin
    assert not beams_on_peers(_ranges(forward=1.9), 0.0, 0.0, math.pi / 2, 1.5, beside, HALF_FOV, 0.3, 0.3).any()
    assert not beams_on_peers(_ranges(forward=1.9), 0.0, 0.0, math.pi / 2, 1.5, np.zeros((0, 3)), HALF_FOV, 0.3,
                              0.3).any()


class _Recorder:
    """A localiser facing north at (0, 0), 1.5 m up, converged, that records what it is fed."""

    pose = (0.0, 0.0, 1.5, math.pi / 2)
    covariance = np.diag([0.01, 0.01, 0.001])
    fed: list[np.ndarray]

    def __init__(self) -> None:
        self.fed = []

    def predict_odometry(self, *_: object, **__: object) -> None:
        pass

    def update_rangers(self, t_s: float, ranges_m: np.ndarray, roll_rad: float, pitch_rad: float) -> None:
        self.fed.append(np.array(ranges_m))


class _NoLog:
    def __getattr__(self, _: str):
        return lambda *a, **k: None


def test_the_telemetry_feeds_the_localiser_without_the_peer_and_keeps_the_raw_reading() -> None:
    from companion.link import RangerSample
    from companion.localisation import RANGER_GEOMETRY
    from companion.sensing import Telemetry

    loc = _Recorder()
    peers = np.array([[0.0, 2.0, 1.5]])  # 2 m ahead
    telemetry = Telemetry(loc, 4.0, HALF_FOV, lambda: peers)  # type: ignore[arg-type]
    r = _ranges(forward=1.85, back=3.0, down=1.5)
    samples = [RangerSample(1.0, g.sensor_id, g.orientation, float(r[i]), 4.0) for i, g in enumerate(RANGER_GEOMETRY)]
    telemetry.ingest(([], [], samples, []), _NoLog(), lambda _t: None)  # type: ignore[arg-type]
    assert np.isnan(loc.fed[0][FORWARD]) and loc.fed[0][ranger_index("back")] == 3.0
    assert telemetry.ranges[FORWARD] == 1.85  # the reflex reads it
