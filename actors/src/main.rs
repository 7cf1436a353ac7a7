//! `colonav`: the command-line entry point. It parses arguments, dispatches to
//! a subcommand and prints any error as one readable line.
//!
//! Exit codes: 0 success, 1 the command failed (bad input, I/O, …),
//! 2 invalid command-line usage (printed by clap).

mod cli;
mod runtime;
mod video;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined, no backtrace.
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            ExitCode::from(1)
        }
    }
}
