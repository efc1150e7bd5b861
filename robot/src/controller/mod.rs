//! The `Controller` trait and the types it works on: a pure core that turns one sense frame
//! and the neighbours' beacons into a command, with the clock injected, so that every
//! controller is unit-tested without iceoryx2.
//!
//! The process shell (`crate::shell`) does the I/O around it: it reads the sense frame and
//! the beacons from shared memory, validates them, applies the link model, calls
//! [`Controller::step`] once per tick and publishes the beacon and the command.

use ipc_types::scenario::{ControllerCfg, ControllerKind, Obstacle, Topology};

pub mod esc;
pub mod gradient;
pub mod lie;
pub mod nm_ssc;
pub mod route;
pub mod safety;
#[cfg(test)]
mod testbed;
pub mod wmsr;

/// The time source of a controller: sim time of the current sense frame in the fleet, a
/// hand-set time in tests.
pub trait Clock {
    /// Seconds since the start of the run.
    fn now_s(&self) -> f64;
}

/// A clock that reads a fixed time: the sim time of the frame being handled, or whatever a
/// test sets.
#[derive(Debug, Clone, Copy, Default)]
pub struct FixedClock(pub f64);

impl Clock for FixedClock {
    fn now_s(&self) -> f64 {
        self.0
    }
}

/// What the robot senses at one tick.
#[derive(Debug, Clone, Copy)]
pub struct Sense<'a> {
    /// Tick index k.
    pub tick: u64,
    /// Tick length, seconds.
    pub dt_s: f64,
    /// Main light sensor reading.
    pub light_main: f64,
    /// Reference (ambient) light sensor reading.
    pub light_ref: f64,
    /// Measured pose [x, y, θ].
    pub pose: [f64; 3],
    /// Dead robots nearby, now obstacles: [x, y, radius].
    pub dead: &'a [[f64; 3]],
    /// Live robots nearby that this robot senses but does not hear: [x, y, θ] (range
    /// sensing; only the safety filter uses them).
    pub sensed: &'a [[f64; 3]],
}

/// What the robot heard from one neighbour (a beacon of tick k − 1 − delay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// The neighbour's id.
    pub id: u32,
    /// The tick at which the beacon was sent.
    pub tick: u64,
    /// Its reported pose [x, y, θ].
    pub pose: [f64; 3],
    /// Its reported velocity command [v, ω].
    pub velocity: [f64; 2],
    /// Its reported light value.
    pub light: f64,
    /// Its reported source estimate, if it has one.
    pub estimate: Option<[f64; 2]>,
}

/// What a controller decides at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// Forward speed, m/s (the robot clamps it to ±v_max).
    pub v: f64,
    /// Turn rate, rad/s (the robot clamps it to ±omega_max).
    pub omega: f64,
    /// The light value to report in the beacon (noise-cancelled where the controller
    /// cancels noise).
    pub light: f64,
    /// The source estimate to report, if the controller keeps one.
    pub estimate: Option<[f64; 2]>,
}

/// A robot's controller. `step` runs once per tick on the hot path: it must not allocate.
pub trait Controller: Send {
    /// One control step.
    fn step(&mut self, sense: &Sense<'_>, neighbours: &[Neighbour], clock: &dyn Clock) -> Output;
}

/// Everything a controller may know before the run starts.
#[derive(Debug, Clone)]
pub struct Params {
    /// This robot's id.
    pub id: u32,
    /// Fleet size.
    pub robots: u32,
    /// Seed of the run (per-robot phases derive from it).
    pub seed: u64,
    /// Body radius, metres.
    pub radius_m: f64,
    /// Speed limit, m/s.
    pub v_max: f64,
    /// Turn-rate limit, rad/s.
    pub omega_max: f64,
    /// This robot's initial forward speed, m/s.
    pub init_speed: f64,
    /// The static obstacles (the map every robot has).
    pub obstacles: Vec<Obstacle>,
    /// The controller configuration, with every tunable resolved.
    pub cfg: ControllerCfg,
    /// The scenario's communication topology: whether hearing the whole team now means
    /// hearing it for good (`all`, `ring`) or only while the team keeps within range.
    pub topology: Topology,
}

/// The controller the configuration names.
pub fn build(params: &Params) -> Box<dyn Controller> {
    match params.cfg.kind {
        ControllerKind::Esc => Box::new(esc::Esc::new(params)),
        ControllerKind::NmSsc => Box::new(nm_ssc::NmSsc::new(params)),
        ControllerKind::Gradient => Box::new(gradient::Gradient::new(params)),
    }
}

/// Clamps `v` into [−limit, limit].
#[inline]
pub fn sat(v: f64, limit: f64) -> f64 {
    v.clamp(-limit, limit)
}

/// The case both cooperative controllers' lone-robot tests use: a robot alone east of a wall,
/// the peak behind it, its readings taken along a small figure as a dithering robot takes them.
#[cfg(test)]
pub(crate) mod lone_wall {
    use ipc_types::scenario::Obstacle;

    /// The field: a quadratic peak 2 m west of the origin.
    pub fn field(p: [f64; 2]) -> f64 {
        10.0 - 0.5 * ((p[0] + 2.0).powi(2) + p[1].powi(2))
    }

    /// A wall 1.2 m long between the origin and the peak.
    pub fn wall() -> Obstacle {
        Obstacle::Rect {
            min: [-0.5, -0.6],
            max: [-0.4, 0.6],
        }
    }

    /// The robot's pose at `tick` on a small figure round the origin.
    pub fn figure(tick: u64) -> [f64; 3] {
        let a = tick as f64 * 0.1;
        [0.1 * a.cos(), 0.1 * (1.7 * a).sin(), a]
    }
}

/// The case both cooperative controllers' offset tests use: a team in a fixed formation that
/// drives together over a flat field, its sensors' fixed offsets tilting the plane through one
/// tick's readings by 0.1 per metre eastwards.
#[cfg(test)]
pub(crate) mod offset_team {
    /// The robots' places in the formation (robot 0 first): five, and a sixth for a team that
    /// must leave one reading out and still test the plane.
    pub const FORMATION: [[f64; 2]; 6] = [
        [0.0, 0.0],
        [0.5, 0.4],
        [0.5, -0.4],
        [-0.5, 0.4],
        [-0.5, -0.4],
        [0.0, 0.6],
    ];

    /// Robot `k`'s reading without noise: 1 and its offset, 0.1 per metre of its place east.
    pub fn reading(k: usize) -> f64 {
        1.0 + 0.1 * FORMATION[k][0]
    }
}
