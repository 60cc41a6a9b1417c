//! The NCDS controller as firmware: a fixed-rate loop that receives robot
//! states over CAN, answers each with the model's velocity and reports its
//! health, written once against the `embedded-can` traits and a small
//! [`Clock`] trait so the same code runs on SocketCAN and on an MCU.
//!
//! - [`controller`]: the protocol state machine (no I/O, no heap).
//! - [`runner`]: the fixed-rate loop around it.
//! - [`policy`]: the model behind a small trait, with the scratch it runs on.
//! - [`obstacles`]: the obstacle table set over CAN, and the modulation of
//!   the answers around it.
//! - [`loopback`]: an in-memory bus implementing the traits, for tests.
//! - [`trace`], [`replay`]: candump logs and the lock-step replay on them.
//! - [`trace_bus`]: a bus that plays a trace at its own pace, for the
//!   fixed-rate loop on a board without CAN.
//! - `realtime` (Linux, feature `sim`): how the loop's thread is scheduled.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod clock;
pub mod controller;
pub mod loopback;
pub mod obstacles;
pub mod policy;
#[cfg(feature = "sim")]
pub mod realtime;
pub mod replay;
pub mod runner;
pub mod trace;
pub mod trace_bus;

pub use clock::Clock;
pub use controller::{Config, Controller};
pub use policy::{Check, ModelPolicy, Policy};
pub use runner::{announce_boot, run, Exit};
