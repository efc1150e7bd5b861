//! The contract between the processes of a fleet: payloads, service names, the prefix rule,
//! and the resolved scenario that the supervisor hands to the world and to every robot.
//!
//! Everything that crosses a process boundary is defined here and nowhere else:
//!
//! - payloads, one module per direction ([`world_to_robot`], [`robot_to_world`],
//!   [`robot_to_robot`], [`world_to_supervisor`], [`supervisor_to_world`]), each a
//!   `#[repr(C)]` [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend) struct of plain arrays
//!   with a pinned type name, a [`SCHEMA_VERSION`] field and a `validate` function;
//! - service and node names and the iceoryx2 settings every process opens them with
//!   ([`services`]), built from a [`RunId`](ids::RunId) and a [`RobotId`](ids::RobotId);
//! - the scenario file model ([`scenario`]), which the supervisor resolves and writes, and the
//!   world and robots read;
//! - the small deterministic pieces both sides must agree on: the seeded counter-based random
//!   numbers ([`rng`]), the monotonic stamp clock ([`clock`]), link-row bit sets ([`bits`]) and
//!   the latency histogram ([`latency`]).
#![deny(missing_docs)]

pub mod agent;
pub mod alloc_count;
pub mod bits;
pub mod clock;
pub mod faults;
pub mod ids;
pub mod latency;
pub mod lifecycle;
pub mod rng;
pub mod robot_to_robot;
pub mod robot_to_world;
pub mod scenario;
pub mod schema;
pub mod service;
pub mod services;
pub mod supervisor_to_world;
pub mod world_to_robot;
pub mod world_to_supervisor;

/// Version of every payload layout in this crate. A receiver rejects a message whose
/// `version` differs: the sender was built from another contract.
pub const SCHEMA_VERSION: u32 = 3;

/// The largest fleet a payload can describe. Fixed-size arrays keep every payload plain
/// and zero-copy; a scenario with more robots is refused before anything starts.
pub const MAX_ROBOTS: usize = 512;

/// Number of 64-bit words in one row of the link table (one bit per robot).
pub const LINK_WORDS: usize = MAX_ROBOTS / 64;

/// How many dead robots (now obstacles) a sense frame reports, nearest first.
pub const MAX_DEAD_OBSTACLES: usize = 8;

/// How many live robots a sense frame reports that the robot senses but does not hear
/// (its link from them is down: a ring's far side, a partition, an occluded range link),
/// nearest first.
pub const MAX_SENSED: usize = 8;

/// Onboard range sensing: a robot senses every body within this many metres of its centre,
/// whatever the comms topology says. The safety filter keeps clear of the live robots among
/// them that it does not hear (`SenseFrame::sensed`), so that a team whose links do not
/// cover every pair (a ring, a partition) still cannot collide.
pub const SENSING_RANGE_M: f64 = 1.0;

/// No coordinate in a valid message is farther from the origin than this, in metres.
/// Anything beyond is garbage, not a robot.
pub const POSITION_LIMIT_M: f64 = 1.0e4;

/// No speed or turn rate in a valid message exceeds this (m/s or rad/s).
pub const RATE_LIMIT: f64 = 1.0e3;

/// No light reading in a valid message exceeds this in magnitude.
pub const LIGHT_LIMIT: f64 = 1.0e9;

/// Why a message read from shared memory was not trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// The `version` field is not [`SCHEMA_VERSION`].
    WrongVersion,
    /// A field holds NaN or an infinity.
    NotFinite,
    /// A field holds a value no real robot or world produces.
    OutOfRange,
    /// The sender id in the message is not the one the service belongs to.
    WrongSender,
    /// The tick is older than what the receiver already has, or in the future.
    StaleTick,
}

impl core::fmt::Display for Rejection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Rejection::WrongVersion => "wrong schema version",
            Rejection::NotFinite => "non-finite value",
            Rejection::OutOfRange => "value out of range",
            Rejection::WrongSender => "wrong sender id",
            Rejection::StaleTick => "stale or future tick",
        })
    }
}

/// Checks shared by the payload validators.
pub(crate) mod check {
    use super::Rejection;

    /// Every value finite and within `limit` in magnitude.
    pub fn finite_within(values: &[f64], limit: f64) -> Result<(), Rejection> {
        for v in values {
            if !v.is_finite() {
                return Err(Rejection::NotFinite);
            }
            if v.abs() > limit {
                return Err(Rejection::OutOfRange);
            }
        }
        Ok(())
    }

    /// The schema version matches this build.
    pub fn version(v: u32) -> Result<(), Rejection> {
        if v == super::SCHEMA_VERSION {
            Ok(())
        } else {
            Err(Rejection::WrongVersion)
        }
    }

    /// A robot index that fits the payload arrays.
    pub fn robot(id: u32) -> Result<(), Rejection> {
        if (id as usize) < super::MAX_ROBOTS {
            Ok(())
        } else {
            Err(Rejection::OutOfRange)
        }
    }
}
