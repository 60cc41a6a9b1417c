//! The figure of a model of more than two dimensions (not a pose model):
//! one panel per coordinate, `x_k` against time, with the demonstrations,
//! the deployed model's rollouts from the demo starts (modulated by
//! obstacles if there are any), the target's value and optionally other
//! timed trajectories (e.g. the CAN closed loop) on top. A state space of
//! more than two dimensions has no streamlines to draw; its coordinates
//! over time are what a joint-space or task-space user reads.

use std::path::Path;

use anyhow::{bail, Result};
use plotters::prelude::*;

use crate::avoid;
use crate::data::Dataset;
use crate::deployed::Deployed;
use ncds_embedded::obstacle::ObstacleSet;

/// One timed trajectory: `(t, state)` samples in time order.
pub type Timed = Vec<(f64, Vec<f64>)>;

/// Pixels of one panel.
const PANEL: (u32, u32) = (420, 260);
/// Height of the figure's title row.
const TITLE: u32 = 40;
/// Rollout time step (s), the 2-D figure's.
const DT: f64 = crate::plot::ROLLOUT_DT;
/// Rollouts run this many times the longest demonstration.
const HORIZON: f64 = 1.5;

/// Colours of the figure: demonstrations, rollouts, overlay, target.
pub const DEMO: RGBColor = RGBColor(40, 40, 40);
/// Rollouts from the demo starts.
pub const ROLLOUT: RGBColor = RGBColor(210, 40, 40);
/// The overlay's trajectories.
pub const OVERLAY: RGBColor = RGBColor(20, 90, 220);

/// Panels per row for `d` coordinates: a near-square grid.
pub fn columns(d: usize) -> usize {
    (1..=d).find(|c| c * c >= d).unwrap_or(1)
}

/// Draws the per-coordinate figure of `m` on `ds` into `out` (PNG):
/// rollouts over 1.5 × the longest demonstration at 20 ms steps, avoiding
/// `obstacles`, and `overlay` (trajectories and their legend label) on top.
pub fn plot_series(
    m: &Deployed,
    ds: &Dataset,
    overlay: Option<(&[Timed], &str)>,
    obstacles: &ObstacleSet,
    out: &Path,
) -> Result<()> {
    let d = m.dim();
    if ds.dim() != d {
        bail!("plot: the model has D = {d}, the data D = {}", ds.dim());
    }
    let extra: &[Timed] = overlay.map_or(&[], |(t, _)| t);
    if let Some((_, x)) = extra.iter().flatten().find(|(_, x)| x.len() != d) {
        bail!(
            "plot: --trajectories has {} state columns, the model D = {d}",
            x.len()
        );
    }
    let horizon = HORIZON * ds.longest_duration();
    let steps = (horizon / DT).ceil() as usize;
    let rollouts: Vec<Vec<Vec<f64>>> = ds
        .demos
        .iter()
        .map(|demo| avoid::rollout(m, obstacles, &demo.x[0], DT, steps).states)
        .collect();
    // Each panel's value range: everything drawn in it, padded by 5 %.
    let mut lo = vec![f64::INFINITY; d];
    let mut hi = vec![f64::NEG_INFINITY; d];
    let target = ds.target();
    for x in ds
        .demos
        .iter()
        .flat_map(|demo| &demo.x)
        .chain(rollouts.iter().flatten())
        .chain(extra.iter().flatten().map(|(_, x)| x))
        .chain(std::iter::once(&target))
    {
        for k in 0..d {
            if x[k].is_finite() {
                lo[k] = lo[k].min(x[k]);
                hi[k] = hi[k].max(x[k]);
            }
        }
    }
    let t_end = extra
        .iter()
        .flatten()
        .map(|(t, _)| *t)
        .fold(steps as f64 * DT, f64::max);
    let labels = crate::plot::fonts_or_warn();
    let cols = columns(d);
    let rows = d.div_ceil(cols);
    let (w, h) = (PANEL.0 * cols as u32, PANEL.1 * rows as u32 + TITLE);
    let mut pixels = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let (title, body) = root.split_vertically(TITLE);
        if labels {
            title.titled(
                &format!(
                    "{} — {}: demonstrations, rollouts from the demo starts{}",
                    ds.source,
                    m.header().kind.name(),
                    overlay.map_or(String::new(), |(_, l)| format!(", {l}"))
                ),
                ("sans-serif", 20),
            )?;
        }
        for (k, cell) in body.split_evenly((rows, cols)).iter().enumerate().take(d) {
            let pad = 0.05 * (hi[k] - lo[k]).max(1e-12 * hi[k].abs().max(1.0));
            let mut builder = ChartBuilder::on(cell);
            builder.margin(8);
            if labels {
                builder.x_label_area_size(30).y_label_area_size(60);
            }
            let mut chart = builder.build_cartesian_2d(0.0..t_end, (lo[k] - pad)..(hi[k] + pad))?;
            if labels {
                chart
                    .configure_mesh()
                    .x_desc("t [s]")
                    .y_desc(crate::plot::axis_label(&format!("x{}", k + 1), &ds.unit))
                    .max_light_lines(2)
                    .draw()?;
            }
            chart.draw_series(LineSeries::new(
                [(0.0, target[k]), (t_end, target[k])],
                BLACK.mix(0.4).stroke_width(1),
            ))?;
            for demo in &ds.demos {
                let t0 = demo.t[0];
                chart.draw_series(LineSeries::new(
                    demo.t.iter().zip(&demo.x).map(|(t, x)| (t - t0, x[k])),
                    DEMO.stroke_width(2),
                ))?;
            }
            for r in &rollouts {
                chart.draw_series(LineSeries::new(
                    r.iter()
                        .enumerate()
                        .filter(|(_, x)| x[k].is_finite())
                        .map(|(i, x)| (i as f64 * DT, x[k])),
                    ROLLOUT.stroke_width(1),
                ))?;
            }
            for traj in extra {
                chart.draw_series(
                    traj.iter()
                        .step_by(4)
                        .map(|(t, x)| Circle::new((*t, x[k]), 2, OVERLAY.filled())),
                )?;
            }
        }
        root.present()?;
    }
    crate::plot::write_png(w, h, pixels, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_near_square() {
        let got: Vec<usize> = [1, 2, 3, 4, 5, 7, 9, 10, 44, 64]
            .iter()
            .map(|&d| columns(d))
            .collect();
        assert_eq!(got, [1, 2, 2, 2, 3, 3, 3, 4, 7, 8]);
    }
}
