//! Fault injection on the real binaries: kills with and without restarts, chaos, a killed
//! world, pauses, partitions, lossy links, and many kill/restart cycles without leaks. In
//! lockstep every recorded time is exact and repeats; realtime delays are wall-clock numbers.

use serde_json::Value;

use crate::support::*;

/// Runs `fleet run` with `args` into a fresh folder; returns (exit code, folder, summary).
fn run(args: &[&str]) -> (i32, std::path::PathBuf, Value) {
    let (r, id, out) = run_fresh(args);
    assert!(processes_of_run(&id).is_empty(), "{id} left processes");
    assert!(shm_files(&id).is_empty(), "{id} left {:?}", shm_files(&id));
    let code = r.status.code().unwrap_or(-1);
    let s = summary(&out);
    (code, out, s)
}

fn events(out: &std::path::Path) -> Vec<Value> {
    std::fs::read_to_string(out.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn fault<'a>(s: &'a Value, kind: &str, robot: u64) -> &'a Value {
    s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == kind && f["robot"] == robot)
        .unwrap_or_else(|| panic!("no {kind} fault of robot {robot} in {}", s["faults"]))
}

const RESTART: [&str; 4] = [
    "--set",
    "supervisor.restart=on-failure",
    "--set",
    "supervisor.restart_delay_s=1.0",
];

#[test]
fn a_killed_robot_is_detected_at_its_tick_and_back_after_the_delay_the_same_every_run() {
    let mut args = vec!["paper-3", "--seed", "3", "--kill", "1@2.0"];
    args.extend_from_slice(&RESTART);
    let (code, out, s) = run(&args);
    assert_eq!(code, 0);
    let f = fault(&s, "kill", 1);
    assert_eq!(f["at_s"], 2.0);
    assert_eq!(f["detected_at_s"], 2.0, "detected at the kill's own tick");
    assert_eq!(
        f["restarted_at_s"], 3.0,
        "back restart_delay_s of sim time later"
    );
    assert_eq!(s["per_robot"][1]["restarts"], 1);
    assert_eq!(s["per_robot"][1]["alive"], true);
    assert_eq!(
        s["all_reached"], true,
        "the restarted robot reaches the source with the rest"
    );
    let (_, out2, s2) = run(&args);
    assert_eq!(
        s2["faults"],
        s["faults"]
            .clone()
            .as_array()
            .map(|a| {
                // Wall-clock delays differ between runs; everything in sim time must not.
                let mut a = a.clone();
                for (x, y) in a.iter_mut().zip(s2["faults"].as_array().unwrap()) {
                    x["detection_delay_ms"] = y["detection_delay_ms"].clone();
                    x["restart_delay_ms"] = y["restart_delay_ms"].clone();
                }
                Value::Array(a)
            })
            .unwrap()
    );
    for file in ["trajectory.csv", "events.jsonl"] {
        assert!(
            std::fs::read(out.join(file)).unwrap() == std::fs::read(out2.join(file)).unwrap(),
            "{file} differs between two runs"
        );
    }
}

#[test]
fn a_realtime_kill_reports_its_detection_and_restart_delays_in_wall_time() {
    let mut args = vec![
        "paper-3",
        "--mode",
        "realtime",
        "--duration",
        "4",
        "--kill",
        "1@1.0",
    ];
    args.extend_from_slice(&[
        "--set",
        "supervisor.restart=on-failure",
        "--set",
        "supervisor.restart_delay_s=0.5",
    ]);
    let (code, _, s) = run(&args);
    assert_eq!(code, 0);
    let f = fault(&s, "kill", 1);
    let det = f["detection_delay_ms"]
        .as_f64()
        .expect("a measured detection delay");
    let rst = f["restart_delay_ms"]
        .as_f64()
        .expect("a measured restart delay");
    assert!(det >= 0.0);
    assert!(rst >= 500.0, "the restart waited restart_delay_s: {rst} ms");
    assert!(f["restarted_at_s"].as_f64().unwrap() > f["detected_at_s"].as_f64().unwrap());
}

#[test]
fn chaos_kills_through_paper_7_are_each_detected_and_recovered() {
    let mut args = vec!["paper-7", "--chaos", "8", "--controller", "gradient"];
    args.extend_from_slice(&[
        "--set",
        "supervisor.restart=on-failure",
        "--set",
        "supervisor.restart_delay_s=0.5",
    ]);
    let (code, out, s) = run(&args);
    assert_eq!(code, 0);
    let kills: Vec<&Value> = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "kill")
        .collect();
    assert!(
        !kills.is_empty(),
        "a 30 s run at 8 kills a minute kills someone"
    );
    let tick = |v: &Value| (v.as_f64().unwrap() / 0.01).round() as u64;
    for k in &kills {
        assert_eq!(
            tick(&k["detected_at_s"]),
            tick(&k["at_s"]),
            "detected at its tick: {k}"
        );
        if k["at_s"].as_f64().unwrap() < 29.0 {
            assert!(k["restarted_at_s"].is_number(), "{k}");
        }
    }
    // The survivors, and the restarted, converge on the source.
    assert_eq!(s["all_reached"], true, "{}", s["per_robot"]);
    let ev = events(&out);
    assert_eq!(
        ev.iter().filter(|e| e["event"] == "kill").count(),
        kills.len()
    );
}

#[test]
fn killing_the_world_ends_the_run_with_exit_1_and_a_complete_record() {
    let dir = std::env::temp_dir().join("fleet-tests").join(run_id());
    let file = scenario_file(
        &dir,
        "wk.toml",
        "name = \"world-kill\"\nduration_s = 5.0\n[[faults]]\nkind = \"kill\"\nprocess = \"world\"\nat_s = 1.0\n",
    );
    let (code, out, s) = run(&[file.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert_eq!(s["completed"], false);
    assert!(s["failure"].as_str().unwrap().contains("world"));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let last_t: f64 = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 100 * 3,
        "ticks 0..99 of three robots"
    );
    assert!((last_t - 0.99).abs() < 1e-9);
    assert!(events(&out)
        .iter()
        .any(|e| e["event"] == "kill_world" && e["tick"] == 100));
}

#[test]
fn a_paused_robot_keeps_its_last_command_and_answers_again() {
    let (code, out, s) = run(&["paper-3", "--duration", "5", "--pause", "2@2:1"]);
    assert_eq!(code, 0);
    let f = fault(&s, "pause", 2);
    assert_eq!(f["detected_at_s"], 2.0);
    assert_eq!(f["resumed_at_s"], 3.0);
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let cmds: Vec<(f64, String)> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[1] == "2")
        .map(|f| (f[0].parse().unwrap(), format!("{},{}", f[5], f[6])))
        .collect();
    let during: std::collections::HashSet<&String> = cmds
        .iter()
        .filter(|(t, _)| *t >= 2.0 && *t < 2.995)
        .map(|(_, c)| c)
        .collect();
    assert_eq!(during.len(), 1, "zero-order hold while paused: {during:?}");
    let after: std::collections::HashSet<&String> = cmds
        .iter()
        .filter(|(t, _)| *t >= 3.0 && *t < 4.0)
        .map(|(_, c)| c)
        .collect();
    assert!(after.len() > 1, "it controls again after the pause");
    assert_eq!(s["per_robot"][2]["alive"], true);
}

#[test]
fn a_partition_of_paper_7_heals_and_the_summary_shows_reconvergence() {
    let dir = std::env::temp_dir().join("fleet-tests").join(run_id());
    let text = scenario_of("paper-7").replace("name = \"paper-7\"", "name = \"partitioned\"")
        + "\n[[faults]]\nkind = \"partition\"\ngroups = [[0, 1, 2], [3, 4, 5, 6]]\nfrom_s = 5.0\nto_s = 10.0\n";
    let file = scenario_file(&dir, "part.toml", &text);
    let (code, out, s) = run(&[file.to_str().unwrap(), "--controller", "gradient"]);
    assert_eq!(code, 0);
    let f = &s["faults"][0];
    assert_eq!(f["kind"], "partition");
    assert_eq!(f["detected_at_s"], 5.0);
    assert_eq!(f["ends_s"], 10.0);
    let re = f["reconverged_at_s"]
        .as_f64()
        .expect("the fleet agrees again after the heal");
    assert!(re >= 10.0);
    let ev = events(&out);
    assert!(ev
        .iter()
        .any(|e| e["event"] == "partition" && e["tick"] == 500));
    assert!(ev.iter().any(|e| e["event"] == "heal" && e["tick"] == 1000));
    // Both groups keep moving while apart.
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    for robot in ["0", "5"] {
        let xs: Vec<(f64, f64)> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[1] == robot)
            .map(|f| (f[0].parse().unwrap(), f[5].parse::<f64>().unwrap().abs()))
            .filter(|(t, _)| *t >= 5.0 && *t < 10.0)
            .collect();
        assert!(
            xs.iter().any(|(_, v)| *v > 0.0),
            "robot {robot} moved during the partition"
        );
    }
}

/// The text of a built-in scenario.
fn scenario_of(name: &str) -> String {
    String::from_utf8(run_fleet(&["scenario", "show", name]).stdout).unwrap()
}

#[test]
fn lossy_delayed_links_in_realtime_match_the_configured_loss() {
    let dir = std::env::temp_dir().join("fleet-tests").join(run_id());
    let text = scenario_of("paper-3").replace("name = \"paper-3\"", "name = \"lossy\"")
        + "\n[[faults]]\nkind = \"link\"\nfrom_s = 0.0\nloss = 0.3\ndelay_ms = 50.0\njitter_ms = 10.0\n";
    let file = scenario_file(&dir, "lossy.toml", &text);
    let (code, _, s) = run(&[
        file.to_str().unwrap(),
        "--mode",
        "realtime",
        "--duration",
        "5",
    ]);
    assert_eq!(code, 0);
    let links = s["links"].as_array().unwrap();
    assert_eq!(links.len(), 6, "three robots, six directed links");
    let (mut delivered, mut dropped) = (0.0, 0.0);
    for l in links {
        delivered += l["delivered"].as_f64().unwrap();
        dropped += l["dropped"].as_f64().unwrap();
        assert!(l["sent"].as_u64().unwrap() > 300);
        let p50 = l["latency_ns"]["p50"].as_f64().unwrap();
        assert!(p50 > 0.0);
    }
    let share = dropped / (delivered + dropped);
    // Six links times ~490 beacons: a binomial share's standard deviation is ~0.008.
    assert!((share - 0.3).abs() < 0.04, "dropped share {share}");
}

/// Open file descriptors and resident memory (kB) of a process.
fn resources(pid: u32) -> (usize, u64) {
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count())
        .unwrap_or(0);
    let rss = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1).map(|v| v.parse().unwrap_or(0)))
        })
        .unwrap_or(0);
    (fds, rss)
}

#[test]
fn two_hundred_kill_and_restart_cycles_leak_nothing() {
    let dir = std::env::temp_dir().join("fleet-tests").join(run_id());
    let mut text =
        String::from("name = \"cycles\"\nduration_s = 41.0\n[controller]\nkind = \"esc\"\n");
    for k in 0..200 {
        text += &format!(
            "[[faults]]\nkind = \"kill\"\nrobot = {}\nat_s = {:.2}\nrestart_after_s = 0.05\n",
            k % 3,
            0.5 + k as f64 * 0.2
        );
    }
    let file = scenario_file(&dir, "cycles.toml", &text);
    let id = run_id();
    let out = out_dir(&id);
    let mut fleet = spawn_fleet(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
        "--no-plots",
    ]);
    let sup = fleet.id();
    // Files and descriptors come and go as robots die and reconnect, so compare the median
    // of the counts sampled over a stretch of cycles early on with the median over a stretch
    // late on: a leak of one per cycle would raise it by 140. The median is the count of the
    // usual state, all three robots connected; a robot is dead for only a few milliseconds
    // of a lockstep cycle, and whether a sample lands in one is luck (the fewest seen, which
    // this test first compared, once rose by 6 when the late stretch caught none). Sampling
    // under load still jitters the files by a few, so they may rise by a tenth of that
    // leak, 14.
    let monitor = crate::deaths::Monitor::attach(&id, 3);
    let median = |mut v: Vec<usize>| {
        v.sort_unstable();
        v[v.len() / 2]
    };
    let window = |from: u64, to: u64| {
        monitor.wait_for_tick(from);
        let world = world_process(&id);
        let (mut sup_fds, mut world_fds, mut files) = (Vec::new(), Vec::new(), Vec::new());
        let (mut srss, mut wrss) = (0u64, 0u64);
        while monitor.latest() < to || sup_fds.is_empty() {
            let (sfd, s) = resources(sup);
            let (wfd, w) = resources(world.pid);
            sup_fds.push(sfd);
            world_fds.push(wfd);
            files.push(shm_files(&id).len());
            (srss, wrss) = (s, w);
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let samples = sup_fds.len();
        (
            median(sup_fds),
            median(world_fds),
            median(files),
            srss,
            wrss,
            samples,
        )
    };
    // Cycle k kills at tick 50 + 20 k: cycles 20 to 45, and cycles 160 to 185.
    let early = window(450, 950);
    let late = window(3_250, 3_750);
    drop(monitor);
    assert!(fleet.wait().unwrap().success());
    let s = summary(&out);
    let restarts: u64 = s["per_robot"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["restarts"].as_u64().unwrap())
        .sum();
    assert_eq!(restarts, 200);
    eprintln!(
        "medians early {early:?}, late {late:?} (supervisor fds, world fds, files, RSS kB, samples)"
    );
    assert!(
        late.0 <= early.0 + 3,
        "supervisor fds {} -> {}",
        early.0,
        late.0
    );
    assert!(late.1 <= early.1 + 3, "world fds {} -> {}", early.1, late.1);
    assert!(
        late.2 <= early.2 + 14,
        "shared-memory files {} -> {}",
        early.2,
        late.2
    );
    assert!(
        late.3 <= early.3 + 2048,
        "supervisor RSS {} -> {} kB",
        early.3,
        late.3
    );
    assert!(
        late.4 <= early.4 + 2048,
        "world RSS {} -> {} kB",
        early.4,
        late.4
    );
}
