//! The world's pure core: the state of the whole fleet, advanced one tick at a time.
//!
//! No I/O and no iceoryx2 here: the shell (`crate::shell`) feeds commands in and publishes
//! what this computes. Everything is a pure function of the scenario, the seed and the
//! commands, which is what makes lockstep runs byte-identical. Nothing here allocates after
//! [`Sim::new`].
//!
//! The models, and the decisions the project took where SPEC §3 leaves room, live with the
//! code that implements them:
//! - kinematics (exact unicycle arcs, command limits): [`crate::kinematics`];
//! - light, ambient (windowed flicker at a seeded sample instant, Ornstein–Uhlenbeck drift),
//!   gain mismatch, sensor and pose noise: [`crate::noise::LightModel`];
//! - contacts and contact events: [`crate::contact::Contacts`];
//! - link and near tables, occlusion, partitions: [`crate::links::Links`].
//!
//! One tick k runs as: the shell reads [`Sim::sense`] and [`Sim::truth`] of tick k, feeds the
//! commands for the step k → k+1 with [`Sim::set_command`], and calls [`Sim::step`], which
//! integrates, advances the drift and computes the contacts, links and near of tick k+1.

use ipc_types::bits::RobotBits;
use ipc_types::scenario::{Obstacle, Scenario, StartState};
use ipc_types::world_to_robot::SenseFrame;
use ipc_types::world_to_supervisor::{RobotTruth, TruthHeader, TRUTH_ALIVE, TRUTH_HAS_ESTIMATE};
use ipc_types::{MAX_DEAD_OBSTACLES, MAX_ROBOTS, MAX_SENSED, SCHEMA_VERSION, SENSING_RANGE_M};

use crate::contact::Contacts;
use crate::kinematics;
use crate::links::Links;
use crate::noise::LightModel;

/// The simulated world.
#[derive(Debug, Clone)]
pub struct Sim {
    dt: f64,
    radius: f64,
    v_max: f64,
    omega_max: f64,
    obstacles: Vec<Obstacle>,
    model: LightModel,
    tick: u64,
    /// b_k, the ambient drift of the current tick, shared by every robot.
    drift: f64,
    poses: Vec<[f64; 3]>,
    alive: Vec<bool>,
    /// (v, ω) applied over the step that starts at the current tick, already clamped.
    command: Vec<[f64; 2]>,
    estimate: Vec<Option<[f64; 2]>>,
    rejected: Vec<u64>,
    /// δ_i, drawn once in [`Sim::new`].
    gain: Vec<f64>,
    contacts: Contacts,
    links: Links,
}

impl Sim {
    /// A world at tick 0 with robot i at `starts[i]`, every robot alive, contacts and links
    /// of tick 0 computed.
    ///
    /// Every command starts at 0: the start speed in [`StartState::speed`] is the
    /// controller's business (it sends it as its first command), not the world's. Start
    /// headings are wrapped into (−π, π].
    ///
    /// # Panics
    /// With more than [`MAX_ROBOTS`] robots, which no payload could describe (the scenario
    /// check refuses such a fleet before anything starts).
    pub fn new(scenario: &Scenario, starts: &[StartState]) -> Sim {
        let n = starts.len();
        assert!(
            n <= MAX_ROBOTS,
            "{n} robots: at most {MAX_ROBOTS} fit the payloads"
        );
        let model = LightModel::new(scenario);
        let r = &scenario.robots;
        let mut sim = Sim {
            dt: scenario.dt_s,
            radius: r.radius_m,
            v_max: r.v_max,
            omega_max: r.omega_max,
            obstacles: scenario.obstacles.clone(),
            tick: 0,
            drift: model.drift_initial(),
            poses: starts
                .iter()
                .map(|s| [s.pose[0], s.pose[1], kinematics::wrap_angle(s.pose[2])])
                .collect(),
            alive: vec![true; n],
            command: vec![[0.0; 2]; n],
            estimate: vec![None; n],
            rejected: vec![0; n],
            gain: (0..n).map(|i| model.gain_mismatch(i)).collect(),
            contacts: Contacts::new(n, scenario.obstacles.len()),
            links: Links::new(&scenario.comms, n, r.v_max, scenario.dt_s),
            model,
        };
        sim.contacts
            .update(&sim.poses, &sim.alive, sim.radius, &sim.obstacles);
        sim.links.update(&sim.poses, &sim.alive, &sim.obstacles);
        sim
    }

    /// Number of robots.
    pub fn robots(&self) -> usize {
        self.poses.len()
    }

    /// The current tick k.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Sim time of the current tick, t_k = k·dt, seconds.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.dt
    }

    /// Robot `i`'s true pose [x, y, θ].
    pub fn pose(&self, i: usize) -> [f64; 3] {
        self.poses[i]
    }

    /// Whether robot `i` is alive.
    pub fn is_alive(&self, i: usize) -> bool {
        self.alive[i]
    }

    /// The command (v, ω) robot `i` applies over the step that starts at the current tick,
    /// after clamping.
    pub fn command(&self, i: usize) -> [f64; 2] {
        self.command[i]
    }

    /// b_k, the ambient drift of the current tick (shared by every robot).
    pub fn drift(&self) -> f64 {
        self.drift
    }

    /// Robot `i` is dead: it stays where it is, its command becomes 0, and it is an obstacle
    /// now. Links from it go down at once (the link table of the current tick is
    /// recomputed); the contact state is not, since nothing moved. Killing a dead robot
    /// changes nothing.
    pub fn kill(&mut self, i: usize) {
        if !self.alive[i] {
            return;
        }
        self.alive[i] = false;
        self.command[i] = [0.0; 2];
        self.links.update(&self.poses, &self.alive, &self.obstacles);
    }

    /// Robot `i` lives again at its current pose (a restart), command 0. Its telemetry is
    /// cleared too (no estimate, nothing rejected), because the restarted process has
    /// reported nothing yet. Links from it come up at once. Reviving a live robot changes
    /// nothing.
    pub fn revive(&mut self, i: usize) {
        if self.alive[i] {
            return;
        }
        self.alive[i] = true;
        self.command[i] = [0.0; 2];
        self.estimate[i] = None;
        self.rejected[i] = 0;
        self.links.update(&self.poses, &self.alive, &self.obstacles);
    }

    /// The command robot `i` applies over the step that starts at the current tick, clamped
    /// to ±v_max and ±omega_max (a non-finite value becomes 0). It is held (zero-order hold)
    /// until replaced. A dead robot's command stays 0: a command from it is ignored.
    pub fn set_command(&mut self, i: usize, v: f64, omega: f64) {
        if self.alive[i] {
            self.command[i] = kinematics::clamp_command(v, omega, self.v_max, self.omega_max);
        }
    }

    /// Telemetry from robot `i`'s latest command, copied into its truth: its source estimate
    /// (`None`: it has none) and how many messages it has rejected so far.
    pub fn set_telemetry(&mut self, i: usize, estimate: Option<[f64; 2]>, rejected: u64) {
        self.estimate[i] = estimate;
        self.rejected[i] = rejected;
    }

    /// Fills robot `i`'s sense frame for the current tick: version, robot, tick, sim time,
    /// both light readings, the noisy pose, the nearest dead robots, and rows `i` of the
    /// link and near tables. `stamp_ns` and `flags` are left 0 for the shell to set.
    ///
    /// The dead list holds every dead robot other than `i` as [x, y, radius] at its true
    /// position (it stands for onboard range sensing), nearest centre first, ties by id, at
    /// most [`MAX_DEAD_OBSTACLES`] of them. The sensed list holds the live robots within
    /// [`SENSING_RANGE_M`] whose link to `i` is down this tick, at their true poses, nearest
    /// first, ties by id, at most [`MAX_SENSED`] of them.
    pub fn sense(&self, i: usize, out: &mut SenseFrame) {
        let pose = self.poses[i];
        let (main, reference) = self
            .model
            .readings(i, self.tick, pose, self.gain[i], self.drift);
        out.version = SCHEMA_VERSION;
        out.robot = i as u32;
        out.tick = self.tick;
        out.sim_time_s = self.time_s();
        out.stamp_ns = 0;
        out.light_main = main;
        out.light_ref = reference;
        out.pose = self.model.measured_pose(i, self.tick, pose);
        out.links_in = self.links.links()[i];
        out.near = self.links.near()[i];
        out.flags = 0;

        // The nearest dead robots, as obstacles.
        let xy = [pose[0], pose[1]];
        let (nearest, count) =
            nearest_k::<MAX_DEAD_OBSTACLES>(&self.poses, xy, f64::INFINITY, |j| {
                j != i && !self.alive[j]
            });
        out.dead = [[0.0; 3]; MAX_DEAD_OBSTACLES];
        for (slot, &j) in out.dead.iter_mut().zip(&nearest[..count]) {
            *slot = [self.poses[j][0], self.poses[j][1], self.radius];
        }
        out.dead_count = count as u32;

        // The live robots it senses but does not hear (its link from them is down), at their
        // true poses.
        let links = &self.links.links()[i];
        let (nearest, count) = nearest_k::<MAX_SENSED>(&self.poses, xy, SENSING_RANGE_M, |j| {
            j != i && self.alive[j] && !ipc_types::bits::get(links, j)
        });
        out.sensed = [[0.0; 3]; MAX_SENSED];
        for (slot, &j) in out.sensed.iter_mut().zip(&nearest[..count]) {
            *slot = self.poses[j];
        }
        out.sensed_count = count as u32;
    }

    /// The link table of the current tick: row i, bit j set = link j → i is up.
    pub fn links(&self) -> &[RobotBits] {
        self.links.links()
    }

    /// The near table of the current tick: row i, bit j set = robot j is a subscription
    /// candidate for i.
    pub fn near(&self) -> &[RobotBits] {
        self.links.near()
    }

    /// Partitions the fleet into `groups` (robot ids); links between robots of different
    /// groups are down, and robots listed in no group form one further group together.
    /// `None` lifts the partition. The link table of the current tick is recomputed at once.
    pub fn set_partition(&mut self, groups: Option<&[Vec<u32>]>) {
        self.links.set_partition(groups);
        self.links.update(&self.poses, &self.alive, &self.obstacles);
    }

    /// The truth of the current tick.
    ///
    /// Sets the header's version, robots, tick, sim time, smallest pair distance and the
    /// contact events that began at this tick; leaves `stamp_ns`, `deadline_misses`,
    /// `world_rejected` and `flags` to the shell. Robot i's entry gets its true pose, the
    /// command applied over the step starting now, the true light S(p_s) at its main
    /// sensor (no ambient, no noise), its telemetry and its flags.
    ///
    /// # Panics
    /// When `robots.len()` is not [`Sim::robots`].
    pub fn truth(&self, header: &mut TruthHeader, robots: &mut [RobotTruth]) {
        assert_eq!(robots.len(), self.robots(), "one truth entry per robot");
        header.version = SCHEMA_VERSION;
        header.robots = self.robots() as u32;
        header.tick = self.tick;
        header.sim_time_s = self.time_s();
        header.min_pair_distance_m = self.contacts.min_pair_distance;
        header.collisions = self.contacts.began_robot;
        header.obstacle_collisions = self.contacts.began_obstacle;
        for (i, t) in robots.iter_mut().enumerate() {
            let pose = self.poses[i];
            let [v, omega] = self.command[i];
            let mut flags = 0;
            if self.alive[i] {
                flags |= TRUTH_ALIVE;
            }
            if self.estimate[i].is_some() {
                flags |= TRUTH_HAS_ESTIMATE;
            }
            *t = RobotTruth {
                pose,
                v,
                omega,
                light: self.model.true_light(pose),
                estimate: self.estimate[i].unwrap_or([0.0; 2]),
                rejected: self.rejected[i],
                flags,
                reserved: 0,
            };
        }
    }

    /// Integrates every alive robot over dt with its held command (dead robots do not move),
    /// advances the ambient drift, and computes the contacts, links and near of the new tick.
    pub fn step(&mut self) {
        for i in 0..self.robots() {
            if self.alive[i] {
                let [v, omega] = self.command[i];
                self.poses[i] = kinematics::integrate(self.poses[i], v, omega, self.dt);
            }
        }
        self.tick += 1;
        self.drift = self.model.drift_next(self.drift, self.tick);
        self.contacts
            .update(&self.poses, &self.alive, self.radius, &self.obstacles);
        self.links.update(&self.poses, &self.alive, &self.obstacles);
    }

    /// Contact events so far: (robot–robot, robot–obstacle).
    pub fn collision_totals(&self) -> (u64, u64) {
        (self.contacts.total_robot, self.contacts.total_obstacle)
    }
}

/// The ids of the (at most K) robots nearest to `at` among those `pick` accepts and within
/// `range` metres, nearest first, ties by the lower id; and how many there are. No allocation:
/// a small sorted array whose insertion is stable.
fn nearest_k<const K: usize>(
    poses: &[[f64; 3]],
    at: [f64; 2],
    range: f64,
    pick: impl Fn(usize) -> bool,
) -> ([usize; K], usize) {
    let mut nearest = [(f64::INFINITY, 0usize); K];
    let mut count = 0;
    for (j, p) in poses.iter().enumerate() {
        if !pick(j) {
            continue;
        }
        let d2 = (p[0] - at[0]).powi(2) + (p[1] - at[1]).powi(2);
        if d2 > range * range {
            continue;
        }
        if count < K {
            count += 1;
        } else if d2 >= nearest[K - 1].0 {
            continue;
        }
        let mut k = count - 1;
        while k > 0 && nearest[k - 1].0 > d2 {
            nearest[k] = nearest[k - 1];
            k -= 1;
        }
        nearest[k] = (d2, j);
    }
    let mut ids = [0usize; K];
    for (id, &(_, j)) in ids.iter_mut().zip(&nearest[..count]) {
        *id = j;
    }
    (ids, count)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;
    use ipc_types::bits;
    use ipc_types::scenario::{Init, Topology};

    /// A quiet scenario named `sim` with `f` applied: no sensor noise unless a test asks.
    fn scenario(f: impl FnOnce(&mut Scenario)) -> Scenario {
        let mut s = Scenario {
            name: "sim".into(),
            ..Scenario::default()
        };
        s.noise.sensor_std = 0.0;
        s.robots.init = Init::Explicit;
        f(&mut s);
        s
    }

    fn starts(poses: &[[f64; 3]]) -> Vec<StartState> {
        poses
            .iter()
            .map(|&pose| StartState { pose, speed: 0.0 })
            .collect()
    }

    fn frame(sim: &Sim, i: usize) -> SenseFrame {
        let mut f = SenseFrame::zeroed(i as u32);
        sim.sense(i, &mut f);
        f
    }

    fn truth(sim: &Sim) -> (TruthHeader, Vec<RobotTruth>) {
        let mut h = TruthHeader::new(0);
        let mut r = vec![RobotTruth::ZERO; sim.robots()];
        sim.truth(&mut h, &mut r);
        (h, r)
    }

    fn row(b: &RobotBits) -> Vec<usize> {
        bits::iter(b).collect()
    }

    fn mean_and_std(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    #[test]
    fn a_new_world_starts_at_tick_zero_with_everyone_alive_and_still() {
        let s = scenario(|_| {});
        let sim = Sim::new(&s, &starts(&[[0.0, 0.0, 3.0 * PI], [1.0, 0.0, 0.0]]));
        assert_eq!((sim.robots(), sim.tick(), sim.time_s()), (2, 0, 0.0));
        assert!(sim.is_alive(0) && sim.is_alive(1));
        assert!(
            (sim.pose(0)[2] - PI).abs() < 1e-12,
            "start headings are wrapped"
        );
        let (h, r) = truth(&sim);
        assert_eq!((h.version, h.robots, h.tick), (SCHEMA_VERSION, 2, 0));
        assert!((h.min_pair_distance_m - 1.0).abs() < 1e-12);
        assert!(r
            .iter()
            .all(|t| t.v == 0.0 && t.omega == 0.0 && t.flags == TRUTH_ALIVE));
        assert_eq!(row(&sim.links()[0]), [1]);
    }

    #[test]
    fn robots_follow_exact_arcs_that_close_after_two_pi_over_omega() {
        // ω = π/2 rad/s closes a circle in 4 s = 400 ticks of 10 ms.
        let s = scenario(|_| {});
        let mut sim = Sim::new(&s, &starts(&[[0.3, -0.4, 0.2], [5.0, 5.0, PI / 2.0]]));
        sim.set_command(0, 0.5, PI / 2.0);
        sim.set_command(1, 1.0, 0.0);
        for _ in 0..100 {
            sim.step();
        }
        let p1 = sim.pose(1);
        assert!(
            (p1[0] - 5.0).abs() < 1e-9 && (p1[1] - 6.0).abs() < 1e-9,
            "{p1:?}"
        );
        let p0 = sim.pose(0);
        assert!(
            (p0[2] - (0.2 + PI / 2.0)).abs() < 1e-9,
            "a quarter turn: {p0:?}"
        );
        for _ in 0..300 {
            sim.step();
        }
        let p0 = sim.pose(0);
        assert!(
            (p0[0] - 0.3).abs() < 1e-9 && (p0[1] + 0.4).abs() < 1e-9,
            "{p0:?}"
        );
        assert!((p0[2] - 0.2).abs() < 1e-9, "{p0:?}");
        assert_eq!(sim.tick(), 400);
        assert!((sim.time_s() - 4.0).abs() < 1e-12);
    }

    #[test]
    fn commands_are_clamped_and_held_until_replaced() {
        let s = scenario(|s| {
            s.robots.v_max = 1.0;
            s.robots.omega_max = 2.0;
        });
        let mut sim = Sim::new(&s, &starts(&[[0.0, 0.0, 0.0]]));
        sim.set_command(0, 5.0, -7.0);
        assert_eq!(sim.command(0), [1.0, -2.0]);
        let (_, r) = truth(&sim);
        assert_eq!((r[0].v, r[0].omega), (1.0, -2.0));
        sim.set_command(0, -3.0, 0.0);
        for _ in 0..50 {
            sim.step();
        }
        // Held at the clamped −1 m/s for 0.5 s.
        assert!((sim.pose(0)[0] + 0.5).abs() < 1e-12, "{:?}", sim.pose(0));
        assert_eq!(sim.command(0), [-1.0, 0.0]);
    }

    #[test]
    fn dead_robots_do_not_move_ignore_commands_and_lose_their_links() {
        let s = scenario(|_| {});
        let mut sim = Sim::new(
            &s,
            &starts(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
        );
        sim.set_command(1, 1.0, 1.0);
        sim.kill(1);
        assert!(!sim.is_alive(1));
        assert_eq!(sim.command(1), [0.0; 2], "killing zeroes the command");
        assert_eq!(
            row(&sim.links()[0]),
            [2],
            "the link from the dead robot is down at once"
        );
        assert_eq!(
            row(&sim.near()[0]),
            [1, 2],
            "a dead robot stays a subscription candidate, ready for its restart"
        );
        sim.set_command(1, 1.0, 1.0);
        for _ in 0..10 {
            sim.step();
        }
        assert_eq!(sim.pose(1), [1.0, 0.0, 0.0]);
        let (_, r) = truth(&sim);
        assert_eq!(r[1].flags & TRUTH_ALIVE, 0);
        assert_eq!((r[1].v, r[1].omega), (0.0, 0.0));
        sim.revive(1);
        assert!(sim.is_alive(1));
        assert_eq!(sim.command(1), [0.0; 2], "a restart begins with command 0");
        assert_eq!(row(&sim.links()[0]), [1, 2]);
        sim.set_command(1, 1.0, 0.0);
        sim.step();
        assert!(
            (sim.pose(1)[0] - 1.01).abs() < 1e-12,
            "it moves again from where it died"
        );
    }

    #[test]
    fn robots_sense_the_live_robots_nearby_they_do_not_hear() {
        // A ring of five: robot 0 hears 1 and 4, and senses 2 and 3 only when near.
        let poses = [
            [0.0, 0.0, 0.0],
            [0.3, 0.0, 0.0],
            [0.0, 0.4, 1.0],
            [0.0, -0.2, 2.0],
            [5.0, 5.0, 0.0],
        ];
        let s = scenario(|s| s.comms.topology = ipc_types::scenario::Topology::Ring);
        let mut sim = Sim::new(&s, &starts(&poses));
        let f = frame(&sim, 0);
        assert_eq!(row(&f.links_in), vec![1, 4]);
        assert_eq!(f.sensed_count, 2);
        assert_eq!(
            f.sensed[..2],
            [poses[3], poses[2]],
            "nearest first, true poses"
        );
        // A dead robot is in the dead list, not the sensed one.
        sim.kill(3);
        let f = frame(&sim, 0);
        assert_eq!(f.sensed_count, 1);
        assert_eq!(f.sensed[0], poses[2]);
        // Under `all` every robot is heard, so none is only sensed.
        let s = scenario(|_| {});
        let sim = Sim::new(&s, &starts(&poses));
        assert_eq!(frame(&sim, 0).sensed_count, 0);
    }

    #[test]
    fn dead_robots_appear_in_their_neighbours_dead_list_nearest_first() {
        // Robot 0 at the origin; robots 1..=10 on a ring of scrambled distances.
        let d = [0.0, 3.0, 1.0, 9.0, 4.0, 1.5, 8.0, 2.0, 6.0, 5.0, 7.0];
        let poses: Vec<[f64; 3]> = d
            .iter()
            .enumerate()
            .map(|(i, &r)| {
                let a = i as f64;
                [r * a.cos(), r * a.sin(), 0.0]
            })
            .collect();
        let s = scenario(|s| s.robots.radius_m = 0.07);
        let mut sim = Sim::new(&s, &starts(&poses));
        assert_eq!(frame(&sim, 0).dead_count, 0);
        sim.kill(4);
        let f = frame(&sim, 0);
        assert_eq!(f.dead_count, 1);
        assert_eq!(f.dead[0], [poses[4][0], poses[4][1], 0.07]);
        // Kill all but robot 0 and robot 2 (the nearest, which stays alive).
        for i in [9, 1, 10, 3, 5, 7, 6, 8] {
            sim.kill(i);
        }
        let f = frame(&sim, 0);
        assert_eq!(f.dead_count as usize, MAX_DEAD_OBSTACLES);
        let got: Vec<f64> = f.dead[..MAX_DEAD_OBSTACLES]
            .iter()
            .map(|o| o[0].hypot(o[1]))
            .collect();
        let want = [1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        // A dead robot does not list itself.
        let f5 = frame(&sim, 5);
        let listed: Vec<[f64; 3]> = f5.dead[..f5.dead_count as usize].to_vec();
        assert!(!listed
            .iter()
            .any(|o| o[0] == poses[5][0] && o[1] == poses[5][1]));
        assert!(listed
            .iter()
            .any(|o| o[0] == poses[7][0] && o[1] == poses[7][1]));
    }

    #[test]
    fn contact_events_count_once_per_contact_begin_for_robots_and_obstacles() {
        let s = scenario(|s| {
            s.robots.radius_m = 0.05;
            s.obstacles = vec![Obstacle::Rect {
                min: [1.005, -1.0],
                max: [1.2, 1.0],
            }];
        });
        // Robot 0 drives right at 1 m/s, through robot 1 (dead, at x = 0.505: the world does
        // not stop it) and into the wall at x = 1.005. The half-centimetre offsets keep every
        // contact boundary between two ticks, away from rounding.
        let mut sim = Sim::new(&s, &starts(&[[0.0, 0.0, 0.0], [0.505, 0.0, 0.0]]));
        sim.kill(1);
        sim.set_command(0, 1.0, 0.0);
        let mut robot_events = Vec::new();
        let mut wall_events = Vec::new();
        for _ in 0..100 {
            sim.step();
            let (h, _) = truth(&sim);
            if h.collisions > 0 {
                robot_events.push((sim.tick(), h.collisions));
            }
            if h.obstacle_collisions > 0 {
                wall_events.push((sim.tick(), h.obstacle_collisions));
            }
        }
        // Contact with the dead robot begins once the centres are closer than 2r = 0.1 m, past
        // x = 0.405 (tick 41), and lasts while robot 0 passes through; contact with the wall
        // begins past x = 0.955 (tick 96).
        assert_eq!(robot_events, [(41, 1)]);
        assert_eq!(wall_events, [(96, 1)]);
        assert_eq!(sim.collision_totals(), (1, 1));
        // Driving back out and in again is a second contact with the wall.
        sim.set_command(0, -1.0, 0.0);
        for _ in 0..10 {
            sim.step();
        }
        sim.set_command(0, 1.0, 0.0);
        for _ in 0..10 {
            sim.step();
        }
        assert_eq!(sim.collision_totals(), (1, 2));
    }

    #[test]
    fn contacts_present_at_tick_zero_count_at_tick_zero_and_min_distance_is_reported() {
        let s = scenario(|s| {
            s.obstacles = vec![Obstacle::Circle {
                center: [3.0, 0.0],
                radius_m: 0.1,
            }];
        });
        let sim = Sim::new(
            &s,
            &starts(&[
                [0.0, 0.0, 0.0],
                [0.08, 0.0, 0.0],
                [3.12, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
            ]),
        );
        let (h, _) = truth(&sim);
        assert_eq!((h.collisions, h.obstacle_collisions), (1, 1));
        assert!((h.min_pair_distance_m - 0.08).abs() < 1e-12);
        assert_eq!(sim.collision_totals(), (1, 1));
        let lone = Sim::new(&s, &starts(&[[0.0, 0.0, 0.0]]));
        assert_eq!(truth(&lone).0.min_pair_distance_m, f64::INFINITY);
    }

    #[test]
    fn topologies_give_the_expected_link_rows_and_a_partition_cuts_at_once() {
        let poses = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
        ];
        let mk = |topology, range_m| {
            let s = scenario(|s| {
                s.comms.topology = topology;
                s.comms.range_m = range_m;
                s.obstacles = vec![Obstacle::Circle {
                    center: [2.5, 0.0],
                    radius_m: 0.1,
                }];
            });
            Sim::new(&s, &starts(&poses))
        };
        let all = mk(Topology::All, 0.5);
        assert_eq!(row(&all.links()[0]), [1, 2, 3]);
        let ring = mk(Topology::Ring, 0.5);
        assert_eq!(row(&ring.links()[0]), [1, 3]);
        assert_eq!(row(&ring.links()[2]), [1, 3]);
        let mut range = mk(Topology::Range, 1.0);
        assert_eq!(row(&range.links()[1]), [0, 2]);
        assert_eq!(
            row(&range.links()[2]),
            [1],
            "the circle at 2.5 blocks 3 → 2"
        );
        assert_eq!(row(&range.near()[2]), [1, 3], "near ignores occlusion");
        let groups = vec![vec![0], vec![1, 2, 3]];
        range.set_partition(Some(&groups));
        assert_eq!(row(&range.links()[1]), [2]);
        assert_eq!(row(&range.near()[1]), [0, 2], "near ignores partitions");
        range.set_partition(None);
        assert_eq!(row(&range.links()[1]), [0, 2]);
    }

    #[test]
    fn main_minus_ref_is_the_source_light_when_gains_match_and_ambient_is_flat() {
        let mk = |gain_mismatch_std: f64, sensor_std: f64| {
            let s = scenario(|s| {
                s.noise.ambient_level = 2.0;
                s.noise.flicker_depth = 0.5;
                s.noise.drift_std = 0.3;
                s.noise.gain_mismatch_std = gain_mismatch_std;
                s.noise.sensor_std = sensor_std;
            });
            let mut sim = Sim::new(&s, &starts(&[[0.4, -0.3, 1.0]]));
            sim.set_command(0, 0.5, 0.7);
            let field = s.field.clone();
            let mut residuals = Vec::new();
            for _ in 0..4000 {
                let f = frame(&sim, 0);
                let p = sim.pose(0);
                residuals.push(f.light_main - f.light_ref - field.value([p[0], p[1]]));
                sim.step();
            }
            residuals
        };
        let exact = mk(0.0, 0.0);
        assert!(exact.iter().all(|r| r.abs() < 1e-12), "{:?}", &exact[..5]);
        let (mean, std) = mean_and_std(&mk(0.0, 0.01));
        assert!(mean.abs() < 0.001, "{mean}");
        assert!((std - 0.01 * 2f64.sqrt()).abs() < 0.001, "{std}");
        // A gain mismatch leaves ambient light in the difference: the test above can fail.
        // The residual is −δ·A, about −2δ with δ of spread 0.5.
        let worst = mk(0.5, 0.0).iter().fold(0.0f64, |m, r| m.max(r.abs()));
        assert!(worst > 0.01, "{worst}");
    }

    #[test]
    fn sensor_noise_has_the_configured_std_over_many_ticks_and_the_sensors_are_independent() {
        let s = scenario(|s| s.noise.sensor_std = 0.05);
        let mut sim = Sim::new(&s, &starts(&[[0.5, 0.5, 0.0]]));
        let truth_light = s.field.value([0.5, 0.5]);
        let (mut main, mut reference) = (Vec::new(), Vec::new());
        for _ in 0..20_000 {
            let f = frame(&sim, 0);
            main.push(f.light_main - truth_light);
            reference.push(f.light_ref);
            sim.step();
        }
        let (m, sm) = mean_and_std(&main);
        let (r, sr) = mean_and_std(&reference);
        assert!(m.abs() < 0.002 && r.abs() < 0.002, "{m} {r}");
        assert!(
            (sm - 0.05).abs() < 0.0015 && (sr - 0.05).abs() < 0.0015,
            "{sm} {sr}"
        );
        let cov = main.iter().zip(&reference).map(|(a, b)| a * b).sum::<f64>() / 20_000.0;
        assert!(
            (cov / (sm * sr)).abs() < 0.03,
            "correlation {}",
            cov / (sm * sr)
        );
    }

    #[test]
    fn the_ambient_drift_has_the_stationary_std_over_a_run() {
        let s = scenario(|s| {
            s.noise.drift_std = 0.2;
            s.noise.drift_tau_s = 0.1;
        });
        let mut sim = Sim::new(&s, &starts(&[[0.0, 0.0, 0.0]]));
        let mut b = Vec::new();
        for _ in 0..100_000 {
            b.push(sim.drift());
            sim.step();
        }
        let (mean, std) = mean_and_std(&b);
        assert!(mean.abs() < 0.02, "{mean}");
        assert!((std - 0.2).abs() < 0.01, "{std}");
    }

    #[test]
    fn a_100_hz_flicker_seen_at_100_hz_is_not_aliased_into_a_constant() {
        let s = scenario(|s| {
            s.dt_s = 0.01;
            s.noise.ambient_level = 1.0;
            s.noise.flicker_depth = 0.5;
            s.noise.flicker_hz = 100.0;
        });
        // Sampled at the tick instants themselves, the flicker is the same every tick.
        let at_ticks: Vec<f64> = (0..2000)
            .map(|k| crate::noise::flicker_mean(100.0, k as f64 * 0.01, 0.0))
            .collect();
        assert!(at_ticks.iter().all(|f| f.abs() < 1e-9));
        let mut sim = Sim::new(&s, &starts(&[[0.0, 0.0, 0.0]]));
        let mut readings = Vec::new();
        for _ in 0..2000 {
            readings.push(frame(&sim, 0).light_ref);
            sim.step();
        }
        // A random phase gives variance (A0·m)²/2 times the window's sinc² (≈ 0.97 at 1 ms).
        let (mean, std) = mean_and_std(&readings);
        let var = std * std;
        assert!((mean - 1.0).abs() < 0.03, "{mean}");
        assert!((0.105..0.14).contains(&var), "variance {var}");
    }

    #[test]
    fn the_pose_measurement_is_noisy_in_position_only() {
        let s = scenario(|s| s.noise.position_std_m = 0.01);
        let mut sim = Sim::new(&s, &starts(&[[1.0, 2.0, 0.3]]));
        let (mut dx, mut dy) = (Vec::new(), Vec::new());
        for _ in 0..10_000 {
            let f = frame(&sim, 0);
            assert_eq!(f.pose[2], 0.3);
            dx.push(f.pose[0] - 1.0);
            dy.push(f.pose[1] - 2.0);
            sim.step();
        }
        let (_, sx) = mean_and_std(&dx);
        let (_, sy) = mean_and_std(&dy);
        assert!(
            (sx - 0.01).abs() < 0.0005 && (sy - 0.01).abs() < 0.0005,
            "{sx} {sy}"
        );
    }

    #[test]
    fn truth_reports_the_true_light_at_the_main_sensor_and_the_telemetry() {
        let s = scenario(|s| {
            s.robots.sensor_offset_m = 0.1;
            s.noise.ambient_level = 3.0;
            s.noise.sensor_std = 0.5;
        });
        let mut sim = Sim::new(&s, &starts(&[[0.5, 0.0, 0.0], [0.0, 1.0, PI]]));
        sim.set_telemetry(1, Some([0.1, -0.2]), 7);
        let (h, r) = truth(&sim);
        assert_eq!(h.robots, 2);
        assert!((r[0].light - s.field.value([0.6, 0.0])).abs() < 1e-12);
        assert!((r[1].light - s.field.value([-0.1, 1.0])).abs() < 1e-12);
        assert_eq!(r[0].flags, TRUTH_ALIVE);
        assert_eq!(r[1].flags, TRUTH_ALIVE | TRUTH_HAS_ESTIMATE);
        assert_eq!((r[1].estimate, r[1].rejected), ([0.1, -0.2], 7));
        sim.set_telemetry(1, None, 8);
        assert_eq!(truth(&sim).1[1].flags, TRUTH_ALIVE);
    }

    #[test]
    fn a_sense_frame_carries_the_tick_and_rows_and_is_the_same_when_read_twice() {
        let s = scenario(|s| {
            s.noise.sensor_std = 0.1;
            s.noise.position_std_m = 0.05;
            s.noise.ambient_level = 1.0;
            s.noise.flicker_depth = 0.3;
        });
        let mut sim = Sim::new(&s, &starts(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]));
        for _ in 0..7 {
            sim.step();
        }
        let mut a = SenseFrame::zeroed(1);
        a.stamp_ns = 99;
        a.flags = 3;
        sim.sense(1, &mut a);
        let b = frame(&sim, 1);
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!((a.robot, a.tick, a.stamp_ns, a.flags), (1, 7, 0, 0));
        assert!((a.sim_time_s - 0.07).abs() < 1e-12);
        assert_eq!(row(&a.links_in), [0]);
        assert_eq!(row(&a.near), [0]);
        assert!(a.validate(1).is_ok());
    }

    /// Runs a noisy three-robot world for 300 ticks with commands that depend on the tick
    /// and returns every frame and truth, printed exactly.
    fn record(seed: u64) -> Vec<String> {
        let s = scenario(|s| {
            s.seed = seed;
            s.noise.sensor_std = 0.02;
            s.noise.position_std_m = 0.01;
            s.noise.ambient_level = 1.0;
            s.noise.ambient_gradient = [0.1, -0.2];
            s.noise.flicker_depth = 0.2;
            s.noise.drift_std = 0.1;
            s.noise.gain_mismatch_std = 0.05;
            s.comms.topology = Topology::Range;
            s.comms.range_m = 1.0;
        });
        let mut sim = Sim::new(
            &s,
            &starts(&[[0.0, 0.0, 0.0], [0.5, 0.5, 1.0], [-0.5, 0.3, 2.0]]),
        );
        let mut out = Vec::new();
        for k in 0..300 {
            for i in 0..3 {
                out.push(format!("{:?}", frame(&sim, i)));
                let t = k as f64 * 0.01 + i as f64;
                sim.set_command(i, t.sin(), 2.0 * t.cos());
            }
            let (h, r) = truth(&sim);
            out.push(format!("{h:?} {r:?}"));
            if k == 150 {
                sim.kill(2);
            }
            sim.step();
        }
        out
    }

    #[test]
    fn two_worlds_with_the_same_seed_and_commands_are_identical_and_a_new_seed_changes_the_noise() {
        let a = record(5);
        assert_eq!(a, record(5));
        let c = record(6);
        assert_ne!(a, c);
        // The poses follow the commands alone, so only the noisy fields may differ.
        let s5 = Sim::new(&scenario(|s| s.seed = 5), &starts(&[[0.0, 0.0, 0.0]]));
        let s6 = Sim::new(&scenario(|s| s.seed = 6), &starts(&[[0.0, 0.0, 0.0]]));
        assert_eq!(s5.pose(0), s6.pose(0));
    }

    // Per thread, so that tests running in parallel do not count each other's allocations.
    #[global_allocator]
    static ALLOCATOR: ipc_types::alloc_count::Counting = ipc_types::alloc_count::Counting;

    #[test]
    fn stepping_sensing_and_every_setter_do_not_allocate() {
        let s = scenario(|s| {
            s.noise.sensor_std = 0.01;
            s.noise.position_std_m = 0.01;
            s.noise.ambient_level = 1.0;
            s.noise.drift_std = 0.1;
            s.comms.topology = Topology::Range;
            s.comms.range_m = 0.8;
            s.obstacles = vec![
                Obstacle::Circle {
                    center: [0.0, 0.0],
                    radius_m: 0.2,
                },
                Obstacle::Rect {
                    min: [1.0, 1.0],
                    max: [1.5, 1.2],
                },
            ];
        });
        let poses: Vec<[f64; 3]> = (0..40)
            .map(|i| {
                let a = i as f64 * 0.4;
                [
                    (0.5 + 0.03 * i as f64) * a.cos(),
                    (0.5 + 0.03 * i as f64) * a.sin(),
                    a,
                ]
            })
            .collect();
        let mut sim = Sim::new(&s, &starts(&poses));
        let groups = vec![vec![0, 1, 2], vec![3, 4]];
        let mut f = SenseFrame::zeroed(0);
        let mut h = TruthHeader::new(0);
        let mut r = vec![RobotTruth::ZERO; sim.robots()];
        let before = ipc_types::alloc_count::thread_count();
        for k in 0..50 {
            for i in 0..sim.robots() {
                sim.sense(i, &mut f);
                sim.set_command(i, 1.0, 0.5);
                sim.set_telemetry(i, Some([0.0, 0.0]), k);
            }
            if k == 10 {
                sim.kill(3);
                sim.set_partition(Some(&groups));
            }
            if k == 30 {
                sim.revive(3);
                sim.set_partition(None);
            }
            sim.truth(&mut h, &mut r);
            let _ = (sim.links().len(), sim.near().len(), sim.collision_totals());
            sim.step();
        }
        assert_eq!(ipc_types::alloc_count::thread_count() - before, 0);
        // The counter really counts: a vector allocates.
        let v: Vec<u8> = Vec::with_capacity(8);
        assert!(
            ipc_types::alloc_count::thread_count() > before,
            "{}",
            v.capacity()
        );
    }
}
