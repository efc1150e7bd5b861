//! Service and node names, the per-run iceoryx2 prefix, and the one place that says with
//! which settings every service is opened.
//!
//! Every name lives under `fleet/<run-id>/`; no process spells one itself. Every process opens
//! a service through the functions here, so creator and opener always agree on buffer sizes,
//! overflow behaviour and port limits, whoever comes first.
//!
//! | service                         | pattern        | writer      | readers              |
//! |---------------------------------|----------------|-------------|----------------------|
//! | `world/sense/<i>`               | pub-sub, event | world       | robot i              |
//! | `robot/<i>/cmd`                 | pub-sub        | robot i     | world                |
//! | `robot/<i>/beacon`              | pub-sub, event | robot i     | neighbours, monitors |
//! | `robot/<i>/stats`               | pub-sub        | robot i     | supervisor           |
//! | `robot/<i>/links`               | pub-sub        | robot i     | supervisor           |
//! | `world/wake`                    | event          | robots, supervisor | world         |
//! | `world/truth`                   | pub-sub, event | world       | supervisor, monitors |
//! | `world/links`                   | pub-sub        | world       | monitors             |
//! | `world/events`                  | pub-sub        | world       | supervisor, monitors |
//! | `supervisor/control`            | pub-sub        | supervisor  | world                |
//! | `host/<h>/order`                | pub-sub        | supervisor  | agent of host h      |
//! | `host/<h>/report`               | pub-sub        | agent of h  | supervisor           |
//! | `host/<h>/scenario`             | pub-sub        | supervisor  | agent of host h      |

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::agent::{AgentOrder, AgentReport, ScenarioHeader};
use crate::bits::RobotBits;
use crate::ids::{HostName, RobotId, RunId};
use crate::robot_to_robot::{Beacon, LatencyStats, LinkStat, LinkStatsHeader};
use crate::robot_to_world::Command;
use crate::supervisor_to_world::Control;
use crate::world_to_robot::SenseFrame;
use crate::world_to_supervisor::{LinksHeader, RobotTruth, TruthHeader, WorldEvent};

/// The iceoryx2 service flavour every fleet process uses.
pub type Ipc = crate::service::FleetIpc;
/// An opened publish-subscribe service carrying `T`.
pub type PubSub<T> = publish_subscribe::PortFactory<Ipc, T, ()>;
/// An opened publish-subscribe service carrying a slice of `T` behind a header `H`.
pub type PubSubSlice<T, H> = publish_subscribe::PortFactory<Ipc, [T], H>;
/// An opened event service.
pub type Event = event::PortFactory<Ipc>;

/// Every file of a fleet's prefix starts with this.
pub const PREFIX_HEAD: &str = "fleet_";

/// The iceoryx2 prefix of a run: `fleet_<run>_` on one host, `fleet_<run>.<host>_` for the
/// part of a run that lives on `host` when it spans several.
///
/// Run ids and host names never hold '_' or '.', so the prefix can be read back from any file
/// name with [`parse_prefix`], which is how dead runs are found and cleaned.
pub fn prefix(run: &RunId, host: Option<&HostName>) -> String {
    match host {
        None => format!("{PREFIX_HEAD}{run}_"),
        Some(h) => format!("{PREFIX_HEAD}{run}.{}_", h.as_str()),
    }
}

/// The fleet prefix a file name starts with, and the run id in it, if it is a fleet file.
pub fn parse_prefix(file_name: &str) -> Option<(String, RunId)> {
    let rest = file_name.strip_prefix(PREFIX_HEAD)?;
    let end = rest.find('_')?;
    let token = &rest[..end];
    let run = token.split('.').next()?;
    let run = RunId::new(run).ok()?;
    Some((format!("{PREFIX_HEAD}{token}_"), run))
}

/// iceoryx2's root directory for the fleet's runs: service and node files, port tags and
/// event sockets (`services/`, `nodes/`). iceoryx2's default is `/tmp/iceoryx2/`, which on
/// most machines is a disk file system: there every port a robot opened (a beacon
/// subscription when a neighbour comes near) created and `fsync`ed two tag files, and a
/// moving 64-robot fleet spent much of each tick in ext4's inode allocator. On tmpfs those
/// files cost a page each and `fsync` nothing (docs/benchmarks.md). Outside tools (`iox2`,
/// the Python client) attach with this root and the run's prefix.
pub const IOX_ROOT: &str = "/dev/shm/iceoryx2/";

/// The iceoryx2 configuration of a run: its own prefix, per-service limits raised to the
/// fleet's size (iceoryx2's defaults allow 8 subscribers, 2 publishers and 20 nodes), and
/// iceoryx2's automatic dead-node scans turned off.
///
/// By default iceoryx2 reads the state of every node attached to a service each time the
/// service is opened, and of every node of the prefix each time a node is created or dropped,
/// to clean up after dead ones. In a fleet that is O(N) file reads per subscription and O(N²)
/// for starting or stopping N robots: about 5 ms per beacon subscription with 64 robots on a
/// 2-core machine, which made a moving `range` fleet spend most of every tick re-subscribing
/// (docs/benchmarks.md). Dead nodes are cleaned explicitly instead: a restarted robot cleans
/// its dead predecessor's ports before it opens anything, and the supervisor cleans dead runs
/// at every start and its own prefix at the end (`supervisor::cleanup`).
pub fn config(run: &RunId, host: Option<&HostName>, robots: usize) -> Config {
    config_for_prefix(&prefix(run, host), robots)
}

/// The largest event id of every fleet event service: the fleet wakes with iceoryx2's default
/// id (0) only, and what an event means travels in the pub-sub sample beside it.
pub const EVENT_ID_MAX: usize = 0;

/// As [`config`], for a prefix already known (the cleaner reads prefixes from file names).
pub fn config_for_prefix(prefix: &str, robots: usize) -> Config {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes()).expect("fleet prefixes are file names");
    cfg.global.set_root_path(
        &iceoryx2::prelude::Path::new(IOX_ROOT.as_bytes()).expect("an absolute path"),
    );
    let limits = Limits::new(robots);
    let ps = &mut cfg.defaults.publish_subscribe;
    ps.max_subscribers = limits.subscribers;
    ps.max_publishers = limits.publishers;
    ps.max_nodes = limits.nodes;
    // A subscriber keeps a slot for each publisher that has gone while samples of it are
    // still unread; iceoryx2's default of 128 such slots (each a full connection record) made
    // creating one beacon subscription cost 0.39 ms, most of it zeroing them. A fleet
    // service has at most `publishers` publishers, so that many slots are enough.
    ps.subscriber_expired_connection_buffer = limits.publishers;
    let ev = &mut cfg.defaults.event;
    // A listener's wait reads and clears one shared counter per event id the service allows
    // (`event_id_max_value + 1` atomic swaps, 256 by iceoryx2's default), every time, whether
    // anything was notified or not. The fleet notifies with the default id only, so one id is
    // enough. In a profile of 8 robots `all` the swaps were the largest single symbol of a
    // robot's user time, but neither ticks/s nor CPU per tick moved measurably without them
    // (docs/benchmarks.md, "One event id").
    ev.event_id_max_value = EVENT_ID_MAX;
    ev.max_listeners = limits.listeners;
    ev.max_notifiers = limits.notifiers;
    ev.max_nodes = limits.nodes;
    cfg.global.service.cleanup_dead_nodes_on_open = false;
    cfg.global.node.cleanup_dead_nodes_on_creation = false;
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    // Opening a service that another process is creating at that moment retries until this
    // timeout (iceoryx2's default is 1 s); on a 2-core machine running dozens of fleet
    // processes that was not always enough, and a world then failed at start with "cannot
    // open event service … DoesNotExist".
    cfg.global.creation_timeout = std::time::Duration::from_secs(30);
    cfg
}

/// Port and node limits of a run's services, from its fleet size.
#[derive(Debug, Clone, Copy)]
struct Limits {
    subscribers: usize,
    publishers: usize,
    nodes: usize,
    listeners: usize,
    notifiers: usize,
}

impl Limits {
    fn new(robots: usize) -> Self {
        // Room beyond the fleet itself for monitors (Python clients, iox2 tools, tests).
        const EXTRA: usize = 8;
        Self {
            subscribers: robots + EXTRA,
            publishers: 4,
            nodes: robots + EXTRA + 4,
            listeners: 4,
            notifiers: robots + EXTRA,
        }
    }
}

fn service_name(s: String) -> ServiceName {
    ServiceName::new(&s).expect("fleet service names are valid iceoryx2 service names")
}

/// `fleet/<run>/world/sense/<i>`.
pub fn sense_name(run: &RunId, robot: RobotId) -> ServiceName {
    service_name(format!("fleet/{run}/world/sense/{robot}"))
}
/// `fleet/<run>/robot/<i>/cmd`.
pub fn cmd_name(run: &RunId, robot: RobotId) -> ServiceName {
    service_name(format!("fleet/{run}/robot/{robot}/cmd"))
}
/// `fleet/<run>/robot/<i>/beacon`.
pub fn beacon_name(run: &RunId, robot: RobotId) -> ServiceName {
    service_name(format!("fleet/{run}/robot/{robot}/beacon"))
}
/// `fleet/<run>/robot/<i>/stats`.
pub fn stats_name(run: &RunId, robot: RobotId) -> ServiceName {
    service_name(format!("fleet/{run}/robot/{robot}/stats"))
}
/// `fleet/<run>/robot/<i>/links`.
pub fn link_stats_name(run: &RunId, robot: RobotId) -> ServiceName {
    service_name(format!("fleet/{run}/robot/{robot}/links"))
}
/// `fleet/<run>/world/wake`: the event service that wakes the world.
pub fn world_wake_name(run: &RunId) -> ServiceName {
    service_name(format!("fleet/{run}/world/wake"))
}
/// `fleet/<run>/world/truth`.
pub fn truth_name(run: &RunId) -> ServiceName {
    service_name(format!("fleet/{run}/world/truth"))
}
/// `fleet/<run>/world/links`.
pub fn links_name(run: &RunId) -> ServiceName {
    service_name(format!("fleet/{run}/world/links"))
}
/// `fleet/<run>/world/events`.
pub fn events_name(run: &RunId) -> ServiceName {
    service_name(format!("fleet/{run}/world/events"))
}
/// `fleet/<run>/supervisor/control`.
pub fn control_name(run: &RunId) -> ServiceName {
    service_name(format!("fleet/{run}/supervisor/control"))
}

/// Node name of the world: `fleet/<run>/world`.
pub fn world_node_name(run: &RunId) -> NodeName {
    NodeName::new(&format!("fleet/{run}/world")).expect("valid node name")
}
/// Node name of robot i: `fleet/<run>/robot/<i>`.
pub fn robot_node_name(run: &RunId, robot: RobotId) -> NodeName {
    NodeName::new(&format!("fleet/{run}/robot/{robot}")).expect("valid node name")
}
/// Node name of the supervisor: `fleet/<run>/supervisor`.
pub fn supervisor_node_name(run: &RunId) -> NodeName {
    NodeName::new(&format!("fleet/{run}/supervisor")).expect("valid node name")
}

/// Node name of the agent of `host`: `fleet/<run>/agent/<host>`.
pub fn agent_node_name(run: &RunId, host: &HostName) -> NodeName {
    NodeName::new(&format!("fleet/{run}/agent/{host}")).expect("valid node name")
}

/// Node name of a run's tunnel (one per host): `fleet/<run>/tunnel`.
pub fn tunnel_node_name(run: &RunId) -> NodeName {
    NodeName::new(&format!("fleet/{run}/tunnel")).expect("valid node name")
}

/// The pattern of every service of a run, `fleet/<run>/*`: what its tunnel bridges, and
/// nothing else.
pub fn run_pattern(run: &RunId) -> String {
    format!("fleet/{run}/*")
}

/// `fleet/<run>/host/<h>/order`.
pub fn order_name(run: &RunId, host: &HostName) -> ServiceName {
    service_name(format!("fleet/{run}/host/{host}/order"))
}

/// `fleet/<run>/host/<h>/report`.
pub fn report_name(run: &RunId, host: &HostName) -> ServiceName {
    service_name(format!("fleet/{run}/host/{host}/report"))
}

/// `fleet/<run>/host/<h>/scenario`.
pub fn scenario_name(run: &RunId, host: &HostName) -> ServiceName {
    service_name(format!("fleet/{run}/host/{host}/scenario"))
}

/// Agent orders and reports: rare, and none may be overwritten before it is read.
pub const AGENT_QOS: Qos = Qos {
    buffer: 256,
    history: 0,
};

// The agent's services are opened with the limits of an empty fleet on both sides: the agent
// opens them before it has the scenario, so before it knows the fleet's size.

/// Opens `host/<h>/order` (pub-sub) and its event service, which wakes the agent.
pub fn open_order(
    node: &Node<Ipc>,
    run: &RunId,
    host: &HostName,
) -> Result<(PubSub<AgentOrder>, Event), ServiceOpenError> {
    let name = order_name(run, host);
    Ok((
        pubsub(node, &name, AGENT_QOS, 0, FEW_READERS)?,
        event_service(node, &name, 0)?,
    ))
}

/// Opens `host/<h>/report`.
pub fn open_report(
    node: &Node<Ipc>,
    run: &RunId,
    host: &HostName,
) -> Result<PubSub<AgentReport>, ServiceOpenError> {
    pubsub(node, &report_name(run, host), AGENT_QOS, 0, FEW_READERS)
}

/// Opens `host/<h>/scenario` (the resolved scenario's text behind a [`ScenarioHeader`]).
pub fn open_scenario(
    node: &Node<Ipc>,
    run: &RunId,
    host: &HostName,
) -> Result<PubSubSlice<u8, ScenarioHeader>, ServiceOpenError> {
    pubsub_slice(
        node,
        &scenario_name(run, host),
        Qos {
            buffer: 4,
            history: 0,
        },
        0,
    )
}

/// Why a service could not be opened.
#[derive(Debug)]
pub enum ServiceOpenError {
    /// The publish-subscribe service could not be opened or created.
    PubSub(
        String,
        iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    ),
    /// The event service could not be opened or created.
    Event(
        String,
        iceoryx2::service::builder::event::EventOpenOrCreateError,
    ),
}

impl core::fmt::Display for ServiceOpenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ServiceOpenError::PubSub(n, e) => write!(f, "cannot open pub-sub service {n}: {e:?}"),
            ServiceOpenError::Event(n, e) => write!(f, "cannot open event service {n}: {e:?}"),
        }
    }
}

impl std::error::Error for ServiceOpenError {}

/// How a publish-subscribe service buffers.
#[derive(Debug, Clone, Copy)]
pub struct Qos {
    /// Samples a subscriber holds before the oldest is overwritten.
    pub buffer: usize,
    /// Samples a new subscriber receives from the past.
    pub history: usize,
}

/// Sense frames: the robot reads each one as it comes; two is slack for a handshake.
pub const SENSE_QOS: Qos = Qos {
    buffer: 4,
    history: 0,
};
/// Commands: the world reads each one as it comes.
pub const CMD_QOS: Qos = Qos {
    buffer: 4,
    history: 0,
};
/// Beacons: receivers drain every tick; the slack covers realtime bursts.
pub const BEACON_QOS: Qos = Qos {
    buffer: 4,
    history: 0,
};
/// Truth: room for the supervisor to fall this far behind before the world holds the clock
/// (lockstep) — see [`TRUTH_WINDOW`].
pub const TRUTH_QOS: Qos = Qos {
    buffer: 256,
    history: 0,
};
/// In lockstep the world never runs more than this many ticks ahead of the last tick the
/// supervisor acknowledged, so the recorder's buffer never overflows and nothing is lost.
pub const TRUTH_WINDOW: u64 = 128;
/// Link tables: for monitors; the latest is what matters.
pub const LINKS_QOS: Qos = Qos {
    buffer: 2,
    history: 0,
};
/// World events: rare; the buffer is large so none is overwritten.
pub const EVENTS_QOS: Qos = Qos {
    buffer: 1024,
    history: 0,
};
/// Control messages: rare.
pub const CONTROL_QOS: Qos = Qos {
    buffer: 256,
    history: 0,
};
/// Latency statistics: the latest report is what matters.
pub const STATS_QOS: Qos = Qos {
    buffer: 2,
    history: 0,
};

/// Subscribers of a service that only the supervisor and a few monitors read.
const FEW_READERS: usize = 8;

fn pubsub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &ServiceName,
    qos: Qos,
    robots: usize,
    subscribers: usize,
) -> Result<PubSub<T>, ServiceOpenError> {
    let l = Limits::new(robots);
    node.service_builder(name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        // Every fleet buffer overwrites its oldest sample rather than blocking a sender: no
        // robot may stall another. Loss-free recording is ensured by TRUTH_WINDOW instead.
        .enable_safe_overflow(true)
        .subscriber_max_borrowed_samples(2)
        .max_subscribers(subscribers)
        .max_publishers(l.publishers)
        .max_nodes(l.nodes)
        .open_or_create()
        .map_err(|e| ServiceOpenError::PubSub(name.to_string(), e))
}

fn pubsub_slice<
    T: core::fmt::Debug + ZeroCopySend + 'static,
    H: core::fmt::Debug + ZeroCopySend,
>(
    node: &Node<Ipc>,
    name: &ServiceName,
    qos: Qos,
    robots: usize,
) -> Result<PubSubSlice<T, H>, ServiceOpenError> {
    let l = Limits::new(robots);
    node.service_builder(name)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        .enable_safe_overflow(true)
        .subscriber_max_borrowed_samples(2)
        .max_subscribers(FEW_READERS)
        .max_publishers(l.publishers)
        .max_nodes(l.nodes)
        .open_or_create()
        .map_err(|e| ServiceOpenError::PubSub(name.to_string(), e))
}

fn event_service(
    node: &Node<Ipc>,
    name: &ServiceName,
    robots: usize,
) -> Result<Event, ServiceOpenError> {
    let l = Limits::new(robots);
    node.service_builder(name)
        .event()
        .max_listeners(l.listeners)
        .max_notifiers(l.notifiers)
        .max_nodes(l.nodes)
        .open_or_create()
        .map_err(|e| ServiceOpenError::Event(name.to_string(), e))
}

/// Opens `world/sense/<i>` (pub-sub) and its event service.
pub fn open_sense(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<(PubSub<SenseFrame>, Event), ServiceOpenError> {
    let name = sense_name(run, robot);
    Ok((
        pubsub(node, &name, SENSE_QOS, robots, FEW_READERS)?,
        event_service(node, &name, robots)?,
    ))
}

/// Opens `robot/<i>/cmd`.
pub fn open_cmd(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSub<Command>, ServiceOpenError> {
    pubsub(node, &cmd_name(run, robot), CMD_QOS, robots, FEW_READERS)
}

/// Opens `robot/<i>/beacon`.
pub fn open_beacon(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSub<Beacon>, ServiceOpenError> {
    beacon_pubsub(node, run, robot, robots, BEACON_QOS)
}

/// `robot/<i>/beacon` with subscribers `qos` deep; every robot may read it.
fn beacon_pubsub(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
    qos: Qos,
) -> Result<PubSub<Beacon>, ServiceOpenError> {
    let readers = Limits::new(robots).subscribers;
    pubsub(node, &beacon_name(run, robot), qos, robots, readers)
}

/// Opens the event service next to `robot/<i>/beacon`: robot i notifies it after every
/// beacon it publishes, so that a monitor (or `fleet bench latency`) can wake on beacons
/// instead of polling. Robots themselves wake on their sense frames and never listen here.
pub fn open_beacon_event(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<Event, ServiceOpenError> {
    event_service(node, &beacon_name(run, robot), robots)
}

/// Opens `robot/<i>/stats`.
pub fn open_stats(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSub<LatencyStats>, ServiceOpenError> {
    pubsub(
        node,
        &stats_name(run, robot),
        STATS_QOS,
        robots,
        FEW_READERS,
    )
}

/// Opens `robot/<i>/links` (one [`LinkStat`] per sender behind a [`LinkStatsHeader`]).
pub fn open_link_stats(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSubSlice<LinkStat, LinkStatsHeader>, ServiceOpenError> {
    pubsub_slice(node, &link_stats_name(run, robot), STATS_QOS, robots)
}

/// Opens the world's wake-up event service.
pub fn open_world_wake(
    node: &Node<Ipc>,
    run: &RunId,
    robots: usize,
) -> Result<Event, ServiceOpenError> {
    event_service(node, &world_wake_name(run), robots)
}

/// Opens `world/truth` (pub-sub, one [`RobotTruth`] per robot behind a [`TruthHeader`]) and
/// its event service, which also signals world events.
pub fn open_truth(
    node: &Node<Ipc>,
    run: &RunId,
    robots: usize,
) -> Result<(PubSubSlice<RobotTruth, TruthHeader>, Event), ServiceOpenError> {
    let name = truth_name(run);
    Ok((
        pubsub_slice(node, &name, TRUTH_QOS, robots)?,
        event_service(node, &name, robots)?,
    ))
}

/// Opens `world/links` (one [`RobotBits`] row per robot behind a [`LinksHeader`]).
pub fn open_links(
    node: &Node<Ipc>,
    run: &RunId,
    robots: usize,
) -> Result<PubSubSlice<RobotBits, LinksHeader>, ServiceOpenError> {
    pubsub_slice(node, &links_name(run), LINKS_QOS, robots)
}

/// Opens `world/events`.
pub fn open_events(
    node: &Node<Ipc>,
    run: &RunId,
    robots: usize,
) -> Result<PubSub<WorldEvent>, ServiceOpenError> {
    pubsub(node, &events_name(run), EVENTS_QOS, robots, FEW_READERS)
}

/// Opens `supervisor/control`.
pub fn open_control(
    node: &Node<Ipc>,
    run: &RunId,
    robots: usize,
) -> Result<PubSub<Control>, ServiceOpenError> {
    pubsub(node, &control_name(run), CONTROL_QOS, robots, FEW_READERS)
}

/// The supervisor's recorder (`run.mcap`, the live view) on the per-tick services it taps
/// beside the truth stream (sense frames, commands, beacons, the link table). In lockstep the
/// world never runs more than [`TRUTH_WINDOW`] ticks ahead of the supervisor's last
/// acknowledgement, and the supervisor drains its taps right after the truth stream, so a
/// subscriber this deep loses none of them (the slack covers the sense frame that runs a tick
/// ahead of its truth, and a restarted robot's first beacons).
pub const RECORDER_QOS: Qos = Qos {
    buffer: TRUTH_WINDOW as usize + 16,
    history: 0,
};

// The recorder's openers: the same services with room for [`RECORDER_QOS`]-deep subscribers.
// The supervisor opens them before it starts anyone, so it creates them; the world and the
// robots open them later with their usual, smaller maximum, which iceoryx2 accepts. (Their own
// subscribers then default to the deeper buffer too; they drain theirs every tick.)

/// Opens `world/sense/<i>` for the recorder (no event service: it wakes on the truth stream).
pub fn open_sense_for_recorder(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSub<SenseFrame>, ServiceOpenError> {
    pubsub(
        node,
        &sense_name(run, robot),
        RECORDER_QOS,
        robots,
        FEW_READERS,
    )
}

/// Opens `robot/<i>/cmd` for the recorder.
pub fn open_cmd_for_recorder(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSub<Command>, ServiceOpenError> {
    pubsub(
        node,
        &cmd_name(run, robot),
        RECORDER_QOS,
        robots,
        FEW_READERS,
    )
}

/// Opens `robot/<i>/beacon` for the recorder.
pub fn open_beacon_for_recorder(
    node: &Node<Ipc>,
    run: &RunId,
    robot: RobotId,
    robots: usize,
) -> Result<PubSub<Beacon>, ServiceOpenError> {
    beacon_pubsub(node, run, robot, robots, RECORDER_QOS)
}

/// Opens `world/links` for the recorder.
pub fn open_links_for_recorder(
    node: &Node<Ipc>,
    run: &RunId,
    robots: usize,
) -> Result<PubSubSlice<RobotBits, LinksHeader>, ServiceOpenError> {
    pubsub_slice(node, &links_name(run), RECORDER_QOS, robots)
}

/// The backpressure strategy of every fleet publisher: never wait for a slow reader.
pub const BACKPRESSURE: BackpressureStrategy = BackpressureStrategy::DiscardData;

#[cfg(test)]
mod tests {
    use super::*;

    /// iceoryx2's listener can be left with its "notified" flag set and its socket empty (a
    /// notification landing while `try_wait` empties the socket); every later notifier then
    /// sends no datagram. Here that state is made by hand — one notification, its datagram
    /// read off the socket behind iceoryx2's back — and a second notification must still be
    /// seen: `wait_for_notification` reports it, where a wait that only looks after a `ppoll`
    /// saw a datagram slept its limit and reported nothing.
    #[test]
    fn a_notification_behind_a_stale_notified_flag_is_not_lost() {
        use iceoryx2::prelude::FileDescriptorBased;
        let run = RunId::new(&format!("wake-test-{}", std::process::id())).unwrap();
        {
            let node = NodeBuilder::new()
                .config(&config(&run, None, 1))
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Ipc>()
                .unwrap();
            let event = open_world_wake(&node, &run, 1).unwrap();
            let listener = event.listener_builder().create().unwrap();
            let notifier = event.notifier_builder().create().unwrap();
            notifier.notify().unwrap();
            // SAFETY: the descriptor is the listener's, alive for the call; a non-blocking read
            // of one datagram into a local buffer.
            let fd = unsafe { listener.file_descriptor().native_handle() };
            let mut buf = [0u8; 64];
            let n =
                unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
            assert!(n >= 0, "the first notification's datagram was there");
            notifier.notify().unwrap();
            assert!(
                wait_for_notification(&listener, std::time::Duration::from_millis(200)),
                "the second notification was lost"
            );
            // Taken: nothing more is waiting.
            assert!(!wait_for_notification(
                &listener,
                std::time::Duration::from_millis(1)
            ));
        }
        for entry in std::fs::read_dir("/dev/shm").unwrap().flatten() {
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(&prefix(&run, None))
            {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }

    #[test]
    fn prefixes_round_trip_through_file_names() {
        let run = RunId::new("abc-1").unwrap();
        let p = prefix(&run, None);
        assert_eq!(p, "fleet_abc-1_");
        let file = format!("{p}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt");
        assert_eq!(parse_prefix(&file), Some((p, run.clone())));
        let host = HostName::new("b").unwrap();
        let ph = prefix(&run, Some(&host));
        assert_eq!(ph, "fleet_abc-1.b_");
        assert_eq!(parse_prefix(&format!("{ph}123.event")), Some((ph, run)));
        assert_eq!(parse_prefix("iox2_abc_1"), None);
        assert_eq!(parse_prefix("fleet_"), None);
    }

    #[test]
    fn names_live_under_the_run() {
        let run = RunId::new("r1").unwrap();
        let r = RobotId::new(3).unwrap();
        assert_eq!(sense_name(&run, r).as_str(), "fleet/r1/world/sense/3");
        assert_eq!(beacon_name(&run, r).as_str(), "fleet/r1/robot/3/beacon");
        assert_eq!(cmd_name(&run, r).as_str(), "fleet/r1/robot/3/cmd");
        assert_eq!(truth_name(&run).as_str(), "fleet/r1/world/truth");
        assert_eq!(robot_node_name(&run, r).as_str(), "fleet/r1/robot/3");
    }
}

/// Waits until `listener` has a notification or `limit` has passed, then takes every
/// notification waiting (without looking at them). Returns whether any came.
///
/// Not iceoryx2's `Listener::timed_wait`: on Linux that sets `SO_RCVTIMEO` on the listener's
/// socket, and the kernel rounds that timeout up to its own tick — on a 250 Hz kernel a wait of
/// 0.2 ms or 1 ms lasted 8 ms, so every short wait (a realtime tick's last milliseconds, the
/// tunnel's polling) overslept by several milliseconds. `ppoll` on the listener's file
/// descriptor sleeps on a high-resolution timer instead (measured here: 0.2 ms asked, 0.28 ms
/// slept). No allocation.
///
/// It takes what is waiting *before* it blocks, and again after, whether or not anything
/// came. iceoryx2 0.10's listener keeps a shared "notified" flag that spares a notifier its
/// datagram while one is pending (iceoryx2-cal, `event::common`). A notification that lands
/// while `try_wait` is emptying the socket leaves that flag set with the socket empty; every
/// later notifier then skips its datagram, and a `ppoll` sleeps its whole limit — every time,
/// until a `try_wait` clears the flag. Before this, a lockstep run of 8 robots now and then
/// ran at one tick per world wait slice (50 ms) from some tick on: 102 s and 137 s instead of
/// 1 s (docs/benchmarks.md).
pub fn wait_for_notification<S: iceoryx2::service::Service>(
    listener: &iceoryx2::port::listener::Listener<S>,
    limit: std::time::Duration,
) -> bool
where
    iceoryx2::port::listener::Listener<S>: iceoryx2::prelude::FileDescriptorBased,
{
    use iceoryx2::prelude::FileDescriptorBased;
    let mut got = false;
    let _ = listener.try_wait(|_| got = true);
    if got {
        return true;
    }
    // SAFETY: the descriptor belongs to `listener`, which outlives this call; ppoll only reads
    // it and writes `revents`.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: limit.as_secs() as libc::time_t,
        tv_nsec: limit.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask.
    let _ = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
    let _ = listener.try_wait(|_| got = true);
    got
}

/// Spin-then-block: polls `ready` (a look into shared memory, no system call) for up to `spin`,
/// then, unless it said yes, waits on `listener` as [`wait_for_notification`] does. `spin` zero
/// (the fleet's default, `supervisor.spin_us`) blocks at once. Spinning buys the wake-up's
/// latency (a kernel wake-up and a context switch per hop) for a core kept busy: worth it only
/// with a core to spare for every spinning process. Returns whether anything is ready.
#[inline]
pub fn spin_then_wait<S: iceoryx2::service::Service>(
    listener: &iceoryx2::port::listener::Listener<S>,
    spin: std::time::Duration,
    mut ready: impl FnMut() -> bool,
    limit: std::time::Duration,
) -> bool
where
    iceoryx2::port::listener::Listener<S>: iceoryx2::prelude::FileDescriptorBased,
{
    if !spin.is_zero() {
        let until = std::time::Instant::now() + spin.min(limit);
        loop {
            if ready() {
                // Take the notifications that came with it, so the next wait blocks.
                let _ = listener.try_wait(|_| {});
                return true;
            }
            if std::time::Instant::now() >= until {
                break;
            }
            core::hint::spin_loop();
        }
    }
    wait_for_notification(listener, limit)
}
