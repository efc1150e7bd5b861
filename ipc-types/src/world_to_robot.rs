//! World → robot i: the sense frame of one tick (`fleet/<run>/world/sense/<i>`).

use iceoryx2::prelude::ZeroCopySend;

use crate::bits::RobotBits;
use crate::{
    check, Rejection, LIGHT_LIMIT, LINK_WORDS, MAX_DEAD_OBSTACLES, MAX_SENSED, POSITION_LIMIT_M,
};

/// Flag: a handshake frame sent before tick 0 (or after a restart); it carries the
/// neighbour candidates to subscribe to and no readings. The robot answers with
/// [`crate::robot_to_world::CMD_READY`].
pub const SENSE_SETUP: u32 = 1;
/// Flag: the run is over; the robot exits cleanly.
pub const SENSE_STOP: u32 = 2;

/// What robot i senses at one tick, and which neighbours it can hear.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::SenseFrame")]
pub struct SenseFrame {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// The robot this frame is for.
    pub robot: u32,
    /// Tick index k.
    pub tick: u64,
    /// Sim time t_k = k·dt, seconds.
    pub sim_time_s: f64,
    /// Monotonic publish stamp, ns ([`crate::clock::monotonic_ns`]).
    pub stamp_ns: u64,
    /// Main sensor: S(p) + A(p, t) + n.
    pub light_main: f64,
    /// Reference sensor, shielded from the source: (1+δ_i)·A(p_ref, t) + n'.
    pub light_ref: f64,
    /// Noisy pose measurement [x, y, θ].
    pub pose: [f64; 3],
    /// The nearest dead robots, now obstacles: [x, y, radius]; the first `dead_count` are valid.
    pub dead: [[f64; 3]; MAX_DEAD_OBSTACLES],
    /// Bit j set: the link j → i is up this tick (range, occlusion, partitions).
    pub links_in: RobotBits,
    /// Bit j set: robot j is close enough that i should listen to it (subscription
    /// candidates, a superset of `links_in` with a margin so that a subscription is in place
    /// before the link comes up).
    pub near: RobotBits,
    /// Bit j set: the world applied robot j's command of the previous tick (lockstep), so
    /// robot j's beacon of that tick exists. A robot on another host than j waits (bounded)
    /// until those beacons have crossed the tunnel before it runs its controller, so that the
    /// placement of robots on hosts never changes a lockstep result.
    pub answered: RobotBits,
    /// Number of valid entries in `dead`.
    pub dead_count: u32,
    /// Number of valid entries in `sensed`.
    pub sensed_count: u32,
    /// Live robots within [`crate::SENSING_RANGE_M`] whose link to this robot is down this
    /// tick, at their true poses [x, y, θ] (onboard range sensing), nearest first; the first
    /// `sensed_count` are valid.
    pub sensed: [[f64; 3]; MAX_SENSED],
    /// [`SENSE_SETUP`], [`SENSE_STOP`].
    pub flags: u32,
    /// Zero (keeps the layout free of padding).
    pub reserved: u32,
}

impl SenseFrame {
    /// An empty frame for robot `robot`.
    pub fn zeroed(robot: u32) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            robot,
            tick: 0,
            sim_time_s: 0.0,
            stamp_ns: 0,
            light_main: 0.0,
            light_ref: 0.0,
            pose: [0.0; 3],
            dead: [[0.0; 3]; MAX_DEAD_OBSTACLES],
            links_in: [0; LINK_WORDS],
            near: [0; LINK_WORDS],
            answered: [0; LINK_WORDS],
            dead_count: 0,
            sensed_count: 0,
            sensed: [[0.0; 3]; MAX_SENSED],
            flags: 0,
            reserved: 0,
        }
    }

    /// Checks the frame is one the world could have sent to robot `expected_robot`.
    pub fn validate(&self, expected_robot: u32) -> Result<(), Rejection> {
        check::version(self.version)?;
        if self.robot != expected_robot {
            return Err(Rejection::WrongSender);
        }
        check::finite_within(&[self.light_main, self.light_ref], LIGHT_LIMIT)?;
        check::finite_within(&self.pose, POSITION_LIMIT_M)?;
        check::finite_within(&[self.sim_time_s], 1.0e9)?;
        if self.sim_time_s < 0.0
            || self.dead_count as usize > MAX_DEAD_OBSTACLES
            || self.sensed_count as usize > MAX_SENSED
        {
            return Err(Rejection::OutOfRange);
        }
        for d in &self.dead[..self.dead_count as usize] {
            check::finite_within(d, POSITION_LIMIT_M)?;
        }
        for d in &self.sensed[..self.sensed_count as usize] {
            check::finite_within(&d[..2], POSITION_LIMIT_M)?;
            check::finite_within(&d[2..], 1.0e3)?;
        }
        Ok(())
    }
}
