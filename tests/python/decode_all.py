"""Decodes every message of the given MCAP logs with the official tooling (the `mcap`
package and `mcap-ros2-support`) and checks what each must hold. Prints per-topic counts
as JSON; exits non-zero on the first message that does not decode or check out."""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

VELODYNE_FIELDS = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("ring", 16, 4), ("time", 18, 7)]


def check_cloud(msg):
    fields = [(f.name, f.offset, f.datatype) for f in msg.fields]
    assert fields == VELODYNE_FIELDS, fields
    assert msg.point_step == 22 and msg.height == 1, (msg.point_step, msg.height)
    assert len(msg.data) == msg.width * msg.point_step == msg.row_step
    for k in range(0, msg.width, max(1, msg.width // 50)):
        x, y, z, intensity, ring, t = struct.unpack_from("<ffffHf", bytes(msg.data), k * 22)
        assert 0 <= ring < 32 and 0.0 <= t < 0.2 and 0.0 <= intensity <= 255.0, (ring, t, intensity)
        assert 0.99 <= (x * x + y * y + z * z) ** 0.5 <= 100.5


def main(paths):
    counts = {}
    factory = DecoderFactory()
    decoders = {}
    for path in paths:
        with open(path, "rb") as f:
            reader = make_reader(f)
            assert reader.get_header().profile == "ros2"
            for schema, channel, message in reader.iter_messages():
                if channel.message_encoding == "cdr":
                    if schema.id not in decoders:
                        decoders[schema.id] = factory.decoder_for("cdr", schema)
                    msg = decoders[schema.id](message.data)
                    if schema.name == "sensor_msgs/msg/PointCloud2":
                        check_cloud(msg)
                        assert msg.header.frame_id in ("velodyne_left", "velodyne_right")
                    elif schema.name == "tf2_msgs/msg/TFMessage":
                        for t in msg.transforms:
                            q = t.transform.rotation
                            assert abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0) < 1e-9
                    elif schema.name == "nav_msgs/msg/Odometry":
                        assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
                        assert len(msg.pose.covariance) == 36
                    else:
                        raise AssertionError("unexpected schema " + schema.name)
                    assert "offered_qos_profiles" in channel.metadata
                elif channel.message_encoding == "json":
                    assert schema.encoding == "jsonschema"
                    doc = json.loads(message.data)
                    assert doc["schema"].startswith("medirl-sim/ground_truth/")
                else:
                    raise AssertionError("unexpected encoding " + channel.message_encoding)
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    print(json.dumps(counts, sort_keys=True))


if __name__ == "__main__":
    main(sys.argv[1:])
