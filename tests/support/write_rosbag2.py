#!/usr/bin/env python3
"""Writes a ROS 2 bag (rosbag2) for the test suite with the `rosbags` package, a writer
independent of the Rust reader: `sensor_msgs/msg/LaserScan` on /scan and
`nav_msgs/msg/Odometry` on /odom at the same stamps, and beside it EXPECTED.json with what was
written (ranges, stamps, poses), for the test to compare against what `scan-ingest` publishes.

    write_rosbag2.py --out DIR --storage mcap|sqlite3 [--scans 20] [--beams 360] --expected F.json
"""

import argparse
import json
import math

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], required=True)
    ap.add_argument("--scans", type=int, default=20)
    ap.add_argument("--beams", type=int, default=360)
    ap.add_argument("--expected", required=True)
    args = ap.parse_args()

    ts = get_typestore(Stores.ROS2_HUMBLE)
    LaserScan = ts.types["sensor_msgs/msg/LaserScan"]
    Odometry = ts.types["nav_msgs/msg/Odometry"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    geo = ts.types
    plugin = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3

    n = args.beams
    increment = math.radians(270.0) / (n - 1)
    expected = {"angle_min": -math.radians(135.0), "angle_increment": increment, "rate_hz": 10.0, "scans": []}
    with Writer(args.out, version=9, storage_plugin=plugin) as w:
        scan_conn = w.add_connection("/scan", LaserScan.__msgtype__, typestore=ts)
        odom_conn = w.add_connection("/odom", Odometry.__msgtype__, typestore=ts)
        for k in range(args.scans):
            stamp_ns = 1_700_000_000_000_000_000 + k * 100_000_000
            stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
            ranges = np.array([0.5 + ((i * 7 + k * 3) % 150) * 0.1 for i in range(n)], dtype=np.float32)
            ranges[k % n] = np.inf  # no return
            ranges[(k * 5 + 1) % n] = np.nan  # invalid
            scan = LaserScan(
                header=Header(stamp=stamp, frame_id="laser"),
                angle_min=np.float32(-math.radians(135.0)),
                angle_max=np.float32(math.radians(135.0)),
                angle_increment=np.float32(increment),
                time_increment=np.float32(0.0),
                scan_time=np.float32(0.1),
                range_min=np.float32(0.05),
                range_max=np.float32(25.0),
                ranges=ranges,
                intensities=np.zeros(0, dtype=np.float32),
            )
            x, y, yaw = 0.01 * k, -0.02 * k, 0.03 * k
            pose = geo["geometry_msgs/msg/Pose"](
                position=geo["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=geo["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
            )
            zero3 = geo["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            odom = Odometry(
                header=Header(stamp=stamp, frame_id="odom"),
                child_frame_id="base_link",
                pose=geo["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.arange(36, dtype=np.float64)),
                twist=geo["geometry_msgs/msg/TwistWithCovariance"](
                    twist=geo["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36, dtype=np.float64)
                ),
            )
            w.write(odom_conn, stamp_ns, ts.serialize_cdr(odom, Odometry.__msgtype__))
            w.write(scan_conn, stamp_ns, ts.serialize_cdr(scan, LaserScan.__msgtype__))
            expected["scans"].append(
                {"stamp_ns": stamp_ns, "ranges": [None if not math.isfinite(r) else float(r) for r in ranges], "pose": [x, y, yaw]}
            )
    with open(args.expected, "w") as f:
        json.dump(expected, f)


if __name__ == "__main__":
    main()
