//! `fleet run`: one run from a checked scenario to a written record.
//!
//! The supervisor opens its ports before it starts anyone (so nothing the world sends is
//! lost), starts the world and one process per robot, waits until the world reports every
//! process connected, tells it to start, records the truth stream and the robots'
//! statistics, carries out the faults, applies the restart policy, and at the end — or at the
//! first failure — stops the fleet, writes `trajectory.csv`, `summary.json`, `events.jsonl`
//! (and the resolved `scenario.toml`, written before anything started) and removes the run's
//! shared memory.
//!
//! Faults in lockstep: the world holds its clock at every process fault and announces it
//! (`EVENT_HOLD`); the supervisor kills, stops, continues or starts the process, waits until
//! the world has seen the effect (the death, the restarted robot connected), and resumes it.
//! Faults in realtime: the supervisor acts when the truth stream reaches the fault's sim
//! time, and measures the detection and restart delays in wall time.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::faults::{self, Action, Scheduled};
use ipc_types::ids::{RobotId, RunId};
use ipc_types::lifecycle;
use ipc_types::robot_to_robot::{LatencyStats, LinkStat, LinkStatsHeader};
use ipc_types::scenario::{Fault, Mode, Scenario};
use ipc_types::services::{self, Ipc};
use ipc_types::supervisor_to_world::{
    Control, CONTROL_ACK, CONTROL_CONTINUED, CONTROL_PAUSED, CONTROL_RESTART_AT, CONTROL_RESUME,
    CONTROL_ROBOT_DIED, CONTROL_START, CONTROL_STOP,
};
use ipc_types::world_to_supervisor::{
    RobotTruth, TruthHeader, WorldEvent, DEATH_EXITED, DEATH_NODE_DEAD, DEATH_TIMEOUT,
    EVENT_CONNECTED, EVENT_CONTINUED, EVENT_FINISHED, EVENT_HOLD, EVENT_PARTITION, EVENT_PAUSED,
    EVENT_ROBOT_DEAD, EVENT_ROBOT_RESTARTED, EVENT_WAITING, HOLD_CONTINUE, HOLD_KILL,
    HOLD_KILL_WORLD, HOLD_NO_FAULT, HOLD_PAUSE, HOLD_RESTART, TRUTH_ALIVE, TRUTH_FINAL,
    WAITING_HELLO, WAITING_ROUND,
};
use serde_json::json;

use crate::children::{self, ChildProc, Role};
use crate::cleanup;
use crate::events::{Event, EventLog};
use crate::hosts::{HostLink, News};
use crate::metrics::{Metrics, MetricsSetup};
use crate::policy::{Decision, Ending, Policy};
use crate::record::{self, Feed, RecordOptions, Taps};
use crate::recorder::Recorder;
use crate::summary::{self, FaultRecord, Latency, LinkRecord, RunFacts, TickTiming};

/// How `fleet run` was asked to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Fixed run id, or a generated one.
    pub run_id: Option<RunId>,
    /// No progress line.
    pub quiet: bool,
    /// Programs to start instead of `fleet-robot` for some robots (`--robot-program`).
    pub robot_programs: Vec<(u32, PathBuf)>,
    /// Write `trajectory.csv` (off with `--no-record`, and in `fleet bench scale`).
    pub record: bool,
    /// The Zenoh endpoint the run's tunnel listens on when robots run on other hosts.
    pub listen: String,
}

/// Ticks between acknowledgements of recorded truth frames.
const ACK_EVERY: u64 = 32;
/// How long the supervisor waits for its children to exit after the end, before SIGKILL.
const EXIT_GRACE: Duration = Duration::from_secs(5);

/// How a run ended.
#[derive(Debug)]
pub struct RunEnd {
    /// Exit code for the process: 0 completed, 1 failed.
    pub code: i32,
    /// From the end of the last tick until every process was reaped, the record written and
    /// the run's shared memory removed, ms (`None` when the run never finished).
    pub teardown_ms: Option<f64>,
}

struct Ports {
    /// Owns every port below; dropped last.
    _node: Node<Ipc>,
    truth: Subscriber<Ipc, [RobotTruth], TruthHeader>,
    wake: Listener<Ipc>,
    events: Subscriber<Ipc, WorldEvent, ()>,
    control: Publisher<Ipc, Control, ()>,
    world_wake: Notifier<Ipc>,
    stats: Vec<Subscriber<Ipc, LatencyStats, ()>>,
    link_stats: Vec<Subscriber<Ipc, [LinkStat], LinkStatsHeader>>,
}

fn port_err<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("{what}: {e:?}")
}

impl Ports {
    fn open(run: &RunId, robots: usize) -> Result<Ports> {
        let cfg = services::config(run, None, robots);
        let node = NodeBuilder::new()
            .name(&services::supervisor_node_name(run))
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(port_err("cannot create the supervisor's iceoryx2 node"))?;
        let (truth_svc, truth_event) = services::open_truth(&node, run, robots)?;
        let truth = truth_svc
            .subscriber_builder()
            .create()
            .map_err(port_err("truth subscriber"))?;
        let wake = truth_event
            .listener_builder()
            .create()
            .map_err(port_err("truth listener"))?;
        let events = services::open_events(&node, run, robots)?
            .subscriber_builder()
            .create()
            .map_err(port_err("events subscriber"))?;
        let control = services::open_control(&node, run, robots)?
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(port_err("control publisher"))?;
        let world_wake = services::open_world_wake(&node, run, robots)?
            .notifier_builder()
            .create()
            .map_err(port_err("world wake notifier"))?;
        let mut stats = Vec::with_capacity(robots);
        let mut link_stats = Vec::with_capacity(robots);
        for i in 0..robots {
            let id = RobotId::new(i)?;
            stats.push(
                services::open_stats(&node, run, id, robots)?
                    .subscriber_builder()
                    .create()
                    .map_err(port_err("stats subscriber"))?,
            );
            link_stats.push(
                services::open_link_stats(&node, run, id, robots)?
                    .subscriber_builder()
                    .create()
                    .map_err(port_err("link stats subscriber"))?,
            );
        }
        Ok(Ports {
            _node: node,
            truth,
            wake,
            events,
            control,
            world_wake,
            stats,
            link_stats,
        })
    }

    fn send(&self, kind: u32, robot: u32, tick: u64, seq: u32) {
        let mut msg = Control::new(kind, robot, tick);
        msg.seq = seq;
        if let Err(e) = self.control.send_copy(msg) {
            tracing::warn!("cannot send control message {kind}: {e:?}");
        }
        let _ = self.world_wake.notify();
    }
}

/// A hold of the world the supervisor is working on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    /// The robot was killed; resume once the world has declared it dead.
    AwaitDead(u32),
    /// The robot was started again; resume once the world reports it back.
    AwaitRestarted(u32),
}

#[derive(Debug, Clone, Copy)]
struct Hold {
    seq: u32,
    tick: u64,
    stage: Stage,
}

/// Per-robot state of the supervisor.
#[derive(Debug, Clone, Default)]
struct RobotState {
    /// The fault whose kill is in flight, so that the death is attributed to it.
    killed_by: Option<usize>,
    /// Why the current process ended, once it has.
    exited: Option<String>,
    /// Whether that ending was clean (exit 0).
    clean_exit: bool,
    /// Index into the fault records of the death awaiting its restart.
    open_death: Option<usize>,
    /// Restarts so far.
    restarts: u32,
    /// Dead in the world's eyes.
    dead: bool,
    /// Realtime: wall instant of the injected kill, to measure the detection delay.
    killed_at: Option<Instant>,
    /// Realtime: wall instant of the death, to measure the restart delay.
    died_at: Option<Instant>,
}

/// Runs `scenario` (already checked) and writes its record into `opts.out`, `run.mcap`
/// included when `opts.record`.
pub fn run(scenario: &Scenario, opts: &RunOptions) -> Result<RunEnd> {
    let extra = RecordOptions {
        mcap: opts.record,
        live: None,
    };
    run_with(scenario, opts, &extra)
}

/// As [`run`], with the MCAP record and the live view as `extra` says.
pub fn run_with(scenario: &Scenario, opts: &RunOptions, extra: &RecordOptions) -> Result<RunEnd> {
    let scenario = scenario.resolved();
    let n = scenario.robots.count as usize;
    cleanup::remove_dead_runs_logged();
    let run_id = opts.run_id.clone().unwrap_or_else(RunId::generate);
    let prefix = services::prefix(&run_id, None);
    let lock = cleanup::RunLock::acquire(&prefix)
        .with_context(|| format!("run id {run_id} is in use by a live run"))?;

    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create the output folder {}", opts.out.display()))?;
    let out = opts.out.canonicalize()?;
    let scenario_path = out.join("scenario.toml");
    let text = toml::to_string(&scenario).context("cannot write the resolved scenario")?;
    std::fs::write(
        &scenario_path,
        format!("# The resolved scenario of run {run_id}: every key, defaults filled in.\n{text}"),
    )?;
    if !opts.quiet {
        eprintln!(
            "fleet: run {run_id}: {} ({} robots, {}, {}), record in {}",
            scenario.name,
            n,
            scenario.controller.kind.as_str(),
            scenario.mode.as_str(),
            out.display()
        );
    }

    let ports = Ports::open(&run_id, n)?;
    // Robots on other hosts: their agents' ports, and the tunnel that joins the hosts.
    let mut hosts = Vec::new();
    let mut host_of = vec![None; n];
    for (name, robots) in scenario.remote_hosts() {
        for &i in &robots {
            host_of[i as usize] = Some(hosts.len());
        }
        hosts.push(HostLink::open(&ports._node, &run_id, name, robots)?);
    }
    let tunnel = if hosts.is_empty() {
        None
    } else {
        let t = children::spawn(
            Role::Tunnel,
            &children::tunnel_bin(),
            &[
                "--run".into(),
                run_id.to_string(),
                "--robots".into(),
                n.to_string(),
                "--listen".into(),
                opts.listen.clone(),
            ],
        )
        .context("cannot start the tunnel to the other hosts (build it: cargo build --manifest-path tunnel/Cargo.toml)")?;
        for h in &hosts {
            let ids: Vec<String> = h.robots.iter().map(u32::to_string).collect();
            eprintln!(
                "fleet: robots {} run on host {}: there, start `fleet agent --connect {} --run {run_id} --host {}`",
                ids.join(","),
                h.name,
                opts.listen,
                h.name
            );
        }
        Some(t)
    };
    // The MCAP record and the live view: taps on the per-tick services, opened before anyone
    // starts, and a recorder thread (record/mod.rs).
    let feed = Feed::start(&scenario, &run_id, &out, extra, &text)?;
    let taps = match feed {
        Some(_) => Some(Taps::open(&ports._node, &run_id, n)?),
        None => None,
    };
    let recorder = if opts.record {
        Recorder::create(&out.join("trajectory.csv"), scenario.record_every)?
    } else {
        Recorder::discard()?
    };
    let honest: Vec<bool> = (0..n as u32).map(|i| !scenario.is_byzantine(i)).collect();
    let metrics = Metrics::new(MetricsSetup {
        source: scenario.field.source,
        goal_radius_m: scenario.goal.radius_m,
        consensus_eps_m: scenario.goal.consensus_eps_m,
        v_max: scenario.robots.v_max,
        honest,
    });
    let mut s = Session {
        records: initial_records(&scenario),
        actions: faults::process_actions(&scenario),
        next_action: 0,
        policy: Policy::new(&scenario.supervisor, n),
        scenario: &scenario,
        run_id: run_id.clone(),
        scenario_path: scenario_path.clone(),
        programs: opts.robot_programs.clone(),
        ports: &ports,
        metrics,
        tick_timing: (scenario.mode == Mode::Realtime).then(|| TickTiming::new(scenario.dt_s)),
        recorder,
        feed,
        taps,
        log: EventLog::default(),
        robots: vec![RobotState::default(); n],
        kids: Vec::new(),
        hosts,
        host_of,
        tunnel,
        remote_live: vec![false; n],
        scenario_text: text.clone(),
        world: None,
        hold: None,
        pending_restarts: Vec::new(),
        stats: vec![Vec::new(); n],
        links: vec![Vec::new(); n],
        failure: None,
        launched: Instant::now(),
        connected_at: None,
        heard_world: Instant::now(),
        waiting: None,
        finished_event: false,
        final_truth: false,
        last_ack: 0,
        ack_due: false,
        last_tick: 0,
        last_time_s: 0.0,
        rejected: vec![0; n],
        world_rejected: 0,
        alive: vec![true; n],
        progress: Progress::new(opts.quiet, scenario.duration_s),
    };
    if let Err(e) = s.spawn_all() {
        s.failure = Some(format!("the fleet could not start: {e:#}"));
    } else {
        s.supervise();
    }
    s.progress.clear();

    // Stop everyone: a clean end lets them exit on their own; a failure asks the world to
    // stop and then does not wait long.
    let grace = if s.failure.is_some() {
        ports.send(CONTROL_STOP, 0, 0, 0);
        for k in &s.kids {
            // A stopped process (a paused robot, a world stopped from outside) takes its
            // SIGTERM, or the world its stop frame, only once it runs again.
            k.signal(libc::SIGCONT);
            if k.role != Role::World {
                k.signal(libc::SIGTERM);
            }
        }
        Duration::from_secs(2)
    } else {
        EXIT_GRACE
    };
    children::stop_all(&mut s.kids, grace);
    s.end_hosts(grace);
    // Whatever arrived before the processes ended is still in the buffers.
    s.drain_truth();
    s.drain_taps();
    s.drain_stats();
    s.recorder.flush()?;
    let failure = s.failure.clone();
    s.finish_records();
    s.log.write(&out.join("events.jsonl"))?;
    if let Some(feed) = s.feed.take() {
        match feed.finish() {
            Ok(st) if st.beacons_lost > 0 => {
                tracing::warn!("run.mcap misses {} beacons", st.beacons_lost)
            }
            Ok(st) => tracing::info!("recorded {} ticks in {}", st.ticks, record::FILE_NAME),
            Err(e) => tracing::warn!("run.mcap: {e:#}"),
        }
    }

    let outcome = s.metrics.outcome();
    let mut lat = Latency::new();
    let mut cross = Latency::new();
    let mut cross_late_ticks = 0;
    let mut cross_unprobed = 0;
    for reports in &s.stats {
        for r in reports {
            lat.merge(&r.hist, r.max_ns);
            cross.merge(&r.cross_hist, r.cross_max_ns);
            cross_late_ticks += r.cross_late_ticks;
            cross_unprobed += r.cross_unprobed;
        }
    }
    let host_records: Vec<summary::HostRecord> = s
        .hosts
        .iter()
        .map(|h| {
            let (hist, max) = h.rtt();
            let mut l = Latency::new();
            l.merge(hist, max);
            summary::HostRecord {
                name: h.name.to_string(),
                robots: h.robots.clone(),
                lost: h.lost,
                link: l,
            }
        })
        .collect();
    let placement: Vec<Option<String>> = (0..n as u32)
        .map(|i| scenario.host_of(i).map(|h| h.to_string()))
        .collect();
    let completed = failure.is_none();
    let code = if completed { 0 } else { 1 };
    let wall = s.progress.wall_s();
    let restarts: Vec<u32> = s.robots.iter().map(|r| r.restarts).collect();
    let links = link_records(&s.links);
    let facts = RunFacts {
        scenario: &scenario,
        run_id: run_id.as_str(),
        completed,
        failure: failure.clone(),
        exit_code: code,
        wall_time_s: wall,
        startup_ms: s
            .connected_at
            .map(|t| t.duration_since(s.launched).as_secs_f64() * 1e3),
        faults: &s.records,
        restarts: &restarts,
        latency: &lat,
        tick_timing: s.tick_timing.as_ref(),
        links: &links,
        cross_latency: (!host_records.is_empty()).then_some(&cross),
        cross_late_ticks,
        cross_unprobed,
        hosts: &host_records,
        placement: &placement,
    };
    let doc = summary::build(&facts, &outcome);
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&doc)? + "\n",
    )?;
    let finished_at = s.progress.finished;
    drop(s);
    drop(ports);
    cleanup::remove_prefix(&prefix);
    drop(lock);
    let teardown_ms = finished_at.map(|t| t.elapsed().as_secs_f64() * 1e3);

    if !opts.quiet {
        match &failure {
            None => eprintln!(
                "fleet: done in {wall:.2} s wall: all_reached = {}, time_to_source_s = {}, collisions = {}",
                outcome.time_to_source_s.is_some(),
                outcome
                    .time_to_source_s
                    .map_or("null".to_owned(), |t| format!("{t}")),
                outcome.collisions + outcome.obstacle_collisions
            ),
            Some(f) => eprintln!("fleet: run failed: {f}"),
        }
    }
    Ok(RunEnd { code, teardown_ms })
}

/// One record per scheduled fault, filled in as the run goes.
fn initial_records(s: &Scenario) -> Vec<FaultRecord> {
    s.faults
        .iter()
        .map(|f| {
            let (robot, at_s) = match f {
                Fault::Kill(k) => (k.robot, k.at_s),
                Fault::Pause(p) => (Some(p.robot), p.at_s),
                Fault::Byzantine(b) => (Some(b.robot), b.from_s),
                Fault::Partition(p) => (None, p.from_s),
                Fault::Link(l) => (None, l.from_s),
            };
            let kind = match f {
                Fault::Kill(k) if k.process == ipc_types::scenario::Process::World => "kill_world",
                other => other.kind_str(),
            };
            let ends_s = match f {
                Fault::Pause(p) => Some(p.at_s + p.for_s),
                Fault::Partition(p) => p.to_s,
                Fault::Link(l) => l.to_s,
                Fault::Byzantine(b) => b.to_s,
                Fault::Kill(_) => None,
            };
            FaultRecord {
                kind: kind.to_owned(),
                robot,
                at_s: Some(at_s),
                ends_s,
                ..FaultRecord::default()
            }
        })
        .collect()
}

fn link_records(reports: &[Vec<(LinkStatsHeader, Vec<LinkStat>)>]) -> Vec<LinkRecord> {
    let mut out = Vec::new();
    for (to, incarnations) in reports.iter().enumerate() {
        let mut merged: Vec<LinkRecord> = Vec::new();
        for (_, stats) in incarnations {
            for l in stats {
                match merged.iter_mut().find(|m| m.from == l.from) {
                    Some(m) => m.add(l),
                    None => merged.push(LinkRecord::new(l.from, to as u32, l)),
                }
            }
        }
        merged.sort_by_key(|m| m.from);
        out.extend(merged);
    }
    out
}

struct Session<'a> {
    scenario: &'a Scenario,
    run_id: RunId,
    scenario_path: PathBuf,
    programs: Vec<(u32, PathBuf)>,
    ports: &'a Ports,
    metrics: Metrics,
    /// Realtime mode: per-tick deadline accounting and tick lateness.
    tick_timing: Option<TickTiming>,
    recorder: Recorder,
    /// The MCAP record and the live view, when on.
    feed: Option<Feed>,
    taps: Option<Taps>,
    log: EventLog,
    records: Vec<FaultRecord>,
    actions: Vec<Scheduled>,
    next_action: usize,
    policy: Policy,
    robots: Vec<RobotState>,
    /// Every process ever started (reaped ones included), so nothing is left unwaited.
    kids: Vec<ChildProc>,
    /// The other hosts of the run, and which host each robot runs on (`None`: here).
    hosts: Vec<HostLink>,
    host_of: Vec<Option<usize>>,
    /// The tunnel to the other hosts.
    tunnel: Option<ChildProc>,
    /// Per robot on another host: its agent runs a process of it.
    remote_live: Vec<bool>,
    /// The resolved scenario file's text (sent to the agents).
    scenario_text: String,
    world: Option<usize>,
    hold: Option<Hold>,
    /// Realtime restarts due: (wall instant, robot).
    pending_restarts: Vec<(Instant, u32)>,
    /// Latest latency report of each incarnation of each robot.
    stats: Vec<Vec<LatencyStats>>,
    /// Latest link statistics of each incarnation of each robot.
    links: Vec<Vec<(LinkStatsHeader, Vec<LinkStat>)>>,
    failure: Option<String>,
    launched: Instant,
    connected_at: Option<Instant>,
    /// When the world was last heard from (a truth frame or an event): a world silent for
    /// longer than [`Session::silence_limit`] is hung, and the run fails.
    heard_world: Instant,
    /// The world's latest [`EVENT_WAITING`] round while the fleet connects: how many robots it
    /// still waited for, and those it named (robot, `WAITING_*`).
    waiting: Option<(u64, Vec<(u32, u64)>)>,
    finished_event: bool,
    final_truth: bool,
    last_ack: u64,
    /// `last_ack` is still to be sent (after the taps are drained).
    ack_due: bool,
    last_tick: u64,
    last_time_s: f64,
    rejected: Vec<u64>,
    world_rejected: u64,
    alive: Vec<bool>,
    progress: Progress,
}

impl Session<'_> {
    fn realtime(&self) -> bool {
        self.scenario.mode == Mode::Realtime
    }

    fn wall_ms(&self) -> Option<f64> {
        self.realtime()
            .then(|| self.launched.elapsed().as_secs_f64() * 1e3)
    }

    fn event(
        &mut self,
        tick: u64,
        kind: &'static str,
        robot: Option<u32>,
        fault: Option<usize>,
        detail: Option<serde_json::Value>,
    ) {
        let wall_ms = self.wall_ms();
        let e = Event {
            tick,
            t: tick as f64 * self.scenario.dt_s,
            kind,
            robot,
            fault,
            detail,
            wall_ms,
        };
        if let Some(f) = &mut self.feed {
            f.event(&e);
        }
        self.log.push(e);
    }

    fn spawn_all(&mut self) -> Result<()> {
        let scen = self.scenario_path.display().to_string();
        let world = children::spawn(
            Role::World,
            &children::bin_dir().join("fleet-world"),
            &[
                "--run".into(),
                self.run_id.to_string(),
                "--scenario".into(),
                scen,
            ],
        )?;
        self.world = Some(self.kids.len());
        self.kids.push(world);
        for i in 0..self.robots.len() as u32 {
            self.spawn_robot(i, 0)?;
        }
        Ok(())
    }

    fn spawn_robot(&mut self, i: u32, incarnation: u32) -> Result<()> {
        if let Some(h) = self.host_of[i as usize] {
            let host = &mut self.hosts[h];
            if host.lost {
                anyhow::bail!("host {} is lost; its robots stay dead", host.name);
            }
            host.spawn(i, incarnation);
            self.remote_live[i as usize] = true;
            let r = &mut self.robots[i as usize];
            r.exited = None;
            r.clean_exit = false;
            return Ok(());
        }
        let program = self
            .programs
            .iter()
            .find(|(id, _)| *id == i)
            .map(|(_, p)| p.clone())
            .unwrap_or_else(|| children::bin_dir().join("fleet-robot"));
        let args = children::robot_args(&self.run_id, i, &self.scenario_path, incarnation);
        let child = children::spawn(Role::Robot(i), &program, &args)?;
        let r = &mut self.robots[i as usize];
        r.exited = None;
        r.clean_exit = false;
        self.kids.push(child);
        Ok(())
    }

    /// Whether robot `i` has a process (here or on its host).
    fn robot_live(&self, i: u32) -> bool {
        match self.host_of[i as usize] {
            Some(_) => self.remote_live[i as usize],
            None => self.robot_proc(i).is_some(),
        }
    }

    /// Sends `signal` to robot `i`'s process, here or through its host's agent; whether there
    /// was one.
    fn signal_robot(&mut self, i: u32, signal: libc::c_int) -> bool {
        match self.host_of[i as usize] {
            Some(h) => {
                if !self.remote_live[i as usize] {
                    return false;
                }
                self.hosts[h].signal(i, signal);
                true
            }
            None => match self.robot_proc(i) {
                Some(p) => {
                    p.signal(signal);
                    true
                }
                None => false,
            },
        }
    }

    /// What the agents said: robots that exited there, hosts lost.
    fn tend_hosts(&mut self) {
        if self.hosts.is_empty() {
            return;
        }
        let silence = Duration::from_secs_f64(
            (self.scenario.supervisor.lockstep_timeout_s / 2.0).clamp(0.5, 5.0),
        );
        let mut news = Vec::new();
        for h in 0..self.hosts.len() {
            news.clear();
            self.hosts[h].tend(&self.scenario_text, silence, &mut news);
            for n in news.drain(..) {
                match n {
                    News::Exited {
                        robot,
                        success,
                        how,
                    } => {
                        if (robot as usize) < self.robots.len()
                            && self.host_of[robot as usize] == Some(h)
                        {
                            self.remote_live[robot as usize] = false;
                            self.on_robot_exit(robot, success, how);
                        }
                    }
                    News::SpawnFailed { robot } => {
                        if (robot as usize) < self.robots.len() {
                            self.remote_live[robot as usize] = false;
                            self.on_robot_exit(robot, false, "could not be started".into());
                        }
                    }
                    News::Lost => self.host_lost(h),
                }
            }
        }
        if let Some(t) = &mut self.tunnel {
            if let Some(status) = t.poll_exit() {
                if !self.finished_event {
                    self.failure.get_or_insert(format!(
                        "the tunnel to the other hosts {}",
                        children::describe(status)
                    ));
                }
            }
        }
    }

    /// Host `h`'s agent fell silent: its robots are dead and stay dead.
    fn host_lost(&mut self, h: usize) {
        let name = self.hosts[h].name.to_string();
        tracing::warn!("host {name}: its agent is silent; its robots are dead");
        self.event(
            self.last_tick,
            "host_lost",
            None,
            None,
            Some(json!({"host": name})),
        );
        for i in self.hosts[h].robots.clone() {
            if self.remote_live[i as usize] {
                self.remote_live[i as usize] = false;
                self.on_robot_exit(i, false, format!("lost with host {name}"));
            }
            if let Some(hold) = self.hold {
                if hold.stage == Stage::AwaitRestarted(i) {
                    self.hold = None;
                    self.ports.send(CONTROL_RESUME, 0, hold.tick, hold.seq);
                    self.after_death(i, hold.tick, Ending::Failure, "restart_failed");
                }
            }
        }
    }

    /// The end: tells every agent, waits (up to `grace`) for their goodbyes, stops the tunnel.
    fn end_hosts(&mut self, grace: Duration) {
        for h in &mut self.hosts {
            if !h.lost {
                h.end();
            }
        }
        let deadline = Instant::now() + grace;
        let mut news = Vec::new();
        while Instant::now() < deadline && self.hosts.iter().any(|h| !h.lost && !h.bye) {
            services::wait_for_notification(&self.ports.wake, Duration::from_millis(10));
            for h in &mut self.hosts {
                h.tend(&self.scenario_text, grace, &mut news);
            }
        }
        if let Some(mut t) = self.tunnel.take() {
            t.signal(libc::SIGTERM);
            children::stop_all(std::slice::from_mut(&mut t), Duration::from_secs(2));
        }
    }

    /// The live process of robot `i`, if any.
    fn robot_proc(&self, i: u32) -> Option<&ChildProc> {
        self.kids
            .iter()
            .rev()
            .find(|k| k.role == Role::Robot(i) && !k.exited())
    }

    fn world_proc(&self) -> Option<&ChildProc> {
        self.world.map(|w| &self.kids[w])
    }

    /// The supervision loop: until the run finishes or fails.
    fn supervise(&mut self) {
        let n = self.robots.len() as u64;
        // Generous: starting hundreds of processes on two cores takes a while (256 robots in
        // `range` took more than 81 s to connect on a loaded 2-vCPU machine, docs/benchmarks.md).
        // Robots on other hosts connect through the tunnel, whose discovery is slower again: a
        // two-host paper-7 that connects in 0.5–1.6 s alone did not within 33 s while the
        // whole test suite ran on two cores.
        let remote = if self.hosts.is_empty() { 0 } else { 60 };
        let connect_timeout = Duration::from_secs(30 + remote) + Duration::from_millis(500 * n);
        let mut last_resend = Instant::now();
        loop {
            services::wait_for_notification(&self.ports.wake, Duration::from_millis(10));
            if lifecycle::termination_requested() {
                self.failure = Some("interrupted (SIGINT or SIGTERM to the supervisor)".into());
                return;
            }
            self.drain_events();
            self.drain_truth();
            self.drain_taps();
            self.drain_stats();
            self.reap();
            self.tend_hosts();
            if self.realtime() {
                self.realtime_faults();
            }
            if self.failure.is_some() {
                return;
            }
            if self.connected_at.is_none() && self.launched.elapsed() > connect_timeout {
                self.failure = Some(format!(
                    "the fleet could not start: not every process connected within {} s ({})",
                    connect_timeout.as_secs(),
                    self.who_is_missing()
                ));
                return;
            }
            if self.connected_at.is_some() && self.heard_world.elapsed() > self.silence_limit() {
                self.failure = Some(self.hung_world());
                return;
            }
            // The world may not have been listening yet when a robot died (a robot that
            // crashes at start can beat the world to its ports): say it again until the world
            // has seen it. The world takes each report at most once.
            if last_resend.elapsed() > Duration::from_millis(200) {
                last_resend = Instant::now();
                for i in 0..self.robots.len() as u32 {
                    let r = &self.robots[i as usize];
                    if r.exited.is_some() && !r.dead && !self.robot_live(i) {
                        self.ports.send(CONTROL_ROBOT_DIED, i, 0, 0);
                    }
                }
            }
            self.progress.show(self.last_time_s);
            if self.finished_event && self.final_truth {
                self.progress.finish();
                return;
            }
        }
    }

    /// How long a connected world may go without a truth frame or an event before the run
    /// counts as hung. In lockstep the longest silence nobody planned is one lockstep timeout
    /// (a robot that does not answer a tick), so three of them, and never less than 5 s, so
    /// that a loaded machine's scheduling is not taken for a hang.
    fn silence_limit(&self) -> Duration {
        Duration::from_secs_f64((3.0 * self.scenario.supervisor.lockstep_timeout_s).max(5.0))
    }

    /// The failure of a run whose world went silent.
    fn hung_world(&self) -> String {
        let held = match self.hold.map(|h| h.stage) {
            Some(Stage::AwaitDead(i)) => format!(", holding the clock for robot {i}'s death"),
            Some(Stage::AwaitRestarted(i)) => {
                format!(", holding the clock for robot {i}'s restart")
            }
            None => String::new(),
        };
        let truth = if self.metrics.ticks_seen() == 0 {
            "no truth frame at all".to_string()
        } else {
            format!("the last truth frame was of tick {}", self.last_tick)
        };
        let alive = if self.world_proc().is_some_and(|w| !w.exited()) {
            "its process is still running"
        } else {
            "its process is gone"
        };
        format!(
            "the world is hung: nothing from it for {:.1} s ({truth}{held}; {alive}); the limit \
             is 3 × supervisor.lockstep_timeout_s, at least 5 s",
            self.heard_world.elapsed().as_secs_f64()
        )
    }

    /// Children that exited since the last look.
    fn reap(&mut self) {
        for idx in 0..self.kids.len() {
            let Some(status) = self.kids[idx].poll_exit() else {
                continue;
            };
            let how = children::describe(status);
            if self.kids[idx].role == Role::World && !(self.finished_event && self.final_truth) {
                // The world publishes its last truth frame and its `finished` event and then
                // exits: both may have come after this loop's drain, so read them before
                // calling the exit a failure (one run in about 3,000 of a results pass did).
                self.drain_events();
                self.drain_truth();
            }
            match self.kids[idx].role {
                Role::World if !(self.finished_event && self.final_truth) => {
                    let injected = self
                        .records
                        .iter()
                        .any(|r| r.kind == "kill_world" && r.detected_at_s.is_some());
                    self.failure = Some(if injected {
                        format!("the world was killed by an injected fault ({how})")
                    } else {
                        format!("the world process {how}")
                    });
                }
                Role::World | Role::Run(_) | Role::Tunnel | Role::Agent => {}
                Role::Robot(i) => self.on_robot_exit(i, status.success(), how),
            }
        }
    }

    /// Robot `i`'s process ended (here, or on its host as its agent reports).
    fn on_robot_exit(&mut self, i: u32, success: bool, how: String) {
        if self.finished_event {
            return;
        }
        let remote = self.host_of[i as usize].is_some();
        let r = &mut self.robots[i as usize];
        r.exited = Some(how.clone());
        r.clean_exit = success;
        // A robot exits 0 when the world told it to stop: at the end of the run, which this
        // loop may not have heard of yet. Should a robot program exit 0 mid-run, the world
        // finds its node gone within a fraction of a second (on this host; on another, the
        // lockstep timeout or the realtime silence finds it).
        if success && !remote {
            return;
        }
        if r.killed_by.is_none() && !success {
            tracing::warn!("robot {i} {how}");
        }
        if success {
            return;
        }
        self.ports.send(CONTROL_ROBOT_DIED, i, 0, 0);
        // A restarted process that dies before it connected leaves the world nothing to see:
        // count it as a failed restart and let the policy decide.
        if let Some(h) = self.hold {
            if h.stage == Stage::AwaitRestarted(i) {
                self.hold = None;
                self.ports.send(CONTROL_RESUME, 0, h.tick, h.seq);
                self.after_death(i, h.tick, Ending::Failure, "restart_failed");
            }
        }
    }

    fn drain_events(&mut self) {
        loop {
            let ev = match self.ports.events.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!("events: {e:?}");
                    return;
                }
            };
            if ev.validate().is_err() {
                tracing::warn!("rejected a malformed world event");
                continue;
            }
            self.heard_world = Instant::now();
            self.on_event(&ev);
        }
    }

    fn on_event(&mut self, ev: &WorldEvent) {
        let i = ev.robot;
        match ev.kind {
            EVENT_CONNECTED => {
                self.connected_at = Some(Instant::now());
                self.progress.start();
                self.event(0, "started", None, None, None);
                self.ports.send(CONTROL_START, 0, 0, 0);
            }
            EVENT_HOLD => self.on_hold(ev),
            EVENT_ROBOT_DEAD if (i as usize) < self.robots.len() => {
                let why = match ev.detail {
                    DEATH_EXITED => "exited",
                    DEATH_TIMEOUT => "timeout",
                    DEATH_NODE_DEAD => "node_dead",
                    _ => "unknown",
                };
                let r = &mut self.robots[i as usize];
                r.dead = true;
                r.died_at = Some(Instant::now());
                let injected = r.killed_by.take();
                let detection_ms = r.killed_at.take().map(|t| t.elapsed().as_secs_f64() * 1e3);
                // A robot the world gave up on whose process still lives is hung: kill it, so
                // that it stays where it stopped, as the world already assumes.
                if ev.detail != DEATH_EXITED {
                    self.signal_robot(i, libc::SIGKILL);
                }
                let rec = match injected {
                    Some(f) => {
                        self.records[f].detected_at_s = Some(ev.sim_time_s);
                        self.records[f].detection_delay_ms = detection_ms;
                        f
                    }
                    None => {
                        let detail = self.robots[i as usize].exited.clone();
                        self.records.push(FaultRecord {
                            kind: if ev.detail == DEATH_EXITED {
                                "crash"
                            } else {
                                "hang"
                            }
                            .into(),
                            robot: Some(i),
                            detected_at_s: Some(ev.sim_time_s),
                            detail,
                            ..FaultRecord::default()
                        });
                        self.records.len() - 1
                    }
                };
                self.event(ev.tick, "dead", Some(i), injected, Some(json!(why)));
                let clean = self.robots[i as usize].clean_exit && injected.is_none();
                let planned = match self.scenario.faults.get(rec) {
                    Some(Fault::Kill(k)) if injected.is_some() => k.restart_after_s,
                    _ => None,
                };
                self.robots[i as usize].open_death = Some(rec);
                let ending = if clean {
                    Ending::Clean
                } else {
                    Ending::Failure
                };
                self.decide_restart(i, ev.tick, ev.sim_time_s, ending, planned);
                if let Some(h) = self.hold {
                    if h.stage == Stage::AwaitDead(i) {
                        self.hold = None;
                        self.ports.send(CONTROL_RESUME, 0, h.tick, h.seq);
                    }
                }
            }
            EVENT_ROBOT_RESTARTED if (i as usize) < self.robots.len() => {
                let r = &mut self.robots[i as usize];
                r.dead = false;
                r.restarts += 1;
                let delay_ms = r.died_at.take().map(|t| t.elapsed().as_secs_f64() * 1e3);
                if let Some(rec) = r.open_death.take() {
                    self.records[rec].restarted_at_s = Some(ev.sim_time_s);
                    self.records[rec].restart_delay_ms = delay_ms;
                }
                self.event(ev.tick, "restarted", Some(i), None, None);
                if let Some(h) = self.hold {
                    if h.stage == Stage::AwaitRestarted(i) {
                        self.hold = None;
                        self.ports.send(CONTROL_RESUME, 0, h.tick, h.seq);
                    }
                }
            }
            EVENT_PAUSED | EVENT_CONTINUED => {
                let kind = if ev.kind == EVENT_PAUSED {
                    "paused"
                } else {
                    "continued"
                };
                for (f, fault) in self.scenario.faults.iter().enumerate() {
                    if let Fault::Pause(p) = fault {
                        let due = faults::tick_of(
                            if ev.kind == EVENT_PAUSED {
                                p.at_s
                            } else {
                                p.at_s + p.for_s
                            },
                            self.scenario.dt_s,
                        );
                        if p.robot == i && (due == ev.tick || self.realtime()) {
                            let r = &mut self.records[f];
                            if ev.kind == EVENT_PAUSED {
                                r.detected_at_s.get_or_insert(ev.sim_time_s);
                            } else {
                                r.resumed_at_s.get_or_insert(ev.sim_time_s);
                            }
                        }
                    }
                }
                self.event(ev.tick, kind, Some(i), None, None);
            }
            EVENT_PARTITION => {
                let kind = if ev.robot == 1 { "partition" } else { "heal" };
                for (f, fault) in self.scenario.faults.iter().enumerate() {
                    if let Fault::Partition(p) = fault {
                        let from = faults::tick_of(p.from_s, self.scenario.dt_s);
                        if ev.robot == 1 && from == ev.tick {
                            self.records[f].detected_at_s = Some(ev.sim_time_s);
                        }
                    }
                }
                self.event(ev.tick, kind, None, None, None);
            }
            EVENT_FINISHED => self.finished_event = true,
            EVENT_WAITING if ev.detail & 0xff == WAITING_ROUND => {
                self.waiting = Some((ev.detail >> 8, Vec::new()));
            }
            EVENT_WAITING => {
                if let Some((_, named)) = &mut self.waiting {
                    named.push((i, ev.detail));
                }
            }
            _ => {}
        }
    }

    /// Whom the world still waited for while the fleet connected, from its latest
    /// [`EVENT_WAITING`] round, for the failure that it did not.
    fn who_is_missing(&self) -> String {
        let Some((missing, named)) = &self.waiting else {
            return "the world never said whom it waits for: it did not start, or its events \
                    did not reach the supervisor"
                .to_owned();
        };
        // "robot 3" or "robots 3, 5", of those named for `why`.
        let list = |hello: bool| {
            let ids: Vec<String> = named
                .iter()
                .filter(|(_, why)| (*why == WAITING_HELLO) == hello)
                .map(|(i, _)| i.to_string())
                .collect();
            let s = if ids.len() == 1 { "" } else { "s" };
            (!ids.is_empty()).then(|| format!("robot{s} {}", ids.join(", ")))
        };
        let mut parts = Vec::new();
        if let Some(ids) = list(true) {
            parts.push(format!("no hello from {ids}"));
        }
        if let Some(ids) = list(false) {
            parts.push(format!("{ids} said hello but never became ready"));
        }
        if (named.len() as u64) < *missing {
            parts.push(format!("{} more not named", *missing - named.len() as u64));
        }
        if parts.is_empty() {
            return "the world's last report named no robot it waited for".to_owned();
        }
        let s = if *missing == 1 { "" } else { "s" };
        format!(
            "the world was still waiting for {missing} robot{s}: {}",
            parts.join("; ")
        )
    }

    /// Lockstep: the world holds its clock for a process fault.
    fn on_hold(&mut self, ev: &WorldEvent) {
        let kind = ev.detail & 0xff;
        let fault = (ev.detail >> 8) as usize;
        let fault = (fault as u64 != HOLD_NO_FAULT).then_some(fault);
        let (seq, tick, i) = (ev.seq, ev.tick, ev.robot);
        let resume = |s: &Self| s.ports.send(CONTROL_RESUME, 0, tick, seq);
        match kind {
            HOLD_KILL => {
                if let Some(f) = fault {
                    self.records[f].robot = Some(i);
                }
                self.event(tick, "kill", Some(i), fault, None);
                if self.kill_robot(i, fault) {
                    self.hold = Some(Hold {
                        seq,
                        tick,
                        stage: Stage::AwaitDead(i),
                    });
                } else {
                    resume(self);
                }
            }
            HOLD_KILL_WORLD => {
                self.event(tick, "kill_world", None, fault, None);
                if let Some(f) = fault {
                    self.records[f].detected_at_s = Some(ev.sim_time_s);
                }
                if let Some(w) = self.world_proc() {
                    w.signal(libc::SIGKILL);
                }
            }
            HOLD_PAUSE => {
                self.event(tick, "pause", Some(i), fault, None);
                if self.signal_robot(i, libc::SIGSTOP) {
                    self.ports.send(CONTROL_PAUSED, i, tick, 0);
                }
                resume(self);
            }
            HOLD_CONTINUE => {
                self.event(tick, "continue", Some(i), fault, None);
                if self.signal_robot(i, libc::SIGCONT) {
                    self.ports.send(CONTROL_CONTINUED, i, tick, 0);
                }
                resume(self);
            }
            HOLD_RESTART => {
                self.event(tick, "restart", Some(i), None, None);
                let inc = self.robots[i as usize].restarts + 1;
                match self.spawn_robot(i, inc) {
                    Ok(()) => {
                        self.hold = Some(Hold {
                            seq,
                            tick,
                            stage: Stage::AwaitRestarted(i),
                        })
                    }
                    Err(e) => {
                        tracing::warn!("cannot restart robot {i}: {e:#}");
                        resume(self);
                    }
                }
            }
            // HOLD_DEATH: the death's event came first and the policy has decided (any
            // restart is already asked for), so the world may go on.
            _ => resume(self),
        }
    }

    /// SIGKILLs robot `i`'s process and reaps it; tells the world. Returns whether there was
    /// a process to kill.
    fn kill_robot(&mut self, i: u32, fault: Option<usize>) -> bool {
        if self.host_of[i as usize].is_some() {
            if self.robots[i as usize].dead || !self.remote_live[i as usize] {
                return false;
            }
            let r = &mut self.robots[i as usize];
            r.killed_by = fault;
            r.killed_at = Some(Instant::now());
            self.signal_robot(i, libc::SIGKILL);
            self.ports.send(CONTROL_ROBOT_DIED, i, 0, 0);
            return true;
        }
        let Some(idx) = self
            .kids
            .iter()
            .rposition(|k| k.role == Role::Robot(i) && !k.exited())
        else {
            return false;
        };
        let r = &mut self.robots[i as usize];
        if r.dead {
            return false;
        }
        r.killed_by = fault;
        r.killed_at = Some(Instant::now());
        let k = &mut self.kids[idx];
        k.signal(libc::SIGKILL);
        if let Some(status) = k.wait() {
            let r = &mut self.robots[i as usize];
            r.exited = Some(children::describe(status));
            r.clean_exit = false;
        }
        self.ports.send(CONTROL_ROBOT_DIED, i, 0, 0);
        true
    }

    /// The restart policy on robot `i`'s death at `tick`.
    fn decide_restart(
        &mut self,
        i: u32,
        tick: u64,
        t_s: f64,
        ending: Ending,
        planned: Option<f64>,
    ) {
        if self.finished_event {
            return;
        }
        let lost_host = self.host_of[i as usize].filter(|&h| self.hosts[h].lost);
        let decision = self.policy.decide(i, t_s, ending, planned);
        let decision = match (decision, lost_host) {
            (Decision::Restart { .. }, Some(h)) => {
                let name = self.hosts[h].name.to_string();
                self.event(
                    tick,
                    "gave_up",
                    Some(i),
                    None,
                    Some(json!(format!("host {name} is lost"))),
                );
                Decision::Stay
            }
            (d, _) => d,
        };
        match decision {
            Decision::Required => {
                self.failure = Some(format!("required robot {i} died"));
            }
            Decision::Stay => {}
            Decision::GaveUp => {
                self.event(
                    tick,
                    "gave_up",
                    Some(i),
                    None,
                    Some(json!("max_restarts within restart_window_s")),
                );
            }
            Decision::Restart { delay_s } => {
                let at = tick + faults::tick_of(delay_s, self.scenario.dt_s);
                self.event(
                    tick,
                    "restart_scheduled",
                    Some(i),
                    None,
                    Some(json!({"at_tick": at})),
                );
                if self.realtime() {
                    self.pending_restarts
                        .push((Instant::now() + Duration::from_secs_f64(delay_s), i));
                } else {
                    self.ports.send(CONTROL_RESTART_AT, i, at, 0);
                }
            }
        }
    }

    fn after_death(&mut self, i: u32, tick: u64, ending: Ending, why: &'static str) {
        self.event(tick, "dead", Some(i), None, Some(json!(why)));
        let t = tick as f64 * self.scenario.dt_s;
        self.decide_restart(i, tick, t, ending, None);
    }

    /// Realtime: faults act when the truth stream reaches their tick; restarts when due.
    fn realtime_faults(&mut self) {
        if self.connected_at.is_none() || self.finished_event {
            return;
        }
        while let Some(a) = self.actions.get(self.next_action).copied() {
            if a.tick > self.last_tick {
                break;
            }
            self.next_action += 1;
            let tick = self.last_tick;
            match a.action {
                Action::Kill { robot } => {
                    let alive: Vec<u32> = (0..self.robots.len() as u32)
                        .filter(|&i| self.alive[i as usize] && !self.robots[i as usize].dead)
                        .collect();
                    let Some(v) =
                        robot.or_else(|| faults::random_victim(self.scenario.seed, a.tick, &alive))
                    else {
                        continue;
                    };
                    self.records[a.fault].robot = Some(v);
                    self.event(tick, "kill", Some(v), Some(a.fault), None);
                    self.kill_robot(v, Some(a.fault));
                }
                Action::KillWorld => {
                    self.event(tick, "kill_world", None, Some(a.fault), None);
                    self.records[a.fault].detected_at_s = Some(self.last_time_s);
                    if let Some(w) = self.world_proc() {
                        w.signal(libc::SIGKILL);
                    }
                }
                Action::Pause { robot } => {
                    self.event(tick, "pause", Some(robot), Some(a.fault), None);
                    if self.signal_robot(robot, libc::SIGSTOP) {
                        self.ports.send(CONTROL_PAUSED, robot, tick, 0);
                    }
                }
                Action::Continue { robot } => {
                    self.event(tick, "continue", Some(robot), Some(a.fault), None);
                    if self.signal_robot(robot, libc::SIGCONT) {
                        self.ports.send(CONTROL_CONTINUED, robot, tick, 0);
                    }
                }
            }
        }
        let now = Instant::now();
        let due: Vec<u32> = self
            .pending_restarts
            .iter()
            .filter(|(t, _)| *t <= now)
            .map(|(_, i)| *i)
            .collect();
        self.pending_restarts.retain(|(t, _)| *t > now);
        for i in due {
            let tick = self.last_tick;
            self.event(tick, "restart", Some(i), None, None);
            let inc = self.robots[i as usize].restarts + 1;
            if let Err(e) = self.spawn_robot(i, inc) {
                tracing::warn!("cannot restart robot {i}: {e:#}");
            }
        }
    }

    fn drain_truth(&mut self) {
        loop {
            let sample = match self.ports.truth.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("truth: {e:?}");
                    break;
                }
            };
            let h = *sample.user_header();
            let robots = sample.payload();
            if h.validate(robots.len()).is_err() || robots.len() != self.robots.len() {
                tracing::warn!("rejected a malformed truth frame");
                continue;
            }
            self.heard_world = Instant::now();
            self.metrics.observe(&h, robots);
            if let Some(t) = &mut self.tick_timing {
                t.observe(h.tick, h.stamp_ns, h.deadline_misses);
            }
            if let Some(f) = &mut self.feed {
                f.truth(&h, robots);
            }
            if let Err(e) = self.recorder.record(&h, robots) {
                self.failure
                    .get_or_insert(format!("cannot write trajectory.csv: {e}"));
            }
            for (i, r) in robots.iter().enumerate() {
                self.alive[i] = r.flags & TRUTH_ALIVE != 0;
                if r.rejected > self.rejected[i] {
                    let delta = r.rejected - self.rejected[i];
                    self.event(
                        h.tick,
                        "rejected",
                        Some(i as u32),
                        None,
                        Some(json!({"count": delta})),
                    );
                }
                // A restarted robot counts from zero again.
                self.rejected[i] = r.rejected;
            }
            if h.world_rejected > self.world_rejected {
                let delta = h.world_rejected - self.world_rejected;
                self.event(
                    h.tick,
                    "rejected",
                    None,
                    None,
                    Some(json!({"by": "world", "count": delta})),
                );
                self.world_rejected = h.world_rejected;
            }
            self.scheduled_windows(h.tick);
            self.last_tick = h.tick;
            self.last_time_s = h.sim_time_s;
            let last = h.flags & TRUTH_FINAL != 0;
            if last {
                self.final_truth = true;
            }
            if last || h.tick >= self.last_ack + ACK_EVERY {
                self.last_ack = h.tick;
                self.ack_due = true;
            }
        }
        // With the recorder's taps, the acknowledgement waits until they are drained too
        // (`drain_taps`), so that the world never runs further ahead of them than the window.
        if self.taps.is_none() {
            self.send_ack();
        }
    }

    fn send_ack(&mut self) {
        if std::mem::take(&mut self.ack_due) {
            self.ports.send(CONTROL_ACK, 0, self.last_ack, 0);
        }
    }

    /// Events for link faults and lies, which act in the robots without the world's help.
    fn scheduled_windows(&mut self, tick: u64) {
        let dt = self.scenario.dt_s;
        let end = self.scenario.duration_s;
        let mut due = Vec::new();
        for (f, fault) in self.scenario.faults.iter().enumerate() {
            let (from, to, start, stop, robot) = match fault {
                Fault::Link(l) => (l.from_s, l.to_s, "link_fault", "link_heal", None),
                Fault::Byzantine(b) => (b.from_s, b.to_s, "lie_start", "lie_end", Some(b.robot)),
                _ => continue,
            };
            if faults::tick_of(from, dt) == tick {
                due.push((start, robot, f));
            }
            let to = to.unwrap_or(end);
            if to < end && faults::tick_of(to, dt) == tick {
                due.push((stop, robot, f));
            }
        }
        for (kind, robot, f) in due {
            if kind == "link_fault" || kind == "lie_start" {
                self.records[f]
                    .detected_at_s
                    .get_or_insert(tick as f64 * dt);
            }
            self.event(tick, kind, robot, Some(f), None);
        }
    }

    /// The recorder's taps, right after the truth stream (so that their backlog stays within
    /// the lockstep window).
    fn drain_taps(&mut self) {
        if let (Some(t), Some(f)) = (&mut self.taps, &mut self.feed) {
            t.drain(f);
        }
        self.send_ack();
    }

    fn drain_stats(&mut self) {
        for i in 0..self.robots.len() {
            while let Ok(Some(s)) = self.ports.stats[i].receive() {
                if s.payload().validate(i as u32).is_ok() {
                    let r = *s.payload();
                    // One report per incarnation: a restarted robot counts from zero again.
                    match self.stats[i].last_mut() {
                        Some(last) if r.received >= last.received && r.tick >= last.tick => {
                            *last = r
                        }
                        _ => self.stats[i].push(r),
                    }
                }
            }
            while let Ok(Some(s)) = self.ports.link_stats[i].receive() {
                let h = *s.user_header();
                if h.validate(i as u32, s.payload().len()).is_err() {
                    continue;
                }
                let stats = s.payload().to_vec();
                match self.links[i]
                    .iter_mut()
                    .find(|(x, _)| x.incarnation == h.incarnation)
                {
                    Some(slot) => *slot = (h, stats),
                    None => self.links[i].push((h, stats)),
                }
            }
        }
    }

    /// Re-convergence after every fault, from the consensus metric (SPEC §8).
    fn finish_records(&mut self) {
        let (since, holds) = self.metrics.consensus_state();
        for r in &mut self.records {
            let settled = [r.at_s, r.restarted_at_s, r.resumed_at_s, r.ends_s]
                .into_iter()
                .flatten()
                .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.max(t))));
            r.reconverged_at_s = match (holds, since, settled) {
                (true, Some(s), Some(t)) if r.at_s.is_some() && t <= self.last_time_s => {
                    Some(s.max(t))
                }
                _ => None,
            };
        }
    }
}

/// The progress line on a terminal, and the run's wall clock.
struct Progress {
    enabled: bool,
    duration_s: f64,
    started: Option<Instant>,
    finished: Option<Instant>,
    last_draw: Option<Instant>,
}

impl Progress {
    fn new(quiet: bool, duration_s: f64) -> Self {
        Self {
            enabled: !quiet && std::io::stderr().is_terminal(),
            duration_s,
            started: None,
            finished: None,
            last_draw: None,
        }
    }

    fn start(&mut self) {
        self.started = Some(Instant::now());
    }

    fn finish(&mut self) {
        self.finished = Some(Instant::now());
    }

    /// Wall seconds from start to finish (or to now).
    fn wall_s(&self) -> f64 {
        match (self.started, self.finished) {
            (Some(a), Some(b)) => b.duration_since(a).as_secs_f64(),
            (Some(a), None) => a.elapsed().as_secs_f64(),
            _ => 0.0,
        }
    }

    fn show(&mut self, t: f64) {
        if !self.enabled
            || self
                .last_draw
                .is_some_and(|d| d.elapsed() < Duration::from_millis(100))
        {
            return;
        }
        self.last_draw = Some(Instant::now());
        let frac = (t / self.duration_s).clamp(0.0, 1.0);
        let width = 30;
        let full = (frac * width as f64).round() as usize;
        let wall = self.wall_s().max(1e-9);
        let _ = write!(
            std::io::stderr(),
            "\r  [{}{}] t = {:6.2} / {:.2} s  {:5.1}x real time ",
            "#".repeat(full),
            ".".repeat(width - full),
            t,
            self.duration_s,
            t / wall
        );
    }

    fn clear(&mut self) {
        if self.enabled && self.last_draw.is_some() {
            let _ = write!(std::io::stderr(), "\r{}\r", " ".repeat(72));
        }
    }
}

/// Default output folder of a run: `runs/<scenario>-seed<seed>-<unix seconds>`.
pub fn default_out(scenario: &Scenario) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    Path::new("runs").join(format!("{}-seed{}-{secs}", scenario.name, scenario.seed))
}
