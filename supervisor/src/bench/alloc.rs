//! `fleet bench alloc`: heap allocations on the per-tick path of the real robot and world
//! processes once running.
//!
//! One `fleet run` with `fleet-world` and `fleet-robot` replaced (through `FLEET_BIN_DIR`) by
//! scripts that start the same shells inside `fleet-bench-peer counted-world` /
//! `counted-robot`, whose global allocator counts. Both count per tick through their shell's
//! `before_tick` hook, from their `warmup`-th tick on, and report a histogram of allocations
//! per tick, which this command merges over the robots and prints beside the number of samples
//! each process loans from iceoryx2 per tick (iceoryx2 0.10 boxes one small shared state per
//! loan, see docs/benchmarks.md).

use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use anyhow::{bail, Context, Result};
use ipc_types::scenario::Topology;
use serde_json::{json, Value};

use super::procs::peer_bin;

/// Runs the check; returns the report.
pub fn measure(
    robots: u32,
    topology: Topology,
    duration_s: f64,
    run_id: Option<&str>,
) -> Result<Value> {
    let dir = std::env::temp_dir().join(format!("fleet-bench-alloc-{}", std::process::id()));
    let result = one_run(robots, topology, duration_s, run_id, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn wrapper(path: &Path, role: &str, report: &Path) -> Result<()> {
    let text = format!(
        "#!/bin/sh\n# fleet bench alloc: the real {role} shell inside the counting bench peer.\nexec '{}' counted-{role} --report '{}' \"$@\"\n",
        peer_bin().display(),
        report.display()
    );
    std::fs::write(path, text)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))?;
    Ok(())
}

/// Adds a per-tick histogram (`{"allocations": ticks}`) into `into`.
pub fn merge_histogram(into: &mut BTreeMap<String, u64>, hist: &Value) {
    if let Some(h) = hist.as_object() {
        for (k, v) in h {
            *into.entry(k.clone()).or_default() += v.as_u64().unwrap_or(0);
        }
    }
}

fn one_run(
    robots: u32,
    topology: Topology,
    duration_s: f64,
    run_id: Option<&str>,
    dir: &Path,
) -> Result<Value> {
    let bin = dir.join("bin");
    let report = dir.join("report");
    std::fs::create_dir_all(&bin)?;
    std::fs::create_dir_all(&report)?;
    wrapper(&bin.join("fleet-world"), "world", &report)?;
    wrapper(&bin.join("fleet-robot"), "robot", &report)?;
    let s = super::paper3_like(robots, topology, duration_s)?;
    let scen = dir.join("scenario.toml");
    std::fs::write(&scen, toml::to_string(&s)?)?;
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    cmd.args(["run", &scen.display().to_string(), "--out"])
        .arg(dir.join("out"))
        .args(["--no-record", "--quiet"]);
    if let Some(id) = run_id {
        cmd.args(["--run-id", id]);
    }
    let status = cmd
        .env("FLEET_BIN_DIR", &bin)
        .status()
        .context("cannot start fleet run")?;
    if !status.success() {
        bail!("the counted fleet run failed ({status})");
    }
    let read = |name: &str| -> Result<Value> {
        let p = report.join(name);
        Ok(serde_json::from_str(
            &std::fs::read_to_string(&p).with_context(|| format!("no report {}", p.display()))?,
        )?)
    };
    let world = read("world.json")?;
    let mut hist = BTreeMap::new();
    let (mut allocs, mut ticks, mut max) = (0u64, 0u64, 0u64);
    let mut rss = None;
    for i in 0..robots {
        let r = read(&format!("robot-{i}-0.json"))?;
        merge_histogram(&mut hist, &r["per_tick_histogram"]);
        allocs += r["allocs"].as_u64().unwrap_or(0);
        ticks += r["ticks"].as_u64().unwrap_or(0);
        max = max.max(r["max_allocs_per_tick"].as_u64().unwrap_or(0));
        rss = rss.or_else(|| r["rss_kib"].as_u64());
    }
    Ok(json!({
        "robots": robots,
        "topology": topology.as_str(),
        "ticks": s.ticks(),
        "world": {
            "counted_ticks": world["ticks"],
            "allocs": world["allocs"],
            "per_tick_histogram": world["per_tick_histogram"],
            "max_allocs_per_tick": world["max_allocs_per_tick"],
            "iceoryx2_loans_per_tick": robots + 2,
            "rss_kib": world["rss_kib"],
        },
        "robot": {
            "counted_ticks": ticks,
            "allocs": allocs,
            "per_tick_histogram": hist,
            "max_allocs_per_tick": max,
            "iceoryx2_loans_per_tick": 2,
            "rss_kib": rss,
        },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_merge_by_allocation_count() {
        let mut h = BTreeMap::new();
        merge_histogram(&mut h, &json!({"2": 90, "4": 1}));
        merge_histogram(&mut h, &json!({"2": 10, "63+": 2}));
        merge_histogram(&mut h, &Value::Null);
        assert_eq!(h.get("2"), Some(&100));
        assert_eq!(h.get("4"), Some(&1));
        assert_eq!(h.get("63+"), Some(&2));
    }
}
