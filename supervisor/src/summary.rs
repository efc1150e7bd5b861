//! `summary.json`: what a run measured (SPEC §7), unknown values as `null`.

use serde_json::{json, Value};

use ipc_types::latency;
use ipc_types::scenario::Scenario;

use crate::metrics::Outcome;

/// A fault or an unplanned death, as the summary lists it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FaultRecord {
    /// `kill`, `pause`, … for injected faults; `crash` for a robot that died on its own,
    /// `hang` for one declared dead because it stopped answering.
    pub kind: String,
    /// The robot, or `None` for the world.
    pub robot: Option<u32>,
    /// Sim time of the injection (`None` when nobody injected it).
    pub at_s: Option<f64>,
    /// Sim time at which the world declared the robot dead.
    pub detected_at_s: Option<f64>,
    /// Sim time at which a restarted robot was back.
    pub restarted_at_s: Option<f64>,
    /// Pause: sim time at which the robot ran again.
    pub resumed_at_s: Option<f64>,
    /// Partition, link fault, lie: end of the window.
    pub ends_s: Option<f64>,
    /// Sim time from which the team agreed again, once the fault was over (SPEC §8).
    pub reconverged_at_s: Option<f64>,
    /// Realtime: wall ms from the kill to the world declaring the robot dead.
    pub detection_delay_ms: Option<f64>,
    /// Realtime: wall ms from the death to the restarted robot being back.
    pub restart_delay_ms: Option<f64>,
    /// How the process ended, in words.
    pub detail: Option<String>,
}

/// Statistics of one directed link, over every incarnation of the receiver.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkRecord {
    /// Sender.
    pub from: u32,
    /// Receiver.
    pub to: u32,
    /// Beacons the sender published while the receiver listened.
    pub sent: u64,
    /// Beacons that reached the receiver.
    pub received: u64,
    /// Beacons the receiver's controller heard.
    pub delivered: u64,
    /// Beacons the link model dropped.
    pub dropped: u64,
    /// Extra copies delivered.
    pub duplicated: u64,
    /// Delivered latency quantiles of the longest-listening incarnation, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Largest, ns.
    pub max_ns: u64,
}

impl LinkRecord {
    /// The record of one report.
    pub fn new(from: u32, to: u32, l: &ipc_types::robot_to_robot::LinkStat) -> Self {
        Self {
            from,
            to,
            sent: l.sent,
            received: l.received,
            delivered: l.delivered,
            dropped: l.dropped,
            duplicated: l.duplicated,
            p50_ns: l.p50_ns,
            p99_ns: l.p99_ns,
            max_ns: l.max_ns,
        }
    }

    /// Adds another incarnation's report of the same link.
    pub fn add(&mut self, l: &ipc_types::robot_to_robot::LinkStat) {
        if l.received > self.received {
            self.p50_ns = l.p50_ns;
            self.p99_ns = l.p99_ns;
        }
        self.max_ns = self.max_ns.max(l.max_ns);
        self.sent += l.sent;
        self.received += l.received;
        self.delivered += l.delivered;
        self.dropped += l.dropped;
        self.duplicated += l.duplicated;
    }
}

/// Latency over every robot's accepted beacons.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Latency {
    /// Merged histogram ([`ipc_types::latency`] buckets).
    pub hist: Vec<u64>,
    /// Largest latency, ns.
    pub max_ns: u64,
}

impl Latency {
    /// An empty histogram.
    pub fn new() -> Self {
        Self {
            hist: vec![0; latency::BUCKETS],
            max_ns: 0,
        }
    }

    /// Adds one robot's report.
    pub fn merge(&mut self, hist: &[u64], max_ns: u64) {
        for (a, b) in self.hist.iter_mut().zip(hist) {
            *a += b;
        }
        self.max_ns = self.max_ns.max(max_ns);
    }

    fn to_json(&self) -> Value {
        let samples: u64 = self.hist.iter().sum();
        if samples == 0 {
            return json!({"p50": null, "p99": null, "max": null, "samples": 0});
        }
        json!({
            "p50": latency::quantile(&self.hist, 0.50),
            "p99": latency::quantile(&self.hist, 0.99),
            "max": self.max_ns,
            "samples": samples,
        })
    }
}

/// Everything the summary says beyond the metrics.
#[derive(Debug, Clone)]
pub struct RunFacts<'a> {
    /// The resolved scenario.
    pub scenario: &'a Scenario,
    /// The run id.
    pub run_id: &'a str,
    /// Whether the run reached its duration.
    pub completed: bool,
    /// Why it failed, when it did.
    pub failure: Option<String>,
    /// Exit code of `fleet run`.
    pub exit_code: i32,
    /// Wall time from start to finish, seconds.
    pub wall_time_s: f64,
    /// Wall time from launch until every process was connected, ms.
    pub startup_ms: Option<f64>,
    /// Faults and deaths.
    pub faults: &'a [FaultRecord],
    /// Restarts per robot.
    pub restarts: &'a [u32],
    /// Beacon latency.
    pub latency: &'a Latency,
    /// Per-link statistics.
    pub links: &'a [LinkRecord],
    /// Cross-host beacon latency (half the round trip of echoed beacons), when the run spans
    /// hosts.
    pub cross_latency: Option<&'a Latency>,
    /// The other hosts.
    pub hosts: &'a [HostRecord],
    /// Per robot: the host it ran on (`None`: home).
    pub placement: &'a [Option<String>],
}

/// One other host of a run.
#[derive(Debug, Clone)]
pub struct HostRecord {
    /// Its name.
    pub name: String,
    /// The robots it ran.
    pub robots: Vec<u32>,
    /// Whether its agent fell silent during the run.
    pub lost: bool,
    /// The supervisor ⇄ agent link's latency: half the heartbeat round trip.
    pub link: Latency,
}

fn num(v: Option<f64>) -> Value {
    match v {
        Some(x) if x.is_finite() => json!(x),
        _ => Value::Null,
    }
}

fn link_json(l: &LinkRecord, placement: &[Option<String>]) -> Value {
    let q = |v: u64| (l.received > 0).then_some(v);
    let host = |i: u32| placement.get(i as usize).cloned().flatten();
    let cross = host(l.from) != host(l.to);
    json!({
        "cross_host": cross,
        "from": l.from,
        "to": l.to,
        "sent": l.sent,
        "received": l.received,
        "delivered": l.delivered,
        "dropped": l.dropped,
        "duplicated": l.duplicated,
        // Across hosts the publish stamp is another clock's: see `latency_cross_host_ns`.
        "latency_ns": if cross {
            json!({"p50": null, "p99": null, "max": null})
        } else {
            json!({"p50": q(l.p50_ns), "p99": q(l.p99_ns), "max": q(l.max_ns)})
        },
    })
}

/// The summary document.
pub fn build(f: &RunFacts<'_>, o: &Outcome) -> Value {
    let s = f.scenario;
    let faults: Vec<Value> = f
        .faults
        .iter()
        .map(|r| {
            json!({
                "kind": r.kind,
                "robot": r.robot,
                "at_s": num(r.at_s),
                "detected_at_s": num(r.detected_at_s),
                "restarted_at_s": num(r.restarted_at_s),
                "resumed_at_s": num(r.resumed_at_s),
                "ends_s": num(r.ends_s),
                "reconverged_at_s": num(r.reconverged_at_s),
                "detection_delay_ms": num(r.detection_delay_ms),
                "restart_delay_ms": num(r.restart_delay_ms),
                "detail": r.detail,
            })
        })
        .collect();
    let per_robot: Vec<Value> = o
        .per_robot
        .iter()
        .enumerate()
        .map(|(i, r)| {
            json!({
                "id": i,
                "host": f.placement.get(i).cloned().flatten(),
                "honest": !s.is_byzantine(i as u32),
                "alive": r.alive,
                "reached": r.reached,
                "final_distance_m": num(r.final_distance_m),
                "path_length_m": r.path_length_m,
                "restarts": f.restarts.get(i).copied().unwrap_or(0),
                "rejected_messages": r.rejected,
            })
        })
        .collect();
    let links: Vec<Value> = f.links.iter().map(|l| link_json(l, f.placement)).collect();
    let hosts: Vec<Value> = f
        .hosts
        .iter()
        .map(|h| {
            json!({
                "name": h.name,
                "robots": h.robots,
                "lost": h.lost,
                "link_latency_ns": h.link.to_json(),
            })
        })
        .collect();
    let mut doc = json!({
        "scenario": s.name,
        "run_id": f.run_id,
        "seed": s.seed,
        "mode": s.mode.as_str(),
        "controller": s.controller.kind.as_str(),
        "robots": s.robots.count,
        "dt_s": s.dt_s,
        "duration_s": s.duration_s,
        "sim_time_s": o.sim_time_s,
        "wall_time_s": f.wall_time_s,
        "startup_ms": num(f.startup_ms),
        "ticks": o.ticks_seen,
        "completed": f.completed,
        "failure": f.failure,
        "exit_code": f.exit_code,
        "source": s.field.source,
        "all_reached": o.time_to_source_s.is_some(),
        "time_to_source_s": num(o.time_to_source_s),
        "normalised_time": num(o.normalised_time),
        "consensus_time_s": num(o.consensus_time_s),
        "min_pair_distance_m": num(o.min_pair_distance_m),
        "collisions": o.collisions,
        "obstacle_collisions": o.obstacle_collisions,
        "latency_ns": f.latency.to_json(),
        "deadline_misses": o.deadline_misses,
        "world_rejected_messages": o.world_rejected,
        "truth_gaps": o.gaps,
        "faults": faults,
        "per_robot": per_robot,
        "links": links,
    });
    if let Some(cross) = f.cross_latency {
        let mut c = cross.to_json();
        c["method"] = json!("half the round trip of beacons echoed by robots on another host");
        doc["latency_cross_host_ns"] = c;
        doc["hosts"] = json!(hosts);
    }
    doc
}
