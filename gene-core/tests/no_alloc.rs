//! Proves the generator never touches the heap: a counting global allocator sees zero
//! allocations while states are pushed, the KDE is fitted and evaluated, candidates are sampled
//! and states decoded. (One test in this binary, counting only its own thread, so the harness's
//! allocations do not interfere.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use gene_core::kde::{Bandwidth, Encoded, Kde, Method};
use gene_core::{GeneratorConfig, Mode, Model, Normaliser, Output, StartStateGenerator, Vae};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only bumps a thread-local counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNTING.try_with(|c| {
            if c.get() {
                COUNT.with(|n| n.set(n.get() + 1));
            }
        });
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations_in(f: impl FnOnce()) -> usize {
    COUNT.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    COUNT.with(|n| n.get())
}

/// The reference generator of the size report: S = 2, k = 1, 32-32 VAE, 4,096 states per
/// buffer, |Z| = 2,000 (10·T for T = 200), a 4,096-node KDE grid.
type Reference = StartStateGenerator<2, 1, 4096, 2000, 4096>;

#[test]
fn generator_pipeline_makes_no_heap_allocation() {
    // The counter is live: one Vec is one allocation.
    assert_eq!(
        allocations_in(|| drop(std::hint::black_box(vec![1u8; 16]))),
        1
    );
    let mut generator = Box::new(Reference::new());
    let params: Vec<f32> = (0..Vae::<2, 1, 32, 32>::PARAMS)
        .map(|i| libm::sinf(i as f32 * 0.7) * 0.3)
        .collect();
    let vae = Vae::<2, 1, 32, 32>::from_params(Normaliser::identity(), &params).unwrap();
    let model = Model {
        vae: vae.clone(),
        bandwidth: Bandwidth::DEFAULT,
    };
    let mut blob = vec![0u8; model.blob_len()];
    let mut out = vec![[0.0f32; 2]; 200];
    let mut points = vec![
        Encoded {
            z: [0.0f32; 1],
            source: 0
        };
        5000
    ];
    let mut grid = vec![0.0f64; 4096];
    let mut densities = vec![0.0f64; 100];
    let queries: Vec<[f32; 1]> = (0..100).map(|i| [i as f32 * 0.01]).collect();
    // Collapsed 2-D encodings (2 bandwidths wide) and room for the expansion.
    let mut collapsed = vec![
        Encoded {
            z: [0.0f32; 2],
            source: 0
        };
        3000
    ];
    let mut expansion = vec![0.0f64; 1 << 14];
    let queries2: Vec<[f32; 2]> = (0..100).map(|i| [i as f32 * 0.002 - 0.05, 0.01]).collect();
    let mut rng = Pcg64::seed_from_u64(1);

    let n = allocations_in(|| {
        // push states (past capacity, so reservoir replacement runs too)
        for i in 0..10_000u32 {
            let s = [(i % 97) as f32 * 0.01, (i % 89) as f32 * 0.011];
            generator.push(&s, i % 3 == 0, &mut rng).unwrap();
        }
        // fit and evaluate a KDE on its own, grid and tree paths
        for (i, p) in points.iter_mut().enumerate() {
            p.z = [libm::sinf(i as f32)];
        }
        let kde = Kde::fit(&mut points, &mut grid, Bandwidth::DEFAULT).unwrap();
        kde.evaluate(&queries, &mut densities).unwrap();
        let _ = kde.nearest(&[0.3]);
        // and the expansion path on collapsed encodings
        for (i, p) in collapsed.iter_mut().enumerate() {
            let t = i as f32 * 0.01;
            p.z = [0.05 * libm::sinf(t), 0.05 * libm::cosf(1.7 * t)];
        }
        let kde = Kde::fit(&mut collapsed, &mut expansion, Bandwidth::DEFAULT).unwrap();
        assert!(matches!(kde.method(), Method::Expansion { .. }));
        kde.evaluate(&queries2, &mut densities).unwrap();
        let _ = kde.nearest(&[0.01, 0.0]);
        // sample and decode, both output modes and both scores
        let mut v = vae.clone();
        v.normaliser = generator.fit_normaliser().unwrap();
        for (mode, output) in [
            (Mode::Gene, Output::Decoded),
            (Mode::GeneE, Output::NearestBuffered),
        ] {
            let cfg = GeneratorConfig {
                mode,
                output,
                ..Default::default()
            };
            generator
                .generate(&v, &cfg, 200, &mut out, &mut rng)
                .unwrap();
        }
        // the model format both ways
        let written = model.to_blob(&mut blob).unwrap();
        let back = Model::<2, 1, 32, 32>::from_blob(&blob[..written]).unwrap();
        assert_eq!(back, model);
        generator.clear();
    });
    assert_eq!(n, 0, "{n} heap allocations in the generator pipeline");
    assert!(out.iter().all(|s| s.iter().all(|v| v.is_finite())));
}
