//! `run.mcap`: the run in MCAP, the format Foxglove and ROS 2 tools read, written with the
//! Foxglove SDK beside `trajectory.csv`; and the same channels served while the run goes
//! (`fleet run --live`, see `live.rs`).
//!
//! The supervisor's loop stays cheap: it copies what it drains — every truth frame, and the
//! sense frames, commands, beacons and link tables it taps ([`Taps`]) — into a bounded queue,
//! reusing buffers, and a recorder thread builds the messages, encodes and writes them. When
//! the queue is full the supervisor waits for the thread; in lockstep that holds the world's
//! clock through the truth acknowledgements instead of dropping anything. The taps are
//! subscribers as deep as the lockstep window (`services::RECORDER_QOS`), drained right after
//! the truth stream, so they lose nothing either.
//!
//! Channels (JSON ones carry a JSON schema named `fleet.*`):
//!
//! | topic                  | schema                | what                                              |
//! |------------------------|-----------------------|---------------------------------------------------|
//! | `/scene`               | `foxglove.SceneUpdate`| robots (body, heading, safety disc), estimates, source, goal, obstacles |
//! | `/robot/<i>/pose`      | `foxglove.PoseInFrame`| true pose, frame `world`                          |
//! | `/robot/<i>/state`     | `fleet.RobotState`    | the `trajectory.csv` row, plus distance to source |
//! | `/robot/<i>/beacon`    | `fleet.Beacon`        | every beacon robot i published                    |
//! | `/robot/<i>/cmd`       | `fleet.Command`       | every command robot i sent                        |
//! | `/robot/<i>/sense`     | `fleet.SenseFrame`    | every sense frame the world sent robot i          |
//! | `/world/truth`         | `fleet.Truth`         | per-tick totals: contacts, closest pair, misses   |
//! | `/world/links`         | `fleet.Links`         | the link table, when it changes (and every second)|
//! | `/events`              | `fleet.Event`         | the lines of `events.jsonl`, as they happen       |
//!
//! Per-tick channels follow `record_every` (the final state is always recorded). Log times
//! are sim time in lockstep (tick × dt, so a record starts at the epoch) and the host's
//! monotonic clock in realtime (the publish stamps).

pub mod read;
mod scene;
mod schema;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use foxglove::messages::{PoseInFrame, SceneUpdate};
use foxglove::{
    Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle, PartialMetadata,
    RawChannel,
};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::bits::{self, RobotBits};
use ipc_types::clock::monotonic_ns;
use ipc_types::ids::{RobotId, RunId};
use ipc_types::robot_to_robot::{Beacon, BEACON_HAS_ESTIMATE};
use ipc_types::robot_to_world::{Command, CMD_HAS_ESTIMATE, CMD_HELLO, CMD_READY};
use ipc_types::scenario::{Mode, Scenario};
use ipc_types::services::{self, Ipc};
use ipc_types::world_to_robot::{SenseFrame, SENSE_SETUP, SENSE_STOP};
use ipc_types::world_to_supervisor::{
    LinksHeader, RobotTruth, TruthHeader, TRUTH_ALIVE, TRUTH_FINAL, TRUTH_HAS_ESTIMATE,
};
use serde::Serialize;

use crate::events::Event;
use crate::live::Live;

/// The record's file name in the output folder.
pub const FILE_NAME: &str = "run.mcap";

/// Items the queue holds before the supervisor waits for the recorder thread: a few hundred
/// ticks of a small fleet, a few of a large one.
const QUEUE: usize = 4096;
/// Truth frames (and link tables) whose buffers circulate between the two threads.
const POOL: usize = 256;
/// How often the recorder finishes its chunk and flushes the file, so that a supervisor killed
/// with SIGKILL (which cannot close the file) leaves at most this much unflushed.
const FLUSH_EVERY: Duration = Duration::from_secs(2);
/// Sim time between repeats of an unchanged link table, so that a viewer that seeks or joins
/// late sees the table within a second.
const LINKS_REPEAT_S: f64 = 1.0;

/// What `fleet run` records and serves besides `trajectory.csv`.
#[derive(Debug, Clone, Default)]
pub struct RecordOptions {
    /// Write `run.mcap`.
    pub mcap: bool,
    /// Serve the channels live over the Foxglove WebSocket protocol at this address.
    pub live: Option<std::net::SocketAddr>,
}

/// What the recorder saw, for the log and the record's `recorder` metadata.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Scene messages (one per recorded tick).
    pub ticks: u64,
    /// Beacon messages.
    pub beacons: u64,
    /// Command messages.
    pub commands: u64,
    /// Sense-frame messages.
    pub senses: u64,
    /// Link-table messages.
    pub links: u64,
    /// Event messages.
    pub events: u64,
    /// Beacons missing from the taps (gaps in a sender's sequence numbers); zero unless the
    /// supervisor fell further behind than the taps are deep, which the lockstep window rules
    /// out.
    pub beacons_lost: u64,
    /// Messages the taps refused (they failed validation, as any untrusted input may).
    pub rejected: u64,
}

enum Item {
    Truth(TruthHeader, Vec<RobotTruth>),
    Beacon(Beacon),
    Command(Command),
    Sense(Box<SenseFrame>),
    Links(LinksHeader, Vec<RobotBits>),
    Event(Event, u64),
    Lost { beacons: u64, rejected: u64 },
}

/// The supervisor's end of the recorder: hands over what it drained and never encodes.
pub struct Feed {
    tx: Option<SyncSender<Item>>,
    truth_pool: Receiver<Vec<RobotTruth>>,
    links_pool: Receiver<Vec<RobotBits>>,
    sense_pool: Receiver<Box<SenseFrame>>,
    thread: Option<JoinHandle<Result<RecordStats>>>,
    every: u64,
    realtime: bool,
    /// The recorder thread has stopped (an I/O error); the supervisor goes on without it.
    broken: bool,
}

impl Feed {
    /// Starts the recorder thread: `dir/run.mcap` if `opts.mcap`, the live server if
    /// `opts.live`. `None` when there is nothing to do.
    pub fn start(
        scenario: &Scenario,
        run_id: &RunId,
        dir: &Path,
        opts: &RecordOptions,
        scenario_text: &str,
    ) -> Result<Option<Feed>> {
        if !opts.mcap && opts.live.is_none() {
            return Ok(None);
        }
        let ctx = Context::new();
        let mcap = if opts.mcap {
            let path = dir.join(FILE_NAME);
            let file =
                File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
            let options = McapWriteOptions::default()
                .compression(Some(McapCompression::Lz4))
                .chunk_size(Some(1 << 20));
            let handle = ctx
                .mcap_writer_with_options(options)
                .create(BufWriter::with_capacity(1 << 16, file))
                .with_context(|| format!("cannot start {}", path.display()))?;
            write_header(&handle, scenario, run_id, scenario_text)?;
            Some(handle)
        } else {
            None
        };
        let live = match opts.live {
            Some(addr) => Some(Live::start(&ctx, addr, run_id)?),
            None => None,
        };
        let channels = Channels::new(&ctx, scenario.robots.count as usize)?;
        let (tx, rx) = sync_channel(QUEUE);
        let (truth_back, truth_pool) = sync_channel(POOL);
        let (links_back, links_pool) = sync_channel(POOL);
        let (sense_back, sense_pool) = sync_channel(QUEUE);
        let n = scenario.robots.count as usize;
        for _ in 0..POOL {
            let _ = truth_back.try_send(Vec::with_capacity(n));
            let _ = links_back.try_send(Vec::with_capacity(n));
        }
        let writer = Writer {
            _ctx: ctx,
            mcap,
            live,
            ch: channels,
            scene: scene::SceneBuilder::new(scenario),
            buf: Vec::with_capacity(4096),
            realtime: scenario.mode == Mode::Realtime,
            dt_s: scenario.dt_s,
            source: scenario.field.source,
            stats: RecordStats::default(),
            links_last: Vec::new(),
            links_last_t: f64::NEG_INFINITY,
            last_flush: Instant::now(),
            truth_back,
            links_back,
            sense_back,
        };
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer.run(rx))
            .context("cannot start the recorder thread")?;
        Ok(Some(Feed {
            tx: Some(tx),
            truth_pool,
            links_pool,
            sense_pool,
            thread: Some(thread),
            every: scenario.record_every.max(1) as u64,
            realtime: scenario.mode == Mode::Realtime,
            broken: false,
        }))
    }

    fn wanted(&self, tick: u64) -> bool {
        tick.is_multiple_of(self.every)
    }

    fn send(&mut self, item: Item) {
        if self.broken {
            return;
        }
        let Some(tx) = &self.tx else { return };
        // Blocking when full is the point: the supervisor, and through it the lockstep world,
        // waits for the recorder rather than dropping data.
        let item = match tx.try_send(item) {
            Ok(()) => return,
            Err(TrySendError::Full(item)) => item,
            Err(TrySendError::Disconnected(_)) => {
                self.broken = true;
                return;
            }
        };
        if tx.send(item).is_err() {
            self.broken = true;
        }
    }

    /// A truth frame, every one the supervisor receives (the feed keeps those `record_every`
    /// asks for, and the final one).
    pub fn truth(&mut self, h: &TruthHeader, robots: &[RobotTruth]) {
        if !self.wanted(h.tick) && h.flags & TRUTH_FINAL == 0 {
            return;
        }
        let mut v = self.truth_pool.try_recv().unwrap_or_default();
        v.clear();
        v.extend_from_slice(robots);
        self.send(Item::Truth(*h, v));
    }

    /// One event of the run, as `events.jsonl` will hold it.
    pub fn event(&mut self, e: &Event) {
        let stamp = if self.realtime { monotonic_ns() } else { 0 };
        self.send(Item::Event(e.clone(), stamp));
    }

    /// Stops the recorder thread once it has written everything, and closes the file.
    pub fn finish(mut self) -> Result<RecordStats> {
        self.stop()
    }

    fn stop(&mut self) -> Result<RecordStats> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| anyhow::anyhow!("the recorder thread panicked"))?,
            None => Ok(RecordStats::default()),
        }
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        // An early return of the run still closes a readable file.
        if self.thread.is_some() {
            if let Err(e) = self.stop() {
                tracing::warn!("recorder: {e:#}");
            }
        }
    }
}

/// Subscribers on the per-tick services beside the truth stream, opened before anyone else so
/// that they are as deep as the lockstep window (see `services::RECORDER_QOS`).
pub struct Taps {
    beacons: Vec<Subscriber<Ipc, Beacon, ()>>,
    cmds: Vec<Subscriber<Ipc, Command, ()>>,
    senses: Vec<Subscriber<Ipc, SenseFrame, ()>>,
    links: Subscriber<Ipc, [RobotBits], LinksHeader>,
    /// The last sequence number heard from each sender, to count gaps.
    last_seq: Vec<Option<u64>>,
    reported: (u64, u64),
    lost: u64,
    rejected: u64,
}

/// The buffer of a tap: [`services::RECORDER_QOS`], or what the service allows.
fn depth(max: usize) -> usize {
    services::RECORDER_QOS.buffer.min(max)
}

/// A tap's service: the recorder's deep opener, or — when someone else created the service
/// first with a shallower buffer (a monitor, a test fixture) — the usual one, noted in
/// `shallow`.
fn tap<S>(
    deep: Result<S, services::ServiceOpenError>,
    usual: impl FnOnce() -> Result<S, services::ServiceOpenError>,
    shallow: &mut Vec<String>,
) -> Result<S> {
    match deep {
        Ok(s) => Ok(s),
        Err(e) => {
            let name = match &e {
                services::ServiceOpenError::PubSub(n, _)
                | services::ServiceOpenError::Event(n, _) => n.clone(),
            };
            shallow.push(name);
            usual().map_err(anyhow::Error::from)
        }
    }
}

fn port_err<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("recorder {what}: {e:?}")
}

impl Taps {
    /// Opens the taps on the supervisor's node. Call it before the world and the robots start.
    pub fn open(node: &Node<Ipc>, run: &RunId, robots: usize) -> Result<Taps> {
        let mut shallow = Vec::new();
        let links = tap(
            services::open_links_for_recorder(node, run, robots),
            || services::open_links(node, run, robots),
            &mut shallow,
        )?;
        let mut t = Taps {
            beacons: Vec::with_capacity(robots),
            cmds: Vec::with_capacity(robots),
            senses: Vec::with_capacity(robots),
            links: links
                .subscriber_builder()
                .buffer_size(depth(links.static_config().subscriber_max_buffer_size()))
                .create()
                .map_err(port_err("links subscriber"))?,
            last_seq: vec![None; robots],
            reported: (0, 0),
            lost: 0,
            rejected: 0,
        };
        for i in 0..robots {
            let id = RobotId::new(i)?;
            let b = tap(
                services::open_beacon_for_recorder(node, run, id, robots),
                || services::open_beacon(node, run, id, robots),
                &mut shallow,
            )?;
            t.beacons.push(
                b.subscriber_builder()
                    .buffer_size(depth(b.static_config().subscriber_max_buffer_size()))
                    .create()
                    .map_err(port_err("beacon subscriber"))?,
            );
            let c = tap(
                services::open_cmd_for_recorder(node, run, id, robots),
                || services::open_cmd(node, run, id, robots),
                &mut shallow,
            )?;
            t.cmds.push(
                c.subscriber_builder()
                    .buffer_size(depth(c.static_config().subscriber_max_buffer_size()))
                    .create()
                    .map_err(port_err("command subscriber"))?,
            );
            let f = tap(
                services::open_sense_for_recorder(node, run, id, robots),
                || services::open_sense(node, run, id, robots).map(|(f, _)| f),
                &mut shallow,
            )?;
            t.senses.push(
                f.subscriber_builder()
                    .buffer_size(depth(f.static_config().subscriber_max_buffer_size()))
                    .create()
                    .map_err(port_err("sense subscriber"))?,
            );
        }
        if !shallow.is_empty() {
            tracing::warn!(
                "{} service(s) existed before the supervisor opened them, with shallower \
                 buffers; run.mcap may miss some of their messages (counted in its \
                 `recorder` metadata): {}",
                shallow.len(),
                shallow.join(", ")
            );
        }
        Ok(t)
    }

    /// Hands everything waiting to the feed. Call it right after draining the truth stream,
    /// so that the backlog never exceeds the lockstep window.
    pub fn drain(&mut self, feed: &mut Feed) {
        for i in 0..self.beacons.len() {
            while let Ok(Some(s)) = self.beacons[i].receive() {
                let b = *s.payload();
                drop(s);
                if b.validate(i as u32).is_err() {
                    self.rejected += 1;
                    continue;
                }
                if b.is_setup_probe() {
                    // A setup probe across hosts (before tick 0), not a beacon of the run.
                    continue;
                }
                // A restarted robot counts from zero again.
                match self.last_seq[i] {
                    Some(last) if b.seq > last + 1 => self.lost += b.seq - last - 1,
                    _ => {}
                }
                self.last_seq[i] = Some(b.seq);
                if feed.wanted(b.tick) {
                    feed.send(Item::Beacon(b));
                }
            }
            while let Ok(Some(s)) = self.cmds[i].receive() {
                let c = *s.payload();
                drop(s);
                if c.validate(i as u32).is_err() {
                    self.rejected += 1;
                    continue;
                }
                if c.flags & (CMD_HELLO | CMD_READY) == 0 && feed.wanted(c.tick) {
                    feed.send(Item::Command(c));
                }
            }
            while let Ok(Some(s)) = self.senses[i].receive() {
                let f = s.payload();
                if f.validate(i as u32).is_err() {
                    self.rejected += 1;
                    continue;
                }
                if f.flags & (SENSE_SETUP | SENSE_STOP) == 0 && feed.wanted(f.tick) {
                    let mut b = feed
                        .sense_pool
                        .try_recv()
                        .unwrap_or_else(|_| Box::new(SenseFrame::zeroed(0)));
                    *b = *f;
                    drop(s);
                    feed.send(Item::Sense(b));
                }
            }
        }
        while let Ok(Some(s)) = self.links.receive() {
            let h = *s.user_header();
            if h.validate(s.payload().len()).is_err() || s.payload().len() != self.beacons.len() {
                self.rejected += 1;
                continue;
            }
            if feed.wanted(h.tick) {
                let mut v = feed.links_pool.try_recv().unwrap_or_default();
                v.clear();
                v.extend_from_slice(s.payload());
                drop(s);
                feed.send(Item::Links(h, v));
            }
        }
        if (self.lost, self.rejected) != self.reported {
            self.reported = (self.lost, self.rejected);
            feed.send(Item::Lost {
                beacons: self.lost,
                rejected: self.rejected,
            });
        }
    }
}

/// The record's channels.
struct Channels {
    scene: Channel<SceneUpdate>,
    poses: Vec<Channel<PoseInFrame>>,
    states: Vec<Arc<RawChannel>>,
    beacons: Vec<Arc<RawChannel>>,
    cmds: Vec<Arc<RawChannel>>,
    senses: Vec<Arc<RawChannel>>,
    truth: Arc<RawChannel>,
    links: Arc<RawChannel>,
    events: Arc<RawChannel>,
}

impl Channels {
    fn new(ctx: &Arc<Context>, n: usize) -> Result<Channels> {
        let raw = |topic: String, s: &schema::JsonSchema| -> Result<Arc<RawChannel>> {
            ctx.channel_builder(topic)
                .message_encoding("json")
                .schema(s.schema())
                .build_raw()
                .map_err(|e| anyhow::anyhow!("cannot create a record channel: {e}"))
        };
        let mut ch = Channels {
            scene: ctx.channel_builder("/scene").build(),
            poses: Vec::with_capacity(n),
            states: Vec::with_capacity(n),
            beacons: Vec::with_capacity(n),
            cmds: Vec::with_capacity(n),
            senses: Vec::with_capacity(n),
            truth: raw("/world/truth".into(), &schema::TRUTH)?,
            links: raw("/world/links".into(), &schema::LINKS)?,
            events: raw("/events".into(), &schema::EVENT)?,
        };
        for i in 0..n {
            ch.poses
                .push(ctx.channel_builder(format!("/robot/{i}/pose")).build());
            ch.states
                .push(raw(format!("/robot/{i}/state"), &schema::ROBOT_STATE)?);
            ch.beacons
                .push(raw(format!("/robot/{i}/beacon"), &schema::BEACON)?);
            ch.cmds
                .push(raw(format!("/robot/{i}/cmd"), &schema::COMMAND)?);
            ch.senses
                .push(raw(format!("/robot/{i}/sense"), &schema::SENSE)?);
        }
        Ok(ch)
    }
}

/// The recorder thread.
struct Writer {
    /// Channels and sinks live as long as their context.
    _ctx: Arc<Context>,
    mcap: Option<McapWriterHandle<BufWriter<File>>>,
    live: Option<Live>,
    ch: Channels,
    scene: scene::SceneBuilder,
    buf: Vec<u8>,
    realtime: bool,
    dt_s: f64,
    source: [f64; 2],
    stats: RecordStats,
    links_last: Vec<RobotBits>,
    links_last_t: f64,
    last_flush: Instant,
    truth_back: SyncSender<Vec<RobotTruth>>,
    links_back: SyncSender<Vec<RobotBits>>,
    sense_back: SyncSender<Box<SenseFrame>>,
}

/// The JSON line of an event, exactly as `events.jsonl` writes it.
pub fn event_json(e: &Event) -> serde_json::Value {
    let mut v = serde_json::json!({"t": e.t, "tick": e.tick, "event": e.kind, "robot": e.robot, "fault": e.fault});
    if let Some(d) = &e.detail {
        v["detail"] = d.clone();
    }
    if let Some(w) = e.wall_ms {
        v["wall_ms"] = serde_json::json!(w);
    }
    v
}

/// A `/robot/<i>/state` message, written by the recorder and read back by [`read`].
#[derive(Serialize, serde::Deserialize)]
struct StateMsg {
    t: f64,
    tick: u64,
    robot: u32,
    x: f64,
    y: f64,
    theta: f64,
    v: f64,
    omega: f64,
    light: f64,
    alive: bool,
    distance_m: f64,
    estimate: Option<[f64; 2]>,
    rejected: u64,
    #[serde(rename = "final")]
    last: bool,
}

#[derive(Serialize)]
struct TruthMsg {
    t: f64,
    tick: u64,
    stamp_ns: u64,
    robots: u32,
    alive: u32,
    /// `None` (null) when there is no pair.
    min_pair_distance_m: Option<f64>,
    collisions: u32,
    obstacle_collisions: u32,
    deadline_misses: u64,
    world_rejected: u64,
    #[serde(rename = "final")]
    last: bool,
}

#[derive(Serialize)]
struct BeaconMsg {
    t: f64,
    tick: u64,
    robot: u32,
    stamp_ns: u64,
    seq: u64,
    pose: [f64; 3],
    velocity: [f64; 2],
    light: f64,
    estimate: Option<[f64; 2]>,
}

#[derive(Serialize)]
struct CommandMsg {
    t: f64,
    tick: u64,
    robot: u32,
    stamp_ns: u64,
    v: f64,
    omega: f64,
    estimate: Option<[f64; 2]>,
    rejected: u64,
}

#[derive(Serialize)]
struct SenseMsg<'a> {
    t: f64,
    tick: u64,
    robot: u32,
    stamp_ns: u64,
    light_main: f64,
    light_ref: f64,
    pose: [f64; 3],
    dead: &'a [[f64; 3]],
}

#[derive(Serialize)]
struct LinksMsg {
    t: f64,
    tick: u64,
    robots: u32,
    /// `up[i]`: the robots whose link to robot i is up.
    up: Vec<Vec<u32>>,
}

impl Writer {
    fn run(mut self, rx: Receiver<Item>) -> Result<RecordStats> {
        while let Ok(item) = rx.recv() {
            self.write(item)?;
            if self.mcap.is_some() && self.last_flush.elapsed() >= FLUSH_EVERY {
                self.last_flush = Instant::now();
                if let Some(m) = &self.mcap {
                    m.flush().context("cannot flush run.mcap")?;
                }
            }
        }
        self.close()
    }

    fn close(mut self) -> Result<RecordStats> {
        let s = self.stats;
        if let Some(m) = self.mcap.take() {
            let meta: BTreeMap<String, String> = [
                ("ticks", s.ticks),
                ("beacons", s.beacons),
                ("commands", s.commands),
                ("senses", s.senses),
                ("links", s.links),
                ("events", s.events),
                ("beacons_lost", s.beacons_lost),
                ("rejected", s.rejected),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v.to_string()))
            .collect();
            m.write_metadata("recorder", meta)
                .context("cannot write run.mcap")?;
            m.close().context("cannot close run.mcap")?;
        }
        if let Some(l) = self.live.take() {
            l.stop();
        }
        Ok(s)
    }

    /// Log time of a tick: sim time in lockstep, the given monotonic stamp in realtime.
    fn time(&self, tick: u64, stamp_ns: u64) -> u64 {
        if self.realtime {
            stamp_ns
        } else {
            (tick as f64 * self.dt_s * 1e9).round() as u64
        }
    }

    fn sim_t(&self, tick: u64) -> f64 {
        tick as f64 * self.dt_s
    }

    fn json(&mut self, ch: &RawChannel, time: u64, msg: &impl Serialize) -> Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg)?;
        ch.log_with_meta(&self.buf, PartialMetadata::with_log_time(time));
        Ok(())
    }

    fn write(&mut self, item: Item) -> Result<()> {
        match item {
            Item::Truth(h, robots) => {
                self.truth(&h, &robots)?;
                let _ = self.truth_back.try_send(robots);
            }
            Item::Beacon(b) => {
                let time = self.time(b.tick, b.stamp_ns);
                let msg = BeaconMsg {
                    t: self.sim_t(b.tick),
                    tick: b.tick,
                    robot: b.robot,
                    stamp_ns: b.stamp_ns,
                    seq: b.seq,
                    pose: b.pose,
                    velocity: b.velocity,
                    light: b.light,
                    estimate: (b.flags & BEACON_HAS_ESTIMATE != 0).then_some(b.estimate),
                };
                let ch = self.ch.beacons[b.robot as usize].clone();
                self.json(&ch, time, &msg)?;
                self.stats.beacons += 1;
            }
            Item::Command(c) => {
                let time = self.time(c.tick, c.stamp_ns);
                let msg = CommandMsg {
                    t: self.sim_t(c.tick),
                    tick: c.tick,
                    robot: c.robot,
                    stamp_ns: c.stamp_ns,
                    v: c.v,
                    omega: c.omega,
                    estimate: (c.flags & CMD_HAS_ESTIMATE != 0).then_some(c.estimate),
                    rejected: c.rejected,
                };
                let ch = self.ch.cmds[c.robot as usize].clone();
                self.json(&ch, time, &msg)?;
                self.stats.commands += 1;
            }
            Item::Sense(f) => {
                let time = self.time(f.tick, f.stamp_ns);
                let msg = SenseMsg {
                    t: f.sim_time_s,
                    tick: f.tick,
                    robot: f.robot,
                    stamp_ns: f.stamp_ns,
                    light_main: f.light_main,
                    light_ref: f.light_ref,
                    pose: f.pose,
                    dead: &f.dead[..f.dead_count as usize],
                };
                let ch = self.ch.senses[f.robot as usize].clone();
                self.json(&ch, time, &msg)?;
                self.stats.senses += 1;
                let _ = self.sense_back.try_send(f);
            }
            Item::Links(h, rows) => {
                let t = self.sim_t(h.tick);
                if rows != self.links_last || t - self.links_last_t >= LINKS_REPEAT_S - 1e-9 {
                    let time = self.time(h.tick, monotonic_ns());
                    let msg = LinksMsg {
                        t,
                        tick: h.tick,
                        robots: h.robots,
                        up: rows
                            .iter()
                            .map(|r| bits::iter(r).map(|j| j as u32).collect())
                            .collect(),
                    };
                    let ch = self.ch.links.clone();
                    self.json(&ch, time, &msg)?;
                    self.stats.links += 1;
                    self.links_last_t = t;
                    self.links_last.clone_from(&rows);
                }
                let _ = self.links_back.try_send(rows);
            }
            Item::Event(e, stamp) => {
                let time = self.time(e.tick, stamp);
                let v = event_json(&e);
                let ch = self.ch.events.clone();
                self.json(&ch, time, &v)?;
                self.stats.events += 1;
            }
            Item::Lost { beacons, rejected } => {
                self.stats.beacons_lost = beacons;
                self.stats.rejected = rejected;
            }
        }
        Ok(())
    }

    fn truth(&mut self, h: &TruthHeader, robots: &[RobotTruth]) -> Result<()> {
        let time = self.time(h.tick, h.stamp_ns);
        let last = h.flags & TRUTH_FINAL != 0;
        self.ch
            .scene
            .log_with_time(&self.scene.update(h, robots, time), time);
        for (i, r) in robots.iter().enumerate() {
            let Some(pose_ch) = self.ch.poses.get(i) else {
                break;
            };
            pose_ch.log_with_time(&scene::pose_in_frame(r.pose, time), time);
            let (v, omega) = if last { (0.0, 0.0) } else { (r.v, r.omega) };
            let msg = StateMsg {
                t: h.sim_time_s,
                tick: h.tick,
                robot: i as u32,
                x: r.pose[0],
                y: r.pose[1],
                theta: r.pose[2],
                v,
                omega,
                light: r.light,
                alive: r.flags & TRUTH_ALIVE != 0,
                distance_m: (r.pose[0] - self.source[0]).hypot(r.pose[1] - self.source[1]),
                estimate: (r.flags & TRUTH_HAS_ESTIMATE != 0).then_some(r.estimate),
                rejected: r.rejected,
                last,
            };
            let ch = self.ch.states[i].clone();
            self.json(&ch, time, &msg)?;
        }
        let msg = TruthMsg {
            t: h.sim_time_s,
            tick: h.tick,
            stamp_ns: h.stamp_ns,
            robots: h.robots,
            alive: robots.iter().filter(|r| r.flags & TRUTH_ALIVE != 0).count() as u32,
            min_pair_distance_m: h
                .min_pair_distance_m
                .is_finite()
                .then_some(h.min_pair_distance_m),
            collisions: h.collisions,
            obstacle_collisions: h.obstacle_collisions,
            deadline_misses: h.deadline_misses,
            world_rejected: h.world_rejected,
            last,
        };
        let ch = self.ch.truth.clone();
        self.json(&ch, time, &msg)?;
        if let Some(l) = &self.live {
            l.time(time);
        }
        self.stats.ticks += 1;
        Ok(())
    }
}

/// The record's header: who ran what, and the resolved scenario as an attachment, so that the
/// file alone says what it holds.
fn write_header(
    m: &McapWriterHandle<BufWriter<File>>,
    scenario: &Scenario,
    run_id: &RunId,
    scenario_text: &str,
) -> Result<()> {
    let meta: BTreeMap<String, String> = [
        ("run_id", run_id.to_string()),
        ("scenario", scenario.name.clone()),
        ("seed", scenario.seed.to_string()),
        ("mode", scenario.mode.as_str().to_owned()),
        ("controller", scenario.controller.kind.as_str().to_owned()),
        ("robots", scenario.robots.count.to_string()),
        ("dt_s", scenario.dt_s.to_string()),
        ("record_every", scenario.record_every.to_string()),
        (
            "log_time",
            match scenario.mode {
                Mode::Lockstep => "sim time (tick x dt) since the epoch",
                Mode::Realtime => "the host's monotonic clock (CLOCK_MONOTONIC)",
            }
            .to_owned(),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    m.write_metadata("fleet", meta)
        .context("cannot write run.mcap")?;
    m.attach(&foxglove::McapAttachment {
        log_time: 0,
        create_time: 0,
        name: "scenario.toml".into(),
        media_type: "application/toml".into(),
        data: std::borrow::Cow::Borrowed(scenario_text.as_bytes()),
    })
    .context("cannot write run.mcap")?;
    Ok(())
}
