//! `fleet bench scale`: lockstep throughput of real fleet runs against the machine's own
//! ceiling, per team size, in one invocation.
//!
//! For each size N: a real `fleet run` of a paper-3-like scenario with N robots (in this
//! process, as `fleet run` does it, recording off unless `--record`), and then the bare
//! lockstep loop of `fleet-bench-peer raw-world` / `raw-robot` with the same number of
//! processes, the same neighbour sets, the same payloads and the same wake-ups, without
//! physics, control, validation, truth or recording. A sampler thread reads the world's and
//! robot 0's peak resident memory and counts the run's files while each runs.
//!
//! The neighbour sets of `range` change as the robots move (they seek one source and gather).
//! So for `range` one more, untimed, run of the same scenario records every tick's poses
//! (lockstep: the robots move exactly as in the timed runs), and the raw loop replays the near
//! table of every tick from it, subscribing and unsubscribing as the fleet's robots do: that is
//! `raw_ticks_per_s`, the ceiling for this fleet's shape as it changes. The raw loop over the
//! tick-0 sets, which never change, runs beside it: `raw_static_ticks_per_s`. With `all` and
//! `ring` the sets never change, and the two are one.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use ipc_types::ids::RunId;
use ipc_types::scenario::{ControllerKind, Scenario, Topology};
use ipc_types::services;
use serde_json::{json, Value};

use super::procs::{spawn_peer, wait_all, Peaks, Sampler};
use crate::children::Role;
use crate::cleanup;
use crate::run::{self, RunOptions};

/// How often the sampler looks.
const SAMPLE_EVERY: Duration = Duration::from_millis(100);
/// Raw-loop ticks run before timing.
const RAW_WARMUP: u64 = 100;

/// What to measure.
#[derive(Debug, Clone)]
pub struct ScaleSpec {
    /// Team sizes.
    pub robots: Vec<u32>,
    /// Topology.
    pub topology: Topology,
    /// Write trajectory.csv in the real runs.
    pub record: bool,
    /// Sim time of each real run, s.
    pub duration_s: f64,
    /// Run the raw loop too.
    pub raw: bool,
    /// Keep the real runs' folders here (else a temporary folder, removed).
    pub keep: Option<PathBuf>,
    /// Turns of real run and raw loop per size.
    pub rounds: u32,
    /// Also a real run split over two hosts on this machine, per round.
    pub split: bool,
    /// Spin-then-block, microseconds (0: block at once), in the real runs and the raw loop.
    pub spin_us: u32,
    /// The real runs' controller.
    pub controller: ControllerKind,
}

/// Runs every size and returns one JSON object per size.
pub fn measure(spec: &ScaleSpec, mut progress: impl FnMut(&Value)) -> Result<Vec<Value>> {
    let tmp = std::env::temp_dir().join(format!("fleet-bench-scale-{}", std::process::id()));
    let base = spec.keep.clone().unwrap_or_else(|| tmp.clone());
    std::fs::create_dir_all(&base)?;
    let mut rows = Vec::new();
    for &n in &spec.robots {
        let row = one_size(spec, n, &base).unwrap_or_else(|e| {
            json!({
                "robots": n,
                "topology": spec.topology.as_str(),
                "error": format!("{e:#}"),
            })
        });
        progress(&row);
        rows.push(row);
    }
    if spec.keep.is_none() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    Ok(rows)
}

/// One real run's measurements.
struct RealRun {
    ticks_per_s: f64,
    startup_ms: Option<f64>,
    teardown_ms: Option<f64>,
    peaks: Peaks,
    links_heard: usize,
    mean_heard: f64,
    /// Split runs: the cross-host beacon latency (half round trip), ns.
    cross_host_p50_ns: Option<f64>,
    cross_host_p99_ns: Option<f64>,
}

fn real_run(scenario: &Scenario, dir: &Path, record: bool) -> Result<RealRun> {
    let opts = RunOptions {
        out: dir.join("run"),
        run_id: Some(RunId::generate()),
        quiet: true,
        robot_programs: Vec::new(),
        record,
        listen: String::new(),
    };
    measured_run(scenario, &opts)
}

/// The real run with the upper half of the robots on a second host, `b`, on this machine: its
/// own iceoryx2 prefix, a `fleet agent` started here, the run's Zenoh tunnel on loopback.
fn split_run(scenario: &Scenario, dir: &Path, record: bool) -> Result<RealRun> {
    let n = scenario.robots.count;
    let mut s = scenario.clone();
    s.hosts = vec![ipc_types::scenario::Host {
        name: "b".into(),
        home: false,
        robots: (n / 2..n).collect(),
    }];
    let run_id = RunId::generate();
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let fleet = crate::children::bin_dir().join("fleet");
    let run_arg = run_id.to_string();
    let args: Vec<String> = [
        "agent",
        "--connect",
        &endpoint,
        "--run",
        &run_arg,
        "--host",
        "b",
    ]
    .iter()
    .map(|a| (*a).to_owned())
    .collect();
    let mut agent = crate::children::spawn(Role::Agent, &fleet, &args)?;
    let opts = RunOptions {
        out: dir.join("split"),
        run_id: Some(run_id),
        quiet: true,
        robot_programs: Vec::new(),
        record,
        listen: endpoint,
    };
    let got = measured_run(&s, &opts);
    // The agent leaves on the run's end order; it is killed if it has not within the limit.
    let left = wait_all(std::slice::from_mut(&mut agent), Duration::from_secs(30));
    let got = got?;
    left.context("the split run's agent")?;
    Ok(got)
}

/// Runs `scenario` with `opts` and reads what `bench scale` reports off its summary.
fn measured_run(scenario: &Scenario, opts: &RunOptions) -> Result<RealRun> {
    let n = scenario.robots.count;
    let ticks = scenario.ticks();
    let run_id = opts.run_id.clone().expect("bench runs have their id");
    let sampler = Sampler::start(services::prefix(&run_id, None), SAMPLE_EVERY);
    let end = run::run(scenario, opts);
    let peaks = sampler.finish();
    let end = end?;
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(opts.out.join("summary.json"))
            .context("the run wrote no summary")?,
    )?;
    if end.code != 0 {
        return Err(anyhow!(
            "the fleet run failed: {}",
            summary["failure"].as_str().unwrap_or("?")
        ));
    }
    let wall = summary["wall_time_s"].as_f64().unwrap_or(f64::NAN);
    let links = summary["links"].as_array().cloned().unwrap_or_default();
    let delivered: u64 = links.iter().filter_map(|l| l["delivered"].as_u64()).sum();
    Ok(RealRun {
        ticks_per_s: ticks as f64 / wall,
        startup_ms: summary["startup_ms"].as_f64(),
        teardown_ms: end.teardown_ms,
        peaks,
        links_heard: links.len(),
        mean_heard: delivered as f64 / (ticks as f64 * n as f64),
        cross_host_p50_ns: summary["latency_cross_host_ns"]["p50"].as_f64(),
        cross_host_p99_ns: summary["latency_cross_host_ns"]["p99"].as_f64(),
    })
}

/// The median of some numbers (the mean of the middle two for an even count).
pub fn median(v: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    })
}

fn one_size(spec: &ScaleSpec, n: u32, base: &Path) -> Result<Value> {
    let mut scenario = super::paper3_like(n, spec.topology, spec.duration_s)?;
    scenario.supervisor.spin_us = spec.spin_us;
    scenario.controller.kind = spec.controller;
    let ticks = scenario.ticks();
    let dir = base.join(format!("{}-{n}", spec.topology.as_str()));
    std::fs::create_dir_all(&dir)?;
    // The real fleet and the raw loop take turns, so that a machine that gets busier slows
    // both alike; the medians are reported.
    let replay = if spec.raw && spec.topology == Topology::Range {
        Some(topology_run(&scenario, &dir)?)
    } else {
        None
    };
    let mut real = Vec::new();
    let mut raw = Vec::new();
    let mut raw_static = Vec::new();
    let mut split = Vec::new();
    for _ in 0..spec.rounds.max(1) {
        real.push(real_run(&scenario, &dir, spec.record)?);
        if spec.raw {
            raw.push(raw_loop(&scenario, &dir, ticks, replay.as_deref())?);
            if replay.is_some() {
                raw_static.push(raw_loop(&scenario, &dir, ticks, None)?);
            }
        }
        if spec.split && n >= 2 {
            split.push(split_run(&scenario, &dir, spec.record)?);
        }
    }
    let static_rows = if replay.is_some() { &raw_static } else { &raw };
    let mut row = row(spec, &scenario, &real, &raw, static_rows);
    if !split.is_empty() {
        let tps: Vec<f64> = split.iter().map(|r| r.ticks_per_s).collect();
        let pick = |f: &dyn Fn(&RealRun) -> Option<f64>| {
            median(&split.iter().filter_map(f).collect::<Vec<_>>())
        };
        row["split"] = json!({
            "hosts": 2,
            "robots_on_b": n - n / 2,
            "ticks_per_s": median(&tps),
            "ticks_per_s_rounds": tps,
            "startup_ms": pick(&|r| r.startup_ms),
            "teardown_ms": pick(&|r| r.teardown_ms),
            "cross_host_p50_ns": pick(&|r| r.cross_host_p50_ns),
            "cross_host_p99_ns": pick(&|r| r.cross_host_p99_ns),
        });
    }
    Ok(row)
}

/// The untimed run of `scenario` that records every tick's poses for the raw loop to replay;
/// returns its trajectory.csv.
fn topology_run(scenario: &Scenario, dir: &Path) -> Result<PathBuf> {
    let mut s = scenario.clone();
    s.record_every = 1;
    let out = dir.join("topology");
    let opts = RunOptions {
        out: out.clone(),
        run_id: Some(RunId::generate()),
        quiet: true,
        robot_programs: Vec::new(),
        record: true,
        listen: String::new(),
    };
    let end = run::run(&s, &opts).context("the topology run")?;
    if end.code != 0 {
        let failure = std::fs::read_to_string(out.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            .and_then(|v| v["failure"].as_str().map(str::to_owned))
            .unwrap_or_else(|| "no summary".into());
        return Err(anyhow!(
            "the topology run failed (exit {}): {failure}",
            end.code
        ));
    }
    Ok(out.join("trajectory.csv"))
}

/// One size's JSON object from its real runs, its raw loops over the neighbour sets as they
/// change (`raw`) and over the tick-0 sets (`raw_static`; the same loops where the sets do not
/// change) — the keys of `--json`.
fn row(
    spec: &ScaleSpec,
    scenario: &Scenario,
    real: &[RealRun],
    raw: &[(Value, Peaks)],
    raw_static: &[(Value, Peaks)],
) -> Value {
    let n = scenario.robots.count;
    let ticks = scenario.ticks();
    let tps: Vec<f64> = real.iter().map(|r| r.ticks_per_s).collect();
    let raw_tps: Vec<f64> = raw
        .iter()
        .filter_map(|(r, _)| r["ticks_per_s"].as_f64())
        .collect();
    let static_tps: Vec<f64> = raw_static
        .iter()
        .filter_map(|(r, _)| r["ticks_per_s"].as_f64())
        .collect();
    let ticks_per_s = median(&tps).unwrap_or(f64::NAN);
    let raw_median = median(&raw_tps);
    let static_median = median(&static_tps);
    let pick = |f: &dyn Fn(&RealRun) -> Option<f64>| {
        median(&real.iter().filter_map(f).collect::<Vec<_>>())
    };
    let max_peak =
        |f: &dyn Fn(&Peaks) -> Option<u64>| real.iter().filter_map(|r| f(&r.peaks)).max();
    let raw_peak = |f: &dyn Fn(&Peaks) -> Option<u64>| raw.iter().filter_map(|(_, p)| f(p)).max();
    let first_raw = raw.first().map(|(r, _)| r);
    json!({
        "robots": n,
        "topology": spec.topology.as_str(),
        "ticks_per_s": ticks_per_s,
        "raw_ticks_per_s": raw_median,
        "ratio": raw_median.map(|r| ticks_per_s / r),
        "spin_us": scenario.supervisor.spin_us,
        "controller": scenario.controller.kind.as_str(),
        "raw_static_ticks_per_s": static_median,
        "ratio_static": static_median.map(|r| ticks_per_s / r),
        "raw_static_ticks_per_s_rounds": static_tps,
        "raw_replayed": first_raw.map(|r| !r["replayed_ticks"].is_null()),
        "raw_distinct_links": first_raw.map(|r| r["distinct_links"].clone()),
        "rtf": ticks_per_s * scenario.dt_s,
        "startup_ms": pick(&|r| r.startup_ms),
        "teardown_ms": pick(&|r| r.teardown_ms),
        "robot_rss_kib": max_peak(&|p| p.robot_rss_kib),
        "world_rss_kib": max_peak(&|p| p.world_rss_kib),
        "shm_files": max_peak(&|p| Some(p.shm_files as u64)),
        "iox_files": max_peak(&|p| Some(p.iox_files as u64)),
        "ticks": ticks,
        "rounds": real.len(),
        "ticks_per_s_rounds": tps,
        "raw_ticks_per_s_rounds": raw_tps,
        "recorded": spec.record,
        "box_m": super::spread::box_side_m(n),
        "range_m": (spec.topology == Topology::Range).then_some(scenario.comms.range_m),
        "links_heard": real.iter().map(|r| r.links_heard).max(),
        "mean_heard": median(&real.iter().map(|r| r.mean_heard).collect::<Vec<_>>()),
        "raw_links": first_raw.map(|r| r["links"].clone()),
        "raw_startup_ms": median(&raw.iter().filter_map(|(r, _)| r["connected_ms"].as_f64()).collect::<Vec<_>>()),
        "raw_robot_rss_kib": raw_peak(&|p| p.robot_rss_kib),
        "raw_world_rss_kib": raw_peak(&|p| p.world_rss_kib),
        "raw_shm_files": raw_peak(&|p| Some(p.shm_files as u64)),
    })
}

/// The bare lockstep loop of `scenario`'s shape; returns the raw world's result and peaks.
pub fn raw_loop(
    scenario: &Scenario,
    dir: &Path,
    ticks: u64,
    replay: Option<&Path>,
) -> Result<(Value, Peaks)> {
    let n = scenario.robots.count as usize;
    let run = RunId::generate();
    let prefix = services::prefix(&run, None);
    let _lock = cleanup::RunLock::acquire(&prefix)?;
    let scen = dir.join("raw-scenario.toml");
    std::fs::write(&scen, toml::to_string(scenario)?)?;
    let out = dir.join("raw.json");
    let _ = std::fs::remove_file(&out);
    let sampler = Sampler::start(prefix.clone(), SAMPLE_EVERY);
    let s = |v: &str| v.to_owned();
    let mut kids = Vec::with_capacity(n + 1);
    let started = (|| -> Result<()> {
        let mut world = vec![
            s("raw-world"),
            s("--run"),
            run.to_string(),
            s("--robots"),
            n.to_string(),
            s("--ticks"),
            (ticks + RAW_WARMUP).to_string(),
            s("--warmup"),
            RAW_WARMUP.to_string(),
            s("--out"),
            out.display().to_string(),
            s("--scenario"),
            scen.display().to_string(),
            s("--spin-us"),
            scenario.supervisor.spin_us.to_string(),
        ];
        if let Some(p) = replay {
            world.extend([s("--replay"), p.display().to_string()]);
        }
        kids.push(spawn_peer(Role::World, &world)?);
        for i in 0..n {
            let mut robot = vec![
                s("raw-robot"),
                s("--run"),
                run.to_string(),
                s("--robot"),
                i.to_string(),
                s("--robots"),
                n.to_string(),
                s("--scenario"),
                scen.display().to_string(),
                s("--spin-us"),
                scenario.supervisor.spin_us.to_string(),
            ];
            if replay.is_some() {
                robot.push(s("--follow"));
            }
            kids.push(spawn_peer(Role::Robot(i as u32), &robot)?);
        }
        Ok(())
    })();
    let waited = wait_all(&mut kids, Duration::from_secs(600));
    let peaks = sampler.finish();
    cleanup::remove_prefix(&prefix);
    started?;
    waited?;
    let doc: Value = serde_json::from_str(
        &std::fs::read_to_string(&out).context("the raw world wrote no result")?,
    )?;
    Ok((doc, peaks))
}

/// The human-readable table.
pub fn table_header(split: bool) -> String {
    let split = if split {
        format!(" {:>10}", "2-host t/s")
    } else {
        String::new()
    };
    format!(
        "{:>6} {:>8} {:>10} {:>10} {:>6} {:>10} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6}{split}",
        "robots",
        "topology",
        "ticks/s",
        "raw t/s",
        "ratio",
        "static t/s",
        "ratio",
        "rtf",
        "start ms",
        "down ms",
        "robot KiB",
        "world KiB",
        "shm",
        "heard"
    )
}

/// One row of the table.
pub fn table_row(r: &Value) -> String {
    if let Some(e) = r["error"].as_str() {
        return format!(
            "{:>6} {:>8} error: {e}",
            r["robots"],
            r["topology"].as_str().unwrap_or("")
        );
    }
    let f = |k: &str, p: usize| r[k].as_f64().map_or("-".to_owned(), |v| format!("{v:.p$}"));
    let u = |k: &str| r[k].as_u64().map_or("-".to_owned(), |v| v.to_string());
    let split = r["split"]["ticks_per_s"]
        .as_f64()
        .map_or(String::new(), |v| format!(" {v:>10.0}"));
    format!(
        "{:>6} {:>8} {:>10} {:>10} {:>6} {:>10} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6}{split}",
        u("robots"),
        r["topology"].as_str().unwrap_or(""),
        f("ticks_per_s", 0),
        f("raw_ticks_per_s", 0),
        f("ratio", 2),
        f("raw_static_ticks_per_s", 0),
        f("ratio_static", 2),
        f("rtf", 1),
        f("startup_ms", 0),
        f("teardown_ms", 0),
        u("robot_rss_kib"),
        u("world_rss_kib"),
        u("shm_files"),
        f("mean_heard", 1),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_skip_what_is_not_a_number() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[f64::NAN, 5.0]), Some(5.0));
    }

    #[test]
    fn a_row_has_every_key_the_issue_names() {
        let spec = ScaleSpec {
            robots: vec![8],
            topology: Topology::All,
            record: false,
            duration_s: 1.0,
            raw: true,
            keep: None,
            rounds: 2,
            split: false,
            spin_us: 0,
            controller: ControllerKind::NmSsc,
        };
        let scenario = super::super::paper3_like(8, Topology::All, 1.0).unwrap();
        let peaks = Peaks {
            world_rss_kib: Some(12_000),
            robot_rss_kib: Some(11_000),
            shm_files: 200,
            iox_files: 400,
        };
        let real: Vec<RealRun> = [4000.0, 5000.0]
            .iter()
            .map(|&t| RealRun {
                ticks_per_s: t,
                startup_ms: Some(150.0),
                teardown_ms: Some(30.0),
                peaks,
                links_heard: 56,
                mean_heard: 7.0,
                cross_host_p50_ns: None,
                cross_host_p99_ns: None,
            })
            .collect();
        let raw = vec![
            (
                json!({"ticks_per_s": 6000.0, "links": 56, "connected_ms": 90.0}),
                peaks,
            ),
            (
                json!({"ticks_per_s": 5000.0, "links": 56, "connected_ms": 80.0}),
                peaks,
            ),
        ];
        let r = row(&spec, &scenario, &real, &raw, &raw);
        for key in [
            "robots",
            "topology",
            "ticks_per_s",
            "raw_ticks_per_s",
            "rtf",
            "startup_ms",
            "teardown_ms",
            "robot_rss_kib",
            "world_rss_kib",
            "shm_files",
        ] {
            assert!(!r[key].is_null(), "{key} in {r}");
        }
        assert_eq!(r["robots"], 8);
        assert_eq!(r["topology"], "all");
        assert_eq!(r["ticks_per_s"], 4500.0);
        assert_eq!(r["raw_ticks_per_s"], 5500.0);
        assert!((r["rtf"].as_f64().unwrap() - 45.0).abs() < 1e-9);
        assert_eq!(r["shm_files"], 200);
    }
}
