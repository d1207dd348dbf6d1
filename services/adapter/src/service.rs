//! The Zenoh side of the adapter: many robots on one session, a blocking
//! thread for each adaptation (gradient steps take milliseconds).

use crate::robot::{AdapterConfig, RobotAdapter};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use grip_fe::Checkpoint;
use grip_proto::msg::Transition;
use grip_proto::{check_name, decode};
use grip_runtime::{put_json, RejectLog, ServiceContext};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// Command-line options of the adapter service.
#[derive(Clone, Debug, Args)]
pub struct AdapterOptions {
    /// Meta-trained MAML checkpoint (directory; `grip train` writes it as `seed-<s>/maml`).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Robots to adapt for (repeatable); none = every robot that sends transitions, up to --max-robots.
    #[arg(long = "robot", value_name = "NAME")]
    pub robots: Vec<String>,
    /// With no --robot list: most robots adapted at once (names beyond are refused).
    #[arg(long, default_value_t = 100)]
    pub max_robots: usize,
    /// Most recent transitions the inner gradient steps fit.
    #[arg(long, default_value_t = 50)]
    pub buffer: usize,
    /// Adapt after every this many transitions.
    #[arg(long, default_value_t = 1)]
    pub every: u64,
}

impl AdapterOptions {
    /// `grip-adapter --model MODEL`'s options: the rest at their defaults.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        AdapterOptions { model: model.into(), ..grip_runtime::options::defaults() }
    }
}

struct Adapter {
    ctx: ServiceContext,
    checkpoint: Arc<Checkpoint>,
    config: AdapterConfig,
    opts: AdapterOptions,
    /// `None` while the robot's adapter is out on a blocking thread.
    robots: HashMap<String, Option<RobotAdapter>>,
    rejects: RejectLog,
}

impl Adapter {
    fn admit(&mut self, name: &str) -> Result<(), &'static str> {
        if self.robots.contains_key(name) {
            return Ok(());
        }
        let allowed =
            if self.opts.robots.is_empty() { self.robots.len() < self.opts.max_robots } else { self.opts.robots.iter().any(|r| r == name) };
        if !allowed {
            return Err("unknown_robot");
        }
        let a = RobotAdapter::new(name, self.checkpoint.clone(), self.config.clone()).map_err(|_| "model_error")?;
        tracing::info!(robot = name, "adapting from the meta weights");
        self.robots.insert(name.to_owned(), Some(a));
        Ok(())
    }

    /// Refusals of bad input are counted and logged; only a lost thread is an error.
    async fn on_transition(&mut self, key: &str, bytes: &[u8]) -> Result<()> {
        self.ctx.counters.incr("transitions.received");
        let t = match decode::<Transition>(bytes) {
            Ok(t) => t,
            Err(e) => {
                self.rejects.reject(e.reason(), key, &e);
                return Ok(());
            }
        };
        let refusal = if self.ctx.keys.robot_of(key) != Some(t.robot.as_str()) {
            Some(("wrong_robot", format!("transition names robot {:?}", t.robot)))
        } else {
            self.admit(&t.robot).err().map(|reason| (reason, format!("robot {:?} not adapted here", t.robot)))
        };
        if let Some((reason, detail)) = refusal {
            self.rejects.reject(reason, key, &detail);
            return Ok(());
        }
        self.adapt(key, t).await
    }

    async fn adapt(&mut self, key: &str, t: Transition) -> Result<()> {
        let c = self.ctx.counters.clone();
        let slot = self.robots.get_mut(&t.robot).ok_or_else(|| anyhow!("robot {} vanished", t.robot))?;
        let Some(mut adapter) = slot.take() else {
            // Its adaptation panicked earlier: the robot's weights stay
            // stale (the planner falls back or stops it), the others go on.
            self.rejects.reject("adapter_failed", key, &format!("robot {:?}'s adapter failed earlier", t.robot));
            return Ok(());
        };
        let started = std::time::Instant::now();
        let robot = t.robot.clone();
        let joined = tokio::task::spawn_blocking(move || {
            let result = adapter.observe(&t);
            (adapter, result, t)
        })
        .await;
        let (adapter, result, t) = match joined {
            Ok(done) => done,
            Err(e) => {
                c.incr("robot_loops.failed");
                tracing::error!(robot, "adaptation panicked ({e}); this robot is no longer adapted, the others go on");
                return Ok(());
            }
        };
        self.robots.insert(t.robot.clone(), Some(adapter));
        let step = match result {
            Ok(s) => s,
            Err(e) => {
                self.rejects.reject(e.reason(), key, &e);
                return Ok(());
            }
        };
        c.set_gauge("adapt_ms.last", started.elapsed().as_secs_f64() * 1e3);
        c.incr(if step.adapted {
            "updates"
        } else if step.diverged {
            "updates.diverged"
        } else {
            "updates.skipped"
        });
        if step.numbering_restarted {
            c.incr("restarted.numbering");
            tracing::warn!(robot = t.robot, seq = t.seq, "transition numbering restarted (ingest restarted?): following it");
        }
        let out = self.ctx.keys.weights(&t.robot)?;
        if let Err(e) = put_json(&self.ctx.session, &out, &step.weights).await {
            c.incr("errors.publish");
            tracing::warn!("{e:#}");
        }
        Ok(())
    }
}

/// Runs the adapter until the session closes.
pub async fn run(ctx: ServiceContext, opts: AdapterOptions) -> Result<()> {
    for r in &opts.robots {
        check_name("robot", r)?;
    }
    if opts.every == 0 {
        bail!("--every must be at least 1");
    }
    let checkpoint = Arc::new(Checkpoint::load(&opts.model).with_context(|| format!("loading model {}", opts.model.display()))?);
    let config = AdapterConfig { buffer: opts.buffer, every: opts.every };
    // Fail now, not at the first transition, if the checkpoint cannot be adapted.
    RobotAdapter::new("check", checkpoint.clone(), config.clone()).map_err(|e| anyhow!("model {}: {e}", opts.model.display()))?;
    let transitions = ctx
        .session
        .declare_subscriber(ctx.keys.hosted(&opts.robots, "transition")?)
        .await
        .map_err(|e| anyhow!("subscribe transitions: {e}"))?;
    ctx.spawn_health("adapter", Arc::new(ctx.counters.clone()));
    tracing::info!(model = %checkpoint.id(), buffer = opts.buffer, every = opts.every, "adapter running");
    let mut adapter = Adapter { rejects: RejectLog::new(ctx.counters.clone()), ctx, checkpoint, config, opts, robots: HashMap::new() };
    while let Ok(s) = transitions.recv_async().await {
        adapter.on_transition(s.key_expr().as_str(), &s.payload().to_bytes()).await?;
    }
    Ok(())
}

#[cfg(test)]
mod options_tests {
    use super::*;

    #[test]
    fn the_typed_options_are_the_binarys_with_the_model_set() {
        let o = AdapterOptions::new("models/m");
        assert_eq!(o.model, PathBuf::from("models/m"));
        assert_eq!((o.max_robots, o.buffer, o.every), (100, 50, 1));
    }
}
