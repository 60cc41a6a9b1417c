//! Shared fixtures: small random (untrained) models of every kind.
#![allow(dead_code)]

use ncds_embedded::blob::{Coupling, FieldKind, ModelKind};
use ncds_embedded::Activation;
use ncds_train::net::Net;
use ncds_train::spec::ModelSpec;
use ncds_train::train::Trained;
use rand::{Rng, SeedableRng};

/// A small spec of `kind` in dimension `dim`.
pub fn spec(kind: ModelKind, dim: usize) -> ModelSpec {
    ModelSpec {
        kind,
        dim,
        hidden: 12,
        activation: Activation::Tanh,
        field: FieldKind::Network,
        eps: 0.5,
        skew: false,
        unconstrained: false,
        quadrature: 8,
        flow_layers: 4,
        flow_hidden: 8,
        max_log_scale: 1.0,
        coupling: Coupling::Affine,
        latent: None,
    }
}

/// `spec` with spline couplings of `bins` bins on `[−bound, bound]`.
pub fn with_splines(spec: ModelSpec, bins: u8, bound: f32) -> ModelSpec {
    ModelSpec {
        coupling: Coupling::Spline { bins, bound },
        ..spec
    }
}

/// A small default-kind spec in dimension `dim` with the latent option:
/// the field on `latent` coordinates, the rest decaying at `decay`.
pub fn latent_spec(dim: usize, latent: usize, decay: f32) -> ModelSpec {
    ModelSpec {
        latent: Some(ncds_embedded::blob::LatentSpec {
            dim: latent as u16,
            decay,
        }),
        ..spec(ModelKind::Metric, dim)
    }
}

/// A model with random parameters (flow perturbed away from the identity),
/// normalization scale 50 around the target `(10, -20, …)`.
pub fn random_model(spec: &ModelSpec, seed: u64) -> Trained {
    let mut h = spec.header();
    h.scale = 50.0;
    h.shift = (0..spec.dim)
        .map(|k| if k == 0 { 10.0 } else { -20.0 })
        .collect();
    h.bounds_lo = (0..spec.dim).map(|_| -200.0).collect();
    h.bounds_hi = (0..spec.dim).map(|_| 200.0).collect();
    let net = Net::new(h);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut p = net.init(&mut rng);
    for x in p.iter_mut() {
        *x += rng.gen_range(-0.2..0.2);
        // Round to f32 so the f64 and f32 paths see the same weights.
        *x = *x as f32 as f64;
    }
    Trained {
        net,
        params: p,
        seconds: 0.0,
        manifold_data: None,
    }
}

/// Random physical points in `[-100, 100]^D`.
pub fn points(dim: usize, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..dim).map(|_| rng.gen_range(-100.0..100.0)).collect())
        .collect()
}

/// `ncds-train eval MODEL --csv CSV --json JSON`, which must succeed: the
/// table it prints and the JSON report it writes.
pub fn eval_csv(
    model: &std::path::Path,
    csv: &std::path::Path,
    json: &std::path::Path,
) -> (String, serde_json::Value) {
    let o = bin()
        .arg("eval")
        .arg(model)
        .arg("--csv")
        .arg(csv)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        read_json(json),
    )
}

/// The JSON document at `path` (e.g. `eval --json`'s report); panics
/// naming the file when it is missing or not JSON.
pub fn read_json(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `ncds-train` binary under test.
pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_ncds-train"))
}

/// Runs `c`, which must succeed: its stdout.
pub fn run_ok(c: &mut std::process::Command) -> String {
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs `c`, which must succeed: its stderr (warnings, progress).
pub fn run_ok_stderr(c: &mut std::process::Command) -> String {
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `c`, which must fail: its stderr.
pub fn run_err(c: &mut std::process::Command) -> String {
    let o = c.output().unwrap();
    assert!(!o.status.success(), "unexpected success");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `ncds-train rollout MODEL --starts STARTS FLAGS… -o OUT`, to run.
pub fn rollout_cmd(
    model: &std::path::Path,
    starts: &std::path::Path,
    flags: &[&str],
    out: &std::path::Path,
) -> std::process::Command {
    let mut c = bin();
    c.arg("rollout")
        .arg(model)
        .arg("--starts")
        .arg(starts)
        .args(flags)
        .arg("-o")
        .arg(out);
    c
}

/// [`rollout_cmd`], which must succeed: the CSV it wrote.
pub fn rollout_csv(
    model: &std::path::Path,
    starts: &std::path::Path,
    flags: &[&str],
    out: &std::path::Path,
) -> String {
    run_ok(&mut rollout_cmd(model, starts, flags, out));
    std::fs::read_to_string(out).unwrap()
}

/// `ncds-train train --csv CSV -o OUT`, for more arguments.
pub fn train_csv(csv: &std::path::Path, out: &std::path::Path) -> std::process::Command {
    let mut c = bin();
    c.args(["train", "--csv"]).arg(csv).arg("-o").arg(out);
    c
}

/// `ncds-train SUBCOMMAND MODEL DATA… --obstacles OBSTACLES`, for more
/// arguments (`DATA` the demonstrations' flags, e.g. `--lasa Sshape`).
pub fn with_obstacles(
    subcommand: &str,
    model: &std::path::Path,
    data: &[&str],
    obstacles: &std::path::Path,
) -> std::process::Command {
    let mut c = bin();
    c.arg(subcommand)
        .arg(model)
        .args(data)
        .arg("--obstacles")
        .arg(obstacles);
    c
}

/// `blob` with every weight times `factor`: still a valid blob (finite
/// weights), whose f32 arithmetic overflows for a large factor.
pub fn scaled_weights(blob: &[u8], factor: f32) -> Vec<u8> {
    use ncds_embedded::blob::{encode, AlignedBytes, Blob};
    let a = AlignedBytes::new(blob);
    let b = Blob::parse(a.as_bytes()).unwrap();
    let weights: Vec<f32> = b.weights.iter().map(|w| w * factor).collect();
    encode(b.header.clone(), &weights).unwrap()
}
