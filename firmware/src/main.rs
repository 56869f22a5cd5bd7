//! The firmware (issue 20): boots on QEMU's `mps2-an386` (a Cortex-M4F), runs
//! [`gene_firmware::run`] on storage in a `static`, prints the transcript over semihosting,
//! then the measurements (lines starting with `measure:`), and exits through semihosting with
//! a status QEMU returns: 0 when the run and every blob refusal went as expected, 1 otherwise
//! (a panic or a fault also exits with 1, never hangs).
//!
//! Measurements:
//! * **stack high-water mark**: at boot every word between the end of the statics and the
//!   current stack pointer (less 256 bytes) is painted with `PAINT`; the lowest word that no
//!   longer holds it marks the deepest the stack went. The mark is taken, and the stack
//!   repainted, at each [`gene_firmware::Phase`], so each part of the run gets its own.
//! * **instruction counts**: QEMU runs with `-icount shift=0`, which advances the virtual
//!   clock by exactly 1 ns per guest instruction; the board's CMSDK dual timer counts that
//!   clock at 25 MHz, so one tick is 40 instructions. The firmware calibrates this with a
//!   loop of a known instruction count and prints both. (QEMU does not model caches or
//!   pipeline stalls, and DWT CYCCNT is not emulated: these are instructions, not cycles.)
//!
//! On the host, `cargo run` runs the same library code and prints the transcript alone.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod board {
    use core::fmt::Write;

    use cortex_m_rt::{ExceptionFrame, entry, exception};
    use cortex_m_semihosting::{debug, hio};
    use gene_firmware::{CASES, Measurements, Phase, Storage, run};

    /// The pattern painted over the unused stack at boot.
    pub(crate) const PAINT: u32 = 0x5afe_57ac;
    /// Bytes below the stack pointer left unpainted for the painting code's own frame.
    const PAINT_MARGIN: usize = 256;
    /// Base of the CMSDK APB dual timer on MPS2 (QEMU's hw/arm/mps2.c).
    const DUALTIMER: usize = 0x4000_2000;
    /// Timer ticks at 25 MHz per guest instruction at `-icount shift=0` (1 ns each).
    const INSTRUCTIONS_PER_TICK: u64 = 40;
    /// Iterations of the two-instruction calibration loop.
    const CALIBRATION_LOOPS: u32 = 1_000_000;

    static mut STORAGE: Storage = Storage::new();

    unsafe extern "C" {
        /// Top of the stack (cortex-m-rt's `link.x`: the end of RAM).
        static _stack_start: u32;
        /// Lowest address the stack may reach: the end of the statics (`link.x`).
        static _stack_end: u32;
    }

    /// `(lowest, highest)` address of the stack region; only the symbols' addresses are
    /// taken, never their contents.
    fn stack_bounds() -> (usize, usize) {
        (
            &raw const _stack_end as usize,
            &raw const _stack_start as usize,
        )
    }

    /// Paint every word from the stack's lowest address to just below the stack pointer.
    fn paint_stack() {
        let (bottom, _) = stack_bounds();
        let sp = cortex_m::register::msp::read() as usize - PAINT_MARGIN;
        let mut p = bottom;
        while p + 4 <= sp {
            // SAFETY: `[bottom, sp)` is RAM reserved for the stack (link.x) and lies below the
            // live stack pointer less a margin, so nothing else uses it now.
            unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
            p += 4;
        }
    }

    /// Bytes of stack ever used: from the top down to the lowest word no longer painted.
    fn stack_high_water() -> (usize, usize) {
        let (bottom, top) = stack_bounds();
        let mut p = bottom;
        // SAFETY: reads of RAM inside the stack region, word-aligned (link.x asserts it).
        while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
            p += 4;
        }
        (top - p, top - bottom)
    }

    fn timer_start() {
        let base = DUALTIMER as *mut u32;
        // SAFETY: the dual timer's Timer1 registers (Load at +0, Control at +8) on this
        // board; nothing else uses the timer.
        unsafe {
            core::ptr::write_volatile(base, u32::MAX);
            // Enable (bit 7), free-running (bit 6 clear), no interrupt (bit 5 clear),
            // prescale 1 (bits 3:2 clear), 32-bit (bit 1), wrapping (bit 0 clear).
            core::ptr::write_volatile(base.add(2), 0x82);
        }
    }

    /// Timer ticks since [`timer_start`] (the counter runs down from `u32::MAX`).
    fn ticks() -> u64 {
        // SAFETY: Timer1Value (+4) of the dual timer, a read-only register.
        let v = unsafe { core::ptr::read_volatile((DUALTIMER as *const u32).add(1)) };
        u64::from(u32::MAX - v)
    }

    fn calibration_ticks() -> u64 {
        let t0 = ticks();
        // SAFETY: a register-only countdown loop: two instructions (subs, bne) per iteration.
        unsafe {
            core::arch::asm!(
                "2:",
                "subs {n}, {n}, #1",
                "bne 2b",
                n = inout(reg) CALIBRATION_LOOPS => _,
                options(nomem, nostack),
            );
        }
        ticks() - t0
    }

    /// Semihosting stdout, one host call per line.
    struct Lines {
        out: hio::HostStream,
        buf: [u8; 256],
        len: usize,
    }

    impl Lines {
        fn flush(&mut self) -> core::fmt::Result {
            let r = self.out.write_all(&self.buf[..self.len]);
            self.len = 0;
            r.map_err(|()| core::fmt::Error)
        }
    }

    impl Write for Lines {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            for &b in s.as_bytes() {
                if self.len == self.buf.len() {
                    self.flush()?;
                }
                self.buf[self.len] = b;
                self.len += 1;
                if b == b'\n' {
                    self.flush()?;
                }
            }
            Ok(())
        }
    }

    /// The FPU's status and control register: bit 24 is flush-to-zero, bit 25 default NaN,
    /// bits 23:22 the rounding mode (0: to nearest).
    fn fpscr() -> u32 {
        let v: u32;
        // SAFETY: reads FPSCR into a register; the FPU is enabled by cortex-m-rt's reset
        // handler on this (hard-float) target.
        unsafe {
            core::arch::asm!("vmrs {}, fpscr", out(reg) v, options(nomem, nostack));
        }
        v
    }

    fn report(
        out: &mut Lines,
        m: &Measurements,
        calibration: u64,
        marks: &[usize; 3],
    ) -> core::fmt::Result {
        let f = fpscr();
        writeln!(
            out,
            "measure: FPSCR {f:#010x} after the run: flush-to-zero {}, default NaN {}, rounding mode {}",
            (f >> 24) & 1,
            (f >> 25) & 1,
            (f >> 22) & 3
        )?;
        writeln!(
            out,
            "measure: calibration loop of {} instructions = {calibration} ticks ({} instructions per tick expected)",
            2 * u64::from(CALIBRATION_LOOPS),
            INSTRUCTIONS_PER_TICK
        )?;
        let insns = |a: u64, b: u64| b.saturating_sub(a) * INSTRUCTIONS_PER_TICK;
        writeln!(
            out,
            "measure: buffering every fixture state: {} instructions",
            insns(m.buffering.0, m.buffering.1)
        )?;
        for (case, t) in CASES.iter().zip(&m.cases) {
            writeln!(
                out,
                "measure: generation {}: {} instructions (encode {}, fit KDEs {}, draw and score candidates {}, sample and output {})",
                case.name,
                insns(t.start, t.end),
                insns(t.start, t.stages[0]),
                insns(t.stages[0], t.stages[1]),
                insns(t.stages[1], t.stages[2]),
                insns(t.stages[2], t.stages[3]),
            )?;
        }
        let (_, size) = stack_high_water();
        let used = marks.iter().max().copied().unwrap_or(0);
        writeln!(
            out,
            "measure: stack high-water mark {used} bytes (of {size} reserved): boot to models loaded {}, the generations {}, the blob refusals {}",
            marks[0], marks[1], marks[2]
        )
    }

    #[entry]
    fn main() -> ! {
        paint_stack();
        timer_start();
        let calibration = calibration_ticks();
        let Ok(stream) = hio::hstdout() else {
            debug::exit(debug::EXIT_FAILURE);
            loop {
                core::hint::spin_loop();
            }
        };
        let mut out = Lines {
            out: stream,
            buf: [0; 256],
            len: 0,
        };
        let storage = &raw mut STORAGE;
        // SAFETY: `main` runs once and is the only code that touches `STORAGE`; no interrupt
        // is enabled, so this is the only reference.
        let storage = unsafe { &mut *storage };
        // Stack high-water marks of the three parts: each phase hook scans, then repaints.
        let mut marks = [0usize; 3];
        let mut on_phase = |phase: Phase| {
            let part = match phase {
                Phase::ModelsLoaded => 0,
                Phase::GenerationsDone => 1,
            };
            marks[part] = stack_high_water().0;
            paint_stack();
        };
        let result = run(storage, &mut out, &mut ticks, &mut on_phase);
        marks[2] = stack_high_water().0;
        let status = match result {
            Ok(m) => report(&mut out, &m, calibration, &marks).map_err(|_| ()),
            Err(e) => {
                let _ = writeln!(out, "error: {e}");
                Err(())
            }
        };
        let _ = out.flush();
        debug::exit(status);
        loop {
            core::hint::spin_loop();
        }
    }

    #[exception]
    unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
        if let Ok(mut out) = hio::hstdout() {
            let _ = writeln!(out, "error: HardFault at pc {:#010x}", frame.pc());
        }
        debug::exit(debug::EXIT_FAILURE);
        loop {
            core::hint::spin_loop();
        }
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
        if let Ok(mut out) = hio::hstdout() {
            let _ = writeln!(out, "error: panic: {info}");
        }
        debug::exit(debug::EXIT_FAILURE);
        loop {
            core::hint::spin_loop();
        }
    }
}

/// The host build: the same computation, transcript to stdout.
#[cfg(not(target_os = "none"))]
fn main() -> std::process::ExitCode {
    let mut storage = Box::new(gene_firmware::Storage::new());
    let mut transcript = String::new();
    let result = gene_firmware::run(&mut storage, &mut transcript, &mut || 0, &mut |_| {});
    print!("{transcript}");
    match result {
        Ok(_) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
