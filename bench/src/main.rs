//! `fleet-bench-peer`: the processes that `fleet bench` starts. Each subcommand is one
//! process of one benchmark; a process's command line names its role (`latency-robot`,
//! `raw-world`, `raw-robot`, `counted-robot`, `counted-world`, `subscription-robot`), so `ps`
//! tells them apart as
//! it does the fleet's own. Exit codes: 0 done, 1 an error (printed on stderr).
//!
//! Every process of this binary counts its allocations ([`ipc_types::alloc_count::Counting`]).

mod counted;
mod latency;
mod lockstep;
mod step;
mod subcost;

/// The service type of the raw iceoryx2 paths (`latency`'s raw and busy paths, `lockstep`'s
/// raw loop): iceoryx2's own `ipc::Service`, not the fleet's `services::Ipc` (whose per-sample
/// state is recycled, `ipc_types::service`), so that they measure stock iceoryx2.
pub type Stock = iceoryx2::service::ipc::Service;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[global_allocator]
static ALLOCATOR: ipc_types::alloc_count::Counting = ipc_types::alloc_count::Counting;

/// The processes of `fleet bench`.
#[derive(Debug, Parser)]
#[command(name = "fleet-bench-peer")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One end of a one-way latency measurement.
    LatencyRobot(latency::Args),
    /// The world of a bare lockstep loop over raw iceoryx2.
    RawWorld(lockstep::WorldArgs),
    /// A robot of a bare lockstep loop over raw iceoryx2.
    RawRobot(lockstep::RobotArgs),
    /// The real robot shell, counting allocations per tick.
    CountedRobot(counted::RobotArgs),
    /// The real world shell, counting allocations.
    CountedWorld(counted::WorldArgs),
    /// Micro-benchmarks of one controller step and one world step.
    Step(step::Args),
    /// What one beacon subscription costs (a neighbour coming near).
    SubscriptionRobot(subcost::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    ipc_types::lifecycle::install_termination_handler();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let result = match &cli.command {
        Cmd::LatencyRobot(a) => latency::run(a),
        Cmd::RawWorld(a) => lockstep::world(a),
        Cmd::RawRobot(a) => lockstep::robot(a),
        Cmd::CountedRobot(a) => counted::robot(a),
        Cmd::CountedWorld(a) => counted::world(a),
        Cmd::Step(a) => step::run(a),
        Cmd::SubscriptionRobot(a) => subcost::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fleet-bench-peer: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// This process's peak resident set (VmHWM), KiB, from /proc/self/status.
pub fn vm_hwm_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status_kib(&status, "VmHWM:")
}

/// The value of a `Key:   1234 kB` line of a /proc status file.
pub fn status_kib(status: &str, key: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}
