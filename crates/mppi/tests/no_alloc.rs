//! After its first call, `Mppi::plan` must not touch the heap: a counting
//! global allocator (counting only on this test's thread) watches 50
//! closed-loop iterations, including rollouts that go non-finite.
#![allow(clippy::unwrap_used)]

use std::convert::Infallible;

use grip_mppi::examples::{unicycle_config, Disc, ReachAvoid, Unicycle};
use grip_mppi::{BatchDynamics, Mppi};

use grip_testkit::counting_alloc::{allocations_in, Counting};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The unicycle, with NaN states south of y = -0.1 (off the way to the goal).
struct Fragile;

impl BatchDynamics for Fragile {
    type Error = Infallible;
    fn state_dim(&self) -> usize {
        3
    }
    fn control_dim(&self) -> usize {
        2
    }
    fn step(&mut self, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), Infallible> {
        Unicycle.step(states, controls, dt, next)?;
        for x in next.chunks_exact_mut(3) {
            if x[1] < -0.1 {
                x[1] = f32::NAN;
            }
        }
        Ok(())
    }
}

#[test]
fn plan_does_not_allocate_after_the_first_call() {
    let config = unicycle_config(128, 25);
    let mut cost = ReachAvoid::new([4.0, 1.0]);
    cost.obstacles.push(Disc { center: [2.0, 0.5], radius: 0.5 });
    let mut mppi = Mppi::new(config, 2).unwrap();
    let mut x = [0.0f32; 3];
    let mut command = [0.0f32; 2];
    command.copy_from_slice(mppi.plan(&x, &mut Fragile, &cost).unwrap().command);

    let (partial, allocations) = allocations_in(|| {
        let mut partial = 0;
        for _ in 0..50 {
            let mut next = [0.0f32; 3];
            Unicycle.step(&x, &command, 0.1, &mut next).unwrap();
            x = next;
            let plan = mppi.plan(&x, &mut Fragile, &cost).map_err(|e| e.to_string()).unwrap();
            partial += usize::from(plan.finite_samples < 128);
            command.copy_from_slice(plan.command);
        }
        partial
    });
    assert_eq!(allocations, 0, "plan allocated {allocations} times in 50 calls");
    assert!(partial >= 3, "only {partial} iterations had non-finite rollouts");
}
