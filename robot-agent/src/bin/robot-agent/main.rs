//! `robot-agent`: one robot of the distributed swarm. See `--help`.

mod drive;
mod edge;

use clap::Parser;

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> std::process::ExitCode {
    bus::init_tracing("info,zenoh=warn");
    match edge::main(edge::Cli::parse()).await {
        Ok(true) => std::process::ExitCode::from(edge::PLANNED_LEAVE),
        Ok(false) => std::process::ExitCode::SUCCESS,
        Err(e) => bus::exit_code(Err(e)),
    }
}
