//! `firmware-sim`: the NCDS controller as firmware on a SocketCAN interface.
//!
//! ```text
//! firmware-sim --can IFACE --image MODEL [--base-id ID] [--rate-hz N] [--timeout-ms N] [--fd] [--rt-priority N]
//! firmware-sim dbc --image MODEL [--base-id ID] [--fd] -o FILE
//! ```

mod cli;
mod service;
mod sim;
mod socket;

fn main() {
    std::process::exit(cli::main());
}
