//! `fleet`: the supervisor. Exit codes: 0 the run completed (or the command succeeded),
//! 1 the run failed (a required process died, the fleet could not start), 2 bad input.

mod agent;
mod bench;
mod children;
mod cleanup;
mod cli;
mod events;
mod hosts;
mod live;
mod metrics;
mod plot;
mod policy;
mod record;
mod recorder;
mod run;
mod scenario_file;
mod summary;
mod sweep;

use std::process::ExitCode;

use clap::Parser;
use cli::{Cli, Cmd, RunArgs, ScenarioCmd, SweepArgs};
use ipc_types::ids::RunId;
use ipc_types::scenario::Scenario;
use scenario_file::{Override, ScenarioError};

/// Exit code for bad input.
const BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    // A command-line tool whose output is piped into `head` should end quietly, not panic.
    // SAFETY: restoring a signal's default disposition.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let cli = Cli::parse();
    init_logging();
    ipc_types::lifecycle::install_termination_handler();
    match cli.command {
        Cmd::Run(args) => cmd_run(args),
        Cmd::Scenarios => {
            for (name, text) in scenario_file::BUILTINS {
                let s: Scenario = toml::from_str(text).expect("built-ins parse");
                println!(
                    "{name:10} {} robots, {}, {} s",
                    s.robots.count,
                    s.controller.kind.as_str(),
                    s.duration_s
                );
            }
            ExitCode::SUCCESS
        }
        Cmd::Scenario {
            command: ScenarioCmd::Show(a),
        } => match load(&a.scenario, &a.set, &[]) {
            Ok(s) => {
                print!(
                    "{}",
                    toml::to_string(&s.resolved()).expect("a scenario serialises")
                );
                ExitCode::SUCCESS
            }
            Err(code) => code,
        },
        Cmd::Sweep(a) => cmd_sweep(a),
        Cmd::Schema { json } => {
            print_schema(json);
            ExitCode::SUCCESS
        }
        Cmd::Agent(a) => cmd_agent(a),
        Cmd::Bench { command } => match bench::run(command) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        },
        Cmd::Plot { dir } => match csv_from_mcap(&dir).and_then(|()| plot::write_plots(&dir)) {
            Ok(files) => {
                for f in files {
                    println!("{}", f.display());
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(BAD_INPUT)
            }
        },
        Cmd::Check(a) => match load(&a.scenario, &a.set, &[]) {
            Ok(s) => {
                print_notes(&s);
                println!(
                    "{}: ok ({} robots, {} ticks)",
                    a.scenario,
                    s.robots.count,
                    s.ticks()
                );
                ExitCode::SUCCESS
            }
            Err(code) => code,
        },
    }
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

fn report(errors: &[ScenarioError]) -> ExitCode {
    for e in errors {
        eprintln!("error: {e}");
    }
    ExitCode::from(BAD_INPUT)
}

/// Prints the scenario's [advisories](Scenario::advisories) on stderr, one `note:` line each.
fn print_notes(s: &Scenario) {
    for n in s.advisories() {
        eprintln!("note: {n}");
    }
}

/// Loads, overrides and checks a scenario; prints every problem and gives exit code 2.
fn load(arg: &str, sets: &[String], flags: &[Override]) -> Result<Scenario, ExitCode> {
    let (file, text) = scenario_file::read(arg).map_err(|e| report(&[e]))?;
    parse(&file, &text, sets, flags)
}

/// [`load`] of a scenario file already read.
fn parse(
    file: &str,
    text: &str,
    sets: &[String],
    flags: &[Override],
) -> Result<Scenario, ExitCode> {
    let mut overrides = flags.to_vec();
    for s in sets {
        match Override::parse(s) {
            Ok(o) => overrides.push(o),
            Err(m) => {
                eprintln!("error: {m}");
                return Err(ExitCode::from(BAD_INPUT));
            }
        }
    }
    scenario_file::parse(file, text, &overrides).map_err(|e| report(&e))
}

/// The overrides that dedicated flags stand for.
fn flag_overrides(
    seed: Option<u64>,
    robots: Option<u32>,
    mode: &Option<String>,
    duration: Option<f64>,
    controller: &Option<String>,
) -> Vec<Override> {
    let mut flags = Vec::new();
    if let Some(v) = seed {
        flags.push(Override::flag(
            "seed",
            toml::Value::Integer(v as i64),
            &format!("--seed {v}"),
        ));
    }
    if let Some(v) = robots {
        let text = format!("--robots {v}");
        flags.push(Override::flag(
            "robots.count",
            toml::Value::Integer(v as i64),
            &text,
        ));
    }
    if let Some(v) = mode {
        flags.push(Override::flag(
            "mode",
            toml::Value::String(v.clone()),
            &format!("--mode {v}"),
        ));
    }
    if let Some(v) = duration {
        let text = format!("--duration {v}");
        flags.push(Override::flag("duration_s", toml::Value::Float(v), &text));
    }
    if let Some(v) = controller {
        let text = format!("--controller {v}");
        flags.push(Override::flag(
            "controller.kind",
            toml::Value::String(v.clone()),
            &text,
        ));
    }
    flags
}

fn cmd_sweep(a: SweepArgs) -> ExitCode {
    let flags = flag_overrides(None, a.robots, &a.mode, a.duration, &a.controller);
    // Check here, so that bad input is refused before any run starts.
    let (file, text) = match scenario_file::read(&a.scenario) {
        Ok(read) => read,
        Err(e) => return report(&[e]),
    };
    match parse(&file, &text, &a.set, &flags) {
        Ok(s) => print_notes(&s),
        Err(code) => return code,
    }
    // The start poses are drawn from the seed, so a start box too small for the team fails
    // for some seeds only: check every seed's too (sweeps too long for that are refused
    // below anyway).
    if a.seeds.last.saturating_sub(a.seeds.first) < 100_000 {
        for seed in a.seeds.first..=a.seeds.last {
            let flags = flag_overrides(Some(seed), a.robots, &a.mode, a.duration, &a.controller);
            if let Err(code) = parse(&file, &text, &a.set, &flags) {
                eprintln!("error: that is with --seed {seed}, one of the sweep's seeds; no run was started");
                return code;
            }
        }
    }
    let mut run_args = Vec::new();
    let mut pass = |flag: &str, v: Option<String>| {
        if let Some(v) = v {
            run_args.push(flag.to_owned());
            run_args.push(v);
        }
    };
    pass("--controller", a.controller.clone());
    pass("--robots", a.robots.map(|v| v.to_string()));
    pass("--mode", a.mode.clone());
    pass("--duration", a.duration.map(|v| v.to_string()));
    for s in &a.set {
        run_args.push("--set".to_owned());
        run_args.push(s.clone());
    }
    if a.no_record {
        run_args.push("--no-record".to_owned());
    } else if a.no_mcap {
        run_args.push("--no-mcap".to_owned());
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let spec = sweep::SweepSpec {
        scenario: a.scenario.clone(),
        seeds: a.seeds,
        run_args,
        out: a.out.clone(),
        jobs,
        quiet: a.quiet,
    };
    match sweep::sweep(&spec) {
        Ok(agg) => {
            let broken = agg["runs_with_unplanned_deaths"].as_u64().unwrap_or(0);
            if broken > 0 {
                eprintln!(
                    "warning: {broken} run(s) had a robot die that no fault planned (crash, or \
                     hang: no answer within lockstep_timeout_s); on a loaded machine that is the \
                     load, not the scenario: see the unplanned_deaths column of {}",
                    a.out.join("sweep.csv").display()
                );
            }
            if !a.quiet {
                println!("{}", serde_json::to_string_pretty(&agg).unwrap_or_default());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn cmd_run(a: RunArgs) -> ExitCode {
    let flags = flag_overrides(a.seed, a.robots, &a.mode, a.duration, &a.controller);
    let arg = a
        .scenario
        .as_deref()
        .unwrap_or(scenario_file::DEFAULT_SCENARIO);
    let mut scenario = match load(arg, &a.set, &flags) {
        Ok(s) => s,
        Err(code) => return code,
    };
    if let Err(code) = add_fault_flags(&mut scenario, &a) {
        return code;
    }
    if let Err(code) = add_host_flags(&mut scenario, &a.host) {
        return code;
    }
    let mut robot_programs = Vec::new();
    for spec in &a.robot_program {
        let parsed = spec.split_once('=').and_then(|(id, p)| {
            Some((id.trim().parse::<u32>().ok()?, std::path::PathBuf::from(p)))
        });
        match parsed {
            Some((id, p)) if id < scenario.robots.count => robot_programs.push((id, p)),
            _ => {
                eprintln!(
                    "error: --robot-program {spec}: expected ID=PROGRAM with an existing robot id"
                );
                return ExitCode::from(BAD_INPUT);
            }
        }
    }
    let run_id = match a.run_id.as_deref().map(RunId::new) {
        None => None,
        Some(Ok(id)) => Some(id),
        Some(Err(e)) => {
            eprintln!("error: --run-id: {e}");
            return ExitCode::from(BAD_INPUT);
        }
    };
    let opts = run::RunOptions {
        out: a.out.unwrap_or_else(|| run::default_out(&scenario)),
        run_id,
        quiet: a.quiet,
        robot_programs,
        record: !a.no_record,
        listen: a.listen.clone(),
    };
    if !a.quiet {
        print_notes(&scenario);
    }
    let plots = !a.no_plots && !a.no_record;
    let extra = record::RecordOptions {
        mcap: !a.no_record && !a.no_mcap,
        live: a.live,
    };
    match run::run_with(&scenario, &opts, &extra) {
        Ok(end) => {
            // Figures of a failed run are drawn too: they show what happened until it failed.
            if plots {
                if let Err(e) = plot::write_plots(&opts.out) {
                    eprintln!("warning: no figures: {e:#}");
                }
            }
            ExitCode::from(end.code as u8)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// `fleet agent`.
fn cmd_agent(a: cli::AgentArgs) -> ExitCode {
    let run = match RunId::new(&a.run) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: --run {}: {e}", a.run);
            return ExitCode::from(BAD_INPUT);
        }
    };
    let host = match ipc_types::ids::HostName::new(&a.host) {
        Ok(h) => h,
        Err(e) => {
            eprintln!(
                "error: --host {}: {e} (lowercase letters, digits and '-', at most 16)",
                a.host
            );
            return ExitCode::from(BAD_INPUT);
        }
    };
    if !(a.join_timeout.is_finite() && a.join_timeout > 0.0) {
        eprintln!("error: --join-timeout must be a positive number of seconds");
        return ExitCode::from(BAD_INPUT);
    }
    agent::run(&agent::AgentArgs {
        connect: a.connect,
        run,
        host,
        join_timeout: std::time::Duration::from_secs_f64(a.join_timeout),
    })
}

/// Parses `4,5,6` or `4-6` (or a mix: `0,2-3`) into robot ids.
fn parse_ids(text: &str) -> Option<Vec<u32>> {
    let mut out = Vec::new();
    for part in text.split(',') {
        let part = part.trim();
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?);
                if a > b {
                    return None;
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse::<u32>().ok()?),
        }
    }
    Some(out)
}

/// Applies `--host NAME=IDS` to the scenario's placement and checks it.
fn add_host_flags(s: &mut Scenario, hosts: &[String]) -> Result<(), ExitCode> {
    for v in hosts {
        let parsed = v
            .split_once('=')
            .and_then(|(name, ids)| Some((name.trim().to_owned(), parse_ids(ids)?)));
        let Some((name, ids)) = parsed else {
            eprintln!("error: --host {v}: expected NAME=IDS, e.g. --host b=4,5,6 or --host b=4-6");
            return Err(ExitCode::from(BAD_INPUT));
        };
        if let Err(e) = ipc_types::ids::HostName::new(&name) {
            eprintln!(
                "error: --host {v}: host name {name:?}: {e} (lowercase letters, digits and '-', at most 16)"
            );
            return Err(ExitCode::from(BAD_INPUT));
        }
        if let Some(bad) = ids.iter().find(|&&i| i >= s.robots.count) {
            eprintln!(
                "error: --host {v}: robot {bad} does not exist (the fleet has robots 0 to {})",
                s.robots.count.saturating_sub(1)
            );
            return Err(ExitCode::from(BAD_INPUT));
        }
        s.place(&name, &ids);
    }
    let problems: Vec<_> = s
        .problems()
        .into_iter()
        .filter(|p| p.path.starts_with("hosts"))
        .collect();
    if problems.is_empty() {
        return Ok(());
    }
    for p in &problems {
        eprintln!("error: --host: {}", p.message);
    }
    Err(ExitCode::from(BAD_INPUT))
}

/// Adds the faults of `--kill`, `--pause` and `--chaos` to the scenario and checks them.
fn add_fault_flags(s: &mut Scenario, a: &RunArgs) -> Result<(), ExitCode> {
    use ipc_types::scenario::{Fault, KillFault, PauseFault, Process};
    let bad = |flag: &str, v: &str, why: &str| {
        eprintln!("error: --{flag} {v}: {why}");
        ExitCode::from(BAD_INPUT)
    };
    let mut added = Vec::new();
    for v in &a.kill {
        let parsed = v.split_once('@').and_then(|(r, t)| {
            Some((r.trim().parse::<u32>().ok()?, t.trim().parse::<f64>().ok()?))
        });
        let Some((robot, at_s)) = parsed else {
            return Err(bad("kill", v, "expected ROBOT@SECONDS, e.g. --kill 1@2.0"));
        };
        added.push((
            format!("--kill {v}"),
            Fault::Kill(KillFault {
                robot: Some(robot),
                at_s,
                process: Process::Robot,
                restart_after_s: None,
                chaos: false,
            }),
        ));
    }
    for v in &a.pause {
        let parsed = v.split_once('@').and_then(|(r, rest)| {
            let (t, f) = rest.split_once(':')?;
            Some((
                r.trim().parse::<u32>().ok()?,
                t.trim().parse::<f64>().ok()?,
                f.trim().parse::<f64>().ok()?,
            ))
        });
        let Some((robot, at_s, for_s)) = parsed else {
            return Err(bad(
                "pause",
                v,
                "expected ROBOT@SECONDS:FOR, e.g. --pause 2@5:1.5",
            ));
        };
        added.push((
            format!("--pause {v}"),
            Fault::Pause(PauseFault { robot, at_s, for_s }),
        ));
    }
    if let Some(rate) = a.chaos {
        if !(rate.is_finite() && rate >= 0.0) {
            return Err(bad(
                "chaos",
                &rate.to_string(),
                "the rate is a number of kills per minute, 0 or more",
            ));
        }
        for at_s in ipc_types::faults::chaos_times(s.seed, rate, s.duration_s) {
            added.push((
                format!("--chaos {rate}"),
                Fault::Kill(KillFault {
                    robot: None,
                    at_s,
                    process: Process::Robot,
                    restart_after_s: None,
                    chaos: true,
                }),
            ));
        }
    }
    let first = s.faults.len();
    for (_, f) in &added {
        s.faults.push(f.clone());
    }
    let problems = s.problems();
    if problems.is_empty() {
        return Ok(());
    }
    for p in &problems {
        let origin = p
            .path
            .strip_prefix("faults[")
            .and_then(|r| r.split(']').next())
            .and_then(|i| i.parse::<usize>().ok())
            .and_then(|i| i.checked_sub(first))
            .and_then(|i| added.get(i))
            .map_or("the scenario".to_owned(), |(flag, _)| flag.clone());
        eprintln!("error: {origin}: {}", p.message);
    }
    Err(ExitCode::from(BAD_INPUT))
}

/// `fleet plot` of a record that has `run.mcap` but no `trajectory.csv`: writes the CSV back
/// from the MCAP file first (the same bytes the run would have written).
fn csv_from_mcap(dir: &std::path::Path) -> anyhow::Result<()> {
    let csv = dir.join("trajectory.csv");
    let mcap = dir.join(record::FILE_NAME);
    if csv.exists() || !mcap.exists() {
        return Ok(());
    }
    let text = record::read::trajectory_csv(&mcap)?;
    std::fs::write(&csv, text)?;
    eprintln!("fleet: {} written from {}", csv.display(), mcap.display());
    Ok(())
}

/// `fleet schema`: the contract's layouts, read off the Rust types.
fn print_schema(json: bool) {
    use ipc_types::schema;
    let payloads = schema::payloads();
    if json {
        let doc = serde_json::json!({
            "schema_version": ipc_types::SCHEMA_VERSION,
            "max_robots": ipc_types::MAX_ROBOTS,
            "prefix": "fleet_<run>_",
            "iceoryx2_root": ipc_types::services::IOX_ROOT,
            "service_root": "fleet/<run>/",
            "node_names": ["fleet/<run>/world", "fleet/<run>/robot/<i>", "fleet/<run>/supervisor"],
            "payloads": payloads,
            "services": schema::services(),
            // The flag bits clients test (the Python client reads them from here).
            "flags": {
                "TRUTH_ALIVE": ipc_types::world_to_supervisor::TRUTH_ALIVE,
                "TRUTH_HAS_ESTIMATE": ipc_types::world_to_supervisor::TRUTH_HAS_ESTIMATE,
                "TRUTH_FINAL": ipc_types::world_to_supervisor::TRUTH_FINAL,
                "BEACON_HAS_ESTIMATE": ipc_types::robot_to_robot::BEACON_HAS_ESTIMATE,
                "BEACON_SETUP": ipc_types::robot_to_robot::BEACON_SETUP,
            },
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&doc).expect("the schema serialises")
        );
        return;
    }
    println!(
        "schema version {}; services under fleet/<run>/, iceoryx2 prefix fleet_<run>_",
        ipc_types::SCHEMA_VERSION
    );
    for p in payloads {
        println!("\n{} ({} bytes, align {})", p.type_name, p.size, p.align);
        for f in p.fields {
            println!("  {:>5}  {:<22} {}", f.offset, f.name, f.ty);
        }
    }
}
