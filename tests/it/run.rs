//! A whole run of the real binaries: the three output files with every key and column, one
//! process per robot plus the world while it runs and none after, byte-identical lockstep
//! trajectories, and two fleets at once.

use std::time::Duration;

use crate::support::*;

#[test]
fn paper_3_runs_to_completion_and_writes_every_key_and_column() {
    let id = run_id();
    let out = out_dir(&id);
    let r = run_fleet(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
        "--quiet",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,robot,x,y,theta,v,omega,light,alive"));
    // 30 s at 10 ms: 3000 steps and the final state, three robots each.
    assert_eq!(lines.clone().count(), 3001 * 3);
    for line in lines.take(10) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 9, "{line}");
        assert!(f[8] == "1" || f[8] == "0");
        for x in &f[..8] {
            x.parse::<f64>().unwrap();
        }
    }
    for fig in ["trajectories", "positions", "speeds", "distance"] {
        let svg = std::fs::read_to_string(out.join("plots").join(format!("{fig}.svg")))
            .unwrap_or_else(|e| panic!("plots/{fig}.svg: {e}"));
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("robot 2"), "{fig}.svg names every robot");
    }
    let scen = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    assert!(scen.contains("name = \"paper-3\""));
    let s = summary(&out);
    assert_eq!(s["scenario"], "paper-3");
    for key in [
        "scenario",
        "seed",
        "mode",
        "controller",
        "robots",
        "dt_s",
        "sim_time_s",
        "wall_time_s",
        "ticks",
        "source",
        "all_reached",
        "time_to_source_s",
        "normalised_time",
        "consensus_time_s",
        "min_pair_distance_m",
        "collisions",
        "obstacle_collisions",
        "latency_ns",
        "deadline_misses",
        "faults",
        "per_robot",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    for key in ["p50", "p99", "max", "samples"] {
        assert!(s["latency_ns"].get(key).is_some(), "latency_ns lacks {key}");
    }
    assert!(s["latency_ns"]["samples"].as_u64().unwrap() > 0);
    assert!(s["robots"].is_u64() && s["ticks"].is_u64() && s["collisions"].is_u64());
    assert!(s["all_reached"].is_boolean());
    assert_eq!(s["ticks"], 3001);
    assert_eq!(s["sim_time_s"], 30.0);
    let per = s["per_robot"].as_array().unwrap();
    assert_eq!(per.len(), 3);
    for (i, r) in per.iter().enumerate() {
        assert_eq!(r["id"], i);
        for key in ["honest", "alive", "reached"] {
            assert!(r[key].is_boolean(), "per_robot.{key}");
        }
        for key in ["final_distance_m", "path_length_m"] {
            assert!(r[key].is_f64(), "per_robot.{key}");
        }
        for key in ["restarts", "rejected_messages"] {
            assert!(r[key].is_u64(), "per_robot.{key}");
        }
        assert_eq!(r["alive"], true);
    }
    assert!(shm_files(&id).is_empty(), "{:?}", shm_files(&id));
}

/// The second run spins before it blocks (`supervisor.spin_us`): how a process waits must not
/// change a lockstep result.
#[test]
fn the_same_seed_gives_byte_identical_trajectories() {
    let runs: Vec<_> = ["supervisor.spin_us=0", "supervisor.spin_us=300"]
        .iter()
        .map(|spin| {
            let id = run_id();
            let out = out_dir(&id);
            let r = run_fleet(&[
                "run",
                "paper-3",
                "--seed",
                "5",
                "--set",
                spin,
                "--out",
                out.to_str().unwrap(),
                "--run-id",
                &id,
                "-q",
            ]);
            assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
            std::fs::read(out.join("trajectory.csv")).unwrap()
        })
        .collect();
    assert!(runs[0].len() > 100_000);
    assert!(runs[0] == runs[1], "two runs of seed 5 differ");
    // And another seed does not give the same file.
    let id = run_id();
    let out = out_dir(&id);
    assert!(run_fleet(&[
        "run",
        "paper-3",
        "--seed",
        "6",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
        "-q"
    ])
    .status
    .success());
    assert!(std::fs::read(out.join("trajectory.csv")).unwrap() != runs[0]);
}

#[test]
fn a_run_has_one_process_per_robot_plus_the_world_and_none_after() {
    let id = run_id();
    let out = out_dir(&id);
    let mut fleet = spawn_fleet(&[
        "run",
        "paper-7",
        "--mode",
        "realtime",
        "--duration",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
    ]);
    let pid = fleet.id();
    let mut seen = Vec::new();
    assert!(
        eventually(Duration::from_secs(20), || {
            seen = processes_of_run(&id);
            seen.len() == 8
        }),
        "expected 8 processes, saw {seen:?}"
    );
    assert!(
        seen.iter().all(|p| p.ppid == pid),
        "all are children of the supervisor: {seen:?}"
    );
    let worlds: Vec<_> = seen
        .iter()
        .filter(|p| p.cmdline[0].ends_with("fleet-world"))
        .collect();
    assert_eq!(worlds.len(), 1, "{seen:?}");
    let mut robots: Vec<u32> = seen
        .iter()
        .filter(|p| p.cmdline[0].ends_with("fleet-robot"))
        .map(|p| {
            let i = p.cmdline.iter().position(|a| a == "--robot").unwrap();
            p.cmdline[i + 1].parse().unwrap()
        })
        .collect();
    robots.sort();
    assert_eq!(robots, (0..7).collect::<Vec<_>>());
    let status = fleet.wait().unwrap();
    assert!(status.success());
    assert!(processes_of_run(&id).is_empty());
    assert!(shm_files(&id).is_empty(), "{:?}", shm_files(&id));
    assert_eq!(summary(&out)["mode"], "realtime");
}

#[test]
fn two_fleets_at_once_both_complete_and_never_see_each_other() {
    let ids = [run_id(), run_id()];
    let outs: Vec<_> = ids.iter().map(|id| out_dir(id)).collect();
    let mut kids: Vec<_> = ids
        .iter()
        .zip(&outs)
        .map(|(id, out)| {
            spawn_fleet(&[
                "run",
                "paper-3",
                "--seed",
                "9",
                "--out",
                out.to_str().unwrap(),
                "--run-id",
                id,
            ])
        })
        .collect();
    for k in &mut kids {
        assert!(k.wait().unwrap().success());
    }
    let a = std::fs::read(outs[0].join("trajectory.csv")).unwrap();
    let b = std::fs::read(outs[1].join("trajectory.csv")).unwrap();
    assert!(
        a == b,
        "the same seed side by side gives the same trajectory"
    );
    for (id, out) in ids.iter().zip(&outs) {
        let s = summary(out);
        assert_eq!(s["completed"], true);
        assert_eq!(s["ticks"], 3001);
        for r in s["per_robot"].as_array().unwrap() {
            assert_eq!(r["rejected_messages"], 0, "{id}: a fleet heard the other");
        }
        assert!(shm_files(id).is_empty());
    }
}

/// `fleet run scenarios/ring-9.toml` with `args` and no plots; its summary.
fn run_ring_9(args: &[&str]) -> serde_json::Value {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/ring-9.toml");
    let mut all = vec![scenario];
    all.extend_from_slice(args);
    let (r, _, out) = run_fresh(&all);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    summary(&out)
}

/// Robots that do not hear each other still sense each other: a ring of nine whose members
/// hear only their two ring neighbours gathers at the source without a single contact (before
/// range sensing this run had 38). Gathered: every robot ends within 5 cm of the goal disc.
/// Whether each one ends inside it is the sweeps' measure (docs/results.md): in this seed,
/// gradient's formation fits the 0.3 m disc with micrometres to spare or to lack, which the
/// rounding of any change to the safety filter decides.
#[test]
fn a_ring_team_that_hears_only_its_ring_neighbours_gathers_without_contacts() {
    for controller in ["nm-ssc", "gradient"] {
        let s = run_ring_9(&["--controller", controller]);
        assert_eq!(s["collisions"], 0, "{controller}: {s}");
        assert_eq!(s["obstacle_collisions"], 0, "{controller}: {s}");
        for r in s["per_robot"].as_array().unwrap() {
            let d = r["final_distance_m"].as_f64().unwrap();
            assert!(
                d < 0.35,
                "{controller}: robot {} ended {d} m from the source",
                r["id"]
            );
        }
    }
}

#[test]
fn a_robot_turning_back_and_forth_does_not_creep_into_a_robot_it_only_senses() {
    // ring-9, seed 8, gradient with a liar: robots 0 and 5 sense but do not hear each other.
    // With a barrier on the look-ahead points only, robot 0 chattered between ±ω_max, kept its
    // point clear tick by tick and crept its body from 0.15 m to contact (6 contacts). The
    // body-centre barrier keeps them apart; lockstep makes this exact.
    let s = run_ring_9(&[
        "--seed",
        "8",
        "--controller",
        "gradient",
        "--set",
        r#"faults=[{kind="byzantine", robot=2, from_s=0.0, lie="fixed", value=[2.0, -2.0], light_value=10.0}]"#,
        "--set",
        "controller.resilience_f=1",
    ]);
    assert_eq!(s["collisions"], 0, "{s}");
    let closest = s["min_pair_distance_m"].as_f64().unwrap();
    assert!(closest > 0.14, "closest pair {closest} m");
}

/// A start box too small for the team fails for some seeds only (the starts are drawn from the
/// seed): a sweep checks every seed's before it starts any run, and refuses with exit 2.
#[test]
fn a_sweep_refuses_a_start_box_that_fails_for_one_of_its_seeds_before_any_run() {
    let base = out_dir(&run_id());
    std::fs::create_dir_all(&base).unwrap();
    let file = base.join("small-box.toml");
    // Five robots 0.3 m apart in a 0.6 m square: seed 5 cannot place them, seeds 1-4 can.
    std::fs::write(
        &file,
        "name = \"small-box\"\nseed = 1\n[robots]\ncount = 5\ninit_box = [[-1.5, -0.9], [0.6, 1.2]]\n",
    )
    .unwrap();
    let check = run_fleet(&["check", file.to_str().unwrap()]);
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let out = base.join("sweep");
    let r = run_fleet(&[
        "sweep",
        file.to_str().unwrap(),
        "--seeds",
        "1..6",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("robots.init_box") && err.contains("--seed 5"),
        "{err}"
    );
    assert!(!out.join("runs").exists(), "a run was started");
}

#[test]
fn a_sweep_runs_every_seed_and_leaves_out_what_it_is_told_to() {
    let base = out_dir(&run_id());
    let sweep = |name: &str, seeds: &str, flag: &str| {
        let out = base.join(name);
        let r = run_fleet(&[
            "sweep",
            "paper-3",
            "--seeds",
            seeds,
            "--duration",
            "2",
            "--jobs",
            "2",
            "--quiet",
            flag,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        out
    };
    let csv_only = sweep("no-mcap", "1..2", "--no-mcap");
    let table = std::fs::read_to_string(csv_only.join("sweep.csv")).unwrap();
    let seeds: Vec<&str> = table
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(seeds, ["1", "2"], "{table}");
    // No robot of these runs died unplanned: the last column says 0 for each.
    assert!(
        table
            .lines()
            .next()
            .unwrap()
            .ends_with(",exit_code,unplanned_deaths"),
        "{table}"
    );
    assert!(
        table.lines().skip(1).all(|l| l.ends_with(",0,0")),
        "{table}"
    );
    for seed in ["seed-1", "seed-2"] {
        let run = csv_only.join("runs").join(seed);
        assert!(run.join("summary.json").exists(), "{seed}");
        assert!(run.join("trajectory.csv").exists(), "{seed}");
        assert!(!run.join("run.mcap").exists(), "{seed}: --no-mcap");
    }
    let bare = sweep("no-record", "3..3", "--no-record");
    let run = bare.join("runs").join("seed-3");
    assert_eq!(summary(&run)["seed"], 3);
    assert!(!run.join("trajectory.csv").exists());
    assert!(!run.join("run.mcap").exists());
}
