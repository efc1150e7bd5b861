//! The `fleet` command line (clap derive); one subcommand per file in `main.rs`'s dispatch.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// fleet: every robot its own process, talking over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(name = "fleet", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Cmd,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Cmd {
    /// Run a scenario (a file or a built-in name; paper-3 when left out).
    Run(RunArgs),
    /// List the built-in scenarios.
    Scenarios,
    /// Scenario tools.
    Scenario {
        /// What to do with it.
        #[command(subcommand)]
        command: ScenarioCmd,
    },
    /// Check a scenario without running it: exit 0 if it can run, 2 if not.
    Check(CheckArgs),
    /// Run a scenario over a range of seeds; write sweep.csv and sweep.json.
    Sweep(SweepArgs),
    /// Draw the figures of a finished run into DIR/plots/.
    Plot {
        /// The run's output folder.
        dir: PathBuf,
    },
    /// Print every payload's layout (type name, size, alignment, field offsets) and the
    /// services that carry them, for clients in other languages.
    Schema {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run the robots a run places on this host (`[[hosts]]`, `fleet run --host`), on the
    /// supervisor's behalf: start this on each other host.
    Agent(AgentArgs),
    /// Benchmarks that print numbers: latency, scale, the hot path.
    Bench {
        /// Which benchmark.
        #[command(subcommand)]
        command: crate::bench::BenchCmd,
    },
}

/// `fleet agent`.
#[derive(Debug, clap::Args)]
pub struct AgentArgs {
    /// The home host's tunnel endpoint, as `fleet run` printed it, e.g. tcp/10.0.0.1:7447.
    #[arg(long)]
    pub connect: String,
    /// The run to join (`fleet run` prints it; fix it with `fleet run --run-id`).
    #[arg(long)]
    pub run: String,
    /// This host's name in the run (a `[[hosts]]` name or a `--host NAME=...`).
    #[arg(long)]
    pub host: String,
    /// Seconds to wait for the supervisor before giving up.
    #[arg(long, default_value_t = 120.0)]
    pub join_timeout: f64,
}

/// `fleet scenario ...`.
#[derive(Debug, Subcommand)]
pub enum ScenarioCmd {
    /// Print a scenario with every key resolved.
    Show(CheckArgs),
}

/// Arguments that name a scenario and tweak it.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// A scenario file or a built-in name.
    pub scenario: String,
    /// Override a scenario key, e.g. --set noise.ambient_level=2.0 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// `fleet run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A scenario file or a built-in name.
    pub scenario: Option<String>,
    /// Output folder (default: runs/<scenario>-seed<seed>-<time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of every random draw.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of robots.
    #[arg(long)]
    pub robots: Option<u32>,
    /// Clock mode: lockstep or realtime.
    #[arg(long)]
    pub mode: Option<String>,
    /// Sim time to run, seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Controller: esc, nm-ssc or gradient.
    #[arg(long)]
    pub controller: Option<String>,
    /// Override a scenario key, e.g. --set noise.ambient_level=2.0 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Fix the run id (lowercase letters, digits, '-'); generated when left out.
    #[arg(long)]
    pub run_id: Option<String>,
    /// No progress line and no summary line on stderr.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not draw the figures into DIR/plots/.
    #[arg(long)]
    pub no_plots: bool,
    /// Do not write trajectory.csv nor run.mcap (nor draw the figures, which read it); the
    /// summary is still written.
    #[arg(long)]
    pub no_record: bool,
    /// Do not write run.mcap (trajectory.csv is still written).
    #[arg(long)]
    pub no_mcap: bool,
    /// Serve the run live to Foxglove over its WebSocket protocol at ADDR (HOST:PORT or PORT;
    /// 127.0.0.1:8765 when left out). Put it after the scenario, or write --live=ADDR.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = crate::live::DEFAULT_ADDR,
        value_parser = crate::live::parse_addr
    )]
    pub live: Option<std::net::SocketAddr>,
    /// Kill robot ROBOT at SECONDS of sim time (repeatable), e.g. --kill 1@2.0.
    #[arg(long, value_name = "ROBOT@SECONDS")]
    pub kill: Vec<String>,
    /// Pause robot ROBOT at SECONDS for FOR seconds (repeatable), e.g. --pause 2@5:1.5.
    #[arg(long, value_name = "ROBOT@SECONDS:FOR")]
    pub pause: Vec<String>,
    /// Kill random live robots at this mean rate (a seeded Poisson process).
    #[arg(long, value_name = "KILLS_PER_MINUTE")]
    pub chaos: Option<f64>,
    /// Start PROGRAM instead of fleet-robot for robot ID (repeatable; it gets the same
    /// arguments): run your own robot implementation, or a test fixture.
    #[arg(long, value_name = "ID=PROGRAM")]
    pub robot_program: Vec<String>,
    /// Run robots on another host (repeatable): `--host b=4,5,6` places robots 4 to 6 on host
    /// `b`, where `fleet agent --host b` runs them. Overrides `[[hosts]]`.
    #[arg(long, value_name = "NAME=IDS")]
    pub host: Vec<String>,
    /// The Zenoh endpoint this host's tunnel listens on for the other hosts' agents, when the
    /// run spans hosts.
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    pub listen: String,
}

/// `fleet sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// A scenario file or a built-in name.
    pub scenario: String,
    /// Seeds to run, A..B with both ends included.
    #[arg(long)]
    pub seeds: crate::sweep::Seeds,
    /// Output folder: sweep.csv, sweep.json and runs/seed-N/.
    #[arg(long)]
    pub out: PathBuf,
    /// Controller: esc, nm-ssc or gradient.
    #[arg(long)]
    pub controller: Option<String>,
    /// Number of robots.
    #[arg(long)]
    pub robots: Option<u32>,
    /// Clock mode: lockstep or realtime.
    #[arg(long)]
    pub mode: Option<String>,
    /// Sim time to run, seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Override a scenario key in every run (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Runs at once (default: the number of CPUs).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// No run.mcap in any run (trajectory.csv is still written); one is ~10 MB for paper-7.
    #[arg(long)]
    pub no_mcap: bool,
    /// Neither trajectory.csv nor run.mcap in any run; each run's summary.json is still written.
    #[arg(long)]
    pub no_record: bool,
    /// No progress line.
    #[arg(long, short)]
    pub quiet: bool,
}
