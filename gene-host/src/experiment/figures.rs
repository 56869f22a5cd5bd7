//! A run's figures (`gene plot`): the learning curve and GENE's generated start states with
//! `f0`, `f1`, `f` (paper Fig. 4). What an environment looks like and where the bodies of a
//! generator state lie come from its registry entry.

use std::path::{Path, PathBuf};

use super::record::{OutputError, RefitsRecord, read_curve};

/// Draw a run directory's figures: `learning_curve.png` and, when GENE refitted,
/// `generated_starts.png` (paper Fig. 4: generated start states over the top view and
/// `f0`, `f1`, `f` over the encoding space at up to four refits). Returns the files written.
pub fn plot_run(dir: &Path) -> Result<Vec<PathBuf>, OutputError> {
    use crate::plot::{Chart, Image, Series, moving_average};
    let mut written = Vec::new();
    let curve = read_curve(dir)?;
    let episode: Vec<f64> = curve.iter().map(|r| r.episode).collect();
    let success: Vec<f64> = curve.iter().map(|r| r.success).collect();
    let generated: Vec<f64> = curve.iter().map(|r| r.generated).collect();
    let eval: Vec<[f64; 2]> = curve
        .iter()
        .filter_map(|r| r.eval.map(|e| [r.episode, e]))
        .collect();
    let window = (episode.len() / 20).clamp(1, 100);
    let smooth = |xs: &[f64]| -> Vec<[f64; 2]> {
        episode
            .iter()
            .zip(moving_average(xs, window))
            .map(|(&e, v)| [e, v])
            .collect()
    };
    let eval_y: Vec<f64> = eval.iter().map(|p| p[1]).collect();
    let eval_smooth: Vec<[f64; 2]> = eval
        .iter()
        .zip(moving_average(&eval_y, window))
        .map(|(p, v)| [p[0], v])
        .collect();
    let chart = Chart {
        title: format!(
            "{} (moving average over {window} episodes)",
            dir.file_name().and_then(|n| n.to_str()).unwrap_or("run")
        ),
        x_label: "training episode".into(),
        y_label: "rate".into(),
        series: vec![
            Series {
                label: "training success".into(),
                points: smooth(&success),
                band: None,
            },
            Series {
                label: "evaluation success".into(),
                points: eval_smooth,
                band: None,
            },
            Series {
                label: "generated starts".into(),
                points: smooth(&generated),
                band: None,
            },
        ],
        y_range: Some([0.0, 1.0]),
    };
    let path = dir.join("learning_curve.png");
    chart.write_png(&path, 720, 420)?;
    written.push(path);

    let detail = RefitsRecord::read(dir)?;
    let refits = &detail.refits;
    if refits.is_empty() {
        return Ok(written);
    }
    let env = detail.env;
    let picks: Vec<usize> = {
        let n = refits.len();
        let mut v: Vec<usize> = (0..4.min(n))
            .map(|i| if n <= 4 { i } else { i * (n - 1) / 3 })
            .collect();
        v.dedup();
        v
    };
    let (cell, chart_h) = (300u32, 240u32);
    let mut img = Image::new(cell * picks.len() as u32, cell + chart_h + 24);
    for (col, &i) in picks.iter().enumerate() {
        let r = &refits[i];
        let heat: Vec<[f32; 2]> = r
            .starts
            .iter()
            .flat_map(|s| (env.entry().positions)(s))
            .collect();
        let overlay = crate::env::render::Overlay {
            heat: &heat,
            bins: 30,
            size: cell,
            ..Default::default()
        };
        let scene = (env.entry().scene)(env).map_err(|e| OutputError::Format {
            path: dir.join("refits.json"),
            message: e.to_string(),
        })?;
        let canvas = crate::env::render::render(scene.as_ref(), &overlay)?;
        img.blit(&canvas, (col as u32 * cell) as i64, 20);
        let label = format!("refit {} (episode {})", r.refit, r.episode);
        img.text((col as u32 * cell) as i64 + 8, 4, &label, 1, [0, 0, 0]);
        let profile: Vec<[f64; 4]> = r.profile.iter().map(|p| p.map(f64::from)).collect();
        if !profile.is_empty() {
            let series = |label: &str, j: usize| Series {
                label: label.into(),
                points: profile.iter().map(|p| [p[0], p[j]]).collect(),
                band: None,
            };
            let chart = Chart {
                title: String::new(),
                x_label: "encoding z".into(),
                y_label: "density".into(),
                series: vec![series("f0", 1), series("f1", 2), series("f", 3)],
                y_range: None,
            };
            chart.draw(
                &mut img,
                (col as u32 * cell) as i64,
                (cell + 24) as i64,
                cell as i64,
                chart_h as i64,
            );
        }
    }
    let path = dir.join("generated_starts.png");
    img.write_png(&path)?;
    written.push(path);
    Ok(written)
}
