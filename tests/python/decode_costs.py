"""Decodes every message of a `medirl infer --log` MCAP with the official tooling (`mcap`,
`mcap-ros2-support`, `mcap-protobuf-support`) and checks what each must hold. Prints one
JSON object: per map (by stamp) the foxglove.Grid, the nav_msgs/OccupancyGrid and the /tf
as decoded, the per-topic counts and the metadata records; exits non-zero on the first
message that does not decode or check out."""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

FLOAT32 = 7  # foxglove.PackedElementField.NumericType


def ns(sec, nanos):
    return sec * 1_000_000_000 + nanos


def xyz(v):
    return [v.x, v.y, v.z]


def xyzw(q):
    return [q.x, q.y, q.z, q.w]


def grid(msg, message):
    assert [(f.name, f.offset, f.type) for f in msg.fields] == [("cost", 0, FLOAT32)], msg.fields
    assert msg.cell_stride == 4 and msg.row_stride == 4 * msg.column_count
    assert len(msg.data) % msg.row_stride == 0
    rows = len(msg.data) // msg.row_stride
    cost = list(struct.unpack("<%df" % (rows * msg.column_count), msg.data))
    assert all(c >= 0.0 for c in cost), "negative or NaN cost"
    return ns(msg.timestamp.seconds, msg.timestamp.nanos), {
        "frame_id": msg.frame_id,
        "log_time": message.log_time,
        "columns": msg.column_count,
        "rows": rows,
        "cell_size": [msg.cell_size.x, msg.cell_size.y],
        "position": xyz(msg.pose.position),
        "orientation": xyzw(msg.pose.orientation),
        "cost": cost,
    }


def occupancy(msg, message):
    info = msg.info
    data = [v - 256 if v > 127 else v for v in msg.data]
    assert len(data) == info.width * info.height
    assert all(0 <= v <= 100 for v in data), "a cell outside 0-100"
    stamp = ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert ns(info.map_load_time.sec, info.map_load_time.nanosec) == stamp
    return stamp, {
        "frame_id": msg.header.frame_id,
        "log_time": message.log_time,
        "width": info.width,
        "height": info.height,
        "resolution": info.resolution,
        "position": xyz(info.origin.position),
        "orientation": xyzw(info.origin.orientation),
        "data": data,
    }


def transform(msg, message):
    assert len(msg.transforms) == 1
    t = msg.transforms[0]
    q = t.transform.rotation
    assert abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0) < 1e-9
    return ns(t.header.stamp.sec, t.header.stamp.nanosec), {
        "parent": t.header.frame_id,
        "child": t.child_frame_id,
        "log_time": message.log_time,
        "translation": xyz(t.transform.translation),
        "rotation": xyzw(q),
    }


EXPECTED = {
    "/medirl/cost": ("foxglove.Grid", "protobuf", "protobuf", "grid", grid),
    "/medirl/cost_grid": ("nav_msgs/msg/OccupancyGrid", "ros2msg", "cdr", "occupancy", occupancy),
    "/tf": ("tf2_msgs/msg/TFMessage", "ros2msg", "cdr", "tf", transform),
}


def main(path):
    maps, counts = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoders(), Ros2Decoders()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, msg in reader.iter_decoded_messages():
            name, schema_encoding, encoding, key, read = EXPECTED[channel.topic]
            assert (schema.name, schema.encoding, channel.message_encoding) == (
                name,
                schema_encoding,
                encoding,
            ), (channel.topic, schema.name, schema.encoding, channel.message_encoding)
            if encoding == "cdr":
                assert "offered_qos_profiles" in channel.metadata
            stamp, decoded = read(msg, message)
            entry = maps.setdefault(stamp, {"stamp_ns": stamp})
            assert key not in entry, "two %s messages at %d" % (key, stamp)
            entry[key] = decoded
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    print(
        json.dumps(
            {
                "counts": counts,
                "maps": [maps[t] for t in sorted(maps)],
                "metadata": metadata,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
