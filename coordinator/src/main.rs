//! `coordinator`: runs experiments, benchmarks and plans. See `coordinator --help`.

use clap::Parser;

fn main() -> std::process::ExitCode {
    // zenoh's own start-up warnings are noise on a user's terminal.
    bus::init_tracing("warn,zenoh=error");
    bus::exit_code(coordinator::cli::run(coordinator::cli::Cli::parse()))
}
