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
            return json!({"p50": null, "p99": null, "max": null, "samples": 0, "histogram": []});
        }
        json!({
            "p50": latency::quantile(&self.hist, 0.50),
            "p99": latency::quantile(&self.hist, 0.99),
            "p999": latency::quantile(&self.hist, 0.999),
            "max": self.max_ns,
            "samples": samples,
            "histogram": histogram_json(&self.hist),
        })
    }
}

/// The non-empty buckets of an [`ipc_types::latency`] histogram as `[[low_ns, count], …]`.
pub fn histogram_json(hist: &[u64]) -> Value {
    Value::Array(
        hist.iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(|(i, &c)| json!([latency::bucket_low(i), c]))
            .collect(),
    )
}

/// Realtime mode: per-tick deadline accounting and how late the world's ticks came, from the
/// truth frames as they arrive (the supervisor's side; nothing here is on the robots' or the
/// world's path).
///
/// - Deadline misses: the world counts, at every tick boundary, each live robot whose command
///   for that tick had not arrived; the truth header carries the running total, so the
///   difference between two frames is that tick's misses.
/// - Lateness: the world schedules tick k's boundary at `t0 + (k + 1)·dt` and stamps the truth
///   when it publishes it; a frame's lateness is its stamp minus the first frame's stamp minus
///   `(k − k_first)·dt` (negative values count as 0), into a log-linear histogram.
#[derive(Debug, Clone, PartialEq)]
pub struct TickTiming {
    dt_ns: f64,
    first: Option<(u64, u64)>,
    last_misses: u64,
    last_tick: Option<u64>,
    /// Frames seen.
    pub ticks: u64,
    /// Ticks at which at least one robot missed its deadline.
    pub ticks_with_misses: u64,
    /// Most robots that missed the deadline of one tick.
    pub max_misses_in_a_tick: u64,
    /// Total deadline misses (robot-ticks).
    pub misses: u64,
    /// Lateness histogram ([`ipc_types::latency`] buckets).
    pub lateness: Vec<u64>,
    /// Largest lateness, ns.
    pub max_lateness_ns: u64,
}

impl TickTiming {
    /// Empty accounting for ticks of `dt_s`.
    pub fn new(dt_s: f64) -> Self {
        Self {
            dt_ns: dt_s * 1e9,
            first: None,
            last_misses: 0,
            last_tick: None,
            ticks: 0,
            ticks_with_misses: 0,
            max_misses_in_a_tick: 0,
            misses: 0,
            lateness: vec![0; latency::BUCKETS],
            max_lateness_ns: 0,
        }
    }

    /// Takes in one truth frame: its tick, its stamp and the running total of misses.
    pub fn observe(&mut self, tick: u64, stamp_ns: u64, deadline_misses: u64) {
        if self.last_tick.is_some_and(|t| tick <= t) {
            return;
        }
        self.last_tick = Some(tick);
        self.ticks += 1;
        let d = deadline_misses.saturating_sub(self.last_misses);
        self.last_misses = self.last_misses.max(deadline_misses);
        self.misses = self.last_misses;
        if d > 0 {
            self.ticks_with_misses += 1;
            self.max_misses_in_a_tick = self.max_misses_in_a_tick.max(d);
        }
        let (k0, s0) = *self.first.get_or_insert((tick, stamp_ns));
        let due = s0 as f64 + (tick - k0) as f64 * self.dt_ns;
        let late = (stamp_ns as f64 - due).max(0.0) as u64;
        self.lateness[latency::bucket(late)] += 1;
        self.max_lateness_ns = self.max_lateness_ns.max(late);
    }

    /// The summary's `realtime` object.
    pub fn to_json(&self) -> Value {
        let q = |p: f64| latency::quantile(&self.lateness, p);
        json!({
            "ticks": self.ticks,
            "deadline_misses": self.misses,
            "ticks_with_deadline_misses": self.ticks_with_misses,
            "max_deadline_misses_in_a_tick": self.max_misses_in_a_tick,
            "tick_lateness_ns": {
                "p50": q(0.5),
                "p99": q(0.99),
                "p999": q(0.999),
                "max": (self.ticks > 0).then_some(self.max_lateness_ns),
                "histogram": histogram_json(&self.lateness),
            },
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
    /// Realtime mode: per-tick deadline accounting and tick lateness (`None` in lockstep).
    pub tick_timing: Option<&'a TickTiming>,
    /// Per-link statistics.
    pub links: &'a [LinkRecord],
    /// Cross-host beacon latency (half the round trip of echoed beacons), when the run spans
    /// hosts.
    pub cross_latency: Option<&'a Latency>,
    /// Lockstep across hosts: robot-ticks run without a cross-host beacon that was waited
    /// for (the wait's bound ran out).
    pub cross_late_ticks: u64,
    /// Lockstep across hosts: cross-host links given up on before tick 0 (their setup probe
    /// never came within the wait). Both 0: the run is the one-host run tick for tick.
    pub cross_unprobed: u64,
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
        "realtime": f.tick_timing.map(TickTiming::to_json),
        "world_rejected_messages": o.world_rejected,
        "truth_gaps": o.gaps,
        "faults": faults,
        "per_robot": per_robot,
        "links": links,
    });
    if let Some(cross) = f.cross_latency {
        let mut c = cross.to_json();
        c["method"] = json!("half the round trip of beacons echoed by robots on another host");
        c["late_ticks"] = json!(f.cross_late_ticks);
        c["unprobed_links"] = json!(f.cross_unprobed);
        doc["latency_cross_host_ns"] = c;
        doc["hosts"] = json!(hosts);
    }
    doc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_timing_counts_misses_per_tick_and_lateness_against_the_schedule() {
        let mut t = TickTiming::new(0.01);
        // Ticks 0..4 at 10 ms; tick 2 comes 3 ms late and two robots miss it, tick 3 one.
        t.observe(0, 1_000_000, 0);
        t.observe(1, 11_000_000, 0);
        t.observe(2, 24_000_000, 2);
        t.observe(3, 31_000_000, 3);
        t.observe(3, 99_000_000, 9); // a repeat is ignored
        assert_eq!(t.ticks, 4);
        assert_eq!(t.misses, 3);
        assert_eq!(t.ticks_with_misses, 2);
        assert_eq!(t.max_misses_in_a_tick, 2);
        assert_eq!(t.max_lateness_ns, 3_000_000);
        let j = t.to_json();
        assert_eq!(j["ticks_with_deadline_misses"], 2);
        let hist = j["tick_lateness_ns"]["histogram"].as_array().unwrap();
        let counted: u64 = hist.iter().map(|b| b[1].as_u64().unwrap()).sum();
        assert_eq!(counted, 4);
    }

    #[test]
    fn an_empty_latency_histogram_is_null_quantiles() {
        let j = Latency::new().to_json();
        assert!(j["p50"].is_null());
        assert_eq!(j["histogram"], json!([]));
        assert!(TickTiming::new(0.01).to_json()["tick_lateness_ns"]["p50"].is_null());
    }
}
