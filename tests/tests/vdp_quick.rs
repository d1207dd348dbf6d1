//! The headline result, end to end: `grip eval vdp --quick` on one seed
//! trains FE, NODE and MAML from scratch, streams the switching trajectory
//! and must show what the seed paper shows. Writes real files (summary,
//! CSV, PNG, checkpoints) into a temporary folder and checks them too.
#![allow(clippy::unwrap_used)]

use grip_eval::online::Method;
use grip_eval::vdp::report;
use grip_eval::vdp::{self, VdpOptions};
use grip_fe::Checkpoint;

#[test]
fn quick_van_der_pol_reproduces_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let opts = VdpOptions::new(true, dir.path().to_path_buf());
    let widest = vdp::sizes(opts.quick, 0).0.hidden.into_iter().max().unwrap();
    // SAFETY: the only test of its binary: no other thread reads the environment.
    unsafe { grip_train::tune_process(widest) };
    let results = vdp::run(&opts, &mut |_| {}).unwrap();
    report::write_all(&opts, &results).unwrap();
    let summary = report::summarize(&opts, &results);

    let fe = &results[0].methods[Method::FeRls];
    for seg in &fe.segments {
        let reach = seg.samples_to_oracle;
        assert!(reach.is_some_and(|t| t <= report::ADAPT_BUDGET), "FE-RLS on mu = {} reached the oracle after {reach:?} samples", seg.mu);
    }
    assert!(summary.checks.fe_rls_reaches_oracle);
    assert!(summary.checks.fe_rls_beats_node_out_of_range, "FE-RLS / NODE MSE out of range: {}", summary.checks.worst_out_of_range_ratio);

    // The files a user opens.
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["checks"]["fe_rls_reaches_oracle"], true);
    let csv = std::fs::read_to_string(dir.path().join("error_over_time.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + opts.mus.len() * opts.segment_steps);
    let png = std::fs::read(dir.path().join("error_over_time.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);

    // Saved models load, and reusing them reproduces the stream exactly.
    let fe_ckpt = Checkpoint::load(&dir.path().join("models/seed-0/fe")).unwrap();
    assert_eq!(fe_ckpt.id().as_str(), results[0].fe_model_id);
    let mut again = opts.clone();
    again.models = Some(dir.path().join("models"));
    again.out = dir.path().join("again");
    let rerun = vdp::run(&again, &mut |_| {}).unwrap();
    assert_eq!(rerun[0].errors, results[0].errors);
}
