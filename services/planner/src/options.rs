//! Command-line options of the planner and their validation.

use crate::cost::CostWeights;
use anyhow::{bail, Result};
use clap::Args;
use grip_mppi::MppiConfig;
use std::path::PathBuf;
use std::time::Duration;

/// What a planner does when a robot's estimate is too old (`--stale-coeffs`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StaleCoeffs {
    /// Plan with the model's average function (alpha = 0), the state before
    /// the first estimate; stop where the model has none.
    Average,
    /// Stop the robot until a fresh estimate arrives.
    Stop,
}

/// How the planner takes into account what the robot does not know about
/// the terrain: the estimator's covariance P of the coefficients
/// (`--uncertainty`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Uncertainty {
    /// Plan with the coefficient estimate alone (the seed paper's MPPI).
    Ignore,
    /// Roll every control sequence out under --draws sigma points of
    /// N(alpha, P) and weigh it by its mean cost over them.
    Expected,
    /// As `expected`, weighing each sequence by the mean of its worst
    /// --cvar-tail of the draws (conditional value at risk).
    Cvar,
    /// The baseline: plan with the estimate alone, the speed limit divided
    /// by 1 + --speed-gain x trace(P).
    SpeedScaling,
}

impl Uncertainty {
    /// The method's name as `--uncertainty` spells it (`_` for `-`), as
    /// logged and reported in `PlanSummary::uncertainty`.
    pub fn label(self) -> &'static str {
        match self {
            Uncertainty::Ignore => "ignore",
            Uncertainty::Expected => "expected",
            Uncertainty::Cvar => "cvar",
            Uncertainty::SpeedScaling => "speed_scaling",
        }
    }

    /// Whether rollouts run under coefficient draws.
    pub fn draws(self) -> bool {
        matches!(self, Uncertainty::Expected | Uncertainty::Cvar)
    }
}

/// Command-line options of the planner service ([`PlannerOptions::new`] for
/// the defaults in code).
#[derive(Args, Clone, Debug)]
pub struct PlannerOptions {
    /// Checkpoint directory of the dynamics model (weights.safetensors + manifest.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// A robot this planner drives (repeatable; default: every robot of the scenario).
    #[arg(long = "robot", value_name = "NAME")]
    pub robots: Vec<String>,
    /// Scenario file (JSON) with obstacles and waypoints (default: the built-in demo).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// ROS 2 robots file (JSON; `docs/ros2.md`): a driven robot named
    /// there is a ROS 2 robot. Its odometry comes from its odometry topic,
    /// goals also from its goal topic (geometry_msgs/PoseStamped, RViz's
    /// "2D Goal Pose"), commands go out on its cmd_vel (Twist or
    /// TwistStamped, reliable) and the plan as nav_msgs/Path; the planner
    /// joins its ROS graph as node `grip_planner`.
    #[arg(long = "ros2-robots", value_name = "FILE")]
    pub ros2_robots: Option<PathBuf>,
    /// Planning iterations per second, per robot, at most. A plan starts
    /// when fresh odometry arrives (so a command waits one MPPI iteration,
    /// not for a timer), unless the last one started less than 0.8 / rate
    /// ago; while odometry is missing a timer keeps planning (and so
    /// stopping) every 1.5 / rate.
    #[arg(long, value_name = "HZ", default_value_t = 10.0)]
    pub rate: f64,
    /// Plan on a fixed timer at --rate only, whatever the odometry does
    /// (the behaviour before planning on fresh odometry; for comparisons).
    #[arg(long)]
    pub on_timer: bool,
    /// MPPI rollouts per iteration.
    #[arg(long, default_value_t = 256)]
    pub samples: usize,
    /// MPPI steps per rollout.
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// Length of one planning step (s); default 1 / rate, so that the warm
    /// start shifts by exactly the time between iterations.
    #[arg(long, value_name = "SECONDS")]
    pub dt: Option<f64>,
    /// Odometry older than this (local clock, since it arrived) stops the robot.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.5)]
    pub stale_after: f64,
    /// An estimate (or adapted weights) older than this counts as gone
    /// (local clock since it arrived; the plant's clock in lockstep): a
    /// stopped estimator must not leave the robot driving on what it
    /// believed seconds ago. Estimates come with every transition (10-20 Hz).
    #[arg(long, value_name = "SECONDS", default_value_t = 2.0)]
    pub coeffs_max_age: f64,
    /// What the planner does once the estimate is older than
    /// --coeffs-max-age: plan with the model's average function, as before
    /// the first estimate (where the model has one; else it stops), or stop.
    #[arg(long, value_enum, default_value_t = StaleCoeffs::Average)]
    pub stale_coeffs: StaleCoeffs,
    /// MPPI temperature, in cost units (one cost unit is about one metre
    /// of distance to the waypoint for one step).
    #[arg(long, default_value_t = 0.1)]
    pub lambda: f32,
    /// Standard deviation of the exploration noise on [linear, angular].
    #[arg(long, value_name = "V,W", value_delimiter = ',', default_value = "0.5,1.0")]
    pub noise: Vec<f32>,
    /// Largest commanded forward speed (m/s), either direction.
    #[arg(long, default_value_t = 2.0)]
    pub max_speed: f32,
    /// Largest commanded yaw rate (rad/s), either direction.
    #[arg(long, default_value_t = 2.0)]
    pub max_yaw_rate: f32,
    /// Planar speed (m/s) above which predicted states are penalised.
    #[arg(long, default_value_t = 1.5)]
    pub speed_limit: f32,
    /// Distance kept from obstacles beyond their radius (m).
    #[arg(long, default_value_t = 0.3)]
    pub obstacle_margin: f32,
    /// Distance (m) at which a scenario waypoint counts as reached (goals
    /// received on the bus carry their own).
    #[arg(long, default_value_t = 0.5)]
    pub tolerance: f64,
    /// Turn off Savitzky-Golay smoothing of the MPPI update.
    #[arg(long)]
    pub no_smoothing: bool,
    /// Seed of the sampling noise (each robot adds its index).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Lockstep with a simulated plant: plan once per odometry sample (no
    /// timer), stamp the command with that sample's stamp, and give the
    /// scenario's goals by the plant's clock.
    #[arg(long)]
    pub lockstep: bool,
    /// In lockstep, wait up to this long (s, wall clock) for the estimate of
    /// the step that just ended before planning, from the run's first step
    /// on; with no estimator heard yet, only once.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.5)]
    pub lockstep_wait: f64,
    /// Threads one robot's rollouts run on (1 or 2): with 2, a large
    /// enough model step splits its rollouts with a helper thread.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub rollout_threads: u8,
    /// Roll out with the inference-only fast tanh (a 7/6 rational within
    /// 6.2e-5 of the training's; its k-step effect is in docs/benchmarks.md).
    #[arg(long)]
    pub fast_tanh: bool,
    /// Instruction-set path of the rollouts: avx512, avx2 or portable
    /// (default: the CPU's best; one the CPU lacks gives way to the best
    /// below it, and the log says which ran).
    #[arg(long, value_name = "PATH")]
    pub isa: Option<grip_fe::Isa>,
    /// What the plan does with the estimator's covariance P of the
    /// coefficients (function-encoder models only): ignore it, roll out
    /// over draws of N(alpha, P) (expected cost or CVaR), or lower the
    /// speed limit by trace P (the baseline). docs/sim.md measures them.
    #[arg(long, value_enum, default_value_t = Uncertainty::Ignore)]
    pub uncertainty: Uncertainty,
    /// Coefficient draws per control sequence for `expected` and `cvar`:
    /// odd, the estimate and pairs +-1 sigma along P's principal axes
    /// (at most 2k + 1); the rollouts cost this many times as much.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub draws: usize,
    /// Fraction of the draws, the worst, whose mean cost `cvar` weighs.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.4)]
    pub cvar_tail: f32,
    /// P is multiplied by this before planning with it (a calibration
    /// factor: RLS's P is as large as its measurement noise says).
    #[arg(long, value_name = "FACTOR", default_value_t = 1.0)]
    pub covariance_scale: f64,
    /// Before any estimate (and when one is too old) the planner plans
    /// with the model's average function (alpha = 0) and P = this x I: the
    /// estimator's own prior (its initial covariance, 1 by default).
    #[arg(long, value_name = "VARIANCE", default_value_t = 1.0)]
    pub prior_variance: f64,
    /// `speed_scaling`: the speed limit is --speed-limit / (1 + this x trace P).
    #[arg(long, value_name = "GAIN", default_value_t = 1.0)]
    pub speed_gain: f64,
}

impl PlannerOptions {
    /// Options with every default, for `model`.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        PlannerOptions { model: model.into(), ..grip_runtime::options::defaults() }
    }

    /// Checks every option; errors name the flag.
    pub fn validate(&self) -> Result<()> {
        let positive = |flag: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bail!("{flag}: {v} must be finite and > 0")
            }
        };
        positive("--rate", self.rate)?;
        if self.rate > 1000.0 {
            bail!("--rate: {} Hz is above the 1000 Hz a planner loop can keep", self.rate);
        }
        positive("--stale-after", self.stale_after)?;
        positive("--coeffs-max-age", self.coeffs_max_age)?;
        if Duration::try_from_secs_f64(self.coeffs_max_age).is_err() {
            bail!("--coeffs-max-age: {} s is not a duration", self.coeffs_max_age);
        }
        if Duration::try_from_secs_f64(self.stale_after).is_err() {
            bail!("--stale-after: {} s is not a duration", self.stale_after);
        }
        positive("--tolerance", self.tolerance)?;
        positive("--max-speed", self.max_speed.into())?;
        positive("--max-yaw-rate", self.max_yaw_rate.into())?;
        positive("--speed-limit", self.speed_limit.into())?;
        if !(self.obstacle_margin.is_finite() && self.obstacle_margin >= 0.0) {
            bail!("--obstacle-margin: {} must be finite and >= 0", self.obstacle_margin);
        }
        if let Some(dt) = self.dt {
            positive("--dt", dt)?;
        }
        if !(self.lockstep_wait >= 0.0 && self.lockstep_wait <= 60.0) {
            bail!("--lockstep-wait: {} must be in [0, 60] s", self.lockstep_wait);
        }
        if self.draws == 0 || self.draws.is_multiple_of(2) {
            bail!("--draws: {} must be odd (the estimate and pairs of draws around it)", self.draws);
        }
        for (flag, v) in [("--covariance-scale", self.covariance_scale), ("--speed-gain", self.speed_gain)] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("{flag}: {v} must be finite and >= 0");
            }
        }
        positive("--prior-variance", self.prior_variance)?;
        // clap's range checks this from a command line; options built in code come here.
        if !(1..=2).contains(&self.rollout_threads) {
            bail!("--rollout-threads: {} must be 1 or 2", self.rollout_threads);
        }
        self.mppi_config(0).map(|_| ())
    }

    /// Time between iterations (`validate` guarantees a usable value; the
    /// fallbacks only keep an unvalidated value from panicking).
    pub fn period(&self) -> Duration {
        Duration::try_from_secs_f64(1.0 / self.rate).unwrap_or(Duration::from_millis(100)).max(Duration::from_millis(1))
    }

    /// `--lockstep-wait` as a duration (zero where it is not one).
    pub fn lockstep_wait(&self) -> Duration {
        Duration::try_from_secs_f64(self.lockstep_wait).unwrap_or(Duration::ZERO)
    }

    /// `--stale-after` as a duration (zero where it is not one).
    pub fn stale_after(&self) -> Duration {
        Duration::try_from_secs_f64(self.stale_after).unwrap_or(Duration::ZERO)
    }

    /// `--coeffs-max-age` as a duration (zero where it is not one).
    pub fn coeffs_max_age(&self) -> Duration {
        Duration::try_from_secs_f64(self.coeffs_max_age).unwrap_or(Duration::ZERO)
    }

    /// The MPPI configuration of the `index`-th robot (its own noise stream).
    pub fn mppi_config(&self, index: u64) -> Result<MppiConfig> {
        let config = MppiConfig {
            samples: self.samples,
            horizon: self.horizon,
            dt: self.dt.unwrap_or(1.0 / self.rate) as f32,
            lambda: self.lambda,
            noise_sigma: self.noise.clone(),
            control_min: vec![-self.max_speed, -self.max_yaw_rate],
            control_max: vec![self.max_speed, self.max_yaw_rate],
            smoothing: !self.no_smoothing,
            seed: self.seed.wrapping_add(index),
            draws: if self.uncertainty.draws() { self.draws } else { 1 },
            risk: match self.uncertainty {
                Uncertainty::Cvar => grip_mppi::Risk::Cvar { tail: self.cvar_tail },
                _ => grip_mppi::Risk::Expected,
            },
        };
        if self.noise.len() != 2 {
            bail!("--noise: needs 2 values (linear, angular), got {}", self.noise.len());
        }
        config.validate().map_err(|e| {
            let flag = match e.field {
                "samples" => "--samples",
                "horizon" => "--horizon",
                "dt" => "--dt (or --rate)",
                "lambda" => "--lambda",
                "noise_sigma" => "--noise",
                "draws" => "--draws",
                "risk" => "--cvar-tail",
                _ => "--max-speed/--max-yaw-rate",
            };
            anyhow::anyhow!("{flag}: {}", e.why)
        })?;
        Ok(config)
    }

    /// The cost weights: the defaults with `--obstacle-margin` and
    /// `--speed-limit` applied.
    pub fn cost_weights(&self) -> CostWeights {
        CostWeights { obstacle_margin: self.obstacle_margin, speed_limit: self.speed_limit, ..CostWeights::default() }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        planner: PlannerOptions,
    }

    #[test]
    fn defaults_parse_and_match_new() {
        let cli = Cli::try_parse_from(["planner", "--model", "m", "--robot", "a", "--robot", "b", "--noise", "0.3,0.6"]).unwrap();
        let o = cli.planner;
        assert_eq!(o.robots, ["a", "b"]);
        assert_eq!(o.noise, [0.3, 0.6]);
        let defaults = Cli::try_parse_from(["planner", "--model", "m"]).unwrap().planner;
        assert_eq!(format!("{defaults:?}"), format!("{:?}", PlannerOptions::new("m")));
        defaults.validate().unwrap();
        let c = defaults.mppi_config(3).unwrap();
        assert_eq!((c.samples, c.horizon, c.seed), (256, 20, 3));
        assert!((c.dt - 0.1).abs() < 1e-6);
        let two = Cli::try_parse_from(["planner", "--model", "m", "--rollout-threads", "2"]).unwrap().planner;
        assert_eq!(two.rollout_threads, 2);
        assert!(!two.fast_tanh);
        assert!(Cli::try_parse_from(["planner", "--model", "m", "--fast-tanh"]).unwrap().planner.fast_tanh);
        let cvar = Cli::try_parse_from(["planner", "--model", "m", "--uncertainty", "cvar", "--draws", "7", "--cvar-tail", "0.3"])
            .unwrap()
            .planner;
        let c = cvar.mppi_config(0).unwrap();
        assert_eq!((c.draws, c.risk), (7, grip_mppi::Risk::Cvar { tail: 0.3 }));
        // Draws only where the rollouts use them.
        let scaling = Cli::try_parse_from(["planner", "--model", "m", "--uncertainty", "speed-scaling", "--draws", "7"]).unwrap().planner;
        assert_eq!(scaling.mppi_config(0).unwrap().draws, 1);
        for bad in ["0", "3"] {
            let err = Cli::try_parse_from(["planner", "--model", "m", "--rollout-threads", bad]).err().unwrap().to_string();
            assert!(err.contains("--rollout-threads"), "{err}");
        }
    }

    #[test]
    fn bad_values_name_the_flag() {
        type Breaker = fn(&mut PlannerOptions);
        let cases: [(&str, Breaker); 16] = [
            ("--rate", |o| o.rate = 0.0),
            ("--stale-after", |o| o.stale_after = -1.0),
            ("--coeffs-max-age", |o| o.coeffs_max_age = 0.0),
            ("--coeffs-max-age", |o| o.coeffs_max_age = 1e300),
            ("--noise", |o| o.noise = vec![0.5]),
            ("--noise", |o| o.noise = vec![0.5, 0.0]),
            ("--samples", |o| o.samples = 0),
            ("--lambda", |o| o.lambda = -1.0),
            ("--dt", |o| o.dt = Some(f64::NAN)),
            ("--draws", |o| o.draws = 4),
            ("--draws", |o| o.draws = 0),
            ("--covariance-scale", |o| o.covariance_scale = -1.0),
            ("--speed-gain", |o| o.speed_gain = f64::INFINITY),
            ("--prior-variance", |o| o.prior_variance = 0.0),
            ("--rollout-threads", |o| o.rollout_threads = 3),
            ("--cvar-tail", |o| {
                o.uncertainty = Uncertainty::Cvar;
                o.cvar_tail = 0.0;
            }),
        ];
        for (flag, break_it) in cases {
            let mut o = PlannerOptions::new("m");
            break_it(&mut o);
            let err = o.validate().unwrap_err().to_string();
            assert!(err.starts_with(flag), "{flag}: {err}");
        }
    }
}
