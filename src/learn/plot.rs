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

/// Plots each series `(name, [(iteration, loss)])` on a log-scale loss axis (a zero loss is
/// drawn at the axis floor) and writes the PNG atomically.
pub fn plot_losses(
    path: &Path,
    title: &str,
    series: &[(&str, &[(f64, f64)])],
) -> anyhow::Result<()> {
    let (w, h) = (800u32, 500u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let text = fonts();
    let finite = || {
        series
            .iter()
            .flat_map(|(_, p)| p.iter())
            .filter(|(_, l)| l.is_finite() && *l > 0.0)
    };
    let max_x = series
        .iter()
        .flat_map(|(_, p)| p.iter())
        .map(|(x, _)| *x)
        .fold(1.0f64, f64::max);
    let hi = finite().map(|(_, l)| *l).fold(1e-3f64, f64::max) * 2.0;
    let lo = finite().map(|(_, l)| *l).fold(hi, f64::min).max(hi * 1e-9) / 2.0;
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
            Some((x, if l.is_finite() { l.max(lo) } else { hi }))
        })?;
        root.present()?;
    }
    write_png(path, &buffer, w, h)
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
/// the mean return per iteration, the paper's Fig. 5e); non-finite values are left out.
pub fn plot_values(
    path: &Path,
    title: &str,
    y_desc: &str,
    series: &[(&str, &[(f64, f64)])],
) -> anyhow::Result<()> {
    let (w, h) = (800u32, 500u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let text = fonts();
    let finite: Vec<f64> = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(_, v)| *v))
        .filter(|v| v.is_finite())
        .collect();
    let max_x = series
        .iter()
        .flat_map(|(_, p)| p.iter())
        .map(|(x, _)| *x)
        .fold(1.0f64, f64::max);
    let mut lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let mut hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    let (lo, hi) = (lo - pad, hi + pad);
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
            v.is_finite().then_some((x, v))
        })?;
        root.present()?;
    }
    write_png(path, &buffer, w, h)
}
