//! Untrusted shared memory: a process that publishes garbage into a robot's beacon and
//! command services crashes nothing; the receivers reject and count it, and the rejections are
//! events of the run (`events.jsonl` and `/events` of `run.mcap`).

use std::process::Command;

use crate::support::*;

#[test]
fn garbage_in_a_beacon_service_is_rejected_and_counted() {
    let id = run_id();
    let out = out_dir(&id);
    let mut fleet = spawn_fleet(&[
        "run",
        "paper-3",
        "--mode",
        "realtime",
        "--duration",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        &id,
    ]);
    let garbage = Command::new(fixture("fleet-fixture-garbage"))
        .args([
            "--run", &id, "--robot", "0", "--robots", "3", "--count", "300",
        ])
        .status()
        .unwrap();
    assert!(
        garbage.success(),
        "the garbage fixture found the robots listening"
    );
    assert!(fleet.wait().unwrap().success());
    let s = summary(&out);
    let per = s["per_robot"].as_array().unwrap();
    for r in per {
        assert_eq!(r["alive"], true, "nothing crashed");
    }
    assert!(per[1]["rejected_messages"].as_u64().unwrap() > 0, "{s}");
    assert!(per[2]["rejected_messages"].as_u64().unwrap() > 0, "{s}");
    assert!(s["world_rejected_messages"].as_u64().unwrap() > 0, "{s}");
    let msgs = crate::mcap::messages(&out.join("run.mcap"));
    let events = crate::mcap::json_of("/events", &msgs);
    for robot in [
        serde_json::json!(1),
        serde_json::json!(2),
        serde_json::Value::Null,
    ] {
        assert!(
            events
                .iter()
                .any(|e| e["event"] == "rejected" && e["robot"] == robot),
            "no rejected event of {robot} in run.mcap: {events:?}"
        );
    }
    assert!(shm_files(&id).is_empty(), "{:?}", shm_files(&id));
}
