//! Transport helpers every stage uses: iceoryx2 services of the [`crate::contract`] with the
//! right QoS, sleeping waits, drop accounting, dead-peer cleanup and signal handling.
//!
//! A stage is a few lines around these types:
//!
//! ```no_run
//! use drow_ipc::contract::{Cutouts, Scans, Stage, TensorShape};
//! use drow_ipc::transport::{Next, StageNode, TransportOptions};
//! use std::time::Duration;
//!
//! # fn main() -> drow_core::Result<()> {
//! let node = StageNode::new(Stage::CutoutBuilder, "front", TransportOptions::default())?;
//! let mut scans = node.input::<Scans>()?;
//! let mut cutouts = node.output::<Cutouts>(450 * 48)?;
//! loop {
//!     match scans.next(Duration::from_millis(100))? {
//!         Next::Frame(frame) => {
//!             let mut header = frame.forward(); // copies the header, stamps "received"
//!             let n = frame.payload().len();
//!             header.shape = TensorShape::cutouts(n, 1, 48);
//!             cutouts.publish(&header, n * 48, |out| out.fill(0.0 /* compute into shared memory */))?;
//!         }
//!         Next::EndOfStream(header) => {
//!             cutouts.end_of_stream(&header)?;
//!             break;
//!         }
//!         Next::Timeout => continue,
//!         Next::Shutdown => break,
//!     }
//! }
//! # Ok(())
//! # }
//! ```
//!
//! **Real-time mode** ([`Mode::Realtime`]): services overflow safely and stage subscribers hold one
//! sample, so a stage slower than the sensor always gets the newest frame; the frames it never
//! saw show up as gaps in `frame` and are counted ([`InputStats::dropped`]) and forwarded in the
//! header ([`crate::contract::StageRecord::dropped`]). Nothing queues up without bound.
//!
//! **Lossless mode** ([`Mode::Lossless`]): services never overflow; a publisher first waits for
//! `min_subscribers` subscribers and then blocks in `send` until every subscriber has room
//! (iceoryx2 `BackpressureStrategy::RetryUntilDelivered`), so the source runs at the pace of the
//! slowest stage and a replay gives exactly the offline detector's results. A subscriber that
//! stays full for `stall_timeout` (a dead process) is skipped and dead nodes are cleaned up.
//! iceoryx2 only blocks for a subscriber that has *attached* to the publisher (done inside its
//! receive call), so subscribers must be polling ([`Input::next`]) when a lossless stream starts:
//! the publisher pauses briefly whenever new subscribers appear to let them attach.
//!
//! **Waiting.** Each publish-subscribe service has an event service of the same name; publishers
//! notify it after each send and [`Input::next`] sleeps on its listener, so there is no busy
//! spinning (see the `transport` bench for the hop latency). The low-latency wait
//! ([`TransportOptions::spin`], `--spin-us`, the launch config's `spin_us`) polls, yielding the
//! core, for a short window around the moment the next frame is due: no wake-up on the hop, for
//! about `2 * spin / period` of a core (up to 4 times that while frames come off their tick).
//!
//! **Rejoining.** A stage restarted after a crash opens the same services again; [`StageNode::new`]
//! first reclaims the resources of dead nodes, and an input that hears nothing for a second does so
//! for its service, so the others keep running. A restarted upstream starts a new stream: the
//! input counts a restart and estimates the frames lost meanwhile from the sensor rate.
//!
//! **Shutdown.** SIGINT/SIGTERM are latched ([`shutdown_requested`]); [`Input::next`] returns
//! [`Next::Shutdown`] (also when the signal interrupts its wait), publishing returns
//! [`Error::Shutdown`], within ~50 ms.

use crate::contract::{
    flags, monotonic_ns, service_name, validate_prefix, FrameHeader, Mode, Stage, TensorShape, Topic,
    CONTRACT_ATTRIBUTE, CONTRACT_VERSION, MODE_ATTRIBUTE,
};
use drow_core::error::{Error, Result};
use iceoryx2::port::BackpressureAction;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The iceoryx2 service flavour of the pipeline (inter-process, shared memory).
pub type Ipc = ipc::Service;

/// Subscriber buffer of a stage in lossless mode (lets stages overlap without losing frames).
pub const LOSSLESS_BUFFER: usize = 8;
/// Largest subscriber buffer a real-time service offers (stages use 1: latest wins).
pub const REALTIME_MAX_BUFFER: usize = 4;
/// Ports per service: replicas plus restarted processes whose dead ports await cleanup.
const MAX_PORTS: usize = 16;
/// Samples a subscriber may hold at once (a stage holds its input while publishing).
const MAX_BORROWED: usize = 4;
/// Longest single sleep inside a wait, so that signals are seen promptly.
const WAIT_SLICE: Duration = Duration::from_millis(50);
/// Silence after which an input looks for dead peers to clean up.
const IDLE_CLEANUP: Duration = Duration::from_secs(1);
/// Lossless mode: time a new subscriber gets to attach (poll in [`Input::next`], at most
/// [`WAIT_SLICE`] apart) before samples that must reach it are sent — iceoryx2 queues samples
/// for a subscriber that has not attached only until its buffer is full, and then discards
/// rather than blocks. Generous: on a loaded 2-core machine a freshly started process can go
/// unscheduled that long. Counted from when the subscriber was first seen, so a stage that
/// looks while idle ([`Output::attach_new_subscribers`]) has it behind it when frames come.
const ATTACH_GRACE: Duration = Duration::from_millis(400);
/// Frames an out-of-order sample may lag and still count as "late" rather than a new stream.
const REORDER_WINDOW: u64 = 64;

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

/// True once SIGINT or SIGTERM arrived (or [`request_shutdown`] was called). Latched: iceoryx2's
/// signal handler reports a signal only once, this keeps reporting it.
pub fn shutdown_requested() -> bool {
    if SHUTDOWN.load(Ordering::Relaxed) {
        return true;
    }
    if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
        SHUTDOWN.store(true, Ordering::Relaxed);
        return true;
    }
    false
}

/// Installs the SIGINT/SIGTERM handler now (it is otherwise installed on first use).
pub fn install_signal_handler() {
    shutdown_requested();
}

/// Asks every wait of this process to end as if a termination signal had arrived.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::Relaxed);
}

/// Sleeps `d` in short slices; false if a shutdown was requested meanwhile.
pub fn sleep_unless_shutdown(d: Duration) -> bool {
    let end = Instant::now() + d;
    loop {
        if shutdown_requested() {
            return false;
        }
        let now = Instant::now();
        if now >= end {
            return true;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}

/// How a stage talks to its neighbours.
#[derive(Clone, Debug)]
pub struct TransportOptions {
    /// QoS of the pipeline; every stage of one prefix must use the same.
    pub mode: Mode,
    /// Contract version announced and required; only tests set anything but
    /// [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// Lossless mode: subscribers a publisher waits for before its first sample.
    pub min_subscribers: usize,
    /// Lossless mode: how long a full subscriber may block a publisher before it is skipped
    /// (it is presumably dead) and dead nodes are cleaned up.
    pub stall_timeout: Duration,
    /// Subscriber buffer; default 1 (real-time, latest wins) or [`LOSSLESS_BUFFER`].
    pub buffer: Option<usize>,
    /// Low-latency wait: how long an input polls (yielding the core between polls) on either
    /// side of the moment its next frame is due, instead of sleeping on the event listener
    /// ([`Duration::ZERO`], the default: always sleep); up to 4 x `spin` while recent frames
    /// came off their tick. See [`Input::next`].
    pub spin: Duration,
}

impl Default for TransportOptions {
    fn default() -> Self {
        TransportOptions {
            mode: Mode::Realtime,
            contract_version: CONTRACT_VERSION,
            min_subscribers: 1,
            stall_timeout: Duration::from_secs(5),
            buffer: None,
            spin: Duration::ZERO,
        }
    }
}

impl TransportOptions {
    /// Defaults for a mode.
    pub fn with_mode(mode: Mode) -> Self {
        TransportOptions { mode, ..Default::default() }
    }
}

/// One stage's iceoryx2 node under a prefix: the factory of its inputs and outputs.
pub struct StageNode {
    node: Node<Ipc>,
    stage: Stage,
    prefix: String,
    options: TransportOptions,
}

/// Why a node may not be created: iceoryx2 keeps its nodes and services in `/tmp/iceoryx2` and
/// its segments in `/dev/shm`, both for the user that runs the set only, so another user's
/// process is refused (issue 25: nobody else reads the scans or injects detections).
fn node_hint() -> String {
    use std::os::unix::fs::MetadataExt;
    let me = unsafe { libc::geteuid() };
    match std::fs::metadata("/tmp/iceoryx2") {
        Ok(m) if m.uid() != me => format!(
            "/tmp/iceoryx2 belongs to uid {} and this process runs as uid {me}: a set's shared memory is only for the user that runs it",
            m.uid()
        ),
        _ => "is /dev/shm writable?".to_string(),
    }
}

impl StageNode {
    /// Creates the node (named after the stage) and reclaims what dead nodes left behind.
    pub fn new(stage: Stage, prefix: &str, options: TransportOptions) -> Result<Self> {
        validate_prefix(prefix)?;
        install_signal_handler();
        // iceoryx2 warns on stdout about routine things (no config file); our own log says what
        // matters. IOX2_LOG_LEVEL=Warn/Info/Debug brings its messages back.
        iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
        let name = NodeName::new(&format!("drow-{}", stage.name()))
            .map_err(|e| Error::Transport { service: prefix.to_string(), msg: format!("node name: {e:?}") })?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| Error::Transport { service: prefix.to_string(), msg: format!("cannot create iceoryx2 node ({e:?}); {}", node_hint()) })?;
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::info!("reclaimed the resources of {} dead iceoryx2 node(s)", cleaned.cleanups);
        }
        Ok(StageNode { node, stage, prefix: prefix.to_string(), options })
    }

    /// The stage this node stamps into headers.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The service prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The options it was created with.
    pub fn options(&self) -> &TransportOptions {
        &self.options
    }

    /// The underlying iceoryx2 node, for anything beyond the pipeline's topics.
    pub fn iceoryx2_node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// Subscribes to a topic (creating its services if this stage is first).
    pub fn input<T: Topic>(&self) -> Result<Input<T>> {
        self.input_from::<T>(&self.prefix.clone())
    }

    /// Subscribes to a topic of another prefix (the tracker fusing several scanners).
    pub fn input_from<T: Topic>(&self, prefix: &str) -> Result<Input<T>> {
        validate_prefix(prefix)?;
        let name = service_name::<T>(prefix);
        let service = self.open_pubsub::<T>(&name)?;
        let events = self.open_events(&name)?;
        let default_buffer = match self.options.mode {
            Mode::Realtime => 1,
            Mode::Lossless => LOSSLESS_BUFFER,
        };
        let subscriber = service
            .subscriber_builder()
            .buffer_size(self.options.buffer.unwrap_or(default_buffer))
            .create()
            .map_err(|e| transport_error(&name, format!("cannot create subscriber: {e:?}")))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| transport_error(&name, format!("cannot create listener: {e:?}")))?;
        Ok(Input {
            name,
            stage: self.stage,
            contract_version: self.options.contract_version,
            service,
            subscriber,
            listener,
            gaps: GapTracker::default(),
            malformed: 0,
            polled: 0,
            last_activity: Instant::now(),
            last_cleanup: Instant::now(),
            pace: Pace::new(self.options.spin),
        })
    }

    /// Creates this stage's publisher of a topic. `initial_len` is the usual payload length
    /// (elements); longer payloads still work (the segment grows by powers of two).
    pub fn output<T: Topic>(&self, initial_len: usize) -> Result<Output<T>> {
        let name = service_name::<T>(&self.prefix);
        let service = self.open_pubsub::<T>(&name)?;
        let events = self.open_events(&name)?;
        let stalls = Arc::new(AtomicU64::new(0));
        let mut builder = service
            .publisher_builder()
            .initial_max_slice_len(initial_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2);
        if self.options.mode == Mode::Lossless {
            let stall_timeout = self.options.stall_timeout;
            let stall_count = stalls.clone();
            builder = builder.backpressure_strategy(BackpressureStrategy::RetryUntilDelivered).set_backpressure_handler(
                move |info: &iceoryx2::port::BackpressureInfo| {
                    if shutdown_requested() {
                        BackpressureAction::DiscardDataAndFail
                    } else if info.elapsed_time > stall_timeout {
                        stall_count.fetch_add(1, Ordering::Relaxed);
                        BackpressureAction::DiscardData
                    } else {
                        BackpressureAction::Retry
                    }
                },
            );
        }
        let publisher = builder.create().map_err(|e| transport_error(&name, format!("cannot create publisher: {e:?}")))?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| transport_error(&name, format!("cannot create notifier: {e:?}")))?;
        Ok(Output {
            name,
            stage: self.stage,
            options: self.options.clone(),
            service,
            publisher,
            notifier,
            stalls,
            stalls_seen: 0,
            published: 0,
            attach: Attach::default(),
            yield_before_notify: false,
        })
    }

    fn verifier(&self, service: &str) -> Result<AttributeVerifier> {
        let key = |k: &str| AttributeKey::try_from(k).map_err(|e| transport_error(service, format!("attribute key: {e:?}")));
        let value = |v: &str| AttributeValue::try_from(v).map_err(|e| transport_error(service, format!("attribute value: {e:?}")));
        let (contract_key, contract_value) = (key(CONTRACT_ATTRIBUTE)?, value(&self.options.contract_version.to_string())?);
        let (mode_key, mode_value) = (key(MODE_ATTRIBUTE)?, value(self.options.mode.as_str())?);
        AttributeVerifier::new()
            .require(&contract_key, &contract_value)
            .and_then(|v| v.require(&mode_key, &mode_value))
            .map_err(|e| transport_error(service, format!("attributes: {e:?}")))
    }

    fn open_pubsub<T: Topic>(&self, name: &str) -> Result<pubsub_factory::PortFactory<Ipc, [T::Item], FrameHeader>> {
        let service_name = ServiceName::new(name).map_err(|e| transport_error(name, format!("bad service name: {e:?}")))?;
        let verifier = self.verifier(name)?;
        let lossless = self.options.mode == Mode::Lossless;
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            let result = self
                .node
                .service_builder(&service_name)
                .publish_subscribe::<[T::Item]>()
                .user_header::<FrameHeader>()
                .enable_safe_overflow(!lossless)
                .subscriber_max_buffer_size(if lossless { LOSSLESS_BUFFER } else { REALTIME_MAX_BUFFER })
                .history_size(0)
                .subscriber_max_borrowed_samples(MAX_BORROWED)
                .max_publishers(MAX_PORTS)
                .max_subscribers(MAX_PORTS)
                .max_nodes(2 * MAX_PORTS)
                .open_or_create_with_attributes(&verifier);
            match result {
                Ok(service) => return Ok(service),
                // Another process is creating or removing the service right now: try again.
                Err(PublishSubscribeOpenOrCreateError::SystemInFlux)
                | Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IsMarkedForDestruction,
                ))
                | Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::DoesNotExist,
                )) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleAttributes,
                )) => return Err(self.explain_attribute_mismatch(name, &service_name)),
                Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                )) => {
                    return Err(transport_error(
                        name,
                        "payload or header type differs from this build's contract (a peer from another build?)",
                    ))
                }
                Err(e) => return Err(transport_error(name, format!("cannot open or create: {e:?}"))),
            }
        }
    }

    fn open_events(&self, name: &str) -> Result<event_factory::PortFactory<Ipc>> {
        let service_name = ServiceName::new(name).map_err(|e| transport_error(name, format!("bad service name: {e:?}")))?;
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            match self
                .node
                .service_builder(&service_name)
                .event()
                .max_notifiers(MAX_PORTS)
                .max_listeners(MAX_PORTS)
                .max_nodes(2 * MAX_PORTS)
                .open_or_create()
            {
                Ok(events) => return Ok(events),
                Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => return Err(transport_error(name, format!("cannot open or create its event service: {e:?}"))),
            }
        }
    }

    /// Names the attribute that differs, reading the existing service's attributes.
    fn explain_attribute_mismatch(&self, name: &str, service_name: &ServiceName) -> Error {
        let details = <Ipc as iceoryx2::service::Service>::details(
            service_name,
            self.node.config(),
            MessagingPattern::PublishSubscribe,
        );
        let attr = |key: &str| -> Option<String> {
            let details = details.as_ref().ok()?.as_ref()?;
            let key = AttributeKey::try_from(key).ok()?;
            details.static_details.attributes().key_value(&key, 0).map(|v| v.to_string())
        };
        let theirs_version = attr(CONTRACT_ATTRIBUTE).unwrap_or_else(|| "(none)".to_string());
        if theirs_version != self.options.contract_version.to_string() {
            return Error::ContractMismatch {
                service: name.to_string(),
                ours: self.options.contract_version,
                theirs: theirs_version,
            };
        }
        let theirs_mode = attr(MODE_ATTRIBUTE).unwrap_or_else(|| "(none)".to_string());
        transport_error(
            name,
            format!(
                "the running pipeline uses {theirs_mode} mode but this stage was started in {} mode; start all stages of a prefix in one mode",
                self.options.mode
            ),
        )
    }
}

fn transport_error(service: &str, msg: impl Into<String>) -> Error {
    Error::Transport { service: service.to_string(), msg: msg.into() }
}

/// Refuses a header from another contract version.
pub fn check_header(service: &str, header: &FrameHeader, ours: u32) -> Result<()> {
    if header.contract_version != ours {
        return Err(Error::ContractMismatch {
            service: service.to_string(),
            ours,
            theirs: header.contract_version.to_string(),
        });
    }
    Ok(())
}

/// A stage's publisher of one topic.
pub struct Output<T: Topic> {
    name: String,
    stage: Stage,
    options: TransportOptions,
    service: pubsub_factory::PortFactory<Ipc, [T::Item], FrameHeader>,
    publisher: Publisher<Ipc, [T::Item], FrameHeader>,
    notifier: Notifier<Ipc>,
    stalls: Arc<AtomicU64>,
    stalls_seen: u64,
    published: u64,
    attach: Attach,
    /// Yield the core between sending a sample and notifying its listeners (see
    /// [`Output::yield_before_notify`]).
    yield_before_notify: bool,
}

/// Lossless mode: which subscribers have had [`ATTACH_GRACE`] to attach.
#[derive(Clone, Copy, Debug, Default)]
struct Attach {
    /// Subscribers that have had their grace.
    attached: usize,
    /// When more subscribers than `attached` were first seen (and notified).
    pending_since: Option<Instant>,
}

impl Attach {
    /// Accounts `subscribers` seen at `now`; the instant until which sending must wait for
    /// newcomers to attach, if any.
    fn observe(&mut self, subscribers: usize, now: Instant) -> Option<Instant> {
        if subscribers <= self.attached {
            // Departures lower the count, so that a restarted subscriber gets its grace too.
            self.attached = subscribers;
            self.pending_since = None;
            return None;
        }
        let since = *self.pending_since.get_or_insert(now);
        let ready = since + ATTACH_GRACE;
        if now >= ready {
            self.attached = subscribers;
            self.pending_since = None;
            return None;
        }
        Some(ready)
    }

    fn is_new(&self) -> bool {
        self.pending_since.is_none()
    }
}

impl<T: Topic> Output<T> {
    /// The service name, `drow/<prefix>/<topic>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Samples sent so far (end-of-stream markers included).
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Times a stalled (presumably dead) subscriber was skipped in lossless mode.
    pub fn stalls(&self) -> u64 {
        self.stalls.load(Ordering::Relaxed)
    }

    /// Waits until at least `n` subscribers are connected; false on timeout (`Duration::MAX`:
    /// no timeout).
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> Result<bool> {
        let end = Instant::now().checked_add(timeout);
        let mut announced = false;
        while self.subscribers() < n {
            if shutdown_requested() {
                return Err(Error::Shutdown);
            }
            if end.is_some_and(|end| Instant::now() >= end) {
                return Ok(false);
            }
            if !announced && timeout > Duration::from_secs(1) {
                tracing::info!("{}: waiting for {n} subscriber(s) (lossless mode)", self.name);
                announced = true;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(true)
    }

    /// Lossless mode, without blocking: notes subscribers that appeared since the last look and
    /// wakes them, so that their [`ATTACH_GRACE`] runs while this stage is idle rather than when
    /// its next frame is sent. Stages call it when their input is idle; a no-op in real-time
    /// mode (nothing waits for anyone there).
    pub fn attach_new_subscribers(&mut self) {
        self.look_for_new_subscribers();
    }

    /// Lossless mode: waits for `min_subscribers` subscribers and until every subscriber has
    /// had its grace to attach. [`Output::publish`] does this first; a source calls it before
    /// it reads its first scan, so that the stream's first frame does not carry the wait.
    pub fn prepare(&mut self) -> Result<()> {
        if self.options.mode != Mode::Lossless {
            return Ok(());
        }
        self.wait_for_subscribers(self.options.min_subscribers, Duration::MAX)?;
        while let Some(ready) = self.look_for_new_subscribers() {
            if !sleep_unless_shutdown(ready.saturating_duration_since(Instant::now())) {
                return Err(Error::Shutdown);
            }
        }
        Ok(())
    }

    /// The instant until which newcomers are still attaching, waking each newcomer once.
    fn look_for_new_subscribers(&mut self) -> Option<Instant> {
        if self.options.mode != Mode::Lossless {
            return None;
        }
        let was_new = self.attach.is_new();
        let ready = self.attach.observe(self.subscribers(), Instant::now());
        if ready.is_some() && was_new {
            // Wakes a subscriber sleeping on the event listener; it attaches in its receive.
            let _ = self.notifier.notify();
        }
        ready
    }

    /// Publishes one sample: loans `len` elements of shared memory (zeroed), lets `fill` write
    /// them in place, stamps the header (`contract_version`, this stage's `published_ns`) and
    /// sends. `header.shape` must describe `len` elements. Returns the number of receivers.
    pub fn publish(&mut self, header: &FrameHeader, len: usize, fill: impl FnOnce(&mut [T::Item])) -> Result<usize> {
        if !header.is_end_of_stream() && header.shape.element_count() != len {
            return Err(transport_error(
                &self.name,
                format!(
                    "frame {}: payload of {len} elements does not match its shape {:?}",
                    header.frame,
                    header.shape.dims()
                ),
            ));
        }
        self.prepare()?;
        let mut sample = self
            .publisher
            .loan_slice(len)
            .map_err(|e| transport_error(&self.name, format!("cannot loan {len} elements: {e:?}")))?;
        fill(sample.payload_mut());
        let h = sample.user_header_mut();
        *h = *header;
        h.contract_version = self.options.contract_version;
        if let Some(rec) = h.stage_mut(self.stage) {
            rec.published_ns = monotonic_ns();
        }
        let receivers = match sample.send() {
            Ok(n) => n,
            Err(_) if shutdown_requested() => return Err(Error::Shutdown),
            Err(e) => return Err(transport_error(&self.name, format!("send failed: {e:?}"))),
        };
        self.published += 1;
        if self.yield_before_notify {
            std::thread::yield_now();
        }
        // A failed wake-up only costs the listener its next timeout slice; the sample is out.
        let _ = self.notifier.notify();
        let stalls = self.stalls();
        if stalls != self.stalls_seen {
            self.stalls_seen = stalls;
            let cleaned = self.service.try_cleanup_dead_nodes();
            tracing::warn!(
                "{}: a subscriber stayed full for {:?} and was skipped; reclaimed {} dead node(s)",
                self.name,
                self.options.stall_timeout,
                cleaned.cleanups
            );
        }
        Ok(receivers)
    }

    /// Whether [`Output::publish`] yields the core between sending a sample and notifying the
    /// listeners. For a source whose subscribers poll (the low-latency wait): on few cores a
    /// subscriber polling for the sample may share the source's core, and the notification (a
    /// socket write per listener; 25-50 us on a VM after a period of idleness) would make it
    /// wait for the sample it could take at once (the hop scans -> cutouts was 60-100 us where the
    /// two shared a core, 4-5 us where they did not). Off by default: a stage behind a busy
    /// network may have compute threads on its core, and a yield would hand them the core
    /// before the notification of a subscriber that sleeps.
    pub fn yield_before_notify(&mut self, on: bool) {
        self.yield_before_notify = on;
    }

    /// Publishes a copy of `data`.
    pub fn publish_slice(&mut self, header: &FrameHeader, data: &[T::Item]) -> Result<usize> {
        self.publish(header, data.len(), |out| out.copy_from_slice(data))
    }

    /// Sends the end-of-stream marker after a stream's last frame. `header.frame` must be the
    /// number of frames of the stream (a forwarded end-of-stream header already is).
    pub fn end_of_stream(&mut self, header: &FrameHeader) -> Result<usize> {
        self.marker(header, flags::END_OF_STREAM)
    }

    /// Passes a history-only frame of a re-send ([`flags::CONTEXT`]) on as an empty marker.
    pub fn context(&mut self, header: &FrameHeader) -> Result<usize> {
        self.marker(header, flags::CONTEXT)
    }

    /// Publishes `header` with `flag` set and no payload.
    fn marker(&mut self, header: &FrameHeader, flag: u32) -> Result<usize> {
        let mut h = *header;
        h.flags |= flag;
        h.shape = TensorShape::default();
        self.publish(&h, 0, |_| {})
    }
}

/// What [`Input::next`] found.
pub enum Next<T: Topic> {
    /// A frame.
    Frame(Frame<T>),
    /// The upstream stream ended; forward the header with [`Output::end_of_stream`].
    EndOfStream(FrameHeader),
    /// Nothing arrived within the timeout.
    Timeout,
    /// SIGINT/SIGTERM: finish up and exit.
    Shutdown,
}

/// A received sample, still in shared memory.
pub struct Frame<T: Topic> {
    sample: Sample<Ipc, [T::Item], FrameHeader>,
    stage: Stage,
    received_ns: u64,
    dropped: u64,
}

impl<T: Topic> Frame<T> {
    /// The header as published.
    pub fn header(&self) -> &FrameHeader {
        self.sample.user_header()
    }

    /// The payload, in the publisher's shared memory.
    pub fn payload(&self) -> &[T::Item] {
        self.sample.payload()
    }

    /// When this process took the frame (`CLOCK_MONOTONIC` ns).
    pub fn received_ns(&self) -> u64 {
        self.received_ns
    }

    /// The header for this stage's output: a copy with this stage's `received_ns` and drop count
    /// stamped (the stage sets `shape`; [`Output::publish`] stamps `published_ns`).
    pub fn forward(&self) -> FrameHeader {
        let mut h = *self.header();
        if let Some(rec) = h.stage_mut(self.stage) {
            rec.received_ns = self.received_ns;
            rec.published_ns = 0;
            rec.dropped = self.dropped;
        }
        h
    }
}

/// Counters of an input.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InputStats {
    /// Frames received (end-of-stream markers not included).
    pub received: u64,
    /// Frames never seen: gaps in `frame` within a stream, plus the estimate of frames lost
    /// while the upstream was restarting.
    pub dropped: u64,
    /// Frames that arrived after a later one (sharded replicas); each cancels one counted drop.
    pub late: u64,
    /// Times the upstream started a new stream (a restarted publisher).
    pub restarts: u64,
    /// End-of-stream markers received.
    pub ended: u64,
    /// Frames sent again by an exactly-once source ([`FrameHeader::is_replayed`]); not in
    /// `received`, and never a drop or a late frame.
    pub replayed: u64,
    /// Samples dropped as malformed, never trusted (see [`Input::next`]).
    pub malformed: u64,
    /// With the low-latency wait ([`TransportOptions::spin`]): frames that a poll inside the
    /// window found, without a wake-up (the rest woke the listener or were waiting already);
    /// `None` without it. Few of `received` at a steady rate means the window misses: widen `spin`.
    pub polled: Option<u64>,
}

/// Drop accounting from the `(stream_id, frame)` sequence of received headers.
#[derive(Clone, Debug, Default)]
pub struct GapTracker {
    stream: Option<u64>,
    next_frame: u64,
    last_rx_ns: u64,
    stats: InputStats,
}

impl GapTracker {
    /// The counters so far.
    pub fn stats(&self) -> InputStats {
        self.stats
    }

    /// Accounts one received header (frame or end-of-stream) taken at `rx_ns`. The counters
    /// saturate: a header from a peer may carry any `frame` (e.g. `u64::MAX`).
    pub fn observe(&mut self, h: &FrameHeader, rx_ns: u64) {
        let same_stream = self.stream == Some(h.stream_id);
        let stats = &mut self.stats;
        if h.is_replayed() {
            // A re-send after a stage restarted: it fills what was lost, whoever lost it. A
            // stage that joins the stream through it (the restarted one) missed nothing.
            stats.replayed = stats.replayed.saturating_add(1);
            if !same_stream {
                self.stream = Some(h.stream_id);
                self.next_frame = h.frame;
            }
            self.last_rx_ns = rx_ns;
            self.next_frame = self.next_frame.max(h.frame.saturating_add(1));
            return;
        }
        if !same_stream {
            if self.stream.is_some() {
                stats.restarts = stats.restarts.saturating_add(1);
                // Frames the sensor produced while its publisher was down (new stream's own
                // missing first frames included).
                let outage_s = rx_ns.saturating_sub(self.last_rx_ns) as f64 * 1e-9;
                let by_time = (outage_s * h.sensor.rate_hz).round() as u64;
                stats.dropped = stats.dropped.saturating_add(by_time.saturating_sub(1).max(h.frame));
            } else {
                stats.dropped = stats.dropped.saturating_add(h.frame);
            }
            self.stream = Some(h.stream_id);
            self.next_frame = h.frame;
        }
        self.last_rx_ns = rx_ns;
        if h.is_end_of_stream() {
            // `frame` of the marker is the stream's length: trailing frames lost count too.
            stats.dropped = stats.dropped.saturating_add(h.frame.saturating_sub(self.next_frame));
            self.next_frame = self.next_frame.max(h.frame);
            stats.ended = stats.ended.saturating_add(1);
            return;
        }
        stats.received = stats.received.saturating_add(1);
        if h.frame >= self.next_frame {
            stats.dropped = stats.dropped.saturating_add(h.frame - self.next_frame);
            self.next_frame = h.frame.saturating_add(1);
        } else if self.next_frame - h.frame <= REORDER_WINDOW {
            stats.late = stats.late.saturating_add(1);
            stats.dropped = stats.dropped.saturating_sub(1);
        } else {
            // Far behind within the same stream: the publisher rewound; follow it.
            self.next_frame = h.frame + 1;
        }
    }
}

/// A stage's subscriber of one topic.
pub struct Input<T: Topic> {
    name: String,
    stage: Stage,
    contract_version: u32,
    service: pubsub_factory::PortFactory<Ipc, [T::Item], FrameHeader>,
    subscriber: Subscriber<Ipc, [T::Item], FrameHeader>,
    listener: Listener<Ipc>,
    gaps: GapTracker,
    /// Samples dropped as malformed (another contract version in the header, a payload that
    /// contradicts its shape).
    malformed: u64,
    /// Frames found by a poll of the low-latency window.
    polled: u64,
    last_activity: Instant,
    last_cleanup: Instant,
    pace: Pace,
}

/// When the next frame of an input is due, for the low-latency wait: frames of a sensor stream
/// come periodically, so the input sleeps until shortly before the next one is due and polls
/// through a window around it. Waking from the listener costs a scheduler round trip (tens of
/// us idle, milliseconds on a loaded machine); a polling thread is already running when the
/// sample lands. A frame outside the window still wakes the listener.
///
/// The due time comes from a robust line fit of the last [`FIT_FRAMES`] arrival times against
/// their frame numbers (Theil-Sen: the median of the pairwise slopes is the period, the median
/// of the residuals the phase): a sensor ticks on its own clock, so a frame that came late (a
/// busy upstream stage, a slow inference, the first frame of a set that is starting) moves
/// neither, and frames lost upstream (a gap in the frame numbers) skip whole periods. (The
/// interval smoothed by 1/8, the first version, took 50 frames to find the ticks again after
/// a stream began with a burst of six.) The window is `spin` either side at its narrowest and
/// widens to cover the largest arrival error of the last [`ERROR_FRAMES`] frames, up to
/// [`WIDEST_WINDOW`] x `spin` and a quarter of the period: an input behind an inference whose time varies by
/// milliseconds would miss a fixed 1 ms window on many frames, and a steady one pays only for
/// `spin`. (A peak that decayed by 1/16 a frame, tried first, shrank between the rare extreme
/// frames and missed 1 in 10 of a stream 0-3 ms late.)
#[derive(Clone, Debug)]
struct Pace {
    /// The narrowest half-width of the window; zero turns the low-latency wait off.
    spin: Duration,
    /// The latest arrivals and their frame numbers, oldest first.
    recent: VecDeque<(Instant, u64)>,
    /// When the frame after the last one is due, by the fit; `None` until two frames (one after
    /// a restarted upstream, whose rate is assumed unchanged).
    due: Option<Instant>,
    /// `recent` changed since the fit, which is made when the input next waits, off the path
    /// of a frame.
    stale: bool,
    /// The period of the last fit.
    period: Option<Duration>,
    /// |arrival - due| of the last frames (at most [`ERROR_FRAMES`], each capped at the widest
    /// window).
    errors: VecDeque<Duration>,
    /// The window around the current due time passed without a frame: sleep until one comes.
    missed: bool,
}

/// Arrivals the fit of [`Pace`] goes by: a single late frame is one of them, so it moves
/// neither period nor phase, and a changed rate is followed within half as many frames.
const FIT_FRAMES: usize = 8;

/// Frames whose arrival error the window covers.
const ERROR_FRAMES: usize = 32;

/// How far the low-latency window may widen, in multiples of `spin` (so it costs at most
/// `2 * WIDEST_WINDOW * spin / period` of a core).
const WIDEST_WINDOW: u32 = 4;

/// Frames lost upstream beyond which the input starts its estimate of the phase afresh.
const RESYNC_GAP: u64 = 16;

/// The middle of `values` (the upper one of an even count), which it sorts.
fn median(values: &mut [f64]) -> f64 {
    values.sort_unstable_by(f64::total_cmp);
    values[values.len() / 2]
}

impl Pace {
    fn new(spin: Duration) -> Self {
        Pace {
            spin,
            recent: VecDeque::with_capacity(FIT_FRAMES),
            due: None,
            stale: false,
            period: None,
            errors: VecDeque::with_capacity(ERROR_FRAMES),
            missed: false,
        }
    }

    /// Fits the period and phase to `recent` if it changed (Theil-Sen, see [`Pace`]).
    fn refit(&mut self) {
        if !std::mem::take(&mut self.stale) {
            return;
        }
        self.due = None;
        let (Some(&(t0, f0)), Some(&(_, last))) = (self.recent.front(), self.recent.back()) else { return };
        let point = |&(t, f): &(Instant, u64)| ((f - f0) as f64, (t - t0).as_secs_f64());
        let mut slopes = [0f64; FIT_FRAMES * (FIT_FRAMES - 1) / 2];
        let mut n = 0;
        for (i, a) in self.recent.iter().map(point).enumerate() {
            for b in self.recent.iter().skip(i + 1).map(point) {
                slopes[n] = (b.1 - a.1) / (b.0 - a.0);
                n += 1;
            }
        }
        let period = match (n, self.period) {
            (0, Some(p)) => p.as_secs_f64(),
            (0, None) => return,
            _ => median(&mut slopes[..n]),
        };
        // Frames that came all at once (a backlog drained) give no rate to go by.
        if !(period > 0.0 && period < 3600.0) {
            return;
        }
        let mut residuals = [0f64; FIT_FRAMES];
        for (r, (x, y)) in residuals.iter_mut().zip(self.recent.iter().map(point)) {
            *r = y - period * x;
        }
        let phase = median(&mut residuals[..self.recent.len()]);
        let due = phase + period * (last + 1 - f0) as f64;
        let period = Duration::from_secs_f64(period);
        self.due = Some(t0 + Duration::from_secs_f64(due.max(0.0)));
        self.period = Some(period);
    }

    /// The window's half-width now.
    fn half_width(&mut self) -> Duration {
        self.refit();
        let widest = (self.spin * WIDEST_WINDOW).min(self.period.map_or(Duration::MAX, |p| p / 4));
        // Margin of a quarter over the largest error seen: the next outlier is rarely exactly the last.
        let error = self.errors.iter().copied().max().unwrap_or_default();
        (error * 5 / 4).clamp(self.spin.min(widest), widest)
    }

    /// Frame `frame` arrived at `now`.
    fn arrived(&mut self, now: Instant, frame: u64) {
        if self.spin.is_zero() {
            return;
        }
        let last = self.recent.back().map(|&(_, f)| f);
        match last.and_then(|l| frame.checked_sub(l)).filter(|s| (1..=RESYNC_GAP).contains(s)) {
            Some(steps) => {
                // Normally fitted while the input waited; here only when frames come back to back.
                self.refit();
                if let (Some(next), Some(period)) = (self.due, self.period) {
                    let due = next + period * (steps - 1) as u32;
                    let error = if now >= due { now - due } else { due - now };
                    if self.errors.len() == ERROR_FRAMES {
                        self.errors.pop_front();
                    }
                    self.errors.push_back(error.min(self.spin * WIDEST_WINDOW));
                }
                if self.recent.len() == FIT_FRAMES {
                    self.recent.pop_front();
                }
            }
            // The first frame, a new stream or a long gap: start again from this arrival.
            None => self.recent.clear(),
        }
        self.recent.push_back((now, frame));
        self.stale = true;
        self.missed = false;
    }

    /// What to do at `now`.
    fn plan(&mut self, now: Instant) -> Wait {
        if self.spin.is_zero() || self.missed {
            return Wait::Sleep(None);
        }
        let half = self.half_width();
        let Some(due) = self.due else { return Wait::Sleep(None) };
        let (open, close) = (due.checked_sub(half).unwrap_or(due), due + half);
        if now < open {
            Wait::Sleep(Some(open))
        } else if now < close {
            Wait::Poll
        } else {
            self.missed = true;
            Wait::Sleep(None)
        }
    }
}

/// One step of [`Input::next`]'s wait.
enum Wait {
    /// Sleep on the listener, at most until the instant given (the next window opens).
    Sleep(Option<Instant>),
    /// Poll the subscriber again (inside the window).
    Poll,
}

/// Waits until one of `inputs` was notified of a sample (or `timeout` passed, or a signal
/// came): one iceoryx2 WaitSet over their listeners, so a stage with several inputs sleeps
/// instead of polling them in turn. Call [`Input::next`] with a zero timeout on each afterwards.
pub fn wait_any<T: Topic>(inputs: &[Input<T>], timeout: Duration) -> Result<()> {
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| transport_error("waitset", format!("cannot create an iceoryx2 WaitSet: {e:?}")))?;
    let mut guards = Vec::with_capacity(inputs.len());
    for input in inputs {
        guards.push(
            waitset
                .attach_notification(&input.listener)
                .map_err(|e| transport_error(&input.name, format!("cannot attach its listener to a WaitSet: {e:?}")))?,
        );
    }
    // Interrupts and termination requests end the wait too; the caller's next() sees the signal.
    waitset
        .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout.min(WAIT_SLICE))
        .map(|_| ())
        .map_err(|e| transport_error("waitset", format!("waiting on {} inputs failed: {e:?}", inputs.len())))
}

impl<T: Topic> Input<T> {
    /// Discards the pending wake-up notifications (a stage that polls with a zero timeout and
    /// sleeps in [`wait_any`] calls this before receiving, or the WaitSet would wake at once).
    pub fn drain_notifications(&self) {
        // A failed drain costs at most one spurious wake-up.
        let _ = self.listener.try_wait(|_| {});
    }

    /// The service name, `drow/<prefix>/<topic>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Counters so far.
    pub fn stats(&self) -> InputStats {
        let polled = (!self.pace.spin.is_zero()).then_some(self.polled);
        InputStats { malformed: self.malformed, polled, ..self.gaps.stats() }
    }

    /// Publishers connected now.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The next frame, sleeping until one arrives, the timeout passes or a signal comes.
    /// A sample whose header has another contract version or whose payload contradicts its
    /// shape is dropped, logged (the first 5) and counted ([`InputStats::malformed`]).
    ///
    /// With [`TransportOptions::spin`] set, the wait polls instead of sleeping in a window around
    /// the moment the next frame is due (the stream's phase, see `Pace`): `spin` either side,
    /// wider while recent frames came off their tick.
    pub fn next(&mut self, timeout: Duration) -> Result<Next<T>> {
        let end = Instant::now().checked_add(timeout).unwrap_or_else(|| Instant::now() + Duration::from_secs(86_400 * 365));
        // The last step of the wait was a poll of the low-latency window.
        let mut polling = false;
        loop {
            if shutdown_requested() {
                return Ok(Next::Shutdown);
            }
            let received = self
                .subscriber
                .receive()
                .map_err(|e| transport_error(&self.name, format!("receive failed: {e:?}")))?;
            if let Some(sample) = received {
                let received_ns = monotonic_ns();
                self.last_activity = Instant::now();
                let header = *sample.user_header();
                // A malformed sample from a broken or foreign publisher is counted and dropped,
                // never trusted, and the stage runs on.
                let malformed = check_header(&self.name, &header, self.contract_version).err().map(|e| e.to_string()).or_else(|| {
                    let expected = header.shape.element_count();
                    (!header.is_end_of_stream() && sample.payload().len() != expected).then(|| {
                        format!(
                            "{}: frame {} (seq {}): payload has {} elements but its shape {:?} implies {expected}",
                            self.name,
                            header.frame,
                            header.seq,
                            sample.payload().len(),
                            header.shape.dims()
                        )
                    })
                });
                if let Some(why) = malformed {
                    self.malformed += 1;
                    if self.malformed <= 5 {
                        tracing::error!("dropped a malformed sample ({} so far): {why}", self.malformed);
                    }
                    continue;
                }
                self.gaps.observe(&header, received_ns);
                if header.is_end_of_stream() {
                    return Ok(Next::EndOfStream(header));
                }
                self.pace.arrived(self.last_activity, header.frame);
                let dropped = self.gaps.stats().dropped;
                self.polled += u64::from(polling);
                return Ok(Next::Frame(Frame { sample, stage: self.stage, received_ns, dropped }));
            }
            let now = Instant::now();
            if now >= end {
                return Ok(Next::Timeout);
            }
            if now - self.last_activity > IDLE_CLEANUP && now - self.last_cleanup > IDLE_CLEANUP {
                // A silent upstream may have died: free its ports so a restarted one can join.
                self.last_cleanup = now;
                self.service.try_cleanup_dead_nodes();
            }
            let mut slice = (end - now).min(WAIT_SLICE);
            let plan = self.pace.plan(now);
            polling = matches!(plan, Wait::Poll);
            match plan {
                Wait::Poll => {
                    // Other runnable threads (the upstream stage, on few cores) go first.
                    std::thread::yield_now();
                    continue;
                }
                Wait::Sleep(Some(open)) => slice = slice.min(open - now),
                Wait::Sleep(None) => {}
            }
            self.wait_for_notification(slice)?;
        }
    }

    /// Sleeps until the listener has a notification or `slice` passed, to the microsecond, and
    /// consumes what is pending. Why not the listener's own timed wait: it is a socket receive
    /// with SO_RCVTIMEO, which the kernel counts in scheduler ticks (4 ms at HZ=250), so a stage
    /// that slept until the low-latency window opened woke a tick late, after the frame had
    /// come, and every frame paid the wake-up the window is there to avoid. ppoll(2) on the
    /// listener's descriptor sleeps on a high-resolution timer and still wakes on a notification.
    fn wait_for_notification(&self, slice: Duration) -> Result<()> {
        // SAFETY: the descriptor stays open while `self.listener` lives; it is only polled.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let mut pending = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
        let timeout = libc::timespec { tv_sec: slice.as_secs() as libc::time_t, tv_nsec: slice.subsec_nanos() as libc::c_long };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        if unsafe { libc::ppoll(&mut pending, 1, &timeout, std::ptr::null()) } < 0 {
            let e = std::io::Error::last_os_error();
            // A signal cut the wait short: SIGINT/SIGTERM is seen at the top of the loop
            // (`Next::Shutdown`); any other signal only restarts the wait.
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(transport_error(&self.name, format!("waiting for a notification failed: {e}")));
            }
        }
        match self.listener.try_wait(|_| {}) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(transport_error(&self.name, format!("reading its notifications failed: {e:?}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::contract::{Scans, SensorGeometry};
    use drow_core::sensor::SensorProfile;
    use super::*;

    fn header(stream: u64, frame: u64) -> FrameHeader {
        let mut g = SensorGeometry::from_profile(&SensorProfile::drow_s300());
        g.rate_hz = 10.0;
        FrameHeader::new(stream, frame, frame, 0, g)
    }

    /// Fuzz find (`fuzz/corpus/frame_header/crash-gap-tracker-frame-max-194fefed`): a header
    /// with `frame = u64::MAX` (or two of them) overflowed the drop counters and `next_frame`.
    #[test]
    fn gap_counters_saturate_on_absurd_frames() {
        let mut g = GapTracker::default();
        let mut h = header(1, u64::MAX);
        g.observe(&h, 0);
        g.observe(&h, 1);
        h.stream_id = 2;
        g.observe(&h, 2);
        h.flags = crate::contract::flags::END_OF_STREAM;
        g.observe(&h, u64::MAX);
        let s = g.stats();
        assert_eq!(s.dropped, u64::MAX);
        assert_eq!((s.received, s.restarts, s.ended), (3, 1, 1));
    }

    #[test]
    fn gaps_late_frames_restarts_and_trailing_losses_are_counted() {
        let mut g = GapTracker::default();
        for f in [0, 1, 2, 5, 6] {
            g.observe(&header(7, f), f * 100_000_000);
        }
        assert_eq!((g.stats().received, g.stats().dropped), (5, 2), "frames 3 and 4 missing");
        g.observe(&header(7, 4), 700_000_000);
        assert_eq!((g.stats().late, g.stats().dropped), (1, 1), "a late frame is not a drop");
        // Publisher restarted 1 s after the last frame at 10 Hz: ~9 frames lost meanwhile.
        g.observe(&header(8, 0), 1_700_000_000);
        assert_eq!((g.stats().restarts, g.stats().dropped), (1, 10));
        let mut eos = header(8, 3);
        eos.flags |= flags::END_OF_STREAM;
        g.observe(&eos, 1_800_000_000);
        assert_eq!((g.stats().ended, g.stats().dropped, g.stats().received), (1, 12, 7), "frames 1, 2 never came");
    }

    #[test]
    fn re_sent_frames_are_counted_apart_and_are_never_drops_or_late() {
        let mut g = GapTracker::default();
        for f in 0..10 {
            g.observe(&header(3, f), f);
        }
        for f in 2..12 {
            let mut h = header(3, f);
            h.flags |= if f < 6 { flags::CONTEXT } else { flags::RESENT };
            g.observe(&h, 20 + f);
        }
        g.observe(&header(3, 12), 40);
        let s = g.stats();
        assert_eq!((s.received, s.replayed, s.dropped, s.late), (11, 10, 0, 0), "{s:?}");
        // A stage restarted into a re-send joins the stream through it and missed nothing.
        let mut g = GapTracker::default();
        let mut h = header(3, 4);
        h.flags |= flags::CONTEXT;
        g.observe(&h, 0);
        g.observe(&header(3, 5), 1);
        assert_eq!((g.stats().dropped, g.stats().received, g.stats().replayed), (0, 1, 1));
    }

    #[test]
    fn a_late_joiner_counts_what_it_missed() {
        let mut g = GapTracker::default();
        g.observe(&header(1, 10), 0);
        assert_eq!(g.stats().dropped, 10);
    }

    #[test]
    fn other_contract_versions_are_refused_naming_both() {
        let mut h = header(1, 0);
        assert!(check_header("drow/x/scans", &h, CONTRACT_VERSION).is_ok());
        h.contract_version = CONTRACT_VERSION + 1;
        let e = check_header("drow/x/scans", &h, CONTRACT_VERSION).unwrap_err().to_string();
        assert!(e.contains("drow/x/scans") && e.contains(&format!("version {}", CONTRACT_VERSION + 1)), "{e}");
        assert!(e.contains(&format!("version {CONTRACT_VERSION}")), "{e}");
    }

    fn unique_prefix(tag: &str) -> String {
        format!("unit-{tag}-{}-{}", std::process::id(), monotonic_ns())
    }

    /// `frames` 3-beam scans every `period` from a source (yielding before it notifies if
    /// `yielding`) to a subscriber thread whose input has `spin`: the input's counters and each
    /// frame's number and hop (receipt minus publish).
    fn stream(mode: Mode, spin: Duration, frames: u64, period: Duration, yielding: bool) -> (InputStats, Vec<(u64, Duration)>) {
        let prefix = unique_prefix("stream");
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let subscriber = {
            let prefix = prefix.clone();
            std::thread::spawn(move || {
                let node = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions { spin, ..TransportOptions::with_mode(mode) }).unwrap();
                let mut input = node.input::<Scans>().unwrap();
                ready_tx.send(()).unwrap();
                let mut hops = Vec::new();
                while (hops.len() as u64) < frames {
                    match input.next(Duration::from_secs(2)).unwrap() {
                        Next::Frame(f) => hops.push((f.header().frame, Duration::from_nanos(f.received_ns() - f.header().stages[0].published_ns))),
                        Next::Timeout => break,
                        _ => {}
                    }
                }
                (input.stats(), hops)
            })
        };
        ready_rx.recv().unwrap();
        let node = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::with_mode(mode)).unwrap();
        let mut output = node.output::<Scans>(3).unwrap();
        output.yield_before_notify(yielding);
        output.prepare().unwrap();
        for f in 0..frames {
            let mut h = header(7, f);
            h.shape = TensorShape::scan(3);
            output.publish_slice(&h, &[1.0, 2.0, 3.0]).unwrap();
            std::thread::sleep(period);
        }
        subscriber.join().unwrap()
    }

    #[test]
    fn the_low_latency_wait_finds_steady_frames_by_polling() {
        // Frames every 20 ms; the subscriber polls 3 ms either side of the due time. Until its
        // wait slept on a high-resolution timer it woke a scheduler tick late and found none.
        let receive = |spin: Duration| stream(Mode::Realtime, spin, 25, Duration::from_millis(20), false).0;
        let polling = receive(Duration::from_millis(3));
        assert_eq!(polling.received, 25);
        let polled = polling.polled.expect("counted with a spin window");
        assert!((1..=25).contains(&polled), "no frame of 25 found by polling: the window is slept through ({polling:?})");
        assert_eq!(receive(Duration::ZERO).polled, None, "not counted without the low-latency wait");
    }

    #[test]
    fn in_process_round_trip_with_header_stamps() {
        let prefix = unique_prefix("rt");
        let ingest = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::default()).unwrap();
        let consumer = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions::default()).unwrap();
        let mut input = consumer.input::<Scans>().unwrap();
        let mut output = ingest.output::<Scans>(3).unwrap();
        let mut h = header(42, 0);
        h.shape = TensorShape::scan(3);
        h.stages[0].received_ns = monotonic_ns();
        assert_eq!(output.publish_slice(&h, &[1.0, 2.0, 3.0]).unwrap(), 1);
        let Next::Frame(frame) = input.next(Duration::from_secs(2)).unwrap() else { panic!("no frame") };
        assert_eq!(frame.payload(), &[1.0, 2.0, 3.0]);
        let got = frame.header();
        assert_eq!((got.stream_id, got.frame), (42, 0));
        assert!(got.stages[0].published_ns >= got.stages[0].received_ns);
        let fwd = frame.forward();
        assert!(fwd.stages[1].received_ns >= got.stages[0].published_ns);
        // A payload that contradicts its shape is refused at the publisher.
        let e = output.publish_slice(&h, &[1.0]).unwrap_err().to_string();
        assert!(e.contains("does not match its shape"), "{e}");
        drop(frame);
        let mut eos = header(42, 1);
        eos.stages = h.stages;
        output.end_of_stream(&eos).unwrap();
        assert!(matches!(input.next(Duration::from_secs(2)).unwrap(), Next::EndOfStream(e) if e.frame == 1));
        assert!(matches!(input.next(Duration::from_millis(10)).unwrap(), Next::Timeout));
    }

    #[test]
    fn realtime_latest_wins_and_counts_drops() {
        let prefix = unique_prefix("latest");
        let a = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::default()).unwrap();
        let b = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions::default()).unwrap();
        let mut input = b.input::<Scans>().unwrap();
        let mut output = a.output::<Scans>(1).unwrap();
        for f in 0..5 {
            let mut h = header(1, f);
            h.shape = TensorShape::scan(1);
            output.publish_slice(&h, &[f as f32]).unwrap();
        }
        let Next::Frame(frame) = input.next(Duration::from_secs(1)).unwrap() else { panic!() };
        assert_eq!(frame.header().frame, 4, "the newest frame wins");
        assert_eq!(input.stats().dropped, 4);
        assert_eq!(frame.forward().stages[1].dropped, 4);
    }

    /// Set in the child process of [`a_signal_during_a_wait_is_a_clean_shutdown`].
    const SIGNAL_CHILD: &str = "DROW_TEST_SIGNAL_CHILD";

    /// The signal latch is process-wide, so the test re-runs itself in a child process: the
    /// child waits in `next` while a helper thread sends SIGTERM to exactly the waiting thread
    /// (so that the signal interrupts the listener's wait, not some other thread).
    #[test]
    fn a_signal_during_a_wait_is_a_clean_shutdown() {
        if std::env::var_os(SIGNAL_CHILD).is_some() {
            let node = StageNode::new(Stage::CutoutBuilder, &unique_prefix("sig"), TransportOptions::default()).unwrap();
            let mut input = node.input::<Scans>().unwrap();
            // SAFETY: pthread_self has no preconditions.
            let waiter = unsafe { libc::pthread_self() } as usize;
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(300));
                // SAFETY: the waiting thread lives until `next` returns, which needs this signal.
                unsafe { libc::pthread_kill(waiter as libc::pthread_t, libc::SIGTERM) };
            });
            match input.next(Duration::from_secs(20)) {
                Ok(Next::Shutdown) => println!("child: clean shutdown"),
                Ok(Next::Timeout) => panic!("the signal did not end the wait"),
                Ok(_) => panic!("unexpected sample"),
                Err(e) => panic!("a signal during the wait is an error: {e}"),
            }
            return;
        }
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "transport::tests::a_signal_during_a_wait_is_a_clean_shutdown", "--nocapture", "--test-threads=1"])
            .env(SIGNAL_CHILD, "1")
            .output()
            .unwrap();
        let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success() && stdout.contains("child: clean shutdown"), "child failed:\n{stdout}\n{stderr}");
    }

    #[test]
    fn a_publisher_that_yields_before_notifying_still_wakes_a_sleeping_subscriber() {
        // The subscriber sleeps on its listener (no spin). Were the notification skipped, it would
        // find each frame only when its 50 ms wait slice ran out (tried: 4 of 10 over 25 ms late).
        let (_, hops) = stream(Mode::Lossless, Duration::ZERO, 10, Duration::from_millis(30), true);
        assert_eq!(hops.iter().map(|&(f, _)| f).collect::<Vec<_>>(), (0..10).collect::<Vec<_>>());
        assert!(hops.iter().all(|&(_, hop)| hop < Duration::from_millis(25)), "a frame waited for the wait slice: {hops:?}");
    }

    #[test]
    fn the_low_latency_wait_polls_only_around_the_due_time() {
        let (ms, us) = (Duration::from_millis, Duration::from_micros);
        let t0 = Instant::now();
        let mut never = Pace::new(Duration::ZERO);
        never.arrived(t0, 0);
        never.arrived(t0 + ms(10), 1);
        assert!(matches!(never.plan(t0 + ms(20)), Wait::Sleep(None)), "spin 0: always sleep");

        let mut p = Pace::new(ms(1));
        p.arrived(t0, 0);
        assert!(matches!(p.plan(t0 + ms(1)), Wait::Sleep(None)), "no period known yet");
        p.arrived(t0 + ms(10), 1);
        assert!(matches!(p.plan(t0 + ms(12)), Wait::Sleep(Some(open)) if near(open, t0 + ms(19))), "sleep until the window opens");
        assert!(matches!(p.plan(t0 + ms(19) + us(1)), Wait::Poll));
        assert!(matches!(p.plan(t0 + ms(20) + us(900)), Wait::Poll));
        assert!(matches!(p.plan(t0 + ms(21) + us(1)), Wait::Sleep(None)), "window passed");
        assert!(matches!(p.plan(t0 + ms(20)), Wait::Sleep(None)), "a missed window stays missed");
        // 3 ms late: the fit of frames 0-2 makes the period 11.5 ms (the median slope) and frame 3
        // due at 34.5 ms; the window widens to a quarter of that period, 2.875 ms either side.
        p.arrived(t0 + ms(23), 2);
        assert!(matches!(p.plan(t0 + ms(32)), Wait::Poll), "a new frame opens a new window, wider after a late frame");
    }

    /// Within a microsecond (the fit is in floating-point seconds).
    fn near(a: Instant, b: Instant) -> bool {
        a.max(b) - a.min(b) < Duration::from_micros(1)
    }

    /// When the frame after the last one is due.
    fn due(p: &mut Pace) -> Instant {
        p.refit();
        p.due.expect("a fit")
    }

    /// Frames every 10 ms from `t0`, frame numbers `frames`, each `late` by the given amount.
    fn feed(p: &mut Pace, t0: Instant, frames: std::ops::Range<u64>, late: impl Fn(u64) -> Duration) {
        for f in frames {
            p.arrived(t0 + Duration::from_millis(10 * f) + late(f), f);
        }
    }

    #[test]
    fn the_low_latency_window_widens_for_late_frames_and_narrows_when_they_stop() {
        let (ms, us) = (Duration::from_millis, Duration::from_micros);
        let t0 = Instant::now();
        let mut p = Pace::new(ms(1));
        feed(&mut p, t0, 0..20, |_| Duration::ZERO);
        assert_eq!(p.half_width(), ms(1), "steady frames: the configured window");
        // Every fourth frame 1.6 ms late (an inference that varies): a 1 ms window misses those.
        feed(&mut p, t0, 20..40, |f| if f % 4 == 0 { us(1600) } else { Duration::ZERO });
        let wide = p.half_width();
        assert!(wide > ms(1) && wide <= ms(2), "widened, not to the cap: {wide:?}");
        for (at, what) in [(us(0), "on time"), (us(1600), "late")] {
            assert!(matches!(p.clone().plan(t0 + ms(400) + at), Wait::Poll), "frame 40 {what} is inside the window");
        }
        // Frame 40 is due on the sensor's tick, not 10 ms after the last late arrival.
        assert!(near(due(&mut p), t0 + ms(400)), "phase kept: due {:?} after t0", due(&mut p) - t0);
        // A one-off stall never widens it past 4 x spin, nor past a quarter of the period.
        feed(&mut p, t0, 40..41, |_| ms(4));
        assert_eq!(p.half_width(), p.period.unwrap() / 4, "capped at a quarter of the (about 10 ms) period, below 4 x spin");
        assert!(near(due(&mut p), t0 + ms(410)), "one stalled frame moves neither period nor phase");
        feed(&mut p, t0, 41..120, |_| Duration::ZERO);
        assert_eq!(p.half_width(), ms(1), "back to the configured window once frames are steady");
    }

    #[test]
    fn a_first_frame_that_came_late_does_not_put_the_next_windows_off() {
        let ms = Duration::from_millis;
        let t0 = Instant::now();
        let mut p = Pace::new(ms(1));
        // A sensor ticking every 80 ms whose first frame came 50 ms after its tick (a set that
        // was starting): three frames later its ticks are found again.
        p.arrived(t0 + ms(50), 0);
        for f in 1..5 {
            p.arrived(t0 + ms(80 * f), f);
        }
        assert!(near(due(&mut p), t0 + ms(400)), "frame 5 due on its tick: {:?} after t0", due(&mut p) - t0);
        assert!((p.period.unwrap().as_secs_f64() - 0.080).abs() < 1e-9, "period {:?}", p.period);
    }

    #[test]
    fn frames_lost_upstream_skip_periods_and_a_new_stream_starts_afresh() {
        let ms = Duration::from_millis;
        let t0 = Instant::now();
        let mut p = Pace::new(ms(1));
        feed(&mut p, t0, 0..10, |_| Duration::ZERO);
        // Frames 10 and 11 were dropped upstream: frame 12 comes on its own tick.
        p.arrived(t0 + ms(120), 12);
        assert_eq!(p.half_width(), ms(1), "a skipped frame is not a late one");
        assert!(near(due(&mut p), t0 + ms(130)));
        assert!((p.period.unwrap().as_secs_f64() - 0.010).abs() < 1e-9, "the period is per frame: {:?}", p.period);
        // A restarted upstream numbers from 0 again: the phase starts from its first frame, at
        // the old rate.
        p.arrived(t0 + ms(137), 0);
        assert!(near(due(&mut p), t0 + ms(147)));
        assert_eq!(p.half_width(), ms(1));
    }

    /// The start-up stall of issue 22: each stage slept the whole grace when it sent its first
    /// frame. The grace now runs from when a subscriber was first seen (by an idle stage).
    #[test]
    fn a_new_subscribers_grace_runs_from_when_it_was_first_seen() {
        let t0 = Instant::now();
        let mut a = Attach::default();
        assert_eq!(a.observe(0, t0), None, "nobody to wait for");
        assert_eq!(a.observe(2, t0), Some(t0 + ATTACH_GRACE), "two newcomers: wait out their grace");
        let later = t0 + ATTACH_GRACE / 2;
        assert_eq!(a.observe(2, later), Some(t0 + ATTACH_GRACE), "seen while idle: only the rest is left");
        assert_eq!(a.observe(2, t0 + ATTACH_GRACE), None, "grace over");
        assert_eq!(a.observe(2, t0 + ATTACH_GRACE * 2), None, "attached stays attached");
        let t1 = t0 + ATTACH_GRACE * 3;
        assert_eq!(a.observe(1, t1), None, "a departure lowers the count");
        assert_eq!(a.observe(2, t1), Some(t1 + ATTACH_GRACE), "so its replacement gets a grace of its own");
    }

    #[test]
    fn mode_mismatch_is_named() {
        let prefix = unique_prefix("mode");
        let a = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::with_mode(Mode::Lossless)).unwrap();
        let _out = a.output::<Scans>(1).unwrap();
        let b = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions::default()).unwrap();
        let e = b.input::<Scans>().err().unwrap().to_string();
        assert!(e.contains("lossless mode") && e.contains("realtime mode"), "{e}");
    }
}
