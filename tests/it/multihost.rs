//! A fleet over two hosts, on one machine: host "b" is its own iceoryx2 prefix
//! (`fleet_<run>.b_`), joined to the home prefix by the run's tunnel (`fleet-tunnel`, iceoryx2's
//! link tunnel over Zenoh TCP on 127.0.0.1, multicast scouting off), with `fleet agent` running
//! host b's robots. Needs `fleet-tunnel` built beside `fleet`
//! (`cargo build --manifest-path tunnel/Cargo.toml`, which `.ci/run` does).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use ipc_types::ids::{HostName, RobotId, RunId};
use ipc_types::robot_to_robot::Beacon;
use ipc_types::services::{self, Ipc};

use crate::support::{self, eventually};

fn tunnel_bin() -> PathBuf {
    let p = support::bin_dir().join("fleet-tunnel");
    assert!(
        p.exists(),
        "{} is missing: build it with `cargo build --manifest-path tunnel/Cargo.toml` \
         (same CARGO_TARGET_DIR as the workspace)",
        p.display()
    );
    p
}

/// A loopback TCP port nobody listens on right now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn log_file(tag: &str) -> std::fs::File {
    let dir = std::env::temp_dir().join("fleet-tests");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::File::create(dir.join(format!("{tag}.log"))).unwrap()
}

fn spawn_logged(program: &Path, args: &[&str], tag: &str) -> Child {
    Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log_file(tag))
        .spawn()
        .expect("starts")
}

/// The warnings a split run's supervisor and agent logged (theirs and their children's), for
/// a failure message: what went wrong is in them, and the logs are gone with the next run.
fn warnings(run: &str) -> String {
    let dir = std::env::temp_dir().join("fleet-tests");
    ["fleet", "agent"]
        .iter()
        .flat_map(|who| {
            let text =
                std::fs::read_to_string(dir.join(format!("{run}-{who}.log"))).unwrap_or_default();
            text.lines()
                .filter(|l| l.contains("WARN") || l.contains("ERROR"))
                .map(|l| format!("{who}: {l}"))
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Waits for `child` (generously); kills it if it hangs, and fails.
fn wait_for(child: &mut Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let end = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > end {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Files of host `host`'s prefix of a run in /dev/shm and /tmp/iceoryx2.
fn host_files(run: &str, host: &str) -> Vec<PathBuf> {
    support::prefix_files(&services::prefix(
        &RunId::new(run).unwrap(),
        Some(&HostName::new(host).unwrap()),
    ))
}

/// Nothing of the run is left: no process, no file of either prefix.
fn assert_nothing_left(run: &str) {
    assert!(
        eventually(Duration::from_secs(10), || support::processes_of_run(run)
            .is_empty()),
        "processes of run {run} survived: {:?}",
        support::processes_of_run(run)
    );
    assert!(
        support::shm_files(run).is_empty(),
        "home files left: {:?}",
        support::shm_files(run)
    );
    assert!(
        host_files(run, "b").is_empty(),
        "host b files left: {:?}",
        host_files(run, "b")
    );
}

/// `fleet run` with robots `b_robots` on host b plus its agent; returns (fleet status, agent
/// status, output folder).
fn split_run(
    run: &str,
    b_robots: &str,
    extra: &[&str],
) -> (std::process::ExitStatus, std::process::ExitStatus, PathBuf) {
    tunnel_bin();
    let out = support::out_dir(run);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let host = format!("b={b_robots}");
    let mut args = vec![
        "run",
        "paper-7",
        "--run-id",
        run,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--no-plots",
        "--host",
        &host,
        "--listen",
        &endpoint,
    ];
    args.extend_from_slice(extra);
    let fleet = support::bin_dir().join("fleet");
    let mut sup = spawn_logged(&fleet, &args, &format!("{run}-fleet"));
    let mut agent = spawn_logged(
        &fleet,
        &["agent", "--connect", &endpoint, "--run", run, "--host", "b"],
        &format!("{run}-agent"),
    );
    let s = wait_for(&mut sup, Duration::from_secs(300), "fleet run");
    let a = wait_for(&mut agent, Duration::from_secs(60), "fleet agent");
    (s, a, out)
}

#[test]
fn the_tunnel_bridges_a_fleet_service_between_two_prefixes() {
    let run = support::run_id();
    let tunnel = tunnel_bin();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut home = spawn_logged(
        &tunnel,
        &["--run", &run, "--robots", "2", "--listen", &endpoint],
        &format!("{run}-tunnel-home"),
    );
    let mut remote = spawn_logged(
        &tunnel,
        &[
            "--run",
            &run,
            "--host",
            "b",
            "--robots",
            "2",
            "--connect",
            &endpoint,
        ],
        &format!("{run}-tunnel-b"),
    );
    let id = RunId::new(&run).unwrap();
    let b = HostName::new("b").unwrap();
    let node_a = NodeBuilder::new()
        .config(&services::config(&id, None, 2))
        .create::<Ipc>()
        .unwrap();
    let node_b = NodeBuilder::new()
        .config(&services::config(&id, Some(&b), 2))
        .create::<Ipc>()
        .unwrap();
    let robot = RobotId::new(0).unwrap();
    let publisher = services::open_beacon(&node_a, &id, robot, 2)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let subscriber = services::open_beacon(&node_b, &id, robot, 2)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut seq = 0u64;
    let mut got: Option<Beacon> = None;
    // The tunnels find each other and the service on their own time: publish until one
    // beacon has crossed (a deadline for what must happen, not a wait for it).
    let crossed = eventually(Duration::from_secs(60), || {
        seq += 1;
        let b = Beacon {
            seq,
            tick: seq,
            ..Beacon::zeroed(0)
        };
        publisher.send_copy(b).unwrap();
        while let Some(s) = subscriber.receive().unwrap() {
            got = Some(*s.payload());
        }
        got.is_some()
    });
    assert!(
        crossed,
        "no beacon crossed from the home prefix to host b's"
    );
    let b = got.unwrap();
    assert_eq!(b.robot, 0);
    assert!(b.seq >= 1 && b.seq <= seq);
    drop(subscriber);
    drop(publisher);
    drop(node_a);
    drop(node_b);
    for t in [&mut home, &mut remote] {
        support::kill(t.id(), libc::SIGTERM);
        let s = wait_for(t, Duration::from_secs(20), "fleet-tunnel");
        assert!(s.success(), "the tunnel ended with {s}");
    }
}

/// Every robot of the run was alive at its end: none left early (`all_reached` counts only
/// the living).
fn assert_all_alive(sum: &serde_json::Value) {
    for r in sum["per_robot"].as_array().unwrap() {
        assert_eq!(r["alive"], true, "robot {} died: {sum}", r["id"]);
    }
}

#[test]
fn paper_7_split_over_two_hosts_in_lockstep_matches_the_one_host_run_byte_for_byte() {
    let one = support::run_id();
    let one_out = support::out_dir(&one);
    let o = support::run_fleet(&[
        "run",
        "paper-7",
        "--run-id",
        &one,
        "--out",
        one_out.to_str().unwrap(),
        "--quiet",
        "--no-plots",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let run = support::run_id();
    let (s, a, out) = split_run(&run, "4,5,6", &[]);
    assert!(s.success(), "the split run ended with {s}");
    assert!(a.success(), "the agent ended with {a}");
    let sum = support::summary(&out);
    assert_eq!(sum["completed"], true);
    assert_eq!(sum["all_reached"], true, "{sum}");
    for i in 4..7 {
        assert_eq!(sum["per_robot"][i]["host"], "b");
    }
    assert_all_alive(&sum);
    assert_eq!(sum["per_robot"][0]["host"], serde_json::Value::Null);
    // No robot ran a tick without a cross-host beacon it waited for.
    assert_eq!(sum["latency_cross_host_ns"]["late_ticks"], 0, "{sum}");
    // And every cross-host link was relayed before tick 0.
    assert_eq!(sum["latency_cross_host_ns"]["unprobed_links"], 0, "{sum}");
    let a = std::fs::read(one_out.join("trajectory.csv")).unwrap();
    let b = std::fs::read(out.join("trajectory.csv")).unwrap();
    let lines = |t: &[u8]| -> Vec<String> {
        String::from_utf8_lossy(t)
            .lines()
            .map(str::to_owned)
            .collect()
    };
    assert!(a.len() > 1000);
    assert!(
        a == b,
        "trajectory.csv differs between one host and two, first at line {}; the split run's \
         warnings:\n{}",
        support::first_difference(&lines(&a), &lines(&b)).map_or(0, |i| i + 1),
        warnings(&run)
    );

    // The cross-host latency (half round trip) beside the same-host one.
    let cross = &sum["latency_cross_host_ns"];
    assert!(cross["samples"].as_u64().unwrap() > 0, "{cross}");
    assert!(cross["p50"].as_u64().unwrap() > 0);
    assert!(cross["p99"].as_u64().unwrap() >= cross["p50"].as_u64().unwrap());
    assert!(sum["latency_ns"]["samples"].as_u64().unwrap() > 0);
    assert_eq!(sum["hosts"][0]["name"], "b");
    assert!(
        sum["hosts"][0]["link_latency_ns"]["samples"]
            .as_u64()
            .unwrap()
            > 0
    );
    let links = sum["links"].as_array().unwrap();
    assert!(links.iter().any(|l| l["cross_host"] == true));
    assert!(links.iter().any(|l| l["cross_host"] == false));
    assert_nothing_left(&run);
    assert_nothing_left(&one);
}

#[test]
fn paper_7_split_over_two_hosts_completes_in_realtime() {
    let run = support::run_id();
    let (s, a, out) = split_run(&run, "4-6", &["--mode", "realtime"]);
    assert!(s.success(), "the split run ended with {s}");
    assert!(a.success(), "the agent ended with {a}");
    let sum = support::summary(&out);
    assert_eq!(sum["mode"], "realtime");
    assert_eq!(sum["completed"], true);
    assert_all_alive(&sum);
    // Seeking works across the tunnel in realtime. Not `all_reached`: a realtime run acts on
    // whatever beacons have arrived by each deadline, so its outcome depends on the machine's
    // load (one CI run under load had a robot end 0.201 m out against the 0.2 m goal), while
    // lockstep, above, is the exact check. Every robot ends within twice the goal radius.
    let goal = 0.2; // paper-7's `goal.radius_m`
    for r in sum["per_robot"].as_array().unwrap() {
        let d = r["final_distance_m"].as_f64().unwrap();
        assert!(d < 2.0 * goal, "robot {} ended {d} m out: {sum}", r["id"]);
    }
    // Beacons flowed both ways across the tunnel, in time for most ticks.
    let links = sum["links"].as_array().unwrap();
    let cross: Vec<_> = links.iter().filter(|l| l["cross_host"] == true).collect();
    assert_eq!(cross.len(), 2 * 4 * 3, "{sum}");
    for l in cross {
        let (sent, delivered) = (
            l["sent"].as_u64().unwrap(),
            l["delivered"].as_u64().unwrap(),
        );
        assert!(
            2 * delivered > sent,
            "link {} → {}: {l}",
            l["from"],
            l["to"]
        );
    }
    assert!(sum["latency_cross_host_ns"]["samples"].as_u64().unwrap() > 0);
    assert_nothing_left(&run);
}

#[test]
fn a_sigkilled_agent_s_robots_are_dead_for_good_and_host_b_is_clean_after_its_next_start() {
    tunnel_bin();
    let run = support::run_id();
    let out = support::out_dir(&run);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let fleet = support::bin_dir().join("fleet");
    let mut sup = spawn_logged(
        &fleet,
        &[
            "run",
            "paper-7",
            "--run-id",
            &run,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--no-plots",
            "--host",
            "b=4,5,6",
            "--listen",
            &endpoint,
            "--set",
            "supervisor.lockstep_timeout_s=3",
        ],
        &format!("{run}-fleet"),
    );
    let mut agent = spawn_logged(
        &fleet,
        &[
            "agent",
            "--connect",
            &endpoint,
            "--run",
            &run,
            "--host",
            "b",
        ],
        &format!("{run}-agent"),
    );
    let agent_pid = agent.id();
    // The run is under way: host b's robots run, and the world has recorded some ticks.
    let csv = out.join("trajectory.csv");
    assert!(
        eventually(Duration::from_secs(120), || {
            let robots = support::processes_of_run(&run)
                .into_iter()
                .filter(|p| p.ppid == agent_pid && p.cmdline.iter().any(|c| c == "--robot"))
                .count();
            robots == 3 && std::fs::metadata(&csv).is_ok_and(|m| m.len() > 20_000)
        }),
        "host b's robots never ran"
    );
    support::kill(agent_pid, libc::SIGKILL);
    let _ = agent.wait();
    // No robot of host b survives its agent.
    assert!(
        eventually(Duration::from_secs(10), || support::processes_of_run(&run)
            .iter()
            .all(|p| !p.cmdline.iter().any(|c| c == "--robot")
                || !p.cmdline.windows(2).any(
                    |w| w[0] == "--robot" && ["4", "5", "6"].contains(&w[1].as_str())
                ))),
        "a robot of host b survived its agent"
    );
    let s = wait_for(&mut sup, Duration::from_secs(300), "fleet run");
    assert!(s.success(), "the run did not go on without host b: {s}");
    let sum = support::summary(&out);
    assert_eq!(sum["completed"], true);
    for i in 0..7 {
        let alive = sum["per_robot"][i]["alive"].as_bool().unwrap();
        assert_eq!(alive, i < 4, "robot {i}: {}", sum["per_robot"][i]);
        assert_eq!(sum["per_robot"][i]["restarts"], 0);
    }
    assert_eq!(sum["hosts"][0]["lost"], true);
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    for i in 4..7 {
        assert!(
            events
                .lines()
                .any(|l| l.contains("\"dead\"") && l.contains(&format!("\"robot\":{i}"))),
            "no death of robot {i} in events.jsonl"
        );
    }
    // Host b's next start (an agent of another run) removes what the killed one left.
    let other = support::run_id();
    let mut next = spawn_logged(
        &fleet,
        &[
            "agent",
            "--connect",
            &format!("tcp/127.0.0.1:{}", free_port()),
            "--run",
            &other,
            "--host",
            "b",
            "--join-timeout",
            "0.5",
        ],
        &format!("{other}-agent"),
    );
    let _ = wait_for(&mut next, Duration::from_secs(60), "the next agent");
    assert_nothing_left(&run);
    assert_nothing_left(&other);
    // Nor the killed agent's working folder (its copy of the scenario).
    for r in [&run, &other] {
        let dir = std::env::temp_dir().join(format!("fleet-agent-{r}-b"));
        assert!(!dir.exists(), "{} was left", dir.display());
    }
}

#[test]
fn bench_scale_reports_a_two_host_split_beside_the_one_host_figure() {
    tunnel_bin();
    let keep = support::out_dir(&support::run_id());
    let out = support::run_fleet(&[
        "bench",
        "scale",
        "--robots",
        "4",
        "--topology",
        "all",
        "--duration",
        "1",
        "--rounds",
        "1",
        "--no-raw",
        "--split",
        "--json",
        "--keep",
        keep.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let row = &doc[0];
    assert!(row["ticks_per_s"].as_f64().unwrap() > 0.0, "{row}");
    let split = &row["split"];
    assert_eq!(split["hosts"], 2, "{row}");
    assert_eq!(split["robots_on_b"], 2, "{row}");
    assert!(split["ticks_per_s"].as_f64().unwrap() > 0.0, "{row}");
    assert!(split["cross_host_p50_ns"].as_f64().unwrap() > 0.0, "{row}");
    // The split run really ran robots 2 and 3 on host b, and completed.
    let sum: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(keep.join("all-4").join("split").join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(sum["completed"], true, "{sum}");
    for i in 0..4 {
        let host = &sum["per_robot"][i]["host"];
        assert_eq!(host.as_str() == Some("b"), i >= 2, "robot {i}: {host}");
    }
    assert_eq!(sum["hosts"][0]["lost"], false, "{sum}");
}
