//! A robot that misbehaves on purpose, for testing how the supervisor and the world handle
//! it. It takes the real robot's arguments; the environment variable `FLEET_FIXTURE` (which
//! the supervisor passes on to its children) picks the misbehaviour:
//!
//! - `crash-at-start`: exits with code 3 before opening anything (a robot that cannot start);
//! - `silent-at-start`: opens nothing and waits for SIGTERM (a robot that never says hello);
//! - `crash-mid-run`: runs normally and aborts before its 100th tick frame (each incarnation);
//! - `hang-after-start`: connects, then stops answering at its 50th tick frame, forever;
//! - `ignore-sigterm`: runs normally but ignores SIGTERM, and at the end ignores the world's
//!   stop as well and sleeps, so that only SIGKILL ends it.
//!
//! The supervisor starts it for one robot through `fleet run --robot-program ID=PATH`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use ipc_types::ids::{RobotId, RunId};
use robot::shell::{self, Hooks};

#[derive(Debug, Parser)]
struct Cli {
    #[arg(long)]
    run: RunId,
    #[arg(long)]
    robot: RobotId,
    #[arg(long)]
    scenario: PathBuf,
    #[arg(long, default_value_t = 0)]
    restart: u32,
}

struct Misbehave(String);

impl Hooks for Misbehave {
    fn before_tick(&mut self, _tick: u64, count: u64) {
        match (self.0.as_str(), count) {
            ("crash-mid-run", 100) => std::process::abort(),
            ("hang-after-start", 50) => loop {
                std::thread::sleep(Duration::from_secs(3600));
            },
            _ => {}
        }
    }
}

fn main() -> ExitCode {
    let mode = std::env::var("FLEET_FIXTURE").unwrap_or_default();
    let cli = Cli::parse();
    if mode == "crash-at-start" {
        return ExitCode::from(3);
    }
    if mode == "ignore-sigterm" {
        // SAFETY: setting a signal's disposition to SIG_IGN.
        unsafe { libc::signal(libc::SIGTERM, libc::SIG_IGN) };
    } else {
        ipc_types::lifecycle::install_termination_handler();
    }
    if mode == "silent-at-start" {
        while !ipc_types::lifecycle::termination_requested() {
            std::thread::sleep(Duration::from_millis(20));
        }
        return ExitCode::SUCCESS;
    }
    let args = shell::Args {
        run: cli.run,
        robot: cli.robot,
        scenario: cli.scenario,
        incarnation: cli.restart,
    };
    if let Err(e) = shell::run_with(&args, &mut Misbehave(mode.clone())) {
        eprintln!("fixture robot: {e:#}");
        return ExitCode::from(1);
    }
    if mode == "ignore-sigterm" {
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }
    ExitCode::SUCCESS
}
