//! `coordinator`: runs experiments, benchmarks and plans. See `coordinator --help`.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // zenoh's own start-up warnings are noise on a user's terminal.
    bus::init_tracing("warn,zenoh=error");
    let cli = coordinator::cli::Cli::parse();
    match coordinator::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
