//! Training, evaluation and export of Neural Contractive Dynamical Systems.
//!
//! The binary `ncds-train` is the command line over this library.

pub mod field;
pub mod flow;
pub mod net;
pub mod nn;
pub mod spec;

#[cfg(test)]
mod grad_tests;
