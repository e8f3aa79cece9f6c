//! The launcher: starts a configured set of DROW services as child processes, restarts the ones
//! that die (exponential backoff) and stops them all cleanly on SIGINT/SIGTERM.
//!
//! A config (`config/launch/*.toml`, all fields checked, unknown ones refused):
//!
//! ```toml
//! prefix = "front"              # services drow/front/scans, ...
//! sensor = "sick-s300"          # profile name or TOML file
//! mode = "realtime"             # or "lossless" (evaluation replays)
//! model = "models/drow3.onnx"   # for {model}
//! threads = 2                   # for {threads}
//! screen = "model"              # for {screen}: the model's own screen, off, or M.onnx,MIN_FG
//! stop_timeout_ms = 3000        # SIGTERM, then SIGKILL after this long
//! ready_timeout_ms = 10000      # the longest the source waits for the others to be ready
//! spin_us = 0                   # low-latency wait of the stages' inputs (--spin-us), us
//! cpu_latency_us = 0            # optional: idle CPUs wake within this, held while the set runs
//!
//! [source]                      # what scan-ingest replays ({source})
//! kind = "sequence"             # or "bag" (with topic = "/scan", odom_topic = ...)
//! path = "../shared/data/leigh/leigh_pos1"
//! loop = true
//!
//! [restart]
//! initial_backoff_ms = 200
//! max_backoff_ms = 10000
//! when = "on-failure"           # or "always", "never"
//!
//! [[stage]]
//! binary = "scan-ingest"
//! args = ["{source}", "--sensor", "{sensor}"]
//!
//! [[stage]]
//! binary = "inference-worker"
//! args = ["--model", "{model}", "--threads", "{threads}", "--screen", "{screen}"]
//! replicas = 2
//! ```
//!
//! **The stage contract.** Every stage binary accepts `--prefix P --mode M`, which the launcher
//! puts first. `args` may use the placeholders `{prefix} {mode} {sensor} {model} {threads}
//! {screen} {replica} {replicas}`; an argument that is exactly `{source}` expands to the source's
//! `scan-ingest` options. Children also get `DROW_PREFIX`, `DROW_MODE`, `DROW_REPLICA` (0-based),
//! `DROW_REPLICAS`, `DROW_SPIN_US` (`spin_us`) and `DROW_RESTART` (0 at the first start, then
//! how many times this process was restarted) in their environment: replicas of one stage
//! shard frames by `frame % replicas == replica`. Binaries are looked up next to the running `drow` executable
//! unless `binary` contains a `/`. Relative paths (source, model) are relative to the working
//! directory. Each child's stderr is forwarded line by line, prefixed with `[stage.replica]`.
//!
//! **Start order.** The set's source (a `scan-ingest` stage, or any stage with
//! `start = "when-ready"`) starts only once every other stage has said it is ready, so that its
//! first scans find the set listening: a real-time stream waits for nobody, and an inference
//! worker still loading its model would miss them. A child says so with `READY=1` on
//! `$NOTIFY_SOCKET` (the sd_notify protocol, which every DROW service speaks once its model and
//! ports are open); the launcher gives each child a socket of its own. A stage that never says
//! it (a binary of another project) holds the source back for `ready_timeout_ms`, with a
//! warning naming it. Under systemd, `drow launch` itself says `READY=1` once the whole set is.

use crate::ingest::SourceConfig;
use drow_core::error::{Error, Result};
use drow_ipc::contract::{validate_prefix, Mode};
pub use drow_ipc::cpu_latency::CpuLatencyRequest;
use drow_ipc::logging::EXIT_STARTUP;
use serde::Deserialize;
use std::io::BufRead;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Most replicas of one stage (each is a process the launcher starts and supervises).
pub const MAX_REPLICAS: usize = 256;

/// A launch configuration file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchConfig {
    /// Service prefix of the whole set.
    pub prefix: String,
    /// Sensor profile name or TOML path.
    pub sensor: String,
    /// QoS of the pipeline.
    #[serde(default = "default_mode")]
    pub mode: Mode,
    /// The scans to replay.
    pub source: SourceConfig,
    /// ONNX model, for `{model}`.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Threads per inference worker, for `{threads}`.
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Screening network of the inference workers, for `{screen}` (their `--screen`): `model`
    /// (the model's own, none where it names none), `off`, or `M.onnx,MIN_FG`.
    #[serde(default = "default_screen")]
    pub screen: String,
    /// Restart policy for every stage (a stage may override `when`).
    #[serde(default)]
    pub restart: RestartPolicy,
    /// How long stopping children may take before they are killed, ms.
    #[serde(default = "default_stop_timeout")]
    pub stop_timeout_ms: u64,
    /// The longest the source is held back for the other stages to say they are ready, ms.
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_ms: u64,
    /// Low-latency wait of every stage's inputs, us (`--spin-us`; 0: always sleep).
    #[serde(default)]
    pub spin_us: u64,
    /// A CPU wake-up latency the launcher holds while the set runs, us ([`CpuLatencyRequest`]; none by
    /// default: the machine's idle states as they are).
    #[serde(default)]
    pub cpu_latency_us: Option<u32>,
    /// The stages, in start order.
    #[serde(rename = "stage", default)]
    pub stages: Vec<StageConfig>,
}

fn default_screen() -> String {
    "model".to_string()
}

fn default_mode() -> Mode {
    Mode::Realtime
}
fn default_threads() -> usize {
    1
}
fn default_stop_timeout() -> u64 {
    3000
}
fn default_ready_timeout() -> u64 {
    10_000
}
fn default_replicas() -> usize {
    1
}

/// One stage of the set.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    /// Binary name (next to `drow`) or path.
    pub binary: String,
    /// Label in logs (default: the binary's file name).
    #[serde(default)]
    pub name: Option<String>,
    /// Arguments after `--prefix P --mode M`, with placeholders.
    #[serde(default)]
    pub args: Vec<String>,
    /// How many copies to run.
    #[serde(default = "default_replicas")]
    pub replicas: usize,
    /// Overrides `restart.when` for this stage.
    #[serde(default)]
    pub restart: Option<RestartWhen>,
    /// When it starts with the set (default: `when-ready` for `scan-ingest`, the source, and
    /// `at-once` for the others).
    #[serde(default)]
    pub start: Option<StartWhen>,
}

impl StageConfig {
    /// When this stage starts with the set: the config's `start`, or `when-ready` for the source.
    pub fn start_when(&self) -> StartWhen {
        let source = Path::new(&self.binary).file_name().is_some_and(|n| n == "scan-ingest");
        self.start.unwrap_or(if source { StartWhen::WhenReady } else { StartWhen::AtOnce })
    }

    /// The label of the stage in logs.
    pub fn label(&self) -> String {
        self.name.clone().unwrap_or_else(|| {
            Path::new(&self.binary).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| self.binary.clone())
        })
    }
}

/// When a stage starts with the set (a restart is always at once, after its backoff).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartWhen {
    /// With the set.
    AtOnce,
    /// Once every `at-once` stage has said it is ready (or `ready_timeout_ms` has passed).
    WhenReady,
}

/// When a child that exited is started again.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartWhen {
    /// Whenever it exits.
    Always,
    /// When it exits with an error or is killed by a signal (a finished replay stays finished).
    OnFailure,
    /// Never.
    Never,
}

/// Exponential backoff between restarts.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartPolicy {
    /// First delay, ms.
    #[serde(default = "default_initial_backoff")]
    pub initial_backoff_ms: u64,
    /// Longest delay, ms; the delay doubles per restart up to this.
    #[serde(default = "default_max_backoff")]
    pub max_backoff_ms: u64,
    /// When to restart.
    #[serde(default = "default_when")]
    pub when: RestartWhen,
}

fn default_initial_backoff() -> u64 {
    200
}
fn default_max_backoff() -> u64 {
    10_000
}
fn default_when() -> RestartWhen {
    RestartWhen::OnFailure
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            initial_backoff_ms: default_initial_backoff(),
            max_backoff_ms: default_max_backoff(),
            when: default_when(),
        }
    }
}

impl LaunchConfig {
    /// Reads and checks a config file; errors name the file and the field.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// Parses and checks config text; `path` names it in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let config: LaunchConfig = toml::from_str(text).map_err(|e| Error::config(path, e.to_string()))?;
        config.validate(path)?;
        Ok(config)
    }

    /// Holds the config's CPU wake-up latency request ([`CpuLatencyRequest`]), if it makes one.
    pub fn hold_cpu_latency(&self) -> Result<Option<CpuLatencyRequest>> {
        self.cpu_latency_us.map(CpuLatencyRequest::hold).transpose()
    }

    /// The supervisor's waits, from the config.
    pub fn timeouts(&self) -> Timeouts {
        Timeouts { stop: Duration::from_millis(self.stop_timeout_ms), ready: Duration::from_millis(self.ready_timeout_ms) }
    }

    fn validate(&self, path: &Path) -> Result<()> {
        validate_prefix(&self.prefix).map_err(|e| Error::config(path, format!("prefix: {e}")))?;
        drow_core::sensor::SensorProfile::load(&self.sensor).map_err(|e| Error::config(path, format!("sensor: {e}")))?;
        self.source.validate(path)?;
        if self.stages.is_empty() {
            return Err(Error::config(path, "no [[stage]] to run"));
        }
        if self.threads == 0 {
            return Err(Error::config(path, "threads = 0 (need at least 1)"));
        }
        if let Some(us) = self.cpu_latency_us.filter(|&us| us > CpuLatencyRequest::MAX_US) {
            return Err(Error::config(path, format!("cpu_latency_us = {us} (at most {})", CpuLatencyRequest::MAX_US)));
        }
        self.screen.parse::<drow_core::gate::ScreenChoice>().map_err(|e| Error::config(path, format!("screen = {e}")))?;
        let r = &self.restart;
        if r.initial_backoff_ms == 0 || r.max_backoff_ms < r.initial_backoff_ms {
            return Err(Error::config(
                path,
                format!("restart: need 0 < initial_backoff_ms <= max_backoff_ms (got {} and {})", r.initial_backoff_ms, r.max_backoff_ms),
            ));
        }
        for (i, s) in self.stages.iter().enumerate() {
            if !(1..=MAX_REPLICAS).contains(&s.replicas) {
                return Err(Error::config(path, format!("stage {} ({}): replicas = {} (need 1 to {MAX_REPLICAS})", i + 1, s.label(), s.replicas)));
            }
            // Render once so that placeholder errors show up before anything starts.
            self.render_args(s, 0).map_err(|m| Error::config(path, format!("stage {} ({}): {m}", i + 1, s.label())))?;
        }
        Ok(())
    }

    /// The command-line arguments of replica `replica` of `stage`.
    pub fn render_args(&self, stage: &StageConfig, replica: usize) -> std::result::Result<Vec<String>, String> {
        let mut out = vec!["--prefix".to_string(), self.prefix.clone(), "--mode".to_string(), self.mode.to_string()];
        for arg in &stage.args {
            if arg == "{source}" {
                out.extend(self.source.to_args());
                continue;
            }
            let mut rendered = String::new();
            let mut rest = arg.as_str();
            while let Some(open) = rest.find('{') {
                rendered.push_str(&rest[..open]);
                let close = rest[open..].find('}').ok_or_else(|| format!("argument '{arg}': unclosed '{{'"))? + open;
                let key = &rest[open + 1..close];
                let value = match key {
                    "prefix" => self.prefix.clone(),
                    "mode" => self.mode.to_string(),
                    "sensor" => self.sensor.clone(),
                    "threads" => self.threads.to_string(),
                    "screen" => self.screen.clone(),
                    "replica" => replica.to_string(),
                    "replicas" => stage.replicas.to_string(),
                    "model" => match &self.model {
                        Some(m) => m.display().to_string(),
                        None => return Err(format!("argument '{arg}' uses {{model}} but the config has no model = \"...\"")),
                    },
                    "source" => return Err("{source} must be an argument of its own".to_string()),
                    other => {
                        return Err(format!(
                            "argument '{arg}': unknown placeholder {{{other}}} (known: prefix mode sensor model threads screen replica replicas source)"
                        ))
                    }
                };
                rendered.push_str(&value);
                rest = &rest[close + 1..];
            }
            rendered.push_str(rest);
            out.push(rendered);
        }
        Ok(out)
    }
}

/// The directory of sibling binaries: the one holding the running executable.
pub fn sibling_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().map_err(|e| Error::Invalid(format!("cannot locate the running executable: {e}")))?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// One process the supervisor keeps running.
#[derive(Clone, Debug, PartialEq)]
pub struct Planned {
    /// `stage.replica` label, e.g. `inference-worker.1`.
    pub label: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Extra environment.
    pub env: Vec<(String, String)>,
    /// Restart rule.
    pub when: RestartWhen,
    /// When it starts with the set.
    pub start: StartWhen,
}

impl Planned {
    /// The executable's file name, as a DROW service names itself in its error line.
    fn binary_name(&self) -> String {
        self.program.file_name().map_or_else(|| self.program.display().to_string(), |n| n.to_string_lossy().into_owned())
    }

    /// The command line, shell-like, for logs and `--dry-run`.
    pub fn command_line(&self) -> String {
        std::iter::once(self.program.display().to_string()).chain(self.args.iter().cloned()).collect::<Vec<_>>().join(" ")
    }
}

/// The processes a config starts, binaries resolved in `bin_dir` (see [`check_binaries`]).
pub fn plan(config: &LaunchConfig, config_path: &Path, bin_dir: &Path) -> Result<Vec<Planned>> {
    let mut out = Vec::new();
    for stage in &config.stages {
        let program = if stage.binary.contains('/') { PathBuf::from(&stage.binary) } else { bin_dir.join(&stage.binary) };
        for replica in 0..stage.replicas {
            let args = config.render_args(stage, replica).map_err(|m| Error::config(config_path, m))?;
            out.push(Planned {
                label: format!("{}.{replica}", stage.label()),
                program: program.clone(),
                args,
                env: vec![
                    ("DROW_PREFIX".into(), config.prefix.clone()),
                    ("DROW_MODE".into(), config.mode.to_string()),
                    ("DROW_REPLICA".into(), replica.to_string()),
                    ("DROW_REPLICAS".into(), stage.replicas.to_string()),
                    (crate::stages::SPIN_ENV.into(), config.spin_us.to_string()),
                ],
                when: stage.restart.unwrap_or(config.restart.when),
                start: stage.start_when(),
            });
        }
    }
    Ok(out)
}

/// Refuses to start a set whose binaries are not all there, naming each missing stage and where
/// it was looked for.
pub fn check_binaries(plans: &[Planned], config_path: &Path) -> Result<()> {
    let mut missing: Vec<String> = plans
        .iter()
        .filter(|p| !p.program.is_file())
        .map(|p| format!("{} ({})", p.label.rsplit_once('.').map_or(p.label.as_str(), |(s, _)| s), p.program.display()))
        .collect();
    missing.dedup();
    if missing.is_empty() {
        return Ok(());
    }
    Err(Error::config(
        config_path,
        format!(
            "cannot start stage(s) {}: binary not found — not built (yet)? Build with `cargo build --release --bins`, or remove the stage",
            missing.join(", ")
        ),
    ))
}

/// How each supervised process ended.
#[derive(Clone, Debug, PartialEq)]
pub struct LaunchSummary {
    /// Per process: label, restarts, and the last exit (None if it was still running at stop).
    pub processes: Vec<(String, u32, Option<String>)>,
    /// True if the set was stopped by a signal (rather than every process finishing).
    pub stopped_by_signal: bool,
    /// True if some process ended with a failure and was not restarted.
    pub failed: bool,
}

/// `--cpu-latency-us US` of the commands that run a set (`drow launch`, `drow demo`).
#[derive(Clone, Debug, clap::Args)]
pub struct CpuLatencyArgs {
    /// Hold a CPU wake-up latency of US while the set runs (/dev/cpu_dma_latency: needs root or
    /// a udev rule; 0 keeps idle CPUs polling, so a stage that sleeps between frames wakes in
    /// microseconds; overrides the config's cpu_latency_us).
    #[arg(long, value_name = "US", value_parser = clap::value_parser!(u32).range(..=i64::from(CpuLatencyRequest::MAX_US)))]
    pub cpu_latency_us: Option<u32>,
}

impl CpuLatencyArgs {
    /// Puts the flag, if given, into `config`.
    pub fn apply(&self, config: &mut LaunchConfig) {
        if let Some(us) = self.cpu_latency_us {
            config.cpu_latency_us = Some(us);
        }
    }
}

/// How long the supervisor waits for its children.
#[derive(Clone, Copy, Debug)]
pub struct Timeouts {
    /// For the children to stop after SIGTERM, before they are killed.
    pub stop: Duration,
    /// For the `at-once` stages to say they are ready, before the `when-ready` ones start anyway.
    pub ready: Duration,
}

/// The launcher's end of one child's readiness notification: a datagram socket whose path the
/// child gets as `NOTIFY_SOCKET`. By hand: the sd-notify crate (which the services use) is the
/// sending side only, and receiving is one non-blocking `recv`.
struct ReadySocket {
    socket: UnixDatagram,
    /// Where it is bound: the child's `NOTIFY_SOCKET`.
    path: PathBuf,
}

impl ReadySocket {
    fn bind(path: PathBuf) -> std::io::Result<Self> {
        let socket = UnixDatagram::bind(&path)?;
        socket.set_nonblocking(true)?;
        Ok(ReadySocket { socket, path })
    }

    /// Reads what has come; true if a datagram said `READY=1`.
    fn said_ready(&self) -> bool {
        let mut buf = [0u8; 4096];
        let mut ready = false;
        while let Ok(n) = self.socket.recv(&mut buf) {
            ready |= buf[..n].split(|&b| b == b'\n').any(|line| line == b"READY=1");
        }
        ready
    }
}

/// A stage that failed to start this many times in a row with the same error stops the set:
/// retrying will not heal a missing library, model or file.
pub const STARTUP_ATTEMPTS: u32 = 3;

struct Slot {
    plan: Planned,
    child: Option<Child>,
    started: Instant,
    restarts: u32,
    backoff: Duration,
    next_start: Option<Instant>,
    last_exit: Option<ExitStatus>,
    /// The last `BINARY: error: ...` (or clap's `error: ...`) line the current run wrote (its
    /// stderr thread fills it).
    error_line: Arc<Mutex<Option<String>>>,
    /// The thread forwarding the running child's stderr.
    forwarder: Option<std::thread::JoinHandle<()>>,
    /// The start-up failure (exit [`EXIT_STARTUP`], or 2 for a refused command line) of the
    /// last runs, and how often in a row.
    startup_failure: Option<(String, u32)>,
    /// Where the child says it is ready (None: the socket could not be made; it counts as ready
    /// once started).
    notify: Option<ReadySocket>,
    /// The running child has said it is ready.
    ready: bool,
}

impl Slot {
    /// Records an exit; the start-up error, when it is the same as the last
    /// [`STARTUP_ATTEMPTS`] - 1 ones, so that the set must stop.
    fn startup_failed_for_good(&mut self, status: &ExitStatus) -> Option<String> {
        let forwarder = self.forwarder.take();
        // 2: the command line was refused (clap's usage error) — no retry changes that either.
        if !matches!(status.code(), Some(c) if c == i32::from(EXIT_STARTUP) || c == 2) {
            self.startup_failure = None;
            return None;
        }
        // The child's last lines may still be in its pipe: give the forwarder a moment to read
        // them (it ends when the pipe closes; a grandchild could hold it open, so not forever).
        if let Some(forwarder) = forwarder {
            let deadline = Instant::now() + Duration::from_millis(200);
            while !forwarder.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        let error = self.error_line.lock().ok().and_then(|mut e| e.take()).unwrap_or_else(|| describe(status));
        let count = match &self.startup_failure {
            Some((last, n)) if *last == error => n + 1,
            _ => 1,
        };
        self.startup_failure = Some((error.clone(), count));
        (count >= STARTUP_ATTEMPTS).then_some(error)
    }
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => status.to_string(),
    }
}

fn spawn(
    plan: &Planned,
    restart: u32,
    error_line: &Arc<Mutex<Option<String>>>,
    notify_socket: Option<&Path>,
) -> std::io::Result<(Child, Option<std::thread::JoinHandle<()>>)> {
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(&plan.program);
    cmd.args(&plan.args).envs(plan.env.iter().cloned()).env(crate::stages::RESTART_ENV, restart.to_string());
    // Never the launcher's own NOTIFY_SOCKET (systemd's): the set is ready when the launcher says.
    match notify_socket {
        Some(path) => cmd.env("NOTIFY_SOCKET", path),
        None => cmd.env_remove("NOTIFY_SOCKET"),
    };
    cmd.stdin(Stdio::null()).stderr(Stdio::piped());
    // SAFETY: prctl is async-signal-safe; it only asks the kernel to SIGTERM the child when the
    // launcher dies, so that a crashed launcher leaves no orphans.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = cmd.spawn()?;
    let forwarder = child.stderr.take().map(|stderr| {
        let label = plan.label.clone();
        let (error_line, error_prefix) = (error_line.clone(), format!("{}: error: ", plan.binary_name()));
        std::thread::spawn(move || {
            // Keeps draining even when the launcher's own stderr is closed: a child must never
            // block on (or die of) a full log pipe because nobody reads the launcher's output.
            for line in std::io::BufReader::new(stderr).lines().map_while(std::result::Result::ok) {
                if let Some(error) = line.strip_prefix(&error_prefix).or_else(|| line.strip_prefix("error: ")) {
                    if let Ok(mut slot) = error_line.lock() {
                        *slot = Some(error.to_string());
                    }
                }
                drow_ipc::logging::eprint_line(&format!("[{label}] {line}"));
            }
        })
    });
    Ok((child, forwarder))
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill(2) on the pid of a child we have not reaped yet (so it cannot be reused).
    unsafe { libc::kill(child.id() as libc::pid_t, sig) };
}

/// Runs the planned processes until every one has finished for good, or until `stop()` says so
/// (pass [`drow_ipc::transport::shutdown_requested`] for SIGINT/SIGTERM); then SIGTERM to all, wait up to
/// `timeouts.stop`, SIGKILL what is left. The `when-ready` processes start once the others have
/// said they are ready, or after `timeouts.ready` (see the module's "Start order").
pub fn supervise(plans: Vec<Planned>, policy: &RestartPolicy, timeouts: Timeouts, stop: impl Fn() -> bool) -> Result<LaunchSummary> {
    let initial = Duration::from_millis(policy.initial_backoff_ms);
    let max = Duration::from_millis(policy.max_backoff_ms);
    let now = Instant::now();
    let sockets = tempfile::Builder::new().prefix("drow-launch-").tempdir();
    if let Err(e) = &sockets {
        tracing::warn!("cannot make a directory for the children's readiness sockets ({e}): the source starts without waiting for the set");
    }
    let mut slots: Vec<Slot> = plans
        .into_iter()
        .enumerate()
        .map(|(i, plan)| Slot {
            next_start: (plan.start == StartWhen::AtOnce).then_some(now),
            notify: sockets.as_ref().ok().and_then(|dir| {
                let path = dir.path().join(format!("{i}.sock"));
                let shown = path.display().to_string();
                ReadySocket::bind(path)
                    .inspect_err(|e| tracing::warn!("{}: cannot make its readiness socket {shown} ({e}); it counts as ready once started", plan.label))
                    .ok()
            }),
            plan,
            child: None,
            started: now,
            restarts: 0,
            backoff: initial,
            last_exit: None,
            error_line: Arc::default(),
            forwarder: None,
            startup_failure: None,
            ready: false,
        })
        .collect();
    // Until the `at-once` stages are ready: the instant the `when-ready` ones start anyway.
    let (begun, mut holding) = (now, slots.iter().any(|s| s.plan.start == StartWhen::WhenReady).then_some(now + timeouts.ready));
    let mut told_manager = false;
    let mut failed = false;
    let mut cannot_start = None;
    let stopped_by_signal = loop {
        if stop() {
            break true;
        }
        if cannot_start.is_some() {
            break true;
        }
        let now = Instant::now();
        for slot in &mut slots {
            if let Some(child) = &mut slot.child {
                let status = match child.try_wait() {
                    Ok(Some(status)) => status,
                    Ok(None) => continue,
                    Err(e) => return Err(Error::Invalid(format!("{}: cannot wait for pid {}: {e}", slot.plan.label, child.id()))),
                };
                slot.child = None;
                slot.ready = false;
                slot.last_exit = Some(status);
                if let Some(error) = slot.startup_failed_for_good(&status) {
                    tracing::error!("{} cannot start: {error}; stopping the set", slot.plan.label);
                    cannot_start = Some((slot.plan.label.clone(), error));
                    break;
                }
                let restart = match slot.plan.when {
                    RestartWhen::Always => true,
                    RestartWhen::OnFailure => !status.success(),
                    RestartWhen::Never => false,
                };
                // A child that ran for a good while before dying starts again from the shortest delay.
                if now - slot.started > max {
                    slot.backoff = initial;
                }
                if restart {
                    tracing::warn!("{} exited ({}); restarting in {:?}", slot.plan.label, describe(&status), slot.backoff);
                    slot.next_start = Some(now + slot.backoff);
                    slot.backoff = (slot.backoff * 2).min(max);
                } else if status.success() {
                    tracing::info!("{} finished", slot.plan.label);
                } else {
                    tracing::error!("{} failed ({}); not restarted (restart = never)", slot.plan.label, describe(&status));
                    failed = true;
                }
            } else if slot.next_start.is_some_and(|t| now >= t) {
                slot.next_start = None;
                // A fresh error slot per run: the last run's forwarder may still be draining.
                slot.error_line = Arc::default();
                let restart = slot.restarts + u32::from(slot.last_exit.is_some());
                // What an earlier run said is not this run's readiness.
                let notify_socket = slot.notify.as_ref().map(|socket| {
                    socket.said_ready();
                    socket.path.as_path()
                });
                match spawn(&slot.plan, restart, &slot.error_line, notify_socket) {
                    Ok((child, forwarder)) => {
                        slot.forwarder = forwarder;
                        if slot.last_exit.is_some() {
                            slot.restarts += 1;
                        }
                        tracing::info!("started {} (pid {}): {}", slot.plan.label, child.id(), slot.plan.command_line());
                        slot.child = Some(child);
                        slot.started = now;
                    }
                    Err(e) => {
                        tracing::error!("cannot start {} ({}): {e}; retrying in {:?}", slot.plan.label, slot.plan.program.display(), slot.backoff);
                        slot.next_start = Some(now + slot.backoff);
                        slot.backoff = (slot.backoff * 2).min(max);
                    }
                }
            }
        }
        for slot in slots.iter_mut().filter(|s| s.child.is_some() && !s.ready) {
            slot.ready = slot.notify.as_ref().is_none_or(ReadySocket::said_ready);
            if slot.ready {
                tracing::debug!("{} is ready ({:?} after its start)", slot.plan.label, slot.started.elapsed());
            }
        }
        // A stage that has ended for good (finished, or failed with restart = never) holds nobody.
        let gone = |s: &Slot| s.child.is_none() && s.next_start.is_none();
        if let Some(deadline) = holding {
            let waiting: Vec<&str> =
                slots.iter().filter(|s| s.plan.start == StartWhen::AtOnce && !s.ready && !gone(s)).map(|s| s.plan.label.as_str()).collect();
            if waiting.is_empty() || now >= deadline {
                let held = slots.iter().filter(|s| s.plan.start == StartWhen::WhenReady).map(|s| s.plan.label.as_str()).collect::<Vec<_>>().join(", ");
                if waiting.is_empty() {
                    tracing::info!("the set is ready after {:.0?}: starting {held}", now - begun);
                } else {
                    tracing::warn!(
                        "{} not ready after {:?} (no READY=1 on its NOTIFY_SOCKET): starting {held} anyway",
                        waiting.join(", "),
                        timeouts.ready
                    );
                }
                for slot in slots.iter_mut().filter(|s| s.plan.start == StartWhen::WhenReady) {
                    slot.next_start = Some(now);
                }
                holding = None;
            }
        }
        if !told_manager && holding.is_none() && slots.iter().all(|s| s.ready || gone(s)) {
            drow_ipc::logging::notify_ready("drow launch");
            told_manager = true;
        }
        if slots.iter().all(gone) {
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if stopped_by_signal {
        stop_all(&mut slots, timeouts.stop);
    }
    if let Some((label, error)) = cannot_start {
        return Err(Error::Invalid(format!(
            "{label} cannot start: {error} (the same error {STARTUP_ATTEMPTS} times in a row, no frame handled); the set was stopped"
        )));
    }
    Ok(LaunchSummary {
        processes: slots.iter().map(|s| (s.plan.label.clone(), s.restarts, s.last_exit.as_ref().map(describe))).collect(),
        stopped_by_signal,
        failed,
    })
}

fn stop_all(slots: &mut [Slot], timeout: Duration) {
    let running: Vec<&mut Slot> = slots.iter_mut().filter(|s| s.child.is_some()).collect();
    tracing::info!("stopping {} process(es)", running.len());
    for slot in slots.iter() {
        if let Some(c) = &slot.child {
            signal(c, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + timeout;
    loop {
        let mut alive = 0;
        for slot in slots.iter_mut() {
            if let Some(child) = &mut slot.child {
                match child.try_wait() {
                    Ok(Some(status)) => {
                        slot.last_exit = Some(status);
                        slot.child = None;
                    }
                    _ => alive += 1,
                }
            }
        }
        if alive == 0 {
            return;
        }
        if Instant::now() >= deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for slot in slots.iter_mut() {
        if let Some(mut child) = slot.child.take() {
            tracing::warn!("{} did not stop within {timeout:?}; killing it", slot.plan.label);
            signal(&child, libc::SIGKILL);
            slot.last_exit = child.wait().ok();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
prefix = "front"
sensor = "sick-s300"
model = "m.onnx"
threads = 2
[source]
kind = "sequence"
path = "data/x"
loop = true
"#;

    fn config(stages: &str) -> Result<LaunchConfig> {
        LaunchConfig::from_toml(&format!("{BASE}{stages}"), Path::new("l.toml"))
    }

    #[test]
    fn placeholders_render() {
        let c = config("[[stage]]\nbinary = \"inference-worker\"\nargs = [\"--model\", \"{model}\", \"--shard={replica}/{replicas}\", \"{source}\"]\nreplicas = 2\n").unwrap();
        let args = c.render_args(&c.stages[0], 1).unwrap();
        assert_eq!(
            args,
            ["--prefix", "front", "--mode", "realtime", "--model", "m.onnx", "--shard=1/2", "--kind", "sequence", "--loop", "--path", "data/x"]
        );
        // `{screen}`: the model's own unless the config names one.
        let stage = "[[stage]]\nbinary = \"inference-worker\"\nargs = [\"--screen\", \"{screen}\"]\n";
        let c = config(stage).unwrap();
        assert_eq!(c.render_args(&c.stages[0], 0).unwrap()[4..], ["--screen", "model"]);
        let c = LaunchConfig::from_toml(&format!("screen = \"s.onnx,0.01\"\n{BASE}{stage}"), Path::new("l.toml")).unwrap();
        assert_eq!(c.render_args(&c.stages[0], 0).unwrap()[4..], ["--screen", "s.onnx,0.01"]);
    }

    #[test]
    fn config_errors_name_file_and_field() {
        let e = config("[[stage]]\nbinary = \"x\"\nargs = [\"{nope}\"]\n").unwrap_err().to_string();
        assert!(e.contains("l.toml") && e.contains("{nope}") && e.contains("stage 1 (x)"), "{e}");
        let e = config("[[stage]]\nbinary = \"x\"\nreplica = 2\n").unwrap_err().to_string();
        assert!(e.contains("l.toml") && e.contains("replica"), "{e}");
        let e = config("[[stage]]\nbinary = \"x\"\nreplicas = 0\n").unwrap_err().to_string();
        assert!(e.contains("replicas = 0"), "{e}");
        // `replicas = 1000000000000` had `plan` build a trillion processes' command lines
        // (`fuzz/corpus/launch_toml/review-replicas-1e12.toml`).
        let e = config("[[stage]]\nbinary = \"x\"\nreplicas = 1000000000000\n").unwrap_err().to_string();
        assert!(e.contains("replicas = 1000000000000") && e.contains("256"), "{e}");
        let e = config("").unwrap_err().to_string();
        assert!(e.contains("no [[stage]]"), "{e}");
        let e = LaunchConfig::from_toml(&format!("cpu_latency_us = 3000000000\n{BASE}[[stage]]\nbinary = \"x\"\n"), Path::new("l.toml")).unwrap_err().to_string();
        assert!(e.contains("l.toml") && e.contains("cpu_latency_us = 3000000000") && e.contains("2000000000"), "{e}");
        let e = LaunchConfig::from_toml(&format!("screen = \"s.onnx\"\n{BASE}[[stage]]\nbinary = \"x\"\n"), Path::new("l.toml")).unwrap_err().to_string();
        assert!(e.contains("l.toml") && e.contains("screen = 's.onnx'") && e.contains("M.onnx,MIN_FG"), "{e}");
        let e = LaunchConfig::from_toml(&format!("{}[[stage]]\nbinary = \"x\"\n", BASE.replace("front", "a b")), Path::new("l.toml")).unwrap_err().to_string();
        assert!(e.contains("prefix"), "{e}");
        let e = LaunchConfig::from_toml(&format!("{}\n[[stage]]\nbinary = \"x\"\n", BASE.replace("model = \"m.onnx\"", "")), Path::new("l.toml"))
            .map(|c| c.render_args(&StageConfig { args: vec!["{model}".into()], ..c.stages[0].clone() }, 0))
            .unwrap()
            .unwrap_err();
        assert!(e.contains("no model"), "{e}");
    }

    #[test]
    fn spin_us_reaches_every_child() {
        let c = LaunchConfig::from_toml(&format!("spin_us = 300\n{BASE}[[stage]]\nbinary = \"a\"\n[[stage]]\nbinary = \"b\"\nreplicas = 2\n"), Path::new("l.toml")).unwrap();
        let plans = plan(&c, Path::new("l.toml"), Path::new("/bin")).unwrap();
        assert_eq!(plans.len(), 3);
        assert!(plans.iter().all(|p| p.env.contains(&("DROW_SPIN_US".to_string(), "300".to_string()))), "{plans:#?}");
    }

    #[test]
    fn missing_binaries_are_named() {
        let c = config("[[stage]]\nbinary = \"scan-ingest\"\n[[stage]]\nbinary = \"cutout-builder\"\n").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("scan-ingest"), "").unwrap();
        let plans = plan(&c, Path::new("l.toml"), dir.path()).unwrap();
        assert_eq!(plans.len(), 2);
        let e = check_binaries(&plans, Path::new("l.toml")).unwrap_err().to_string();
        assert!(e.contains("cutout-builder") && !e.contains("scan-ingest ("), "{e}");
        assert!(e.contains("not built"), "{e}");
    }

    #[test]
    fn supervisor_restarts_failures_with_backoff_and_leaves_finished_processes() {
        let plans = vec![
            Planned {
                label: "fails.0".into(),
                program: "/bin/sh".into(),
                args: vec!["-c".into(), "exit 3".into()],
                env: vec![],
                when: RestartWhen::OnFailure,
                start: StartWhen::AtOnce,
            },
            Planned {
                label: "done.0".into(),
                program: "/bin/sh".into(),
                args: vec!["-c".into(), "exit 0".into()],
                env: vec![],
                when: RestartWhen::OnFailure,
                start: StartWhen::AtOnce,
            },
        ];
        let policy = RestartPolicy { initial_backoff_ms: 10, max_backoff_ms: 40, when: RestartWhen::OnFailure };
        let mut once = plans.clone();
        once[0].when = RestartWhen::Never;
        let summary = supervise(once, &policy, timeouts(1), || false).unwrap();
        assert!(summary.failed && !summary.stopped_by_signal);
        assert_eq!(summary.processes[0], ("fails.0".to_string(), 0, Some("exit code 3".to_string())));
        assert_eq!(summary.processes[1], ("done.0".to_string(), 0, Some("exit code 0".to_string())));

        // With on-failure the failing process is restarted until the set is stopped.
        let start = Instant::now();
        let summary = supervise(plans, &policy, timeouts(1), || start.elapsed() > Duration::from_millis(400)).unwrap();
        assert!(summary.stopped_by_signal);
        let restarts = summary.processes[0].1;
        // 10+20+40+40+... ms delays within 400 ms: several restarts, but far fewer than without backoff.
        assert!((3..=14).contains(&restarts), "{restarts} restarts");
        assert_eq!(summary.processes[1].1, 0, "a finished process is not restarted");
    }

    fn sh(label: &str, script: &str) -> Planned {
        Planned {
            label: label.into(),
            program: "/bin/sh".into(),
            args: vec!["-c".into(), script.into()],
            env: vec![],
            when: RestartWhen::OnFailure,
            start: StartWhen::AtOnce,
        }
    }

    fn timeouts(stop_s: u64) -> Timeouts {
        Timeouts { stop: Duration::from_secs(stop_s), ready: Duration::from_secs(10) }
    }

    /// A stage that says `READY=1` on its NOTIFY_SOCKET (as sd_notify does: one datagram) after
    /// `delay_s`, then runs on.
    fn says_ready_after(label: &str, delay_s: f64) -> Planned {
        let send = "import os, socket; s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM); s.sendto(b'STATUS=up\\nREADY=1\\n', os.environ['NOTIFY_SOCKET'])";
        sh(label, &format!("sleep {delay_s}; python3 -c \"{send}\" && exec sleep 30"))
    }

    /// A `when-ready` stage that writes the time it started (ns since the epoch) to `file`.
    fn source(file: &Path) -> Planned {
        Planned { start: StartWhen::WhenReady, ..sh("source.0", &format!("date +%s%N > {}; exec sleep 30", file.display())) }
    }

    fn epoch_ns() -> u128 {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
    }

    /// The instant (ns since the epoch) `file` recorded, if it has.
    fn started_at(file: &Path) -> Option<u128> {
        std::fs::read_to_string(file).ok().and_then(|t| t.trim().parse().ok())
    }

    #[test]
    fn the_source_starts_once_the_other_stages_say_they_are_ready() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("source-started");
        let policy = RestartPolicy::default();
        let begun = epoch_ns();
        let plans = vec![source(&file), says_ready_after("slow.0", 0.6), says_ready_after("quick.0", 0.1)];
        let watch = file.clone();
        let stop = move || started_at(&watch).is_some();
        let summary = supervise(plans, &policy, timeouts(2), stop).unwrap();
        assert!(summary.stopped_by_signal);
        let after_ms = (started_at(&file).unwrap() - begun) / 1_000_000;
        // Held for the slower of the two (0.6 s), and not for the 10 s timeout.
        assert!((600..5000).contains(&after_ms), "the source started {after_ms} ms after the set");
        // The shipped source is held back by default; the other stages are not.
        let stage = |binary: &str| StageConfig { binary: binary.into(), name: None, args: vec![], replicas: 1, restart: None, start: None };
        assert_eq!(stage("scan-ingest").start_when(), StartWhen::WhenReady);
        assert_eq!(stage("target/release/scan-ingest").start_when(), StartWhen::WhenReady);
        assert_eq!(stage("inference-worker").start_when(), StartWhen::AtOnce);
        assert_eq!(StageConfig { start: Some(StartWhen::AtOnce), ..stage("scan-ingest") }.start_when(), StartWhen::AtOnce);
    }

    #[test]
    fn a_stage_that_never_says_it_is_ready_holds_the_source_only_until_the_timeout() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("source-started");
        let begun = epoch_ns();
        let plans = vec![source(&file), sh("silent.0", "exec sleep 30")];
        let watch = file.clone();
        let timeouts = Timeouts { stop: Duration::from_secs(2), ready: Duration::from_millis(500) };
        supervise(plans, &RestartPolicy::default(), timeouts, move || started_at(&watch).is_some()).unwrap();
        let after_ms = (started_at(&file).unwrap() - begun) / 1_000_000;
        assert!((500..5000).contains(&after_ms), "the source started {after_ms} ms after the set");
        // A stage that has ended for good holds nobody: the source starts at once.
        let file = dir.path().join("second");
        let begun = epoch_ns();
        let plans = vec![source(&file), Planned { when: RestartWhen::Never, ..sh("done.0", "exit 0") }];
        let watch = file.clone();
        // A long timeout, so that a busy CI machine's slow process starts are not mistaken for it.
        let timeouts = Timeouts { ready: Duration::from_secs(5), ..timeouts };
        supervise(plans, &RestartPolicy::default(), timeouts, move || started_at(&watch).is_some()).unwrap();
        let after_ms = (started_at(&file).unwrap() - begun) / 1_000_000;
        assert!(after_ms < 4000, "the source started {after_ms} ms after the set, not before the 5 s timeout");
    }

    #[test]
    fn the_same_start_up_failure_again_stops_the_set_with_its_error() {
        let plans = vec![sh("broken.0", "echo 'sh: error: model m.onnx: No such file' >&2; exit 78"), sh("healthy.0", "exec sleep 30")];
        let policy = RestartPolicy { initial_backoff_ms: 10, max_backoff_ms: 40, when: RestartWhen::OnFailure };
        let start = Instant::now();
        let e = supervise(plans, &policy, timeouts(2), || start.elapsed() > Duration::from_secs(20)).unwrap_err().to_string();
        assert!(e.contains("broken.0 cannot start") && e.contains("model m.onnx: No such file") && e.contains("3 times"), "{e}");
        assert!(start.elapsed() < Duration::from_secs(5), "stopped at once, not after the deadline: {:?}", start.elapsed());
        // A refused command line (clap's usage error, exit 2) cannot heal either.
        let plans = vec![sh("usage.0", "echo \"error: unexpected argument '--bogus' found\" >&2; exit 2")];
        let e = supervise(plans, &policy, timeouts(2), || start.elapsed() > Duration::from_secs(20)).unwrap_err().to_string();
        assert!(e.contains("usage.0 cannot start: unexpected argument '--bogus' found"), "{e}");
    }

    #[test]
    fn start_up_failures_that_change_or_a_crash_later_are_restarted() {
        // A different error each time (the cause may be healing: a peer coming up) is retried.
        let changing = sh("changing.0", "echo \"sh: error: attempt $(date +%s%N)\" >&2; exit 78");
        // An error after start-up (exit 1) is an ordinary crash: restarted with backoff.
        let crashing = sh("crashing.0", "echo 'sh: error: lost the peer' >&2; exit 1");
        let policy = RestartPolicy { initial_backoff_ms: 10, max_backoff_ms: 40, when: RestartWhen::OnFailure };
        let start = Instant::now();
        let summary = supervise(vec![changing, crashing], &policy, timeouts(1), || start.elapsed() > Duration::from_millis(500)).unwrap();
        assert!(summary.stopped_by_signal);
        assert!(summary.processes.iter().all(|p| p.1 >= STARTUP_ATTEMPTS), "{:?}", summary.processes);
    }
}
