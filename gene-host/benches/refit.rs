//! One full GENE refit — train the VAE, encode, fit the KDEs, draw and score candidates,
//! rejection-sample and decode — on the two cases, at the reference settings (3 epochs,
//! batch 256, lr 1e-4, β = 1) and at our defaults, with the time of each stage. Prints one JSON
//! line per case. The PyTorch (1 thread) + SciPy peer of the same cycle and the ratios come from
//! `peers/sitting.py`, which runs it beside this bench in one sitting (README).
//!
//! Run: `cargo bench -p gene-host --bench refit [-- --case NAME]` (`--case`: only that case,
//! e.g. `refit_37d_k5_reference`, for a profiler). Each case runs three refits, GENE seeds 0, 1
//! and 2 (each its own VAE, so its own KDE plan), after one untimed warm-up refit, and prints
//! the fastest one's line with every seed's total; `-- --every-seed` prints every refit's line
//! instead.
//!
//! `-- --kde-error`: the scoring error of the reference 37-D refit against the naive sums, on
//! each of its three refits' own encodings ([`kde_error`]).
//!
//! `-- --growth [--figure DIR]`: how a refit's cost grows with the buffer, one refit per
//! buffer size from 10^3 to 10^6 states (2-D, k = 1, and 37-D, k = 5; reference settings and
//! our defaults), one JSON line per refit with each stage's time, then the growth exponent of
//! each stage (least-squares slope of log time on log n from 10^4 states on: 1 is linear).
//! With `--figure DIR` (feature `lab`) it also draws `DIR/refit_growth.{png,svg}`.
//!
//! `-- --growth-terms [N…]`: the exact path's kernel terms per query and time per term of the
//! 37-D, k = 5 refit at our defaults from 10^4 to 10^6 states, or at the sizes given
//! ([`growth_terms`]).

use gene_host::starts::{Gene, GeneConfig, RefitReport, StartStrategy};
use gene_host::vae::VaeConfig;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

fn unit(rng: &mut Pcg64) -> f32 {
    (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32
}

/// `n` states of `S` components on a noisy 2-D sheet embedded in `R^S` (for `S = 2`, the
/// plane itself), in 200 episodes (so the 200th triggers the refit with all `n` buffered);
/// one episode in five is "successful", its states near one corner.
/// Returns the failed and the successful episodes' states, in order.
fn fill<const S: usize>(gene: &mut Gene, n: usize, seed: u64) -> [Vec<Vec<f32>>; 2] {
    let mut states = [Vec::new(), Vec::new()];
    let mut rng = Pcg64::seed_from_u64(seed);
    let mix: Vec<[f32; 2]> = (0..S)
        .map(|_| [unit(&mut rng) - 0.5, unit(&mut rng) - 0.5])
        .collect();
    let per_episode = n / 200;
    for e in 0..200 {
        let success = e % 5 == 0;
        for _ in 0..per_episode {
            let (a, b) = if success {
                (0.8 + 0.2 * unit(&mut rng), 0.8 + 0.2 * unit(&mut rng))
            } else {
                (unit(&mut rng), unit(&mut rng))
            };
            let s: Vec<f32> = if S == 2 {
                vec![a, b]
            } else {
                mix.iter()
                    .map(|m| m[0] * a + m[1] * b + 0.01 * (unit(&mut rng) - 0.5))
                    .collect()
            };
            gene.observe(&s).unwrap();
            states[usize::from(success)].push(s);
        }
        gene.end_episode(success).unwrap();
    }
    states
}

/// The process's CPU time in ms (`CLOCK_PROCESS_CPUTIME_ID`): unlike the wall clock, it does not
/// count the time other jobs on a loaded machine take from this (single-threaded) refit.
#[cfg(unix)]
fn cpu_ms() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid `timespec` to write.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 * 1e-6
}

#[cfg(not(unix))]
fn cpu_ms() -> f64 {
    f64::NAN
}

/// The case `name`: three refits (GENE seeds 0, 1, 2); prints the best one's line with every
/// seed's total, or with `every_seed` every refit's line (each with its `seed`).
fn case<const S: usize, const K: usize>(name: &str, n: usize, vae: VaeConfig, every_seed: bool) {
    let mut best: Option<(f64, String)> = None;
    let mut totals = Vec::new();
    // One untimed refit first (seed 0's), so that the first timed one does not alone pay for
    // the process's first page faults, cold caches and lazily initialised state.
    let _ = one_refit::<S, K>(n, vae, 0);
    for rep in 0..3 {
        // Filling the buffers is in the CPU time too; the refit is most of it.
        let cpu0 = cpu_ms();
        let ([train, encode, kde, score, sample, total], r) = one_refit::<S, K>(n, vae, rep);
        let cpu = cpu_ms() - cpu0;
        let line = format!(
            "{{\"case\":\"{name}\",\"states\":{n},\"state_dim\":{S},\"k\":{K},\"candidates\":10000,\"T\":200,\"batch\":{},\"kl_weight\":{},\"total_ms\":{total:.1},\"cpu_ms_with_fill\":{cpu:.1},\"train_ms\":{train:.1},\"encode_ms\":{encode:.2},\"kde_ms\":{kde:.2},\"score_ms\":{score:.2},\"sample_decode_ms\":{sample:.2},\"recon_mse\":{:.4},\"spread_bandwidths\":{:.1},\"kde_methods\":\"{:?}\"}}",
            vae.batch_size,
            vae.kl_weight,
            r.reconstruction_mse,
            r.spread_in_bandwidths,
            r.kde_methods,
        );
        totals.push(format!("{total:.1}"));
        if every_seed {
            println!("{},\"seed\":{rep}}}", &line[..line.len() - 1]);
        }
        if best.as_ref().is_none_or(|(b, _)| total < *b) {
            best = Some((total, line));
        }
    }
    // The best refit's line, with every refit's total (GENE seeds 0, 1, 2: each its own VAE,
    // so its own KDE plan).
    let line = best.unwrap().1;
    if every_seed {
        return;
    }
    println!(
        "{},\"total_ms_per_seed\":[{}]}}",
        &line[..line.len() - 1],
        totals.join(",")
    );
}

/// GENE as the bench refits it: one refit of `n` buffered states (`T = 200`, `|Z| = 10,000`),
/// `k` latent components, the VAE settings `vae`, GENE's seed `seed`.
fn refit_config(n: usize, k: usize, vae: VaeConfig, seed: u64) -> GeneConfig {
    GeneConfig {
        period: 200,
        candidates: 10_000,
        buffer_capacity: n,
        vae: VaeConfig {
            latent_dim: k,
            ..vae
        },
        seed,
        ..GeneConfig::default()
    }
}

/// One refit of `n` buffered states (`S` components, `k = K`): its stage times in ms
/// (train, encode, KDE, score, sample + decode, total) and the report; `seed` seeds GENE.
fn one_refit<const S: usize, const K: usize>(
    n: usize,
    vae: VaeConfig,
    seed: u64,
) -> ([f64; 6], RefitReport) {
    let mut gene = Gene::new(S, refit_config(n, K, vae, seed)).unwrap();
    fill::<S>(&mut gene, n, 7);
    let r = gene.refits()[0].clone();
    assert_eq!(r.failed + r.successful, n / 200 * 200);
    let t = r.times;
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    (
        [
            ms(t.train),
            ms(t.encode),
            ms(t.kde),
            ms(t.score),
            ms(t.sample),
            ms(t.total()),
        ],
        r,
    )
}

/// Stage names, in [`one_refit`]'s order.
const STAGES: [&str; 6] = ["train", "encode", "kde", "score", "sample_decode", "total"];

/// Buffer sizes of the growth sweep.
const GROWTH_SIZES: [usize; 7] = [1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000];

/// Least-squares slope of `ln y` on `ln x` over the points with `x ≥ from` and `y > 0`.
fn growth_exponent(points: &[(usize, f64)], from: usize) -> f64 {
    let p: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x >= from && *y > 0.0)
        .map(|(x, y)| ((*x as f64).ln(), y.ln()))
        .collect();
    let n = p.len() as f64;
    let (mx, my) = (
        p.iter().map(|q| q.0).sum::<f64>() / n,
        p.iter().map(|q| q.1).sum::<f64>() / n,
    );
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    let sxx: f64 = p.iter().map(|q| (q.0 - mx) * (q.0 - mx)).sum();
    sxy / sxx
}

/// One curve of the growth sweep: its name and, per stage, `(n, ms)` points.
type Curve = (String, Vec<[(usize, f64); GROWTH_SIZES.len()]>);

fn growth_case<const S: usize, const K: usize>(name: &str, vae: VaeConfig) -> Curve {
    let mut per_stage = vec![[(0usize, 0.0f64); GROWTH_SIZES.len()]; STAGES.len()];
    for (i, &n) in GROWTH_SIZES.iter().enumerate() {
        let (ms, r) = one_refit::<S, K>(n, vae, 0);
        let stages: Vec<String> = STAGES
            .iter()
            .zip(ms)
            .map(|(s, v)| format!("\"{s}_ms\":{v:.2}"))
            .collect();
        println!(
            "{{\"growth\":\"{name}\",\"states\":{},\"state_dim\":{S},\"k\":{K},{},\"us_per_state\":{:.3},\"spread_bandwidths\":{:.1}}}",
            r.failed + r.successful,
            stages.join(","),
            ms[5] * 1e3 / n as f64,
            r.spread_in_bandwidths,
        );
        for (stage, v) in per_stage.iter_mut().zip(ms) {
            stage[i] = (n, v);
        }
    }
    let exps: Vec<String> = STAGES
        .iter()
        .zip(&per_stage)
        .map(|(s, pts)| format!("\"{s}\":{:.2}", growth_exponent(pts, 10_000)))
        .collect();
    println!(
        "{{\"growth_exponent\":\"{name}\",\"from_states\":10000,{}}}",
        exps.join(",")
    );
    (name.to_string(), per_stage)
}

#[cfg(feature = "lab")]
fn draw(curves: &[Curve], dir: &std::path::Path) {
    use gene_host::plot::{Bounds, Chart, Series, write_figure};
    std::fs::create_dir_all(dir).unwrap();
    // One log-log chart per case: the total, each costly stage, and a slope-1 line through
    // the first total (what linear growth would be).
    for (name, stages) in curves {
        let log = |pts: &[(usize, f64)]| -> Vec<[f64; 2]> {
            pts.iter()
                .filter(|(_, ms)| *ms > 0.0)
                .map(|(n, ms)| [(*n as f64).log10(), ms.log10()])
                .collect()
        };
        let mut series: Vec<Series> = [
            (5, "total"),
            (0, "VAE training"),
            (1, "encoding"),
            (2, "KDE fit"),
            (3, "scoring"),
        ]
        .iter()
        .map(|&(s, label)| Series {
            label: label.into(),
            points: log(&stages[s]),
            band: None,
        })
        .collect();
        let (n0, t0) = stages[5][0];
        series.push(Series {
            label: "linear in n (slope 1)".into(),
            points: GROWTH_SIZES
                .iter()
                .map(|&n| [(n as f64).log10(), (t0 * n as f64 / n0 as f64).log10()])
                .collect(),
            band: None,
        });
        let chart = Chart {
            title: format!("Refit cost, {name}"),
            x_label: "log10 buffered states".into(),
            y_label: "log10 ms".into(),
            series,
            y_range: None,
            y_bounds: Bounds::ANY,
        };
        let slug: String = name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() {
                    c.to_ascii_lowercase()
                } else {
                    '_'
                }
            })
            .collect();
        let stem = dir.join(format!("refit_growth_{slug}"));
        for f in write_figure(&chart.sized(640, 420), &stem).unwrap() {
            eprintln!("wrote {}", f.display());
        }
    }
}

#[cfg(not(feature = "lab"))]
fn draw(_: &[Curve], _: &std::path::Path) {
    eprintln!("--figure needs the `lab` feature");
}

fn growth(figure: Option<std::path::PathBuf>) {
    let curves = vec![
        growth_case::<2, 1>("2-D k=1 default", VaeConfig::default()),
        growth_case::<2, 1>("2-D k=1 reference", VaeConfig::reference()),
        growth_case::<37, 5>("37-D k=5 default", VaeConfig::default()),
        growth_case::<37, 5>("37-D k=5 reference", VaeConfig::reference()),
    ];
    if let Some(dir) = figure {
        draw(&curves, &dir);
    }
}

/// A refit's generation again in gene-core, on its own model: the encodings of `B0` and `B1`
/// (in the KDE's tree order), the candidates with their scores, and the generator's settings.
struct Regenerated<const K: usize> {
    failed: Vec<gene_core::kde::Encoded<K>>,
    successful: Vec<gene_core::kde::Encoded<K>>,
    candidates: Vec<[f32; K]>,
    scores: Vec<f32>,
    config: gene_core::GeneratorConfig,
    report: gene_core::GenerationReport<K>,
}

/// The refit's model (its blob, 37-D states embedded in 64 components) encodes the buffered
/// states `b0` and `b1` again, and gene-core's generator fits and scores as GENE does (same
/// KDE storage, `|Z|`, bandwidth and ε as `config`).
fn regenerate<const K: usize>(
    gene: &Gene,
    config: &GeneConfig,
    b0: &[Vec<f32>],
    b1: &[Vec<f32>],
) -> Regenerated<K> {
    use gene_core::kde::Encoded;
    use gene_core::{GeneratorConfig, Model, Workspace};
    const SC: usize = 64;
    let (model, dim) =
        Model::<SC, K, 32, 32>::from_blob_embedded(gene.model_blob().unwrap()).unwrap();
    assert_eq!(dim, 37);
    let pad = |v: &[Vec<f32>]| -> Vec<[f32; SC]> {
        v.iter()
            .map(|s| core::array::from_fn(|d| if d < dim { s[d] } else { 0.0 }))
            .collect()
    };
    let (f, s) = (pad(b0), pad(b1));
    let lens = Workspace::<K>::lens(f.len(), s.len(), 10_000, 0);
    let unset = Encoded {
        z: [0.0; K],
        source: 0,
    };
    let (mut failed, mut successful) = (vec![unset; f.len()], vec![unset; s.len()]);
    let (mut st0, mut st1) = (vec![0.0; 1 << 18], vec![0.0; 1 << 18]);
    let mut candidates = vec![[0.0f32; K]; lens.candidates];
    let mut scores = vec![0.0; lens.candidates];
    let mut out = vec![[0.0f32; SC]; 200];
    let gen_config = GeneratorConfig {
        bandwidth: config.bandwidth,
        epsilon: config.epsilon,
        candidates: 10_000,
        ..GeneratorConfig::default()
    };
    let ws = Workspace {
        failed_encodings: &mut failed,
        successful_encodings: &mut successful,
        failed_grid: &mut st0,
        successful_grid: &mut st1,
        candidates: &mut candidates,
        scores: &mut scores,
    };
    let mut rng = Pcg64::seed_from_u64(1);
    let report = gene_core::generate_observed(
        &model.vae,
        &f,
        &s,
        ws,
        &gen_config,
        200,
        &mut out,
        &mut rng,
        &mut |_| {},
    )
    .unwrap();
    Regenerated {
        failed,
        successful,
        candidates,
        scores,
        config: gen_config,
        report,
    }
}

/// `-- --kde-error`: the scoring error on the reference 37-D refit's own encodings. The
/// refit's model encodes the same buffered states again and gene-core's generator fits and
/// scores as GENE does ([`regenerate`]), and every tenth
/// candidate's score `|f0 − f1|` is compared with the naive `f64` sums; the error is given as
/// a fraction of the larger density's maximum over those candidates (the bound: 1e-6 of each
/// `sup f`, so at most 2e-6 of the larger). For each of the bench's three refits (GENE seeds
/// 0, 1, 2).
fn kde_error(seed: u64) {
    use gene_core::kde::naive_density;
    const K: usize = 5;
    let n = 20_000;
    let config = refit_config(n, K, VaeConfig::reference(), seed);
    let mut gene = Gene::new(37, config).unwrap();
    let [b0, b1] = fill::<37>(&mut gene, n, 7);
    let Regenerated {
        failed: enc0,
        successful: enc1,
        candidates,
        scores,
        config: cfg,
        report,
    } = regenerate::<K>(&gene, &config, &b0, &b1);
    let h = cfg.bandwidth;
    // The stored scores are the densities times `score_scale` (1 at these settings).
    let scale = gene_core::score_scale(h, 5);
    let (mut max_f, mut max_err) = (0.0f64, 0.0f64);
    for (z, &score) in candidates.iter().zip(&scores).step_by(10) {
        let (f0, f1) = (naive_density(&enc0, z, h), naive_density(&enc1, z, h));
        max_f = max_f.max(f0).max(f1);
        max_err = max_err.max((score as f64 / scale - (f0 - f1).abs()).abs());
    }
    println!(
        "{{\"case\":\"refit_37d_k5_reference_kde_error\",\"seed\":{seed},\"failed\":{},\"successful\":{},\"checked_candidates\":{},\"score_err_over_max\":{:.2e},\"kde_methods\":\"{:?}\"}}",
        enc0.len(),
        enc1.len(),
        candidates.len().div_ceil(10),
        max_err / max_f,
        [report.failed_method, report.successful_method],
    );
}

/// `-- --growth-terms`: why scoring at k = 5 grows as it does. For the 37-D, k = 5 refit at our
/// defaults at each buffer size from 10^4 states: the refit's scoring time and spread, then,
/// on the same model's encodings of `B0` ([`regenerate`]), the exact path's
/// kernel terms per query (the encodings within the truncation radius of every tenth
/// candidate, [`gene_core::kde::Kde::ball_count`]), and the time of evaluating `f0` at the
/// 10,000 candidates in the generator's order and in Morton order (a cache-locality check:
/// the same densities, so the same bits), with the time per term, and in the generator's order
/// on the tree without its bounding boxes (fitted with no storage: the same bits, checked).
fn growth_terms(sizes: &[usize]) {
    use gene_core::kde::Kde;
    const K: usize = 5;
    for &n in sizes {
        let config = refit_config(n, K, VaeConfig::default(), 0);
        let mut gene = Gene::new(37, config).unwrap();
        let [b0, b1] = fill::<37>(&mut gene, n, 7);
        let r = gene.refits()[0].clone();
        let Regenerated {
            failed: mut enc0,
            candidates,
            config: cfg,
            ..
        } = regenerate::<K>(&gene, &config, &b0, &b1);
        drop((b0, b1));
        // The unboxed tree (no storage) first, on a copy: the same terms and bits without the
        // bounding boxes the generator's storage holds.
        let mut plain_enc = enc0.clone();
        let plain = Kde::fit(&mut plain_enc, &mut [], cfg.bandwidth).unwrap();
        let mut st0 = vec![0.0; 1 << 18];
        let kde = Kde::fit(&mut enc0, &mut st0, cfg.bandwidth).unwrap();
        let terms: Vec<usize> = candidates
            .iter()
            .step_by(10)
            .map(|z| kde.ball_count(z))
            .collect();
        let mean_terms = terms.iter().sum::<usize>() as f64 / terms.len() as f64;
        let max_terms = terms.iter().copied().max().unwrap_or(0);
        // Morton order of the candidates over the box they were drawn from (10 bits per axis).
        let (lo, hi) = candidates.iter().fold(
            ([f32::INFINITY; K], [f32::NEG_INFINITY; K]),
            |(mut lo, mut hi), z| {
                for d in 0..K {
                    lo[d] = lo[d].min(z[d]);
                    hi[d] = hi[d].max(z[d]);
                }
                (lo, hi)
            },
        );
        let morton = |z: &[f32; K]| -> u64 {
            let mut key = 0u64;
            let cells: [u64; K] = core::array::from_fn(|d| {
                let u = (z[d] - lo[d]) / (hi[d] - lo[d]).max(f32::MIN_POSITIVE);
                (u.clamp(0.0, 1.0) * 1023.0) as u64
            });
            for bit in (0..10).rev() {
                for c in cells {
                    key = (key << 1) | ((c >> bit) & 1);
                }
            }
            key
        };
        let mut sorted = candidates.clone();
        sorted.sort_by_key(|z| morton(z));
        let mut dens = vec![0.0f64; candidates.len()];
        let time = |kde: &Kde<'_, K>, qs: &[[f32; K]], dens: &mut [f64]| -> f64 {
            (0..3)
                .map(|_| {
                    let c0 = cpu_ms();
                    kde.evaluate(qs, dens).unwrap();
                    cpu_ms() - c0
                })
                .fold(f64::INFINITY, f64::min)
        };
        let unboxed_ms = time(&plain, &candidates, &mut dens);
        let unboxed_bits: Vec<u64> = dens.iter().map(|v| v.to_bits()).collect();
        let given_ms = time(&kde, &candidates, &mut dens);
        let check: f64 = dens.iter().sum();
        let boxed_same_bits = dens.iter().map(|v| v.to_bits()).eq(unboxed_bits);
        let morton_ms = time(&kde, &sorted, &mut dens);
        let check_sorted: f64 = dens.iter().sum();
        let per_term_ns = given_ms * 1e6 / (candidates.len() as f64 * mean_terms);
        println!(
            "{{\"growth_terms\":\"37-D k=5 default\",\"states\":{},\"failed\":{},\"spread_bandwidths\":{:.1},\"refit_score_ms\":{:.1},\"radius_bandwidths\":{:.3},\"mean_terms_per_query\":{mean_terms:.0},\"max_terms_per_query\":{max_terms},\"terms_over_failed\":{:.5},\"f0_eval_ms\":{given_ms:.1},\"f0_eval_unboxed_ms\":{unboxed_ms:.1},\"boxed_nodes\":{},\"boxed_same_bits\":{boxed_same_bits},\"f0_eval_morton_ms\":{morton_ms:.1},\"ns_per_term\":{per_term_ns:.2},\"same_sum\":{},\"kde_method\":\"{:?}\"}}",
            r.failed + r.successful,
            kde.len(),
            r.spread_in_bandwidths,
            r.times.score.as_secs_f64() * 1e3,
            kde.radius() / cfg.bandwidth.get() as f64,
            mean_terms / kde.len() as f64,
            kde.boxed_nodes(),
            (check - check_sorted).abs() <= 1e-9 * check.abs(),
            kde.method(),
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if !args.iter().any(|a| a == "--bench") {
        return;
    }
    if args.iter().any(|a| a == "--kde-error") {
        for seed in 0..3 {
            kde_error(seed);
        }
        return;
    }
    if args.iter().any(|a| a == "--growth-terms") {
        // `-- --growth-terms [N…]`: those buffer sizes (default 10^4 to 10^6).
        let sizes: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
        let default = [10_000, 30_000, 100_000, 300_000, 1_000_000];
        growth_terms(if sizes.is_empty() { &default } else { &sizes });
        return;
    }
    if args.iter().any(|a| a == "--growth") {
        let figure = args
            .iter()
            .position(|a| a == "--figure")
            .and_then(|i| args.get(i + 1))
            .map(|f| {
                // `cargo bench` runs a bench in its package's directory: a relative path is
                // taken from the workspace root, where the README's command is typed.
                let f = std::path::Path::new(f);
                if f.is_relative() {
                    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                        .join("..")
                        .join(f)
                } else {
                    f.to_path_buf()
                }
            });
        growth(figure);
        return;
    }
    // `--case NAME`: only the case of that name (for a profiler).
    let only = args
        .iter()
        .position(|a| a == "--case")
        .and_then(|i| args.get(i + 1));
    let wanted = |name: &str| only.is_none_or(|o| o == name);
    // `--every-seed`: every refit's line, not only the best one's.
    let every_seed = args.iter().any(|a| a == "--every-seed");
    for (label, vae) in [
        ("reference", VaeConfig::reference()),
        ("default", VaeConfig::default()),
    ] {
        let name = format!("refit_2d_k1_{label}");
        if wanted(&name) {
            case::<2, 1>(&name, 10_000, vae, every_seed);
        }
        let name = format!("refit_37d_k5_{label}");
        if wanted(&name) {
            case::<37, 5>(&name, 20_000, vae, every_seed);
        }
    }
}
