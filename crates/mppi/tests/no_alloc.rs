//! After its first call, `Mppi::plan` must not touch the heap: a counting
//! global allocator (counting only on this test's thread) watches 50
//! closed-loop iterations, including rollouts that go non-finite.
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::convert::Infallible;

use grip_mppi::examples::{Disc, ReachAvoid, Unicycle};
use grip_mppi::{BatchDynamics, Mppi, MppiConfig};

struct Counting;

thread_local! {
    static ACTIVE: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    // try_with: the thread-locals may be gone while a thread shuts down.
    let _ = ACTIVE.try_with(|a| {
        if a.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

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
    let config = MppiConfig {
        samples: 128,
        horizon: 25,
        dt: 0.1,
        lambda: 0.1,
        noise_sigma: vec![0.5, 1.0],
        control_min: vec![-1.0, -2.0],
        control_max: vec![1.5, 2.0],
        smoothing: true,
        seed: 0,
    };
    let mut cost = ReachAvoid::new([4.0, 1.0]);
    cost.obstacles.push(Disc { center: [2.0, 0.5], radius: 0.5 });
    let mut mppi = Mppi::new(config, 2).unwrap();
    let mut x = [0.0f32; 3];
    let mut command = [0.0f32; 2];
    command.copy_from_slice(mppi.plan(&x, &mut Fragile, &cost).unwrap().command);

    let mut partial = 0;
    let before = COUNT.with(Cell::get);
    ACTIVE.with(|a| a.set(true));
    for _ in 0..50 {
        let mut next = [0.0f32; 3];
        Unicycle.step(&x, &command, 0.1, &mut next).unwrap();
        x = next;
        let plan = mppi.plan(&x, &mut Fragile, &cost).map_err(|e| e.to_string()).unwrap();
        partial += usize::from(plan.finite_samples < 128);
        command.copy_from_slice(plan.command);
    }
    ACTIVE.with(|a| a.set(false));
    let allocations = COUNT.with(Cell::get) - before;
    assert_eq!(allocations, 0, "plan allocated {allocations} times in 50 calls");
    assert!(partial >= 3, "only {partial} iterations had non-finite rollouts");
}
