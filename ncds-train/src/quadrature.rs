//! The quadrature study: the same weights evaluated with Q = 4 … 32
//! Gauss–Legendre nodes. Measures how far the deployed Q-node sum is from
//! the integral the paper writes (approximated by the f64 path at Q = 32),
//! and what Q does to the rollouts (DTWD). Each Q is a different field with
//! the same weights; the convergence proofs hold for every Q (positive
//! weights), so only accuracy changes.

use anyhow::Result;
use ncds_embedded::blob::{encode, Blob};
use serde::Serialize;

use crate::data::{dist, Dataset};
use crate::deployed::{load_bytes, rollout, Deployed};
use crate::eval::{dtwd, sample_box};

/// Node counts studied.
pub const NODES: [u8; 7] = [4, 6, 8, 12, 16, 24, 32];

/// One row of the study.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Nodes.
    pub q: u8,
    /// Largest `|f_Q(x) − f_ref(x)|` over the sample points (physical units/s),
    /// `f_Q` on the deployed f32 path.
    pub err_max: f64,
    /// Mean of the same.
    pub err_mean: f64,
    /// `err_max` relative to the largest `|f_ref|` on the points.
    pub err_rel: f64,
    /// Per-point-mean DTWD of rollouts from the demo starts (mm).
    pub dtwd_point_mean: f64,
}

fn with_nodes(bytes: &[u8], q: u8) -> Result<Deployed> {
    let mut header = Blob::parse_header(bytes)?;
    let weights = Blob::parse(bytes)?.weights.to_vec();
    header.quadrature = q;
    let blob = encode(header, &weights)?;
    load_bytes(&blob, &format!("Q = {q}"))
}

/// Runs the study on a blob and its (preprocessed) demonstrations. Points:
/// every 10th demo sample and 400 uniform samples of the 50 % margin box.
pub fn study(bytes: &[u8], ds: &Dataset) -> Result<Vec<Row>> {
    let kind = ncds_embedded::blob::Blob::parse_header(bytes)?.kind;
    if kind == ncds_embedded::blob::ModelKind::Seds {
        anyhow::bail!("a seds model has no quadrature (its field is a Gaussian mixture)");
    }
    let (lo, hi) = ds.margin_box(0.5);
    let mut pts: Vec<Vec<f64>> = ds
        .demos
        .iter()
        .flat_map(|d| d.x.iter().step_by(10).cloned())
        .collect();
    pts.extend(sample_box(&lo, &hi, 400, 3));
    let reference = with_nodes(bytes, 32)?;
    let f_ref: Vec<Vec<f64>> = pts.iter().map(|x| reference.velocity_f64(x)).collect();
    let scale = f_ref
        .iter()
        .map(|v| v.iter().map(|c| c * c).sum::<f64>().sqrt())
        .fold(0.0, crate::eval::max_or_nan);
    let mut rows = Vec::new();
    for q in NODES {
        let m = with_nodes(bytes, q)?;
        let errs: Vec<f64> = pts
            .iter()
            .zip(&f_ref)
            .map(|(x, r)| {
                let xf: Vec<f32> = x.iter().map(|&c| c as f32).collect();
                let v: Vec<f64> = m.velocity(&xf).iter().map(|&c| c as f64).collect();
                dist(&v, r)
            })
            .collect();
        let err_max = errs.iter().cloned().fold(0.0, crate::eval::max_or_nan);
        let err_mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let mut means = Vec::new();
        for demo in &ds.demos {
            let n = demo.x.len();
            let dt = demo.mean_step();
            let traj = rollout(&m, &demo.x[0], dt, n - 1);
            means.push(dtwd(&traj, &demo.x).1);
        }
        rows.push(Row {
            q,
            err_max,
            err_mean,
            err_rel: err_max / scale.max(f64::MIN_POSITIVE),
            dtwd_point_mean: means.iter().sum::<f64>() / means.len() as f64,
        });
    }
    Ok(rows)
}

/// The study as a Markdown table.
pub fn table(rows: &[Row], unit: &str) -> String {
    let mut s = format!(
        "| Q | max |f_Q − f_ref| ({unit}/s) | mean ({unit}/s) | max, relative to max |f| | DTWD per point ({unit}) |\n|---|---|---|---|---|\n"
    );
    for r in rows {
        s += &format!(
            "| {} | {:.3e} | {:.3e} | {:.2e} | {:.3} |\n",
            r.q, r.err_max, r.err_mean, r.err_rel, r.dtwd_point_mean
        );
    }
    s
}
