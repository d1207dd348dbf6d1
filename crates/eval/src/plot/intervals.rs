//! Interval charts: per category, one dot (median) and whisker (10th-90th
//! percentile) per method, on a log axis. Used by `eval kstep`.

use crate::plot::{ensure_font, log_ticks, pad, tick, FONT, PALETTE, SIZE};
use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// An interval chart: categories along x, per method a median dot and a
/// 10th-90th percentile whisker on a log10 y axis.
#[derive(Debug, Clone)]
pub struct IntervalChart<'a> {
    /// Caption above the chart.
    pub title: &'a str,
    /// Y axis label.
    pub y_label: &'a str,
    /// Category names along x, in order (long names alternate two rows).
    pub categories: &'a [String],
    /// Method names for the legend, in the order of each category's values.
    pub methods: &'a [&'a str],
    /// `values[category][method]` = [p10, median, p90].
    pub values: &'a [Vec<[f64; 3]>],
}

/// Writes `c` as a 1200x700 PNG at `path`, atomically (temp file + rename);
/// intervals with a non-positive value are left out, and no positive value
/// at all is an error.
pub fn interval_chart_png(path: &Path, c: &IntervalChart<'_>) -> Result<()> {
    let all = c.values.iter().flatten().flatten().copied().filter(|v| v.is_finite() && *v > 0.0);
    let Some((lo, hi)) = all.fold(None, |acc: Option<(f64, f64)>, v| Some(acc.map_or((v, v), |(a, b)| (a.min(v), b.max(v))))) else {
        bail!("{}: chart {:?} has no positive values", path.display(), c.title);
    };
    ensure_font()?;
    let l = pad(lo.log10(), hi.log10(), 0.05);
    let yr = 10f64.powf(l.start)..10f64.powf(l.end);
    let (bold, light) = log_ticks(&yr);
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let tmp = path.with_file_name(format!(".{stem}.{}.tmp.png", std::process::id()));
    let drawn = (|| -> Result<()> {
        let root = BitMapBackend::new(&tmp, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let n = c.categories.len() as f64;
        let names = c.categories.to_vec();
        let mut ch = ChartBuilder::on(&root)
            .caption(c.title, (FONT, 26))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(-0.5..n - 0.5, yr.clone().log_scale().with_key_points(bold).with_light_points(light))?;
        ch.configure_mesh()
            .y_desc(c.y_label)
            .x_label_formatter(&|_| String::new())
            .y_label_formatter(&tick)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 18))
            .disable_x_mesh()
            .draw()?;
        // Category names below the axis, on two alternating rows so long
        // names do not overprint.
        let below = yr.start;
        let style = TextStyle::from((FONT, 14).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
        for (i, name) in names.iter().enumerate() {
            let label = EmptyElement::at((i as f64, below)) + Text::new(name.clone(), (0, 8 + 18 * (i as i32 % 2)), style.clone());
            ch.plotting_area().draw(&label)?;
        }
        let width = 0.6 / c.methods.len().max(1) as f64;
        for (m, name) in c.methods.iter().enumerate() {
            let rgb = PALETTE[m % PALETTE.len()];
            let color = RGBColor((rgb >> 16) as u8, (rgb >> 8) as u8, rgb as u8);
            let offset = (m as f64 - (c.methods.len() as f64 - 1.0) / 2.0) * width;
            let points: Vec<(f64, [f64; 3])> =
                c.values.iter().enumerate().map(|(i, v)| (i as f64 + offset, v[m])).filter(|(_, v)| v.iter().all(|x| *x > 0.0)).collect();
            for (x, v) in &points {
                ch.draw_series(std::iter::once(PathElement::new([(*x, v[0]), (*x, v[2])], color.stroke_width(2))))?;
            }
            ch.draw_series(points.iter().map(|(x, v)| Circle::new((*x, v[1]), 5, color.filled())))?
                .label(*name)
                .legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
        }
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 16))
            .draw()?;
        root.present()?;
        Ok(())
    })();
    let result = drawn.and_then(|()| std::fs::rename(&tmp, path).with_context(|| format!("renaming {}", tmp.display())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("writing chart {}", path.display()))
}
