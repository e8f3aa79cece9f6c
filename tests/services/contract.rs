//! A peer of another contract version is refused with both versions named.

use crate::common::*;
use drow_ipc::contract::{FrameHeader, Mode, Scans, Stage, TensorShape, CONTRACT_ATTRIBUTE, CONTRACT_VERSION, MODE_ATTRIBUTE};
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use iceoryx2::prelude::*;
use std::time::Duration;

#[test]
fn a_subscriber_of_another_version_is_refused_naming_both_versions() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("v.bag");
    write_scan_bag(&bag, &[8; 10]);
    let prefix = unique_prefix("version");
    let mut ingest = spawn_ingest(&["--prefix", &prefix, "--kind", "bag", "--path", bag.to_str().unwrap(), "--topic", "/scan", "--loop"]);
    // The running publisher (another process) owns the service: wait for its frames.
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    assert!(next_frame(&mut input, Duration::from_secs(5)).is_some(), "scan-ingest publishes");

    let future = TransportOptions { contract_version: CONTRACT_VERSION + 1, ..Default::default() };
    let node = StageNode::new(Stage::CutoutBuilder, &prefix, future).unwrap();
    let e = node.input::<Scans>().err().expect("refused").to_string();
    assert!(e.contains(&format!("drow/{prefix}/scans")), "{e}");
    assert!(e.contains(&format!("version {CONTRACT_VERSION}")) && e.contains(&format!("version {}", CONTRACT_VERSION + 1)), "{e}");
    let e = node.output::<Scans>(8).err().expect("refused").to_string();
    assert!(e.contains("contract"), "{e}");

    signal(ingest.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut ingest, Duration::from_secs(3)).expect("stops on SIGTERM").success());
}

#[test]
fn a_header_of_another_version_is_refused_on_receipt() {
    // A publisher that announces our version but writes another one into its headers (a broken
    // or foreign implementation) — built with raw iceoryx2.
    let prefix = unique_prefix("header");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name: ServiceName = format!("drow/{prefix}/scans").as_str().try_into().unwrap();
    let verifier = AttributeVerifier::new()
        .require(&CONTRACT_ATTRIBUTE.try_into().unwrap(), &CONTRACT_VERSION.to_string().as_str().try_into().unwrap())
        .unwrap()
        .require(&MODE_ATTRIBUTE.try_into().unwrap(), &"realtime".try_into().unwrap())
        .unwrap();
    let service = node
        .service_builder(&name)
        .publish_subscribe::<[f32]>()
        .user_header::<FrameHeader>()
        .open_with_attributes(&verifier)
        .unwrap();
    let publisher = service.publisher_builder().initial_max_slice_len(4).create().unwrap();
    let mut sample = publisher.loan_slice(4).unwrap();
    let h = sample.user_header_mut();
    h.contract_version = 41;
    h.shape = TensorShape::scan(4);
    sample.send().unwrap();
    assert!(matches!(input.next(Duration::from_secs(1)).unwrap(), Next::Timeout), "dropped, and the input runs on");
    assert_eq!(input.stats().malformed, 1);
    assert_eq!(input.stats().received, 0, "never trusted");
    // An oversized payload (more elements than its shape says) likewise.
    let mut sample = publisher.loan_slice(4).unwrap();
    let h = sample.user_header_mut();
    h.shape = TensorShape::scan(3);
    sample.send().unwrap();
    assert!(matches!(input.next(Duration::from_secs(1)).unwrap(), Next::Timeout));
    assert_eq!((input.stats().malformed, input.stats().received), (2, 0));
}
