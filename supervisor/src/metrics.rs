//! The metrics of SPEC §8, computed from the truth stream tick by tick (pure; no I/O).
//!
//! - `time_to_source_s` = inf{t : |p_i(τ) − p*| ≤ goal.radius_m for all τ ≥ t and every alive
//!   honest robot i}. A tick with no alive honest robot does not satisfy it (a fleet that
//!   died did not reach the source).
//! - `consensus_time_s`: the same with max_{i,j} |ŝ_i − ŝ_j| ≤ goal.consensus_eps_m over the
//!   alive honest robots' source estimates; a robot without an estimate breaks it.
//! - `normalised_time` = time_to_source_s · v_max / max_i |p_i(0) − p*|.

use ipc_types::world_to_supervisor::{RobotTruth, TruthHeader, TRUTH_ALIVE, TRUTH_HAS_ESTIMATE};

/// What the metrics need to know of the scenario.
#[derive(Debug, Clone)]
pub struct MetricsSetup {
    /// Source position p*.
    pub source: [f64; 2],
    /// Goal radius, metres.
    pub goal_radius_m: f64,
    /// Consensus tolerance, metres.
    pub consensus_eps_m: f64,
    /// Speed limit, m/s.
    pub v_max: f64,
    /// Per robot: honest (not byzantine at any time).
    pub honest: Vec<bool>,
}

/// Per-robot running values.
#[derive(Debug, Clone, Default)]
struct PerRobot {
    start: Option<[f64; 2]>,
    last: Option<[f64; 3]>,
    path_length_m: f64,
    alive: bool,
    rejected: u64,
}

/// Metrics of one run, accumulated from truth frames in tick order.
#[derive(Debug, Clone)]
pub struct Metrics {
    setup: MetricsSetup,
    robots: Vec<PerRobot>,
    last_time_s: f64,
    /// Sim time of the first tick after the last tick at which the goal condition failed.
    source_since: Option<f64>,
    source_ok_now: bool,
    consensus_since: Option<f64>,
    consensus_ok_now: bool,
    min_pair_distance_m: f64,
    collisions: u64,
    obstacle_collisions: u64,
    deadline_misses: u64,
    world_rejected: u64,
    ticks_seen: u64,
    last_tick: Option<u64>,
    gaps: u64,
}

/// The metrics at the end of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Time to source, seconds, or `None`.
    pub time_to_source_s: Option<f64>,
    /// Normalised time, or `None`.
    pub normalised_time: Option<f64>,
    /// Consensus time, seconds, or `None`.
    pub consensus_time_s: Option<f64>,
    /// Smallest centre distance over all ticks and pairs, or `None` with one robot.
    pub min_pair_distance_m: Option<f64>,
    /// Robot–robot contact events.
    pub collisions: u64,
    /// Robot–obstacle contact events.
    pub obstacle_collisions: u64,
    /// Realtime deadline misses.
    pub deadline_misses: u64,
    /// Messages the world rejected.
    pub world_rejected: u64,
    /// Truth frames seen.
    pub ticks_seen: u64,
    /// Truth frames missing from the stream (never expected in lockstep).
    pub gaps: u64,
    /// Sim time of the last frame.
    pub sim_time_s: f64,
    /// Largest start distance to the source.
    pub max_start_distance_m: Option<f64>,
    /// Per robot.
    pub per_robot: Vec<RobotOutcome>,
}

/// One robot's metrics at the end.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotOutcome {
    /// Alive at the end.
    pub alive: bool,
    /// Within the goal radius at the end.
    pub reached: bool,
    /// Distance to the source at the end, metres.
    pub final_distance_m: Option<f64>,
    /// Path length, metres.
    pub path_length_m: f64,
    /// Messages it rejected.
    pub rejected: u64,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

impl Metrics {
    /// Empty metrics for a fleet of `setup.honest.len()` robots.
    pub fn new(setup: MetricsSetup) -> Self {
        let n = setup.honest.len();
        Self {
            setup,
            robots: vec![PerRobot::default(); n],
            last_time_s: 0.0,
            source_since: None,
            source_ok_now: false,
            consensus_since: None,
            consensus_ok_now: false,
            min_pair_distance_m: f64::INFINITY,
            collisions: 0,
            obstacle_collisions: 0,
            deadline_misses: 0,
            world_rejected: 0,
            ticks_seen: 0,
            last_tick: None,
            gaps: 0,
        }
    }

    /// Takes in the truth of one tick. Frames must come in tick order.
    pub fn observe(&mut self, h: &TruthHeader, robots: &[RobotTruth]) {
        let t = h.sim_time_s;
        if let Some(last) = self.last_tick {
            if h.tick > last + 1 {
                self.gaps += h.tick - last - 1;
            }
        }
        self.last_tick = Some(h.tick);
        self.last_time_s = t;
        self.ticks_seen += 1;
        self.min_pair_distance_m = self.min_pair_distance_m.min(h.min_pair_distance_m);
        self.collisions += h.collisions as u64;
        self.obstacle_collisions += h.obstacle_collisions as u64;
        self.deadline_misses = h.deadline_misses;
        self.world_rejected = h.world_rejected;

        let mut any_honest = false;
        let mut all_in = true;
        let mut estimates_ok = true;
        let n = self.robots.len().min(robots.len());
        let counts = |i: usize| robots[i].flags & TRUTH_ALIVE != 0 && self.setup.honest[i];
        for (i, r) in robots.iter().enumerate().take(n) {
            let pr = &mut self.robots[i];
            let p = [r.pose[0], r.pose[1]];
            pr.start.get_or_insert(p);
            if let Some(last) = pr.last {
                pr.path_length_m += dist([last[0], last[1]], p);
            }
            pr.last = Some(r.pose);
            pr.alive = r.flags & TRUTH_ALIVE != 0;
            pr.rejected = r.rejected;
            if !counts(i) {
                continue;
            }
            any_honest = true;
            all_in &= dist(p, self.setup.source) <= self.setup.goal_radius_m;
            estimates_ok &= r.flags & TRUTH_HAS_ESTIMATE != 0;
        }
        let mut all_agree = any_honest && estimates_ok;
        if all_agree {
            'pairs: for a in (0..n).filter(|&a| counts(a)) {
                for b in (a + 1..n).filter(|&b| counts(b)) {
                    if dist(robots[a].estimate, robots[b].estimate) > self.setup.consensus_eps_m {
                        all_agree = false;
                        break 'pairs;
                    }
                }
            }
        }
        let source_ok = any_honest && all_in;
        if source_ok && !self.source_ok_now {
            self.source_since = Some(t);
        }
        self.source_ok_now = source_ok;
        if all_agree && !self.consensus_ok_now {
            self.consensus_since = Some(t);
        }
        self.consensus_ok_now = all_agree;
    }

    /// Truth frames seen so far.
    pub fn ticks_seen(&self) -> u64 {
        self.ticks_seen
    }

    /// When the last stretch of consensus began, and whether it still holds.
    pub fn consensus_state(&self) -> (Option<f64>, bool) {
        (self.consensus_since, self.consensus_ok_now)
    }

    /// The metrics after the last frame.
    pub fn outcome(&self) -> Outcome {
        let tts = if self.source_ok_now {
            self.source_since
        } else {
            None
        };
        let max_start = self
            .robots
            .iter()
            .filter_map(|r| r.start)
            .map(|p| dist(p, self.setup.source))
            .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.max(d))));
        let normalised = match (tts, max_start) {
            (Some(t), Some(d)) if d > 0.0 => Some(t * self.setup.v_max / d),
            _ => None,
        };
        Outcome {
            time_to_source_s: tts,
            normalised_time: normalised,
            consensus_time_s: if self.consensus_ok_now {
                self.consensus_since
            } else {
                None
            },
            min_pair_distance_m: self
                .min_pair_distance_m
                .is_finite()
                .then_some(self.min_pair_distance_m),
            collisions: self.collisions,
            obstacle_collisions: self.obstacle_collisions,
            deadline_misses: self.deadline_misses,
            world_rejected: self.world_rejected,
            ticks_seen: self.ticks_seen,
            gaps: self.gaps,
            sim_time_s: self.last_time_s,
            max_start_distance_m: max_start,
            per_robot: self
                .robots
                .iter()
                .map(|r| {
                    let fd = r.last.map(|p| dist([p[0], p[1]], self.setup.source));
                    RobotOutcome {
                        alive: r.alive,
                        reached: fd.is_some_and(|d| d <= self.setup.goal_radius_m),
                        final_distance_m: fd,
                        path_length_m: r.path_length_m,
                        rejected: r.rejected,
                    }
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(n: usize) -> MetricsSetup {
        MetricsSetup {
            source: [0.0, 0.0],
            goal_radius_m: 0.2,
            consensus_eps_m: 0.1,
            v_max: 2.0,
            honest: vec![true; n],
        }
    }

    fn frame(tick: u64, poses: &[[f64; 2]], alive: &[bool]) -> (TruthHeader, Vec<RobotTruth>) {
        let mut h = TruthHeader::new(poses.len() as u32);
        h.tick = tick;
        h.sim_time_s = tick as f64 * 0.5;
        let r = poses
            .iter()
            .zip(alive)
            .map(|(p, &a)| RobotTruth {
                pose: [p[0], p[1], 0.0],
                estimate: [0.0, 0.0],
                flags: if a {
                    TRUTH_ALIVE | TRUTH_HAS_ESTIMATE
                } else {
                    0
                },
                ..RobotTruth::ZERO
            })
            .collect();
        (h, r)
    }

    fn run(m: &mut Metrics, frames: &[(&[[f64; 2]], &[bool])]) -> Outcome {
        for (k, (p, a)) in frames.iter().enumerate() {
            let (h, r) = frame(k as u64, p, a);
            m.observe(&h, &r);
        }
        m.outcome()
    }

    #[test]
    fn time_to_source_is_the_start_of_the_last_stretch_inside() {
        let mut m = Metrics::new(setup(2));
        let out = run(
            &mut m,
            &[
                (&[[2.0, 0.0], [0.0, 1.0]], &[true, true]),
                (&[[0.1, 0.0], [0.0, 0.1]], &[true, true]),
                (&[[0.3, 0.0], [0.0, 0.1]], &[true, true]),
                (&[[0.1, 0.0], [0.0, 0.1]], &[true, true]),
                (&[[0.0, 0.0], [0.0, 0.0]], &[true, true]),
            ],
        );
        assert_eq!(out.time_to_source_s, Some(1.5));
        assert_eq!(out.normalised_time, Some(1.5 * 2.0 / 2.0));
        assert!(out.per_robot.iter().all(|r| r.reached));
        assert!((out.per_robot[0].path_length_m - (1.9 + 0.2 + 0.2 + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn leaving_the_goal_at_the_end_means_never_reached() {
        let mut m = Metrics::new(setup(1));
        let out = run(
            &mut m,
            &[(&[[0.0, 0.0]], &[true]), (&[[1.0, 0.0]], &[true])],
        );
        assert_eq!(out.time_to_source_s, None);
        assert_eq!(out.normalised_time, None);
        assert!(!out.per_robot[0].reached);
    }

    #[test]
    fn dead_robots_no_longer_count_but_a_dead_fleet_never_arrives() {
        let mut m = Metrics::new(setup(2));
        let out = run(
            &mut m,
            &[
                (&[[0.0, 0.0], [2.0, 0.0]], &[true, true]),
                (&[[0.0, 0.0], [2.0, 0.0]], &[true, false]),
            ],
        );
        assert_eq!(out.time_to_source_s, Some(0.5));
        assert!(!out.per_robot[1].alive);
        let mut m = Metrics::new(setup(1));
        let out = run(&mut m, &[(&[[0.0, 0.0]], &[false])]);
        assert_eq!(out.time_to_source_s, None);
    }

    #[test]
    fn byzantine_robots_are_left_out_and_consensus_needs_estimates() {
        let mut s = setup(2);
        s.honest[1] = false;
        let mut m = Metrics::new(s);
        let out = run(&mut m, &[(&[[0.0, 0.0], [3.0, 0.0]], &[true, true])]);
        assert_eq!(out.time_to_source_s, Some(0.0));
        assert_eq!(out.consensus_time_s, Some(0.0));
        assert_eq!(
            out.min_pair_distance_m, None,
            "headers carry infinity in this test"
        );
    }

    #[test]
    fn missing_frames_are_counted_as_gaps() {
        let mut m = Metrics::new(setup(1));
        let (h0, r0) = frame(0, &[[0.0, 0.0]], &[true]);
        let (h3, r3) = frame(3, &[[0.0, 0.0]], &[true]);
        m.observe(&h0, &r0);
        m.observe(&h3, &r3);
        assert_eq!(m.outcome().gaps, 2);
    }
}
