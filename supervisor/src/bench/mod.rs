//! `fleet bench`: benchmarks that print numbers (never tests that assert a wall time).
//!
//! - `latency`: one-way latency of the fleet's beacon path against raw iceoryx2 (event
//!   wake-up and busy-polling) and a Unix socket ([`latency`]);
//! - `scale`: lockstep ticks per second of real runs against a bare raw-iceoryx2 loop of the
//!   same shape, with start-up, teardown, memory and file counts ([`scale`]);
//! - `step`: the pure hot path, ns per robot ([`step`]);
//! - `alloc`: heap allocations per tick of the running robot and world ([`alloc`]).
//!
//! The processes these start are `fleet-bench-peer` (the `bench` crate), next to `fleet`.
//! docs/benchmarks.md has the numbers and how they were taken.

mod alloc;
mod latency;
mod procs;
mod scale;
mod spread;
mod stats;
mod step;

use anyhow::{anyhow, Result};
use clap::Subcommand;
use ipc_types::scenario::{ControllerKind, Scenario, Topology};

/// The benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCmd {
    /// One-way latency: the fleet's beacon path, raw iceoryx2, raw iceoryx2 busy-polling, a Unix socket.
    Latency {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Samples per path (after warm-up).
        #[arg(long, default_value_t = 10_000)]
        samples: u64,
        /// Rounds the paths take turns in (fresh processes each).
        #[arg(long, default_value_t = 4)]
        rounds: u64,
        /// Pause between two messages, µs.
        #[arg(long, default_value_t = 1000)]
        interval_us: u64,
        /// Messages thrown away at the start of each round.
        #[arg(long, default_value_t = 200)]
        warmup: u64,
    },
    /// Lockstep throughput per team size, against a bare raw-iceoryx2 loop of the same shape.
    Scale {
        /// Team sizes.
        #[arg(long, value_delimiter = ',', default_value = "1,3,7,16,32,64,128")]
        robots: Vec<u32>,
        /// Topology: all, ring or range (about six neighbours each).
        #[arg(long, default_value = "range", value_parser = parse_topology)]
        topology: Topology,
        /// Record the real runs as `fleet run` does: trajectory.csv and run.mcap (off by default).
        #[arg(long)]
        record: bool,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Sim time of each real run, seconds.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Skip the raw loop.
        #[arg(long)]
        no_raw: bool,
        /// Keep each real run's folder (summary.json, …) under DIR.
        #[arg(long, value_name = "DIR")]
        keep: Option<std::path::PathBuf>,
        /// Real runs and raw loops per size, taking turns; medians are reported.
        #[arg(long, default_value_t = 3)]
        rounds: u32,
        /// Also run each size (from 2 robots) split over two hosts on this machine: the upper
        /// half of the robots on host `b` (its own iceoryx2 prefix, a local `fleet agent`, the
        /// run's Zenoh tunnel on loopback), reported beside the one-host figure.
        #[arg(long)]
        split: bool,
        /// Spin-then-block: the world and the robots of the real runs (`supervisor.spin_us`)
        /// and the processes of the raw loop poll this many microseconds before they block.
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(..=i64::from(ipc_types::scenario::MAX_SPIN_US)))]
        spin_us: u32,
        /// The real runs' controller: esc, nm-ssc (paper-3's, the default) or gradient. The
        /// raw loop runs none, so this shows what the controller's step costs a tick.
        #[arg(long, default_value = "nm-ssc", value_parser = parse_controller)]
        controller: ControllerKind,
    },
    /// The pure hot path: ns per robot of a controller step and of a world step.
    Step {
        /// Team sizes.
        #[arg(long, value_delimiter = ',', default_value = "3,16,64,128")]
        robots: Vec<u32>,
        /// Topologies.
        #[arg(long, value_delimiter = ',', default_value = "all,range", value_parser = parse_topology)]
        topology: Vec<Topology>,
        /// Ticks timed per measurement.
        #[arg(long, default_value_t = 1000)]
        ticks: u64,
        /// Controllers to time (all three unless given), e.g. `--controller nm-ssc` to profile
        /// one alone.
        #[arg(long, value_delimiter = ',', default_value = "esc,nm-ssc,gradient", value_parser = parse_controller)]
        controller: Vec<ControllerKind>,
        /// Before each timed controller step, write one byte of every cache line of a buffer
        /// this many KiB large (0: off), so that the step finds its data and code out of the
        /// caches and TLB, as it does in the fleet after the other processes had the core
        /// (docs/benchmarks.md, "Stop 24: the step cold").
        #[arg(long, default_value_t = 0)]
        evict_kib: u32,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Heap allocations per tick of the running robot and world processes.
    Alloc {
        /// Team size.
        #[arg(long, default_value_t = 8)]
        robots: u32,
        /// Topology.
        #[arg(long, default_value = "range", value_parser = parse_topology)]
        topology: Topology,
        /// Sim time of the run, seconds.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Run id of the counted run (generated when absent).
        #[arg(long)]
        run_id: Option<String>,
    },
}

/// The one of `all` whose `name` is `s`, else an error naming `what` and every name.
fn by_name<T: Copy>(
    s: &str,
    all: &[T],
    name: fn(T) -> &'static str,
    what: &str,
) -> Result<T, String> {
    all.iter().copied().find(|&t| name(t) == s).ok_or_else(|| {
        let names: Vec<_> = all.iter().map(|&t| name(t)).collect();
        let (last, rest) = names.split_last().map_or(("", &[][..]), |(l, r)| (*l, r));
        format!("{s:?}: the {what} is {} or {last}", rest.join(", "))
    })
}

fn parse_controller(s: &str) -> Result<ControllerKind, String> {
    by_name(
        s,
        &ControllerKind::ALL,
        ControllerKind::as_str,
        "controller",
    )
}

fn parse_topology(s: &str) -> Result<Topology, String> {
    use Topology::{All, Range, Ring};
    by_name(s, &[All, Ring, Range], Topology::as_str, "topology")
}

/// paper-3 with `robots` robots spread at paper-3's density, `topology` (with
/// [`spread::range_m`] for `range`) and `duration_s` of sim time; checked.
pub fn paper3_like(robots: u32, topology: Topology, duration_s: f64) -> Result<Scenario> {
    let (file, text) = crate::scenario_file::read("paper-3").map_err(|e| anyhow!("{e}"))?;
    let mut s = crate::scenario_file::parse(&file, &text, &[])
        .map_err(|e| anyhow!("{}", e.first().map(ToString::to_string).unwrap_or_default()))?;
    let side = spread::box_side_m(robots);
    s.name = format!("bench-{}-{robots}", topology.as_str());
    s.robots.count = robots;
    s.robots.init_box = [[-side / 2.0, side / 2.0], [-side / 2.0, side / 2.0]];
    s.comms.topology = topology;
    if topology == Topology::Range {
        s.comms.range_m = spread::range_m(robots, side);
    }
    s.duration_s = duration_s;
    if let Some(p) = s.problems().first() {
        return Err(anyhow!("{}: {}", p.path, p.message));
    }
    Ok(s.resolved())
}

/// Runs a benchmark.
pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd {
        BenchCmd::Latency {
            json,
            samples,
            rounds,
            interval_us,
            warmup,
        } => {
            let spec = latency::LatencySpec {
                samples,
                rounds,
                warmup,
                interval_us,
            };
            let doc = latency::measure(&spec)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&doc)?);
            } else {
                print!("{}", latency::table(&doc));
            }
        }
        BenchCmd::Scale {
            robots,
            topology,
            record,
            json,
            duration,
            no_raw,
            keep,
            rounds,
            split,
            spin_us,
            controller,
        } => {
            let spec = scale::ScaleSpec {
                split,
                spin_us,
                controller,
                robots,
                topology,
                record,
                duration_s: duration,
                raw: !no_raw,
                keep,
                rounds,
            };
            if !json {
                println!("{}", scale::table_header(spec.split));
            }
            let rows = scale::measure(&spec, |row| {
                if !json {
                    println!("{}", scale::table_row(row));
                }
            })?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            }
        }
        BenchCmd::Step {
            robots,
            topology,
            ticks,
            controller,
            evict_kib,
            json,
        } => {
            let rows = step::measure(&robots, &topology, ticks, &controller, evict_kib)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", step::table(&rows));
            }
        }
        BenchCmd::Alloc {
            robots,
            topology,
            duration,
            run_id,
        } => {
            let doc = alloc::measure(robots, topology, duration, run_id.as_deref())?;
            println!("{}", serde_json::to_string_pretty(&doc)?);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper3_like_scenarios_are_valid_from_one_to_256_robots() {
        for n in [1, 3, 8, 64, 256] {
            for t in [Topology::All, Topology::Range] {
                let s = paper3_like(n, t, 1.0).unwrap();
                assert_eq!(s.robots.count, n);
                assert!(s.start_states().is_ok(), "{n} {t:?}");
            }
        }
        let s = paper3_like(64, Topology::Range, 1.0).unwrap();
        assert!((s.comms.range_m - spread::range_m(64, spread::box_side_m(64))).abs() < 1e-12);
    }

    #[test]
    fn topologies_parse_by_name() {
        assert_eq!(parse_topology("range"), Ok(Topology::Range));
        assert!(parse_topology("mesh").is_err());
        for t in [Topology::All, Topology::Ring, Topology::Range] {
            assert_eq!(parse_topology(t.as_str()), Ok(t));
        }
    }
}
