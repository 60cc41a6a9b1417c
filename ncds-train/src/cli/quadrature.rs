//! `ncds-train quadrature`: the same weights at Q = 4…32 nodes.

use super::demo_args::DemoSet;
use crate::quadrature;
use anyhow::{Context, Result};
use ncds_embedded::blob::Blob;
use std::path::PathBuf;

/// The arguments of `quadrature`.
#[derive(clap::Args)]
pub struct QuadratureArgs {
    /// The weight blob (`train -o`).
    model: PathBuf,
    #[command(flatten)]
    demos: DemoSet,
    /// Also write the study's rows as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Prints the study's table (and writes its rows as JSON).
pub fn run(a: QuadratureArgs) -> Result<()> {
    if let Some(p) = &a.json {
        ncds_output::check_writable(p)?;
    }
    let name = || a.model.display().to_string();
    let bytes = std::fs::read(&a.model).with_context(|| format!("{}: cannot read", name()))?;
    let dim = Blob::parse_header(&bytes).with_context(name)?.dim as usize;
    let ds = a.demos.load(dim)?;
    let rows = quadrature::study(&bytes, &ds).with_context(name)?;
    print!("{}", quadrature::table(&rows, &ds.unit));
    if let Some(p) = &a.json {
        ncds_output::write_atomic(p, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    }
    Ok(())
}
