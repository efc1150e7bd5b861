//! The robot process's I/O shell: open the ports, say hello, subscribe to the neighbour
//! candidates the world names, and then, for every sense frame, drain the neighbours'
//! beacons, run the controller once, publish the beacon and the command, and wake the world.
//!
//! Everything read from shared memory is validated; what fails is counted in `rejected`
//! (reported to the world in every command) and otherwise ignored. Once running, a tick does
//! not allocate: beacons land in the preallocated [`Inbox`], the neighbour list reuses its
//! buffer, and payloads are written in place.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::bits::{self, RobotBits};
use ipc_types::clock::monotonic_ns;
use ipc_types::ids::{RobotId, RunId};
use ipc_types::robot_to_robot::{
    Beacon, LatencyStats, LinkStat, LinkStatsHeader, BEACON_HAS_ESTIMATE, BEACON_SETUP, NO_ECHO,
};
use ipc_types::robot_to_world::{Command, CMD_HAS_ESTIMATE, CMD_HELLO, CMD_READY};
use ipc_types::scenario::{Mode, Scenario};
use ipc_types::services::{self, Ipc, PubSub};
use ipc_types::world_to_robot::{SenseFrame, SENSE_SETUP, SENSE_STOP};
use ipc_types::{faults, latency, lifecycle, MAX_ROBOTS};

use crate::controller::lie::{self, Told};
use crate::controller::{self, Controller, FixedClock, Neighbour, Params, Sense};
use crate::inbox::Inbox;

/// Ticks a neighbour may stay out of the candidate set before its subscription is dropped;
/// the hysteresis keeps a robot at the edge of range from resubscribing every tick.
pub const UNSUBSCRIBE_AFTER_TICKS: u64 = 200;
/// Lockstep across hosts: how often a robot looks for the cross-host beacons it waits for.
const CROSS_HOST_LOOK_EVERY: Duration = Duration::from_micros(200);
/// Lockstep across hosts, before tick 0: how often a robot publishes its setup probe
/// ([`BEACON_SETUP`]) and looks for its cross-host neighbours'.
const PROBE_EVERY: Duration = Duration::from_millis(2);
/// Lockstep across hosts, before tick 0: how long a robot waits for a probe of each cross-host
/// neighbour before it says ready without it. Long, because it costs only start-up time and
/// the tunnels find services slowly on a loaded machine (with the 2 s this was once, a
/// two-host paper-7 in CI, the test suite on two cores, differed from the one-host run from
/// tick 1 on), and below the supervisor's connect timeout for a run over hosts (over 90 s).
const SETUP_PROBE_WAIT: Duration = Duration::from_secs(30);
/// Before it says ready, how long a robot that has no cross-host probes to wait for retries a
/// subscription to a candidate that failed (iceoryx2 gives up opening a service another process
/// is still creating after its `creation_timeout`, 500 ms, which a loaded machine can exceed).
/// Below the supervisor's connect timeout for one host (30 s + 0.5 s per robot).
const SETUP_SUBSCRIBE_WAIT: Duration = Duration::from_secs(10);
/// Before tick 0, how often a robot that said ready says it again (the world takes the first).
const READY_AGAIN_EVERY: Duration = Duration::from_millis(100);
/// Ticks between latency reports to the supervisor.
const STATS_EVERY: u64 = 100;

/// How the robot was started.
#[derive(Debug, Clone)]
pub struct Args {
    /// The run.
    pub run: RunId,
    /// Which robot this is.
    pub robot: RobotId,
    /// The resolved scenario file.
    pub scenario: std::path::PathBuf,
    /// 0 for the first start, n for the n-th restart.
    pub incarnation: u32,
}

struct Link {
    _service: PubSub<Beacon>,
    sub: Subscriber<Ipc, Beacon, ()>,
    last_near_tick: u64,
    /// The tick during which the subscription was made: the neighbour's beacons from tick
    /// `since_tick + 2` on are sure to reach it (see [`Shell::await_cross_host_beacons`]).
    since_tick: u64,
    /// The tick of the newest beacon received from the neighbour.
    newest: Option<u64>,
    /// A setup probe of the neighbour reached this subscription before tick 0: its beacons
    /// from tick 0 on reach it too (see [`Shell::setup_step`]).
    live: bool,
}

struct Shell {
    me: u32,
    run: RunId,
    robots: usize,
    mode: Mode,
    dt: f64,
    node: Node<Ipc>,
    sense_sub: Subscriber<Ipc, SenseFrame, ()>,
    sense_wake: Listener<Ipc>,
    cmd_pub: Publisher<Ipc, Command, ()>,
    beacon_pub: Publisher<Ipc, Beacon, ()>,
    /// Wakes whoever listens for this robot's beacons (monitors; robots never do).
    beacon_wake: Notifier<Ipc>,
    stats_pub: Publisher<Ipc, LatencyStats, ()>,
    link_stats_pub: Publisher<Ipc, [LinkStat], LinkStatsHeader>,
    link_stats: Vec<LinkStat>,
    incarnation: u32,
    scenario: Scenario,
    world_wake: Notifier<Ipc>,
    links: Vec<Option<Link>>,
    subscribed: RobotBits,
    inbox: Inbox,
    heard: Vec<Neighbour>,
    controller: Box<dyn Controller>,
    rejected: u64,
    seq: u64,
    last_tick: Option<u64>,
    stats: Box<LatencyStats>,
    set_up: bool,
    /// Tick frames handled by this process.
    frames: u64,
    /// Per robot: it runs on another host than this one (`[[hosts]]`).
    cross: Vec<bool>,
    /// Whether any robot runs on another host.
    any_cross: bool,
    /// This robot runs on another host than the world (`[[hosts]]`), under `fleet agent`.
    remote: bool,
    /// Per cross-host neighbour: the newest beacon not yet echoed, (its stamp, receipt here).
    echo_due: Vec<Option<(u64, u64)>>,
    /// Round-robin position of the next echo.
    echo_next: usize,
    /// Lockstep: the longest wait for cross-host beacons before a tick goes on without them.
    cross_wait: Duration,
    /// Lockstep across hosts, first start: between the setup frame and tick 0 this robot
    /// publishes setup probes ([`Shell::probing`]); until `ready_at` it waits for its
    /// cross-host neighbours' before it says ready.
    probes: bool,
    /// Until it says ready: when it says ready even if a probe or a subscription is missing
    /// (a neighbour that never started, a service that cannot be opened).
    ready_at: Option<Instant>,
    /// The candidates of the setup frame: the robot says ready once it is subscribed to each.
    setup_near: RobotBits,
    /// The tick its ready names (the setup frame's: 0, or the running clock's for a restart).
    ready_tick: u64,
    last_probe: Option<Instant>,
}

/// A seam for test fixtures that fake a misbehaving robot (one that hangs or crashes at a
/// given tick). The real robot uses [`NoHooks`].
pub trait Hooks {
    /// Called before the robot handles the sense frame of `tick` (this process's `count`-th
    /// frame, from 0).
    fn before_tick(&mut self, tick: u64, count: u64) {
        let _ = (tick, count);
    }
}

/// The hooks of the real robot: none.
#[derive(Debug, Default)]
pub struct NoHooks;

impl Hooks for NoHooks {}

/// Runs the robot until the world says stop, the supervisor goes, or a signal arrives.
pub fn run(args: &Args) -> Result<()> {
    run_with(args, &mut NoHooks)
}

/// [`run`] with hooks.
pub fn run_with(args: &Args, hooks: &mut dyn Hooks) -> Result<()> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read {}", args.scenario.display()))?;
    let scenario: Scenario = toml::from_str(&text)
        .with_context(|| format!("{} is not a resolved scenario", args.scenario.display()))?;
    let mut shell = Shell::open(args, &scenario)?;
    let parent = lifecycle::ParentWatch::new();
    shell.send_cmd(0, 0.0, 0.0, None, CMD_HELLO);
    let mut last_frame = Instant::now();
    let silence = Duration::from_secs_f64(scenario.supervisor.lockstep_timeout_s * 2.0 + 2.0);
    let spin = Duration::from_micros(u64::from(scenario.supervisor.spin_us));
    let mut last_ready = Instant::now();
    loop {
        services::spin_then_wait(
            &shell.sense_wake,
            spin,
            || shell.sense_sub.has_samples().unwrap_or(false),
            if shell.probing() || shell.ready_at.is_some() {
                PROBE_EVERY
            } else {
                Duration::from_millis(100)
            },
        );
        if lifecycle::termination_requested() || parent.gone() {
            break;
        }
        let flow = shell.handle_frames(hooks)?;
        shell.setup_step();
        match flow {
            Flow::Stop => break,
            Flow::Handled => last_frame = Instant::now(),
            Flow::Idle => {
                // The world may not have subscribed to our commands when we first said hello:
                // say it again until the setup frame comes.
                if !shell.set_up {
                    shell.send_cmd(0, 0.0, 0.0, None, CMD_HELLO);
                } else if shell.last_tick.is_none()
                    && shell.ready_at.is_none()
                    && last_ready.elapsed() >= READY_AGAIN_EVERY
                {
                    // Said ready, and no tick yet: say it again, as hello (the world takes
                    // one; across hosts a single message can be lost while the tunnel is
                    // still finding the services).
                    last_ready = Instant::now();
                    shell.send_cmd(0, 0.0, 0.0, None, CMD_READY);
                }
                if last_frame.elapsed() > silence && !shell.world_alive() {
                    tracing::warn!("robot {}: the world is gone; exiting", shell.me);
                    break;
                }
            }
        }
    }
    shell.publish_stats();
    Ok(())
}

enum Flow {
    Handled,
    Idle,
    Stop,
}

impl Shell {
    fn open(args: &Args, scenario: &Scenario) -> Result<Shell> {
        let robots = scenario.robots.count as usize;
        let me = args.robot.index() as u32;
        if args.robot.index() >= robots {
            return Err(anyhow!("robot {me} does not exist in a fleet of {robots}"));
        }
        let run = args.run.clone();
        let host = scenario.host_of(me);
        let cross: Vec<bool> = (0..robots as u32)
            .map(|j| scenario.host_of(j) != host)
            .collect();
        let cfg = services::config(&run, host.as_ref(), robots);
        let node = NodeBuilder::new()
            .name(&services::robot_node_name(&run, args.robot))
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow!("cannot create the robot's node: {e:?}"))?;
        // The fleet's config turns iceoryx2's automatic dead-node scans off (they cost O(N)
        // per service open); a restarted robot clears its dead predecessor's ports here, so
        // that they hold no port slots of the services it is about to open.
        if args.incarnation > 0 {
            node.try_cleanup_dead_nodes();
        }
        let (sense, sense_event) = services::open_sense(&node, &run, args.robot, robots)?;
        let sense_sub = sense
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("sense subscriber: {e:?}"))?;
        let sense_wake = sense_event
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("sense listener: {e:?}"))?;
        let cmd_pub = services::open_cmd(&node, &run, args.robot, robots)?
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("cmd publisher: {e:?}"))?;
        let beacon_pub = services::open_beacon(&node, &run, args.robot, robots)?
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("beacon publisher: {e:?}"))?;
        let beacon_wake = services::open_beacon_event(&node, &run, args.robot, robots)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("beacon notifier: {e:?}"))?;
        let stats_pub = services::open_stats(&node, &run, args.robot, robots)?
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("stats publisher: {e:?}"))?;
        let link_stats_pub = services::open_link_stats(&node, &run, args.robot, robots)?
            .publisher_builder()
            .initial_max_slice_len(robots)
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("link stats publisher: {e:?}"))?;
        let world_wake = services::open_world_wake(&node, &run, robots)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("world wake notifier: {e:?}"))?;
        let starts = scenario
            .start_states()
            .map_err(|p| anyhow!("the scenario has no valid starts: {}", p.message))?;
        let params = Params {
            id: me,
            robots: robots as u32,
            seed: scenario.seed,
            radius_m: scenario.robots.radius_m,
            v_max: scenario.robots.v_max,
            omega_max: scenario.robots.omega_max,
            // A restarted robot resumes from rest wherever the world says it is.
            init_speed: if args.incarnation == 0 {
                starts[me as usize].speed
            } else {
                0.0
            },
            obstacles: scenario.obstacles.clone(),
            cfg: scenario.controller.resolved(),
            topology: scenario.comms.topology,
        };
        Ok(Shell {
            me,
            run,
            robots,
            mode: scenario.mode,
            dt: scenario.dt_s,
            node,
            sense_sub,
            sense_wake,
            cmd_pub,
            beacon_pub,
            beacon_wake,
            stats_pub,
            link_stats_pub,
            link_stats: Vec::with_capacity(robots),
            incarnation: args.incarnation,
            scenario: scenario.clone(),
            world_wake,
            links: (0..robots).map(|_| None).collect(),
            subscribed: bits::EMPTY,
            inbox: Inbox::new(me, scenario),
            heard: Vec::with_capacity(robots.min(MAX_ROBOTS)),
            controller: controller::build(&params),
            rejected: 0,
            seq: 0,
            last_tick: None,
            stats: Box::new(LatencyStats::zeroed(me)),
            set_up: false,
            frames: 0,
            any_cross: cross.iter().any(|&c| c),
            remote: host.is_some(),
            cross,
            echo_due: vec![None; robots],
            echo_next: 0,
            cross_wait: Duration::from_secs_f64(
                (scenario.supervisor.lockstep_timeout_s / 4.0).clamp(0.05, 2.0),
            ),
            probes: false,
            ready_at: None,
            setup_near: bits::EMPTY,
            ready_tick: 0,
            last_probe: None,
        })
    }

    /// Handles every sense frame waiting, oldest first.
    fn handle_frames(&mut self, hooks: &mut dyn Hooks) -> Result<Flow> {
        let mut flow = Flow::Idle;
        loop {
            let frame = match self.sense_sub.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => return Ok(flow),
                Err(e) => return Err(anyhow!("sense: {e:?}")),
            };
            if frame.validate(self.me).is_err() {
                self.rejected += 1;
                continue;
            }
            if frame.flags & SENSE_STOP != 0 {
                return Ok(Flow::Stop);
            }
            if frame.flags & SENSE_SETUP != 0 {
                self.refresh_subscriptions(&frame.near, frame.tick);
                self.subscribe_new(&frame.near, frame.tick, true);
                self.setup_near = frame.near;
                self.ready_tick = frame.tick;
                if !self.set_up {
                    self.set_up = true;
                    // Ready once subscribed to every candidate and, across hosts, once the
                    // probes have crossed (`setup_step`). A restarted robot joins a running
                    // clock and waits for no probe, as on one host.
                    self.probes = self.mode == Mode::Lockstep
                        && self.any_cross
                        && self.incarnation == 0
                        && self.last_tick.is_none();
                    let wait = if self.probes {
                        SETUP_PROBE_WAIT
                    } else {
                        SETUP_SUBSCRIBE_WAIT
                    };
                    self.ready_at = Some(Instant::now() + wait);
                } else if self.ready_at.is_none() {
                    // Said ready already, and the world asked again: say it again.
                    self.send_cmd(frame.tick, 0.0, 0.0, None, CMD_READY);
                }
                self.setup_step();
                flow = Flow::Handled;
                continue;
            }
            if self.last_tick.is_some_and(|t| frame.tick <= t) {
                self.rejected += 1;
                continue;
            }
            hooks.before_tick(frame.tick, self.frames);
            self.frames += 1;
            self.tick(&frame);
            flow = Flow::Handled;
        }
    }

    fn tick(&mut self, frame: &SenseFrame) {
        let k = frame.tick;
        self.last_tick = Some(k);
        self.inbox.set_links(k, &frame.links_in);
        self.refresh_subscriptions(&frame.near, k);
        self.drain_beacons();
        if self.mode == Mode::Lockstep && self.any_cross {
            self.await_cross_host_beacons(frame);
        }
        match self.mode {
            Mode::Lockstep => {
                self.inbox
                    .select_lockstep(k, monotonic_ns(), &self.subscribed, &mut self.heard)
            }
            Mode::Realtime => {
                self.inbox
                    .select_realtime(monotonic_ns(), &self.subscribed, &mut self.heard)
            }
        }
        let dead_count = frame.dead_count as usize;
        let sense = Sense {
            tick: k,
            dt_s: self.dt,
            light_main: frame.light_main,
            light_ref: frame.light_ref,
            pose: frame.pose,
            dead: &frame.dead[..dead_count],
            sensed: &frame.sensed[..(frame.sensed_count as usize).min(frame.sensed.len())],
        };
        let out = self
            .controller
            .step(&sense, &self.heard, &FixedClock(frame.sim_time_s));
        let v = out.v;
        let omega = out.omega;
        let honest = Told {
            light: out.light,
            estimate: out.estimate,
        };
        // A byzantine robot lies about the values the team agrees on, nothing else.
        let told = match faults::lie_at(&self.scenario, self.me, k) {
            None => honest,
            Some(f) => lie::tell(
                f,
                frame.sim_time_s,
                self.scenario.seed,
                self.me,
                k,
                self.scenario.robots.init_box,
                self.scenario.field.peak_value(),
                [frame.pose[0], frame.pose[1]],
                honest,
                &self.heard,
            ),
        };
        let b = Beacon {
            tick: k,
            stamp_ns: 0,
            seq: self.seq,
            pose: frame.pose,
            velocity: [v, omega],
            light: told.light,
            estimate: told.estimate.unwrap_or([0.0; 2]),
            flags: if told.estimate.is_some() {
                BEACON_HAS_ESTIMATE
            } else {
                0
            },
            ..Beacon::zeroed(self.me)
        };
        self.seq += 1;
        if let Ok(sample) = self.beacon_pub.loan_uninit() {
            let now = monotonic_ns();
            let (echo_to, echo_stamp_ns, echo_hold_ns) = self.next_echo(now);
            let sample = sample.write_payload(Beacon {
                stamp_ns: now,
                echo_to,
                echo_stamp_ns,
                echo_hold_ns,
                ..b
            });
            let _ = sample.send();
        }
        let _ = self.beacon_wake.notify();
        let flags = if out.estimate.is_some() {
            CMD_HAS_ESTIMATE
        } else {
            0
        };
        self.send_cmd(k, v, omega, out.estimate, flags);
        // New subscriptions after the command, off the lockstep's critical path (opening a
        // port writes files). A new candidate cannot be heard before tick k + 4 (the near
        // margin, `world::links`), and this subscriber exists before tick k + 2 starts.
        self.subscribe_new(&frame.near, k, true);
        if k.is_multiple_of(STATS_EVERY) {
            self.publish_stats();
        }
    }

    fn send_cmd(&mut self, tick: u64, v: f64, omega: f64, estimate: Option<[f64; 2]>, flags: u32) {
        if let Ok(sample) = self.cmd_pub.loan_uninit() {
            let sample = sample.write_payload(Command {
                tick,
                stamp_ns: monotonic_ns(),
                v,
                omega,
                estimate: estimate.unwrap_or([0.0; 2]),
                rejected: self.rejected,
                flags,
                ..Command::zeroed(self.me)
            });
            let _ = sample.send();
        }
        let _ = self.world_wake.notify();
    }

    /// Keeps the subscriptions to this tick's candidates fresh and drops those out of the
    /// candidate set for long.
    fn refresh_subscriptions(&mut self, near: &RobotBits, tick: u64) {
        for j in 0..self.robots {
            let Some(link) = &mut self.links[j] else {
                continue;
            };
            if bits::get(near, j) {
                link.last_near_tick = tick;
            } else if tick.saturating_sub(link.last_near_tick) > UNSUBSCRIBE_AFTER_TICKS {
                self.links[j] = None;
                bits::set(&mut self.subscribed, j, false);
                self.inbox.forget(j);
            }
        }
    }

    /// Subscribes to the candidates it has no subscription to yet.
    fn subscribe_new(&mut self, near: &RobotBits, tick: u64, warn: bool) {
        for j in bits::iter(near) {
            if j == self.me as usize || j >= self.robots || self.links[j].is_some() {
                continue;
            }
            match self.subscribe(j, tick) {
                Ok(link) => {
                    self.links[j] = Some(link);
                    bits::set(&mut self.subscribed, j, true);
                }
                Err(e) if warn => {
                    tracing::warn!("robot {}: cannot subscribe to robot {j}: {e:#}", self.me)
                }
                Err(_) => {}
            }
        }
    }

    fn subscribe(&self, j: usize, tick: u64) -> Result<Link> {
        let id = RobotId::new(j)?;
        let service = services::open_beacon(&self.node, &self.run, id, self.robots)?;
        let sub = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("{e:?}"))?;
        Ok(Link {
            _service: service,
            sub,
            last_near_tick: tick,
            since_tick: tick,
            newest: None,
            live: false,
        })
    }

    /// Lockstep across hosts: the placement of robots must not change a result, so before the
    /// controller runs at tick k this robot waits until it holds the beacon of tick k−1 of
    /// every neighbour it listens to that answered tick k−1 (`frame.answered`) — on one host
    /// they are in shared memory before the world sends tick k; from another host they cross
    /// the tunnel on their own. Bounded by `cross_wait`, so a lost beacon delays, never hangs.
    fn await_cross_host_beacons(&mut self, frame: &SenseFrame) {
        let k = frame.tick;
        if k == 0 {
            return;
        }
        let missing = |s: &Shell| {
            (0..s.links.len()).any(|j| {
                s.cross[j]
                    && bits::get(&frame.answered, j)
                    && s.links[j].as_ref().is_some_and(|l| {
                        (l.live || k >= l.since_tick + 3) && l.newest.is_none_or(|t| t < k - 1)
                    })
            })
        };
        if !missing(self) {
            return;
        }
        let deadline = Instant::now() + self.cross_wait;
        while missing(self) && Instant::now() < deadline {
            // Nothing else can wake this robot within a lockstep tick (the next sense frame
            // waits for its command), so it looks again every 0.2 ms. A sleep, not a listener's
            // timed wait: that one (SO_RCVTIMEO) is rounded up to the kernel's tick, and on a
            // 250 Hz kernel a 0.2 ms wait took 8 ms.
            std::thread::sleep(CROSS_HOST_LOOK_EVERY);
            self.drain_beacons();
        }
        if missing(self) {
            self.stats.cross_late_ticks += 1;
        }
    }

    /// Whether this robot publishes setup probes now: from its setup frame until tick 0.
    fn probing(&self) -> bool {
        self.probes && self.last_tick.is_none()
    }

    /// From the setup frame until the robot says ready (and, across hosts, until tick 0).
    ///
    /// A robot says ready only once it is subscribed to every candidate of its setup frame:
    /// a candidate it could not subscribe to (iceoryx2 gave up opening a service another
    /// process was still creating) would be missing from its first ticks, and a lockstep run
    /// would depend on timing. So a failed subscription is tried again every [`PROBE_EVERY`].
    ///
    /// Lockstep across hosts, first start: a subscription to a robot on another host is made
    /// at setup, but the tunnels relay its service on their own time, so beacons of the first
    /// ticks could miss it, or arrive after the command that lets the world go on, and the
    /// first ticks would depend on timing. So every robot publishes a probe every
    /// [`PROBE_EVERY`] until tick 0, and says ready only once a probe of each cross-host
    /// neighbour it subscribed to has reached it (then those links are `live`, and
    /// [`Shell::await_cross_host_beacons`] waits for their beacons from tick 1 on).
    ///
    /// Either wait ends at `ready_at` ([`SETUP_PROBE_WAIT`] across hosts, else
    /// [`SETUP_SUBSCRIBE_WAIT`]): a neighbour that never started. Its link, made later, waits
    /// from `since_tick + 3`; the cross-host links it gave up on (no probe, or no subscription)
    /// are counted in `cross_unprobed`, and the log names what was missing.
    fn setup_step(&mut self) {
        if self.probing() {
            if self.last_probe.is_none_or(|t| t.elapsed() >= PROBE_EVERY) {
                if let Ok(sample) = self.beacon_pub.loan_uninit() {
                    let _ = sample
                        .write_payload(Beacon {
                            flags: BEACON_SETUP,
                            stamp_ns: monotonic_ns(),
                            ..Beacon::zeroed(self.me)
                        })
                        .send();
                }
                self.last_probe = Some(Instant::now());
            }
            self.drain_beacons();
        }
        let Some(at) = self.ready_at else {
            return;
        };
        let near = self.setup_near;
        self.subscribe_new(&near, self.ready_tick, false);
        let (me, robots) = (self.me as usize, self.robots);
        let (mut unsubscribed, mut unsubscribed_cross) = (0, 0);
        for j in bits::iter(&near).filter(|&j| j != me && j < robots) {
            if self.links[j].is_none() {
                unsubscribed += 1;
                unsubscribed_cross += usize::from(self.cross[j]);
            }
        }
        let unprobed = if self.probes {
            (0..self.links.len())
                .filter(|&j| self.cross[j] && self.links[j].as_ref().is_some_and(|l| !l.live))
                .count()
        } else {
            0
        };
        if unsubscribed + unprobed > 0 && Instant::now() < at {
            return;
        }
        if unsubscribed > 0 {
            tracing::warn!(
                "robot {}: ready without a subscription to {unsubscribed} of its candidates \
                 (iceoryx2 could not open their beacon services); its first ticks may differ \
                 from another run of the same seed",
                self.me
            );
        }
        if unprobed > 0 {
            tracing::warn!(
                "robot {}: ready without the setup probes of {unprobed} cross-host \
                 neighbours after {SETUP_PROBE_WAIT:?}; its first ticks may differ \
                 from the one-host run",
                self.me
            );
        }
        self.stats.cross_unprobed += (unprobed + unsubscribed_cross) as u64;
        self.ready_at = None;
        self.send_cmd(self.ready_tick, 0.0, 0.0, None, CMD_READY);
    }

    /// The echo the next beacon carries: the next cross-host neighbour (round robin) with a
    /// beacon not yet echoed.
    fn next_echo(&mut self, now: u64) -> (u32, u64, u64) {
        let n = self.echo_due.len();
        for step in 0..n {
            let j = (self.echo_next + step) % n;
            if let Some((stamp, got)) = self.echo_due[j].take() {
                self.echo_next = (j + 1) % n;
                return (j as u32, stamp, now.saturating_sub(got));
            }
        }
        (NO_ECHO, 0, 0)
    }

    fn drain_beacons(&mut self) {
        for j in 0..self.links.len() {
            let Some(link) = &mut self.links[j] else {
                continue;
            };
            loop {
                let b = match link.sub.receive() {
                    Ok(Some(s)) => *s.payload(),
                    Ok(None) => break,
                    Err(_) => {
                        self.rejected += 1;
                        break;
                    }
                };
                let now = monotonic_ns();
                if b.validate(j as u32).is_err() || (!self.cross[j] && b.stamp_ns > now) {
                    self.rejected += 1;
                    continue;
                }
                if b.is_setup_probe() {
                    // Before tick 0 it says the relay is up; after, it is a late leftover.
                    link.live |= self.last_tick.is_none();
                    continue;
                }
                link.newest = Some(link.newest.map_or(b.tick, |t| t.max(b.tick)));
                self.stats.received += 1;
                if self.cross[j] {
                    // Another host's clock: its stamps say nothing here. Half the round trip of
                    // this robot's own beacon, echoed back, is the latency (SPEC §8).
                    self.echo_due[j] = Some((b.stamp_ns, now));
                    if b.echo_to == self.me && b.echo_stamp_ns <= now {
                        let rtt = (now - b.echo_stamp_ns).saturating_sub(b.echo_hold_ns);
                        let half = rtt / 2;
                        self.stats.cross_hist[latency::bucket(half)] += 1;
                        self.stats.cross_max_ns = self.stats.cross_max_ns.max(half);
                        self.stats.cross_received += 1;
                    }
                } else {
                    let lat = now - b.stamp_ns;
                    self.stats.hist[latency::bucket(lat)] += 1;
                    self.stats.max_ns = self.stats.max_ns.max(lat);
                }
                self.inbox.store(j, &b);
            }
        }
    }

    fn publish_stats(&mut self) {
        self.stats.tick = self.last_tick.unwrap_or(0);
        if let Ok(sample) = self.stats_pub.loan_uninit() {
            let _ = sample.write_payload(*self.stats).send();
        }
        self.inbox.link_stats(&mut self.link_stats);
        if let Ok(sample) = self.link_stats_pub.loan_slice_uninit(self.link_stats.len()) {
            let mut sample = sample.write_from_slice(&self.link_stats);
            *sample.user_header_mut() = LinkStatsHeader {
                version: ipc_types::SCHEMA_VERSION,
                robot: self.me,
                tick: self.stats.tick,
                incarnation: self.incarnation,
                reserved: 0,
            };
            let _ = sample.send();
        }
    }

    /// Whether the world's iceoryx2 node is alive (checked only after a long silence).
    ///
    /// On another host than the world's the answer is always yes: node liveness does not
    /// cross the tunnel, so the world's node is never in this host's list (a robot there that
    /// waited long for its setup frame, the tunnels still finding the services, took the
    /// world for gone and left the run before tick 0). There the robot's parent, `fleet
    /// agent`, watches the run through the supervisor's heartbeats and ends its robots when
    /// they stop; the parent check in [`run_with`] ends the robot if the agent goes.
    fn world_alive(&self) -> bool {
        if self.remote {
            return true;
        }
        let name = services::world_node_name(&self.run);
        let mut alive = false;
        let _ = Node::<Ipc>::list(self.node.config(), |state| {
            if let NodeState::Alive(view) = state {
                use iceoryx2::node::NodeView;
                if view.details().as_ref().is_some_and(|d| d.name() == &name) {
                    alive = true;
                }
            }
            CallbackProgression::Continue
        });
        alive
    }
}

/// Reads nothing but is here so the binary can print which file it was given on failure.
pub fn describe(args: &Args) -> String {
    format!(
        "robot {} of run {} ({})",
        args.robot,
        args.run,
        Path::new(&args.scenario).display()
    )
}
