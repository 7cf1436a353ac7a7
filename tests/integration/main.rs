//! The domain library's integration tests, one binary (each module one
//! subject; one link of the library instead of one per file, and the test
//! harness runs the modules' tests in parallel with each other).
//! One module: `cargo test -p colonav --test integration fuzz_files::`.

mod baselines;
mod depth_parity;
mod fuzz_files;
mod learning;
mod mutate;
mod resume;
