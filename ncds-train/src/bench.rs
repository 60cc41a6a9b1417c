//! `ncds-train bench`: batch-1 timings of the deployed f32 path and the f64 path.

use crate::deployed;
use anyhow::Result;
use std::hint::black_box;
use std::time::Instant;

/// Median and 90th percentile (ns) of one call of `f`, timed in batches of
/// 20 after a warm-up of a tenth of `reps`.
pub fn time_ns(mut f: impl FnMut(), reps: usize) -> (f64, f64) {
    // Warm up, then time batches of calls so the clock's resolution does not matter.
    for _ in 0..reps / 10 + 1 {
        f();
    }
    let inner = 20;
    let mut samples: Vec<f64> = (0..reps / inner + 1)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..inner {
                f();
            }
            t.elapsed().as_nanos() as f64 / inner as f64
        })
        .collect();
    samples.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.9))
}

/// The state the benchmarks evaluate at: 30 % of the way from the target
/// to the upper bounds.
pub fn bench_state(m: &deployed::Deployed) -> Vec<f32> {
    let h = m.header();
    h.shift
        .iter()
        .zip(h.bounds_hi.iter())
        .map(|(s, b)| s + 0.3 * (b - s))
        .collect()
}

/// Median and 90th percentile (ns) of one deployed `f(x)` at
/// [`bench_state`], over `reps` calls.
pub fn velocity_ns(m: &deployed::Deployed, reps: usize) -> (f64, f64) {
    let x = bench_state(m);
    time_ns(
        || {
            black_box(m.velocity(black_box(&x)));
        },
        reps,
    )
}

/// Runs the benchmark and prints (and optionally writes) the figures.
pub fn run(model: &std::path::Path, json: Option<&std::path::Path>) -> Result<()> {
    let m = deployed::load(model)?;
    let h = m.header().clone();
    let x = bench_state(&m);
    let xd: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let (f_med, f_p90) = velocity_ns(&m, 20_000);
    let (j_med, j_p90) = time_ns(
        || {
            black_box(m.jacobian(black_box(&x)));
        },
        5_000,
    );
    let (f64_med, _) = time_ns(
        || {
            black_box(m.velocity_f64(black_box(&xd)));
        },
        5_000,
    );
    let out = serde_json::json!({
        "model": model.display().to_string(),
        "kind": h.kind.name(), "dim": h.dim, "hidden": h.hidden, "quadrature": h.quadrature,
        "flow_layers": h.flow.map(|f| f.layers), "flow_hidden": h.flow.map(|f| f.hidden),
        "f_ns_median": f_med, "f_ns_p90": f_p90,
        "jacobian_ns_median": j_med, "jacobian_ns_p90": j_p90,
        "f64_ns_median": f64_med,
    });
    println!(
        "f(x)      f32 no_std: median {:.0} ns, p90 {:.0} ns",
        f_med, f_p90
    );
    println!(
        "jacobian  f32 no_std: median {:.0} ns, p90 {:.0} ns",
        j_med, j_p90
    );
    println!("f(x)      f64 path:   median {:.0} ns", f64_med);
    if let Some(p) = json {
        ncds_output::write_atomic(p, serde_json::to_string_pretty(&out)?.as_bytes())?;
    }
    Ok(())
}
