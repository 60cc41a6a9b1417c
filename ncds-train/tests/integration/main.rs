//! The trainer's integration tests, one module per subject, in one test
//! binary: each binary links the whole trainer, so one binary instead of a
//! dozen saves most of their build time.

mod common;

mod cli;
mod contraction;
mod lasa;
mod lasa_stacked;
mod latent_in_direct;
mod latent_jvp;
mod nearby;
mod obstacles;
mod parity;
mod pose;
mod quadrature;
mod stack;

/// The binary's allocator (src/main.rs says why): these tests train in
/// process, and glibc's allocator costs them the same page faults.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
