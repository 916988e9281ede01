//! `sim-world`: the shared simulated arena of a distributed run. See `--help`.

mod edge;

use clap::Parser;

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> std::process::ExitCode {
    bus::init_tracing("info,zenoh=warn");
    bus::exit_code(edge::run(edge::Args::parse()).await)
}
