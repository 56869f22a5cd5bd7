//! Sequences of online-generator calls (`gene_generator_*`) with arbitrary settings, states,
//! lengths, validity callbacks (including ones that call back into their own handle) and
//! interrupt callbacks that stop refits at arbitrary steps.
//! Every call must return a documented code (never `GENE_RESULT_PANIC` / `INTERNAL`), a
//! re-entrant call must return `GENE_RESULT_REENTRANT_CALL`, and what the handle reports must
//! stay consistent with the calls that succeeded.
#![no_main]

use std::ffi::c_void;

use arbitrary::{Arbitrary, Unstructured};
use gene_ffi::*;
use gene_fuzz::{check_code, default_config};
use libfuzzer_sys::fuzz_target;

/// A setting: usually small and valid (so refits run and stay cheap), sometimes anything.
fn setting(u: &mut Unstructured<'_>, lo: usize, hi: usize) -> arbitrary::Result<usize> {
    Ok(if u.ratio(1, 12)? {
        usize::arbitrary(u)?
    } else {
        u.int_in_range(lo..=hi)?
    })
}

fn setting_f(u: &mut Unstructured<'_>, typical: f64) -> arbitrary::Result<f64> {
    Ok(if u.ratio(1, 12)? {
        f64::from_bits(u64::arbitrary(u)?)
    } else {
        typical * u.int_in_range(1..=300u16)? as f64 / 100.0
    })
}

/// What the validity callback does, decided by the input.
struct Callback {
    handle: *mut gene_generator,
    verdicts: Vec<bool>,
    calls: usize,
    reenter: u8,
}

unsafe extern "C" fn valid(state: *const f32, len: usize, user: *mut c_void) -> bool {
    // SAFETY: `user` is the `Callback` registered with this handle, alive for the whole run.
    let cb = unsafe { &mut *user.cast::<Callback>() };
    // SAFETY: the generator passes `len` floats.
    let s = unsafe { std::slice::from_raw_parts(state, len) };
    assert!(
        s.iter().all(|x| x.is_finite()),
        "the callback was given a non-finite state"
    );
    cb.calls += 1;
    if cb.reenter != 0 && cb.calls % 7 == 1 {
        let h = cb.handle;
        let mut out = vec![0.0f32; len];
        let mut generated = false;
        let mut written = 0usize;
        let mut stats = gene_stats::default();
        // SAFETY: `h` is the live handle running this callback; each call must refuse.
        let code = unsafe {
            match cb.reenter % 5 {
                0 => gene_generator_observe(h, out.as_ptr(), len),
                1 => gene_generator_end_episode(h, true),
                2 => gene_generator_next_start(h, out.as_mut_ptr(), len, &mut generated),
                3 => gene_generator_save_model(h, std::ptr::null_mut(), 0, &mut written),
                _ => gene_generator_stats(h, &mut stats),
            }
        };
        assert_eq!(
            code,
            gene_result::ReentrantCall,
            "a call from inside the callback"
        );
        // Does nothing (must not free the running handle).
        // SAFETY: as above.
        unsafe { gene_generator_free(h) };
    }
    cb.verdicts.is_empty() || cb.verdicts[cb.calls % cb.verdicts.len()]
}

/// The interrupt callback's plan: stop at call `stop_at` (counted over the handle's life), and
/// every `every`-th call after it (0: never again).
struct Interrupt {
    calls: usize,
    stop_at: usize,
    every: usize,
}

unsafe extern "C" fn keep_going(user: *mut c_void) -> bool {
    // SAFETY: `user` is the `Interrupt` registered with this handle, alive for the whole run.
    let it = unsafe { &mut *user.cast::<Interrupt>() };
    it.calls += 1;
    let stop = it.calls == it.stop_at
        || (it.every > 0 && it.calls > it.stop_at && it.calls % it.every == 0);
    !stop
}

fn run(u: &mut Unstructured<'_>) -> arbitrary::Result<()> {
    let state_dim = if u.ratio(1, 16)? {
        usize::arbitrary(u)?
    } else {
        u.int_in_range(1..=6)?
    };
    let mut cfg = default_config(state_dim.clamp(1, 64));
    cfg.state_dim = state_dim;
    cfg.period = setting(u, 1, 6)?;
    cfg.p = if u.ratio(1, 12)? {
        f64::from_bits(u64::arbitrary(u)?)
    } else {
        0.8
    };
    cfg.latent_dim = setting(u, 1, 3)?;
    cfg.bandwidth = setting_f(u, 0.05)? as f32;
    cfg.epsilon = setting_f(u, 0.1)? as f32;
    cfg.candidates = setting(u, 0, 200)?;
    cfg.buffer_capacity = setting(u, 1, 300)?;
    cfg.max_tries_per_state = setting(u, 1, 200)?;
    cfg.replacement_rounds = setting(u, 0, 3)?;
    cfg.mode = if u.ratio(1, 12)? {
        u32::arbitrary(u)?
    } else {
        u.int_in_range(0..=1)?
    };
    cfg.output = if u.ratio(1, 12)? {
        u32::arbitrary(u)?
    } else {
        u.int_in_range(0..=1)?
    };
    cfg.vae_learning_rate = setting_f(u, 1e-3)?;
    cfg.vae_epochs = setting(u, 1, 2)?;
    cfg.vae_batch_size = setting(u, 1, 32)?;
    cfg.vae_kl_weight = setting_f(u, 1e-3)? as f32;
    cfg.seed = u64::arbitrary(u)?;

    let mut g: *mut gene_generator = std::ptr::null_mut();
    // SAFETY: valid config and out pointer.
    let code = unsafe { gene_generator_new(&cfg, &mut g) };
    check_code(code, "gene_generator_new");
    if code != gene_result::Ok {
        assert!(g.is_null(), "*out written although new failed");
        return Ok(());
    }
    let mut cb = Box::new(Callback {
        handle: g,
        verdicts: Vec::new(),
        calls: 0,
        reenter: 0,
    });
    let mut interrupt = Box::new(Interrupt {
        calls: 0,
        stop_at: 0,
        every: 0,
    });
    let mut interrupted = 0u64;
    let mut episodes = 0u64;
    let result = (|| {
        for _ in 0..u.int_in_range(0..=120usize)? {
            // SAFETY (all calls below): `g` is live; every buffer is valid for its length.
            match u.int_in_range(0..=9u8)? {
                0..=4 => {
                    let len = if u.ratio(1, 20)? {
                        u.int_in_range(0..=9)?
                    } else {
                        state_dim
                    };
                    let s: Vec<f32> = (0..len)
                        .map(|_| {
                            Ok(if u.ratio(1, 40)? {
                                f32::from_bits(u32::arbitrary(u)?)
                            } else {
                                u.int_in_range(-500..=500i32)? as f32 / 100.0
                            })
                        })
                        .collect::<arbitrary::Result<_>>()?;
                    check_code(
                        unsafe { gene_generator_observe(g, s.as_ptr(), len) },
                        "observe",
                    );
                }
                5 | 6 => {
                    let code = unsafe { gene_generator_end_episode(g, bool::arbitrary(u)?) };
                    check_code(code, "end_episode");
                    // A failed refit still records the episode.
                    if code != gene_result::ReentrantCall {
                        episodes += 1;
                    }
                    interrupted += u64::from(code == gene_result::Interrupted);
                }
                7 => {
                    let len = if u.ratio(1, 20)? {
                        u.int_in_range(0..=9)?
                    } else {
                        state_dim
                    };
                    let mut out = vec![f32::NAN; len];
                    let mut generated = false;
                    let code = unsafe {
                        gene_generator_next_start(g, out.as_mut_ptr(), len, &mut generated)
                    };
                    check_code(code, "next_start");
                    if code == gene_result::Ok && generated {
                        assert!(out.iter().all(|x| x.is_finite()), "a non-finite start");
                    }
                }
                8 if u.ratio(1, 3)? => {
                    interrupt.stop_at = u.int_in_range(0..=400)?;
                    interrupt.every = u.int_in_range(0..=50)?;
                    let user = (&mut *interrupt as *mut Interrupt).cast::<c_void>();
                    let code = unsafe { gene_generator_set_interrupt(g, Some(keep_going), user) };
                    assert_eq!(code, gene_result::Ok, "set_interrupt");
                }
                8 => {
                    cb.verdicts = Vec::<bool>::arbitrary(u)?;
                    cb.reenter = u8::arbitrary(u)?;
                    let user = (&mut *cb as *mut Callback).cast::<c_void>();
                    let code = unsafe { gene_generator_set_validity(g, Some(valid), user) };
                    check_code(code, "set_validity");
                }
                _ => {
                    let mut len = u.int_in_range(0..=40_000usize)?;
                    let mut buf = vec![0u8; len];
                    let code = unsafe {
                        gene_generator_save_model(g, buf.as_mut_ptr(), buf.len(), &mut len)
                    };
                    check_code(code, "save_model");
                    let mut stats = gene_stats::default();
                    assert_eq!(
                        unsafe { gene_generator_stats(g, &mut stats) },
                        gene_result::Ok
                    );
                    assert_eq!(stats.episodes, episodes, "episodes counted");
                    // A refit is tried every `period` episodes; an interrupted one is no refit.
                    assert!(
                        stats.refits + interrupted <= episodes / cfg.period as u64,
                        "refits + interrupted refits > refits tried"
                    );
                    assert!(stats.refused <= stats.checked, "refused > checked");
                    let mut report = gene_refit_report::default();
                    let code = unsafe { gene_generator_last_refit(g, &mut report) };
                    check_code(code, "last_refit");
                    assert_eq!(
                        code == gene_result::Ok,
                        stats.refits > 0,
                        "last_refit vs stats"
                    );
                }
            }
        }
        Ok(())
    })();
    // SAFETY: a live handle from `gene_generator_new`, freed once; the callback is not called
    // after this.
    unsafe { gene_generator_free(g) };
    result
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
