//! PNG plots of the abstract safety loss per iteration (like the paper's Fig. 2b and 4), drawn
//! with `plotters`' bitmap backend. Text uses DejaVu Sans from the system fonts
//! (`fonts-dejavu-core`); without it the plot is drawn without labels.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::learn::run_dir::write_atomic;

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers the font once; whether text can be drawn.
pub fn fonts() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

pub const COLORS: [RGBColor; 4] = [
    RGBColor(128, 128, 0),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

/// Largest magnitude an axis shows. Values beyond it (and infinities, and the `f64::MAX` a run
/// history records for an infinite loss) are drawn at the axis edge: `plotters` loops without
/// end or exhausts memory on a range that is not finite or spans hundreds of decades.
pub const AXIS_LIMIT: f64 = 1e100;

/// The log-scale range `lo..hi` for the positive values up to `AXIS_LIMIT` (smaller ones count
/// as `1/AXIS_LIMIT`, larger ones are off-scale): at least one decade wide, `1e-3..1` when
/// there is none.
pub fn log_axis(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (floor, ceil) = (1.0 / AXIS_LIMIT, AXIS_LIMIT);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| *v > 0.0 && *v <= ceil) {
        let v = v.max(floor);
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (1e-3, 1.0);
    }
    let (lo, hi) = ((lo / 2.0).max(floor), (hi * 2.0).min(ceil));
    if hi < lo * 10.0 {
        ((hi / 10.0).max(floor), (lo * 10.0).min(ceil))
    } else {
        (lo, hi)
    }
}

/// The linear range `lo..hi` (5 % padding) for the values within `±AXIS_LIMIT` (others are
/// off-scale); `0..1` when there is none.
pub fn linear_axis(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.abs() <= AXIS_LIMIT) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

/// Plots each series `(name, [(iteration, loss)])` on a log-scale loss axis and writes the PNG
/// atomically. A zero loss is drawn at the axis floor; an infinite (or off-scale) loss at its
/// top; a NaN is left out.
pub fn plot_losses(
    path: &Path,
    title: &str,
    series: &[(&str, &[(f64, f64)])],
) -> anyhow::Result<()> {
    let (w, h) = (800u32, 500u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let text = fonts();
    let max_x = x_axis_end(series);
    let (lo, hi) = log_axis(series.iter().flat_map(|(_, p)| p.iter().map(|(_, l)| *l)));
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut builder = ChartBuilder::on(&root);
        builder
            .margin(15)
            .x_label_area_size(if text { 40 } else { 5 })
            .y_label_area_size(if text { 70 } else { 5 });
        if text {
            builder.caption(title, ("sans-serif", 20));
        }
        let mut chart = builder.build_cartesian_2d(0f64..max_x, (lo..hi).log_scale())?;
        if text {
            chart
                .configure_mesh()
                .x_desc("iteration")
                .y_desc("abstract safety loss")
                .draw()?;
        }
        draw_lines(&mut chart, series, text, |(x, l)| {
            (x.is_finite() && !l.is_nan()).then_some((x, l.clamp(lo, hi)))
        })?;
        root.present()?;
    }
    write_png(path, &buffer, w, h)
}

/// The end of the iteration axis: the largest finite iteration (at least 1, at most
/// [`AXIS_LIMIT`]).
fn x_axis_end(series: &[(&str, &[(f64, f64)])]) -> f64 {
    series
        .iter()
        .flat_map(|(_, p)| p.iter())
        .map(|(x, _)| *x)
        .filter(|x| x.is_finite())
        .fold(1.0f64, f64::max)
        .min(AXIS_LIMIT)
}

/// Draws each series as a coloured line (points mapped by `point`, `None` dropped) and, with
/// `text` and more than one series, a legend.
fn draw_lines<'a, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[(&str, &[(f64, f64)])],
    text: bool,
    point: impl Fn((f64, f64)) -> Option<(f64, f64)>,
) -> anyhow::Result<()>
where
    Y: Ranged<ValueType = f64>,
{
    for (k, (name, points)) in series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let pts: Vec<(f64, f64)> = points.iter().filter_map(|p| point(*p)).collect();
        let drawn = chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
        if text {
            drawn.label(*name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        }
    }
    if text && series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// Encodes an RGB buffer as PNG and writes it atomically.
pub fn write_png(path: &Path, buffer: &[u8], w: u32, h: u32) -> anyhow::Result<()> {
    let mut png_bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut png_bytes, w, h);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(buffer)?;
    }
    write_atomic(path, &png_bytes)?;
    Ok(())
}

/// Plots each series `(name, [(iteration, value)])` on a linear axis labelled `y_desc` (e.g.
/// the mean return per iteration, the paper's Fig. 5e); non-finite values are left out and
/// off-scale ones drawn at the axis edge.
pub fn plot_values(
    path: &Path,
    title: &str,
    y_desc: &str,
    series: &[(&str, &[(f64, f64)])],
) -> anyhow::Result<()> {
    let (w, h) = (800u32, 500u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let text = fonts();
    let max_x = x_axis_end(series);
    let (lo, hi) = linear_axis(series.iter().flat_map(|(_, p)| p.iter().map(|(_, v)| *v)));
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut builder = ChartBuilder::on(&root);
        builder
            .margin(15)
            .x_label_area_size(if text { 40 } else { 5 })
            .y_label_area_size(if text { 70 } else { 5 });
        if text {
            builder.caption(title, ("sans-serif", 20));
        }
        let mut chart = builder.build_cartesian_2d(0f64..max_x, lo..hi)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("iteration")
                .y_desc(y_desc)
                .draw()?;
        }
        draw_lines(&mut chart, series, text, |(x, v)| {
            (x.is_finite() && v.is_finite()).then_some((x, v.clamp(lo, hi)))
        })?;
        root.present()?;
    }
    write_png(path, &buffer, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_written(path: &Path) -> bool {
        std::fs::read(path).is_ok_and(|b| b.len() > 8 && &b[1..4] == b"PNG")
    }

    /// A run whose every loss is infinite records `f64::MAX`; plotting it once grew to tens of
    /// gigabytes inside `plotters`' log-axis key points.
    #[test]
    fn plot_losses_draws_a_history_of_infinite_losses_in_bounded_time() {
        let tmp = tempfile::tempdir().unwrap();
        let series: Vec<(f64, f64)> = vec![(0.0, f64::MAX), (1.0, f64::INFINITY), (2.0, f64::NAN)];
        let out = tmp.path().join("loss.png");
        plot_losses(&out, "t", &[("marvel", &series)]).unwrap();
        assert!(png_written(&out));
        let extreme: Vec<(f64, f64)> = vec![(0.0, 5e-324), (1.0, 1e308), (f64::INFINITY, 0.0)];
        let out = tmp.path().join("extreme.png");
        plot_losses(&out, "t", &[("marvel", &extreme)]).unwrap();
        assert!(png_written(&out));
    }

    #[test]
    fn plot_values_draws_values_whose_span_overflows() {
        let tmp = tempfile::tempdir().unwrap();
        let series: Vec<(f64, f64)> = vec![(0.0, -f64::MAX), (1.0, f64::MAX), (2.0, 1.0)];
        let out = tmp.path().join("values.png");
        plot_values(&out, "t", "return", &[("marvel", &series)]).unwrap();
        assert!(png_written(&out));
    }

    #[test]
    fn axes_are_finite_bounded_and_at_least_a_decade_wide() {
        for values in [
            vec![],
            vec![f64::MAX, f64::INFINITY],
            vec![5e-324, 1e308],
            vec![1e-3],
            vec![0.5, 0.6],
        ] {
            let (lo, hi) = log_axis(values.iter().copied());
            assert!(lo > 0.0 && lo.is_finite() && hi.is_finite(), "{values:?}");
            assert!(hi >= lo * 10.0 * (1.0 - 1e-12), "{values:?}: {lo}..{hi}");
            assert!(lo >= 1.0 / AXIS_LIMIT && hi <= AXIS_LIMIT, "{values:?}");
            let (lo, hi) = linear_axis(values.iter().map(|v| -v).chain(values.iter().copied()));
            assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{values:?}");
            assert!((hi - lo).is_finite(), "{values:?}");
        }
        assert_eq!(log_axis([0.01, 1.0].into_iter()), (0.005, 2.0));
    }
}
