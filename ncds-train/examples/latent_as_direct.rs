//! Writes the direct default-kind model whose field is a latent model's
//! (docs/method.md, *Relation to the direct kind*):
//!
//! `cargo run --release -p ncds-train --example latent_as_direct -- LATENT.ncds DIRECT.ncds`
//!
//! The direct blob's Jacobian network is as wide as the latent one's;
//! `ncds-train eval DIRECT.ncds …` then scores the same field as a direct model.

use anyhow::{Context, Result};
use ncds_train::latent_direct::{as_direct, trained_from_blob};
use std::path::PathBuf;

fn main() {
    if let Err(e) = run() {
        eprintln!("latent_as_direct: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let (Some(src), Some(dst), None) = (args.next(), args.next(), args.next()) else {
        anyhow::bail!("usage: latent_as_direct LATENT.ncds DIRECT.ncds");
    };
    let bytes = std::fs::read(&src).with_context(|| format!("{}", src.display()))?;
    let latent = trained_from_blob(&bytes, &src.display().to_string())?;
    let hidden = latent.net.header.hidden as usize;
    let direct = as_direct(&latent, hidden).with_context(|| format!("{}", src.display()))?;
    ncds_output::write_atomic(&dst, &direct.to_blob())?;
    println!(
        "wrote {}: the direct model of {} (D = {}, H = {hidden})",
        dst.display(),
        src.display(),
        direct.net.header.dim
    );
    Ok(())
}
