//! PNG line charts (training curves and the like) drawn with plotters;
//! interval charts and maps of runs are its submodules.

pub mod intervals;
pub mod map;

use anyhow::{bail, Context, Result};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use plotters::style::register_font;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// One line on a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label; an empty label leaves the line out of the legend.
    pub label: String,
    /// Points (x, y); non-finite ones (and non-positive y on a log axis) are skipped.
    pub points: Vec<(f64, f64)>,
}

/// A chart of lines over time: y on a log10 axis when `log_y` (non-positive
/// values skipped), vertical dashed markers at `markers` (x positions, each
/// with a short label drawn at the top, e.g. "mu = 2.8"), legend with labels,
/// title, axis labels.
#[derive(Debug, Clone, Copy)]
pub struct LineChart<'a> {
    /// Caption above the chart.
    pub title: &'a str,
    /// X axis label.
    pub x_label: &'a str,
    /// Y axis label.
    pub y_label: &'a str,
    /// Y on a log10 axis.
    pub log_y: bool,
    /// The lines, coloured in order from a fixed palette.
    pub series: &'a [Series],
    /// Vertical markers: x position and the label drawn at its top.
    pub markers: &'a [(f64, String)],
}

pub(crate) const SIZE: (u32, u32) = (1200, 700);
pub(crate) const FONT: &str = "sans-serif";
/// Debian paths of fonts-dejavu-core and fonts-liberation(2).
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation2/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];
/// Tableau 10 (0xRRGGBB), minus the grey and olive that wash out on white.
pub(crate) const PALETTE: [u32; 8] = [0x1f77b4, 0xff7f0e, 0x2ca02c, 0xd62728, 0x9467bd, 0x8c564b, 0xe377c2, 0x17becf];

/// Writes `chart` as a 1200x700 PNG at `path`, atomically (temp file + rename).
pub fn line_chart_png(path: &Path, chart: &LineChart<'_>) -> Result<()> {
    let pts = chart.series.iter().flat_map(|s| &s.points);
    let good = pts.filter(|p| usable(chart.log_y, **p));
    let Some((x0, x1, y0, y1)) = good.fold(None, |acc, &(x, y)| match acc {
        None => Some((x, x, y, y)),
        Some((a, b, c, d)) => Some((x.min(a), x.max(b), y.min(c), y.max(d))),
    }) else {
        let why = if chart.log_y { " positive" } else { "" };
        bail!("{}: chart {:?} has no finite{why} points", path.display(), chart.title);
    };
    // Markers widen the x range so none falls off the plot.
    let mx = chart.markers.iter().map(|m| m.0).filter(|x| x.is_finite());
    let (x0, x1) = mx.fold((x0, x1), |(a, b), x| (a.min(x), b.max(x)));
    ensure_font().with_context(|| format!("writing chart {}", path.display()))?;

    // BitMapBackend picks the encoder from the extension, so keep `.png` last.
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let tmp = path.with_file_name(format!(".{stem}.{}.tmp.png", std::process::id()));
    let xr = pad(x0, x1, 0.02);
    let drawn = if chart.log_y {
        // Pad by a fraction of the decades spanned, multiplicatively.
        let l = pad(y0.log10(), y1.log10(), 0.05);
        let yr = 10f64.powf(l.start)..10f64.powf(l.end);
        // plotters' own log ticks start at the first whole decade, leaving
        // e.g. 0.15..1 unlabelled, so place ticks ourselves.
        let (bold, light) = log_ticks(&yr);
        let coord = yr.clone().log_scale().with_key_points(bold);
        render(&tmp, chart, xr, coord.with_light_points(light), yr)
    } else {
        let yr = pad(y0, y1, 0.05);
        render(&tmp, chart, xr, yr.clone(), yr)
    };
    let result = drawn
        .with_context(|| format!("drawing chart {}", tmp.display()))
        .and_then(|()| std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("writing chart {}", path.display()))
}

fn usable(log_y: bool, (x, y): (f64, f64)) -> bool {
    x.is_finite() && y.is_finite() && (!log_y || y > 0.0)
}

/// `lo..hi` widened by `frac` of its span each side; a flat range gets a unit-ish span.
pub(crate) fn pad(lo: f64, hi: f64, frac: f64) -> Range<f64> {
    let m = (hi - lo) * frac;
    let m = if m > 0.0 { m } else { lo.abs().max(1.0) / 2.0 };
    (lo - m)..(hi + m)
}

/// Labelled and minor ticks for a log axis over `r`, denser when it spans few decades.
pub(crate) fn log_ticks(r: &Range<f64>) -> (Vec<f64>, Vec<f64>) {
    let (k0, k1) = (r.start.log10().floor() as i32, r.end.log10().ceil() as i32);
    let decades = k1 - k0;
    let mants: &[f64] = match decades {
        ..=1 => &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
        2..=4 => &[1.0, 2.0, 5.0],
        _ => &[1.0],
    };
    let every = ((decades - 1).max(0) / 10 + 1) as usize;
    let at = |ks: &mut dyn Iterator<Item = i32>, ms: &[f64]| -> Vec<f64> {
        let vals = ks.flat_map(|k| ms.iter().map(move |m| m * 10f64.powi(k)));
        vals.filter(|v| r.contains(v)).collect()
    };
    let bold = at(&mut (k0..=k1).step_by(every), mants);
    let light = if decades <= 6 { at(&mut (k0..=k1), &[2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]) } else { Vec::new() };
    (bold, light)
}

/// Compact tick text: plain up to 4 decimals, scientific outside [1e-3, 1e5).
pub(crate) fn tick(v: &f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        // Round to 3 significant digits, then print without trailing zeros.
        let r: f64 = format!("{v:.2e}").parse().unwrap_or(*v);
        format!("{r:e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn render<Y>(tmp: &Path, c: &LineChart<'_>, x: Range<f64>, y: Y, yr: Range<f64>) -> Result<()>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let mut ch = ChartBuilder::on(&root)
        .caption(c.title, (FONT, 28))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)?;
    ch.configure_mesh()
        .x_desc(c.x_label)
        .y_desc(c.y_label)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .light_line_style(RGBColor(242, 242, 242))
        .max_light_lines(4)
        .draw()?;
    for (i, s) in c.series.iter().enumerate() {
        let rgb = PALETTE[i % PALETTE.len()];
        let style = RGBColor((rgb >> 16) as u8, (rgb >> 8) as u8, rgb as u8).stroke_width(2);
        let mut pts = s.points.clone();
        pts.retain(|p| usable(c.log_y, *p));
        if let [p] = pts[..] {
            // A lone point makes no line; show it as a dot instead.
            ch.draw_series(std::iter::once(Circle::new(p, 4, style.filled())))?;
        }
        let drawn = ch.draw_series(LineSeries::new(pts, style))?;
        if !s.label.is_empty() {
            drawn.label(s.label.as_str()).legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], style));
        }
    }
    let grey = RGBColor(70, 70, 70);
    for (i, (mx, text)) in c.markers.iter().enumerate() {
        if !mx.is_finite() {
            continue;
        }
        let line = [(*mx, yr.start), (*mx, yr.end)];
        ch.draw_series(DashedLineSeries::new(line, 8, 6, grey.stroke_width(1)))?;
        // Alternate label heights so neighbouring markers don't overprint.
        let dy = 4 + 18 * (i as i32 % 2);
        let label = EmptyElement::at((*mx, yr.end)) + Text::new(text.clone(), (4, dy), (FONT, 16).into_font().color(&grey));
        ch.draw_series(std::iter::once(label))?;
    }
    if c.series.iter().any(|s| !s.label.is_empty()) {
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 16))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Registers a TTF as "sans-serif" once per process; the error is cached too.
pub(crate) fn ensure_font() -> Result<()> {
    static FONT_OK: OnceLock<Result<(), String>> = OnceLock::new();
    let loaded = FONT_OK.get_or_init(load_font);
    loaded.clone().map_err(anyhow::Error::msg)
}

fn load_font() -> Result<(), String> {
    let tried: Vec<PathBuf> = match std::env::var_os("GRIP_FONT") {
        Some(p) => vec![PathBuf::from(p)],
        None => FONT_PATHS.iter().map(PathBuf::from).collect(),
    };
    let Some(path) = tried.iter().find(|p| p.is_file()) else {
        let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
        return Err(format!(
            "no font for chart text (tried {}); install fonts-dejavu-core or set GRIP_FONT to a .ttf file",
            list.join(", ")
        ));
    };
    let bytes = std::fs::read(path).map_err(|e| format!("reading font {}: {e}", path.display()))?;
    // plotters keeps fonts for the life of the process, so leaking once is the price.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    register_font(FONT, FontStyle::Normal, bytes).map_err(|_| format!("{} is not a usable TrueType/OpenType font", path.display()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn series(label: &str, points: Vec<(f64, f64)>) -> Series {
        let label = label.to_string();
        Series { label, points }
    }

    fn chart<'a>(series: &'a [Series], markers: &'a [(f64, String)]) -> LineChart<'a> {
        let (title, x_label, y_label) = ("loss", "step", "loss");
        LineChart { title, x_label, y_label, log_y: true, series, markers }
    }

    #[test]
    fn writes_png() {
        // No skip without a font: the README and .ci/run install one.
        ensure_font().unwrap();
        let dir = std::env::temp_dir().join(format!("grip-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let train = (0..200).map(|i| (i as f64, 3.0 * (-(i as f64) / 60.0).exp() + 0.05));
        let mut val: Vec<(f64, f64)> = (0..20).map(|i| (i as f64 * 10.0, 0.5 + 0.1 * i as f64)).collect();
        val[3].1 = 0.0;
        val[7].1 = f64::NAN;
        let series = [series("train", train.collect()), series("val", val)];
        let markers = [(50.0, "mu = 2.8".into()), (120.0, "mu = 1.4".into())];
        let path = dir.join("chart.png");
        line_chart_png(&path, &chart(&series, &markers)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
        assert!(bytes.len() > 8 * 1024, "only {} bytes", bytes.len());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn empty_or_nan_is_an_error() {
        let path = std::env::temp_dir().join(format!("grip-plot-empty-{}.png", std::process::id()));
        let err = line_chart_png(&path, &chart(&[], &[])).unwrap_err();
        assert!(format!("{err:#}").contains("no finite positive points"), "{err:#}");
        let nan = [series("x", vec![(0.0, f64::NAN), (1.0, -1.0)])];
        assert!(line_chart_png(&path, &chart(&nan, &[])).is_err());
        assert!(!path.exists());
    }
}
