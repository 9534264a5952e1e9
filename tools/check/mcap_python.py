#!/usr/bin/env python3
"""Reads an MCAP file with the official Python libraries (`mcap`, `mcap-ros2-support`),
an implementation independent of ours, and prints a JSON summary: the summary's statistics,
and per topic the message count, schema name, and a few decoded values. The Rust test
`salon-io/tests/python_mcap.rs` compares it with what it wrote.

    pip install mcap mcap-ros2-support
    python3 tools/check/mcap_python.py FILE.mcap
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path):
    out = {"topics": {}}
    with open(path, "rb") as f:
        # The indexed reader seeks by the summary: chunk indexes, message indexes, CRCs.
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        stats = summary.statistics
        out["statistics"] = {
            "message_count": stats.message_count,
            "channel_count": stats.channel_count,
            "chunk_count": stats.chunk_count,
            "start": stats.message_start_time,
            "end": stats.message_end_time,
        }
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            t = out["topics"].setdefault(channel.topic, {"count": 0, "schema": schema.name, "last": None})
            t["count"] += 1
            t["last"] = describe(schema.name, decoded, message.log_time)
    json.dump(out, sys.stdout, indent=1, sort_keys=True)


def describe(name, m, log_time):
    d = {"log_time": log_time}
    if name.endswith("GridMap"):
        d["layers"] = list(m.layers)
        d["resolution"] = m.info.resolution
        d["length_x"] = m.info.length_x
        d["centre"] = [m.info.pose.position.x, m.info.pose.position.y]
        d["dims"] = [[x.label, x.size, x.stride] for x in m.data[0].layout.dim]
        d["sums"] = [float(sum(a.data)) for a in m.data]
        d["first"] = [float(a.data[0]) for a in m.data]
    elif name.endswith("OccupancyGrid"):
        d["width"], d["height"] = m.info.width, m.info.height
        d["origin"] = [m.info.origin.position.x, m.info.origin.position.y]
        d["sum"] = int(sum(m.data))
        d["unknown"] = int(sum(1 for v in m.data if v == -1))
    elif name.endswith("/Image"):
        d["size"] = [m.width, m.height, m.step]
        d["encoding"] = m.encoding
        d["sum"] = int(sum(m.data))
    elif name.endswith("PointCloud2"):
        d["points"] = m.width * m.height
        d["fields"] = [[x.name, x.offset, x.datatype] for x in m.fields]
    elif name.endswith("/Imu"):
        a = m.linear_acceleration
        d["accel"] = [a.x, a.y, a.z]
        d["stamp"] = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    elif name.endswith("/Odometry"):
        p = m.pose.pose.position
        d["position"] = [p.x, p.y, p.z]
        d["child"] = m.child_frame_id
    elif name.endswith("TFMessage"):
        d["frames"] = [[t.header.frame_id, t.child_frame_id] for t in m.transforms]
    elif name.endswith("RpShockSensors"):
        d["rear_left"] = m.rear_left
    elif name.endswith("TwistStamped"):
        d["vx"] = m.twist.linear.x
    return d


if __name__ == "__main__":
    main(sys.argv[1])
