//! The world process's I/O shell: the handshake with every robot, then the lockstep or
//! realtime loop around the pure [`Sim`].
//!
//! Lockstep, per tick k: publish every live robot's sense frame and wake it; wait until each
//! has answered with its command for tick k — or has been declared dead (the supervisor saw
//! its process end, its iceoryx2 node is dead, or the lockstep timeout passed); publish the
//! truth of tick k; integrate to k+1. The world never runs more than
//! [`services::TRUTH_WINDOW`] ticks ahead of what the supervisor has acknowledged, so the
//! recorder loses nothing. Realtime: the world ticks on the wall clock at `dt_s`, applies the
//! newest command it has (zero-order hold) and counts a deadline miss for every live robot
//! whose command for the previous tick had not arrived at the tick boundary.

use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::bits::{self, RobotBits};
use ipc_types::clock::monotonic_ns;
use ipc_types::faults::{self, Action, Scheduled};
use ipc_types::ids::{RobotId, RunId};
use ipc_types::lifecycle;
use ipc_types::robot_to_world::{Command, CMD_HAS_ESTIMATE, CMD_HELLO, CMD_READY};
use ipc_types::scenario::{Mode, Scenario};
use ipc_types::services::{self, Ipc};
use ipc_types::supervisor_to_world::{
    Control, CONTROL_ACK, CONTROL_CONTINUED, CONTROL_PAUSED, CONTROL_RESTART_AT, CONTROL_RESUME,
    CONTROL_ROBOT_DIED, CONTROL_START, CONTROL_STOP,
};
use ipc_types::world_to_robot::{SenseFrame, SENSE_SETUP, SENSE_STOP};
use ipc_types::world_to_supervisor::{
    LinksHeader, RobotTruth, TruthHeader, WorldEvent, DEATH_EXITED, DEATH_NODE_DEAD, DEATH_TIMEOUT,
    EVENT_CONNECTED, EVENT_CONTINUED, EVENT_FINISHED, EVENT_HOLD, EVENT_PARTITION, EVENT_PAUSED,
    EVENT_ROBOT_DEAD, EVENT_ROBOT_RESTARTED, EVENT_WAITING, HOLD_CONTINUE, HOLD_DEATH, HOLD_KILL,
    HOLD_KILL_WORLD, HOLD_NO_FAULT, HOLD_PAUSE, HOLD_RESTART, TRUTH_FINAL, WAITING_EVERY_S,
    WAITING_HELLO, WAITING_NAMED, WAITING_READY, WAITING_ROUND,
};

use crate::sim::Sim;

/// How the world was started.
#[derive(Debug, Clone)]
pub struct Args {
    /// The run.
    pub run: RunId,
    /// The resolved scenario file.
    pub scenario: std::path::PathBuf,
}

/// Longest single wait on the wake listener, so signals and deaths are seen promptly.
const WAIT_SLICE: Duration = Duration::from_millis(50);
/// Lockstep: the supervisor is woken for every this many truth frames (well inside
/// [`services::TRUTH_WINDOW`]).
const TRUTH_NOTIFY_EVERY: u64 = 16;
/// How often a stalled lockstep wait asks iceoryx2 whether the missing robots' nodes live.
const NODE_CHECK_EVERY: Duration = Duration::from_millis(250);

/// Why the loop stopped early.
#[derive(Debug)]
enum Abort {
    /// SIGTERM/SIGINT, or the supervisor went away.
    Terminated,
    /// The supervisor sent STOP.
    Stopped,
}

struct RobotPorts {
    sense: Publisher<Ipc, SenseFrame, ()>,
    wake: Notifier<Ipc>,
    cmd: Subscriber<Ipc, Command, ()>,
}

struct Shell {
    run: RunId,
    scenario: Scenario,
    node: Node<Ipc>,
    robots: Vec<RobotPorts>,
    wake: Listener<Ipc>,
    truth: Publisher<Ipc, [RobotTruth], TruthHeader>,
    truth_wake: Notifier<Ipc>,
    /// A truth frame could not be sent (reported once).
    truth_send_failed: bool,
    links: Publisher<Ipc, [RobotBits], LinksHeader>,
    events: Publisher<Ipc, WorldEvent, ()>,
    control: Subscriber<Ipc, Control, ()>,
    sim: Sim,
    /// Last command tick received from each robot.
    answered: Vec<Option<u64>>,
    started: bool,
    stop: bool,
    acked: u64,
    rejected: u64,
    deadline_misses: u64,
    parent: lifecycle::ParentWatch,
    /// Robots stopped by a pause fault: no sense frames, no waiting, command held.
    paused: Vec<bool>,
    /// Dead robots whose new process has said hello and got its setup frame.
    joining: Vec<bool>,
    /// The scheduled process faults, in order, and the next one due.
    actions: Vec<Scheduled>,
    next_action: usize,
    /// Lockstep restarts the supervisor asked for: (tick, robot).
    restarts: Vec<(u64, u32)>,
    /// Ticks at which the partition changes.
    partition_ticks: Vec<u64>,
    /// Sequence number of the current hold, and the last one the supervisor resumed.
    hold_seq: u32,
    resumed_seq: u32,
    /// Lockstep: in a hold right now (deaths inside one are settled by it).
    holding: bool,
    /// Lockstep: robots that died outside a hold during the current tick.
    unplanned: Vec<u32>,
    /// Lockstep: the robots whose command of the previous tick was applied (sent to every
    /// robot in its sense frame, see `SenseFrame::answered`).
    prev_answered: RobotBits,
    /// Robots on another host than the world: their iceoryx2 nodes are not visible here
    /// (the tunnel carries no node state), so only the lockstep timeout, the realtime silence
    /// and the supervisor's reports (agent heartbeats) tell of their death.
    remote: Vec<bool>,
}

/// A seam for benchmarks and test fixtures around the world's loop (`fleet bench alloc`
/// counts allocations per tick through it). The real world uses [`NoHooks`].
pub trait Hooks {
    /// Called at the start of tick `tick` of the lockstep or realtime loop.
    fn before_tick(&mut self, tick: u64) {
        let _ = tick;
    }
}

/// The hooks of the real world: none.
#[derive(Debug, Default)]
pub struct NoHooks;

impl Hooks for NoHooks {}

/// Runs the world until the end of the run (or an abort).
pub fn run(args: &Args) -> Result<()> {
    run_with(args, &mut NoHooks)
}

/// [`run`] with hooks.
pub fn run_with(args: &Args, hooks: &mut dyn Hooks) -> Result<()> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read {}", args.scenario.display()))?;
    let scenario: Scenario = toml::from_str(&text)
        .with_context(|| format!("{} is not a resolved scenario", args.scenario.display()))?;
    let mut shell = Shell::open(args, scenario)?;
    let result = shell.handshake().and_then(|()| match shell.scenario.mode {
        Mode::Lockstep => shell.lockstep(hooks),
        Mode::Realtime => shell.realtime(hooks),
    });
    match result {
        Ok(()) => shell.finish(),
        Err(Abort::Stopped | Abort::Terminated) => shell.stop_robots(),
    }
    Ok(())
}

impl Shell {
    fn open(args: &Args, scenario: Scenario) -> Result<Shell> {
        let n = scenario.robots.count as usize;
        let run = args.run.clone();
        let cfg = services::config(&run, None, n);
        let node = NodeBuilder::new()
            .name(&services::world_node_name(&run))
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow!("cannot create the world's node: {e:?}"))?;
        let mut robots = Vec::with_capacity(n);
        for i in 0..n {
            let id = RobotId::new(i)?;
            let (sense_svc, sense_ev) = services::open_sense(&node, &run, id, n)?;
            robots.push(RobotPorts {
                sense: sense_svc
                    .publisher_builder()
                    .backpressure_strategy(services::BACKPRESSURE)
                    .create()
                    .map_err(|e| anyhow!("sense publisher {i}: {e:?}"))?,
                wake: sense_ev
                    .notifier_builder()
                    .create()
                    .map_err(|e| anyhow!("sense notifier {i}: {e:?}"))?,
                cmd: services::open_cmd(&node, &run, id, n)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| anyhow!("cmd subscriber {i}: {e:?}"))?,
            });
        }
        let wake = services::open_world_wake(&node, &run, n)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("world wake listener: {e:?}"))?;
        let (truth_svc, truth_ev) = services::open_truth(&node, &run, n)?;
        let truth = truth_svc
            .publisher_builder()
            .initial_max_slice_len(n)
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("truth publisher: {e:?}"))?;
        let truth_wake = truth_ev
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("truth notifier: {e:?}"))?;
        let links = services::open_links(&node, &run, n)?
            .publisher_builder()
            .initial_max_slice_len(n)
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("links publisher: {e:?}"))?;
        let events = services::open_events(&node, &run, n)?
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("events publisher: {e:?}"))?;
        let control = services::open_control(&node, &run, n)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("control subscriber: {e:?}"))?;
        let starts = scenario
            .start_states()
            .map_err(|p| anyhow!("the scenario has no valid starts: {}", p.message))?;
        let sim = Sim::new(&scenario, &starts);
        Ok(Shell {
            run,
            node,
            robots,
            wake,
            truth,
            truth_wake,
            truth_send_failed: false,
            links,
            events,
            control,
            sim,
            answered: vec![None; n],
            started: false,
            stop: false,
            acked: 0,
            rejected: 0,
            deadline_misses: 0,
            parent: lifecycle::ParentWatch::new(),
            paused: vec![false; n],
            joining: vec![false; n],
            actions: faults::process_actions(&scenario),
            next_action: 0,
            restarts: Vec::new(),
            partition_ticks: faults::partition_changes(&scenario),
            hold_seq: 0,
            resumed_seq: 0,
            holding: false,
            unplanned: Vec::new(),
            prev_answered: bits::EMPTY,
            remote: (0..n as u32)
                .map(|i| scenario.host_of(i).is_some())
                .collect(),
            scenario,
        })
    }

    fn n(&self) -> usize {
        self.robots.len()
    }

    fn event(&self, kind: u32, robot: u32, detail: u64) {
        let ev = WorldEvent::new(kind, robot, self.sim.tick(), self.sim.time_s(), detail);
        if let Err(e) = self.events.send_copy(ev) {
            tracing::warn!("cannot send world event {kind}: {e:?}");
        }
        let _ = self.truth_wake.notify();
    }

    /// Lockstep: waits for the next command of a robot in `pending` (spinning first for
    /// `supervisor.spin_us`, then blocking on the wake-up event), a control message, or `limit`.
    fn wait_commands(&self, limit: Duration, pending: &[bool]) -> Result<(), Abort> {
        let spin = Duration::from_micros(u64::from(self.scenario.supervisor.spin_us));
        services::spin_then_wait(
            &self.wake,
            spin,
            || {
                self.robots
                    .iter()
                    .zip(pending)
                    .any(|(r, &p)| p && r.cmd.has_samples().unwrap_or(false))
            },
            limit.min(WAIT_SLICE),
        );
        self.still_wanted()
    }

    /// Waits for the next wake-up (a command, a control message) or `limit`.
    fn wait(&self, limit: Duration) -> Result<(), Abort> {
        services::wait_for_notification(&self.wake, limit.min(WAIT_SLICE));
        self.still_wanted()
    }

    /// After a wait: a SIGTERM/SIGINT or a parent gone ends the loop.
    fn still_wanted(&self) -> Result<(), Abort> {
        if lifecycle::termination_requested() || self.parent.gone() {
            return Err(Abort::Terminated);
        }
        Ok(())
    }

    /// Takes in control messages: deaths, acknowledgements, start, stop.
    fn drain_control(&mut self) {
        loop {
            let c = match self.control.receive() {
                Ok(Some(s)) => *s.payload(),
                _ => return,
            };
            if c.validate().is_err() {
                self.rejected += 1;
                continue;
            }
            match c.kind {
                CONTROL_START => self.started = true,
                CONTROL_STOP => self.stop = true,
                CONTROL_ACK => self.acked = self.acked.max(c.tick),
                CONTROL_ROBOT_DIED => self.declare_dead(c.robot as usize, DEATH_EXITED),
                CONTROL_RESUME => self.resumed_seq = self.resumed_seq.max(c.seq),
                CONTROL_RESTART_AT => self.restarts.push((c.tick, c.robot)),
                CONTROL_PAUSED => self.set_paused(c.robot as usize, true),
                CONTROL_CONTINUED => self.set_paused(c.robot as usize, false),
                _ => {}
            }
        }
    }

    fn declare_dead(&mut self, i: usize, reason: u64) {
        if i < self.n() && self.sim.is_alive(i) {
            self.sim.kill(i);
            self.paused[i] = false;
            self.joining[i] = false;
            self.event(EVENT_ROBOT_DEAD, i as u32, reason);
            if !self.holding && self.scenario.mode == Mode::Lockstep {
                self.unplanned.push(i as u32);
            }
        }
    }

    fn set_paused(&mut self, i: usize, on: bool) {
        if i < self.n() && self.sim.is_alive(i) && self.paused[i] != on {
            self.paused[i] = on;
            self.event(if on { EVENT_PAUSED } else { EVENT_CONTINUED }, i as u32, 0);
        }
    }

    /// Takes in a dead robot's new process: hello gets it a setup frame, ready makes it
    /// alive again at the current tick.
    fn handle_join(&mut self, i: usize) {
        while let Some(c) = self.drain_cmds(i) {
            if self.sim.is_alive(i) {
                continue;
            }
            // Every hello gets a setup frame until the robot is ready (see `handshake`).
            if c.flags & CMD_HELLO != 0 {
                self.joining[i] = true;
                self.publish_sense(i, SENSE_SETUP);
            }
            if c.flags & CMD_READY != 0 && self.joining[i] {
                self.joining[i] = false;
                self.sim.revive(i);
                self.answered[i] = None;
                self.event(EVENT_ROBOT_RESTARTED, i as u32, 0);
            }
        }
    }

    /// Lockstep: holds the clock at the current tick until the supervisor has carried out a
    /// process fault (`kind`, one of `HOLD_*`) on `robot`, and says so.
    fn hold(&mut self, kind: u64, robot: u32, fault: u64) -> Result<(), Abort> {
        self.hold_seq += 1;
        let seq = self.hold_seq;
        let mut ev = WorldEvent::new(
            EVENT_HOLD,
            robot,
            self.sim.tick(),
            self.sim.time_s(),
            kind | fault << 8,
        );
        ev.seq = seq;
        if let Err(e) = self.events.send_copy(ev) {
            tracing::warn!("cannot announce a hold: {e:?}");
        }
        let _ = self.truth_wake.notify();
        self.holding = true;
        let result = self.await_resume(kind, robot, seq);
        self.holding = false;
        result
    }

    fn await_resume(&mut self, kind: u64, robot: u32, seq: u32) -> Result<(), Abort> {
        while self.resumed_seq < seq {
            self.wait(WAIT_SLICE)?;
            self.drain_control();
            if self.stop {
                return Err(Abort::Stopped);
            }
            if kind == HOLD_RESTART && (robot as usize) < self.n() {
                self.handle_join(robot as usize);
            }
        }
        Ok(())
    }

    /// Lockstep, before the sense frames of tick k: partitions that change now, then every
    /// process fault and restart due now, each with the clock held.
    fn faults_at(&mut self, k: u64) -> Result<(), Abort> {
        self.partition_at(k);
        while let Some(a) = self.actions.get(self.next_action).copied() {
            if a.tick > k {
                break;
            }
            self.next_action += 1;
            let fault = a.fault as u64;
            match a.action {
                Action::Kill { robot } => {
                    let alive: Vec<u32> = (0..self.n() as u32)
                        .filter(|&i| self.sim.is_alive(i as usize))
                        .collect();
                    let victim =
                        robot.or_else(|| faults::random_victim(self.scenario.seed, k, &alive));
                    if let Some(v) = victim {
                        self.hold(HOLD_KILL, v, fault)?;
                    }
                }
                Action::KillWorld => self.hold(HOLD_KILL_WORLD, 0, fault)?,
                Action::Pause { robot } => self.hold(HOLD_PAUSE, robot, fault)?,
                Action::Continue { robot } => self.hold(HOLD_CONTINUE, robot, fault)?,
            }
        }
        loop {
            self.drain_control();
            let due = self.restarts.iter().position(|&(t, _)| t <= k);
            let Some(idx) = due else { break };
            let (_, robot) = self.restarts.remove(idx);
            if (robot as usize) < self.n() && !self.sim.is_alive(robot as usize) {
                self.hold(HOLD_RESTART, robot, HOLD_NO_FAULT)?;
            }
        }
        Ok(())
    }

    /// Applies the partition of tick k when it changes at k.
    fn partition_at(&mut self, k: u64) {
        if !self.partition_ticks.contains(&k) {
            return;
        }
        let groups = faults::partition_at(&self.scenario, k).map(<[Vec<u32>]>::to_vec);
        self.sim.set_partition(groups.as_deref());
        self.event(EVENT_PARTITION, u32::from(groups.is_some()), 0);
    }

    /// Reads robot i's commands; returns the newest valid one.
    fn drain_cmds(&mut self, i: usize) -> Option<Command> {
        let mut newest: Option<Command> = None;
        loop {
            let c = match self.robots[i].cmd.receive() {
                Ok(Some(s)) => *s.payload(),
                _ => return newest,
            };
            if c.validate(i as u32).is_err() {
                self.rejected += 1;
                continue;
            }
            newest = Some(c);
        }
    }

    fn publish_sense(&mut self, i: usize, flags: u32) {
        let mut frame = SenseFrame::zeroed(i as u32);
        self.sim.sense(i, &mut frame);
        frame.flags = flags;
        frame.answered = self.prev_answered;
        let port = &self.robots[i];
        if let Ok(sample) = port.sense.loan_uninit() {
            frame.stamp_ns = monotonic_ns();
            let _ = sample.write_payload(frame).send();
        }
        let _ = port.wake.notify();
    }

    /// Every robot says hello, gets its setup frame, subscribes, and says it is ready.
    fn handshake(&mut self) -> Result<(), Abort> {
        let n = self.n();
        let mut ready = vec![false; n];
        let mut hello = vec![false; n];
        let mut reported = Instant::now();
        loop {
            self.drain_control();
            if self.stop {
                return Err(Abort::Stopped);
            }
            for i in 0..n {
                if !self.sim.is_alive(i) {
                    continue;
                }
                while let Some(c) = self.drain_cmds(i) {
                    // Every hello of a robot not ready yet gets a setup frame: a robot says
                    // hello until its setup frame comes, and across hosts the first one can
                    // be lost while the tunnel is still finding the robot's sense service.
                    if c.flags & CMD_HELLO != 0 && !ready[i] {
                        hello[i] = true;
                        self.publish_sense(i, SENSE_SETUP);
                    }
                    if c.flags & CMD_READY != 0 {
                        ready[i] = true;
                    }
                }
            }
            if (0..n).all(|i| ready[i] || !self.sim.is_alive(i)) {
                break;
            }
            if reported.elapsed().as_secs_f64() >= WAITING_EVERY_S {
                reported = Instant::now();
                self.report_waiting(&hello, &ready);
            }
            self.wait(WAIT_SLICE)?;
        }
        self.event(EVENT_CONNECTED, 0, 0);
        while !self.started {
            self.wait(WAIT_SLICE)?;
            self.drain_control();
            if self.stop {
                return Err(Abort::Stopped);
            }
        }
        Ok(())
    }

    /// One round of [`EVENT_WAITING`]: the live robots not ready yet, and why.
    fn report_waiting(&self, hello: &[bool], ready: &[bool]) {
        let missing = || (0..self.n()).filter(|&i| self.sim.is_alive(i) && !ready[i]);
        self.event(
            EVENT_WAITING,
            0,
            WAITING_ROUND | (missing().count() as u64) << 8,
        );
        for i in missing().take(WAITING_NAMED) {
            let why = if hello[i] {
                WAITING_READY
            } else {
                WAITING_HELLO
            };
            self.event(EVENT_WAITING, i as u32, why);
        }
    }

    fn lockstep(&mut self, hooks: &mut dyn Hooks) -> Result<(), Abort> {
        let n = self.n();
        let ticks = self.scenario.ticks();
        let timeout = Duration::from_secs_f64(self.scenario.supervisor.lockstep_timeout_s);
        let mut pending = vec![false; n];
        for k in 0..ticks {
            hooks.before_tick(k);
            self.faults_at(k)?;
            self.prev_answered = bits::EMPTY;
            if k > 0 {
                for i in 0..n {
                    if self.answered[i] == Some(k - 1) {
                        bits::set(&mut self.prev_answered, i, true);
                    }
                }
            }
            for i in 0..n {
                pending[i] = self.sim.is_alive(i) && !self.paused[i];
                if pending[i] {
                    self.publish_sense(i, 0);
                }
            }
            self.publish_links(k);
            let since = Instant::now();
            let mut last_node_check = Instant::now();
            loop {
                self.drain_control();
                if self.stop {
                    return Err(Abort::Stopped);
                }
                for i in 0..n {
                    if !pending[i] {
                        continue;
                    }
                    if !self.sim.is_alive(i) || self.paused[i] {
                        pending[i] = false;
                        continue;
                    }
                    while let Some(c) = self.drain_cmds(i) {
                        if c.tick == k && c.flags & (CMD_HELLO | CMD_READY) == 0 {
                            self.apply(i, &c);
                            pending[i] = false;
                        }
                    }
                }
                if !pending.iter().any(|&p| p) {
                    break;
                }
                if since.elapsed() >= timeout {
                    for i in 0..n {
                        if pending[i] {
                            tracing::warn!("robot {i} did not answer tick {k} within {timeout:?}");
                            self.declare_dead(i, DEATH_TIMEOUT);
                            pending[i] = false;
                        }
                    }
                    break;
                }
                if last_node_check.elapsed() >= NODE_CHECK_EVERY {
                    last_node_check = Instant::now();
                    for i in self.dead_nodes(&pending) {
                        self.declare_dead(i, DEATH_NODE_DEAD);
                        pending[i] = false;
                    }
                }
                self.wait_commands(timeout.saturating_sub(since.elapsed()), &pending)?;
            }
            // Deaths nobody planned: the supervisor decides about restarts before the clock
            // goes on, so that what follows is the same on every run.
            while let Some(i) = self.unplanned.pop() {
                self.hold(HOLD_DEATH, i, HOLD_NO_FAULT)?;
            }
            self.hold_for_recorder(k)?;
            self.publish_truth(0);
            self.sim.step();
        }
        Ok(())
    }

    fn realtime(&mut self, hooks: &mut dyn Hooks) -> Result<(), Abort> {
        let n = self.n();
        let ticks = self.scenario.ticks();
        let dt = Duration::from_secs_f64(self.scenario.dt_s);
        let timeout = Duration::from_secs_f64(self.scenario.supervisor.lockstep_timeout_s);
        let t0 = Instant::now();
        let mut last_heard = vec![Instant::now(); n];
        let mut last_node_check = Instant::now();
        self.partition_at(0);
        for i in 0..n {
            if self.sim.is_alive(i) {
                self.publish_sense(i, 0);
            }
        }
        self.publish_links(0);
        for k in 0..ticks {
            hooks.before_tick(k);
            let boundary = t0 + dt * (k as u32 + 1);
            loop {
                self.drain_control();
                if self.stop {
                    return Err(Abort::Stopped);
                }
                for i in 0..n {
                    if !self.sim.is_alive(i) {
                        self.handle_join(i);
                        if self.sim.is_alive(i) {
                            last_heard[i] = Instant::now();
                        }
                        continue;
                    }
                    while let Some(c) = self.drain_cmds(i) {
                        if c.flags & (CMD_HELLO | CMD_READY) == 0 {
                            self.apply(i, &c);
                            last_heard[i] = Instant::now();
                        }
                    }
                }
                let now = Instant::now();
                if now >= boundary {
                    break;
                }
                self.wait(boundary - now)?;
            }
            for i in 0..n {
                if !self.sim.is_alive(i) || self.paused[i] {
                    last_heard[i] = Instant::now();
                    continue;
                }
                if self.answered[i] != Some(k) {
                    self.deadline_misses += 1;
                }
                if last_heard[i].elapsed() > timeout {
                    self.declare_dead(i, DEATH_TIMEOUT);
                }
            }
            if last_node_check.elapsed() >= NODE_CHECK_EVERY {
                last_node_check = Instant::now();
                let alive: Vec<bool> = (0..n)
                    .map(|i| self.sim.is_alive(i) && !self.paused[i])
                    .collect();
                for i in self.dead_nodes(&alive) {
                    self.declare_dead(i, DEATH_NODE_DEAD);
                }
            }
            self.publish_truth(0);
            self.sim.step();
            self.partition_at(k + 1);
            for i in 0..n {
                if self.sim.is_alive(i) && !self.paused[i] {
                    self.publish_sense(i, 0);
                }
            }
            self.publish_links(k + 1);
        }
        Ok(())
    }

    fn apply(&mut self, i: usize, c: &Command) {
        self.sim.set_command(i, c.v, c.omega);
        let estimate = (c.flags & CMD_HAS_ESTIMATE != 0).then_some(c.estimate);
        self.sim.set_telemetry(i, estimate, c.rejected);
        self.answered[i] = Some(c.tick);
    }

    /// Lockstep: waits while the supervisor is more than a window behind.
    fn hold_for_recorder(&mut self, k: u64) -> Result<(), Abort> {
        while k > self.acked + services::TRUTH_WINDOW {
            self.wait(WAIT_SLICE)?;
            self.drain_control();
            if self.stop {
                return Err(Abort::Stopped);
            }
        }
        Ok(())
    }

    fn publish_truth(&mut self, flags: u32) {
        let n = self.n();
        let Ok(sample) = self.truth.loan_slice_uninit(n) else {
            tracing::warn!("cannot loan a truth sample at tick {}", self.sim.tick());
            return;
        };
        let mut sample = sample.write_from_fn(|_| RobotTruth::ZERO);
        let mut header = TruthHeader::new(n as u32);
        self.sim.truth(&mut header, sample.payload_mut());
        header.stamp_ns = monotonic_ns();
        header.deadline_misses = self.deadline_misses;
        header.world_rejected = self.rejected;
        header.flags = flags;
        *sample.user_header_mut() = header;
        if let Err(e) = sample.send() {
            // iceoryx2 0.10 tries a subscriber whose connection failed again only when the
            // list of subscribers changes: say so once, for the supervisor's "hung" failure.
            if !self.truth_send_failed {
                self.truth_send_failed = true;
                tracing::warn!("cannot send the truth frame of tick {}: {e:?}", header.tick);
            }
        }
        // In lockstep nobody waits on a single truth frame (holds and deaths are events, which
        // notify at once): waking the supervisor every few ticks instead of every tick saves a
        // context switch per tick; it drains all frames waiting when it wakes.
        let tick = self.sim.tick();
        if self.scenario.mode == Mode::Realtime
            || flags != 0
            || tick.is_multiple_of(TRUTH_NOTIFY_EVERY)
        {
            let _ = self.truth_wake.notify();
        }
    }

    fn publish_links(&mut self, tick: u64) {
        let n = self.n();
        if let Ok(sample) = self.links.loan_slice_uninit(n) {
            let mut sample = sample.write_from_slice(self.sim.links());
            *sample.user_header_mut() = LinksHeader {
                version: ipc_types::SCHEMA_VERSION,
                robots: n as u32,
                tick,
            };
            let _ = sample.send();
        }
    }

    /// Robots among `which` whose iceoryx2 node is dead or gone.
    fn dead_nodes(&self, which: &[bool]) -> Vec<usize> {
        let mut alive = vec![false; which.len()];
        let _ = Node::<Ipc>::list(self.node.config(), |state| {
            if let NodeState::Alive(view) = state {
                if let Some(d) = view.details() {
                    for (i, a) in alive.iter_mut().enumerate() {
                        if which[i]
                            && d.name() == &services::robot_node_name(&self.run, robot_id(i))
                        {
                            *a = true;
                        }
                    }
                }
            }
            CallbackProgression::Continue
        });
        (0..which.len())
            .filter(|&i| which[i] && !alive[i] && !self.remote[i])
            .collect()
    }

    /// After the last tick: the final state, the finished event, stop frames, and a wait for
    /// the supervisor to acknowledge the final frame so that nothing is lost in flight.
    fn finish(&mut self) {
        let last = self.sim.tick();
        self.publish_truth(TRUTH_FINAL);
        self.event(EVENT_FINISHED, 0, 0);
        self.stop_robots();
        let deadline = Instant::now() + Duration::from_secs(10);
        while self.acked < last && Instant::now() < deadline {
            if self.wait(WAIT_SLICE).is_err() {
                return;
            }
            self.drain_control();
        }
    }

    fn stop_robots(&mut self) {
        for i in 0..self.n() {
            self.publish_sense(i, SENSE_STOP);
        }
    }
}

fn robot_id(i: usize) -> RobotId {
    RobotId::new(i).expect("robot ids were checked when the fleet was sized")
}
