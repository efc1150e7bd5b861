//! `fleet bench`: the numbers come out with the keys docs/benchmarks.md names, the running
//! robot and world make no heap allocation per tick beyond iceoryx2's own, and realtime runs
//! account for every tick's deadline. No test here asserts a wall time: benchmarks print
//! numbers, tests check what can be checked on any machine.

use std::collections::BTreeMap;

use crate::support::*;

fn bench_json(args: &[&str]) -> serde_json::Value {
    let out = run_fleet(args);
    assert!(
        out.status.success(),
        "fleet {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the benchmark prints JSON")
}

fn histogram(v: &serde_json::Value) -> BTreeMap<String, u64> {
    v.as_object()
        .expect("a histogram object")
        .iter()
        .map(|(k, n)| (k.clone(), n.as_u64().unwrap()))
        .collect()
}

/// The real robot and world shells run inside `fleet-bench-peer`, whose global allocator
/// counts every allocation between two ticks once running. A robot loans its beacon and its
/// command each tick (and its two statistics samples every 100th tick), the world one sense
/// frame per robot, the links and the truth; with iceoryx2's `ipc::Service` each loan
/// allocated once (its per-sample state), with the fleet's `FleetIpc` none does. Any
/// allocation on the per-tick path, the fleet's or iceoryx2's, makes this test fail.
#[test]
fn the_running_robot_and_world_allocate_nothing_per_tick() {
    let id = run_id();
    let robots = 4u64;
    let doc = bench_json(&[
        "bench",
        "alloc",
        "--robots",
        "4",
        "--topology",
        "all",
        "--duration",
        "3",
        "--run-id",
        &id,
    ]);
    // The loans are still made (a sense frame per robot, links, truth; beacon and command),
    // but iceoryx2's per-sample state comes from recycled blocks (ipc_types::service).
    assert_eq!(doc["world"]["iceoryx2_loans_per_tick"], robots + 2);
    assert_eq!(doc["robot"]["iceoryx2_loans_per_tick"], 2);
    assert!(
        doc["world"]["counted_ticks"].as_u64().unwrap() > 100,
        "{doc}"
    );
    let world = histogram(&doc["world"]["per_tick_histogram"]);
    assert_eq!(
        world.keys().collect::<Vec<_>>(),
        vec!["0"],
        "world allocations per tick: {doc}"
    );
    let ticks = doc["robot"]["counted_ticks"].as_u64().unwrap();
    assert!(ticks > 100 * robots, "{doc}");
    // Every robot tick, the statistics ticks (every 100th: two more loans) included.
    let robot = histogram(&doc["robot"]["per_tick_histogram"]);
    assert_eq!(
        robot.keys().collect::<Vec<_>>(),
        vec!["0"],
        "robot allocations per tick: {doc}"
    );
    assert_eq!(doc["robot"]["allocs"], 0, "{doc}");
    assert!(processes_of_run(&id).is_empty());
    assert!(shm_files(&id).is_empty(), "{:?}", shm_files(&id));
}

#[test]
fn bench_latency_prints_the_four_paths_quantiles() {
    let doc = bench_json(&[
        "bench",
        "latency",
        "--json",
        "--samples",
        "200",
        "--rounds",
        "1",
        "--warmup",
        "20",
        "--interval-us",
        "200",
    ]);
    for path in [
        "fleet_ns",
        "raw_iceoryx2_ns",
        "raw_iceoryx2_busy_ns",
        "uds_ns",
    ] {
        for q in ["p50", "p99", "p999", "max"] {
            assert!(doc[path][q].as_u64().is_some(), "{path}.{q}: {doc}");
        }
        assert!(doc[path]["p50"].as_u64() <= doc[path]["max"].as_u64());
    }
}

#[test]
fn bench_scale_prints_a_row_per_size_with_recording_and_the_controller_asked_for() {
    let keep = out_dir(&run_id());
    let doc = bench_json(&[
        "bench",
        "scale",
        "--robots",
        "1,3",
        "--topology",
        "range",
        "--duration",
        "0.5",
        "--rounds",
        "1",
        "--record",
        "--controller",
        "gradient",
        "--json",
        "--keep",
        keep.to_str().unwrap(),
    ]);
    let rows = doc.as_array().expect("a list");
    assert_eq!(rows.len(), 2, "{doc}");
    for (row, n) in rows.iter().zip([1, 3]) {
        assert_eq!(row["robots"], n, "{row}");
        assert_eq!(row["topology"], "range");
        for k in [
            "ticks_per_s",
            "raw_ticks_per_s",
            "rtf",
            "startup_ms",
            "teardown_ms",
        ] {
            assert!(row[k].as_f64().is_some(), "{k}: {row}");
        }
        // Sampled every 100 ms while the run lasts: a short run on a busy machine may end
        // between two samples, so these may be null, but the keys are always there.
        for k in ["robot_rss_kib", "world_rss_kib", "shm_files"] {
            let v = row.get(k).unwrap_or_else(|| panic!("{k} missing: {row}"));
            assert!(v.is_null() || v.as_u64().is_some(), "{k}: {row}");
        }
        assert_eq!(row["recorded"], true);
        // `range` sets change as the robots move: the raw loop replays them from an untimed
        // recorded run, and the loop over the tick-0 sets runs beside it.
        assert_eq!(row["raw_replayed"], true, "{row}");
        assert!(row["raw_static_ticks_per_s"].as_f64().is_some(), "{row}");
        assert!(row["ratio_static"].as_f64().is_some(), "{row}");
        let distinct = row["raw_distinct_links"].as_u64().expect("distinct links");
        assert!(distinct >= row["raw_links"].as_u64().unwrap(), "{row}");
        let topology = keep.join(format!("range-{n}")).join("topology");
        assert!(
            topology.join("trajectory.csv").exists(),
            "{}",
            topology.display()
        );
        let run = keep.join(format!("range-{n}")).join("run");
        assert!(run.join("trajectory.csv").exists(), "{}", run.display());
        assert!(run.join("run.mcap").exists(), "{}", run.display());
        // The real run had the controller asked for.
        assert_eq!(row["controller"], "gradient", "{row}");
        assert_eq!(summary(&run)["controller"], "gradient");
    }
}

#[test]
fn a_realtime_summary_accounts_for_every_ticks_deadline_and_lateness() {
    let id = run_id();
    let out = out_dir(&id);
    let status = fleet(&[
        "run",
        "paper-3",
        "--mode",
        "realtime",
        "--duration",
        "1",
        "--no-record",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
    ])
    .status()
    .unwrap();
    assert!(status.success());
    let s = summary(&out);
    let rt = &s["realtime"];
    let ticks = rt["ticks"].as_u64().expect("realtime.ticks");
    assert_eq!(ticks, s["ticks"].as_u64().unwrap(), "{rt}");
    assert_eq!(rt["deadline_misses"], s["deadline_misses"]);
    assert!(rt["ticks_with_deadline_misses"].as_u64().unwrap() <= ticks);
    let hist = rt["tick_lateness_ns"]["histogram"].as_array().unwrap();
    let counted: u64 = hist.iter().map(|b| b[1].as_u64().unwrap()).sum();
    assert_eq!(
        counted, ticks,
        "every tick is in the lateness histogram: {rt}"
    );
    for q in ["p50", "p99", "p999", "max"] {
        assert!(rt["tick_lateness_ns"][q].as_u64().is_some(), "{q}: {rt}");
    }
    let beacons = &s["latency_ns"];
    let counted: u64 = beacons["histogram"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b[1].as_u64().unwrap())
        .sum();
    assert_eq!(counted, beacons["samples"].as_u64().unwrap(), "{beacons}");
    assert!(counted > 0);
}

#[test]
fn a_lockstep_summary_has_no_realtime_accounting() {
    let id = run_id();
    let out = out_dir(&id);
    let status = fleet(&[
        "run",
        "paper-3",
        "--duration",
        "0.2",
        "--no-record",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
    ])
    .status()
    .unwrap();
    assert!(status.success());
    assert!(summary(&out)["realtime"].is_null());
}

/// `fleet bench step` times the controllers asked for, in that order, with the keys
/// docs/benchmarks.md names, and the pure hot path allocates nothing per tick, cold caches
/// (`--evict-kib`) included.
#[test]
fn the_step_benchmark_times_the_controllers_asked_for_without_allocating() {
    let doc = bench_json(&[
        "bench",
        "step",
        "--robots",
        "3",
        "--topology",
        "all",
        "--ticks",
        "50",
        "--controller",
        "nm-ssc,esc",
        "--evict-kib",
        "64",
        "--json",
    ]);
    let rows = doc.as_array().expect("a list of rows");
    let kinds: Vec<_> = rows.iter().map(|r| r["controller"].as_str()).collect();
    assert_eq!(kinds, [Some("nm-ssc"), Some("esc")], "{doc}");
    for r in rows {
        assert_eq!(r["robots"], 3, "{r}");
        assert_eq!(r["topology"], "all", "{r}");
        assert_eq!(r["mean_neighbours"], 2.0, "{r}");
        assert!(r["controller_ns_per_robot"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["world_ns_per_robot"].as_f64().unwrap() > 0.0, "{r}");
        assert_eq!(r["controller_allocs_per_tick"], 0.0, "{r}");
        assert_eq!(r["world_allocs_per_tick"], 0.0, "{r}");
        // The cold variant reached the peer (and its buffer is not counted as the step's).
        assert_eq!(r["evict_kib"], 64, "{r}");
    }
}
