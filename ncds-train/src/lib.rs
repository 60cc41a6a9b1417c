//! Training, evaluation and export of Neural Contractive Dynamical Systems.
//!
//! The binary `ncds-train` is the command line over this library.

pub mod bench;
pub mod data;
pub mod deployed;
pub mod eval;
pub mod field;
pub mod mat;
pub mod flow;
pub mod net;
pub mod nn;
pub mod spec;
pub mod train;

#[cfg(test)]
mod grad_tests;
