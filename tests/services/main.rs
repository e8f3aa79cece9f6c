//! The services as separate processes over real iceoryx2 shared memory: scan-ingest replays,
//! contract refusal, rejoining after a crash, the launcher's supervision, malformed input, the
//! voting publisher's sinks, the tracker's fusion of two scanners, live Hokuyo scanners (a SCIP
//! 2.0 emulator on TCP and a pseudo-terminal), the viewer with real clients (Foxglove's client
//! library, headless Chromium, the `mcap` Python package).
//! Every test uses its own service prefix (tests run in parallel) and stays well under 10 s.

mod common;
mod consumers;
mod contract;
mod hokuyo;
mod launch;
mod malformed;
mod permissions;
mod pipeline;
mod rejoin;
mod ros2;
mod rosbag2;
mod replay;
mod sinks;
mod stages;
mod tracker;
mod viewer;
