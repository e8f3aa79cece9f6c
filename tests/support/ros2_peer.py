"""An independent ROS 2 participant for the suite: Eclipse Cyclone DDS (the `cyclonedds` package
from PyPI, the DDS of several ROS 2 distributions), with the ROS 2 message layouts declared here
from their .msg files. No ROS installation.

    python ros2_peer.py scans --topic /scan --count 40 --rate 20 --beams 60 [--odom-topic /odom | --tf]
        publishes LaserScans (ranges 1 + i/100 + b/1000 for scan i, beam b; stamp 100 s + i/rate)
        and, with --odom-topic, an Odometry at each scan's stamp (x = 0.1 i, y = -0.05 i,
        yaw 0.01 i) just before it; with --tf the same pose as the transform odom -> base_link
        on /tf (tf2_msgs/TFMessage), beside a transform of other frames that must be ignored.
    python ros2_peer.py listen --seconds 5 --pose-array /a --detections /b --markers /m [...]
        subscribes and prints one JSON line per message received: topic, frame, stamp, poses,
        detections (position, class scores, id) or markers (namespace, id, type, action, text);
        --humble-markers reads Marker in Humble's layout.

The domain is $ROS_DOMAIN_ID (0 unset), as for ROS 2 nodes.
"""
import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass

from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32
import cyclonedds.idl.annotations as annotate
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
@annotate.final
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header
    angle_min: float32
    angle_max: float32
    angle_increment: float32
    time_increment: float32
    scan_time: float32
    range_min: float32
    range_max: float32
    ranges: sequence[float32]
    intensities: sequence[float32]


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
@annotate.final
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
@annotate.final
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
@annotate.final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
@annotate.final
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
@annotate.final
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
@annotate.final
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
@annotate.final
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
@annotate.final
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
@annotate.final
class PoseArray(IdlStruct, typename="geometry_msgs::msg::dds_::PoseArray_"):
    header: Header
    poses: sequence[Pose]


@dataclass
@annotate.final
class ObjectHypothesis(IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesis_"):
    class_id: str
    score: float64


@dataclass
@annotate.final
class ObjectHypothesisWithPose(IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesisWithPose_"):
    hypothesis: ObjectHypothesis
    pose: PoseWithCovariance


@dataclass
@annotate.final
class BoundingBox3D(IdlStruct, typename="vision_msgs::msg::dds_::BoundingBox3D_"):
    center: Pose
    size: Vector3


@dataclass
@annotate.final
class Detection3D(IdlStruct, typename="vision_msgs::msg::dds_::Detection3D_"):
    header: Header
    results: sequence[ObjectHypothesisWithPose]
    bbox: BoundingBox3D
    id: str


@dataclass
@annotate.final
class Detection3DArray(IdlStruct, typename="vision_msgs::msg::dds_::Detection3DArray_"):
    header: Header
    detections: sequence[Detection3D]


@dataclass
@annotate.final
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class ColorRGBA(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    r: float32
    g: float32
    b: float32
    a: float32


@dataclass
@annotate.final
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


@dataclass
@annotate.final
class UVCoordinate(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32
    v: float32


@dataclass
@annotate.final
class MeshFile(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str
    data: sequence[uint8]


# visualization_msgs/msg/Marker as Iron and later (Jazzy) declare it.
@dataclass
@annotate.final
class Marker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header
    ns: str
    id: int32
    type: int32
    action: int32
    pose: Pose
    scale: Vector3
    color: ColorRGBA
    lifetime: Duration
    frame_locked: bool
    points: sequence[Point]
    colors: sequence[ColorRGBA]
    texture_resource: str
    texture: CompressedImage
    uv_coordinates: sequence[UVCoordinate]
    text: str
    mesh_resource: str
    mesh_file: MeshFile
    mesh_use_embedded_materials: bool


@dataclass
@annotate.final
class MarkerArray(IdlStruct, typename="visualization_msgs::msg::dds_::MarkerArray_"):
    markers: sequence[Marker]


# visualization_msgs/msg/Marker as Humble declares it (before Iron's texture and mesh-file fields).
@dataclass
@annotate.final
class HumbleMarker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header
    ns: str
    id: int32
    type: int32
    action: int32
    pose: Pose
    scale: Vector3
    color: ColorRGBA
    lifetime: Duration
    frame_locked: bool
    points: sequence[Point]
    colors: sequence[ColorRGBA]
    text: str
    mesh_resource: str
    mesh_use_embedded_materials: bool


@dataclass
@annotate.final
class HumbleMarkerArray(IdlStruct, typename="visualization_msgs::msg::dds_::MarkerArray_"):
    markers: sequence[HumbleMarker]


def dds_topic(name):
    """ROS 2's DDS name of a topic: rt/ before the name without its leading slash."""
    return "rt/" + name.lstrip("/")


def participant():
    return DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID") or 0))


def stamp(ns):
    return Time(ns // 1_000_000_000, ns % 1_000_000_000)


def yaw(a):
    return Quaternion(0.0, 0.0, math.sin(a / 2), math.cos(a / 2))


def publish_scans(args):
    dp = participant()
    scans = DataWriter(dp, Topic(dp, dds_topic(args.topic), LaserScan))
    odom = DataWriter(dp, Topic(dp, dds_topic(args.odom_topic), Odometry)) if args.odom_topic else None
    tf = DataWriter(dp, Topic(dp, dds_topic("/tf"), TFMessage)) if args.tf else None
    period = 1.0 / args.rate
    fov = 4.0
    for i in range(args.count):
        ns = 100_000_000_000 + round(i * period * 1e9)
        if tf:
            wheel = TransformStamped(Header(stamp(ns), "base_link"), "wheel", Transform(Vector3(5.0, 5.0, 0.0), yaw(1.0)))
            base = TransformStamped(Header(stamp(ns), "odom"), "base_link", Transform(Vector3(0.1 * i, -0.05 * i, 0.0), yaw(0.01 * i)))
            tf.write(TFMessage([wheel, base]))
        if odom:
            zero = [0.0] * 36
            pose = PoseWithCovariance(Pose(Point(0.1 * i, -0.05 * i, 0.0), yaw(0.01 * i)), zero)
            twist = TwistWithCovariance(Twist(Vector3(0.0, 0.0, 0.0), Vector3(0.0, 0.0, 0.0)), zero)
            odom.write(Odometry(Header(stamp(ns), "odom"), "base_link", pose, twist))
        ranges = [1.0 + i / 100 + b / 1000 for b in range(args.beams)]
        scans.write(
            LaserScan(Header(stamp(ns), "laser"), -fov / 2, fov / 2, fov / (args.beams - 1), 0.0, period, 0.05, 20.0, ranges, [])
        )
        time.sleep(period)


def pose_json(p):
    q = p.orientation
    return {"x": p.position.x, "y": p.position.y, "yaw": 2 * math.atan2(q.z, q.w)}


def listen(args):
    dp = participant()
    readers = []
    for name in args.pose_array:
        readers.append((name, "pose_array", DataReader(dp, Topic(dp, dds_topic(name), PoseArray))))
    for name in args.detections:
        readers.append((name, "detections", DataReader(dp, Topic(dp, dds_topic(name), Detection3DArray))))
    for name in args.markers:
        layout = HumbleMarkerArray if args.humble_markers else MarkerArray
        readers.append((name, "markers", DataReader(dp, Topic(dp, dds_topic(name), layout))))
    end = time.time() + args.seconds
    while time.time() < end:
        got = False
        for name, kind, reader in readers:
            for m in reader.take(N=50):
                got = True
                if kind == "markers":
                    out = {
                        "topic": name,
                        "markers": [
                            {"ns": k.ns, "id": k.id, "type": k.type, "action": k.action, "frame": k.header.frame_id,
                             "position": pose_json(k.pose), "text": k.text, "rgba": [k.color.r, k.color.g, k.color.b, k.color.a]}
                            for k in m.markers
                        ],
                    }
                    print(json.dumps(out), flush=True)
                    continue
                out = {"topic": name, "frame": m.header.frame_id, "stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec}
                if kind == "pose_array":
                    out["poses"] = [pose_json(p) for p in m.poses]
                else:
                    out["detections"] = [
                        {
                            "id": d.id,
                            "position": pose_json(d.bbox.center),
                            "scores": {r.hypothesis.class_id: r.hypothesis.score for r in d.results},
                        }
                        for d in m.detections
                    ]
                print(json.dumps(out), flush=True)
        if not got:
            time.sleep(0.01)


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("scans")
    s.add_argument("--topic", required=True)
    s.add_argument("--odom-topic")
    s.add_argument("--tf", action="store_true")
    s.add_argument("--count", type=int, default=40)
    s.add_argument("--rate", type=float, default=20.0)
    s.add_argument("--beams", type=int, default=60)
    l = sub.add_parser("listen")
    l.add_argument("--seconds", type=float, default=5.0)
    l.add_argument("--pose-array", action="append", default=[])
    l.add_argument("--detections", action="append", default=[])
    l.add_argument("--markers", action="append", default=[])
    l.add_argument("--humble-markers", action="store_true", help="read markers in Humble's layout")
    args = p.parse_args()
    publish_scans(args) if args.mode == "scans" else listen(args)


if __name__ == "__main__":
    sys.exit(main())
