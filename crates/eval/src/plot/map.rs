//! The terrain map of a scenario with trajectories on it: regions filled by
//! terrain, obstacles, waypoints, one colour per label (model).

use crate::plot::{ensure_font, FONT, PALETTE};
use anyhow::{Context, Result};
use grip_world::{Region, Scenario};
use plotters::prelude::*;
use std::path::Path;

/// One robot's path in one run.
#[derive(Clone, Debug)]
pub struct Track {
    /// Legend label (the model); tracks with the same label share a colour.
    pub label: String,
    /// The robot's name (not drawn).
    pub robot: String,
    /// World positions (x, y) in m, in time order.
    pub points: Vec<(f64, f64)>,
}

/// Pale fills for terrains, by name where the name says what it is.
fn terrain_colour(name: &str, i: usize) -> RGBColor {
    match name {
        "ice" => RGBColor(205, 232, 250),
        "turf" | "grass" => RGBColor(214, 238, 204),
        "pavement" | "asphalt" => RGBColor(228, 228, 228),
        _ => {
            let c = PALETTE[i % PALETTE.len()];
            let mix = |v: u32| (255 - ((255 - (v & 0xff)) / 4)) as u8;
            RGBColor(mix(c >> 16), mix(c >> 8), mix(c))
        }
    }
}

fn outline(r: &Region, bounds: (f64, f64, f64, f64)) -> Vec<(f64, f64)> {
    let (x0, x1, y0, y1) = bounds;
    match (&r.min, &r.max, &r.polygon) {
        (Some(lo), Some(hi), _) => {
            let (a, b, c, d) = (lo[0].max(x0), hi[0].min(x1), lo[1].max(y0), hi[1].min(y1));
            vec![(a, c), (b, c), (b, d), (a, d)]
        }
        (_, _, Some(p)) => p.iter().map(|v| (v[0], v[1])).collect(),
        _ => vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1)],
    }
}

/// Writes the map as a PNG, atomically.
pub fn map_png(path: &Path, title: &str, scenario: &Scenario, tracks: &[Track], collisions: &[(f64, f64)]) -> Result<()> {
    let mut pts: Vec<(f64, f64)> = tracks.iter().flat_map(|t| t.points.iter().copied()).collect();
    for r in &scenario.robots {
        pts.push((r.start[0], r.start[1]));
        pts.extend(r.waypoints.iter().map(|w| (w[0], w[1])));
    }
    for o in &scenario.obstacles {
        pts.push((o.center[0] - o.radius, o.center[1] - o.radius));
        pts.push((o.center[0] + o.radius, o.center[1] + o.radius));
    }
    let fin = pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
    let (x0, x1, y0, y1) =
        fin.fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |(a, b, c, d), p| (a.min(p.0), b.max(p.0), c.min(p.1), d.max(p.1)));
    // Equal scale on both axes: pad the shorter span to the image's aspect.
    let (w, h) = (1200u32, 800u32);
    let (mut sx, mut sy) = ((x1 - x0).max(1.0) * 1.1, (y1 - y0).max(1.0) * 1.1);
    let aspect = f64::from(w - 120) / f64::from(h - 120);
    if sx / sy > aspect {
        sy = sx / aspect;
    } else {
        sx = sy * aspect;
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let bounds = (cx - sx / 2.0, cx + sx / 2.0, cy - sy / 2.0, cy + sy / 2.0);
    ensure_font()?;
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let tmp = path.with_file_name(format!(".{stem}.{}.tmp.png", std::process::id()));
    let drawn = (|| -> Result<()> {
        let root = BitMapBackend::new(&tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut ch = ChartBuilder::on(&root)
            .caption(title, (FONT, 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(bounds.0..bounds.1, bounds.2..bounds.3)?;
        ch.configure_mesh().x_desc("x (m)").y_desc("y (m)").label_style((FONT, 14)).disable_mesh().draw()?;
        let mut terrains: Vec<&str> = Vec::new();
        for r in std::iter::once(&scenario.ground).chain(&scenario.regions) {
            if !terrains.contains(&r.terrain.as_str()) {
                terrains.push(&r.terrain);
            }
            let i = terrains.iter().position(|t| *t == r.terrain).unwrap_or(0);
            let fill = terrain_colour(&r.terrain, i);
            // The ground is everywhere no region is, whatever shape it was given.
            let shape = if std::ptr::eq(r, &scenario.ground) {
                vec![(bounds.0, bounds.2), (bounds.1, bounds.2), (bounds.1, bounds.3), (bounds.0, bounds.3)]
            } else {
                outline(r, bounds)
            };
            ch.draw_series(std::iter::once(Polygon::new(shape, fill.filled())))?
                .label(format!("{} (mu {})", r.terrain, r.friction))
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], fill.filled()));
        }
        for o in &scenario.obstacles {
            let n = 48;
            let ring: Vec<(f64, f64)> = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    (o.center[0] + o.radius * a.cos(), o.center[1] + o.radius * a.sin())
                })
                .collect();
            ch.draw_series(std::iter::once(Polygon::new(ring, RGBColor(90, 90, 90).filled())))?;
        }
        for r in &scenario.robots {
            ch.draw_series(r.waypoints.iter().map(|p| Cross::new((p[0], p[1]), 6, BLACK.stroke_width(2))))?;
        }
        let mut labels: Vec<&str> = Vec::new();
        for t in tracks {
            if !labels.contains(&t.label.as_str()) {
                labels.push(&t.label);
            }
        }
        for (li, label) in labels.iter().enumerate() {
            let c = PALETTE[li % PALETTE.len()];
            let colour = RGBColor((c >> 16) as u8, (c >> 8) as u8, c as u8);
            let mut first = true;
            for t in tracks.iter().filter(|t| t.label == *label) {
                let s = ch.draw_series(LineSeries::new(t.points.iter().copied(), colour.mix(0.7).stroke_width(2)))?;
                if std::mem::take(&mut first) {
                    s.label(*label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(3)));
                }
            }
        }
        ch.draw_series(collisions.iter().map(|p| Circle::new(*p, 6, RED.stroke_width(2))))?;
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()?;
        root.present()?;
        Ok(())
    })();
    let result = drawn
        .with_context(|| format!("drawing {}", tmp.display()))
        .and_then(|()| std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
