//! Every model under `models/` (or `DROW_MODELS_DIR`) through the Rust runtime on its parity
//! input equals the PyTorch outputs recorded at export.
//!
//! Tolerance: fp32 models 1e-4 on probabilities and votes. int8 models are compared with the
//! same PyTorch fp32 outputs, within the deviation their export measured with ONNX Runtime
//! from Python (`metrics.parity_max_abs_deviation` in their metadata) plus 0.01: the Rust
//! side runs the same ONNX Runtime, whose int8 kernels differ by CPU (VNNI, AMX or neither) but
//! add the 7-bit weights' products exactly on all of them. A model that saturates on this CPU
//! (8-bit weights without VNNI: 0.92 against 0.41 recorded for the old `drow3-lf-t5-int8`)
//! fails.

use drow_io::npy;
use std::path::{Path, PathBuf};
use super::common::{load, repo};

const FP32_TOLERANCE: f64 = 1e-4;
/// Rounding of int8 kernels that differ between CPUs.
const INT8_SLACK: f64 = 0.01;

/// `NAME.parity-KIND.npy` beside `NAME.onnx`.
fn parity_file(model: &Path, kind: &str) -> PathBuf {
    let stem = model.file_stem().unwrap().to_string_lossy();
    model.with_file_name(format!("{stem}.parity-{kind}.npy"))
}

fn max_abs_diff(a: &[f32], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).abs()).fold(0.0, f64::max)
}

/// Runs `model` on its parity input and checks both outputs; returns the deviations.
pub fn check_parity(model: &Path) -> (f64, f64) {
    let mut m = load(model).unwrap_or_else(|e| panic!("{e}"));
    let read = |kind| {
        let p = parity_file(model, kind);
        npy::read(&p).unwrap_or_else(|e| panic!("{}: parity file of a shipped model: {e}", p.display()))
    };
    let (input, probs_ref, votes_ref) = (read("input"), read("probs"), read("votes"));
    let (t, s) = (m.meta().cutout.time_steps, m.meta().cutout.samples);
    let data = input.to_f32();
    // A memory model's (DR-SPAAM's) parity input is one scan sequence [1, H, N, S]: its scans
    // run one call each, oldest first, and the last one's outputs are recorded.
    let (n, scans) = if m.has_memory() {
        assert!(input.shape.len() == 4 && input.shape[0] == 1 && input.shape[3] == s, "{}: parity input shape {:?}", model.display(), input.shape);
        (input.shape[2], data.chunks_exact(input.shape[2] * s).collect::<Vec<_>>())
    } else {
        assert_eq!(input.shape, vec![input.shape[0], t, s], "{}: parity input shape", model.display());
        (input.shape[0], vec![data.as_slice()])
    };
    assert_eq!((probs_ref.shape.as_slice(), votes_ref.shape.as_slice()), ([n, 4].as_slice(), [n, 2].as_slice()));
    let (mut probs, mut votes) = (vec![0f32; n * 4], vec![0f32; n * 2]);
    for scan in scans {
        m.infer(scan, n, &mut probs, &mut votes).unwrap();
    }
    let dev = (max_abs_diff(&probs, &probs_ref.data), max_abs_diff(&votes, &votes_ref.data));
    let (tol_probs, tol_votes) = match m.meta().quantization {
        None => (FP32_TOLERANCE, FP32_TOLERANCE),
        Some(_) => {
            let recorded = &m.meta().metrics["parity_max_abs_deviation"];
            let get = |k: &str| {
                recorded[k].as_f64().unwrap_or_else(|| panic!("{}: quantised model without metrics.parity_max_abs_deviation.{k}", model.display()))
            };
            (get("probs") + INT8_SLACK, get("votes") + INT8_SLACK)
        }
    };
    assert!(
        dev.0 <= tol_probs && dev.1 <= tol_votes,
        "{}: Rust runtime deviates from PyTorch by probs {:.2e} (allowed {tol_probs:.2e}), votes {:.2e} (allowed {tol_votes:.2e})",
        model.display(),
        dev.0,
        dev.1
    );
    dev
}

#[test]
fn shipped_models_match_their_pytorch_outputs() {
    let dir = std::env::var_os("DROW_MODELS_DIR").map(PathBuf::from).unwrap_or_else(|| repo().join("models"));
    let mut models: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "onnx")).collect())
        .unwrap_or_default();
    models.sort();
    // Which kernels ONNX Runtime could pick here (the runs below read this line), after
    // `DROW_CPU_LEVEL` where it is set, as loading ONNX Runtime applies it.
    drow_runtime::cpu_level::apply_from_env().unwrap_or_else(|e| panic!("{e}"));
    eprintln!("{CPU_LINE} {}", drow_runtime::cpu_level::visible_isa().join(" "));
    if models.is_empty() {
        eprintln!("SKIPPED shipped_models_match_their_pytorch_outputs: no *.onnx in {}", dir.display());
        return;
    }
    for model in &models {
        let (p, v) = check_parity(model);
        eprintln!("{}: parity probs {p:.2e}, votes {v:.2e}", model.display());
    }
}

/// Starts the line that names the CPU features the parity run saw.
const CPU_LINE: &str = "parity CPU features:";

/// The emulated CPU: AMD's Zen 2 as QEMU models it (AVX2 and FMA, no AVX-512, no VNNI), the
/// kind of robot PC whose int8 kernels saturate 8-bit weights.
const EMULATED_CPU: &str = "EPYC-Rome";

/// Runs the test above in `cmd` (this test binary, under an emulator or a hidden CPU level) and
/// checks that it saw AVX2 but no AVX-512 or VNNI and passed; returns its per-model lines.
fn parity_elsewhere(mut cmd: std::process::Command, what: &str) -> Vec<String> {
    let out = cmd
        .args(["--exact", "parity::shipped_models_match_their_pytorch_outputs", "--nocapture", "--test-threads", "1"])
        .output()
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let features = text.lines().find(|l| l.starts_with(CPU_LINE)).unwrap_or_else(|| panic!("{what} printed no '{CPU_LINE}' line:\n{text}"));
    let seen: Vec<&str> = features[CPU_LINE.len()..].split_whitespace().collect();
    for absent in ["avx512f", "avx512_vnni", "avx_vnni", "amx_int8"] {
        assert!(!seen.contains(&absent), "{what} still offers more than AVX2 ({features})");
    }
    assert!(seen.contains(&"avx2"), "{what}: {features}");
    let report: Vec<String> = text.lines().filter(|l| l.contains(": parity probs") || l.contains("deviates")).map(String::from).collect();
    assert!(out.status.success() && text.contains("1 passed"), "{what} ({features}):\n{}\n{text}", report.join("\n"));
    eprintln!("{what} ({features}):\n{}", report.join("\n"));
    report
}

/// The kernels of a CPU without AVX-512 or VNNI, two ways where this machine has them: QEMU's
/// user-mode emulation of a Zen 2 (every instruction emulated, about a minute), and this CPU
/// with AVX-512 and VNNI hidden from the process (`DROW_CPU_LEVEL=x86-64-v3`, CPUID faulting,
/// native speed: how `drow bench` measures such a CPU's speed). Both must pass, and where both
/// ran on an AMD host they must give the same outputs, which shows the hidden level picks a Zen
/// 2's kernels.
#[test]
fn shipped_models_match_their_pytorch_outputs_on_a_cpu_without_avx512_or_vnni() {
    let qemu = std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()).map(|d| d.join("qemu-x86_64")).find(|p| p.exists());
    let emulated = match qemu {
        Some(qemu) => {
            let mut cmd = std::process::Command::new(qemu);
            cmd.args(["-cpu", EMULATED_CPU]).arg(std::env::current_exe().unwrap()).env_remove(drow_runtime::cpu_level::ENV_VAR);
            Some(parity_elsewhere(cmd, &format!("an emulated {EMULATED_CPU}")))
        }
        None => {
            eprintln!("SKIPPED the emulated-CPU parity check: no qemu-x86_64 on PATH (scripts/setup.sh --test installs Debian's qemu-user)");
            None
        }
    };
    // Hiding can only take features away: a host without AVX2 (an Ivy Bridge faults CPUID too)
    // cannot show ONNX Runtime an AVX2 CPU.
    let can_hide = drow_runtime::cpu_level::cpuid_faulting().and_then(|()| match drow_runtime::cpu_level::visible_isa().contains(&"avx2") {
        true => Ok(()),
        false => Err(drow_core::error::Error::Invalid("this CPU has no AVX2 to keep".into())),
    });
    let hidden = match can_hide {
        Ok(()) => {
            let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
            cmd.env(drow_runtime::cpu_level::ENV_VAR, "x86-64-v3");
            Some(parity_elsewhere(cmd, "this CPU with DROW_CPU_LEVEL=x86-64-v3"))
        }
        Err(e) => {
            eprintln!("SKIPPED the parity check with AVX-512 and VNNI hidden: {e}");
            None
        }
    };
    // Kernels are chosen by feature bits; only on a host of the emulated CPU's vendor is nothing
    // else (a vendor's own tuning) left to differ.
    if let (Some(emulated), Some(hidden)) = (emulated, hidden) {
        if host_vendor() == EMULATED_VENDOR {
            assert_eq!(hidden, emulated, "DROW_CPU_LEVEL=x86-64-v3 here and an emulated {EMULATED_CPU} ran different kernels");
        } else {
            eprintln!("not compared: this {} host and the emulated {EMULATED_VENDOR} CPU", host_vendor());
        }
    }
}

/// The vendor string of QEMU's `EPYC-Rome`.
const EMULATED_VENDOR: &str = "AuthenticAMD";

/// This CPU's vendor string (CPUID leaf 0: EBX, EDX, ECX).
fn host_vendor() -> String {
    #[allow(unused_unsafe)]
    // SAFETY: cpuid leaf 0 exists on every x86-64 CPU.
    let r = unsafe { std::arch::x86_64::__cpuid(0) };
    [r.ebx, r.edx, r.ecx].iter().flat_map(|w| w.to_le_bytes()).map(char::from).collect()
}
