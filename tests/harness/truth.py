"""Read the harness's ground-truth MCAP log in tests."""

from __future__ import annotations

import json
import math
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

Pose = tuple[float, float, float, float, float]


def read_truth(path: Path) -> tuple[dict[int, list[Pose]], list[dict]]:
    """Poses per UAV as (t_s, x, y, z, yaw_enu_rad) in world ENU, and the /events entries."""
    poses: dict[int, list[Pose]] = {}
    events: list[dict] = []
    factory = DecoderFactory()
    decoders = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                if channel.topic == "/events":
                    events.append(json.loads(message.data))
                continue
            if not channel.topic.endswith("/pose"):
                continue
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            decoded = decoders[schema.id](message.data)
            uav = int(channel.topic.split("/")[2][3:])
            p, q = decoded.pose.position, decoded.pose.orientation
            yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            poses.setdefault(uav, []).append((message.log_time * 1e-9, p.x, p.y, p.z, yaw))
    return poses, events
