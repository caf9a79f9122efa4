//! The abstraction plot (`marvel plot`): the TVLG symbolic rollout's per-step interval bounds against sampled real
//! rollouts, one panel per state dimension (the paper's Fig. 2c and 6), as a PNG.
//!
//! Two sources:
//! - `--run DIR`: a Marvel-loop run. The policy and model are its first safe policy
//!   (`safe/iter-N/`, or the one `--safe-iteration` names), else the last iteration's model
//!   with the policy it was fitted for (`model.json`, `model_policy.json`). Fresh rollouts of the
//!   run's environment are sampled for the plot.
//! - `--log FILE.h5`: an accuracy log of `marvel accuracy` (its bounds and real states).
//!
//! The red band is `γ_I^n` (the interval hull of the means widened by n·σ), the dashed lines the
//! hull of the means alone, the thin lines the real rollouts (up to `--rollouts` of them).

//! The job takes a [`PlotJob`] and returns a [`PlotSummary`] (`Serialize`); it prints nothing.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::learn::marvel_loop::{benchmark_of, load};
use crate::learn::plot::{fonts, write_png};
use crate::learn::run_dir::RunDir;

/// Where the plot's bounds and rollouts come from.
#[derive(Debug, Clone)]
pub enum PlotSource {
    /// A Marvel-loop run directory; `safe_iteration` picks a safe policy (default: the first).
    Run {
        dir: PathBuf,
        safe_iteration: Option<usize>,
    },
    /// An accuracy log (HDF5) written by `marvel accuracy`.
    Log(PathBuf),
}

/// What to plot.
#[derive(Debug, Clone)]
pub struct PlotJob {
    pub source: PlotSource,
    /// Real rollouts to draw (and, from a run, to sample).
    pub rollouts: usize,
    /// Only these dimensions (default: all).
    pub dims: Option<Vec<usize>>,
    /// Seed of the sampled rollouts (from a run).
    pub seed: u64,
    /// The PNG to write (default: RUN_DIR/plots/abstraction.png, or the log's name with .png).
    pub out: Option<PathBuf>,
}

/// What the plot shows and where it went.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlotSummary {
    pub title: String,
    /// The PNG written.
    pub out: String,
    /// The state coordinates drawn, one panel each.
    pub coords: Vec<String>,
    /// Real rollouts drawn.
    pub rollouts: usize,
}

/// Builds the plot and writes the PNG.
pub fn run(job: &PlotJob) -> anyhow::Result<PlotSummary> {
    let (plot, default_out) = match &job.source {
        PlotSource::Run {
            dir,
            safe_iteration,
        } => from_run(job, dir, *safe_iteration)?,
        PlotSource::Log(log) => from_log(job, log)?,
    };
    let out = job.out.clone().unwrap_or(default_out);
    draw(&plot, job.dims.as_deref(), &out)?;
    let coords = match &job.dims {
        Some(dims) => dims.iter().map(|&j| plot.coords[j].clone()).collect(),
        None => plot.coords.clone(),
    };
    Ok(PlotSummary {
        title: plot.title,
        out: out.display().to_string(),
        coords,
        rollouts: plot.rollouts.len(),
    })
}

/// What one plot shows.
pub struct AbstractionPlot {
    pub title: String,
    pub coords: Vec<String>,
    /// Per step `t = 0..=H`: widened bounds and the bounds of the means, `[H+1][d]`.
    pub lower: Vec<Vec<f64>>,
    pub upper: Vec<Vec<f64>>,
    pub mean_lower: Vec<Vec<f64>>,
    pub mean_upper: Vec<Vec<f64>>,
    /// Real rollouts: `rollouts[i][t][j]`, each as long as it ran.
    pub rollouts: Vec<Vec<Vec<f64>>>,
}

fn from_run(
    job: &PlotJob,
    root: &Path,
    safe_iteration: Option<usize>,
) -> anyhow::Result<(AbstractionPlot, PathBuf)> {
    let dir = RunDir::open(root)?;
    let (config, state) = load(&dir)?;
    let bench = benchmark_of(&config, &dir)?;
    let safe_iterations = state
        .learner
        .unknown()
        .map(|l| l.safe_iterations.clone())
        .unwrap_or_default();
    let (policy_path, model_path, which) =
        match safe_iteration.or_else(|| safe_iterations.first().copied()) {
            Some(i) => {
                let sub = format!("safe/iter-{i:05}");
                anyhow::ensure!(
                    dir.path(&sub).is_dir(),
                    "{}: no safe policy at iteration {i} (safe iterations: {:?})",
                    root.display(),
                    safe_iterations
                );
                (
                    dir.path(&format!("{sub}/policy.json")),
                    dir.path(&format!("{sub}/model.json")),
                    format!("safe policy of iteration {i}"),
                )
            }
            None => (
                dir.path("model_policy.json"),
                dir.path("model.json"),
                format!(
                    "iteration {} (no safe policy)",
                    state.iteration.saturating_sub(1)
                ),
            ),
        };
    let policy = crate::jobs::accuracy::load_loop_policy(&policy_path, &bench)?;
    let model = crate::jobs::accuracy::load_model(&model_path, &bench)?;
    let r = crate::jobs::accuracy::measure_as_loop(
        &bench,
        &policy,
        &policy_path.display().to_string(),
        Some(model),
        0,
        job.rollouts.max(1),
        bench.settings.coverage,
        bench.horizon,
        job.seed,
    )?;
    let b = &r.fresh;
    let rollouts = (0..b.n)
        .map(|i| {
            let len = if b.diverged[i] {
                b.lengths[i].saturating_sub(1)
            } else {
                b.lengths[i]
            };
            (0..=len).map(|t| b.state(i, t).to_vec()).collect()
        })
        .collect();
    let rows = |boxes: &[crate::absint::IntervalBox], upper: bool| -> Vec<Vec<f64>> {
        boxes
            .iter()
            .map(|x| {
                let v = if upper { &x.upper } else { &x.lower };
                v.iter().copied().collect()
            })
            .collect()
    };
    let (outside, total) = (r.counts.states_outside, r.counts.states);
    let plot = AbstractionPlot {
        title: format!(
            "{} ({}, {which}): TVLG bounds at n = {} vs {} real rollouts ({outside}/{total} states outside)",
            bench.name,
            config.method.name(),
            bench.settings.coverage,
            b.n
        ),
        coords: bench.variables.clone(),
        lower: rows(&r.rollout.boxes, false),
        upper: rows(&r.rollout.boxes, true),
        mean_lower: rows(&r.rollout.mean_boxes, false),
        mean_upper: rows(&r.rollout.mean_boxes, true),
        rollouts,
    };
    Ok((plot, dir.path("plots/abstraction.png")))
}

fn from_log(job: &PlotJob, path: &Path) -> anyhow::Result<(AbstractionPlot, PathBuf)> {
    let shown = path.display().to_string();
    let err = |e: hdf5::Error| anyhow::anyhow!("{shown}: cannot read accuracy log: {e}");
    let file = hdf5::File::open(path).map_err(err)?;
    let read = |name: &str| -> anyhow::Result<(Vec<f64>, Vec<usize>)> {
        let ds = file.dataset(name).map_err(|e| {
            anyhow::anyhow!("{shown}: dataset `{name}`: {e} (expected a log of `marvel accuracy`)")
        })?;
        Ok((ds.read_raw::<f64>().map_err(err)?, ds.shape()))
    };
    let (states, shape) = read("states")?;
    anyhow::ensure!(
        shape.len() == 3 && shape[1] > 0,
        "{shown}: dataset `states`: expected shape [N, T+1, n], found {shape:?}"
    );
    let (n, steps, d) = (shape[0], shape[1], shape[2]);
    let lengths: Vec<u64> = file
        .dataset("lengths")
        .and_then(|ds| ds.read_raw::<u64>())
        .map_err(err)?;
    let diverged: Vec<u8> = file
        .dataset("diverged")
        .and_then(|ds| ds.read_raw::<u8>())
        .map_err(err)?;
    let grid = |name: &str| -> anyhow::Result<Vec<Vec<f64>>> {
        let (v, s) = read(name)?;
        anyhow::ensure!(
            s.len() == 2 && s[1] == d,
            "{shown}: dataset `{name}`: expected shape [H+1, {d}], found {s:?}"
        );
        Ok(v.chunks(d).map(<[f64]>::to_vec).collect())
    };
    let attr = |name: &str| -> String {
        file.attr(name)
            .and_then(|a| a.read_scalar::<hdf5::types::VarLenUnicode>())
            .map(|s| s.as_str().to_string())
            .unwrap_or_default()
    };
    let coverage = file
        .attr("coverage")
        .and_then(|a| a.read_scalar::<f64>())
        .unwrap_or(f64::NAN);
    let coords: Vec<String> = {
        let c = attr("state_coords");
        let names: Vec<String> = c.split('\n').map(str::to_string).collect();
        if names.len() == d {
            names
        } else {
            (0..d).map(|j| format!("x{j}")).collect()
        }
    };
    let take = job.rollouts.min(n);
    let rollouts = (0..take)
        .map(|i| {
            let len = lengths.get(i).copied().unwrap_or(0) as usize;
            let len = if diverged.get(i).copied().unwrap_or(0) != 0 {
                len.saturating_sub(1)
            } else {
                len
            };
            (0..=len.min(steps - 1))
                .map(|t| states[(i * steps + t) * d..(i * steps + t + 1) * d].to_vec())
                .collect()
        })
        .collect();
    let plot = AbstractionPlot {
        title: format!(
            "{}: TVLG bounds at n = {coverage} vs {take} of {n} real rollouts",
            attr("benchmark")
        ),
        coords,
        lower: grid("lower")?,
        upper: grid("upper")?,
        mean_lower: grid("mean_lower")?,
        mean_upper: grid("mean_upper")?,
        rollouts,
    };
    Ok((plot, path.with_extension("png")))
}

/// Draws `plot` (the dimensions `dims`, all when `None`) into a PNG at `path`.
pub fn draw(plot: &AbstractionPlot, dims: Option<&[usize]>, path: &Path) -> anyhow::Result<()> {
    let d = plot.coords.len();
    let dims: Vec<usize> = match dims {
        Some(ds) => {
            for &j in ds {
                anyhow::ensure!(
                    j < d,
                    "--dims: dimension {j} does not exist (the state has {d})"
                );
            }
            ds.to_vec()
        }
        None => (0..d).collect(),
    };
    anyhow::ensure!(!dims.is_empty(), "--dims: no dimension to plot");
    let cols = dims.len().min(3);
    let rows = dims.len().div_ceil(cols);
    let (pw, ph) = (480u32, 320u32);
    let (w, h) = (pw * cols as u32, ph * rows as u32 + 40);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let text = fonts();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let (head, body) = root.split_vertically(40);
        if text {
            head.titled(&plot.title, ("sans-serif", 18))?;
        }
        let panels = body.split_evenly((rows, cols));
        for (panel, &j) in panels.iter().zip(&dims) {
            let steps = plot.lower.len();
            let mut lo = f64::INFINITY;
            let mut hi = f64::NEG_INFINITY;
            let finite = |x: f64| x.is_finite() && x.abs() < 1e12;
            for t in 0..steps {
                for x in [plot.lower[t][j], plot.upper[t][j]] {
                    if finite(x) {
                        lo = lo.min(x);
                        hi = hi.max(x);
                    }
                }
            }
            for r in &plot.rollouts {
                for s in r {
                    if finite(s[j]) {
                        lo = lo.min(s[j]);
                        hi = hi.max(s[j]);
                    }
                }
            }
            if !(lo.is_finite() && hi.is_finite()) {
                (lo, hi) = (-1.0, 1.0);
            }
            let pad = ((hi - lo) * 0.05).max(1e-9);
            let mut builder = ChartBuilder::on(panel);
            builder
                .margin(8)
                .x_label_area_size(if text { 30 } else { 2 })
                .y_label_area_size(if text { 60 } else { 2 });
            if text {
                builder.caption(&plot.coords[j], ("sans-serif", 15));
            }
            let mut chart = builder
                .build_cartesian_2d(0f64..(steps.max(2) - 1) as f64, (lo - pad)..(hi + pad))?;
            if text {
                chart.configure_mesh().x_desc("step").draw()?;
            }
            let band: Vec<(f64, f64)> = (0..steps)
                .map(|t| (t as f64, plot.upper[t][j]))
                .chain((0..steps).rev().map(|t| (t as f64, plot.lower[t][j])))
                .filter(|(_, y)| finite(*y))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(
                band,
                RGBColor(214, 39, 40).mix(0.2),
            )))?;
            for (series, style) in [
                (&plot.upper, RGBColor(214, 39, 40).stroke_width(2)),
                (&plot.lower, RGBColor(214, 39, 40).stroke_width(2)),
                (
                    &plot.mean_upper,
                    RGBColor(214, 39, 40).mix(0.6).stroke_width(1),
                ),
                (
                    &plot.mean_lower,
                    RGBColor(214, 39, 40).mix(0.6).stroke_width(1),
                ),
            ] {
                let pts: Vec<(f64, f64)> = (0..steps)
                    .map(|t| (t as f64, series[t][j]))
                    .filter(|(_, y)| finite(*y))
                    .collect();
                chart.draw_series(LineSeries::new(pts, style))?;
            }
            for r in &plot.rollouts {
                let pts: Vec<(f64, f64)> = r
                    .iter()
                    .enumerate()
                    .map(|(t, s)| (t as f64, s[j]))
                    .filter(|(_, y)| finite(*y))
                    .collect();
                chart.draw_series(LineSeries::new(pts, RGBColor(31, 119, 180).mix(0.5)))?;
            }
        }
        root.present()?;
    }
    write_png(path, &buffer, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> AbstractionPlot {
        let steps = 5;
        AbstractionPlot {
            title: "t".into(),
            coords: vec!["x".into(), "v".into()],
            lower: vec![vec![-1.0, -2.0]; steps],
            upper: vec![vec![1.0, 2.0]; steps],
            mean_lower: vec![vec![-0.5, -1.0]; steps],
            mean_upper: vec![vec![0.5, 1.0]; steps],
            rollouts: vec![(0..steps).map(|t| vec![0.1 * t as f64, f64::NAN]).collect()],
        }
    }

    #[test]
    fn draw_writes_a_png_with_one_panel_per_dimension_and_refuses_a_missing_dimension() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("a.png");
        draw(&tiny(), None, &out).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // Two panels side by side: 2 × 480 pixels wide.
        assert_eq!(
            u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]),
            960
        );
        let e = draw(&tiny(), Some(&[2]), &tmp.path().join("b.png"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--dims: dimension 2 does not exist (the state has 2)"),
            "{e}"
        );
        assert!(!tmp.path().join("b.png").exists());
    }
}
