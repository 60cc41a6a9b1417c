//! The core's integration tests, one module per subject, in one test
//! binary: each binary compiles its own copy of the model math it calls,
//! so one binary instead of three saves most of their build time.

mod common;

mod blob;
mod so3;
mod speed_limit;
