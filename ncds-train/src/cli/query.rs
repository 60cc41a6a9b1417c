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
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
}

/// Writes `v1..vD` (and `j11..jDD`, row-major) for every point.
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
    let rows = points.iter().map(|x| {
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let mut r: Vec<String> = m.velocity(&xf).iter().map(|&v| number(v as f64)).collect();
        if a.jacobian {
            r.extend(m.jacobian(&xf).iter().map(|&v| number(v as f64)));
        }
        r
    });
    write_csv(&a.output, &header, rows)
}
