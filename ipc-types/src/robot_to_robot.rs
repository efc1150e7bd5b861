//! Robot i → its neighbours (and any monitor): the beacon (`fleet/<run>/robot/<i>/beacon`),
//! and robot i → supervisor: the latency statistics (`fleet/<run>/robot/<i>/stats`).

use iceoryx2::prelude::ZeroCopySend;

use crate::{check, latency, Rejection, LIGHT_LIMIT, POSITION_LIMIT_M, RATE_LIMIT};

/// Flag: `estimate` holds a source estimate.
pub const BEACON_HAS_ESTIMATE: u32 = 1;
/// Flag: a setup probe, not a reading. Lockstep across hosts: before tick 0 every robot
/// publishes one every few milliseconds, and a robot says it is ready only once a probe of
/// each neighbour on another host has reached it, so that it knows their beacons from tick 0 on
/// cross the tunnel to it. Receivers never hand a probe to a controller or a record.
pub const BEACON_SETUP: u32 = 2;

/// What robot i tells its neighbours at one tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::Beacon")]
pub struct Beacon {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// The sending robot.
    pub robot: u32,
    /// The tick at which it was sent.
    pub tick: u64,
    /// Monotonic publish stamp, ns.
    pub stamp_ns: u64,
    /// Sequence number, one per beacon the sender has published since it started.
    pub seq: u64,
    /// The sender's pose estimate [x, y, θ].
    pub pose: [f64; 3],
    /// The sender's velocity command [v, ω].
    pub velocity: [f64; 2],
    /// The sender's last light value (noise-cancelled where the controller cancels noise).
    pub light: f64,
    /// The sender's source estimate [x, y], valid with [`BEACON_HAS_ESTIMATE`].
    pub estimate: [f64; 2],
    /// [`BEACON_HAS_ESTIMATE`], [`BEACON_SETUP`].
    pub flags: u32,
    /// The neighbour whose beacon this one echoes ([`NO_ECHO`]: none): the cross-host latency
    /// probe. That neighbour computes the round trip on its own clock as
    /// (receipt − `echo_stamp_ns`) − `echo_hold_ns`, and takes half of it (hosts' clocks differ).
    pub echo_to: u32,
    /// The echoed beacon's `stamp_ns` (the neighbour's clock).
    pub echo_stamp_ns: u64,
    /// How long this robot held the echoed beacon, receipt to this beacon's stamp, ns (its clock).
    pub echo_hold_ns: u64,
}

/// [`Beacon::echo_to`] when the beacon echoes nobody.
pub const NO_ECHO: u32 = u32::MAX;

impl Beacon {
    /// An empty beacon from `robot`.
    pub fn zeroed(robot: u32) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            robot,
            tick: 0,
            stamp_ns: 0,
            seq: 0,
            pose: [0.0; 3],
            velocity: [0.0; 2],
            light: 0.0,
            estimate: [0.0; 2],
            flags: 0,
            echo_to: NO_ECHO,
            echo_stamp_ns: 0,
            echo_hold_ns: 0,
        }
    }

    /// Whether this is a setup probe ([`BEACON_SETUP`]), not a reading.
    pub fn is_setup_probe(&self) -> bool {
        self.flags & BEACON_SETUP != 0
    }

    /// Checks the beacon is one robot `expected_robot` could have sent.
    pub fn validate(&self, expected_robot: u32) -> Result<(), Rejection> {
        check::version(self.version)?;
        check::robot(self.robot)?;
        if self.robot != expected_robot {
            return Err(Rejection::WrongSender);
        }
        check::finite_within(&self.pose, POSITION_LIMIT_M)?;
        check::finite_within(&self.velocity, RATE_LIMIT)?;
        check::finite_within(&[self.light], LIGHT_LIMIT)?;
        check::finite_within(&self.estimate, POSITION_LIMIT_M)?;
        Ok(())
    }
}

/// Robot i's cumulative beacon-latency histogram (publish stamp → receive stamp, ns), sent
/// every so often and at the end, so that a robot that dies loses only its last stretch.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::LatencyStats")]
pub struct LatencyStats {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// The reporting robot.
    pub robot: u32,
    /// The tick of the report.
    pub tick: u64,
    /// Beacons received and accepted.
    pub received: u64,
    /// Largest latency seen, ns.
    pub max_ns: u64,
    /// Counts per bucket of [`crate::latency`], beacons from robots on this robot's host.
    pub hist: [u64; latency::BUCKETS],
    /// Cross-host latency samples (half the round trip of this robot's beacons echoed by a
    /// robot on another host, see [`Beacon::echo_to`]).
    pub cross_received: u64,
    /// Largest cross-host sample, ns.
    pub cross_max_ns: u64,
    /// Counts per bucket of the cross-host samples.
    pub cross_hist: [u64; latency::BUCKETS],
    /// Lockstep across hosts: ticks at which this robot stopped waiting for a neighbour's
    /// cross-host beacon (after the wait's bound) and ran its controller without it. Such a
    /// tick may differ from the same run on one host.
    pub cross_late_ticks: u64,
    /// Lockstep across hosts: links to cross-host neighbours whose setup probe had not reached
    /// this robot when it said ready (the setup wait's bound ran out). Their first ticks'
    /// beacons may or may not have reached it, so the run may differ from the same run on one
    /// host there.
    pub cross_unprobed: u64,
}

impl LatencyStats {
    /// An empty report from `robot`.
    pub fn zeroed(robot: u32) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            robot,
            tick: 0,
            received: 0,
            max_ns: 0,
            hist: [0; latency::BUCKETS],
            cross_received: 0,
            cross_max_ns: 0,
            cross_hist: [0; latency::BUCKETS],
            cross_late_ticks: 0,
            cross_unprobed: 0,
        }
    }

    /// Checks the report came from `expected_robot` with this build's layout.
    pub fn validate(&self, expected_robot: u32) -> Result<(), Rejection> {
        check::version(self.version)?;
        if self.robot != expected_robot {
            return Err(Rejection::WrongSender);
        }
        Ok(())
    }
}

/// What robot `to` heard on the link from one sender, since it (this incarnation) started.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::LinkStat")]
pub struct LinkStat {
    /// The sender.
    pub from: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Beacons the sender published while this robot listened (from sequence numbers).
    pub sent: u64,
    /// Beacons that reached this robot's queue and passed validation.
    pub received: u64,
    /// Beacons the controller heard.
    pub delivered: u64,
    /// Beacons the link model dropped (link down, loss).
    pub dropped: u64,
    /// Extra copies the link model delivered.
    pub duplicated: u64,
    /// Delivered latency, publish stamp to receipt, ns: median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest.
    pub max_ns: u64,
}

/// Header of a robot's link statistics; the payload is one [`LinkStat`] per sender it has
/// listened to (`robot/<i>/links`).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::LinkStatsHeader")]
pub struct LinkStatsHeader {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// The receiving robot.
    pub robot: u32,
    /// The tick of the report.
    pub tick: u64,
    /// Which incarnation of the robot reports (0 = first start, n = n-th restart).
    pub incarnation: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl LinkStatsHeader {
    /// Checks the report came from `expected_robot` with this build's layout.
    pub fn validate(&self, expected_robot: u32, payload_len: usize) -> Result<(), Rejection> {
        check::version(self.version)?;
        if self.robot != expected_robot || payload_len > crate::MAX_ROBOTS {
            return Err(Rejection::WrongSender);
        }
        Ok(())
    }
}
