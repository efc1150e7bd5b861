//! `latency-robot`: the two processes of one latency measurement, a sender (robot 0) and a
//! receiver (robot 1), over one of four paths:
//!
//! - `fleet`: the fleet's own beacon path — the [`Beacon`] payload on the service
//!   [`services::open_beacon`] opens, with the fleet's configuration and publisher settings,
//!   a wake-up through [`services::open_beacon_event`], and on the receiving side exactly
//!   what the robot shell does with a beacon (drain, stamp, validate, histogram, inbox);
//! - `raw`: raw iceoryx2 with the same wake-up: a 64-byte plain payload on a service opened
//!   with iceoryx2's defaults, and an event service next to it;
//! - `busy`: the same raw service, the receiver busy-polling instead of waiting;
//! - `uds`: a blocking Unix-domain stream socket, 64 bytes each way (ping, then pong).
//!
//! The sender stamps each message with [`monotonic_ns`] just before it publishes; the
//! receiver stamps it just after it has it, so that one sample is one one-way latency on the
//! same clock. Sends are spaced (`--interval-us`) so that what is measured is latency, not
//! queueing. The receiver writes `<out>.ready` once its ports are open and the samples into
//! `<out>` when it is done.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::prelude::*;
use ipc_types::clock::monotonic_ns;
use ipc_types::ids::{RobotId, RunId};
use ipc_types::latency;
use ipc_types::robot_to_robot::{Beacon, LatencyStats, BEACON_HAS_ESTIMATE};
use ipc_types::scenario::Scenario;
use ipc_types::services;
use robot::inbox::Inbox;

use crate::Stock;

/// A plain 64-byte message for the raw paths.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fleet_bench::Raw64")]
pub struct Raw64 {
    /// Monotonic send stamp, ns.
    pub stamp_ns: u64,
    /// Sequence number from 0.
    pub seq: u64,
    /// Filler up to 64 bytes.
    pub pad: [u64; 6],
}

const _: () = assert!(core::mem::size_of::<Raw64>() == 64);

/// Which path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// The fleet's beacon path.
    Fleet,
    /// Raw iceoryx2, woken by an event.
    Raw,
    /// Raw iceoryx2, busy-polling.
    Busy,
    /// A blocking Unix-domain socket.
    Uds,
}

/// Which end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// Publishes stamped messages.
    Send,
    /// Receives them and records the latencies.
    Recv,
}

/// One end of one measurement.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Which path.
    #[arg(long, value_enum)]
    pub variant: Variant,
    /// Which end.
    #[arg(long, value_enum)]
    pub role: Role,
    /// The bench run (its iceoryx2 prefix).
    #[arg(long)]
    pub run: RunId,
    /// Robot id of this end (0 sends, 1 receives).
    #[arg(long)]
    pub robot: RobotId,
    /// Samples to record after warm-up.
    #[arg(long, default_value_t = 1000)]
    pub samples: u64,
    /// Messages sent first and not recorded.
    #[arg(long, default_value_t = 200)]
    pub warmup: u64,
    /// Pause between two sends, microseconds.
    #[arg(long, default_value_t = 1000)]
    pub interval_us: u64,
    /// Receiver: where to write the samples (and `<out>.ready`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The Unix socket's path (`uds`).
    #[arg(long)]
    pub socket: Option<PathBuf>,
}

/// How long the receiver waits for the first message, and then for each further one.
const FIRST_WAIT: Duration = Duration::from_secs(30);
const IDLE_WAIT: Duration = Duration::from_secs(3);
/// The robot shell's wait on its listener.
const SHELL_WAIT: Duration = Duration::from_millis(100);

/// What a receiver recorded.
struct Recorder {
    warmup: u64,
    last_seq: u64,
    samples: Vec<u64>,
    received: u64,
    rejected: u64,
    first: Option<Instant>,
    last: Instant,
}

impl Recorder {
    fn new(a: &Args) -> Self {
        Self {
            warmup: a.warmup,
            last_seq: a.warmup + a.samples - 1,
            samples: Vec::with_capacity(a.samples as usize),
            received: 0,
            rejected: 0,
            first: None,
            last: Instant::now(),
        }
    }

    /// Records one message; returns true when the last one has come.
    #[inline]
    fn record(&mut self, seq: u64, latency_ns: u64) -> bool {
        self.received += 1;
        if seq >= self.warmup && self.samples.len() < self.samples.capacity() {
            self.samples.push(latency_ns);
        }
        seq >= self.last_seq
    }

    fn heard(&mut self) {
        self.last = Instant::now();
        self.first.get_or_insert(self.last);
    }

    /// Whether to give up waiting.
    fn timed_out(&self) -> bool {
        let limit = if self.first.is_some() {
            IDLE_WAIT
        } else {
            FIRST_WAIT
        };
        self.last.elapsed() > limit || ipc_types::lifecycle::termination_requested()
    }

    fn write(&self, variant: Variant, out: &Path) -> Result<()> {
        let doc = serde_json::json!({
            "variant": format!("{variant:?}").to_lowercase(),
            "received": self.received,
            "rejected": self.rejected,
            "samples": self.samples,
        });
        std::fs::write(out, doc.to_string())
            .with_context(|| format!("cannot write {}", out.display()))
    }
}

fn ready(out: &Path) -> Result<()> {
    let mut p = out.as_os_str().to_owned();
    p.push(".ready");
    std::fs::write(&p, b"").with_context(|| format!("cannot write {}", Path::new(&p).display()))
}

/// Runs one end.
pub fn run(a: &Args) -> Result<()> {
    match (a.variant, a.role) {
        (Variant::Uds, Role::Send) => uds_send(a),
        (Variant::Uds, Role::Recv) => uds_recv(a),
        (Variant::Fleet, Role::Send) => fleet_send(a),
        (Variant::Fleet, Role::Recv) => fleet_recv(a),
        (_, Role::Send) => raw_send(a),
        (_, Role::Recv) => raw_recv(a),
    }
}

fn out_of(a: &Args) -> Result<&Path> {
    a.out
        .as_deref()
        .ok_or_else(|| anyhow!("the receiver needs --out"))
}

fn node<S: iceoryx2::service::Service>(cfg: &Config, name: &NodeName) -> Result<Node<S>> {
    NodeBuilder::new()
        .name(name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| anyhow!("cannot create a node: {e:?}"))
}

/// The sender's pause, then the time to send.
fn pace(interval: Duration) {
    std::thread::sleep(interval);
}

// ---- the fleet's beacon path ---------------------------------------------------------------

fn fleet_send(a: &Args) -> Result<()> {
    let robots = 2;
    let cfg = services::config(&a.run, None, robots);
    let node = node(&cfg, &services::robot_node_name(&a.run, a.robot))?;
    // The same ports, in the same way, as `robot::shell` opens them.
    let publisher = services::open_beacon(&node, &a.run, a.robot, robots)?
        .publisher_builder()
        .backpressure_strategy(services::BACKPRESSURE)
        .create()
        .map_err(|e| anyhow!("beacon publisher: {e:?}"))?;
    let notifier = services::open_beacon_event(&node, &a.run, a.robot, robots)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("beacon notifier: {e:?}"))?;
    let me = a.robot.index() as u32;
    let interval = Duration::from_micros(a.interval_us);
    for seq in 0..a.warmup + a.samples {
        pace(interval);
        let b = Beacon {
            tick: seq,
            seq,
            pose: [0.5, -0.25, 1.0],
            velocity: [1.0, 0.5],
            light: 7.5,
            estimate: [0.1, 0.2],
            flags: BEACON_HAS_ESTIMATE,
            ..Beacon::zeroed(me)
        };
        if let Ok(sample) = publisher.loan_uninit() {
            let sample = sample.write_payload(Beacon {
                stamp_ns: monotonic_ns(),
                ..b
            });
            let _ = sample.send();
        }
        let _ = notifier.notify();
    }
    // Let the receiver take the last samples before the publisher goes.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

fn fleet_recv(a: &Args) -> Result<()> {
    let out = out_of(a)?;
    let robots = 2;
    let cfg = services::config(&a.run, None, robots);
    let node = node(&cfg, &services::robot_node_name(&a.run, a.robot))?;
    let from = RobotId::new(0)?;
    let sub = services::open_beacon(&node, &a.run, from, robots)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("beacon subscriber: {e:?}"))?;
    let listener = services::open_beacon_event(&node, &a.run, from, robots)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("beacon listener: {e:?}"))?;
    let scenario = Scenario {
        name: "bench".into(),
        ..Scenario::default()
    };
    let mut inbox = Inbox::new(a.robot.index() as u32, &scenario);
    let mut stats = Box::new(LatencyStats::zeroed(a.robot.index() as u32));
    let mut rec = Recorder::new(a);
    ready(out)?;
    'outer: loop {
        // The robot shell's wait (`robot::shell::run_with`).
        services::wait_for_notification(&listener, SHELL_WAIT);
        // `robot::shell::drain_beacons`, line for line.
        loop {
            let b = match sub.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => break,
                Err(_) => {
                    rec.rejected += 1;
                    break;
                }
            };
            let now = monotonic_ns();
            if b.validate(0).is_err() || b.stamp_ns > now {
                rec.rejected += 1;
                continue;
            }
            let lat = now - b.stamp_ns;
            stats.hist[latency::bucket(lat)] += 1;
            stats.max_ns = stats.max_ns.max(lat);
            stats.received += 1;
            inbox.store(0, &b);
            rec.heard();
            if rec.record(b.seq, lat) {
                break 'outer;
            }
        }
        if rec.timed_out() {
            break;
        }
    }
    rec.write(a.variant, out)
}

// ---- raw iceoryx2 --------------------------------------------------------------------------

/// iceoryx2's default configuration, under the bench run's prefix (so that the fleet's
/// cleaner also removes what a killed bench leaves).
fn raw_config(run: &RunId) -> Result<Config> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(services::prefix(run, None).as_bytes())
        .map_err(|e| anyhow!("prefix: {e:?}"))?;
    Ok(cfg)
}

fn raw_name() -> Result<ServiceName> {
    ServiceName::new("bench/latency/raw").map_err(|e| anyhow!("{e:?}"))
}

fn raw_node_name(a: &Args) -> Result<NodeName> {
    NodeName::new(&format!("bench/latency/robot/{}", a.robot)).map_err(|e| anyhow!("{e:?}"))
}

fn raw_send(a: &Args) -> Result<()> {
    let cfg = raw_config(&a.run)?;
    let node = node::<Stock>(&cfg, &raw_node_name(a)?)?;
    let name = raw_name()?;
    let publisher = node
        .service_builder(&name)
        .publish_subscribe::<Raw64>()
        .open_or_create()
        .map_err(|e| anyhow!("raw service: {e:?}"))?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("raw publisher: {e:?}"))?;
    let notifier = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .map_err(|e| anyhow!("raw event: {e:?}"))?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("raw notifier: {e:?}"))?;
    let interval = Duration::from_micros(a.interval_us);
    let wake = a.variant == Variant::Raw;
    for seq in 0..a.warmup + a.samples {
        pace(interval);
        if let Ok(sample) = publisher.loan_uninit() {
            let sample = sample.write_payload(Raw64 {
                stamp_ns: monotonic_ns(),
                seq,
                pad: [0; 6],
            });
            let _ = sample.send();
        }
        if wake {
            let _ = notifier.notify();
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

fn raw_recv(a: &Args) -> Result<()> {
    let out = out_of(a)?;
    let cfg = raw_config(&a.run)?;
    let node = node::<Stock>(&cfg, &raw_node_name(a)?)?;
    let name = raw_name()?;
    let sub = node
        .service_builder(&name)
        .publish_subscribe::<Raw64>()
        .open_or_create()
        .map_err(|e| anyhow!("raw service: {e:?}"))?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("raw subscriber: {e:?}"))?;
    let listener = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .map_err(|e| anyhow!("raw event: {e:?}"))?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("raw listener: {e:?}"))?;
    let busy = a.variant == Variant::Busy;
    let mut rec = Recorder::new(a);
    ready(out)?;
    let mut polls: u32 = 0;
    'outer: loop {
        if !busy {
            let _ = listener.timed_wait(|_| {}, SHELL_WAIT);
        }
        loop {
            let m = match sub.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => break,
                Err(_) => {
                    rec.rejected += 1;
                    break;
                }
            };
            let lat = monotonic_ns().saturating_sub(m.stamp_ns);
            rec.heard();
            if rec.record(m.seq, lat) {
                break 'outer;
            }
        }
        if busy {
            core::hint::spin_loop();
            polls = polls.wrapping_add(1);
            // Looking at the clock costs more than a poll: only now and then.
            if polls % 4096 != 0 {
                continue;
            }
        }
        if rec.timed_out() {
            break;
        }
    }
    rec.write(a.variant, out)
}

// ---- a Unix-domain socket ------------------------------------------------------------------

fn socket_of(a: &Args) -> Result<&Path> {
    a.socket
        .as_deref()
        .ok_or_else(|| anyhow!("uds needs --socket"))
}

fn uds_send(a: &Args) -> Result<()> {
    let path = socket_of(a)?;
    let mut stream =
        UnixStream::connect(path).with_context(|| format!("connect {}", path.display()))?;
    let interval = Duration::from_micros(a.interval_us);
    let mut buf = [0u8; 64];
    for seq in 0..a.warmup + a.samples {
        pace(interval);
        buf[8..16].copy_from_slice(&seq.to_ne_bytes());
        buf[..8].copy_from_slice(&monotonic_ns().to_ne_bytes());
        stream.write_all(&buf)?;
        // The pong.
        stream.read_exact(&mut buf)?;
    }
    Ok(())
}

fn uds_recv(a: &Args) -> Result<()> {
    let out = out_of(a)?;
    let path = socket_of(a)?;
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path).with_context(|| format!("bind {}", path.display()))?;
    ready(out)?;
    let (mut stream, _) = listener.accept()?;
    let mut rec = Recorder::new(a);
    let mut buf = [0u8; 64];
    loop {
        match stream.read_exact(&mut buf) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
            Err(e) => bail!("uds read: {e}"),
        }
        let now = monotonic_ns();
        let stamp = u64::from_ne_bytes(buf[..8].try_into().expect("8 bytes"));
        let seq = u64::from_ne_bytes(buf[8..16].try_into().expect("8 bytes"));
        rec.heard();
        let done = rec.record(seq, now.saturating_sub(stamp));
        stream.write_all(&buf)?;
        if done {
            break;
        }
    }
    let _ = std::fs::remove_file(path);
    rec.write(a.variant, out)
}
