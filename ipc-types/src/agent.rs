//! Supervisor ⇄ agent: how the supervisor runs robots on another host
//! (`fleet/<run>/host/<name>/order`, `fleet/<run>/host/<name>/report`) and hands the agent
//! the resolved scenario (`fleet/<run>/host/<name>/scenario`).
//!
//! The hosts are joined by iceoryx2's link tunnel, which carries publish-subscribe and event
//! services only: no node liveness crosses it. So both sides beat: the supervisor sends
//! [`ORDER_BEAT`] and the agent [`REPORT_BEAT`] every [`BEAT_EVERY_MS`]; a side that hears
//! nothing from the other for its silence limit takes it for dead (the supervisor declares the
//! agent's robots dead; the agent stops its robots and leaves).
//!
//! Orders that act (spawn, signal, end) carry a sequence number from 1 and are resent by the
//! supervisor until the agent's beat acknowledges them (`acked`); the agent carries out
//! order `acked + 1` only, so each acts exactly once and in order, whatever the link loses.
//! A beat also carries the supervisor's send stamp, which the agent echoes, so the supervisor
//! measures the link's round trip on its own clock.

use iceoryx2::prelude::ZeroCopySend;

use crate::{check, Rejection};

/// Order: a heartbeat (no sequence number); `stamp_ns` is echoed back.
pub const ORDER_BEAT: u32 = 1;
/// Order: start robot `robot`, its `incarnation`-th start (0 = first).
pub const ORDER_SPAWN: u32 = 2;
/// Order: send signal `signal` to robot `robot`'s process (kill, pause, continue).
pub const ORDER_SIGNAL: u32 = 3;
/// Order: the run is over: stop every robot, clean up, say [`REPORT_BYE`] and exit.
pub const ORDER_END: u32 = 4;

/// Report: a heartbeat; `acked` is the last order carried out.
pub const REPORT_BEAT: u32 = 1;
/// Report: robot `robot`'s process ended: `code` (exit code, or −1) and `signal` (or 0).
pub const REPORT_EXITED: u32 = 2;
/// Report: robot `robot` could not be started.
pub const REPORT_SPAWN_FAILED: u32 = 3;
/// Report: the agent has stopped its robots and is leaving.
pub const REPORT_BYE: u32 = 4;

/// Agent flag: it holds the resolved scenario.
pub const AGENT_HAS_SCENARIO: u32 = 1;

/// Heartbeat period of both sides, ms.
pub const BEAT_EVERY_MS: u64 = 100;

/// Supervisor → agent.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::AgentOrder")]
pub struct AgentOrder {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// `ORDER_*`.
    pub kind: u32,
    /// Sequence number (from 1) of an acting order; 0 for a beat.
    pub seq: u64,
    /// The supervisor's monotonic send stamp, ns (beats).
    pub stamp_ns: u64,
    /// The robot the order is about.
    pub robot: u32,
    /// Spawn: which start of the robot this is.
    pub incarnation: u32,
    /// Signal: the signal number.
    pub signal: i32,
    /// Padding, zero.
    pub reserved: u32,
}

impl AgentOrder {
    /// An order of `kind`.
    pub fn new(kind: u32) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            kind,
            seq: 0,
            stamp_ns: 0,
            robot: 0,
            incarnation: 0,
            signal: 0,
            reserved: 0,
        }
    }

    /// Checks the order is one this build's supervisor could have sent.
    pub fn validate(&self) -> Result<(), Rejection> {
        check::version(self.version)?;
        if !(ORDER_BEAT..=ORDER_END).contains(&self.kind) {
            return Err(Rejection::OutOfRange);
        }
        if self.kind != ORDER_BEAT && self.kind != ORDER_END {
            check::robot(self.robot)?;
        }
        Ok(())
    }
}

/// Agent → supervisor.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::AgentReport")]
pub struct AgentReport {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// `REPORT_*`.
    pub kind: u32,
    /// The last acting order carried out.
    pub acked: u64,
    /// Beat: the stamp of the last supervisor beat heard (echoed), ns on the supervisor's clock.
    pub echo_stamp_ns: u64,
    /// Beat: how long the agent held that beat before this report, ns (its own clock).
    pub echo_hold_ns: u64,
    /// Exited, spawn failed: the robot.
    pub robot: u32,
    /// Exited: the incarnation that ended.
    pub incarnation: u32,
    /// Exited: exit code, or −1 when killed by a signal.
    pub code: i32,
    /// Exited: the signal that killed it, or 0.
    pub signal: i32,
    /// `AGENT_*` flags.
    pub flags: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl AgentReport {
    /// A report of `kind`.
    pub fn new(kind: u32) -> Self {
        Self {
            version: crate::SCHEMA_VERSION,
            kind,
            acked: 0,
            echo_stamp_ns: 0,
            echo_hold_ns: 0,
            robot: 0,
            incarnation: 0,
            code: 0,
            signal: 0,
            flags: 0,
            reserved: 0,
        }
    }

    /// Checks the report is one this build's agent could have sent.
    pub fn validate(&self) -> Result<(), Rejection> {
        check::version(self.version)?;
        if !(REPORT_BEAT..=REPORT_BYE).contains(&self.kind) {
            return Err(Rejection::OutOfRange);
        }
        if self.kind == REPORT_EXITED || self.kind == REPORT_SPAWN_FAILED {
            check::robot(self.robot)?;
        }
        Ok(())
    }
}

/// Header of the scenario text the supervisor sends an agent (payload: UTF-8 bytes).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet::ScenarioHeader")]
pub struct ScenarioHeader {
    /// [`crate::SCHEMA_VERSION`].
    pub version: u32,
    /// Bytes of text that follow.
    pub len: u32,
}

/// Longest resolved scenario an agent accepts, bytes.
pub const MAX_SCENARIO_BYTES: usize = 1 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_and_reports_validate() {
        assert!(AgentOrder::new(ORDER_BEAT).validate().is_ok());
        assert!(AgentOrder::new(9).validate().is_err());
        let mut r = AgentReport::new(REPORT_EXITED);
        r.robot = 3;
        assert!(r.validate().is_ok());
        r.version = 99;
        assert!(r.validate().is_err());
    }
}
