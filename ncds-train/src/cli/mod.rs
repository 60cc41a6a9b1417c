//! The `ncds-train` command line: one module per subcommand, each with its
//! arguments and what it does. Command names, flags and CSV columns are a
//! contract (users script them).

mod bench;
mod demo_args;
mod eval;
mod inspect;
mod plot;
mod quadrature;
mod query;
mod rollout;
mod suite;
mod tables;
mod train;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// The command line.
#[derive(Parser)]
#[command(
    name = "ncds-train",
    version,
    about = "Train, evaluate and export Neural Contractive Dynamical Systems"
)]
pub struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train a model and write its weight blob.
    Train(Box<train::TrainArgs>),
    /// Roll out trajectories (explicit Euler on the deployed f32 model).
    Rollout(rollout::RolloutArgs),
    /// Velocities (and Jacobians) of the deployed model at given points.
    Query(query::QueryArgs),
    /// Print a blob's header, sizes, CRC and training metadata.
    Inspect(inspect::InspectArgs),
    /// Evaluate against LASA demonstrations.
    Eval(eval::EvalArgs),
    /// The LASA figure: streamlines, demos, rollouts from the demo starts and
    /// plot corners (2-D models; others: each coordinate over time),
    /// optionally other trajectories on top.
    Plot(plot::PlotArgs),
    /// Quadrature study: the same weights with Q = 4…32 nodes, error of f
    /// against an f64 reference at Q = 32, and DTWD vs Q.
    Quadrature(quadrature::QuadratureArgs),
    /// Time f(x) and the Jacobian at batch 1 (f32 no_std path, and the f64 path).
    Bench(bench::BenchArgs),
    /// Train and evaluate every motion × kind × seed; resumes, and writes
    /// DIR/summary.csv and DIR/summary.md.
    Suite(suite::SuiteArgs),
}

/// The parser of a count flag: a whole number from `MIN` up. Anything else
/// is refused with a message naming the flag and the least count, not taken
/// as the nearest count that works.
fn count<const MIN: usize>(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= MIN => Ok(n),
        Ok(_) => Err(format!("must be at least {MIN}")),
        Err(e) => Err(format!("not a whole number: {e}")),
    }
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Train(a) => train::run(*a),
        Cmd::Rollout(a) => rollout::run(a),
        Cmd::Query(a) => query::run(a),
        Cmd::Inspect(a) => inspect::run(a),
        Cmd::Eval(a) => eval::run(a),
        Cmd::Plot(a) => plot::run(a),
        Cmd::Quadrature(a) => quadrature::run(a),
        Cmd::Bench(a) => bench::run(a),
        Cmd::Suite(a) => suite::run(a),
    }
}

/// Parses the process's arguments and runs them; an error is printed with
/// its causes and exits with status 1.
pub fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("ncds-train: error: {e:#}");
        std::process::exit(1);
    }
}
