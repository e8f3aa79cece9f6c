//! Running ONNX Runtime's kernels of a smaller CPU on this one: `DROW_CPU_LEVEL=x86-64-v3`
//! hides AVX-512, VNNI and AMX from the process, so that ONNX Runtime (MLAS) picks the kernels it
//! picks on an AVX2 robot PC (AMD Zen 2/3, Intel before Ice Lake), at this CPU's clock;
//! `x86-64-v4` keeps AVX-512 and hides VNNI, BF16, FP16 and AMX (Intel Skylake-SP). Both are the
//! CPUs on which int8 convolutions multiply through `vpmaddubsw`, which saturates with 8-bit
//! weights, and on which issue 22's speed goals are set. `x86-64-v3+avxvnni` keeps AVX-VNNI,
//! as Intel's Core CPUs since Alder Lake have it without AVX-512.
//!
//! How: CPUID faulting (`arch_prctl(ARCH_SET_CPUID, 0)`; Linux shows `cpuid_fault` among
//! `/proc/cpuinfo`'s flags where the CPU and kernel have it: Intel since Ivy Bridge, recent AMD,
//! KVM guests of either). Every `cpuid` of the thread and of the threads it
//! starts afterwards then raises SIGSEGV; the handler executes the instruction with faulting
//! briefly off, clears the hidden feature bits and steps over it. MLAS and cpuinfo read CPUID
//! once, when ONNX Runtime is loaded, so the cost is a few microseconds at start-up (see
//! [`emulated_cpuid_count`]). Written by hand: no crate does CPUID faulting, and it needs the
//! signal context's registers. What it cannot hide: glibc chose its string functions at
//! process start, and `/proc/cpuinfo` still lists every flag; what it hides is what a
//! program learns from `cpuid`, which is how ONNX Runtime chooses its kernels.
//!
//! [`apply_from_env`] is called where ONNX Runtime is loaded ([`crate::runtime::environment`]),
//! so every process that runs a model honours the variable, the services a launcher starts
//! included (it is inherited; `execve` resets faulting, and each process applies it again).

use drow_core::error::{Error, Result};

/// The environment variable that names the level.
pub const ENV_VAR: &str = "DROW_CPU_LEVEL";

/// Which CPU features the process may see.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CpuLevel {
    /// AVX2, FMA and below (x86-64-v3): no AVX-512, no VNNI (AVX-512 or AVX), no AMX.
    X86_64V3,
    /// x86-64-v3 with AVX-VNNI (the VEX form, 256 bits): Intel's Core CPUs since Alder Lake,
    /// common in robot PCs, which have it but no AVX-512.
    X86_64V3AvxVnni,
    /// AVX-512 F/CD/BW/DQ/VL (x86-64-v4), without VNNI, BF16, FP16, IFMA, VBMI or AMX.
    X86_64V4,
}

impl CpuLevel {
    /// The level named by `value` (`x86-64-v3`, `x86-64-v4`).
    pub fn parse(value: &str) -> Result<Self> {
        match value {
            "x86-64-v3" => Ok(Self::X86_64V3),
            "x86-64-v3+avxvnni" => Ok(Self::X86_64V3AvxVnni),
            "x86-64-v4" => Ok(Self::X86_64V4),
            other => Err(Error::Invalid(format!(
                "{ENV_VAR}={other:?}: not a CPU level this build can emulate (x86-64-v3: AVX2 without AVX-512 or VNNI; \
                 x86-64-v3+avxvnni: the same with AVX-VNNI; x86-64-v4: AVX-512 without VNNI)"
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::X86_64V3 => "x86-64-v3",
            Self::X86_64V3AvxVnni => "x86-64-v3+avxvnni",
            Self::X86_64V4 => "x86-64-v4",
        }
    }

    /// Bits to clear in leaf 7's (EBX, ECX, EDX) of sub-leaf 0 and (EAX, EDX) of sub-leaf 1.
    fn hidden(self) -> Hidden {
        // Leaf 7.0 EBX: AVX512F 16, DQ 17, IFMA 21, PF 26, ER 27, CD 28, BW 30, VL 31.
        let avx512_base = bits(&[16, 17, 28, 30, 31]);
        let ebx_extra = bits(&[21, 26, 27]);
        // Leaf 7.0 ECX: VBMI 1, VBMI2 6, VNNI 11, BITALG 12, VPOPCNTDQ 14.
        let ecx = bits(&[1, 6, 11, 12, 14]);
        // Leaf 7.0 EDX: 4VNNIW 2, 4FMAPS 3, VP2INTERSECT 8, AMX-BF16 22, FP16 23, AMX-TILE 24, AMX-INT8 25.
        let edx = bits(&[2, 3, 8, 22, 23, 24, 25]);
        // Leaf 7.1 EAX: AVX-VNNI 4, AVX512-BF16 5, AMX-FP16 21, AVX-IFMA 23;
        // EDX: AVX-VNNI-INT8 4, AVX-NE-CONVERT 5, AMX-COMPLEX 8, AVX-VNNI-INT16 10, AVX10 19, APX 21.
        let avx_vnni = bits(&[4]);
        let sub1_eax = bits(&[5, 21, 23]) | if self == Self::X86_64V3AvxVnni { 0 } else { avx_vnni };
        let sub1_edx = bits(&[4, 5, 8, 10, 19, 21]);
        let ebx = match self {
            Self::X86_64V3 | Self::X86_64V3AvxVnni => avx512_base | ebx_extra,
            Self::X86_64V4 => ebx_extra,
        };
        Hidden { ebx, ecx, edx, sub1_eax, sub1_edx }
    }

    /// The level `DROW_CPU_LEVEL` names (`None` where it is unset or empty).
    pub fn from_env() -> Result<Option<Self>> {
        match std::env::var(ENV_VAR) {
            Ok(v) if !v.is_empty() => Self::parse(&v).map(Some),
            Ok(_) | Err(std::env::VarError::NotPresent) => Ok(None),
            Err(std::env::VarError::NotUnicode(v)) => Err(Error::Invalid(format!("{ENV_VAR}={v:?}: not UTF-8"))),
        }
    }
}

const fn bits(list: &[u32]) -> u32 {
    let mut mask = 0;
    let mut i = 0;
    while i < list.len() {
        mask |= 1 << list[i];
        i += 1;
    }
    mask
}

#[derive(Clone, Copy)]
struct Hidden {
    ebx: u32,
    ecx: u32,
    edx: u32,
    sub1_eax: u32,
    sub1_edx: u32,
}

/// Applies `DROW_CPU_LEVEL` to the calling thread and the threads it starts from now on;
/// returns the level applied. Idempotent. An error where the variable names no level or this
/// CPU or kernel cannot fault CPUID (it does not heal by retrying).
pub fn apply_from_env() -> Result<Option<CpuLevel>> {
    let Some(level) = CpuLevel::from_env()? else { return Ok(None) };
    imp::apply(level)?;
    Ok(Some(level))
}

/// Whether this CPU and kernel can fault CPUID, which hiding features needs (an error saying
/// why not otherwise).
pub fn cpuid_faulting() -> Result<()> {
    imp::probe()
}

/// How many `cpuid` instructions the handler has emulated in this process (0 where no level is
/// applied): start-up only, where nothing reads CPUID on the hot path.
pub fn emulated_cpuid_count() -> u64 {
    imp::count()
}

/// The features that decide ONNX Runtime's kernels, as this process sees them through `cpuid`
/// (hidden ones absent), named as `/proc/cpuinfo` names them.
pub fn visible_isa() -> Vec<&'static str> {
    imp::visible_isa()
}

#[cfg(all(target_os = "linux", target_arch = "x86_64"))]
mod imp {
    use super::{CpuLevel, Hidden, ENV_VAR};
    use drow_core::error::{Error, Result};
    use std::arch::x86_64::{CpuidResult, __cpuid_count};
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::{Mutex, OnceLock};

    const ARCH_GET_CPUID: libc::c_int = 0x1011;
    const ARCH_SET_CPUID: libc::c_int = 0x1012;

    /// The bits the handler clears, set once before it is installed (one level per process).
    static HIDDEN: OnceLock<Hidden> = OnceLock::new();
    static LEVEL: Mutex<Option<CpuLevel>> = Mutex::new(None);
    static EMULATED: AtomicU64 = AtomicU64::new(0);
    /// The SIGSEGV action before ours (Rust's stack-overflow handler, or the default), for
    /// every fault that is not a `cpuid`; set before the handler is installed.
    static PREVIOUS: OnceLock<libc::sigaction> = OnceLock::new();

    fn set_faulting(on: bool) -> libc::c_long {
        // SAFETY: arch_prctl with an integer argument changes only this thread's CPUID faulting.
        unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_SET_CPUID, if on { 0 } else { 1 }) }
    }

    pub fn apply(level: CpuLevel) -> Result<()> {
        let mut installed = LEVEL.lock().unwrap_or_else(|e| e.into_inner());
        let first = match *installed {
            Some(l) if l != level => {
                return Err(Error::Invalid(format!("{ENV_VAR}: {} applied already, cannot switch to {}", l.name(), level.name())))
            }
            Some(_) => false,
            None => {
                probe()?;
                let _ = HIDDEN.set(level.hidden());
                install_handler()?;
                *installed = Some(level);
                true
            }
        };
        if set_faulting(true) < 0 {
            return Err(unsupported());
        }
        if first {
            tracing::info!("{ENV_VAR}={}: ONNX Runtime sees this CPU as {}", level.name(), visible_isa().join(" "));
        }
        Ok(())
    }

    pub fn probe() -> Result<()> {
        // SAFETY: reading this thread's CPUID faulting state changes nothing.
        if unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_GET_CPUID, 0) } < 0 {
            return Err(unsupported());
        }
        Ok(())
    }

    fn unsupported() -> Error {
        Error::Invalid(format!(
            "{ENV_VAR}: this CPU or kernel cannot fault CPUID (arch_prctl ARCH_SET_CPUID: {}), so its features \
             cannot be hidden here (it needs CPUID faulting: `cpuid_fault` among /proc/cpuinfo's flags); unset {ENV_VAR}",
            std::io::Error::last_os_error()
        ))
    }

    fn install_handler() -> Result<()> {
        // SAFETY: a zeroed sigaction is a valid "no flags, empty mask"; the handler only reads
        // its context, makes two arch_prctl calls and writes registers of the interrupted context.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_sigsegv as *const () as usize;
            action.sa_flags = libc::SA_SIGINFO | libc::SA_ONSTACK;
            libc::sigemptyset(&mut action.sa_mask);
            let mut previous: libc::sigaction = std::mem::zeroed();
            if libc::sigaction(libc::SIGSEGV, std::ptr::null(), &mut previous) != 0 {
                return Err(Error::Invalid(format!("{ENV_VAR}: reading the SIGSEGV action: {}", std::io::Error::last_os_error())));
            }
            let _ = PREVIOUS.set(previous);
            if libc::sigaction(libc::SIGSEGV, &action, std::ptr::null_mut()) != 0 {
                return Err(Error::Invalid(format!("{ENV_VAR}: installing the CPUID handler: {}", std::io::Error::last_os_error())));
            }
        }
        Ok(())
    }

    fn masked(leaf: u32, sub: u32, mut r: CpuidResult) -> CpuidResult {
        let Some(h) = HIDDEN.get() else { return r };
        match (leaf, sub) {
            (7, 0) => {
                r.ebx &= !h.ebx;
                r.ecx &= !h.ecx;
                r.edx &= !h.edx;
            }
            (7, 1) => {
                r.eax &= !h.sub1_eax;
                r.edx &= !h.sub1_edx;
            }
            _ => {}
        }
        r
    }

    /// The kernel's signal for a faulted `cpuid` (a general-protection fault in user mode).
    const SI_KERNEL: libc::c_int = 0x80;

    extern "C" fn on_sigsegv(sig: libc::c_int, info: *mut libc::siginfo_t, ctx: *mut libc::c_void) {
        // SAFETY: the kernel passes a valid siginfo and ucontext; RIP is read only for a
        // general-protection fault, where it points at the mapped instruction that faulted.
        unsafe {
            let uc = &mut *(ctx as *mut libc::ucontext_t);
            let gregs = &mut uc.uc_mcontext.gregs;
            let rip = gregs[libc::REG_RIP as usize] as *const u8;
            if (*info).si_code == SI_KERNEL && !rip.is_null() && *rip == 0x0F && *rip.add(1) == 0xA2 {
                let (leaf, sub) = (gregs[libc::REG_RAX as usize] as u32, gregs[libc::REG_RCX as usize] as u32);
                set_faulting(false);
                let real = __cpuid_count(leaf, sub);
                set_faulting(true);
                let r = masked(leaf, sub, real);
                // cpuid writes 32-bit registers, which zeroes their upper halves.
                gregs[libc::REG_RAX as usize] = r.eax as i64;
                gregs[libc::REG_RBX as usize] = r.ebx as i64;
                gregs[libc::REG_RCX as usize] = r.ecx as i64;
                gregs[libc::REG_RDX as usize] = r.edx as i64;
                gregs[libc::REG_RIP as usize] += 2;
                EMULATED.fetch_add(1, Ordering::Relaxed);
                return;
            }
            // Any other fault: what would have happened without us.
            match PREVIOUS.get().copied() {
                Some(prev) if prev.sa_sigaction != libc::SIG_DFL && prev.sa_sigaction != libc::SIG_IGN => {
                    if prev.sa_flags & libc::SA_SIGINFO != 0 {
                        let f: extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void) = std::mem::transmute(prev.sa_sigaction);
                        f(sig, info, ctx);
                    } else {
                        let f: extern "C" fn(libc::c_int) = std::mem::transmute(prev.sa_sigaction);
                        f(sig);
                    }
                }
                // Returning re-executes the faulting instruction under the default action.
                _ => {
                    let mut dfl: libc::sigaction = std::mem::zeroed();
                    dfl.sa_sigaction = libc::SIG_DFL;
                    libc::sigaction(libc::SIGSEGV, &dfl, std::ptr::null_mut());
                }
            }
        }
    }

    pub fn count() -> u64 {
        EMULATED.load(Ordering::Relaxed)
    }

    pub fn visible_isa() -> Vec<&'static str> {
        // SAFETY: cpuid exists on every x86-64 CPU (and traps to the handler where faulting is on);
        // `__cpuid_count` is a safe function in recent Rust, unsafe in older ones.
        let none = CpuidResult { eax: 0, ebx: 0, ecx: 0, edx: 0 };
        #[allow(unused_unsafe)]
        let (l1, l7, l71) = unsafe {
            let max = __cpuid_count(0, 0).eax;
            let l7 = if max >= 7 { __cpuid_count(7, 0) } else { none };
            let l71 = if max >= 7 && l7.eax >= 1 { __cpuid_count(7, 1) } else { none };
            (__cpuid_count(1, 0), l7, l71)
        };
        [
            ("avx2", l7.ebx & (1 << 5) != 0),
            ("fma", l1.ecx & (1 << 12) != 0),
            ("avx512f", l7.ebx & (1 << 16) != 0),
            ("avx512_vnni", l7.ecx & (1 << 11) != 0),
            ("avx_vnni", l71.eax & (1 << 4) != 0),
            ("amx_int8", l7.edx & (1 << 25) != 0),
        ]
        .into_iter()
        .filter_map(|(name, on)| on.then_some(name))
        .collect()
    }
}

#[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
mod imp {
    use super::{CpuLevel, ENV_VAR};
    use drow_core::error::{Error, Result};

    pub fn apply(_: CpuLevel) -> Result<()> {
        probe()
    }

    pub fn probe() -> Result<()> {
        Err(Error::Invalid(format!("{ENV_VAR}: hiding CPU features needs Linux on x86-64")))
    }

    pub fn count() -> u64 {
        0
    }

    pub fn visible_isa() -> Vec<&'static str> {
        Vec::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_under_x86_64_v3_sees_avx2_and_no_avx512_vnni_or_amx() {
        let real = visible_isa();
        if let Err(e) = imp::apply(CpuLevel::X86_64V3) {
            eprintln!("SKIPPED hiding CPU features: {e}");
            return;
        }
        let before = emulated_cpuid_count();
        let seen = visible_isa();
        assert!(emulated_cpuid_count() > before, "cpuid was not trapped");
        for hidden in ["avx512f", "avx512_vnni", "avx_vnni", "amx_int8"] {
            assert!(!seen.contains(&hidden), "{hidden} still visible: {seen:?} (real: {real:?})");
        }
        for kept in ["avx2", "fma"] {
            assert_eq!(seen.contains(&kept), real.contains(&kept), "{kept}: {seen:?} against {real:?}");
        }
        // A thread started after the level inherits it.
        let child = std::thread::spawn(visible_isa).join().unwrap();
        assert_eq!(child, seen);
    }

    #[test]
    fn levels_are_named_and_others_refused() {
        assert_eq!(CpuLevel::parse("x86-64-v3").unwrap(), CpuLevel::X86_64V3);
        assert_eq!(CpuLevel::parse("x86-64-v4").unwrap(), CpuLevel::X86_64V4);
        assert_eq!(CpuLevel::parse("x86-64-v3+avxvnni").unwrap(), CpuLevel::X86_64V3AvxVnni);
        let err = CpuLevel::parse("avx2").unwrap_err().to_string();
        assert!(err.contains("DROW_CPU_LEVEL") && err.contains("x86-64-v3"), "{err}");
    }

    #[test]
    fn v3_hides_avx512_and_every_vnni_and_v4_keeps_avx512() {
        let (v3, v4) = (CpuLevel::X86_64V3.hidden(), CpuLevel::X86_64V4.hidden());
        for h in [v3, v4] {
            assert!(h.ecx & (1 << 11) != 0 && h.sub1_eax & (1 << 4) != 0 && h.edx & (1 << 25) != 0, "VNNI and AMX-INT8 hidden");
            assert_eq!(h.ebx & (1 << 5), 0, "AVX2 kept");
        }
        assert!(v3.ebx & (1 << 16) != 0, "x86-64-v3 hides AVX512F");
        assert_eq!(v4.ebx & ((1 << 16) | (1 << 30) | (1 << 31)), 0, "x86-64-v4 keeps AVX512F/BW/VL");
        let alder = CpuLevel::X86_64V3AvxVnni.hidden();
        assert_eq!(alder.sub1_eax & (1 << 4), 0, "AVX-VNNI kept");
        assert!(alder.ebx == v3.ebx && alder.ecx & (1 << 11) != 0, "AVX-512 and its VNNI hidden");
    }
}
