//! The ROS 2 messages drow reads and writes, laid out as their `.msg` files declare them (serde
//! field order is wire order, which CDR follows): what a rosbag2 holds and what goes over DDS.
//! Written here because a ROS 2 message crate would need a ROS installation to generate; the
//! layouts are those of Humble and later unless a type says otherwise.

use crate::rosbag::{LaserScan as Ros1Scan, Odometry as Ros1Odometry, Pose as Ros1Pose, RosHeader};
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// A stamp from ns since the epoch.
    pub fn from_ns(ns: u64) -> Self {
        Time { sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }
    /// Ns since the epoch (a negative second counts as 0).
    pub fn to_ns(self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + self.nanosec as u64
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    /// The ROS1 view of it (ROS 2 headers have no sequence number: `seq` is given).
    pub fn to_ros1(&self, seq: u32) -> RosHeader {
        RosHeader { seq, stamp_ns: self.stamp.to_ns(), frame_id: self.frame_id.clone() }
    }
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

impl LaserScan {
    /// The ROS1 view of it, which [`crate::rosbag::LaserScan`] turns into DROW ranges.
    pub fn to_ros1(self, seq: u32) -> Ros1Scan {
        Ros1Scan {
            header: self.header.to_ros1(seq),
            angle_min: self.angle_min,
            angle_max: self.angle_max,
            angle_increment: self.angle_increment,
            time_increment: self.time_increment,
            scan_time: self.scan_time,
            range_min: self.range_min,
            range_max: self.range_max,
            ranges: self.ranges,
            intensities: self.intensities,
        }
    }
}

/// `geometry_msgs/msg/Vector3` (and `Point`, the same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Point`.
pub type Point = Vector3;

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::yaw(0.0)
    }
}

impl Quaternion {
    /// A rotation about z.
    pub fn yaw(angle: f64) -> Self {
        Quaternion { x: 0.0, y: 0.0, z: (angle / 2.0).sin(), w: (angle / 2.0).cos() }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

impl Pose {
    /// A pose in the plane.
    pub fn planar(x: f64, y: f64, yaw: f64) -> Self {
        Pose { position: Point { x, y, z: 0.0 }, orientation: Quaternion::yaw(yaw) }
    }
}

/// A 6x6 covariance: serde derives fixed arrays up to 32 elements, so 32 + 4 (CDR lays out a
/// tuple's fields one after the other, like the 36 doubles).
pub type Covariance = ([f64; 32], [f64; 4]);

fn full(c: &Covariance) -> [f64; 36] {
    let mut out = [0.0; 36];
    out[..32].copy_from_slice(&c.0);
    out[32..].copy_from_slice(&c.1);
    out
}

/// A covariance from its 36 row-major values.
pub fn covariance(values: &[f64; 36]) -> Covariance {
    let mut a = [0.0; 32];
    a.copy_from_slice(&values[..32]);
    (a, [values[32], values[33], values[34], values[35]])
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

impl Odometry {
    /// The ROS1 view of it.
    pub fn to_ros1(self, seq: u32) -> Ros1Odometry {
        let (p, q) = (&self.pose.pose.position, &self.pose.pose.orientation);
        let (l, a) = (&self.twist.twist.linear, &self.twist.twist.angular);
        Ros1Odometry {
            header: self.header.to_ros1(seq),
            child_frame_id: self.child_frame_id,
            pose: Ros1Pose { position: [p.x, p.y, p.z], orientation: [q.x, q.y, q.z, q.w] },
            pose_covariance: full(&self.pose.covariance),
            linear: [l.x, l.y, l.z],
            angular: [a.x, a.y, a.z],
            twist_covariance: full(&self.twist.covariance),
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`, what `/tf` carries.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/PoseArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseArray {
    pub header: Header,
    pub poses: Vec<Pose>,
}

/// `vision_msgs/msg/ObjectHypothesis` (vision_msgs 4, Humble and later).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    pub hypothesis: ObjectHypothesis,
    pub pose: PoseWithCovariance,
}

/// `vision_msgs/msg/BoundingBox3D`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox3D {
    pub center: Pose,
    pub size: Vector3,
}

/// `vision_msgs/msg/Detection3D`: one detection or track, its class hypotheses and its `id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection3D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox3D,
    pub id: String,
}

/// `vision_msgs/msg/Detection3DArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection3DArray {
    pub header: Header,
    pub detections: Vec<Detection3D>,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRGBA {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// `sensor_msgs/msg/CompressedImage` (empty in drow's markers).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UVCoordinate {
    pub u: f32,
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` as Iron and later (Jazzy, Kilted) lay it out: the texture
/// and mesh-file fields that Iron added are here, so a Humble subscriber cannot read it
/// ([`HumbleMarker`] is Humble's).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub r#type: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRGBA,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRGBA>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UVCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

/// `visualization_msgs/msg/Marker` as Humble lays it out (before Iron's texture and mesh-file
/// fields). The type name is the same, so a subscriber reads whichever layout its own ROS has:
/// the bridge sends one or the other (`--marker-layout`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HumbleMarker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub r#type: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRGBA,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRGBA>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_use_embedded_materials: bool,
}

impl From<Marker> for HumbleMarker {
    /// Drops the fields Humble does not have (drow's markers leave them empty).
    fn from(m: Marker) -> Self {
        HumbleMarker {
            header: m.header,
            ns: m.ns,
            id: m.id,
            r#type: m.r#type,
            action: m.action,
            pose: m.pose,
            scale: m.scale,
            color: m.color,
            lifetime: m.lifetime,
            frame_locked: m.frame_locked,
            points: m.points,
            colors: m.colors,
            text: m.text,
            mesh_resource: m.mesh_resource,
            mesh_use_embedded_materials: m.mesh_use_embedded_materials,
        }
    }
}

/// `visualization_msgs/msg/MarkerArray` of Humble.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HumbleMarkerArray {
    pub markers: Vec<HumbleMarker>,
}

impl From<MarkerArray> for HumbleMarkerArray {
    fn from(a: MarkerArray) -> Self {
        HumbleMarkerArray { markers: a.markers.into_iter().map(HumbleMarker::from).collect() }
    }
}

/// `Marker.type` values drow uses.
pub mod marker_type {
    pub const ARROW: i32 = 0;
    pub const CYLINDER: i32 = 3;
    pub const TEXT_VIEW_FACING: i32 = 9;
}

/// `Marker.action` values drow uses.
pub mod marker_action {
    pub const ADD: i32 = 0;
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_and_covariances_round_trip() {
        let t = Time::from_ns(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec, t.to_ns()), (1_700_000_000, 123_456_789, 1_700_000_000_123_456_789));
        let values: [f64; 36] = std::array::from_fn(|i| i as f64);
        assert_eq!(full(&covariance(&values)), values);
        let q = Quaternion::yaw(std::f64::consts::FRAC_PI_2);
        assert!((q.z - q.w).abs() < 1e-12 && q.x == 0.0);
    }
}
