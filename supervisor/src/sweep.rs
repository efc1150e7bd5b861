//! `fleet sweep`: the same scenario over a range of seeds, runs in parallel where the machine
//! allows, one `fleet run` process per seed (each a full supervisor with its own fleet, so a
//! failing run cannot take the others down), then `sweep.csv` and `sweep.json`.

use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};

use crate::children::{self, ChildProc, Role};

/// A seed range `A..B`, both ends included (SPEC §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seeds {
    /// First seed.
    pub first: u64,
    /// Last seed (included).
    pub last: u64,
}

impl std::str::FromStr for Seeds {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?}: a seed range is A..B with A <= B, both included, e.g. 1..100");
        let (a, b) = s.split_once("..").ok_or_else(bad)?;
        let first: u64 = a.trim().parse().map_err(|_| bad())?;
        let last: u64 = b.trim().parse().map_err(|_| bad())?;
        if first > last {
            return Err(bad());
        }
        Ok(Seeds { first, last })
    }
}

/// What to sweep.
#[derive(Debug, Clone)]
pub struct SweepSpec {
    /// Scenario file or built-in name.
    pub scenario: String,
    /// Seeds.
    pub seeds: Seeds,
    /// Extra arguments for every `fleet run` (controller, --set ...).
    pub run_args: Vec<String>,
    /// Output folder.
    pub out: PathBuf,
    /// Runs at once.
    pub jobs: usize,
    /// No progress line.
    pub quiet: bool,
}

/// One run's row of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Seed.
    pub seed: u64,
    /// The run's summary (null when the run left none).
    pub summary: Value,
    /// Exit code of the run.
    pub exit_code: Option<i32>,
}

/// The columns of `sweep.csv`.
pub const CSV_HEADER: &str = "seed,controller,all_reached,time_to_source_s,normalised_time,consensus_time_s,min_pair_distance_m,collisions,obstacle_collisions,exit_code,unplanned_deaths";

fn cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The robots of a run that died without a fault that planned it (`crash`, `hang`: a fault
/// record with no injection time), `None` without a summary. Lockstep runs repeat tick for
/// tick, so on a loaded machine this is how a run that a timeout broke shows: a robot that
/// did not answer a tick within `lockstep_timeout_s` was declared dead (`hang`), and the run
/// is not the scenario's result.
pub fn unplanned_deaths(summary: &Value) -> Option<u64> {
    let faults = summary.get("faults")?.as_array()?;
    Some(
        faults
            .iter()
            .filter(|f| f["at_s"].is_null() && matches!(f["kind"].as_str(), Some("crash" | "hang")))
            .count() as u64,
    )
}

impl Row {
    fn csv(&self) -> String {
        let s = &self.summary;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            self.seed,
            cell(&s["controller"]),
            cell(&s["all_reached"]),
            cell(&s["time_to_source_s"]),
            cell(&s["normalised_time"]),
            cell(&s["consensus_time_s"]),
            cell(&s["min_pair_distance_m"]),
            cell(&s["collisions"]),
            cell(&s["obstacle_collisions"]),
            self.exit_code.map_or(String::new(), |c| c.to_string()),
            unplanned_deaths(s).map_or(String::new(), |n| n.to_string()),
        )
    }
}

/// The median and 90th percentile (nearest rank) of `v`, or nulls when empty.
pub fn median_p90(v: &mut [f64]) -> (Option<f64>, Option<f64>) {
    if v.is_empty() {
        return (None, None);
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    let median = if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        (v[v.len() / 2 - 1] + v[v.len() / 2]) / 2.0
    };
    (Some(median), Some(rank(0.9)))
}

/// `sweep.json` from the rows (SPEC §8: median and p90 over the successful runs only).
pub fn aggregate(rows: &[Row]) -> Value {
    let runs = rows.len();
    let ok: Vec<&Row> = rows
        .iter()
        .filter(|r| r.summary["all_reached"] == true)
        .collect();
    let mut nt: Vec<f64> = ok
        .iter()
        .filter_map(|r| r.summary["normalised_time"].as_f64())
        .collect();
    let mut tts: Vec<f64> = ok
        .iter()
        .filter_map(|r| r.summary["time_to_source_s"].as_f64())
        .collect();
    let mut ct: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.summary["consensus_time_s"].as_f64())
        .collect();
    let (nt_med, nt_p90) = median_p90(&mut nt);
    let (tts_med, tts_p90) = median_p90(&mut tts);
    let (ct_med, ct_p90) = median_p90(&mut ct);
    let min_pair = rows
        .iter()
        .filter_map(|r| r.summary["min_pair_distance_m"].as_f64())
        .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.min(d))));
    let sum = |k: &str| {
        rows.iter()
            .filter_map(|r| r.summary[k].as_u64())
            .sum::<u64>()
    };
    let failed = rows.iter().filter(|r| r.exit_code != Some(0)).count();
    json!({
        "runs": runs,
        "successful_runs": ok.len(),
        "success_rate": if runs == 0 { Value::Null } else { json!(ok.len() as f64 / runs as f64) },
        "normalised_time": {"median": nt_med, "p90": nt_p90, "count": nt.len()},
        "time_to_source_s": {"median": tts_med, "p90": tts_p90, "count": tts.len()},
        "consensus_time_s": {"median": ct_med, "p90": ct_p90, "count": ct.len()},
        "min_pair_distance_m": min_pair,
        "collisions": sum("collisions"),
        "obstacle_collisions": sum("obstacle_collisions"),
        "runs_with_collisions": rows.iter().filter(|r| r.summary["collisions"].as_u64().unwrap_or(0) > 0).count(),
        "runs_with_obstacle_collisions": rows.iter().filter(|r| r.summary["obstacle_collisions"].as_u64().unwrap_or(0) > 0).count(),
        "failed_runs": failed,
        "unplanned_deaths": rows.iter().filter_map(|r| unplanned_deaths(&r.summary)).sum::<u64>(),
        "runs_with_unplanned_deaths": rows.iter().filter(|r| unplanned_deaths(&r.summary).unwrap_or(0) > 0).count(),
        "controller": rows.first().map_or(Value::Null, |r| r.summary["controller"].clone()),
        "scenario": rows.first().map_or(Value::Null, |r| r.summary["scenario"].clone()),
        "robots": rows.first().map_or(Value::Null, |r| r.summary["robots"].clone()),
    })
}

/// Runs the sweep; returns the aggregate.
pub fn sweep(spec: &SweepSpec) -> Result<Value> {
    if spec.seeds.last - spec.seeds.first >= 100_000 {
        bail!("a sweep of more than 100000 seeds is surely a typo");
    }
    let runs_dir = spec.out.join("runs");
    std::fs::create_dir_all(&runs_dir)
        .with_context(|| format!("cannot create {}", runs_dir.display()))?;
    let fleet = std::env::current_exe().context("cannot find the fleet binary")?;
    let mut todo: VecDeque<u64> = (spec.seeds.first..=spec.seeds.last).collect();
    let total = todo.len();
    let mut running: Vec<(u64, ChildProc)> = Vec::new();
    let mut rows = Vec::with_capacity(total);
    let tty = !spec.quiet && std::io::stderr().is_terminal();
    while !todo.is_empty() || !running.is_empty() {
        if lifecycle_stop() {
            let mut kids: Vec<ChildProc> = running.drain(..).map(|(_, c)| c).collect();
            for c in &kids {
                c.signal(libc::SIGTERM);
            }
            children::stop_all(&mut kids, Duration::from_secs(5));
            bail!("interrupted");
        }
        while running.len() < spec.jobs.max(1) {
            let Some(seed) = todo.pop_front() else { break };
            let dir = seed_dir(&runs_dir, seed);
            let mut args = vec![
                "run".to_owned(),
                spec.scenario.clone(),
                "--seed".to_owned(),
                seed.to_string(),
                "--out".to_owned(),
                dir.display().to_string(),
                "--quiet".to_owned(),
                "--no-plots".to_owned(),
            ];
            args.extend(spec.run_args.iter().cloned());
            running.push((seed, children::spawn(Role::Run(seed), &fleet, &args)?));
        }
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].1.poll_exit() {
                let (seed, _) = running.swap_remove(i);
                rows.push(row(seed, &seed_dir(&runs_dir, seed), status));
                if tty {
                    let reached = rows
                        .iter()
                        .filter(|r| r.summary["all_reached"] == true)
                        .count();
                    let _ = write!(
                        std::io::stderr(),
                        "\r  sweep: {}/{} runs done, {} reached the source ",
                        rows.len(),
                        total,
                        reached
                    );
                }
            } else {
                i += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if tty {
        let _ = writeln!(std::io::stderr());
    }
    rows.sort_by_key(|r| r.seed);
    let mut csv = String::from(CSV_HEADER);
    csv.push('\n');
    for r in &rows {
        csv.push_str(&r.csv());
        csv.push('\n');
    }
    std::fs::write(spec.out.join("sweep.csv"), csv)?;
    let agg = aggregate(&rows);
    std::fs::write(
        spec.out.join("sweep.json"),
        serde_json::to_string_pretty(&agg)? + "\n",
    )?;
    Ok(agg)
}

fn lifecycle_stop() -> bool {
    ipc_types::lifecycle::termination_requested()
}

fn seed_dir(runs: &Path, seed: u64) -> PathBuf {
    runs.join(format!("seed-{seed}"))
}

fn row(seed: u64, dir: &Path, status: ExitStatus) -> Row {
    let summary = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null);
    Row {
        seed,
        summary,
        exit_code: status.code(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_ranges_include_both_ends() {
        let s: Seeds = "1..100".parse().unwrap();
        assert_eq!((s.first, s.last), (1, 100));
        assert!("5..4".parse::<Seeds>().is_err());
        assert!("1-4".parse::<Seeds>().is_err());
        let one: Seeds = "7..7".parse().unwrap();
        assert_eq!(one.last - one.first + 1, 1);
    }

    #[test]
    fn median_and_p90_use_the_successful_runs_only() {
        let mk = |seed, reached: bool, nt: Option<f64>| Row {
            seed,
            summary: json!({"all_reached": reached, "normalised_time": nt, "collisions": 1,
                            "obstacle_collisions": 0, "min_pair_distance_m": 0.2 + seed as f64}),
            exit_code: Some(0),
        };
        let rows = vec![
            mk(1, true, Some(1.0)),
            mk(2, true, Some(3.0)),
            mk(3, false, None),
            mk(4, true, Some(2.0)),
        ];
        let a = aggregate(&rows);
        assert_eq!(a["runs"], 4);
        assert_eq!(a["success_rate"], 0.75);
        assert_eq!(a["normalised_time"]["median"], 2.0);
        assert_eq!(a["normalised_time"]["p90"], 3.0);
        assert_eq!(a["normalised_time"]["count"], 3);
        assert_eq!(a["collisions"], 4);
        assert_eq!(a["min_pair_distance_m"], 1.2);
    }

    #[test]
    fn csv_rows_write_nulls_as_empty_cells() {
        let r = Row {
            seed: 3,
            summary: json!({"controller": "esc", "all_reached": false, "time_to_source_s": null,
                            "normalised_time": null, "consensus_time_s": null,
                            "min_pair_distance_m": 0.5, "collisions": 0, "obstacle_collisions": 2}),
            exit_code: Some(0),
        };
        assert_eq!(r.csv(), "3,esc,false,,,,0.5,0,2,0,");
        let died = Row {
            summary: json!({"faults": [
                {"kind": "hang", "robot": 1, "at_s": null},
                {"kind": "kill", "robot": 2, "at_s": 1.0},
                {"kind": "crash", "robot": 0, "at_s": null},
            ]}),
            ..r.clone()
        };
        assert!(died.csv().ends_with(",2"), "{}", died.csv());
        let a = aggregate(&[r.clone(), died]);
        assert_eq!(a["unplanned_deaths"], 2);
        assert_eq!(a["runs_with_unplanned_deaths"], 1);
        assert_eq!(CSV_HEADER.split(',').count(), r.csv().split(',').count());
    }
}
