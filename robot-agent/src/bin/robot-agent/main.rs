//! `robot-agent`: one robot of the distributed swarm. See `--help`.

mod drive;
mod edge;

use clap::Parser;

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> std::process::ExitCode {
    bus::init_tracing("info,zenoh=warn");
    bus::exit_code(edge::main(edge::Cli::parse()).await)
}
