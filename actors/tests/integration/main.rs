//! The runtime's integration tests, through the `colonav` binary, as one
//! test binary (each module one subject; the test harness runs the modules'
//! tests in parallel with each other).
//! One module: `cargo test -p colonav-actors --test integration logs::`.

mod cli;
mod cluster;
mod common;
mod logs;
mod runtime;
