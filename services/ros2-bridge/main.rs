//! `ros2-bridge`: the set's detections and tracks for ROS 2 nodes, over DDS without a ROS
//! installation (`drow_service::ros2`): each detections frame as a `geometry_msgs/PoseArray` and
//! a `vision_msgs/Detection3DArray` (class scores in the hypotheses) in the scan's frame, each
//! tracker update likewise in the odometry frame (track ids in `id`). The DDS domain is
//! `$ROS_DOMAIN_ID`.
//!
//! `ros2-bridge --prefix front` (the defaults: /drow/detections, /drow/detection_array, /drow/tracks, /drow/track_array)
//! `ros2-bridge --prefix front --tracks-prefix robot --fixed-frame map --all`
//!
//! Exits on SIGINT/SIGTERM, printing what it published.

use clap::Parser;
use drow_ipc::contract::Stage;
use drow_ipc::transport::{install_signal_handler, shutdown_requested};
use drow_service::listen::{Listener, Sources};
use drow_service::ros2::{Bridge, BridgeTopics};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "ros2-bridge", version, about = "The set's detections and tracks on ROS 2 topics (PoseArray, vision_msgs/Detection3DArray)")]
struct Args {
    /// The scanner's service prefix (drow/<prefix>/detections).
    #[arg(long, default_value = "default")]
    prefix: String,
    /// The tracker's prefix [default: the scanner's].
    #[arg(long)]
    tracks_prefix: Option<String>,
    /// The set's mode (realtime or lossless).
    #[arg(long, default_value = "realtime")]
    mode: drow_ipc::contract::Mode,
    #[command(flatten)]
    topics: BridgeTopics,
}

fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    install_signal_handler();
    let mut bridge = Bridge::open(args.topics.clone())?;
    let sources = Sources { prefix: args.prefix.clone(), tracks_prefix: args.tracks_prefix.clone().unwrap_or_else(|| args.prefix.clone()), mode: args.mode };
    let listener = Listener::start_with(&sources, &[Stage::VotingPublisher])?;
    tracing::info!(
        "drow/{}/detections -> {} + {}, drow/{}/tracks -> {} + {} (DDS domain {})",
        sources.prefix,
        args.topics.detections_topic,
        args.topics.detection_array_topic,
        sources.tracks_prefix,
        args.topics.tracks_topic,
        args.topics.track_array_topic,
        drow_service::ros2::domain_id()?
    );
    Ok(move || {
        // A publish that fails ends the bridge with that error.
        let failure = std::cell::RefCell::new(None);
        listener.pump(
            |obs| {
                if failure.borrow().is_none() {
                    *failure.borrow_mut() = bridge.publish(obs).err();
                }
            },
            || shutdown_requested() || failure.borrow().is_some(),
        );
        listener.stop()?;
        if let Some(e) = failure.into_inner() {
            return Err(e.into());
        }
        let (d, t) = bridge.published;
        drow_ipc::logging::eprint_line(&format!("ros2-bridge: published {d} detection frames, {t} track updates"));
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("ros2-bridge", || setup(args))
}
