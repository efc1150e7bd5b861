//! `fleet bench step`: the pure hot path in ns per robot — one controller step of each
//! controller and one world step (sense for every robot, then truth and integration) — at a
//! few team sizes, measured by `fleet-bench-peer step` in a closed loop without iceoryx2.

use std::time::Duration;

use anyhow::{Context, Result};
use ipc_types::scenario::{ControllerKind, Topology};
use serde_json::Value;

use super::procs::{spawn_peer, wait_all};
use crate::children::Role;

/// Runs the micro-benchmarks; one JSON object per (size, topology, controller).
pub fn measure(
    robots: &[u32],
    topologies: &[Topology],
    ticks: u64,
    controllers: &[ControllerKind],
    evict_kib: u32,
) -> Result<Vec<Value>> {
    let dir = std::env::temp_dir().join(format!("fleet-bench-step-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    let result = (|| -> Result<()> {
        for &topology in topologies {
            for &n in robots {
                let s = super::paper3_like(n, topology, 1.0)?;
                let name = format!("{}-{n}", topology.as_str());
                let scen = dir.join(format!("{name}.toml"));
                std::fs::write(&scen, toml::to_string(&s)?)?;
                let out = dir.join(format!("{name}.json"));
                let kinds: Vec<&str> = controllers.iter().map(|k| k.as_str()).collect();
                let args: Vec<String> = vec![
                    "step".into(),
                    "--scenario".into(),
                    scen.display().to_string(),
                    "--ticks".into(),
                    ticks.to_string(),
                    "--out".into(),
                    out.display().to_string(),
                    "--controller".into(),
                    kinds.join(","),
                    "--evict-kib".into(),
                    evict_kib.to_string(),
                ];
                let mut kids = vec![spawn_peer(Role::Robot(0), &args)?];
                wait_all(&mut kids, Duration::from_secs(900))?;
                let doc: Value = serde_json::from_str(
                    &std::fs::read_to_string(&out).context("the step benchmark wrote no result")?,
                )?;
                for mut row in doc.as_array().cloned().unwrap_or_default() {
                    row["topology"] = Value::from(topology.as_str());
                    rows.push(row);
                }
            }
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result.map(|()| rows)
}

/// The human-readable table.
pub fn table(rows: &[Value]) -> String {
    let mut s = format!(
        "{:>6} {:>8} {:>9} {:>10} {:>16} {:>14} {:>13}\n",
        "robots",
        "topology",
        "controller",
        "neighbours",
        "controller ns/r",
        "world ns/r",
        "allocs/tick"
    );
    for r in rows {
        let f = |k: &str, p: usize| r[k].as_f64().map_or("-".to_owned(), |v| format!("{v:.p$}"));
        let allocs = r["controller_allocs_per_tick"].as_f64().unwrap_or(f64::NAN)
            + r["world_allocs_per_tick"].as_f64().unwrap_or(f64::NAN);
        s += &format!(
            "{:>6} {:>8} {:>9} {:>10} {:>16} {:>14} {:>13}\n",
            r["robots"],
            r["topology"].as_str().unwrap_or(""),
            r["controller"].as_str().unwrap_or(""),
            f("mean_neighbours", 1),
            f("controller_ns_per_robot", 0),
            f("world_ns_per_robot", 0),
            format!("{allocs:.2}"),
        );
    }
    s
}
