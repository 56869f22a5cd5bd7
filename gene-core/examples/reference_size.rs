//! The reference generator of the size report, as firmware would use it: S = 2, k = 1, a
//! 32-32 VAE, buffers of 4,096 states each, |Z| = 2,000 (10·T for T = 200), a 4,096-node KDE
//! grid, all in one `static`. It loads a model blob, records synthetic episodes, generates T
//! start states and reports a checksum of them.
//!
//! Bare metal: `cargo build -p gene-core --release --example reference_size --target
//! thumbv7em-none-eabihf` (then `gene-core/size-report.sh` prints flash and RAM). On the host,
//! `cargo run -p gene-core --example reference_size` runs the same code and prints the result.
#![cfg_attr(target_os = "none", no_std, no_main)]

use gene_core::kde::Bandwidth;
use gene_core::{GeneratorConfig, Model, Normaliser, StartStateGenerator, Vae};
use rand_core::SeedableRng;
use rand_pcg::Pcg32;

type Reference = StartStateGenerator<2, 1, 4096, 2000, 4096>;
type RefVae = Vae<2, 1, 32, 32>;
const T: usize = 200;
const BLOB_LEN: usize = 64 + 4 * (4 + RefVae::PARAMS) + 4;

static mut GENERATOR: Reference = Reference::new();
static mut BLOB: [u8; BLOB_LEN] = [0; BLOB_LEN];
static mut STARTS: [[f32; 2]; T] = [[0.0; 2]; T];

/// Runs the pipeline once; returns a checksum of the generated states (0 on error).
fn run() -> u32 {
    let (g, b, o) = (&raw mut GENERATOR, &raw mut BLOB, &raw mut STARTS);
    // SAFETY: `run` is the program's only code touching these statics, called once from one
    // thread (the entry point), so these are the only references to them.
    let (generator, blob, starts) = unsafe { (&mut *g, &mut *b, &mut *o) };
    let mut rng = Pcg32::seed_from_u64(0);
    // A model as the host would export it (weights from a fixed formula here).
    let mut params = [0.0f32; RefVae::PARAMS];
    for (i, p) in params.iter_mut().enumerate() {
        *p = libm::sinf(i as f32 * 0.7) * 0.3;
    }
    let Ok(vae) = RefVae::from_params(Normaliser::identity(), &params) else {
        return 0;
    };
    let Ok(written) = (Model {
        vae,
        bandwidth: Bandwidth::DEFAULT,
    })
    .to_blob(blob) else {
        return 0;
    };
    // ...and as firmware receives it.
    let Ok(mut model) = Model::<2, 1, 32, 32>::from_blob(&blob[..written]) else {
        return 0;
    };
    for episode in 0..100u32 {
        let success = episode % 7 == 0;
        for step in 0..50u32 {
            let s = [step as f32 * 0.02, (episode % 10) as f32 * 0.1];
            if generator.push(&s, success, &mut rng).is_err() {
                return 0;
            }
        }
    }
    let Ok(normaliser) = generator.fit_normaliser() else {
        return 0;
    };
    model.vae.normaliser = normaliser;
    let cfg = GeneratorConfig {
        bandwidth: model.bandwidth,
        ..Default::default()
    };
    if generator
        .generate(&model.vae, &cfg, T, starts, &mut rng)
        .is_err()
    {
        return 0;
    }
    generator.clear();
    starts
        .iter()
        .flatten()
        .fold(0u32, |h, v| h.rotate_left(5) ^ v.to_bits())
}

/// Entry point on bare metal (no runtime: the size report needs only a linked image).
#[cfg(target_os = "none")]
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    let checksum = run();
    // Keep the result observable so nothing is optimised away.
    core::hint::black_box(checksum);
    loop {
        core::hint::spin_loop();
    }
}

#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    println!(
        "reference generator: checksum of {T} generated states = {:#010x}",
        run()
    );
}
