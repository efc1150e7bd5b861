//! `run.mcap`: one scene per recorded tick, true poses row for row with `trajectory.csv`, the
//! events of `events.jsonl`, the taps losing nothing, a readable file after a run that failed
//! (a robot or the world SIGKILLed from outside, or the world killed by a fault), and
//! `fleet plot` from either record alone.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Duration;

use serde_json::Value;

use crate::deaths::Monitor;
use crate::support::*;

/// Every message of an MCAP file: (topic, log time, data). Panics unless the file was closed
/// properly (its summary section is there) and every chunk reads.
pub fn messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let summary = ::mcap::Summary::read(&bytes)
        .unwrap()
        .expect("run.mcap has a summary section: the file was closed");
    assert!(summary.stats.is_some(), "run.mcap has statistics");
    ::mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.expect("every message reads");
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect()
}

pub fn json_of(topic: &str, msgs: &[(String, u64, Vec<u8>)]) -> Vec<Value> {
    msgs.iter()
        .filter(|(t, _, _)| t == topic)
        .map(|(_, _, d)| serde_json::from_slice(d).unwrap())
        .collect()
}

fn count(topic: &str, msgs: &[(String, u64, Vec<u8>)]) -> usize {
    msgs.iter().filter(|(t, _, _)| t == topic).count()
}

/// A `/robot/<i>/state` message as the `trajectory.csv` row it stands for.
fn csv_row(v: &Value) -> String {
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    format!(
        "{},{},{},{},{},{},{},{},{}",
        f("t"),
        v["robot"],
        f("x"),
        f("y"),
        f("theta"),
        f("v"),
        f("omega"),
        f("light"),
        u8::from(v["alive"].as_bool().unwrap())
    )
}

/// The state messages of every robot as CSV rows, in the file's order (tick, then robot).
fn rows_from_mcap(msgs: &[(String, u64, Vec<u8>)], robots: usize) -> Vec<String> {
    let mut rows: Vec<(u64, u64, String)> = Vec::new();
    for i in 0..robots {
        for v in json_of(&format!("/robot/{i}/state"), msgs) {
            rows.push((v["tick"].as_u64().unwrap(), i as u64, csv_row(&v)));
        }
    }
    rows.sort();
    rows.into_iter().map(|(_, _, r)| r).collect()
}

/// Asserts two row lists are equal, showing the first difference (not thousands of rows).
fn assert_rows_eq(mcap: &[String], csv: &[String]) {
    if let Some(i) = first_difference(mcap, csv).filter(|&i| i < mcap.len().min(csv.len())) {
        panic!(
            "row {i} differs: run.mcap {:?}, trajectory.csv {:?}",
            mcap[i], csv[i]
        );
    }
    assert_eq!(
        mcap.len(),
        csv.len(),
        "run.mcap and trajectory.csv row counts"
    );
}

fn csv_rows(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(str::to_owned)
        .collect()
}

fn jsonl(out: &Path) -> Vec<Value> {
    std::fs::read_to_string(out.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn sorted(mut v: Vec<Value>) -> Vec<String> {
    let mut s: Vec<String> = v.drain(..).map(|x| x.to_string()).collect();
    s.sort();
    s
}

#[test]
fn run_mcap_holds_a_scene_per_tick_the_csv_row_for_row_and_every_fault_as_an_event() {
    let (r, _, out) = run_fresh(&[
        "paper-3",
        "--duration",
        "3",
        "--kill",
        "1@1.0",
        "--pause",
        "2@1.5:0.5",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let msgs = messages(&out.join("run.mcap"));
    let csv = csv_rows(&out);
    let ticks = csv.len() / 3;
    assert_eq!(ticks, 301, "3 s at 10 ms, and the final state");

    // One scene and one pose per robot per recorded tick; the states are the CSV, row for row.
    assert_eq!(count("/scene", &msgs), ticks);
    for i in 0..3 {
        assert_eq!(count(&format!("/robot/{i}/pose"), &msgs), ticks);
    }
    assert_rows_eq(&rows_from_mcap(&msgs, 3), &csv);
    // Lockstep log times are sim time: the last scene is at 3 s.
    let last_scene = msgs.iter().filter(|m| m.0 == "/scene").map(|m| m.1).max();
    assert_eq!(last_scene, Some(3_000_000_000));

    // The events are those of events.jsonl, and every fault of the summary is among them.
    let events = json_of("/events", &msgs);
    assert_eq!(sorted(events.clone()), sorted(jsonl(&out)));
    let faults = summary(&out)["faults"].as_array().unwrap().clone();
    assert_eq!(faults.len(), 2, "{faults:?}");
    for (f, fault) in faults.iter().enumerate() {
        assert!(
            events
                .iter()
                .any(|e| e["robot"] == fault["robot"] && e["fault"] == f as u64),
            "fault {fault} is not an event of run.mcap"
        );
    }
    assert!(events
        .iter()
        .any(|e| e["event"] == "dead" && e["robot"] == 1));

    // The taps lost nothing: robot 0 (never harmed) published a beacon, sent a command and got
    // a sense frame at every tick but the final state, with no gap in its beacons' sequence.
    let all: BTreeSet<u64> = (0..ticks as u64 - 1).collect();
    for kind in ["beacon", "cmd", "sense"] {
        let got: BTreeSet<u64> = json_of(&format!("/robot/0/{kind}"), &msgs)
            .iter()
            .map(|v| v["tick"].as_u64().unwrap())
            .collect();
        assert_eq!(got, all, "robot 0's {kind} messages");
    }
    let seqs: Vec<u64> = json_of("/robot/0/beacon", &msgs)
        .iter()
        .map(|v| v["seq"].as_u64().unwrap())
        .collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "beacon gaps");
    // Robot 2 was paused for 0.5 s: no frames, no commands then.
    let paused = json_of("/robot/2/sense", &msgs).len();
    assert!(paused < ticks - 40, "{paused}");
    // The link table and the world's totals are there too.
    assert!(count("/world/links", &msgs) >= 3);
    assert_eq!(count("/world/truth", &msgs), ticks);
}

#[test]
fn a_run_whose_world_is_sigkilled_mid_run_still_leaves_a_readable_mcap() {
    let (code, out) = run_with_sigkill(|id| world_process(id), &[]);
    assert_eq!(code, Some(1), "the world's death fails the run");
    let msgs = messages(&out.join("run.mcap"));
    let csv = csv_rows(&out);
    assert!(csv.len() / 3 >= 300, "{} rows", csv.len());
    // Everything up to the failure: every recorded tick, the same rows as the CSV.
    assert_eq!(count("/scene", &msgs), csv.len() / 3);
    assert_rows_eq(&rows_from_mcap(&msgs, 3), &csv);
}

/// A lockstep paper-3 run whose process `victim` (found by run id) is SIGKILLed from outside
/// once tick 300 is out; `extra` are more `fleet run` arguments. Waits until no process of the
/// run is left; returns the exit code and the output folder.
fn run_with_sigkill(
    victim: impl Fn(&str) -> Proc,
    extra: &[&str],
) -> (Option<i32>, std::path::PathBuf) {
    let id = run_id();
    let out = out_dir(&id);
    let mut args = run_args(&["paper-3", "--duration", "120"], &id, &out);
    args.extend_from_slice(extra);
    let mut fleet = spawn_fleet(&args);
    Monitor::attach(&id, 3).wait_for_tick(300);
    kill(victim(&id).pid, libc::SIGKILL);
    let status = fleet.wait().unwrap();
    assert!(eventually(Duration::from_secs(5), || processes_of_run(&id).is_empty()));
    (status.code(), out)
}

/// What both robot-kill tests check: a closed, readable file with a scene for every recorded
/// tick, the CSV row for row, the death as an event, robot 1's taps ending there.
fn assert_record_holds_the_robots_death(out: &Path) -> (Vec<(String, u64, Vec<u8>)>, u64) {
    let msgs = messages(&out.join("run.mcap"));
    let csv = csv_rows(out);
    assert!(csv.len() / 3 >= 300, "{} rows", csv.len());
    assert_eq!(count("/scene", &msgs), csv.len() / 3);
    assert_rows_eq(&rows_from_mcap(&msgs, 3), &csv);
    let events = json_of("/events", &msgs);
    assert_eq!(sorted(events.clone()), sorted(jsonl(out)));
    let dead = events
        .iter()
        .find(|e| e["event"] == "dead" && e["robot"] == 1)
        .unwrap_or_else(|| panic!("robot 1's death is not an event of run.mcap: {events:?}"));
    assert!(dead["tick"].as_u64().unwrap() >= 300, "{dead}");
    // Its own taps stop at its death.
    let last_beacon = |i: usize| {
        json_of(&format!("/robot/{i}/beacon"), &msgs)
            .last()
            .map(|v| v["tick"].as_u64().unwrap())
            .unwrap()
    };
    let dead_tick = dead["tick"].as_u64().unwrap();
    assert!(
        last_beacon(1) <= dead_tick,
        "robot 1's beacons end at its death"
    );
    (msgs, dead_tick)
}

#[test]
fn a_run_whose_robot_is_sigkilled_mid_run_records_the_death_and_goes_on() {
    let (code, out) = run_with_sigkill(|id| robot_process(id, 1), &[]);
    assert_eq!(code, Some(0), "a robot's death does not fail the run");
    let (msgs, dead_tick) = assert_record_holds_the_robots_death(&out);
    // The world marked it dead and the record goes on showing it so; the others' beacons go
    // on past its death.
    let states = json_of("/robot/1/state", &msgs);
    assert_eq!(states.last().unwrap()["alive"], false);
    assert_eq!(states.last().unwrap()["final"], true);
    let beacons_0 = json_of("/robot/0/beacon", &msgs);
    assert!(beacons_0.last().unwrap()["tick"].as_u64().unwrap() > dead_tick);
    // The run went on to its end: the last scene is at 120 s of sim time.
    let last_scene = msgs.iter().filter(|m| m.0 == "/scene").map(|m| m.1).max();
    assert_eq!(last_scene, Some(120_000_000_000));
    let faults = summary(&out)["faults"].as_array().unwrap().clone();
    assert!(faults.iter().any(|f| f["robot"] == 1), "{faults:?}");
}

#[test]
fn a_run_that_fails_because_a_required_robot_is_sigkilled_still_closes_a_readable_mcap() {
    let (code, out) = run_with_sigkill(
        |id| robot_process(id, 1),
        &["--set", "supervisor.required=[1]"],
    );
    assert_eq!(code, Some(1), "a required robot's death fails the run");
    let (msgs, dead_tick) = assert_record_holds_the_robots_death(&out);
    // Everything up to the failure: the world published the truth of the tick before the one
    // it reported the death at, and the supervisor drains the truth stream in the same pass as
    // the event that fails the run. Nothing is made up after it.
    let last_state = json_of("/robot/0/state", &msgs)
        .last()
        .map(|v| v["tick"].as_u64().unwrap())
        .unwrap();
    assert!(last_state + 1 >= dead_tick, "{last_state} {dead_tick}");
    let last_scene = msgs.iter().filter(|m| m.0 == "/scene").map(|m| m.1).max();
    assert!(last_scene.unwrap() < 120_000_000_000, "{last_scene:?}");
}

#[test]
fn a_fault_that_kills_the_world_closes_the_record_with_its_events() {
    let id = run_id();
    let out = out_dir(&id);
    let file = scenario_file(
        &out,
        "world-kill.toml",
        "name = \"world-kill\"\nduration_s = 5.0\n[[faults]]\nkind = \"kill\"\nprocess = \"world\"\nat_s = 1.0\n",
    );
    let r = run_fleet(&run_args(&[file.to_str().unwrap()], &id, &out));
    assert_eq!(r.status.code(), Some(1));
    let msgs = messages(&out.join("run.mcap"));
    let csv = csv_rows(&out);
    assert_eq!(count("/scene", &msgs), csv.len() / 3);
    let events = json_of("/events", &msgs);
    assert!(
        events
            .iter()
            .any(|e| e["event"] == "kill_world" && e["tick"] == 100),
        "{events:?}"
    );
}

#[test]
fn fleet_plot_works_from_either_record_alone() {
    let (r, _, out) = run_fresh(&["paper-3", "--duration", "1", "--set", "record_every=5"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let csv = std::fs::read(out.join("trajectory.csv")).unwrap();
    // record_every thins every per-tick channel alike.
    let msgs = messages(&out.join("run.mcap"));
    assert_eq!(count("/scene", &msgs), 21);
    let ticks: BTreeMap<u64, usize> =
        json_of("/robot/1/beacon", &msgs)
            .iter()
            .fold(BTreeMap::new(), |mut m, v| {
                *m.entry(v["tick"].as_u64().unwrap()).or_default() += 1;
                m
            });
    assert!(ticks.keys().all(|t| t % 5 == 0), "{ticks:?}");

    // From trajectory.csv alone (run.mcap moved away).
    let figures = ["trajectories", "positions", "speeds", "distance"];
    let svgs = |out: &Path| -> Vec<Vec<u8>> {
        figures
            .iter()
            .map(|f| std::fs::read(out.join("plots").join(format!("{f}.svg"))).unwrap())
            .collect()
    };
    let aside = out.join("run.mcap.aside");
    std::fs::rename(out.join("run.mcap"), &aside).unwrap();
    let p = run_fleet(&["plot", out.to_str().unwrap()]);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    let from_csv = svgs(&out);

    // From run.mcap alone: the CSV is written back first, and the figures are the same.
    std::fs::rename(&aside, out.join("run.mcap")).unwrap();
    std::fs::remove_file(out.join("trajectory.csv")).unwrap();
    std::fs::remove_dir_all(out.join("plots")).unwrap();
    let p = run_fleet(&["plot", out.to_str().unwrap()]);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    let rebuilt = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(
        rebuilt == csv,
        "trajectory.csv rebuilt from run.mcap differs"
    );
    assert!(
        svgs(&out) == from_csv,
        "the figures differ between the records"
    );
}
