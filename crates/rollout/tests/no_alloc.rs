//! MPPI over the function encoder allocates nothing after its first
//! iteration, with the lanes kernel on one thread and with the rollouts
//! split over two (the helper's buffers are its own; this thread's heap
//! calls are counted), on every instruction-set path the machine runs:
//! an AVX-512 machine tests the AVX2 and portable paths too.
#![allow(clippy::unwrap_used)]

use grip_fe::{Architecture, Integrator, Isa, Model};
use grip_mppi::examples::{benchmark_config, QuadraticGoal};
use grip_mppi::{Mppi, MppiConfig};
use grip_rollout::FeDynamics;
use std::sync::Arc;

use grip_testkit::counting_alloc::{allocations_in, Counting};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn an_mppi_iteration_over_the_model_does_not_allocate() {
    let paths: Vec<Isa> = Isa::available().collect();
    // Says which paths this machine tested (nextest shows it on failure, --no-capture always).
    println!("paths: {paths:?} (best: {})", Isa::detect());
    assert_eq!(paths.last(), Some(&Isa::Portable));
    for isa in paths {
        an_mppi_iteration_does_not_allocate_on(isa);
    }
}

fn an_mppi_iteration_does_not_allocate_on(isa: Isa) {
    // The last: the shared-trunk Euler basis, whose heads the lanes kernel
    // folds into one per call (in per-thread scratch).
    // Draws: MPPI over the coefficients' uncertainty, every sequence under
    // 5 (each row its own alpha; split over two threads, the helper's draws rotated).
    let (rk4, euler) = (Integrator::Rk4, Integrator::Euler);
    for (width, samples, threads, integrator, shared_trunk, draws) in [
        (16, 100, 1, rk4, false, 1),
        (16, 100, 2, rk4, false, 1),
        (64, 256, 2, rk4, false, 1),
        (64, 256, 2, euler, true, 1),
        (16, 100, 1, rk4, false, 5),
        (64, 100, 2, rk4, false, 5),
    ] {
        let arch = Architecture { integrator, shared_trunk, ..Architecture::function_encoder(6, 2, 3, &[width, width]) };
        let model = Arc::new(Model::seeded_uniform(arch, 1).unwrap());
        let mut dynamics = FeDynamics::with_threads(model, samples * draws, threads).unwrap();
        assert_eq!(dynamics.threads(), threads);
        dynamics.set_isa(isa);
        assert_eq!(dynamics.isa(), isa);
        let alpha: Vec<f64> = (0..3 * draws).map(|i| [0.2, -0.1, 0.3][i % 3] + 0.05 * (i / 3) as f64).collect();
        dynamics.set_alpha_draws(&alpha).unwrap();
        let mut mppi = Mppi::new(MppiConfig { seed: 3, draws, ..benchmark_config(samples, 20) }, 2).unwrap();
        let cost = QuadraticGoal { goal: [3.0, 1.0] };
        let x0 = [0.0f32, 0.0, 0.0, 0.5, 0.0, 0.0];
        assert!(mppi.plan(&x0, &mut dynamics, &cost).unwrap().cost.is_finite());
        let mut costs = [f32::NAN; 20];
        let mut failures = 0;
        let ((), allocations) = allocations_in(|| {
            for c in costs.iter_mut() {
                match mppi.plan(&x0, &mut dynamics, &cost) {
                    Ok(plan) => *c = plan.cost,
                    Err(_) => failures += 1,
                }
            }
        });
        assert_eq!(
            allocations, 0,
            "{isa}, width {width}, {threads} thread(s), {integrator:?}, {draws} draws: {allocations} heap calls in 20 iterations"
        );
        assert_eq!(failures, 0);
        assert!(costs.iter().all(|c| c.is_finite()), "{costs:?}");
    }
}
