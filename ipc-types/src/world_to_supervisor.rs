//! World → supervisor (and any monitor): the truth stream (`fleet/<run>/world/truth`), the
//! link table (`fleet/<run>/world/links`) and world events (`fleet/<run>/world/events`).

use iceoryx2::prelude::ZeroCopySend;

use crate::bits::RobotBits;
use crate::{check, Rejection, LINK_WORDS, MAX_ROBOTS};

/// Robot flag: the robot is alive.
pub const TRUTH_ALIVE: u32 = 1;
/// Robot flag: `estimate` holds the robot's source estimate.
pub const TRUTH_HAS_ESTIMATE: u32 = 2;

/// Frame flag: the final state after the last step (no command is applied from it).
pub const TRUTH_FINAL: u32 = 1;

/// One robot's true state at a tick.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::RobotTruth")]
pub struct RobotTruth {
    /// True pose [x, y, θ].
    pub pose: [f64; 3],
    /// Forward speed applied over the step that starts at this tick.
    pub v: f64,
    /// Turn rate applied over the step that starts at this tick.
    pub omega: f64,
    /// True source light S(p) at the main sensor, without ambient light or noise.
    pub light: f64,
    /// The robot's reported source estimate (valid with [`TRUTH_HAS_ESTIMATE`]).
    pub estimate: [f64; 2],
    /// Messages the robot has rejected so far (its last report).
    pub rejected: u64,
    /// [`TRUTH_ALIVE`], [`TRUTH_HAS_ESTIMATE`].
    pub flags: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl RobotTruth {
    /// All zero, not alive.
    pub const ZERO: RobotTruth = RobotTruth {
        pose: [0.0; 3],
        v: 0.0,
        omega: 0.0,
        light: 0.0,
        estimate: [0.0; 2],
        rejected: 0,
        flags: 0,
        reserved: 0,
    };
}

/// Header of the truth sample of tick k; the payload is one [`RobotTruth`] per robot,
/// indexed by robot id (a slice sized to the fleet).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::TruthHeader")]
pub struct TruthHeader {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// Number of robots in the fleet (length of the payload).
    pub robots: u32,
    /// Tick index k.
    pub tick: u64,
    /// Sim time t_k, seconds.
    pub sim_time_s: f64,
    /// Monotonic publish stamp, ns.
    pub stamp_ns: u64,
    /// Smallest centre distance over all pairs at this tick (infinity with one robot).
    pub min_pair_distance_m: f64,
    /// Robot–robot contacts that began at this tick.
    pub collisions: u32,
    /// Robot–obstacle contacts that began at this tick.
    pub obstacle_collisions: u32,
    /// Realtime mode: commands that were late, so far. Lockstep: 0.
    pub deadline_misses: u64,
    /// Messages the world has rejected so far.
    pub world_rejected: u64,
    /// [`TRUTH_FINAL`].
    pub flags: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl Default for TruthHeader {
    fn default() -> Self {
        Self::new(0)
    }
}

impl TruthHeader {
    /// A header with every count zero.
    pub fn new(robots: u32) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            robots,
            tick: 0,
            sim_time_s: 0.0,
            stamp_ns: 0,
            min_pair_distance_m: f64::INFINITY,
            collisions: 0,
            obstacle_collisions: 0,
            deadline_misses: 0,
            world_rejected: 0,
            flags: 0,
            reserved: 0,
        }
    }

    /// Checks the header has this build's layout and matches the payload length.
    pub fn validate(&self, payload_len: usize) -> Result<(), Rejection> {
        check::version(self.version)?;
        if self.robots as usize > MAX_ROBOTS || self.robots as usize != payload_len {
            return Err(Rejection::OutOfRange);
        }
        Ok(())
    }
}

/// Header of the link table of tick k; the payload is one [`RobotBits`] row per robot:
/// bit j of row i means the link j → i is up.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::LinksHeader")]
pub struct LinksHeader {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// Number of robots (length of the payload).
    pub robots: u32,
    /// Tick index k.
    pub tick: u64,
}

impl Default for LinksHeader {
    fn default() -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            robots: 0,
            tick: 0,
        }
    }
}

impl LinksHeader {
    /// Checks the header has this build's layout and matches the payload length.
    pub fn validate(&self, payload_len: usize) -> Result<(), Rejection> {
        check::version(self.version)?;
        if self.robots as usize > MAX_ROBOTS || self.robots as usize != payload_len {
            return Err(Rejection::OutOfRange);
        }
        Ok(())
    }
}

/// Every process of the fleet has connected; the world waits for [`crate::supervisor_to_world::CONTROL_START`].
pub const EVENT_CONNECTED: u32 = 1;
/// Robot `robot` was declared dead at `tick` (`detail`: one of the `DEATH_*` reasons).
pub const EVENT_ROBOT_DEAD: u32 = 2;
/// The run reached its duration; the final truth frame has been sent.
pub const EVENT_FINISHED: u32 = 3;
/// The world rejected a message (`detail`: the sender robot).
pub const EVENT_REJECTED: u32 = 4;
/// Lockstep: the world holds its clock at `tick` for a process fault on `robot`; `detail` is
/// `HOLD_* | fault_index << 8` (fault index `HOLD_NO_FAULT` for a policy restart). It goes on
/// at the supervisor's [`crate::supervisor_to_world::CONTROL_RESUME`].
pub const EVENT_HOLD: u32 = 5;
/// Robot `robot` is back: its new process connected and it is alive again at `tick`.
pub const EVENT_ROBOT_RESTARTED: u32 = 6;
/// Robot `robot` is paused from `tick` on: no sense frames, its last command held.
pub const EVENT_PAUSED: u32 = 7;
/// Robot `robot` runs again from `tick` on.
pub const EVENT_CONTINUED: u32 = 8;
/// The partition of fault `detail` took effect (`robot` = 1) or healed (`robot` = 0).
pub const EVENT_PARTITION: u32 = 9;
/// While the fleet connects, every [`WAITING_EVERY_S`] until [`EVENT_CONNECTED`]: whom the
/// world still waits for. A round starts with `robot` 0 and `detail` =
/// [`WAITING_ROUND`] | (live robots still missing) << 8, and goes on with one event for each of
/// the first [`WAITING_NAMED`] of them, `detail` [`WAITING_HELLO`] or [`WAITING_READY`]. The
/// supervisor names them when the fleet does not connect in time.
pub const EVENT_WAITING: u32 = 10;
/// [`EVENT_WAITING`]: a round begins.
pub const WAITING_ROUND: u64 = 0;
/// [`EVENT_WAITING`]: robot `robot` has not said hello (its process has not opened its ports,
/// or its hello has not arrived).
pub const WAITING_HELLO: u64 = 1;
/// [`EVENT_WAITING`]: robot `robot` said hello but is not ready (it has its setup frame, and
/// has not finished subscribing or, across hosts, probing its links).
pub const WAITING_READY: u64 = 2;
/// [`EVENT_WAITING`]: how often a round is sent, seconds.
pub const WAITING_EVERY_S: f64 = 2.0;
/// [`EVENT_WAITING`]: at most this many robots are named per round.
pub const WAITING_NAMED: usize = 32;

/// Hold reason: kill robot `robot`.
pub const HOLD_KILL: u64 = 1;
/// Hold reason: kill the world.
pub const HOLD_KILL_WORLD: u64 = 2;
/// Hold reason: SIGSTOP robot `robot`.
pub const HOLD_PAUSE: u64 = 3;
/// Hold reason: SIGCONT robot `robot`.
pub const HOLD_CONTINUE: u64 = 4;
/// Hold reason: start robot `robot` again.
pub const HOLD_RESTART: u64 = 5;
/// Hold reason: robot `robot` died unplanned during this tick; the supervisor applies its
/// restart policy before the clock goes on, so that what follows repeats.
pub const HOLD_DEATH: u64 = 6;
/// Fault index of a hold that no scheduled fault caused (a restart by policy).
pub const HOLD_NO_FAULT: u64 = 0xff_ffff;

/// The supervisor reported the robot's process gone.
pub const DEATH_EXITED: u64 = 1;
/// The robot did not answer within the lockstep timeout.
pub const DEATH_TIMEOUT: u64 = 2;
/// iceoryx2 reports the robot's node dead.
pub const DEATH_NODE_DEAD: u64 = 3;

/// Something the world saw happen.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::WorldEvent")]
pub struct WorldEvent {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// `EVENT_*`.
    pub kind: u32,
    /// The robot it concerns, where it concerns one.
    pub robot: u32,
    /// [`EVENT_HOLD`]: the hold's sequence number, echoed by the resume; else 0.
    pub seq: u32,
    /// The tick at which it happened.
    pub tick: u64,
    /// Sim time of that tick, seconds.
    pub sim_time_s: f64,
    /// Monotonic stamp, ns.
    pub stamp_ns: u64,
    /// Kind-specific detail.
    pub detail: u64,
}

impl WorldEvent {
    /// An event of `kind` about `robot` at `tick`.
    pub fn new(kind: u32, robot: u32, tick: u64, sim_time_s: f64, detail: u64) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            kind,
            robot,
            seq: 0,
            tick,
            sim_time_s,
            stamp_ns: crate::clock::monotonic_ns(),
            detail,
        }
    }

    /// Checks the event has this build's layout.
    pub fn validate(&self) -> Result<(), Rejection> {
        check::version(self.version)?;
        check::robot(self.robot)?;
        Ok(())
    }
}

/// An all-zero link row set, for building tables.
pub const NO_LINKS: RobotBits = [0; LINK_WORDS];
