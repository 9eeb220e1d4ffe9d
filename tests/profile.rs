//! `bgn bench --profile` on the GPU: per-kernel device times from timestamp queries.
//!
//! Under `CI=true` a missing adapter, or an adapter without `TIMESTAMP_QUERY`, fails this
//! test (a profile that cannot be measured must not pass silently); outside CI it prints
//! a loud skip, as `tests/gpu.rs` does.

use bgn_ensemble::backend::gpu::GpuContext;
use bgn_ensemble::model::flow::Flow;
use bgn_ensemble::run::bench::{self, BenchConfig};
use bgn_ensemble::{Backend, Precision};

/// Whether the GPU and its timestamps are there (panics in CI when not).
fn timestamps_available() -> bool {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    match GpuContext::shared() {
        Ok(ctx) if ctx.has_timestamps => {
            eprintln!("adapter: {}", ctx.adapter_name());
            true
        }
        Ok(ctx) => {
            assert!(
                !ci,
                "CI: adapter {} has no TIMESTAMP_QUERY",
                ctx.adapter_name()
            );
            eprintln!(
                "\n*** SKIPPED: adapter {} has no TIMESTAMP_QUERY ***\n",
                ctx.adapter_name()
            );
            false
        }
        Err(e) => {
            assert!(!ci, "CI: no GPU adapter: {e}");
            eprintln!("\n*** SKIPPED: no GPU adapter: {e} ***\n");
            false
        }
    }
}

/// A tiny profiled bench: every GPU record has a `step` profile with positive, finite
/// times, one timed dispatch per step, and in every repeat the summed device time of the
/// kernels is at most the wall time of that repeat (the kernels run inside the repeat's
/// `advance`, which waits for the device before the repeat ends: a physical bound).
#[test]
fn profiled_bench_times_each_kernel_within_the_wall_time() {
    if !timestamps_available() {
        return;
    }
    let cfg = BenchConfig {
        backends: vec![Backend::Gpu],
        precisions: vec![Precision::F32],
        curves: vec![3, 40],
        nodes: vec![16],
        repeat_s: 0.01,
        repeats: 3,
        profile: true,
        flows: vec![Flow::Mcf],
        ..BenchConfig::quick()
    };
    let report = bench::run(&cfg, &mut |row| eprintln!("{}", bench::table_row(&row)));
    assert!(
        report.profile_unavailable.is_none(),
        "{:?}",
        report.profile_unavailable
    );
    assert!(report.skipped.is_empty(), "skipped: {:?}", report.skipped);
    assert_eq!(report.records.len(), 2);
    for r in &report.records {
        let what = format!("B = {} J = {}", r.curves, r.nodes);
        let profile = r
            .profile
            .as_ref()
            .unwrap_or_else(|| panic!("{what}: no profile"));
        let names: Vec<&str> = profile.iter().map(|k| k.kernel.as_str()).collect();
        assert_eq!(names, ["step"], "{what}: the fused sequence is one kernel");
        for k in profile {
            assert!(
                k.ns_per_node_step.is_finite() && k.ns_per_node_step > 0.0,
                "{what} {}: {} ns/node-step",
                k.kernel,
                k.ns_per_node_step
            );
            assert!(
                k.fraction_of_wall.is_finite() && k.fraction_of_wall > 0.0,
                "{what} {}: fraction {}",
                k.kernel,
                k.fraction_of_wall
            );
            assert_eq!(k.repeat_s.len(), r.repeat_s.len(), "{what}");
            assert!(
                k.repeat_s.iter().all(|s| s.is_finite() && *s > 0.0),
                "{what} {}: {:?}",
                k.kernel,
                k.repeat_s
            );
            assert_eq!(
                k.dispatches,
                r.steps_per_repeat * r.repeat_s.len() as u64,
                "{what}: one timed dispatch per step"
            );
        }
        for (i, wall) in r.repeat_s.iter().enumerate() {
            let device: f64 = profile.iter().map(|k| k.repeat_s[i]).sum();
            assert!(
                device <= *wall,
                "{what} repeat {i}: {device} s on the device > {wall} s wall"
            );
        }
    }
    // The JSON carries the profile as extra fields of the record.
    let json = serde_json::to_value(&report).expect("report serialises");
    let p = &json["records"][0]["profile"][0];
    for field in [
        "kernel",
        "ns_per_node_step",
        "fraction_of_wall",
        "dispatches",
    ] {
        assert!(!p[field].is_null(), "JSON profile lacks {field}: {p}");
    }
}

/// Without `profile` nothing is timed and the records carry no profile.
#[test]
fn unprofiled_bench_has_no_profile() {
    if !timestamps_available() {
        return;
    }
    let cfg = BenchConfig {
        backends: vec![Backend::Gpu],
        precisions: vec![Precision::F32],
        curves: vec![3],
        nodes: vec![16],
        repeat_s: 0.005,
        repeats: 2,
        flows: vec![Flow::Mcf],
        ..BenchConfig::quick()
    };
    let report = bench::run(&cfg, &mut |_| {});
    assert_eq!(report.records.len(), 1, "skipped: {:?}", report.skipped);
    assert!(report.records[0].profile.is_none());
    let json = serde_json::to_value(&report).expect("report serialises");
    assert!(json["records"][0].get("profile").is_none());
}
