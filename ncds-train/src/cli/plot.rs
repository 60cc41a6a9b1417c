//! `ncds-train plot`: the LASA figure of a model.

use super::demo_args::DemoSet;
use crate::deployed;
use crate::plot::{self, Overlay};
use anyhow::Result;
use std::path::PathBuf;

/// The arguments of `plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    model: PathBuf,
    #[command(flatten)]
    demos: DemoSet,
    /// Extra trajectories to draw (`start,t,x1,x2` CSV, e.g. the CAN closed loop).
    #[arg(long)]
    trajectories: Option<PathBuf>,
    /// Legend label of --trajectories.
    #[arg(long, default_value = "CAN closed loop")]
    label: String,
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
}

/// Draws streamlines, demos and rollouts (and the overlay) into a PNG.
pub fn run(a: PlotArgs) -> Result<()> {
    let m = deployed::load(&a.model)?;
    let ds = a.demos.load(m.dim())?;
    let extra = match &a.trajectories {
        Some(p) => Some(plot::read_trajectories(p)?),
        None => None,
    };
    let overlay = extra.as_deref().map(|t| Overlay {
        trajectories: t,
        label: &a.label,
    });
    plot::plot(&m, &ds, overlay, &a.output)?;
    eprintln!("wrote {}", a.output.display());
    Ok(())
}
