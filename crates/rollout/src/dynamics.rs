//! The function-encoder model as batched world-frame dynamics for MPPI.
//!
//! The model works in the body frame of each step's start: its input is
//! `[0, 0, 0, vx, vy, wz]` (pose zeroed) and it predicts the body-frame pose
//! increment and the velocity increment. A rollout keeps the world pose
//! `[x, y, yaw]` and body velocities, so each step rotates the pose
//! increment by the current yaw:
//!
//! ```text
//! x' = x + cos(yaw) dx - sin(yaw) dy,   y' = y + sin(yaw) dx + cos(yaw) dy,
//! yaw' = wrap(yaw + dyaw),              v' = v + dv
//! ```
//!
//! Every rollout may carry its own coefficients: with d draws of alpha
//! ([`FeDynamics::set_alpha_draws`], MPPI over the coefficients'
//! uncertainty) row r of a step uses draw `r % d`, the rows being
//! sample-major as `grip_mppi` lays them out; one row (the nominal) uses
//! draw 0, the mean.
//!
//! With two threads ([`FeDynamics::with_threads`]) a step splits its rows:
//! the second half goes to a helper thread that lives as long as the
//! dynamics and has its own buffers, so a step allocates nothing and
//! spawns nothing. Steps too small to pay for the hand-over stay on the
//! caller's thread.
//!
//! One file: the helper's `Job` carries raw pointers into the caller's
//! slices, sound only because `FeDynamics::step_split` waits for the reply,
//! so the mailbox, the helper and the step that hands over stay together;
//! about 180 of the lines are tests, two threads against one among them.

use grip_fe::{BatchWorkspace, Isa, Model, ModelError, TanhForm};
use grip_mppi::BatchDynamics;
use grip_proto::msg::{CONTROL_DIM, STATE_DIM};
use std::f32::consts::PI;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::sync::{Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Multiply-adds in a step below which the helper is not used. With the
/// spinning hand-over (about a microsecond each way) two threads won from
/// 24 rows of the robot's k = 3, 2 x 16 model (199 k multiply-adds a step,
/// MPPI x 25 steps 0.41 -> 0.31 ms on AVX2) and lost at 16 (132 k, 0.29 ->
/// 0.32 ms); at 100 rows 1.35 -> 0.93 ms (`mppi_peers time`, docs/benchmarks.md).
const PARALLEL_MIN_MACS: usize = 150_000;

/// One thread's buffers for `capacity` rows.
#[derive(Debug)]
struct Lane {
    ws: BatchWorkspace,
    input: Vec<f32>,
    dt: Vec<f32>,
    inc: Vec<f32>,
}

impl Lane {
    fn new(model: &Model, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Lane {
            ws: BatchWorkspace::new(model, capacity),
            input: vec![0.0; capacity * STATE_DIM],
            dt: vec![0.0; capacity],
            inc: vec![0.0; capacity * STATE_DIM],
        }
    }

    /// Predicts the rows' increments and writes the world-frame next states.
    fn step(
        &mut self,
        model: &Model,
        alpha: &[f32],
        tanh: TanhForm,
        isa: Isa,
        states: &[f32],
        controls: &[f32],
        dt: f32,
        next: &mut [f32],
    ) -> Result<(), ModelError> {
        let (n, rows) = (STATE_DIM, states.len() / STATE_DIM);
        if rows > self.ws.capacity() {
            *self = Lane::new(model, rows);
        }
        self.ws.set_tanh(tanh);
        self.ws.set_isa(isa);
        for (input, s) in self.input.chunks_exact_mut(n).zip(states.chunks_exact(n)) {
            input[..3].fill(0.0);
            input[3..].copy_from_slice(&s[3..]);
        }
        self.dt[..rows].fill(dt);
        model.predict_batch(alpha, &self.input[..rows * n], controls, &self.dt[..rows], &mut self.ws, &mut self.inc[..rows * n])?;
        for ((s, d), out) in states.chunks_exact(n).zip(self.inc.chunks_exact(n)).zip(next.chunks_exact_mut(n)) {
            let (sin, cos) = s[2].sin_cos();
            out[0] = s[0] + cos * d[0] - sin * d[1];
            out[1] = s[1] + sin * d[0] + cos * d[1];
            out[2] = wrap_angle(s[2] + d[2]);
            for c in 3..n {
                out[c] = s[c] + d[c];
            }
        }
        Ok(())
    }
}

/// The helper's share of one step: pointers into the caller's slices,
/// which the caller keeps borrowed until the helper's answer is back.
#[derive(Debug)]
struct Job {
    model: Arc<Model>,
    /// The draws of alpha, rotated so that the helper's first row takes its draw.
    alpha: *const f32,
    alpha_len: usize,
    tanh: TanhForm,
    isa: Isa,
    states: *const f32,
    controls: *const f32,
    next: *mut f32,
    rows: usize,
    dt: f32,
}

// SAFETY: the pointers are only dereferenced by the helper between
// receiving the job and sending its answer, while the caller blocks in
// `FeDynamics::step` with the slices borrowed (see `Helper::run`).
unsafe impl Send for Job {}

/// A one-value mailbox that spins briefly before it parks. A step's two
/// halves finish within microseconds of each other, and the next job
/// follows a reply by the time MPPI takes to weigh one step, so a waiter
/// that went to sleep in the kernel for each (a futex wait and wake, tens
/// of microseconds on a loaded machine) lost more than a small step
/// gains; between planning iterations the waiter parks. std's channels
/// register a waker the first time a receiver blocks (two heap calls,
/// which the no-allocation test caught); a mutex and a condvar allocate
/// nothing, and `put` wakes the condvar only when the other side parked.
#[derive(Debug)]
struct Slot<T> {
    state: Mutex<SlotState<T>>,
    /// Set with the value, for the spinning waiter to see without the lock.
    full: AtomicBool,
    ready: Condvar,
}

#[derive(Debug)]
struct SlotState<T> {
    value: Option<T>,
    parked: bool,
}

/// How long a waiter spins before it parks.
const SPIN: Duration = Duration::from_micros(50);

impl<T> Slot<T> {
    fn new() -> Self {
        Slot { state: Mutex::new(SlotState { value: None, parked: false }), full: AtomicBool::new(false), ready: Condvar::new() }
    }

    fn put(&self, v: T) {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        state.value = Some(v);
        self.full.store(true, Ordering::Release);
        if state.parked {
            drop(state);
            self.ready.notify_one();
        }
    }

    fn take(&self) -> T {
        let start = Instant::now();
        'spin: while !self.full.load(Ordering::Acquire) {
            for _ in 0..64 {
                std::hint::spin_loop();
                if self.full.load(Ordering::Acquire) {
                    break 'spin;
                }
            }
            if start.elapsed() >= SPIN {
                break;
            }
        }
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        loop {
            if let Some(v) = state.value.take() {
                self.full.store(false, Ordering::Relaxed);
                state.parked = false;
                return v;
            }
            state.parked = true;
            state = self.ready.wait(state).unwrap_or_else(PoisonError::into_inner);
        }
    }
}

/// The caller and the helper take turns: one job out, one reply back.
#[derive(Debug)]
struct Mailboxes {
    /// `None` ends the helper.
    jobs: Slot<Option<Job>>,
    /// `None`: the helper panicked and is gone.
    replies: Slot<Option<Result<(), ModelError>>>,
}

#[derive(Debug)]
struct Helper {
    boxes: Arc<Mailboxes>,
    thread: Option<JoinHandle<()>>,
}

impl Helper {
    fn spawn(model: &Model, capacity: usize) -> Option<Self> {
        let boxes = Arc::new(Mailboxes { jobs: Slot::new(), replies: Slot::new() });
        let theirs = boxes.clone();
        let mut lane = Lane::new(model, capacity);
        let thread = std::thread::Builder::new()
            .name("grip-rollout".into())
            .spawn(move || {
                while let Some(job) = theirs.jobs.take() {
                    let n = STATE_DIM;
                    // SAFETY: see `Job`: the caller built these from live
                    // slices of `rows` rows and waits for this answer.
                    let (alpha, states, controls, next) = unsafe {
                        (
                            std::slice::from_raw_parts(job.alpha, job.alpha_len),
                            std::slice::from_raw_parts(job.states, job.rows * n),
                            std::slice::from_raw_parts(job.controls, job.rows * CONTROL_DIM),
                            std::slice::from_raw_parts_mut(job.next, job.rows * n),
                        )
                    };
                    let step = || lane.step(&job.model, alpha, job.tanh, job.isa, states, controls, job.dt, next);
                    match catch_unwind(AssertUnwindSafe(step)) {
                        Ok(result) => theirs.replies.put(Some(result)),
                        Err(_) => {
                            theirs.replies.put(None);
                            break;
                        }
                    }
                }
            })
            .ok()?;
        Some(Helper { boxes, thread: Some(thread) })
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.boxes.jobs.put(None);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `grip_fe::Model` with a coefficient vector, stepping world-frame states.
#[derive(Debug)]
pub struct FeDynamics {
    model: Arc<Model>,
    /// One or more draws of k coefficients, row-major; row r of a step takes draw `r % draws`.
    alpha: Vec<f32>,
    /// The draws as the helper's half sees them (rotated to its first row).
    rotated: Vec<f32>,
    tanh: TanhForm,
    isa: Isa,
    /// The model's parameter count, kept: `Architecture::num_params` allocates.
    params: usize,
    lane: Lane,
    helper: Option<Helper>,
}

impl FeDynamics {
    /// Buffers for `capacity` rows (the sample count); more rows grow them.
    /// alpha starts at zero: the average function alone, if the model has one.
    pub fn new(model: Arc<Model>, capacity: usize) -> Result<Self, ModelError> {
        Self::with_threads(model, capacity, 1)
    }

    /// As [`FeDynamics::new`], stepping on `threads` threads (1 or 2; more
    /// count as 2) when a step is large enough to gain from it.
    pub fn with_threads(model: Arc<Model>, capacity: usize, threads: usize) -> Result<Self, ModelError> {
        let a = &model.arch;
        if a.state_dim != STATE_DIM {
            return Err(ModelError::Shape { what: "model state_dim (planner state)", expected: STATE_DIM, got: a.state_dim });
        }
        if a.control_dim != CONTROL_DIM {
            return Err(ModelError::Shape { what: "model control_dim (planner control)", expected: CONTROL_DIM, got: a.control_dim });
        }
        let helper = (threads >= 2).then(|| Helper::spawn(&model, capacity.div_ceil(2))).flatten();
        Ok(FeDynamics {
            alpha: vec![0.0; a.num_basis],
            rotated: vec![0.0; a.num_basis],
            tanh: TanhForm::Training,
            isa: Isa::detect(),
            params: a.num_params(),
            lane: Lane::new(&model, capacity),
            helper,
            model,
        })
    }

    /// Threads a large step runs on.
    pub fn threads(&self) -> usize {
        1 + usize::from(self.helper.is_some())
    }

    /// The model the rollouts run (the last one `set_model` took, if any).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The coefficients rolled out: every draw, k values each (one draw after [`FeDynamics::set_alpha`]).
    pub fn alpha(&self) -> &[f32] {
        &self.alpha
    }

    /// Draws of alpha the rows cycle through.
    pub fn draws(&self) -> usize {
        self.alpha.len() / self.model.arch.num_basis.max(1)
    }

    /// Takes the estimator's coefficients (f64 on the wire), one alpha for every row.
    pub fn set_alpha(&mut self, alpha: &[f64]) -> Result<(), ModelError> {
        let k = self.model.arch.num_basis;
        if alpha.len() != k {
            return Err(ModelError::Shape { what: "alpha", expected: k, got: alpha.len() });
        }
        self.set_alpha_draws(alpha)
    }

    /// Several draws of alpha (d x k, row-major, d >= 1): row r of a step
    /// takes draw `r % d`. Refused (and the coefficients kept) when the
    /// length is not a whole number of draws or a value is not finite.
    /// A new number of draws allocates; the same number again does not.
    pub fn set_alpha_draws(&mut self, draws: &[f64]) -> Result<(), ModelError> {
        let k = self.model.arch.num_basis;
        if k == 0 || draws.is_empty() || !draws.len().is_multiple_of(k) {
            return Err(ModelError::Shape { what: "alpha draws (a whole number of k coefficients)", expected: k, got: draws.len() });
        }
        if draws.iter().any(|a| !a.is_finite()) {
            return Err(ModelError::NonFinite("alpha"));
        }
        self.alpha.clear();
        self.alpha.extend(draws.iter().map(|&a| a as f32));
        self.rotated.resize(draws.len(), 0.0);
        Ok(())
    }

    /// Drives with other weights of the same architecture from now on (the
    /// MAML baseline's adapted weights). A different architecture is refused.
    pub fn set_model(&mut self, model: Arc<Model>) -> Result<(), ModelError> {
        if model.arch != self.model.arch {
            return Err(ModelError::InvalidArchitecture("adapted weights are for another architecture than the planner's model".into()));
        }
        self.model = model;
        Ok(())
    }

    /// Multiply-adds of one step over `rows` rows (every stage of every MLP).
    fn step_macs(&self, rows: usize) -> usize {
        self.model.arch.integrator.stages() * rows * self.params
    }

    /// The tanh of the rollouts from now on: the training's (the default)
    /// or the inference-only fast form (`grip_fe::TanhForm`).
    pub fn set_tanh(&mut self, tanh: TanhForm) {
        self.tanh = tanh;
    }

    /// The instruction-set path of the rollouts from now on (the CPU's best
    /// by default); one the CPU lacks gives way to the best below it.
    pub fn set_isa(&mut self, isa: Isa) {
        self.isa = isa.or_supported();
    }

    /// The path the rollouts run on.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Hands rows `split..` to the helper, does the rest here, waits.
    fn step_split(&mut self, split: usize, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), ModelError> {
        let n = STATE_DIM;
        let (s0, s1) = states.split_at(split * n);
        let (c0, c1) = controls.split_at(split * CONTROL_DIM);
        let (n0, n1) = next.split_at_mut(split * n);
        // The helper's row 0 is row `split` of the step: start its draws there.
        let (k, draws) = (self.model.arch.num_basis.max(1), self.draws());
        if draws > 1 {
            for (d, dst) in self.rotated.chunks_exact_mut(k).enumerate() {
                let from = (split + d) % draws;
                dst.copy_from_slice(&self.alpha[from * k..(from + 1) * k]);
            }
        }
        let theirs_alpha = if draws > 1 { &self.rotated } else { &self.alpha };
        let job = Job {
            model: self.model.clone(),
            alpha: theirs_alpha.as_ptr(),
            alpha_len: theirs_alpha.len(),
            tanh: self.tanh,
            isa: self.isa,
            states: s1.as_ptr(),
            controls: c1.as_ptr(),
            next: n1.as_mut_ptr(),
            rows: s1.len() / n,
            dt,
        };
        let sent = self.helper.as_ref().map(|h| h.boxes.jobs.put(Some(job))).is_some();
        let mine = self.lane.step(&self.model, &self.alpha, self.tanh, self.isa, s0, c0, dt, n0);
        // The helper's half is borrowed until its answer arrives: wait for it whatever happened here.
        let theirs = if sent { self.helper.as_ref().and_then(|h| h.boxes.replies.take()) } else { None };
        match theirs {
            Some(result) => mine.and(result),
            None => {
                // The helper is gone (it panicked): do its half here, and go on with one thread.
                self.helper = None;
                mine?;
                self.lane.step(&self.model, theirs_alpha, self.tanh, self.isa, s1, c1, dt, n1)
            }
        }
    }
}

/// About half of `rows`, rounded up to whole vectors of `lanes` rows: in
/// 16 lanes 3000 rows as 1504 + 1496 fill 188 vectors where 1500 + 1500
/// fill 190.
fn lane_split(rows: usize, lanes: usize) -> usize {
    (rows / 2).next_multiple_of(lanes).min(rows - 1)
}

fn wrap_angle(a: f32) -> f32 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl BatchDynamics for FeDynamics {
    type Error = ModelError;

    fn state_dim(&self) -> usize {
        STATE_DIM
    }

    fn control_dim(&self) -> usize {
        CONTROL_DIM
    }

    fn step(&mut self, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), ModelError> {
        let (n, rows) = (STATE_DIM, states.len() / STATE_DIM);
        for (what, got, expected) in
            [("states", states.len(), rows * n), ("controls", controls.len(), rows * CONTROL_DIM), ("next", next.len(), rows * n)]
        {
            if got != expected {
                return Err(ModelError::Shape { what, expected, got });
            }
        }
        // Each half at least a whole vector of the path, and enough work to pay for the hand-over.
        let lanes = self.isa.lanes();
        if self.helper.is_some() && rows >= 2 * lanes && self.step_macs(rows) >= PARALLEL_MIN_MACS {
            return self.step_split(lane_split(rows, lanes), states, controls, dt, next);
        }
        self.lane.step(&self.model, &self.alpha, self.tanh, self.isa, states, controls, dt, next)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_fe::Architecture;

    /// A linear model (no hidden layer) whose RK4 step is exact, since the
    /// ODE is nilpotent: average g_0 = [vx, vy + yaw, wz, u_lin, -0.5, u_ang];
    /// basis 1 adds 1 to dx/dt, basis 2 is zero.
    fn linear_model() -> Model {
        let arch = Architecture::function_encoder(6, 2, 2, &[]);
        let mut model = Model::zeros(arch).unwrap();
        let avg = &mut model.average.as_mut().unwrap().layers[0];
        // weight[input * outputs + output]; inputs [x, y, yaw, vx, vy, wz, u_lin, u_ang].
        for (input, output) in [(3, 0), (4, 1), (2, 1), (5, 2), (6, 3), (7, 5)] {
            avg.weight[input * 6 + output] = 1.0;
        }
        avg.bias[4] = -0.5;
        model.bases[0].layers[0].bias[0] = 1.0;
        model
    }

    #[test]
    fn step_matches_a_hand_computation() {
        let mut dynamics = FeDynamics::new(Arc::new(linear_model()), 1).unwrap();
        dynamics.set_alpha(&[0.5, 3.0]).unwrap();
        let states = [1.0, 2.0, 0.7, 0.8, 0.1, 0.3, -4.0, 5.0, -3.0, -0.2, 0.0, -0.6];
        let controls = [1.2, 0.5, -0.4, -1.0];
        let dt = 0.1f32;
        let mut next = [0.0; 12];
        // Two rows into a one-row workspace: it grows.
        dynamics.step(&states, &controls, dt, &mut next).unwrap();
        for r in 0..2 {
            let s = &states[r * 6..r * 6 + 6];
            let (ul, ua) = (controls[r * 2], controls[r * 2 + 1]);
            let (vx, vy, wz) = (s[3], s[4], s[5]);
            // Body frame, from a zero pose: y picks up the yaw turned within the step only.
            let dx = vx * dt + ul * dt * dt / 2.0 + 0.5 * dt;
            let dy = vy * dt - 0.25 * dt * dt + wz * dt * dt / 2.0 + ua * dt * dt * dt / 6.0;
            let dyaw = wz * dt + ua * dt * dt / 2.0;
            let (sin, cos) = s[2].sin_cos();
            let want = [
                s[0] + cos * dx - sin * dy,
                s[1] + sin * dx + cos * dy,
                wrap_angle(s[2] + dyaw),
                vx + ul * dt,
                vy - 0.5 * dt,
                wz + ua * dt,
            ];
            for c in 0..6 {
                assert!((next[r * 6 + c] - want[c]).abs() < 1e-5, "row {r} col {c}: {} vs {}", next[r * 6 + c], want[c]);
            }
        }
    }

    #[test]
    fn bad_shapes_and_alpha_are_refused() {
        let mut dynamics = FeDynamics::new(Arc::new(linear_model()), 4).unwrap();
        assert!(dynamics.set_alpha(&[1.0]).is_err());
        assert!(dynamics.set_alpha(&[1.0, f64::NAN]).is_err());
        assert_eq!(dynamics.alpha(), &[0.0, 0.0]);
        let mut next = [0.0; 6];
        assert!(dynamics.step(&[0.0; 6], &[0.0; 3], 0.1, &mut next).is_err());
        assert!(dynamics.step(&[0.0; 6], &[0.0; 2], 0.1, &mut [0.0; 5]).is_err());
        let mut wider = linear_model().arch;
        wider.num_basis = 3;
        assert!(dynamics.set_model(Arc::new(Model::zeros(wider).unwrap())).is_err());
        let mut arch = linear_model().arch;
        arch.state_dim = 4;
        assert!(FeDynamics::new(Arc::new(Model::zeros(arch).unwrap()), 4).is_err());
    }

    #[test]
    fn new_weights_of_the_same_architecture_take_effect() {
        let mut dynamics = FeDynamics::new(Arc::new(linear_model()), 1).unwrap();
        dynamics.set_alpha(&[1.0, 1.0]).unwrap();
        let states = [1.0, 2.0, 0.7, 0.8, 0.1, 0.3];
        let mut next = [0.0; 6];
        dynamics.step(&states, &[1.0, 0.5], 0.1, &mut next).unwrap();
        assert_ne!(next, states);
        // All-zero weights predict no change at all.
        dynamics.set_model(Arc::new(Model::zeros(linear_model().arch).unwrap())).unwrap();
        dynamics.step(&states, &[1.0, 0.5], 0.1, &mut next).unwrap();
        assert!(next.iter().zip(&states).all(|(a, b)| (a - b).abs() < 1e-6), "{next:?}");
    }

    #[test]
    fn two_threads_step_as_one_does() {
        let arch = Architecture::function_encoder(6, 2, 8, &[64, 64]);
        let model = Arc::new(Model::seeded_uniform(arch, 4).unwrap());
        let rows = 301;
        let states: Vec<f32> = (0..rows * 6).map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0).collect();
        let controls: Vec<f32> = (0..rows * 2).map(|i| ((i * 13 % 29) as f32 / 14.0) - 1.0).collect();
        for isa in Isa::available() {
            two_threads_step_as_one_does_on(isa, model.clone(), &states, &controls);
        }
    }

    fn two_threads_step_as_one_does_on(isa: Isa, model: Arc<Model>, states: &[f32], controls: &[f32]) {
        let rows = states.len() / 6;
        let mut one = FeDynamics::new(model.clone(), 16).unwrap();
        let mut two = FeDynamics::with_threads(model, 16, 2).unwrap();
        assert_eq!((one.threads(), two.threads()), (1, 2));
        one.set_isa(isa);
        two.set_isa(isa);
        assert_eq!((one.isa(), two.isa()), (isa, isa));
        assert!(two.step_macs(rows) >= PARALLEL_MIN_MACS, "the test must take the two-thread path");
        for d in [&mut one, &mut two] {
            d.set_alpha(&[0.3, -0.2, 0.1, 0.5, -0.4, 0.2, 0.0, 0.7]).unwrap();
        }
        let (mut a, mut b) = (vec![0.0; rows * 6], vec![0.0; rows * 6]);
        // Twice: the second step reuses the grown buffers on both threads.
        for _ in 0..2 {
            one.step(states, controls, 0.1, &mut a).unwrap();
            two.step(states, controls, 0.1, &mut b).unwrap();
            for (i, (x, y)) in a.iter().zip(&b).enumerate() {
                assert!((x - y).abs() <= 1e-6 * (1.0 + x.abs()), "{isa} [{i}]: {x} vs {y}");
            }
        }
        // The fast tanh reaches the helper's half too: the two still agree,
        // and both moved, by little.
        let training = a.clone();
        for d in [&mut one, &mut two] {
            d.set_tanh(TanhForm::Fast);
        }
        one.step(states, controls, 0.1, &mut a).unwrap();
        two.step(states, controls, 0.1, &mut b).unwrap();
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-6 * (1.0 + x.abs())));
        let moved = a.iter().zip(&training).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(moved <= 1e-4, "{isa}: {moved}");
        assert!(moved > 0.0, "{isa}: the fast tanh was not evaluated");
        // Bad input is refused before any thread sees it.
        assert!(two.step(states, &controls[1..], 0.1, &mut b).is_err());
        assert_eq!(two.threads(), 2);
        // Three draws of alpha: the helper's half starts at a row that is
        // not draw 0, and each row still takes draw r % 3.
        let draws: Vec<f64> = (0..24).map(|i| 0.1 * (i % 7) as f64 - 0.3).collect();
        for d in [&mut one, &mut two] {
            d.set_tanh(TanhForm::Training);
            d.set_alpha_draws(&draws).unwrap();
            assert_eq!(d.draws(), 3);
        }
        one.step(states, controls, 0.1, &mut a).unwrap();
        two.step(states, controls, 0.1, &mut b).unwrap();
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-6 * (1.0 + x.abs())), "{isa}: draws split over two threads");
        for draw in 0..3 {
            one.set_alpha(&draws[draw * 8..(draw + 1) * 8]).unwrap();
            one.step(states, controls, 0.1, &mut b).unwrap();
            for r in (draw..rows).step_by(3) {
                for c in 0..6 {
                    let (x, y) = (a[r * 6 + c], b[r * 6 + c]);
                    assert!((x - y).abs() <= 1e-6 * (1.0 + x.abs()), "{isa}: row {r} is draw {draw}: {x} vs {y}");
                }
            }
        }
        // Not a whole number of draws, or not finite: refused, the draws kept.
        assert!(two.set_alpha_draws(&draws[..23]).is_err());
        assert!(two.set_alpha_draws(&[f64::NAN; 8]).is_err());
        assert_eq!(two.draws(), 3);
    }

    #[test]
    fn the_two_threads_split_at_whole_vectors() {
        for (rows, split) in [(3000, 1504), (256, 128), (100, 64), (17, 16), (2, 1), (33, 16)] {
            assert_eq!(lane_split(rows, 16), split, "{rows} rows in 16 lanes");
        }
        for (rows, split) in [(3000, 1504), (100, 56), (24, 16), (17, 8), (16, 8)] {
            assert_eq!(lane_split(rows, 8), split, "{rows} rows in 8 lanes");
        }
    }

    #[test]
    fn angles_wrap_into_minus_pi_pi() {
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-5);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-5);
        assert!((wrap_angle(0.3) - 0.3).abs() < 1e-6);
    }
}
