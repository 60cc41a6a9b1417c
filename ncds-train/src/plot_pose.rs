//! The figure of a pose model: the demonstrated and rolled-out positions
//! in 3-D, with the orientation drawn as small frames (the tool's x, y, z
//! axes in red, green, blue) along the rollouts every few samples, and the
//! obstacles (three outlines each) the rollouts avoid.

use crate::data::Dataset;
use crate::deployed::Deployed;
use crate::pose_data::{pose_of, rollout_pose_avoiding};
use anyhow::{bail, Context, Result};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use ncds_embedded::obstacle::{Obstacle, ObstacleSet};
use plotters::prelude::*;
use std::path::Path;

/// Side of the figure in pixels.
const SIDE: u32 = 900;
/// Frames drawn per rollout.
const FRAMES: usize = 14;

/// Points of the outline of `o`'s ellipsoid with semi-axes `axes` in the
/// plane of its local axes `i` and `j`, in the data frame.
fn outline(o: &Obstacle, axes: [f64; 3], i: usize, j: usize) -> Vec<[f64; 3]> {
    let (c, r) = (o.center(), o.rotation());
    (0..=72)
        .map(|n| {
            let t = n as f64 / 72.0 * std::f64::consts::TAU;
            let mut local = [0.0f64; 3];
            local[i] = axes[i] * t.cos();
            local[j] = axes[j] * t.sin();
            let mut p = [0.0f64; 3];
            for (k, pk) in p.iter_mut().enumerate() {
                *pk = c[k] as f64 + (0..3).map(|l| r[k][l] as f64 * local[l]).sum::<f64>();
            }
            p
        })
        .collect()
}

/// Draws the pose figure of `m` on `ds` into `out` (PNG), the rollouts
/// avoiding `obstacles` (in the position; an empty set: the model alone).
pub fn plot_pose(m: &Deployed, ds: &Dataset, obstacles: &ObstacleSet, out: &Path) -> Result<()> {
    let Some(spec) = ds.pose else {
        bail!("plot of a pose model needs pose demonstrations (`demo,t,x,y,z,qw,qx,qy,qz`)");
    };
    let demos: Vec<Vec<[f64; 7]>> = ds
        .demos
        .iter()
        .map(|d| d.x.iter().map(|x| pose_of(&spec, x)).collect())
        .collect();
    let rollouts: Vec<Vec<[f64; 7]>> = ds
        .demos
        .iter()
        .zip(&demos)
        .map(|(d, poses)| {
            rollout_pose_avoiding(m, obstacles, &poses[0], d.mean_step(), d.x.len() - 1)
        })
        .collect::<Result<_>>()
        .context("pose rollout")?;
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in demos.iter().chain(&rollouts).flatten() {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (0..3).map(|k| hi[k] - lo[k]).fold(1e-9, f64::max);
    let axis = 0.06 * span;
    let labels = crate::plot::fonts_or_warn();
    let mut pixels = vec![0u8; (SIDE * SIDE * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (SIDE, SIDE)).into_drawing_area();
        root.fill(&WHITE)?;
        // One scale on every axis (a cube around the data), so frames and
        // paths keep their shape.
        let pad = |k: usize| {
            let c = 0.5 * (lo[k] + hi[k]);
            (c - 0.55 * span)..(c + 0.55 * span)
        };
        let mut chart =
            ChartBuilder::on(&root)
                .margin(20)
                .build_cartesian_3d(pad(0), pad(2), pad(1))?;
        chart.with_projection(|mut p| {
            p.pitch = 0.9;
            p.yaw = 0.6;
            p.scale = 0.85;
            p.into_matrix()
        });
        if labels {
            chart
                .configure_axes()
                .light_grid_style(RGBColor(235, 235, 235))
                .max_light_lines(3)
                .draw()?;
        }
        // Plot coordinates (x, z, y): the chart's vertical axis is the
        // world's z.
        let at = |p: &[f64]| (p[0], p[2], p[1]);
        let demo_color = RGBColor(60, 60, 60);
        for d in &demos {
            chart.draw_series(LineSeries::new(
                d.iter().map(|p| at(p)),
                demo_color.stroke_width(2),
            ))?;
        }
        let body = RGBColor(176, 124, 124);
        for (_, o) in obstacles.iter() {
            let core: Vec<f64> = o.semi_axes().map(f64::from).collect();
            let core = [core[0], core[1], core[2]];
            let m = o.axes_with_margin();
            let with_margin = [m[0] as f64, m[1] as f64, m[2] as f64];
            for (i, j) in [(0, 1), (0, 2), (1, 2)] {
                chart.draw_series(LineSeries::new(
                    outline(o, core, i, j).iter().map(|p| at(p)),
                    body.stroke_width(3),
                ))?;
                chart.draw_series(LineSeries::new(
                    outline(o, with_margin, i, j).iter().map(|p| at(p)),
                    BLACK.mix(0.5).stroke_width(1),
                ))?;
            }
        }
        let roll = RGBColor(210, 40, 40);
        let colors = [
            RGBColor(220, 30, 30),
            RGBColor(30, 160, 30),
            RGBColor(30, 60, 220),
        ];
        for r in &rollouts {
            chart.draw_series(LineSeries::new(
                r.iter().map(|p| at(p)),
                roll.mix(0.6).stroke_width(1),
            ))?;
            let every = (r.len() / FRAMES).max(1);
            for p in r.iter().step_by(every) {
                let q = UnitQuaternion::new_normalize(Quaternion::new(p[3], p[4], p[5], p[6]));
                for (k, color) in colors.iter().enumerate() {
                    let tip = q * (Vector3::ith(k, 1.0) * axis);
                    let end = [p[0] + tip.x, p[1] + tip.y, p[2] + tip.z];
                    chart.draw_series(LineSeries::new([at(p), at(&end)], color.stroke_width(2)))?;
                }
            }
        }
        root.present()?;
    }
    crate::plot::write_png(SIDE, SIDE, pixels, out)
}
