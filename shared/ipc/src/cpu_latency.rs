//! The CPU wake-up latency a latency-sensitive process asks of the kernel.

use drow_core::error::{Error, Result};

/// A request to the kernel that idle CPUs wake within `us` microseconds (PM QoS,
/// `/dev/cpu_dma_latency`), held while the value lives: a launch config's `cpu_latency_us`,
/// `drow launch --cpu-latency-us`, or a consumer's own.
///
/// Why: a stage that sleeps between frames is woken by the frame's notification, and a CPU in a
/// deep idle state (a halted vCPU, a core in C6) takes tens to hundreds of microseconds to wake:
/// on this project's VMs that wake-up is most of a hop (`cargo bench --bench pipeline`). With 0,
/// idle CPUs poll instead (the cpuidle governors pick their polling state), at the cost of
/// power: they no longer sleep. Writing the device takes root, or a udev rule such as
/// `KERNEL=="cpu_dma_latency", GROUP="robot", MODE="0660"`.
pub struct CpuLatencyRequest {
    _device: std::fs::File,
}

impl CpuLatencyRequest {
    /// The kernel's PM QoS device.
    pub const DEVICE: &'static str = "/dev/cpu_dma_latency";
    /// The largest request the kernel takes (its "no constraint" value).
    pub const MAX_US: u32 = 2_000_000_000;

    /// Holds the request until the value is dropped (closing the device withdraws it).
    pub fn hold(us: u32) -> Result<Self> {
        use std::io::Write;
        let fail = |e: std::io::Error| {
            Error::Invalid(format!(
                "cpu_latency_us = {us}: cannot write {} ({e}): it takes root, or a udev rule giving this user write access \
                 (KERNEL==\"cpu_dma_latency\", GROUP=\"...\", MODE=\"0660\"); or leave cpu_latency_us out",
                Self::DEVICE
            ))
        };
        let mut device = std::fs::OpenOptions::new().write(true).open(Self::DEVICE).map_err(fail)?;
        // The kernel reads one native-endian s32.
        device.write_all(&(us as i32).to_ne_bytes()).map_err(fail)?;
        tracing::info!("holding a CPU wake-up latency of {us} us ({})", Self::DEVICE);
        Ok(CpuLatencyRequest { _device: device })
    }

    /// Holds the request that the environment variable `var` names in microseconds, if it is
    /// set (the benches' `*_CPU_LATENCY_US`): the value and the request.
    pub fn hold_from_env(var: &str) -> Result<Option<(u32, Self)>> {
        let Ok(text) = std::env::var(var) else { return Ok(None) };
        let us = text.parse::<u32>().map_err(|e| Error::Invalid(format!("{var}={text}: not microseconds ({e})")))?;
        Ok(Some((us, Self::hold(us)?)))
    }

    /// The machine's current latency limit (the smallest request held), us, if it can be read.
    pub fn current() -> Option<u32> {
        use std::io::Read;
        let mut value = [0u8; 4];
        std::fs::File::open(Self::DEVICE).and_then(|mut f| f.read_exact(&mut value)).ok()?;
        u32::try_from(i32::from_ne_bytes(value)).ok()
    }
}
