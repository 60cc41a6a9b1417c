//! `ncds-train query`: velocities and Jacobians of the deployed model.

use super::tables::{columns, number, read_poses, read_states, write_csv};
use crate::obstacles::read_obstacles;
use crate::pose_data::TWIST_COLUMNS;
use crate::{avoid, deployed};
use anyhow::{bail, Result};
use ncds_embedded::obstacle::ObstacleSet;
use std::path::PathBuf;

/// The arguments of `query`.
#[derive(clap::Args)]
pub struct QueryArgs {
    /// The weight blob (`train -o`).
    model: PathBuf,
    /// Points, CSV with header `x1..xD` (a pose model: `x,y,z,qw,qx,qy,qz`,
    /// answered as twists `vx,vy,vz,wx,wy,wz`: linear velocity and the
    /// body-frame angular velocity, rad/s).
    points: PathBuf,
    /// Also write the exact Jacobian `∂f/∂x` of the deployed f32 model,
    /// `j11..jDD` row-major (`jik = ∂v_i/∂x_k`).
    #[arg(long)]
    jacobian: bool,
    /// Also write `y1..yD`, the point in the flow's coordinates `ψ(x)`
    /// (model units; the normalized state for models without a flow), and
    /// for a latent model `manifold_dist`, the distance from `x` to the point
    /// of the learned manifold it decodes to, `‖x − ψ⁻¹(z, n*)‖` (data units).
    #[arg(long)]
    latent: bool,
    /// Answer the velocity modulated around the obstacles of this CSV
    /// (`x1..xD,r1..rD,margin`, optionally `v1..vD,yaw_deg`; for a pose
    /// model, its position and linear velocity), as the firmware does with
    /// them set over CAN; `--jacobian` is then the modulated field's.
    #[arg(long)]
    obstacles: Option<PathBuf>,
    /// Output CSV: `v1..vD` per point (a pose model: `vx,vy,vz,wx,wy,wz`),
    /// then the columns `--jacobian` and `--latent` add, in that order.
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
}

/// Writes `v1..vD` (and `j11..jDD`, row-major; `y1..yD` and
/// `manifold_dist`) for every point.
pub fn run(a: QueryArgs) -> Result<()> {
    ncds_output::check_writable(&a.output)?;
    let m = deployed::load(&a.model)?;
    let pose = m.header().pose.is_some();
    let obstacles = match &a.obstacles {
        Some(p) => read_obstacles(p, if pose { 3 } else { m.dim() })?,
        None => ObstacleSet::new(),
    };
    if pose {
        if a.jacobian || a.latent {
            bail!("a pose model's query answers twists (`vx,vy,vz,wx,wy,wz`); --jacobian and --latent are for state models");
        }
        let poses = read_poses(&a.points)?;
        let header: Vec<String> = TWIST_COLUMNS.iter().map(|c| c.to_string()).collect();
        let mut rows = Vec::with_capacity(poses.len());
        for x in &poses {
            let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let mut tw = m.twist(&xf)?;
            let lin = avoid::modulate(&obstacles, &xf[..3], &tw[..3]);
            tw[..3].copy_from_slice(&lin);
            rows.push(tw.iter().map(|&v| number(v as f64)).collect());
        }
        return write_csv(&a.output, &header, rows.into_iter());
    }
    let d = m.dim();
    let points = read_states(&a.points, d)?;
    warn_outside_bounds(&a.points, &m, &points);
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
        let mut r: Vec<String> = avoid::velocity(&m, &obstacles, &xf)
            .iter()
            .map(|&v| number(v as f64))
            .collect();
        if a.jacobian {
            let j = if obstacles.is_empty() {
                m.jacobian(&xf)
            } else {
                avoid::jacobian(&m, &obstacles, &xf)
            };
            r.extend(j.iter().map(|&v| number(v as f64)));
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

/// A warning on stderr when points of `path` lie outside `m`'s state
/// bounds, which the firmware refuses (`out-of-bounds input`) and where
/// `query` still evaluates the field.
fn warn_outside_bounds(path: &std::path::Path, m: &deployed::Deployed, points: &[Vec<f64>]) {
    let outside: Vec<usize> = (0..points.len())
        .filter(|&i| {
            let xf: Vec<f32> = points[i].iter().map(|&v| v as f32).collect();
            !m.accepts(&xf)
        })
        .collect();
    if let Some(&first) = outside.first() {
        eprintln!(
            "warning: {}: {} of {} points (the first is data row {}) lie outside the model's state bounds (`ncds-train inspect`): the firmware answers no such state (out-of-bounds input); query answers the field there, NaN where f32 overflows",
            path.display(),
            outside.len(),
            points.len(),
            first + 1
        );
    }
}
