//! What a fleet run shows: every coefficient estimate recorded, cut into
//! terrain segments per robot, with the one-step prediction error at the
//! start of each segment (the first 2 s) against the rest of it.

use anyhow::{anyhow, Result};
use grip_node::zenoh::Session;
use grip_proto::msg::{CoeffEstimate, Odometry};
use grip_proto::{decode, Keys};
use serde::Serialize;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Transitions in the "first 2 s" of a segment at the model's 0.1 s step.
pub const FIRST_WINDOW: usize = 20;

#[derive(Clone, Debug, Serialize)]
pub struct Record {
    /// Seconds since the recorder started.
    pub t: f64,
    pub robot: String,
    pub seq: u64,
    pub terrain: Option<String>,
    pub prediction_error: f64,
    pub covariance_trace: f64,
    pub nis: f64,
    pub alpha: Vec<f64>,
    /// Terrain of the registry entry this segment was seeded from.
    pub seeded_from: Option<String>,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Segment {
    pub robot: String,
    pub terrain: Option<String>,
    pub start_t: f64,
    pub samples: usize,
    /// Mean one-step prediction error over the first [`FIRST_WINDOW`] transitions.
    pub first_window_error: f64,
    /// Mean over the rest of the segment (NaN when there is no rest).
    pub later_error: f64,
    pub seeded_from: Option<String>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Cuts each robot's records into runs of equal terrain label.
pub fn segments(records: &[Record]) -> Vec<Segment> {
    let mut robots: Vec<&str> = records.iter().map(|r| r.robot.as_str()).collect();
    robots.sort_unstable();
    robots.dedup();
    let mut out = Vec::new();
    for robot in robots {
        let mine: Vec<&Record> = records.iter().filter(|r| r.robot == robot).collect();
        let mut start = 0;
        for i in 1..=mine.len() {
            if i == mine.len() || mine[i].terrain != mine[start].terrain {
                let seg = &mine[start..i];
                out.push(Segment {
                    robot: robot.to_owned(),
                    terrain: seg[0].terrain.clone(),
                    start_t: seg[0].t,
                    samples: seg.len(),
                    first_window_error: mean(seg.iter().take(FIRST_WINDOW).map(|r| r.prediction_error)),
                    later_error: mean(seg.iter().skip(FIRST_WINDOW).map(|r| r.prediction_error)),
                    seeded_from: seg.iter().find_map(|r| r.seeded_from.clone()),
                });
                start = i;
            }
        }
    }
    out
}

/// Records every robot's estimates in the background, and how long each
/// took from the odometry sample that ended its transition (plant -> ingest
/// -> estimator -> here, all over Zenoh).
#[derive(Clone, Debug, Default)]
pub struct Recorder {
    records: Arc<Mutex<Vec<Record>>>,
    latencies_ms: Arc<Mutex<Vec<f64>>>,
}

/// Odometry stamps are matched to estimates at microsecond resolution.
fn stamp_key(robot: &str, stamp: f64) -> (String, i64) {
    (robot.to_owned(), (stamp * 1e6).round() as i64)
}

/// The p-quantile (0..=1) of `v` by nearest rank; NaN when empty.
pub fn quantile(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((p * (s.len() - 1) as f64).round() as usize).min(s.len() - 1)]
}

impl Recorder {
    pub async fn start(session: &Session, keys: &Keys) -> Result<Recorder> {
        let sub = session.declare_subscriber(keys.any_robot("coeffs")).await.map_err(|e| anyhow!("subscribe coeffs: {e}"))?;
        let odom = session.declare_subscriber(keys.any_robot("odom")).await.map_err(|e| anyhow!("subscribe odom: {e}"))?;
        let rec = Recorder::default();
        let (records, latencies) = (rec.records.clone(), rec.latencies_ms.clone());
        let started = Instant::now();
        let arrivals: Arc<Mutex<HashMap<(String, i64), Instant>>> = Arc::default();
        let odom_arrivals = arrivals.clone();
        tokio::spawn(async move {
            while let Ok(s) = odom.recv_async().await {
                let Ok(o) = decode::<Odometry>(&s.payload().to_bytes()) else { continue };
                let mut a = odom_arrivals.lock().unwrap_or_else(|p| p.into_inner());
                // Keep memory flat on long runs: estimates arrive within a second.
                if a.len() > 10_000 {
                    a.clear();
                }
                a.insert(stamp_key(&o.robot, o.stamp), Instant::now());
            }
        });
        tokio::spawn(async move {
            while let Ok(s) = sub.recv_async().await {
                let Ok(c) = decode::<CoeffEstimate>(&s.payload().to_bytes()) else { continue };
                let at = arrivals.lock().unwrap_or_else(|p| p.into_inner()).remove(&stamp_key(&c.robot, c.stamp));
                if let Some(at) = at {
                    latencies.lock().unwrap_or_else(|p| p.into_inner()).push(at.elapsed().as_secs_f64() * 1e3);
                }
                let k = c.alpha.len();
                let record = Record {
                    t: started.elapsed().as_secs_f64(),
                    covariance_trace: (0..k).map(|i| c.covariance[i * k + i]).sum(),
                    robot: c.robot,
                    seq: c.seq,
                    terrain: c.terrain,
                    prediction_error: c.prediction_error,
                    nis: c.nis,
                    alpha: c.alpha,
                    seeded_from: c.seeded.map(|s| s.terrain),
                };
                records.lock().unwrap_or_else(|p| p.into_inner()).push(record);
            }
        });
        Ok(rec)
    }

    pub fn snapshot(&self) -> Vec<Record> {
        self.records.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Odometry -> coefficient estimate latencies (ms) seen so far.
    pub fn latencies_ms(&self) -> Vec<f64> {
        self.latencies_ms.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(t: f64, robot: &str, terrain: &str, err: f64) -> Record {
        Record {
            t,
            robot: robot.into(),
            seq: 0,
            terrain: Some(terrain.into()),
            prediction_error: err,
            covariance_trace: 1.0,
            nis: 1.0,
            alpha: vec![],
            seeded_from: None,
        }
    }

    #[test]
    fn segments_split_on_terrain_and_average_windows() {
        let mut r: Vec<Record> = (0..30).map(|i| rec(i as f64, "a", "grass", 1.0)).collect();
        r.extend((30..70).map(|i| rec(i as f64, "a", "ice", if i < 50 { 4.0 } else { 2.0 })));
        r.push(rec(0.0, "b", "grass", 9.0));
        let s = segments(&r);
        assert_eq!(s.len(), 3);
        assert_eq!((s[1].terrain.as_deref(), s[1].samples, s[1].first_window_error, s[1].later_error), (Some("ice"), 40, 4.0, 2.0));
        assert_eq!(s[2].robot, "b");
        assert!(s[2].later_error.is_nan());
    }
}
