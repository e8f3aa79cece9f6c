//! DROW's file formats beyond the DROW text files: ROS1 bags ([`rosbag`]), ROS 2 bags
//! ([`rosbag2`], MCAP and sqlite3), NumPy arrays
//! ([`npy`]), training shards ([`shards`]) and the metadata inside ONNX models
//! ([`onnx_props`]), read without ONNX Runtime; and the wire protocol of Hokuyo scanners
//! ([`scip`]).

pub mod npy;
pub mod recording;
pub mod onnx_props;
pub mod rosbag;
pub mod ros2_msgs;
pub mod rosbag2;
pub mod scip;
pub mod shards;
