//! `grip data info`: what a dataset holds, warts included. Everything is
//! computed from the recorded streams (not from the cleaned transitions),
//! so duplicated rows, gaps and velocity spikes show up instead of hiding.

use crate::mcap_io::Dataset;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;

/// Timing of one recorded stream.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StreamStats {
    /// Messages on the stream, as recorded.
    pub messages: usize,
    /// Messages over the stream's duration (Hz).
    pub mean_rate_hz: f64,
    /// The median interval (s): far below 1 / mean rate when messages come
    /// in bursts (stamped on arrival, not at the sensor).
    pub median_interval_s: f64,
    /// Intervals longer than the gap threshold.
    pub gaps: usize,
    /// The longest forward interval between consecutive messages (s), a gap or not.
    pub longest_gap_s: f64,
    /// Messages stamped the same as the one before them.
    pub duplicate_stamps: usize,
    /// Messages stamped earlier than the one before them.
    pub backwards_stamps: usize,
}

/// Ranges over the odometry samples under one terrain label.
#[derive(Clone, Debug, Serialize)]
pub struct TerrainStats {
    /// The label; `(unlabelled)` for samples under none.
    pub terrain: String,
    /// Time on it (s): the intervals ending at its odometry samples, gaps
    /// and backwards stamps left out.
    pub seconds: f64,
    /// Odometry samples on it.
    pub odometry: usize,
    /// Transitions labelled with it.
    pub transitions: usize,
    /// (min, max) of the reported forward speed (m/s); `(inf, -inf)` without samples.
    pub vx: (f64, f64),
    /// (min, max) of the reported yaw rate (rad/s).
    pub wz: (f64, f64),
    /// (min, max) of the commanded speed (m/s) of the commands under this label.
    pub command_v: (f64, f64),
    /// (min, max) of the commanded yaw rate (rad/s).
    pub command_w: (f64, f64),
    /// Samples whose reported |vx| exceeds 1.5x the largest |commanded v|
    /// on this terrain plus 0.5 m/s: wheel slip, not motion.
    pub speed_spikes: usize,
    /// The spike with the largest |vx|: (stamp in s, vx in m/s).
    pub largest_spike: Option<(f64, f64)>,
}

/// What `grip data info` shows of a dataset (as text by `Display`, or as
/// JSON): made by [`info`].
#[derive(Clone, Debug, Serialize)]
pub struct Info {
    /// The imported path, from the dataset's metadata.
    pub source: String,
    /// The import format (`csv`, `ros2` or `recording`).
    pub format: String,
    /// The robot's name.
    pub robot: String,
    /// First to last odometry stamp (s).
    pub duration_s: f64,
    /// Intervals longer than this (s) count as gaps.
    pub gap_threshold_s: f64,
    /// Timing of the odometry stream.
    pub odometry: StreamStats,
    /// Timing of the command stream.
    pub commands: StreamStats,
    /// Number of terrain labels.
    pub labels: usize,
    /// What building the transitions dropped and cut, from the metadata.
    pub report: crate::log::BuildReport,
    /// The transitions' time step (s), from the metadata.
    pub dt: f64,
    /// One entry per terrain label (and unlabelled samples), by name.
    pub terrains: Vec<TerrainStats>,
}

fn stream(stamps: impl Iterator<Item = f64>, gap: f64) -> StreamStats {
    let stamps: Vec<f64> = stamps.collect();
    let mut s = StreamStats { messages: stamps.len(), ..Default::default() };
    let mut intervals: Vec<f64> = Vec::with_capacity(stamps.len());
    for w in stamps.windows(2) {
        let d = w[1] - w[0];
        if d == 0.0 {
            s.duplicate_stamps += 1;
        } else if d < 0.0 {
            s.backwards_stamps += 1;
        } else {
            intervals.push(d);
            if d > gap {
                s.gaps += 1;
            }
            s.longest_gap_s = s.longest_gap_s.max(d);
        }
    }
    intervals.sort_by(f64::total_cmp);
    s.median_interval_s = intervals.get(intervals.len() / 2).copied().unwrap_or(f64::NAN);
    let span = stamps.iter().copied().fold(f64::NEG_INFINITY, f64::max) - stamps.iter().copied().fold(f64::INFINITY, f64::min);
    if stamps.len() > 1 && span > 0.0 {
        s.mean_rate_hz = (stamps.len() - 1) as f64 / span;
    }
    s
}

fn widen(r: &mut (f64, f64), v: f64) {
    r.0 = r.0.min(v);
    r.1 = r.1.max(v);
}

const EMPTY: (f64, f64) = (f64::INFINITY, f64::NEG_INFINITY);
const UNLABELLED: &str = "(unlabelled)";

fn slot<'a>(map: &'a mut BTreeMap<String, TerrainStats>, terrain: Option<&str>) -> &'a mut TerrainStats {
    let name = terrain.unwrap_or(UNLABELLED);
    map.entry(name.to_owned()).or_insert_with(|| TerrainStats {
        terrain: name.to_owned(),
        seconds: 0.0,
        odometry: 0,
        transitions: 0,
        vx: EMPTY,
        wz: EMPTY,
        command_v: EMPTY,
        command_w: EMPTY,
        speed_spikes: 0,
        largest_spike: None,
    })
}

/// Summarises `ds`; intervals longer than `gap` seconds count as gaps.
pub fn info(ds: &Dataset, gap: f64) -> Info {
    let log = &ds.log;
    let (start, end) = log.span().unwrap_or((0.0, 0.0));
    let mut terrains: BTreeMap<String, TerrainStats> = BTreeMap::new();
    for c in &log.commands {
        let s = slot(&mut terrains, log.terrain_at(c.stamp));
        widen(&mut s.command_v, c.linear);
        widen(&mut s.command_w, c.angular);
    }
    let mut previous: Option<f64> = None;
    for o in &log.odometry {
        let s = slot(&mut terrains, o.terrain.as_deref().or(log.terrain_at(o.stamp)));
        s.odometry += 1;
        widen(&mut s.vx, o.twist.vx);
        widen(&mut s.wz, o.twist.wz);
        if let Some(p) = previous.filter(|p| o.stamp > *p && o.stamp - p <= gap) {
            s.seconds += o.stamp - p;
        }
        previous = Some(o.stamp);
        if s.command_v.0.is_finite() && o.twist.vx.abs() > 1.5 * s.command_v.0.abs().max(s.command_v.1.abs()) + 0.5 {
            s.speed_spikes += 1;
            if s.largest_spike.is_none_or(|(_, v)| o.twist.vx.abs() > v.abs()) {
                s.largest_spike = Some((o.stamp, o.twist.vx));
            }
        }
    }
    for tr in &ds.transitions {
        slot(&mut terrains, tr.terrain.as_deref()).transitions += 1;
    }
    Info {
        source: ds.meta.source.clone(),
        format: ds.meta.format.clone(),
        robot: ds.meta.robot.clone(),
        duration_s: end - start,
        gap_threshold_s: gap,
        odometry: stream(log.odometry.iter().map(|o| o.stamp), gap),
        commands: stream(log.commands.iter().map(|c| c.stamp), gap),
        labels: log.labels.len(),
        report: ds.meta.report.clone(),
        dt: ds.meta.builder.dt,
        terrains: terrains.into_values().collect(),
    }
}

fn range(r: (f64, f64)) -> String {
    if r.0 > r.1 {
        "-".into()
    } else {
        format!("[{:+.2}, {:+.2}]", r.0, r.1)
    }
}

impl fmt::Display for Info {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} ({} import, robot {})", self.source, self.format, self.robot)?;
        writeln!(f, "duration      {:.1} s, {} terrain label(s)", self.duration_s, self.labels)?;
        for (name, s) in [("odometry", &self.odometry), ("commands", &self.commands)] {
            writeln!(
                f,
                "{name:<13} {} messages at {:.1} Hz, median interval {:.1} ms; {} gap(s) > {:.2} s, longest {:.3} s; {} duplicate and {} backwards stamp(s)",
                s.messages, s.mean_rate_hz, s.median_interval_s * 1e3, s.gaps, self.gap_threshold_s, s.longest_gap_s, s.duplicate_stamps, s.backwards_stamps
            )?;
        }
        let r = &self.report;
        let kv = |m: &BTreeMap<String, u64>| {
            if m.is_empty() {
                "none".to_owned()
            } else {
                m.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(", ")
            }
        };
        writeln!(
            f,
            "transitions   {} at dt {:.3} s; dropped odometry: {}; stream cut: {}",
            r.transitions,
            self.dt,
            kv(&r.dropped),
            kv(&r.breaks)
        )?;
        writeln!(
            f,
            "\n{:<14} {:>7} {:>7} {:>6} {:>17} {:>17} {:>17} {:>17}  speed spikes",
            "terrain", "seconds", "odom", "trans", "vx (m/s)", "wz (rad/s)", "cmd v (m/s)", "cmd w (rad/s)"
        )?;
        for t in &self.terrains {
            let spikes = match t.largest_spike {
                Some((at, v)) => format!("{} (largest |vx| {:.2} m/s at t = {:.2} s)", t.speed_spikes, v.abs(), at),
                None => "0".into(),
            };
            writeln!(
                f,
                "{:<14} {:>7.1} {:>7} {:>6} {:>17} {:>17} {:>17} {:>17}  {spikes}",
                t.terrain,
                t.seconds,
                t.odometry,
                t.transitions,
                range(t.vx),
                range(t.wz),
                range(t.command_v),
                range(t.command_w)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::mcap_io::tests::dataset;

    #[test]
    fn warts_are_reported_not_hidden() {
        let mut ds = dataset();
        ds.log.odometry[50].twist.vx = 5.3; // wheel slip on ice
        let dup = ds.log.odometry[10].clone();
        ds.log.odometry.insert(11, dup);
        ds.log.odometry.retain(|o| !(2.0..2.5).contains(&o.stamp)); // a 0.52 s gap
        let i = info(&ds, 0.2);
        assert_eq!(i.odometry.duplicate_stamps, 1);
        assert_eq!(i.odometry.gaps, 1);
        assert!((i.odometry.longest_gap_s - 0.52).abs() < 1e-9, "{}", i.odometry.longest_gap_s);
        assert!((i.odometry.median_interval_s - 0.02).abs() < 1e-9);
        // 176 samples (200 + 1 duplicate - 25 in the gap) over 3.98 s.
        assert_eq!(i.odometry.messages, 176);
        assert!((i.odometry.mean_rate_hz - 175.0 / 3.98).abs() < 1e-6, "{}", i.odometry.mean_rate_hz);
        let grass = &i.terrains[0];
        assert_eq!(grass.terrain, "grass");
        assert_eq!((grass.speed_spikes, grass.largest_spike.map(|s| s.1)), (1, Some(5.3)));
        assert_eq!(grass.vx.1, 5.3);
        let text = i.to_string();
        assert!(text.contains("largest |vx| 5.30 m/s"), "{text}");
        assert!(text.contains("1 duplicate"), "{text}");
    }
}
