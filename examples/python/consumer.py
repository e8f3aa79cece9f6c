#!/usr/bin/env python3
"""Subscribe to the DROW tracks (or detections) of a running service set and print them.

    .venv/bin/python examples/python/consumer.py --prefix demo-1234 [--topic tracks|detections] [--all] [--count N]

Needs only the iceoryx2 Python bindings (PyPI `iceoryx2==0.10.0`). The ctypes structures below
mirror the `#[repr(C)]` header and records of `drow_ipc::contract` (contract version 2); their sizes
are checked at start, and the service's `drow.contract` attribute is required, so a consumer of
another contract version is refused instead of misreading memory. See docs/services.md.
"""

import argparse
import ctypes
import sys

import iceoryx2 as iox2

CONTRACT_VERSION = 2
END_OF_STREAM = 1 << 0
STAGES = ("scan-ingest", "cutout-builder", "inference-worker", "voting-publisher", "tracker")
VOTING, TRACKER = 3, 4
TRACK_CONFIRMED = 1
DETECTION_ABOVE_THRESHOLD = 1 << 0
CLASSES = ("background", "wheelchair", "walker", "person")


class FrameId(ctypes.Structure):
    _fields_ = [("bytes", ctypes.c_uint8 * 32)]

    def text(self) -> str:
        raw = bytes(self.bytes)
        return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


class SensorGeometry(ctypes.Structure):
    _fields_ = [
        ("n_beams", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("fov_rad", ctypes.c_double),
        ("angle_min", ctypes.c_double),
        ("angle_increment", ctypes.c_double),
        ("rate_hz", ctypes.c_double),
        ("range_max", ctypes.c_double),
    ]


class Odometry(ctypes.Structure):
    _fields_ = [
        ("x", ctypes.c_double),
        ("y", ctypes.c_double),
        ("phi", ctypes.c_double),
        ("valid", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]


class TensorShape(ctypes.Structure):
    _fields_ = [("dims", ctypes.c_uint32 * 4), ("rank", ctypes.c_uint32), ("reserved", ctypes.c_uint32)]


class StageRecord(ctypes.Structure):
    _fields_ = [("received_ns", ctypes.c_uint64), ("published_ns", ctypes.c_uint64), ("dropped", ctypes.c_uint64)]


class FrameHeader(ctypes.Structure):
    """`drow_ipc::contract::FrameHeader`, the user header of every sample."""

    _fields_ = [
        ("contract_version", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("stream_id", ctypes.c_uint64),
        ("frame", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("frame_id", FrameId),
        ("sensor", SensorGeometry),
        ("odom", Odometry),
        ("shape", TensorShape),
        ("stages", StageRecord * len(STAGES)),
    ]

    @staticmethod
    def type_name() -> str:
        return "drow::FrameHeader"


class DetectionRecord(ctypes.Structure):
    """`drow_ipc::contract::DetectionRecord`: DROW x/y (x right, y forward), ROS x/y (x forward, y left)."""

    _fields_ = [
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("x_ros", ctypes.c_float),
        ("y_ros", ctypes.c_float),
        ("probs", ctypes.c_float * 4),
        ("confidence", ctypes.c_float),
        ("votes", ctypes.c_uint32),
        ("class_", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "drow::DetectionRecord"


class TrackedObject(ctypes.Structure):
    """`drow_ipc::contract::TrackedObject`: a track in the odometry frame and the sensor frame (ROS)."""

    _fields_ = [
        ("id", ctypes.c_uint64),
        ("state", ctypes.c_uint32),
        ("class_", ctypes.c_uint32),
        ("x_odom", ctypes.c_double),
        ("y_odom", ctypes.c_double),
        ("vx_odom", ctypes.c_float),
        ("vy_odom", ctypes.c_float),
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("vx", ctypes.c_float),
        ("vy", ctypes.c_float),
        ("position_covariance", ctypes.c_float * 4),
        ("velocity_covariance", ctypes.c_float * 4),
        ("probs", ctypes.c_float * 4),
        ("score", ctypes.c_float),
        ("age_s", ctypes.c_float),
        ("hits", ctypes.c_uint32),
        ("coast_s", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "drow::TrackedObject"


def check_layout() -> None:
    expected = {SensorGeometry: 48, Odometry: 32, TensorShape: 24, StageRecord: 24, FrameHeader: 296, DetectionRecord: 48, TrackedObject: 120}
    for t, size in expected.items():
        if ctypes.sizeof(t) != size:
            sys.exit(f"consumer.py: {t.__name__} is {ctypes.sizeof(t)} bytes, the contract says {size}")


def open_topic(node, prefix: str, mode: str, topic: str, record):
    name = iox2.ServiceName.new(f"drow/{prefix}/{topic}")
    verifier = (
        iox2.AttributeVerifier.new()
        .require(iox2.AttributeKey.new("drow.contract"), iox2.AttributeValue.new(str(CONTRACT_VERSION)))
        .require(iox2.AttributeKey.new("drow.mode"), iox2.AttributeValue.new(mode))
    )
    return (
        node.service_builder(name)
        .publish_subscribe(iox2.Slice[record])
        .user_header(FrameHeader)
        .open_with_attributes(verifier)
    )


def describe(h: FrameHeader, items, k: int, args) -> str:
    """One printed line per sample: its detections above the model's thresholds, or its confirmed tracks (--all: every one)."""
    if args.topic == "detections":
        e2e_ms = (h.stages[VOTING].published_ns - h.stages[0].received_ns) * 1e-6
        dets = [items[i] for i in range(k)]
        shown = [
            f"{CLASSES[d.class_]} ({d.x_ros:+.2f}, {d.y_ros:+.2f}) {d.confidence:.2f}"
            for d in dets
            if args.all or d.flags & DETECTION_ABOVE_THRESHOLD
        ]
        return f"frame {h.frame} seq {h.seq} [{h.frame_id.text()}] {k} detections, {e2e_ms:.1f} ms: {'; '.join(shown[:5])}"
    e2e_ms = (h.stages[TRACKER].published_ns - h.stages[0].received_ns) * 1e-6
    shown = []
    for t in (items[i] for i in range(k)):
        if t.state == TRACK_CONFIRMED or args.all:
            state = "" if t.state == TRACK_CONFIRMED else " (tentative)"
            shown.append(
                f"#{t.id} {CLASSES[t.class_]}{state} odom ({t.x_odom:+.2f}, {t.y_odom:+.2f}) v ({t.vx_odom:+.2f}, {t.vy_odom:+.2f}) m/s score {t.score:.2f}"
            )
    return f"update {h.frame} seq {h.seq} [{h.frame_id.text()}] {k} tracks, {e2e_ms:.1f} ms: {'; '.join(shown)}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", default="default", help="service prefix of the running set")
    parser.add_argument("--mode", default="realtime", choices=["realtime", "lossless"])
    parser.add_argument("--topic", default="tracks", choices=["tracks", "detections"], help="the tracker's tracks or the voting publisher's detections")
    parser.add_argument("--all", action="store_true", help="print the tentative tracks too, or every detection (not only those above the model's thresholds)")
    parser.add_argument("--count", type=int, default=0, help="exit after this many frames (0: run until Ctrl-C)")
    parser.add_argument("--timeout", type=float, default=30.0, help="give up if the service does not appear within this many seconds")
    args = parser.parse_args()
    check_layout()
    record = TrackedObject if args.topic == "tracks" else DetectionRecord
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    waited = 0.0
    while True:
        try:
            service = open_topic(node, args.prefix, args.mode, args.topic, record)
            break
        except Exception as e:  # the set may not be up yet
            if waited >= args.timeout:
                sys.exit(f"consumer.py: cannot open drow/{args.prefix}/{args.topic}: {e}")
            node.wait(iox2.Duration.from_millis(100))
            waited += 0.1
    subscriber = service.subscriber_builder().create()
    frames = 0
    stream = None
    while args.count == 0 or frames < args.count:
        try:
            node.wait(iox2.Duration.from_millis(10))
        except iox2.NodeWaitFailure:
            break  # SIGINT/SIGTERM
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            h = sample.user_header().contents
            if h.contract_version != CONTRACT_VERSION:
                sys.exit(f"consumer.py: header of contract version {h.contract_version}, this consumer reads {CONTRACT_VERSION}")
            if h.flags & END_OF_STREAM:
                print(f"end of stream after {h.frame} frames", flush=True)
                continue
            items = sample.payload()
            # The header's shape [K] is the contract's count. (The 0.10 bindings report a slice
            # sent from Rust with its length in bytes, so `items.len()` is only cross-checked.)
            k = h.shape.dims[0] if h.shape.rank == 1 else 0
            if items.len() not in (k, k * ctypes.sizeof(record)):
                sys.exit(f"consumer.py: frame {h.frame}: payload of {items.len()} does not match its shape [{k}]")
            if stream is not None and h.stream_id != stream:
                print(f"new stream {h.stream_id:x} (the publisher restarted)", flush=True)
            stream = h.stream_id
            print(describe(h, items, k, args), flush=True)
            frames += 1
            if args.count and frames >= args.count:
                break
    return 0


if __name__ == "__main__":
    sys.exit(main())
