//! Which vector build of gene-core's hot loops this CPU runs (x86-64), found once: the
//! KDE's expansion loops ([`crate::kde`]), the batched `exp` ([`crate::vexp`]) and the
//! batched `tanh` ([`crate::tanh`]). Every
//! build does the same IEEE operations in the same order, so the choice changes speed, never
//! bits. Off x86-64 and under Miri only the baseline builds exist.

/// The widest build the CPU and the OS run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Isa {
    /// The baseline target's (SSE2).
    Baseline,
    /// AVX2.
    Avx2,
    /// AVX-512F.
    Avx512,
}

/// [`Isa`] of this CPU, found once (CPUID and XCR0).
pub(crate) fn isa() -> Isa {
    use core::sync::atomic::{AtomicU8, Ordering::Relaxed};
    // 0: not yet known, else 1 + the `Isa` discriminant.
    static KNOWN: AtomicU8 = AtomicU8::new(0);
    match KNOWN.load(Relaxed) {
        1 => Isa::Baseline,
        2 => Isa::Avx2,
        3 => Isa::Avx512,
        _ => {
            let isa = detect();
            KNOWN.store(1 + isa as u8, Relaxed);
            isa
        }
    }
}

/// CPUID leaves 1 and 7 and XCR0: AVX2 needs the SSE and AVX state bits, AVX-512F also the
/// opmask and both upper-ZMM state bits.
fn detect() -> Isa {
    use core::arch::x86_64::{__cpuid, __cpuid_count};
    let leaf1 = __cpuid(1);
    // OSXSAVE (the OS saves extended state, so XGETBV runs) and AVX.
    if leaf1.ecx & (1 << 27) == 0 || leaf1.ecx & (1 << 28) == 0 || __cpuid(0).eax < 7 {
        return Isa::Baseline;
    }
    // SAFETY: OSXSAVE is set, so the CPU has XSAVE and XGETBV.
    let xcr0 = unsafe { xcr0() };
    let ebx7 = __cpuid_count(7, 0).ebx;
    if xcr0 & 0b110 != 0b110 || ebx7 & (1 << 5) == 0 {
        return Isa::Baseline;
    }
    if xcr0 & 0b1110_0000 == 0b1110_0000 && ebx7 & (1 << 16) != 0 {
        return Isa::Avx512;
    }
    Isa::Avx2
}

/// XCR0, the OS-enabled state components.
///
/// # Safety
/// The CPU must have XSAVE (CPUID.1:ECX.OSXSAVE set).
#[target_feature(enable = "xsave")]
unsafe fn xcr0() -> u64 {
    // SAFETY: XGETBV with ECX = 0 reads XCR0, which exists wherever XSAVE does.
    unsafe { core::arch::x86_64::_xgetbv(0) }
}
