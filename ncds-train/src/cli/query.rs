//! `ncds-train query`: velocities and Jacobians of the deployed model.

use super::tables::{columns, number, read_states, write_csv};
use crate::deployed;
use anyhow::Result;
use std::path::PathBuf;

/// The arguments of `query`.
#[derive(clap::Args)]
pub struct QueryArgs {
    model: PathBuf,
    /// Points, CSV with header `x1..xD`.
    points: PathBuf,
    #[arg(long)]
    jacobian: bool,
    /// Also write `y1..yD`, the point in the flow's coordinates `ψ(x)`
    /// (model units; the normalized state for models without a flow), and
    /// for a latent model `manifold_dist`, the distance from `x` to the point
    /// of the learned manifold it decodes to, `‖x − ψ⁻¹(z, n*)‖` (data units).
    #[arg(long)]
    latent: bool,
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
}

/// Writes `v1..vD` (and `j11..jDD`, row-major; `y1..yD` and
/// `manifold_dist`) for every point.
pub fn run(a: QueryArgs) -> Result<()> {
    let m = deployed::load(&a.model)?;
    let d = m.dim();
    let points = read_states(&a.points, d)?;
    let mut header: Vec<String> = columns("v", d).collect();
    if a.jacobian {
        for i in 1..=d {
            header.extend(columns(&format!("j{i}"), d));
        }
    }
    let on_manifold = a.latent && m.header().latent.is_some();
    if a.latent {
        header.extend(columns("y", d));
    }
    if on_manifold {
        header.push("manifold_dist".into());
    }
    let rows = points.iter().map(|x| {
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let mut r: Vec<String> = m.velocity(&xf).iter().map(|&v| number(v as f64)).collect();
        if a.jacobian {
            r.extend(m.jacobian(&xf).iter().map(|&v| number(v as f64)));
        }
        if a.latent {
            r.extend(m.latent(&xf).iter().map(|&v| number(v as f64)));
        }
        if on_manifold {
            let mu = m.manifold_point(&xf).expect("a latent model");
            let dist = xf
                .iter()
                .zip(&mu)
                .map(|(a, b)| ((a - b) as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            r.push(number(dist));
        }
        r
    });
    write_csv(&a.output, &header, rows)
}
