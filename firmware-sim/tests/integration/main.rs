//! The controller's integration tests, one module per subject, in one test
//! binary: each binary compiles its own copy of the model math it calls,
//! so one binary instead of five saves most of their build time.

mod common;

mod controller_loop;
mod obstacle_loop;
mod pose_loop;
mod systemd_unit;
mod trace_loop;
