//! A run's figures (`gene plot`): the learning curve and GENE's generated start states with
//! `f0`, `f1`, `f` (paper Fig. 4). What an environment looks like and where the bodies of a
//! generator state lie come from its registry entry.

use std::path::{Path, PathBuf};

use super::record::{OutputError, RefitsRecord, read_curve};

/// Draw a run directory's figures, each as `.png` and `.svg`: `learning_curve` and, when GENE
/// refitted, `generated_starts` (paper Fig. 4: generated start states over the top view and
/// `f0`, `f1`, `f` over the encoding space at up to four refits). Returns the files written.
pub fn plot_run(dir: &Path) -> Result<Vec<PathBuf>, OutputError> {
    use crate::env::render::{Overlay, render};
    use crate::plot::{
        Bounds, Chart, Panel, Panels, Series, density_chart, moving_average, write_figure,
    };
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
        y_bounds: Bounds::RATE,
    };
    written.extend(chart.write(&dir.join("learning_curve"), 720, 420)?);

    let detail = RefitsRecord::read(dir)?;
    let refits = &detail.refits;
    if refits.is_empty() {
        return Ok(written);
    }
    let env = detail.env.entry();
    let scene = (env.scene)(detail.env).map_err(|e| OutputError::Format {
        path: dir.join("refits.json"),
        message: e.to_string(),
    })?;
    let picks: Vec<usize> = {
        let n = refits.len();
        let mut v: Vec<usize> = (0..4.min(n))
            .map(|i| if n <= 4 { i } else { i * (n - 1) / 3 })
            .collect();
        v.dedup();
        v
    };
    let cell = 300;
    let mut panels = Vec::with_capacity(picks.len());
    for &i in &picks {
        let r = &refits[i];
        // Where the bodies of each generated state lie (the torso's (x, y) of a full Maze
        // Ant state, every agent of a Cooperative Navigation one).
        let heat: Vec<[f32; 2]> = r.starts.iter().flat_map(|s| (env.positions)(s)).collect();
        let overlay = Overlay {
            heat: &heat,
            bins: 30,
            size: cell,
            ..Default::default()
        };
        let profile: Vec<[f64; 4]> = r.profile.iter().map(|p| p.map(f64::from)).collect();
        panels.push(Panel {
            title: format!("refit {} (episode {})", r.refit, r.episode),
            top_view: render(scene.as_ref(), &overlay)?,
            chart: (!profile.is_empty()).then(|| density_chart(&profile)),
        });
    }
    let figure = Panels {
        panels,
        cell,
        chart_height: 240,
    };
    written.extend(write_figure(&figure, &dir.join("generated_starts"))?);
    Ok(written)
}
