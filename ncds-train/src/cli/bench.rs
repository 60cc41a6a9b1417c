//! `ncds-train bench`: batch-1 timings of the deployed model.

use anyhow::Result;
use std::path::PathBuf;

/// The arguments of `bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// The weight blob (`train -o`).
    model: PathBuf,
    /// Also write the timings as JSON (`f_ns_median`, `f_ns_p90`,
    /// `jacobian_ns_median`, `f64_ns_median`, …).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Times `f(x)`, the Jacobian and the `f64` path; see [`crate::bench`].
pub fn run(a: BenchArgs) -> Result<()> {
    if let Some(p) = &a.json {
        ncds_output::check_writable(p)?;
    }
    crate::bench::run(&a.model, a.json.as_deref())
}
