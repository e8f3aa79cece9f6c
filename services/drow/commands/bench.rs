//! `drow bench`: the detector's speed on this machine, every shipped model (or the ones named)
//! on the same simulated scans, at each thread count: the whole `drow detect` step per scan
//! (cutouts and network, then voting), its rate, the beams the network evaluated, and the CPU
//! it ran on — the rows of the README's speed table.

use drow_core::dataset::{Scan, Sequence};
use drow_core::model::resolve_model_path;
use drow_core::sensor::SensorProfile;
use drow_runtime::detector::{Detector, Prediction};
use drow_runtime::model::{DrowModel, GateArgs};
use drow_runtime::runtime::{Device, RuntimeOptions};
use drow_service::profile::percentile;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// The shipped models, fastest first.
const SHIPPED: [&str; 4] = ["drow3-t1-int8", "drow3-t1", "drow3-lf-t5-int8", "drow3-lf-t5"];

#[derive(clap::Args)]
pub struct Args {
    /// Models (files or shipped names) [default: every shipped model].
    #[arg(long, value_name = "M", num_args = 1.., value_delimiter = ',')]
    models: Vec<String>,
    /// ONNX Runtime intra-op thread counts to measure.
    #[arg(long, value_name = "N", num_args = 1.., value_delimiter = ',', default_values_t = [1usize, 2])]
    threads: Vec<usize>,
    /// Scans timed per model and thread count.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Scans run first and not timed (ONNX Runtime's first runs allocate).
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Sensor profile of the simulated scans (name or TOML).
    #[arg(long, default_value = "sick-s300")]
    sensor: String,
    /// World preset or TOML of the simulated scans.
    #[arg(long, default_value = "care-home-aisle")]
    world: String,
    #[arg(long, value_enum, default_value_t = Device::Cpu)]
    device: Device,
    #[command(flatten)]
    gate: GateArgs,
    /// Also write the rows as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// One measured row.
#[derive(Serialize)]
struct Row {
    model: String,
    precision: String,
    time_steps: usize,
    threads: usize,
    frames: usize,
    p50_ms: f64,
    p90_ms: f64,
    mean_ms: f64,
    hz: f64,
    voting_ms: f64,
    beams: usize,
    /// Mean beams per scan that went through the network (the beam gate's share).
    beams_evaluated: f64,
    /// The beam gate in use (`None`: every beam evaluated).
    gate: Option<drow_core::gate::BeamGate>,
    /// The screening network in use and its threshold, and the mean beams per scan it ran on.
    screen: Option<drow_core::gate::ScreenSpec>,
    beams_screened: f64,
}

/// The machine, as the speed table names it.
#[derive(Serialize)]
struct Machine {
    cpu: String,
    cores: usize,
    /// The features that decide ONNX Runtime's kernels (AVX2: fp32, int8 via u8s8; AVX-512,
    /// VNNI, AMX), as this process sees them.
    isa: Vec<&'static str>,
    /// `DROW_CPU_LEVEL`, where it hides some of them.
    cpu_level: Option<&'static str>,
}

fn machine() -> anyhow::Result<Machine> {
    let level = drow_runtime::cpu_level::apply_from_env()?;
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = info.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string());
    Ok(Machine {
        cpu: cpu.filter(|c| !c.is_empty()).unwrap_or_else(|| "unknown CPU".into()),
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        isa: drow_runtime::cpu_level::visible_isa(),
        cpu_level: level.map(|l| l.name()),
    })
}

fn simulated(sensor: &SensorProfile, world: &str, frames: usize) -> anyhow::Result<Sequence> {
    let world = drow_sim::WorldConfig::load(world)?;
    let mut sim = drow_sim::Simulator::new(&world, sensor.clone(), 1);
    let steps: Vec<_> = (0..frames).map(|_| sim.step()).collect();
    let odom = Some(steps.iter().map(|f| f.odom).collect());
    let scans = steps.into_iter().map(|f| Scan { seq: f.seq, time: f.time, ranges: f.ranges }).collect();
    Ok(Sequence { name: "bench".into(), prefix: PathBuf::from("bench"), sensor: sensor.clone(), scans, labels: Default::default(), odom })
}

fn measure(path: &std::path::Path, threads: usize, device: Device, gate: &GateArgs, seq: &Sequence, warmup: usize) -> anyhow::Result<Row> {
    let mut model = DrowModel::load(path, &RuntimeOptions { threads, device, ..Default::default() })?;
    gate.apply(&mut model)?;
    let gate = model.gate().cloned();
    let screen = model.screen().map(|(path, spec)| drow_core::gate::ScreenSpec { model: path.display().to_string(), ..spec.clone() });
    let meta = model.meta().clone();
    let mut detector = Detector::new(model, None)?;
    let mut builder = detector.builder_for(seq)?;
    let (mut pred, mut dets) = (Prediction::default(), Vec::new());
    let (mut totals, mut voting) = (Vec::new(), Vec::new());
    let mut before = Default::default();
    for row in 0..seq.scans.len() {
        if row == warmup {
            before = detector.model().gate_count();
        }
        let t0 = Instant::now();
        detector.predict_row(&mut builder, seq, row, &mut pred)?;
        let t1 = Instant::now();
        detector.vote(seq, row, &pred, &mut dets)?;
        let t2 = Instant::now();
        if row >= warmup {
            totals.push((t2 - t0).as_nanos() as u64);
            voting.push((t2 - t1).as_nanos() as u64);
        }
    }
    let after = detector.model().gate_count();
    let per_scan = |a: u64, b: u64| (a - b) as f64 / totals.len().max(1) as f64;
    let (beams_evaluated, beams_screened) = (per_scan(after.evaluated, before.evaluated), per_scan(after.screened, before.screened));
    totals.sort_unstable();
    let mean_ms = |v: &[u64]| v.iter().sum::<u64>() as f64 * 1e-6 / v.len() as f64;
    let mean = mean_ms(&totals);
    Ok(Row {
        model: path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned()),
        precision: meta.quantization.clone().unwrap_or_else(|| "fp32".into()),
        time_steps: meta.cutout.time_steps,
        threads,
        frames: totals.len(),
        p50_ms: percentile(&totals, 50.0) as f64 * 1e-6,
        p90_ms: percentile(&totals, 90.0) as f64 * 1e-6,
        mean_ms: mean,
        hz: 1e3 / mean,
        voting_ms: mean_ms(&voting),
        beams: seq.sensor.n_beams,
        beams_evaluated,
        gate,
        screen,
        beams_screened,
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.frames >= 1, "--frames must be at least 1");
    anyhow::ensure!(args.threads.iter().all(|&t| t >= 1), "--threads: counts of at least 1 (0 would be ONNX Runtime's default, which differs between machines)");
    let names: Vec<String> = if args.models.is_empty() { SHIPPED.iter().map(|s| s.to_string()).collect() } else { args.models.clone() };
    let paths: Vec<PathBuf> = names.iter().map(|n| resolve_model_path(n)).collect();
    if let Some((name, path)) = names.iter().zip(&paths).find(|(_, p)| !p.exists()) {
        anyhow::bail!("model {name}: {} does not exist", path.display());
    }
    let sensor = SensorProfile::load(&args.sensor)?;
    let seq = simulated(&sensor, &args.world, args.frames + args.warmup)?;
    let m = machine()?;
    println!(
        "drow bench: {} scans of a simulated {} ({} beams, {:.1} Hz), world {}, {} warm-up scans left out",
        args.frames, sensor.name, sensor.n_beams, sensor.rate_hz, args.world, args.warmup
    );
    let isa = if m.isa.is_empty() { "no AVX2".to_string() } else { m.isa.join(" ") };
    let level = m.cpu_level.map_or_else(String::new, |l| format!(" (DROW_CPU_LEVEL={l}: what is above it hidden from ONNX Runtime)"));
    println!("machine: {}, {} cores, {isa}{level}", m.cpu, m.cores);
    println!(
        "{:<22} {:<9} {:>2} {:>7} {:>9} {:>9} {:>7} {:>10} {:>17} {:>10}",
        "model", "precision", "T", "threads", "p50 ms", "p90 ms", "Hz", "voting ms", "beams evaluated", "gate"
    );
    let mut rows = Vec::new();
    for path in &paths {
        for &threads in &args.threads {
            let r = measure(path, threads, args.device, &args.gate, &seq, args.warmup)?;
            // step m, width m, stride: the `--gate` value that gives it.
            let mut gate = r.gate.as_ref().map_or_else(|| "off".to_string(), |g| format!("{},{},{}", g.min_step_m, g.max_width_m, g.stride));
            if let Some(s) = &r.screen {
                // The `--screen` value that gives it, and the beams it ran on.
                let name = std::path::Path::new(&s.model).file_stem().map_or_else(|| s.model.clone(), |n| n.to_string_lossy().into_owned());
                gate = format!("{gate}, screen {name},{} ({:.1} beams)", s.min_foreground, r.beams_screened);
            }
            println!(
                "{:<22} {:<9} {:>2} {:>7} {:>9.1} {:>9.1} {:>7.1} {:>10.2} {:>9.1} of {:<4} {:>10}",
                r.model, r.precision, r.time_steps, r.threads, r.p50_ms, r.p90_ms, r.hz, r.voting_ms, r.beams_evaluated, r.beams, gate
            );
            rows.push(r);
        }
    }
    if m.cpu_level.is_some() {
        // Each one is a trap; a count that grew with the frames would be a cost in the rows.
        println!("cpuid instructions emulated: {}", drow_runtime::cpu_level::emulated_cpuid_count());
    }
    if let Some(path) = &args.json {
        let doc = serde_json::json!({ "machine": m, "sensor": sensor.name, "world": args.world, "rows": rows });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n").map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(())
}
