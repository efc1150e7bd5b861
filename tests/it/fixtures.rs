//! Robots that misbehave on purpose (the `fleet-fixture-robot` binary), each testing how the
//! supervisor and the world handle that failure.

use crate::support::*;

/// Runs paper-3 with robot 1 replaced by the fixture in `mode`; returns (code, summary, out).
fn with_fixture(mode: &str, extra: &[&str]) -> (i32, serde_json::Value, std::path::PathBuf) {
    let id = run_id();
    let out = out_dir(&id);
    let program = format!("1={}", fixture("fleet-fixture-robot").display());
    let mut args = run_args(
        &["paper-3", "--duration", "5", "--robot-program", &program],
        &id,
        &out,
    );
    args.extend_from_slice(extra);
    let r = fleet(&args).env("FLEET_FIXTURE", mode).output().unwrap();
    assert!(
        processes_of_run(&id).is_empty(),
        "{mode}: processes left: {:?}",
        processes_of_run(&id)
    );
    assert!(
        shm_files(&id).is_empty(),
        "{mode}: files left: {:?}",
        shm_files(&id)
    );
    (r.status.code().unwrap_or(-1), summary(&out), out)
}

#[test]
fn a_robot_that_crashes_at_start_is_dead_and_the_others_run() {
    let (code, s, _) = with_fixture("crash-at-start", &[]);
    assert_eq!(code, 0);
    assert_eq!(s["completed"], true);
    assert_eq!(s["per_robot"][1]["alive"], false);
    assert_eq!(s["per_robot"][0]["alive"], true);
    let f = &s["faults"][0];
    assert_eq!(f["kind"], "crash");
    assert!(f["detail"].as_str().unwrap().contains("code 3"), "{f}");
}

#[test]
fn a_fleet_that_cannot_connect_names_the_robot_that_never_said_hello() {
    // Robot 1's process lives but opens nothing: the supervisor gives up after its connect
    // timeout (30 s + 0.5 s per robot) and says whom the world was still waiting for.
    let (code, s, _) = with_fixture("silent-at-start", &[]);
    assert_eq!(code, 1);
    assert_eq!(s["completed"], false);
    let f = s["failure"].as_str().unwrap_or_default();
    assert!(f.contains("not every process connected"), "{f}");
    assert!(
        f.contains("the world was still waiting for 1 robot: no hello from robot 1"),
        "{f}"
    );
}

#[test]
fn a_robot_that_crashes_mid_run_is_restarted_until_the_policy_gives_up() {
    let (code, s, out) = with_fixture(
        "crash-mid-run",
        &[
            "--set",
            "supervisor.restart=on-failure",
            "--set",
            "supervisor.max_restarts=2",
            "--set",
            "supervisor.restart_window_s=100",
        ],
    );
    assert_eq!(code, 0);
    let crashes: Vec<_> = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "crash")
        .collect();
    assert_eq!(
        crashes.len(),
        3,
        "first run and two restarts each crash: {}",
        s["faults"]
    );
    // Each incarnation crashes before its 100th tick frame; the world holds its clock until
    // the policy has decided, and the restart (delay 0) comes at the next tick: deaths at
    // ticks 100, 201 and 302 on every run.
    let detected: Vec<f64> = crashes
        .iter()
        .map(|f| f["detected_at_s"].as_f64().unwrap())
        .collect();
    for (d, want) in detected.iter().zip([1.0, 2.01, 3.02]) {
        assert!((d - want).abs() < 1e-9, "{detected:?}");
    }
    assert_eq!(s["per_robot"][1]["restarts"], 2);
    assert_eq!(s["per_robot"][1]["alive"], false);
    let ev = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(ev.contains("\"gave_up\""));
}

#[test]
fn a_robot_that_hangs_is_declared_dead_after_the_lockstep_timeout_and_killed() {
    let (code, s, _) = with_fixture(
        "hang-after-start",
        &["--set", "supervisor.lockstep_timeout_s=0.5"],
    );
    assert_eq!(code, 0);
    let f = &s["faults"][0];
    assert_eq!(f["kind"], "hang");
    assert_eq!(
        f["detected_at_s"], 0.5,
        "it stopped answering at its 50th tick"
    );
    assert_eq!(s["per_robot"][1]["alive"], false);
    assert_eq!(s["per_robot"][0]["alive"], true);
}

#[test]
fn a_robot_that_ignores_sigterm_and_stop_is_killed_at_the_end() {
    let (code, s, _) = with_fixture("ignore-sigterm", &[]);
    assert_eq!(code, 0, "the run itself completed");
    assert_eq!(s["completed"], true);
    assert_eq!(
        s["per_robot"][1]["alive"], true,
        "it was alive until the end"
    );
}
