//! The layout of every payload, read off the Rust types: type name, size, alignment and the
//! offset, size and type of each field. `fleet schema --json` prints it, so that clients in
//! other languages (the Python client in `python/`) check their layouts against the real
//! ones instead of writing them twice by hand.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use crate::agent::{AgentOrder, AgentReport, ScenarioHeader};
use crate::robot_to_robot::{Beacon, LatencyStats, LinkStat, LinkStatsHeader};
use crate::robot_to_world::Command;
use crate::supervisor_to_world::Control;
use crate::world_to_robot::SenseFrame;
use crate::world_to_supervisor::{LinksHeader, RobotTruth, TruthHeader, WorldEvent};

/// One field of a payload.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldLayout {
    /// Field name, as in the Rust struct.
    pub name: &'static str,
    /// Byte offset from the start of the payload.
    pub offset: usize,
    /// Size in bytes.
    pub size: usize,
    /// Rust type: `u32`, `u64`, `f64`, `[f64; 3]`, `[[f64; 3]; 8]`, `[u64; 8]`, …
    pub ty: &'static str,
}

/// One payload type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct PayloadLayout {
    /// The pinned iceoryx2 type name (what a service is created with).
    pub type_name: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// Every field, in declaration order.
    pub fields: Vec<FieldLayout>,
}

/// The size of a field, from a projection (no instance needed at run time).
fn field_size<T, F>(_: fn(&T) -> &F) -> usize {
    size_of::<F>()
}

fn field_type<T, F>(_: fn(&T) -> &F) -> &'static str {
    core::any::type_name::<F>()
}

macro_rules! layout {
    ($t:ty { $($f:ident),* $(,)? }) => {
        PayloadLayout {
            // SAFETY: reading the pinned type name has no preconditions; it is `unsafe` in
            // iceoryx2 only because implementing it wrongly breaks type safety across
            // processes.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$(FieldLayout {
                name: stringify!($f),
                offset: offset_of!($t, $f),
                size: field_size(|x: &$t| &x.$f),
                ty: field_type(|x: &$t| &x.$f),
            }),*],
        }
    };
}

/// The layout of every payload of the contract.
pub fn payloads() -> Vec<PayloadLayout> {
    vec![
        layout!(SenseFrame {
            version,
            robot,
            tick,
            sim_time_s,
            stamp_ns,
            light_main,
            light_ref,
            pose,
            dead,
            links_in,
            near,
            answered,
            dead_count,
            sensed_count,
            sensed,
            flags,
            reserved
        }),
        layout!(Command {
            version,
            robot,
            tick,
            stamp_ns,
            v,
            omega,
            estimate,
            rejected,
            flags,
            reserved
        }),
        layout!(Beacon {
            version,
            robot,
            tick,
            stamp_ns,
            seq,
            pose,
            velocity,
            light,
            estimate,
            flags,
            echo_to,
            echo_stamp_ns,
            echo_hold_ns
        }),
        layout!(LatencyStats {
            version,
            robot,
            tick,
            received,
            max_ns,
            hist,
            cross_received,
            cross_max_ns,
            cross_hist,
            cross_late_ticks,
            cross_unprobed
        }),
        layout!(LinkStat {
            from,
            reserved,
            sent,
            received,
            delivered,
            dropped,
            duplicated,
            p50_ns,
            p99_ns,
            max_ns
        }),
        layout!(LinkStatsHeader {
            version,
            robot,
            tick,
            incarnation,
            reserved
        }),
        layout!(Control {
            version,
            kind,
            robot,
            seq,
            tick,
            stamp_ns
        }),
        layout!(RobotTruth {
            pose,
            v,
            omega,
            light,
            estimate,
            rejected,
            flags,
            reserved
        }),
        layout!(TruthHeader {
            version,
            robots,
            tick,
            sim_time_s,
            stamp_ns,
            min_pair_distance_m,
            collisions,
            obstacle_collisions,
            deadline_misses,
            world_rejected,
            flags,
            reserved
        }),
        layout!(LinksHeader {
            version,
            robots,
            tick
        }),
        layout!(WorldEvent {
            version,
            kind,
            robot,
            seq,
            tick,
            sim_time_s,
            stamp_ns,
            detail
        }),
        layout!(AgentOrder {
            version,
            kind,
            seq,
            stamp_ns,
            robot,
            incarnation,
            signal,
            reserved
        }),
        layout!(AgentReport {
            version,
            kind,
            acked,
            echo_stamp_ns,
            echo_hold_ns,
            robot,
            incarnation,
            code,
            signal,
            flags,
            reserved
        }),
    ]
}

/// How each service carries its payload: a plain payload, or a user header followed by a
/// slice of elements (one per robot).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceLayout {
    /// The service name below `fleet/<run>/`, with `<i>` for a robot id.
    pub name: &'static str,
    /// Type name of the payload (or of the slice element).
    pub payload: &'static str,
    /// Type name of the user header, for slice services.
    pub header: Option<&'static str>,
    /// Whether the payload is a slice (one element per robot).
    pub slice: bool,
    /// Whether an event service of the same name wakes readers.
    pub event: bool,
}

/// The services of a run and what they carry.
pub fn services() -> Vec<ServiceLayout> {
    let tn = |f: unsafe fn() -> &'static str| {
        // SAFETY: see `layout!`.
        unsafe { f() }
    };
    let plain = |name, payload, event| ServiceLayout {
        name,
        payload,
        header: None,
        slice: false,
        event,
    };
    vec![
        plain(
            "world/sense/<i>",
            tn(<SenseFrame as ZeroCopySend>::type_name),
            true,
        ),
        plain(
            "robot/<i>/cmd",
            tn(<Command as ZeroCopySend>::type_name),
            false,
        ),
        plain(
            "robot/<i>/beacon",
            tn(<Beacon as ZeroCopySend>::type_name),
            false,
        ),
        plain(
            "robot/<i>/stats",
            tn(<LatencyStats as ZeroCopySend>::type_name),
            false,
        ),
        ServiceLayout {
            name: "robot/<i>/links",
            payload: tn(<LinkStat as ZeroCopySend>::type_name),
            header: Some(tn(<LinkStatsHeader as ZeroCopySend>::type_name)),
            slice: true,
            event: false,
        },
        ServiceLayout {
            name: "world/truth",
            payload: tn(<RobotTruth as ZeroCopySend>::type_name),
            header: Some(tn(<TruthHeader as ZeroCopySend>::type_name)),
            slice: true,
            event: true,
        },
        ServiceLayout {
            name: "world/links",
            payload: "[u64; 8]",
            header: Some(tn(<LinksHeader as ZeroCopySend>::type_name)),
            slice: true,
            event: false,
        },
        plain(
            "world/events",
            tn(<WorldEvent as ZeroCopySend>::type_name),
            false,
        ),
        plain(
            "supervisor/control",
            tn(<Control as ZeroCopySend>::type_name),
            false,
        ),
        plain(
            "host/<h>/order",
            tn(<AgentOrder as ZeroCopySend>::type_name),
            false,
        ),
        plain(
            "host/<h>/report",
            tn(<AgentReport as ZeroCopySend>::type_name),
            false,
        ),
        ServiceLayout {
            name: "host/<h>/scenario",
            payload: "u8",
            header: Some(tn(<ScenarioHeader as ZeroCopySend>::type_name)),
            slice: true,
            event: false,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_is_listed_and_nothing_overlaps() {
        for p in payloads() {
            let mut fields = p.fields.clone();
            fields.sort_by_key(|f| f.offset);
            let mut end = 0;
            for f in &fields {
                assert!(f.offset >= end, "{}: {} overlaps", p.type_name, f.name);
                end = f.offset + f.size;
            }
            assert!(end <= p.size, "{}", p.type_name);
            // The payloads carry explicit padding fields, so the fields fill the type: a
            // field left out of the list would show here.
            let total: usize = p.fields.iter().map(|f| f.size).sum();
            assert_eq!(
                total, p.size,
                "{}: the listed fields do not cover the type",
                p.type_name
            );
        }
    }

    #[test]
    fn type_names_are_pinned_and_unique() {
        let names: Vec<_> = payloads().iter().map(|p| p.type_name).collect();
        assert!(names.iter().all(|n| n.starts_with("fleet::")));
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len());
        let b = payloads()
            .into_iter()
            .find(|p| p.type_name == "fleet::Beacon")
            .unwrap();
        assert_eq!(b.fields[5].name, "pose");
        assert_eq!(b.fields[5].ty, "[f64; 3]");
    }
}
