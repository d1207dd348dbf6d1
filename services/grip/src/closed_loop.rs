//! One closed-loop run: the MuJoCo plant (Python, lockstep) with ingest,
//! estimator, registry and planner in this process on a private loopback
//! port, everything over Zenoh as in a fleet. What the run shows is
//! recorded from the bus: odometry, transitions, estimates, plans,
//! collisions. The evaluations made of such runs are its submodules.

pub mod evaluation;
pub mod fleet_evaluation;
pub mod seeding;

use crate::local_fleet::LocalFleet;
use anyhow::{anyhow, bail, Context, Result};
use grip_proto::msg::{AdaptedWeights, CoeffEstimate, Collision, Odometry, PlanStatus, PlanSummary, Transition};
use grip_proto::{decode, Keys, Message};
use grip_ros2::config::{ConventionName, RobotEntry, RobotsFile};
use grip_ros2::convention::Distro;
use grip_runtime::net::open_on_loopback;
use grip_runtime::zenoh::Session;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Which model drives the planner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Driver {
    /// The function encoder, coefficients estimated online by the estimator.
    FeRls,
    /// The static neural ODE: no adaptation.
    Node,
    /// Meta-trained neural ODE adapted online by gradient steps (the adapter).
    Maml,
}

impl Driver {
    /// Its name in `--models` and in result files: `fe-rls`, `node` or `maml`.
    pub fn label(self) -> &'static str {
        match self {
            Driver::FeRls => "fe-rls",
            Driver::Node => "node",
            Driver::Maml => "maml",
        }
    }

    /// The driver with this [`label`](Self::label); any other name is an error.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "fe-rls" => Ok(Driver::FeRls),
            "node" => Ok(Driver::Node),
            "maml" => Ok(Driver::Maml),
            other => bail!("--models: unknown model {other:?} (fe-rls, node, maml)"),
        }
    }
}

/// What every closed-loop run of an evaluation shares.
#[derive(Clone, Debug)]
pub struct SimSettings {
    /// The interpreter with grip_sim installed.
    pub python: PathBuf,
    /// Sim seconds before the run is cut off.
    pub max_time: f64,
    /// MPPI samples per iteration.
    pub samples: usize,
    /// Threads the planner's rollouts run on.
    pub rollout_threads: u8,
    /// The planner's `--fast-tanh`.
    pub fast_tanh: bool,
    /// The plant as a ROS 2 robot on these keys; None: grip's JSON.
    pub ros2: Option<RosKeys>,
}

/// Which ROS 2 keys a plant that is a ROS 2 robot uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RosKeys {
    /// rmw_zenoh, ROS 2 Jazzy: type hashes in keys, `TwistStamped` commands.
    Jazzy,
    /// rmw_zenoh, ROS 2 Humble: hash-less keys, `Twist` commands.
    Humble,
    /// zenoh-bridge-ros2dds: the topic name only, raw CDR.
    Bridge,
}

/// The robots file of a run whose plant is a ROS 2 robot
/// ([`RobotEntry::simulated`]).
fn robots_file(robots: &[String], keys: RosKeys) -> RobotsFile {
    let robots = robots
        .iter()
        .map(|name| {
            let mut r = RobotEntry::simulated(name);
            match keys {
                RosKeys::Jazzy => {}
                RosKeys::Humble => r.distro = Distro::Humble,
                RosKeys::Bridge => r.convention = ConventionName::Bridge,
            }
            r
        })
        .collect();
    RobotsFile { robots }
}

/// How to run one closed loop.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Scenario file the plant and the planner load (robots, waypoints,
    /// terrain regions, obstacles).
    pub scenario: PathBuf,
    /// The model behind the planner; it decides what else runs: the
    /// estimator (and registry) for FE-RLS, the adapter for MAML.
    pub driver: Driver,
    /// The checkpoint behind the planner (and the estimator for FE-RLS, the
    /// adapter for MAML).
    pub model: PathBuf,
    /// The planner's `--seed` (its MPPI sampling).
    pub seed: u64,
    /// Registry seeding between robots (FE-RLS only).
    pub registry: bool,
    /// What every run of the evaluation shares.
    pub sim: SimSettings,
    /// More estimator options (`--report-block 30`, ...).
    pub estimator_args: Vec<String>,
    /// More planner options (`--uncertainty cvar`, ...).
    pub planner_args: Vec<String>,
    /// The run's folder, created if missing: the plant's trace.csv and
    /// plant.log, registry.redb with the registry, robots.json for a ROS 2 plant.
    pub dir: PathBuf,
}

/// Everything a run recorded, per robot.
#[derive(Debug, Default)]
pub struct LoopRecording {
    /// Odometry by robot, sorted by sim stamp, lockstep resends removed.
    pub odometry: BTreeMap<String, Vec<Odometry>>,
    /// Transitions ingest published, by robot, in arrival order.
    pub transitions: BTreeMap<String, Vec<Transition>>,
    /// The estimator's coefficient estimates, by robot (FE-RLS runs only).
    pub estimates: BTreeMap<String, Vec<CoeffEstimate>>,
    /// MAML: (transition seq, prediction error before adapting on it), from
    /// the adapter's `AdaptedWeights` (the weights themselves are not kept).
    pub adapted: BTreeMap<String, Vec<(u64, f64)>>,
    /// Sim stamp at which the planner reported the last waypoint reached.
    pub finished: BTreeMap<String, f64>,
    /// The planner's MPPI time (ms) of every plan it reported.
    pub iteration_ms: Vec<f64>,
    /// Every collision the plant reported, all robots.
    pub collisions: Vec<Collision>,
    /// Wall time (s) from the plant's start to the end of the run.
    pub wall_seconds: f64,
    /// What the plant printed on exit (its summary line).
    pub plant_summary: String,
    /// Wall ms from the plant's odometry to the planner's command for it
    /// (p50, p99), as the plant measured it in lockstep.
    pub odometry_to_command_ms: Option<[f64; 2]>,
    /// (sim stamp, unix time) of odometry as it arrived: maps what the
    /// services stamp on the wall clock (the registry's history) to sim time.
    pub clock: Vec<(f64, f64)>,
    /// Plans the planner made without the estimate of the step just ended,
    /// its `--lockstep-wait` having run out (`lockstep.estimate_timeouts`):
    /// where this is not 0, the run depended on the machine's speed.
    pub estimate_timeouts: u64,
}

impl LoopRecording {
    /// The sim time at unix time `unix`, interpolated on [`Self::clock`]
    /// (clamped at its ends; NaN when nothing was recorded).
    pub fn sim_time(&self, unix: f64) -> f64 {
        let c = &self.clock;
        let (Some(first), Some(last)) = (c.first(), c.last()) else { return f64::NAN };
        if unix <= first.1 {
            return first.0;
        }
        if unix >= last.1 {
            return last.0;
        }
        let i = c.partition_point(|p| p.1 <= unix);
        let (a, b) = (c[i - 1], c[i]);
        if b.1 > a.1 {
            a.0 + (b.0 - a.0) * (unix - a.1) / (b.1 - a.1)
        } else {
            a.0
        }
    }
}

fn s(v: impl ToString) -> String {
    v.to_string()
}

/// Stops the plant when dropped, whatever path the run takes.
struct PlantProcess(Child);

impl Drop for PlantProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl PlantProcess {
    /// SIGTERM, so the plant writes its trace and summary, then wait.
    fn stop(&mut self, grace: Duration) -> Result<()> {
        let pid = libc::pid_t::try_from(self.0.id()).map_err(|_| anyhow!("plant pid out of range"))?;
        // SAFETY: kill(2) on our own child's pid; no memory is involved.
        unsafe { libc::kill(pid, libc::SIGTERM) };
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if self.0.try_wait()?.is_some() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }
}

/// Runs one closed loop for `robots`: the services `spec.driver` needs on a
/// private loopback Zenoh session, the plant as a child process, until every
/// robot reports its last waypoint reached, the plant exits, a service ends
/// or the wall-clock guard (60 s + 3 x `max_time`) runs out.
pub fn run(spec: &RunSpec, robots: &[String]) -> Result<LoopRecording> {
    std::fs::create_dir_all(&spec.dir).with_context(|| format!("creating {}", spec.dir.display()))?;
    let checkpoint = grip_fe::Checkpoint::load(&spec.model).with_context(|| format!("loading model {}", spec.model.display()))?;
    let ros2_file = spec.dir.join("robots.json");
    let ros2_robots = match spec.sim.ros2 {
        Some(keys) => {
            let file = robots_file(robots, keys);
            // Checked here, so that a bad file fails before any process starts.
            file.resolve(&ros2_file.display().to_string())?;
            std::fs::write(&ros2_file, serde_json::to_string_pretty(&file)?).context("writing robots.json")?;
            Some(ros2_file)
        }
        None => None,
    };
    let hosting = grip_runtime::HostingArgs { robots: robots.to_vec(), ..Default::default() };
    let ingest = grip_ingest::IngestOptions { hosting, ros2_robots: ros2_robots.clone(), dt: checkpoint.manifest.dt, ..Default::default() };
    // The extra estimator and planner options a person passed through, then
    // what this run sets itself (which they may not name).
    let mut estimator: grip_estimator::EstimatorOptions =
        grip_runtime::options::parse_flags(&spec.estimator_args, &["model", "robot", "handover-timeout-ms", "no-registry"])?;
    estimator.model.clone_from(&spec.model);
    estimator.hosting.robots = robots.to_vec();
    // The run's only estimator: no other to hand a robot over from.
    estimator.handover_timeout_ms = 0;
    estimator.no_registry = !spec.registry;
    let adapter = grip_adapter::AdapterOptions { robots: robots.to_vec(), ..grip_adapter::AdapterOptions::new(&spec.model) };
    let db = spec.dir.join("registry.redb");
    let _ = std::fs::remove_file(&db);
    let registry = grip_registry::RegistryOptions { db, models: vec![checkpoint.id().clone()], ..Default::default() };
    let mut planner: grip_planner::PlannerOptions = grip_runtime::options::parse_flags(
        &spec.planner_args,
        &["model", "robot", "scenario", "ros2-robots", "lockstep", "seed", "samples", "rollout-threads"],
    )?;
    planner.model.clone_from(&spec.model);
    planner.robots = robots.to_vec();
    planner.scenario = Some(spec.scenario.clone());
    planner.ros2_robots = ros2_robots.clone();
    planner.lockstep = true;
    planner.seed = spec.seed;
    planner.samples = spec.sim.samples;
    planner.rollout_threads = spec.sim.rollout_threads;
    // --fast-tanh may come from the run's settings or from the flags.
    planner.fast_tanh |= spec.sim.fast_tanh;

    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let keys = Keys::new("eval")?;
        let (session, endpoint) = open_on_loopback().await?;
        let mut fleet = LocalFleet::new(session.clone(), keys.clone());
        match spec.driver {
            Driver::FeRls => {
                if spec.registry {
                    fleet.registry(registry).await?;
                }
                fleet.estimator(estimator);
            }
            Driver::Maml => fleet.adapter(adapter),
            Driver::Node => {}
        }
        fleet.ingest(ingest);
        let rec = Arc::new(Mutex::new(LoopRecording::default()));
        let _subs = subscribe(&session, &keys, rec.clone()).await?;
        // A ROS 2 plant's odometry is recorded from grip's key too: ingest
        // copies what it read from the robot's topic there.
        let planner_counters = fleet.planner(planner);

        let trace = spec.dir.join("trace.csv");
        let log = std::fs::File::create(spec.dir.join("plant.log")).context("creating plant.log")?;
        let child = Command::new(&spec.sim.python)
            .args(["-m", "grip_sim", "run", "--clock", "lockstep", "--fleet", "eval", "--connect", &endpoint])
            .arg("--scenario")
            .arg(&spec.scenario)
            // The plant steps at the model's dt, so every odometry sample ends a transition.
            .args(["--rate", &s(1.0 / checkpoint.manifest.dt)])
            .args(["--duration", &s(spec.sim.max_time), "--trace"])
            .arg(&trace)
            .args(ros2_robots.iter().flat_map(|file| [std::ffi::OsStr::new("--ros2-robots"), file.as_os_str()]))
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting the plant with {}", spec.sim.python.display()))?;
        let mut plant = PlantProcess(child);
        let started = Instant::now();
        // Wall-clock guard: lockstep runs faster than real time; a stuck loop must not hang the eval.
        let wall_limit = Duration::try_from_secs_f64(60.0 + spec.sim.max_time * 3.0)
            .map_err(|_| anyhow!("max_time {} is not a duration", spec.sim.max_time))?;
        let outcome: Result<()> = loop {
            tokio::time::sleep(Duration::from_millis(50)).await;
            let all_done = {
                let r = rec.lock().map_err(|_| anyhow!("recording lock poisoned"))?;
                robots.iter().all(|name| r.finished.contains_key(name))
            };
            if all_done {
                plant.stop(Duration::from_secs(10))?;
                break Ok(());
            }
            if let Some(status) = plant.0.try_wait()? {
                break if status.success() {
                    Ok(())
                } else {
                    let tail = std::fs::read_to_string(spec.dir.join("plant.log")).unwrap_or_default();
                    let tail: String = tail.lines().rev().take(8).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n");
                    Err(anyhow!("the plant exited with {status}:\n{tail}"))
                };
            }
            if let Some(ended) = fleet.try_ended() {
                break Err(ended);
            }
            if started.elapsed() > wall_limit {
                break Err(anyhow!("the run took longer than {:.0} s of wall time", wall_limit.as_secs_f64()));
            }
        };
        drop(plant);
        fleet.abort_all();
        // Let late samples land before the session closes.
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = session.close().await;
        outcome?;
        let mut r = std::mem::take(&mut *rec.lock().map_err(|_| anyhow!("recording lock poisoned"))?);
        r.wall_seconds = started.elapsed().as_secs_f64();
        r.estimate_timeouts = planner_counters.get("lockstep.estimate_timeouts");
        let log = std::fs::read_to_string(spec.dir.join("plant.log")).unwrap_or_default();
        r.plant_summary = log.lines().rfind(|l| l.starts_with("grip-sim: ") && l.contains(" sim s, ")).unwrap_or_default().to_owned();
        r.odometry_to_command_ms = answer_latency(&r.plant_summary);
        for list in r.odometry.values_mut() {
            list.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
            // Lockstep resends: the same seq (grip) or stamp (a ROS resend is numbered anew).
            list.dedup_by(|a, b| a.seq == b.seq || a.stamp == b.stamp);
        }
        Ok(r)
    })
}

/// `odometry -> command p50 X ms p99 Y ms` from the plant's summary line.
fn answer_latency(summary: &str) -> Option<[f64; 2]> {
    let rest = summary.split("odometry -> command p50 ").nth(1)?;
    let mut words = rest.split_whitespace();
    let p50 = words.next()?.parse().ok()?;
    let p99 = words.nth(2)?.parse().ok()?;
    Some([p50, p99])
}

type Subs = Vec<grip_runtime::zenoh::pubsub::Subscriber<()>>;

/// Subscribes `grip/<fleet>/*/<leaf>`; every sample that decodes as `M`
/// is filed into the recording by `file` (others are not this run's).
async fn on<M: Message + 'static>(
    session: &Session,
    keys: &Keys,
    rec: &Arc<Mutex<LoopRecording>>,
    leaf: &str,
    file: impl Fn(&mut LoopRecording, M) + Send + Sync + 'static,
) -> Result<grip_runtime::zenoh::pubsub::Subscriber<()>> {
    let rec = rec.clone();
    let key = keys.any_robot(leaf);
    session
        .declare_subscriber(&key)
        .callback(move |sample| {
            if let (Some(m), Ok(mut r)) = (decode::<M>(&sample.payload().to_bytes()).ok(), rec.lock()) {
                file(&mut r, m);
            }
        })
        .await
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))
}

impl LoopRecording {
    fn odometry(&mut self, m: Odometry) {
        if self.clock.last().is_none_or(|last| m.stamp > last.0) {
            self.clock.push((m.stamp, grip_runtime::unix_now()));
        }
        self.odometry.entry(m.robot.clone()).or_default().push(m)
    }
}

async fn subscribe(session: &Session, keys: &Keys, rec: Arc<Mutex<LoopRecording>>) -> Result<Subs> {
    Ok(vec![
        on(session, keys, &rec, "odom", |r, m: Odometry| r.odometry(m)).await?,
        on(session, keys, &rec, "transition", |r, m: Transition| r.transitions.entry(m.robot.clone()).or_default().push(m)).await?,
        on(session, keys, &rec, "coeffs", |r, m: CoeffEstimate| r.estimates.entry(m.robot.clone()).or_default().push(m)).await?,
        on(session, keys, &rec, "weights", |r, m: AdaptedWeights| {
            r.adapted.entry(m.robot.clone()).or_default().push((m.seq, m.prediction_error))
        })
        .await?,
        on(session, keys, &rec, "plan", |r, m: PlanSummary| {
            if m.iteration_ms > 0.0 {
                r.iteration_ms.push(m.iteration_ms);
            }
            if m.status == PlanStatus::Reached {
                r.finished.entry(m.robot.clone()).or_insert(m.stamp);
            }
        })
        .await?,
        on(session, keys, &rec, "collision", |r, m: Collision| r.collisions.push(m)).await?,
    ])
}

/// The interpreter to run the plant with: `--python`, else `GRIP_PYTHON`,
/// else `python3` (which then needs grip_sim installed).
pub fn python(flag: Option<&Path>) -> PathBuf {
    flag.map(Path::to_path_buf).or_else(|| std::env::var_os("GRIP_PYTHON").map(PathBuf::from)).unwrap_or_else(|| PathBuf::from("python3"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plants_answer_latency_is_read_from_its_summary() {
        let line = "grip-sim: 30.0 sim s, 300 steps, 4.1 wall s, RTF 7.30; cmd.received=300 odom.published=301; \
                    odometry -> command p50 6.25 ms p99 11.50 ms";
        assert_eq!(answer_latency(line), Some([6.25, 11.5]));
        assert_eq!(answer_latency("grip-sim: 1.0 sim s, 10 steps, 0.1 wall s, RTF 7.30; odom.published=1"), None);
    }
}
