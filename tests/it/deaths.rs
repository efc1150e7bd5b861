//! Deaths: a robot SIGKILLed mid-run is detected and the others go on; a world that stops
//! answering fails the run instead of hanging it; the supervisor
//! SIGKILLed mid-run takes its fleet with it, and the next run removes what it left.

use std::time::Duration;

use iceoryx2::prelude::*;
use ipc_types::ids::RunId;
use ipc_types::services::{self, Ipc};

use crate::support::*;

/// A real subscriber on a run's truth stream, to follow its progress from outside.
pub struct Monitor {
    // Field order: the subscriber goes before the node that owns it.
    sub: iceoryx2::port::subscriber::Subscriber<
        Ipc,
        [ipc_types::world_to_supervisor::RobotTruth],
        ipc_types::world_to_supervisor::TruthHeader,
    >,
    _node: Node<Ipc>,
    seen: std::cell::Cell<u64>,
}

impl Monitor {
    /// Joins run `id` of `robots` robots.
    pub fn attach(id: &str, robots: usize) -> Monitor {
        let run = RunId::new(id).unwrap();
        let node = NodeBuilder::new()
            .config(&services::config(&run, None, robots))
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .unwrap();
        let (truth, _) = services::open_truth(&node, &run, robots).unwrap();
        let sub = truth.subscriber_builder().create().unwrap();
        Monitor {
            sub,
            _node: node,
            seen: std::cell::Cell::new(0),
        }
    }

    /// The newest tick published so far.
    pub fn latest(&self) -> u64 {
        while let Ok(Some(s)) = self.sub.receive() {
            self.seen.set(self.seen.get().max(s.user_header().tick));
        }
        self.seen.get()
    }

    /// Waits until the world has published tick `tick` (a deadline for a hang, not a speed
    /// test: generous, because 100 restarts on a loaded 2-core machine take half a minute).
    pub fn wait_for_tick(&self, tick: u64) {
        assert!(
            eventually(Duration::from_secs(300), || self.latest() >= tick),
            "the run never reached tick {tick} (saw {})",
            self.seen.get()
        );
    }
}

/// Waits until run `id` has published tick `tick`, then leaves its shared memory again.
pub fn wait_for_tick(id: &str, robots: usize, tick: u64) {
    Monitor::attach(id, robots).wait_for_tick(tick);
}

#[test]
fn a_robot_killed_mid_run_is_reported_dead_and_the_others_go_on() {
    let id = run_id();
    let out = out_dir(&id);
    let mut fleet = spawn_fleet(&[
        "run",
        "paper-3",
        "--mode",
        "realtime",
        "--duration",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
    ]);
    wait_for_tick(&id, 3, 100);
    let victim = robot_process(&id, 1);
    kill(victim.pid, libc::SIGKILL);
    let status = fleet.wait().unwrap();
    assert!(status.success(), "a robot's death does not fail the run");
    let s = summary(&out);
    assert_eq!(s["completed"], true);
    let per = s["per_robot"].as_array().unwrap();
    assert_eq!(per[1]["alive"], false);
    assert_eq!(per[0]["alive"], true);
    assert_eq!(per[2]["alive"], true);
    let faults = s["faults"].as_array().unwrap();
    let f = faults
        .iter()
        .find(|f| f["robot"] == 1)
        .expect("the death is in the summary");
    let detected = f["detected_at_s"].as_f64().expect("a detection time");
    assert!((1.0..4.0).contains(&detected), "{detected}");
    // The others went on moving after the death.
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let after: Vec<&str> = csv
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(1) == Some("0"))
        .filter(|l| l.split(',').next().unwrap().parse::<f64>().unwrap() > detected)
        .collect();
    assert!(after.len() > 50);
    assert!(processes_of_run(&id).is_empty());
    assert!(shm_files(&id).is_empty(), "{:?}", shm_files(&id));
}

#[test]
fn a_supervisor_killed_mid_run_leaves_no_process_and_the_next_run_cleans_up() {
    let id = run_id();
    let out = out_dir(&id);
    let mut fleet = spawn_fleet(&[
        "run",
        "paper-3",
        "--mode",
        "realtime",
        "--duration",
        "60",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
    ]);
    assert!(eventually(Duration::from_secs(20), || processes_of_run(
        &id
    )
    .len()
        == 4));
    wait_for_tick(&id, 3, 20);
    kill(fleet.id(), libc::SIGKILL);
    let _ = fleet.wait();
    assert!(
        eventually(Duration::from_secs(2), || processes_of_run(&id).is_empty()),
        "left alive: {:?}",
        processes_of_run(&id)
    );
    let next = run_id();
    let next_out = out_dir(&next);
    let r = run_fleet(&[
        "run",
        "paper-3",
        "--duration",
        "2",
        "--out",
        next_out.to_str().unwrap(),
        "--run-id",
        &next,
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        shm_files(&id).is_empty(),
        "the dead run left {:?}",
        shm_files(&id)
    );
    assert!(
        shm_files(&next).is_empty(),
        "the next run left {:?}",
        shm_files(&next)
    );
}

#[test]
fn a_world_that_stops_answering_fails_the_run_instead_of_hanging_it() {
    // SIGSTOP from outside stands for any hang of the world (one run of about 7,000 once sat
    // waiting for acknowledgements of truth frames the supervisor never received,
    // docs/results.md): the supervisor must end the run, not wait for ever.
    let id = run_id();
    let out = out_dir(&id);
    let mut args = run_args(&["paper-3", "--duration", "3600"], &id, &out);
    args.extend_from_slice(&["--set", "supervisor.lockstep_timeout_s=1.0"]);
    let mut fleet = spawn_fleet(&args);
    Monitor::attach(&id, 3).wait_for_tick(300);
    kill(world_process(&id).pid, libc::SIGSTOP);
    // A deadline for a hang, not a speed test: the limit is 5 s of silence here.
    let ended = eventually(Duration::from_secs(120), || {
        fleet.try_wait().unwrap().is_some()
    });
    if !ended {
        // Leave nothing behind for the other tests.
        for p in processes_of_run(&id) {
            kill(p.pid, libc::SIGKILL);
        }
        kill(fleet.id(), libc::SIGKILL);
        panic!("the supervisor still waits for a stopped world");
    }
    assert_eq!(
        fleet.wait().unwrap().code(),
        Some(1),
        "a hung world fails the run"
    );
    assert!(
        eventually(Duration::from_secs(5), || processes_of_run(&id).is_empty()),
        "left alive: {:?}",
        processes_of_run(&id)
    );
    let s = summary(&out);
    assert_eq!(s["completed"], false);
    let failure = s["failure"].as_str().unwrap();
    assert!(failure.contains("the world is hung"), "{failure}");
    assert!(
        failure.contains("its process is still running"),
        "{failure}"
    );
    // The record holds every tick up to the hang.
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    assert_eq!(rows % 3, 0, "whole ticks of three robots: {rows} rows");
    assert!(rows / 3 >= 300, "{rows} rows");
}
