//! `gene_sampler_generate` with arbitrary settings, buffers, lengths and (mutated) model blobs.
//! Every call must return a documented code (never `GENE_RESULT_PANIC` / `INTERNAL`); a call
//! that succeeds must write finite states, and the same call again must give the same bits.
#![no_main]

use arbitrary::{Arbitrary, Unstructured};
use gene_ffi::*;
use gene_fuzz::{check_code, fix_crc, seed_blob};
use libfuzzer_sys::fuzz_target;

/// A number that is usually small (cheap, valid) and sometimes anything (mostly refused).
fn small_or_any(u: &mut Unstructured<'_>, small: usize) -> arbitrary::Result<usize> {
    Ok(if u.ratio(1, 8)? {
        usize::arbitrary(u)?
    } else {
        u.int_in_range(0..=small)?
    })
}

fn any_f32(u: &mut Unstructured<'_>, typical: f32) -> arbitrary::Result<f32> {
    Ok(match u.int_in_range(0..=3u8)? {
        0 => f32::from_bits(u32::arbitrary(u)?),
        1 => 0.0,
        _ => typical * u.int_in_range(1..=400u16)? as f32 / 100.0,
    })
}

fn run(u: &mut Unstructured<'_>) -> arbitrary::Result<()> {
    let pick = u.int_in_range(0..=2u8)? as usize;
    let mut blob = seed_blob(pick).to_vec();
    let model_dim = gene_core::model::peek_header(&blob).unwrap().state_dim as usize;
    match u.int_in_range(0..=5u8)? {
        0 => blob = Vec::<u8>::arbitrary(u)?,
        1 => {
            let at = u.choose_index(blob.len())?;
            blob[at] ^= u8::arbitrary(u)?.max(1);
            if bool::arbitrary(u)? {
                fix_crc(&mut blob);
            }
        }
        2 => blob.truncate(u.choose_index(blob.len())?),
        _ => {}
    }
    let state_dim = if u.ratio(1, 10)? {
        small_or_any(u, 70)?
    } else {
        model_dim
    };
    let mut cfg = std::mem::MaybeUninit::<gene_sampler_config>::uninit();
    let count = small_or_any(u, 40)?.max(1).min(1_000_000);
    // SAFETY: valid for a write.
    let code = unsafe { gene_sampler_config_default(count, cfg.as_mut_ptr()) };
    assert_eq!(code, gene_result::Ok);
    // SAFETY: written above.
    let mut cfg = unsafe { cfg.assume_init() };
    cfg.count = if u.ratio(1, 16)? {
        usize::arbitrary(u)?
    } else {
        count
    };
    cfg.bandwidth = any_f32(u, 0.05)?;
    cfg.epsilon = any_f32(u, 0.1)?;
    cfg.candidates = small_or_any(u, 400)?;
    cfg.max_tries_per_state = small_or_any(u, 200)?;
    // Mostly small (grids, a few boxed levels, k = 2's smallest expansions), sometimes what an
    // expansion at k = 5 takes (at least 1,280 values) or the online generator's 2 MiB.
    cfg.kde_grid_nodes = match u.int_in_range(0..=7u8)? {
        0 => u.int_in_range(1280..=8192)?,
        1 => 1 << 18,
        _ => small_or_any(u, 512)?,
    };
    cfg.mode = if u.ratio(1, 8)? {
        u32::arbitrary(u)?
    } else {
        u.int_in_range(0..=1)?
    };
    cfg.output = if u.ratio(1, 8)? {
        u32::arbitrary(u)?
    } else {
        u.int_in_range(0..=1)?
    };
    cfg.seed = u64::arbitrary(u)?;

    let states = |u: &mut Unstructured<'_>| -> arbitrary::Result<Vec<f32>> {
        let n = u.int_in_range(0..=60usize)? * model_dim.max(1) + usize::from(u.ratio(1, 20)?);
        (0..n)
            .map(|_| {
                Ok(if u.ratio(1, 50)? {
                    f32::from_bits(u32::arbitrary(u)?)
                } else {
                    u.int_in_range(-1000..=1000i32)? as f32 / 250.0
                })
            })
            .collect()
    };
    let failed = states(u)?;
    let successful = if bool::arbitrary(u)? {
        states(u)?
    } else {
        Vec::new()
    };

    let mut need = 0usize;
    // SAFETY: every pointer is valid for its length; `need` for a write.
    let code = unsafe {
        gene_sampler_workspace_size(
            blob.as_ptr(),
            blob.len(),
            failed.len() / state_dim.max(1),
            successful.len() / state_dim.max(1),
            &cfg,
            &mut need,
        )
    };
    check_code(code, "gene_sampler_workspace_size");
    // A workspace of what was asked for (bounded: the fuzzer's memory limit is not a finding),
    // or shorter by an arbitrary amount.
    let asked = if code == gene_result::Ok {
        need
    } else {
        small_or_any(u, 1 << 16)?
    };
    let ws_len = asked.min(64 << 20).saturating_sub(if u.ratio(1, 6)? {
        small_or_any(u, 64)?
    } else {
        0
    });
    let out_len = cfg.count.min(4096).saturating_mul(state_dim.min(64));
    let out_len = out_len.saturating_sub(if u.ratio(1, 8)? { 1 } else { 0 });

    let generate = |workspace: &mut Vec<u8>, out: &mut Vec<f32>| {
        let mut report = gene_sampler_report::default();
        // SAFETY: every pointer is valid for its length (the vectors' own).
        let code = unsafe {
            gene_sampler_generate(
                blob.as_ptr(),
                blob.len(),
                failed.as_ptr(),
                failed.len(),
                successful.as_ptr(),
                successful.len(),
                state_dim,
                &cfg,
                workspace.as_mut_ptr(),
                workspace.len(),
                out.as_mut_ptr(),
                out.len(),
                &mut report,
            )
        };
        check_code(code, "gene_sampler_generate");
        code
    };
    let mut workspace = vec![0u8; ws_len];
    let mut out = vec![f32::NAN; out_len];
    let code = generate(&mut workspace, &mut out);
    if code == gene_result::Ok {
        let written = &out[..cfg.count * state_dim];
        assert!(
            written.iter().all(|x| x.is_finite()),
            "a generated state is not finite"
        );
        let first: Vec<u32> = written.iter().map(|x| x.to_bits()).collect();
        workspace.fill(0xA5);
        out.fill(f32::NAN);
        assert_eq!(
            generate(&mut workspace, &mut out),
            gene_result::Ok,
            "second call"
        );
        let again: Vec<u32> = out[..cfg.count * state_dim]
            .iter()
            .map(|x| x.to_bits())
            .collect();
        assert_eq!(first, again, "the same call gave other bits");
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
