//! A service set that a command runs itself (`drow demo`, `drow soak`): planned from an
//! embedded launch config and supervised in a thread while the command listens to its topics.

use anyhow::Context;
use drow_ipc::transport::shutdown_requested;
use drow_service::launch::{check_binaries, plan, sibling_dir, supervise, LaunchConfig, LaunchSummary, Planned};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// The set's processes, their binaries checked (from `bin_dir`, or next to this `drow`), with
/// the services' own logs down to warnings unless `DROW_LOG` says otherwise.
pub fn prepare(config: &LaunchConfig, config_path: &Path, bin_dir: Option<PathBuf>) -> anyhow::Result<Vec<Planned>> {
    let bin_dir = match bin_dir {
        Some(d) => d,
        None => sibling_dir()?,
    };
    let mut plans = plan(config, config_path, &bin_dir)?;
    check_binaries(&plans, config_path)?;
    if std::env::var_os("DROW_LOG").is_none() {
        for p in &mut plans {
            p.env.push(("DROW_LOG".into(), "warn".into()));
        }
    }
    drow_ipc::transport::install_signal_handler();
    Ok(plans)
}

/// A supervised set, until [`Running::finish`] (or a signal).
pub struct Running {
    stop: Arc<AtomicBool>,
    supervisor: JoinHandle<drow_core::Result<LaunchSummary>>,
}

/// Starts supervising `plans` with the config's restart policy (and its CPU latency request,
/// held until the set stops).
pub fn start(plans: Vec<Planned>, config: &LaunchConfig) -> anyhow::Result<Running> {
    let cpu_latency = config.hold_cpu_latency()?;
    let stop = Arc::new(AtomicBool::new(false));
    let (flag, policy, timeouts) = (stop.clone(), config.restart.clone(), config.timeouts());
    let supervisor = std::thread::spawn(move || {
        let _cpu_latency = cpu_latency;
        supervise(plans, &policy, timeouts, move || flag.load(Ordering::Relaxed) || shutdown_requested())
    });
    Ok(Running { stop, supervisor })
}

impl Running {
    /// True once the supervisor ended on its own (the set stopped).
    pub fn is_finished(&self) -> bool {
        self.supervisor.is_finished()
    }

    /// Stops the set and returns what the supervisor saw.
    pub fn finish(self, what: &str) -> anyhow::Result<LaunchSummary> {
        self.stop.store(true, Ordering::Relaxed);
        let summary = self.supervisor.join().map_err(|_| anyhow::anyhow!("the supervisor thread panicked"))?;
        summary.with_context(|| format!("supervising the {what} set"))
    }
}
