//! `ncds-train plot`: the LASA figure of a 2-D model; a pose model's
//! positions in 3-D with orientation frames ([`crate::plot_pose`]); any
//! other model's coordinates over time ([`crate::plot_series`]).

use super::demo_args::DemoSet;
use crate::deployed;
use crate::plot::{self, Overlay};
use anyhow::{bail, Result};
use std::path::PathBuf;

/// The arguments of `plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    /// The weight blob (`train -o`).
    model: PathBuf,
    #[command(flatten)]
    demos: DemoSet,
    /// Extra trajectories to draw (`start,t,x1..xD` CSV, e.g. the CAN closed
    /// loop or `rollout -o`).
    #[arg(long)]
    trajectories: Option<PathBuf>,
    /// Legend label of --trajectories.
    #[arg(long, default_value = "CAN closed loop")]
    label: String,
    /// Draw the obstacles of this CSV (`x1,x2,r1,r2,margin`, optionally
    /// `v1,v2,yaw_deg`; a pose model's: `x1..x3,r1..r3,margin`, optionally
    /// `v1..v3` and `qw,qx,qy,qz`), and the streamlines and rollouts around
    /// them.
    #[arg(long)]
    obstacles: Option<PathBuf>,
    /// Output image (PNG).
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
}

/// Draws the model's figure (and the overlay) into a PNG.
pub fn run(a: PlotArgs) -> Result<()> {
    ncds_output::check_writable(&a.output)?;
    let m = deployed::load(&a.model)?;
    let ds = a.demos.load(m.dim())?;
    if let Some(spec) = m.header().pose {
        if a.trajectories.is_some() {
            bail!("--trajectories draws state trajectories; a pose model's plot draws its own pose rollouts");
        }
        if ds.pose.is_none() {
            bail!(
                "{} is a pose model: plot it on pose demonstrations",
                a.model.display()
            );
        }
        let obstacles = match &a.obstacles {
            Some(p) => crate::obstacles::read_obstacles(p, 3)?,
            None => ncds_embedded::obstacle::ObstacleSet::new(),
        };
        crate::plot_pose::plot_pose(
            &m,
            &crate::pose_data::with_spec(ds, spec),
            &obstacles,
            &a.output,
        )?;
        eprintln!("wrote {}", a.output.display());
        return Ok(());
    }
    let obstacles = match &a.obstacles {
        Some(p) => crate::obstacles::read_obstacles(p, m.dim())?,
        None => ncds_embedded::obstacle::ObstacleSet::new(),
    };
    if m.dim() != 2 {
        let extra = match &a.trajectories {
            Some(p) => Some(plot::read_timed_trajectories(p)?),
            None => None,
        };
        let overlay = extra.as_deref().map(|t| (t, a.label.as_str()));
        crate::plot_series::plot_series(&m, &ds, overlay, &obstacles, &a.output)?;
        eprintln!("wrote {}", a.output.display());
        return Ok(());
    }
    let extra = match &a.trajectories {
        Some(p) => Some(plot::read_trajectories(p)?),
        None => None,
    };
    let overlay = extra.as_deref().map(|t| Overlay {
        trajectories: t,
        label: &a.label,
    });
    plot::plot(&m, &ds, overlay, &obstacles, &a.output)?;
    eprintln!("wrote {}", a.output.display());
    Ok(())
}
