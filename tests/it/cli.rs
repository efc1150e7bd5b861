//! The command line: listing and showing scenarios, checking them, and refusing bad input
//! with exit code 2, the file and the line, before any process starts.

use crate::support::*;

#[test]
fn scenarios_lists_the_paper_setups() {
    let out = run_fleet(&["scenarios"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("paper-3") && text.contains("paper-7"),
        "{text}"
    );
}

#[test]
fn scenario_show_prints_every_key_resolved() {
    let out = run_fleet(&["scenario", "show", "paper-7"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for key in [
        "name = \"paper-7\"",
        "[field]",
        "[noise]",
        "[comms]",
        "[robots]",
        "count = 7",
        "[controller]",
        "dither_offset = 0.5",
        "washout_h",
        "[goal]",
        "[supervisor]",
        "lockstep_timeout_s",
        "[[obstacles]]",
    ] {
        assert!(text.contains(key), "missing {key:?} in\n{text}");
    }
}

/// Runs `fleet run FILE` and returns (exit code, stderr), asserting no output was created.
fn refused(text: &str) -> (i32, String) {
    let id = run_id();
    let dir = out_dir(&id);
    let file = scenario_file(&dir.with_extension("in"), "bad.toml", text);
    let out_path = dir.join("out");
    let out = run_fleet(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
        "--run-id",
        &id,
    ]);
    assert!(
        !out_path.exists(),
        "a refused scenario must not start a run"
    );
    assert!(processes_of_run(&id).is_empty());
    assert!(shm_files(&id).is_empty());
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn an_unknown_key_is_refused_with_file_line_and_exit_2() {
    let (code, err) = refused("name = \"x\"\n\n[robots]\ncount = 3\nradious_m = 0.1\n");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.toml:5:"), "{err}");
    assert!(err.contains("radious_m"), "{err}");
}

#[test]
fn a_bad_value_is_refused_with_file_line_and_exit_2() {
    let (code, err) = refused("name = \"x\"\n[comms]\nloss = 1.5\n");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("bad.toml:3:") && err.contains("probability"),
        "{err}"
    );
    let (code, err) = refused("name = \"x\"\nmode = \"sometimes\"\n");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.toml:2:"), "{err}");
}

#[test]
fn an_impossible_setup_is_refused_with_file_line_and_exit_2() {
    let (code, err) = refused(
        "name = \"x\"\n[robots]\ncount = 2\ninit = \"explicit\"\nposes = [[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]\n",
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("bad.toml:5:") && err.contains("min_start_separation_m"),
        "{err}"
    );
    let (code, err) = refused("name = \"x\"\n[robots]\ncount = 0\n");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.toml:3:"), "{err}");
    let (code, err) = refused("name = \"x\"\n[[faults]]\nkind = \"kill\"\nrobot = 3\nat_s = 1.0\n");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("bad.toml:4:") && err.contains("robot 3 does not exist"),
        "{err}"
    );
}

#[test]
fn check_accepts_a_good_scenario_and_refuses_a_bad_override() {
    let ok = run_fleet(&["check", "paper-3"]);
    assert!(ok.status.success());
    let bad = run_fleet(&["check", "paper-3", "--set", "dt_s=-1"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--set dt_s=-1"));
    let spin = run_fleet(&["check", "paper-3", "--set", "supervisor.spin_us=200000"]);
    assert_eq!(spin.status.code(), Some(2));
    let err = String::from_utf8_lossy(&spin.stderr);
    assert!(
        err.contains("supervisor.spin_us") && err.contains("at most"),
        "{err}"
    );
    let missing = run_fleet(&["check", "no-such-scenario"]);
    assert_eq!(missing.status.code(), Some(2));
}

/// A team whose robots hear fewer than the 2F + 1 neighbours W-MSR needs runs, with a note
/// that says so (paper-3: three robots, F = 1); paper-7's seven get none, nor paper-3 with
/// F = 0.
#[test]
fn check_notes_a_team_too_small_for_its_resilience() {
    let note = |args: &[&str]| {
        let r = run_fleet(args);
        assert!(r.status.success(), "{args:?}");
        String::from_utf8_lossy(&r.stderr)
            .lines()
            .filter(|l| l.starts_with("note: "))
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    let small = note(&["check", "paper-3"]);
    assert_eq!(small.len(), 1, "{small:?}");
    assert!(
        small[0].contains("resilience_f = 1") && small[0].contains("hears 2"),
        "{small:?}"
    );
    assert!(note(&["check", "paper-7"]).is_empty());
    assert!(note(&["check", "paper-3", "--set", "controller.resilience_f=0"]).is_empty());
}
