//! Training, evaluation and export of Neural Contractive Dynamical Systems.
//!
//! The binary `ncds-train` is the command line over this library.

// Index loops mirror the math (row r, column c, node i) more clearly than zipped iterators.
#![allow(clippy::needless_range_loop)]
// ndarray arithmetic takes references on purpose (no copies of the operands).
#![allow(clippy::op_ref)]

pub mod avoid;
pub mod bench;
pub mod cli;
pub mod data;
pub mod deployed;
pub mod eval;
pub mod field;
pub mod flow;
pub mod latent_direct;
pub mod mat;
pub mod net;
pub mod nn;
pub mod obstacles;
pub mod ood;
pub mod plot;
pub mod plot_pose;
pub mod plot_series;
pub mod pose_data;
pub mod quadrature;
pub mod seds;
pub mod smooth;
pub mod spec;
pub mod spline_coupling;
pub mod suite;
pub mod train;
pub mod trajectory_metrics;
pub mod units;

#[cfg(test)]
mod grad_tests;
