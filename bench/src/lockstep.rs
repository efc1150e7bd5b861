//! `raw-world` and `raw-robot`: a bare lockstep loop over raw iceoryx2, the machine's own
//! ceiling for a fleet of a given shape. Same processes, same topology, same payloads
//! ([`SenseFrame`], [`Command`], [`Beacon`]) and the same wake-up strategy as the fleet — the
//! world publishes every robot's frame and notifies it, then waits on one event listener until
//! every robot has answered the tick; a robot waits on its frame's event, drains its
//! neighbours' beacons, publishes its beacon and its command and notifies the world — but no
//! physics, no control, no validation, no truth stream and no recording.
//!
//! Services live under the bench run's prefix with iceoryx2's default settings (port limits
//! raised to the fleet's size, as the fleet raises them).
//!
//! The neighbour sets are the world's near table at tick 0 (*static*), or, with `--replay`, the
//! near table of every tick of a recorded fleet run of the same scenario (lockstep, so the
//! robots move exactly as in the run measured beside): the raw world hands each robot its row
//! in the sense frame, as the fleet's world does, and a `--follow` robot subscribes and
//! unsubscribes as a fleet robot does (robot::shell, `UNSUBSCRIBE_AFTER_TICKS`), so a
//! gathering swarm's growing neighbour sets cost the raw loop what they cost the fleet.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::bits::{self, RobotBits};
use ipc_types::clock::monotonic_ns;
use ipc_types::ids::{RobotId, RunId};
use ipc_types::robot_to_robot::Beacon;
use ipc_types::robot_to_world::{Command, CMD_HELLO};
use ipc_types::scenario::Scenario;
use ipc_types::services;
use ipc_types::world_to_robot::{SenseFrame, SENSE_STOP};
use robot::shell::UNSUBSCRIBE_AFTER_TICKS;

// The raw loop is the machine's ceiling with stock iceoryx2.
use crate::Stock;

/// The world's single wait, as in `world::shell`.
const WORLD_WAIT: Duration = Duration::from_millis(50);
/// The robot's single wait, as in `robot::shell`.
const ROBOT_WAIT: Duration = Duration::from_millis(100);
/// A robot gives up when it has heard nothing for this long.
const ROBOT_SILENCE: Duration = Duration::from_secs(60);

/// `raw-world`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldArgs {
    /// The bench run (its iceoryx2 prefix).
    #[arg(long)]
    pub run: RunId,
    /// Fleet size.
    #[arg(long)]
    pub robots: usize,
    /// Ticks to run.
    #[arg(long, default_value_t = 2000)]
    pub ticks: u64,
    /// Ticks run first and not timed.
    #[arg(long, default_value_t = 100)]
    pub warmup: u64,
    /// Spin this long polling before each blocking wait, microseconds (0: block at once).
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// Where to write the result (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// The fleet's resolved scenario (for the neighbour count in the result).
    #[arg(long)]
    pub scenario: PathBuf,
    /// A trajectory.csv of a lockstep fleet run of this scenario with `record_every = 1`: hand
    /// each robot the near row of every tick computed from it (else the tick-0 row throughout).
    #[arg(long)]
    pub replay: Option<PathBuf>,
}

/// `raw-robot`.
#[derive(Debug, Clone, clap::Args)]
pub struct RobotArgs {
    /// The bench run (its iceoryx2 prefix).
    #[arg(long)]
    pub run: RunId,
    /// This robot's id.
    #[arg(long)]
    pub robot: RobotId,
    /// Fleet size.
    #[arg(long)]
    pub robots: usize,
    /// The fleet's resolved scenario: the robot subscribes to the neighbours the world's near
    /// table names at tick 0, as a fleet robot does.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Spin this long polling before each blocking wait, microseconds (0: block at once).
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// Follow the near row of each sense frame as a fleet robot does (with a `--replay` world).
    #[arg(long)]
    pub follow: bool,
}

fn name(s: String) -> Result<ServiceName> {
    ServiceName::new(&s).map_err(|e| anyhow!("{s}: {e:?}"))
}

fn node(run: &RunId, robots: usize, who: &str) -> Result<Node<Stock>> {
    let cfg = services::config(run, None, robots);
    NodeBuilder::new()
        .name(&NodeName::new(&format!("bench/raw/{who}")).map_err(|e| anyhow!("{e:?}"))?)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Stock>()
        .map_err(|e| anyhow!("cannot create a node: {e:?}"))
}

fn pubsub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Stock>,
    s: String,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Stock, T, ()>> {
    let n = name(s)?;
    node.service_builder(&n)
        .publish_subscribe::<T>()
        .open_or_create()
        .map_err(|e| anyhow!("{n}: {e:?}"))
}

fn event(
    node: &Node<Stock>,
    s: String,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Stock>> {
    let n = name(s)?;
    node.service_builder(&n)
        .event()
        .open_or_create()
        .map_err(|e| anyhow!("{n}: {e:?}"))
}

struct Port {
    sense: Publisher<Stock, SenseFrame, ()>,
    wake: Notifier<Stock>,
    cmd: Subscriber<Stock, Command, ()>,
}

/// Runs the raw world: handshake, `ticks` lockstep ticks, stop.
pub fn world(a: &WorldArgs) -> Result<()> {
    let started = Instant::now();
    let n = a.robots;
    let node = node(&a.run, n, "world")?;
    let mut ports = Vec::with_capacity(n);
    for i in 0..n {
        ports.push(Port {
            sense: pubsub::<SenseFrame>(&node, format!("bench/raw/sense/{i}"))?
                .publisher_builder()
                .create()
                .map_err(|e| anyhow!("sense publisher: {e:?}"))?,
            wake: event(&node, format!("bench/raw/sense/{i}"))?
                .notifier_builder()
                .create()
                .map_err(|e| anyhow!("sense notifier: {e:?}"))?,
            cmd: pubsub::<Command>(&node, format!("bench/raw/cmd/{i}"))?
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow!("cmd subscriber: {e:?}"))?,
        });
    }
    let wake = event(&node, "bench/raw/wake".into())?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("wake listener: {e:?}"))?;
    let spin = Duration::from_micros(a.spin_us);

    // Handshake: every robot has opened its ports and subscribed to its neighbours.
    let mut hello = vec![false; n];
    let mut missing = n;
    while missing > 0 {
        for (i, p) in ports.iter().enumerate() {
            while let Ok(Some(s)) = p.cmd.receive() {
                if s.payload().flags & CMD_HELLO != 0 && !hello[i] {
                    hello[i] = true;
                    missing -= 1;
                }
            }
        }
        if missing > 0 {
            services::wait_for_notification(&wake, WORLD_WAIT);
            if started.elapsed() > Duration::from_secs(120)
                || ipc_types::lifecycle::termination_requested()
            {
                return Err(anyhow!("{missing} raw robots did not connect"));
            }
        }
    }
    let connected_ms = started.elapsed().as_secs_f64() * 1e3;
    let tick0 = near_table(&a.scenario)?;
    let links: u32 = tick0.iter().map(bits::count).sum();
    let replay = match &a.replay {
        Some(p) => replayed_near(&a.scenario, p)?,
        None => vec![tick0],
    };
    let distinct: usize = {
        let mut seen = vec![bits::EMPTY; n];
        for rows in &replay {
            for (s, r) in seen.iter_mut().zip(rows) {
                for (w, b) in s.iter_mut().zip(r) {
                    *w |= *b;
                }
            }
        }
        seen.iter().map(|r| bits::count(r) as usize).sum()
    };

    let mut pending = vec![false; n];
    let mut t0 = Instant::now();
    for k in 0..a.ticks {
        if k == a.warmup {
            t0 = Instant::now();
        }
        let near = &replay[(k as usize).min(replay.len() - 1)];
        for (i, p) in ports.iter().enumerate() {
            send_frame(p, i, k, 0, &near[i]);
            pending[i] = true;
        }
        let mut left = n;
        loop {
            for (i, p) in ports.iter().enumerate() {
                if !pending[i] {
                    continue;
                }
                while let Ok(Some(s)) = p.cmd.receive() {
                    if s.payload().tick == k && s.payload().flags & CMD_HELLO == 0 {
                        pending[i] = false;
                        left -= 1;
                    }
                }
            }
            if left == 0 {
                break;
            }
            // The fleet's own wait, so that the raw loop has the fleet's wake-up strategy.
            services::spin_then_wait(
                &wake,
                spin,
                || {
                    ports
                        .iter()
                        .zip(&pending)
                        .any(|(p, &w)| w && p.cmd.has_samples().unwrap_or(false))
                },
                WORLD_WAIT,
            );
            if ipc_types::lifecycle::termination_requested() {
                return Err(anyhow!("terminated"));
            }
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    for (i, p) in ports.iter().enumerate() {
        send_frame(p, i, a.ticks, SENSE_STOP, &bits::EMPTY);
    }
    let timed = a.ticks.saturating_sub(a.warmup);
    let doc = serde_json::json!({
        "robots": n,
        "ticks": timed,
        "seconds": secs,
        "ticks_per_s": timed as f64 / secs,
        "connected_ms": connected_ms,
        "links": links,
        "distinct_links": distinct,
        "replayed_ticks": a.replay.as_ref().map(|_| replay.len()),
        "world_rss_kib": crate::vm_hwm_kib(),
    });
    std::fs::write(&a.out, doc.to_string())
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    // Give the robots a moment to read the stop before the publishers go.
    std::thread::sleep(Duration::from_millis(100));
    Ok(())
}

/// The resolved scenario the supervisor wrote for the raw loop.
fn read_scenario(scenario: &Path) -> Result<Scenario> {
    let text = std::fs::read_to_string(scenario)
        .with_context(|| format!("cannot read {}", scenario.display()))?;
    toml::from_str(&text)
        .with_context(|| format!("{} is not a resolved scenario", scenario.display()))
}

/// The world's near table at tick 0: row i holds the robots i subscribes to.
fn near_table(scenario: &Path) -> Result<Vec<RobotBits>> {
    let s = read_scenario(scenario)?;
    let starts = s
        .start_states()
        .map_err(|p| anyhow!("no valid starts: {}", p.message))?;
    Ok(world::sim::Sim::new(&s, &starts).near().to_vec())
}

/// The near table of every tick of a recorded run (`trajectory.csv`, one row per robot and
/// tick, ticks in order) of `scenario`, computed as the fleet's world computes it.
fn replayed_near(scenario: &Path, trajectory: &Path) -> Result<Vec<Vec<RobotBits>>> {
    let s = read_scenario(scenario)?;
    let n = s.robots.count as usize;
    let csv = std::fs::read_to_string(trajectory)
        .with_context(|| format!("cannot read {}", trajectory.display()))?;
    let mut links = world::links::Links::new(&s.comms, n, s.robots.v_max, s.dt_s);
    let mut poses = vec![[0.0; 3]; n];
    let mut alive = vec![true; n];
    let mut out = Vec::new();
    let mut filled = 0;
    for (line_no, line) in csv.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || {
            anyhow!(
                "{}:{}: not a trajectory row",
                trajectory.display(),
                line_no + 1
            )
        };
        if f.len() < 9 {
            return Err(bad());
        }
        let i: usize = f[1].parse().map_err(|_| bad())?;
        if i != filled || i >= n {
            return Err(anyhow!(
                "{}:{}: robot {i} where robot {filled} was due (record_every must be 1)",
                trajectory.display(),
                line_no + 1
            ));
        }
        for (d, v) in poses[i].iter_mut().zip(&f[2..5]) {
            *d = v.parse().map_err(|_| bad())?;
        }
        alive[i] = f[8] == "1";
        filled += 1;
        if filled == n {
            links.update(&poses, &alive, &s.obstacles);
            out.push(links.near().to_vec());
            filled = 0;
        }
    }
    if out.is_empty() {
        return Err(anyhow!("{}: no complete tick", trajectory.display()));
    }
    Ok(out)
}

fn send_frame(p: &Port, i: usize, k: u64, flags: u32, near: &RobotBits) {
    if let Ok(sample) = p.sense.loan_uninit() {
        let mut f = SenseFrame::zeroed(i as u32);
        f.tick = k;
        f.flags = flags;
        f.near = *near;
        f.stamp_ns = monotonic_ns();
        let _ = sample.write_payload(f).send();
    }
    let _ = p.wake.notify();
}

/// Runs one raw robot until the world says stop.
pub fn robot(a: &RobotArgs) -> Result<()> {
    let n = a.robots;
    let me = a.robot.index();
    let near = near_table(&a.scenario)?;
    let hears: Vec<usize> = bits::iter(&near[me]).collect();
    let node = node(&a.run, n, &format!("robot/{me}"))?;
    let sense = pubsub::<SenseFrame>(&node, format!("bench/raw/sense/{me}"))?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("sense subscriber: {e:?}"))?;
    let sense_wake = event(&node, format!("bench/raw/sense/{me}"))?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("sense listener: {e:?}"))?;
    let cmd = pubsub::<Command>(&node, format!("bench/raw/cmd/{me}"))?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("cmd publisher: {e:?}"))?;
    let beacon = pubsub::<Beacon>(&node, format!("bench/raw/beacon/{me}"))?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("beacon publisher: {e:?}"))?;
    let world_wake = event(&node, "bench/raw/wake".into())?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("world notifier: {e:?}"))?;
    // Robot j's subscription and the last tick j was a candidate, as in robot::shell.
    let mut subs: Vec<Option<(Subscriber<Stock, Beacon, ()>, u64)>> =
        (0..n).map(|_| None).collect();
    let subscribe = |j: usize| -> Result<Subscriber<Stock, Beacon, ()>> {
        pubsub::<Beacon>(&node, format!("bench/raw/beacon/{j}"))?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("beacon subscriber {j}: {e:?}"))
    };
    for &j in &hears {
        subs[j] = Some((subscribe(j)?, 0));
    }
    let spin = Duration::from_micros(a.spin_us);
    let send_cmd = |tick: u64, flags: u32| {
        if let Ok(sample) = cmd.loan_uninit() {
            let mut c = Command::zeroed(me as u32);
            c.tick = tick;
            c.flags = flags;
            c.stamp_ns = monotonic_ns();
            let _ = sample.write_payload(c).send();
        }
        let _ = world_wake.notify();
    };
    let mut started = false;
    let mut last_heard = Instant::now();
    let mut last_hello = Instant::now();
    send_cmd(0, CMD_HELLO);
    let mut heard: Vec<Beacon> = Vec::with_capacity(hears.len() * 4);
    loop {
        services::spin_then_wait(
            &sense_wake,
            spin,
            || sense.has_samples().unwrap_or(false),
            ROBOT_WAIT,
        );
        let mut got = false;
        while let Ok(Some(s)) = sense.receive() {
            let f = *s.payload();
            drop(s);
            got = true;
            if f.flags & SENSE_STOP != 0 {
                return Ok(());
            }
            started = true;
            if a.follow {
                for (j, slot) in subs.iter_mut().enumerate() {
                    let Some((_, last_near)) = slot else { continue };
                    if bits::get(&f.near, j) {
                        *last_near = f.tick;
                    } else if f.tick.saturating_sub(*last_near) > UNSUBSCRIBE_AFTER_TICKS {
                        *slot = None;
                    }
                }
            }
            heard.clear();
            for (sub, _) in subs.iter().flatten() {
                while let Ok(Some(b)) = sub.receive() {
                    heard.push(*b.payload());
                }
            }
            if let Ok(sample) = beacon.loan_uninit() {
                let mut b = Beacon::zeroed(me as u32);
                b.tick = f.tick;
                b.seq = f.tick;
                b.stamp_ns = monotonic_ns();
                let _ = sample.write_payload(b).send();
            }
            send_cmd(f.tick, 0);
            // New subscriptions after the command, as the fleet robot opens them.
            if a.follow {
                for j in bits::iter(&f.near) {
                    if j != me && j < n && subs[j].is_none() {
                        subs[j] = Some((subscribe(j)?, f.tick));
                    }
                }
            }
        }
        if got {
            last_heard = Instant::now();
        } else {
            if !started && last_hello.elapsed() > Duration::from_millis(20) {
                last_hello = Instant::now();
                send_cmd(0, CMD_HELLO);
            }
            if last_heard.elapsed() > ROBOT_SILENCE {
                return Err(anyhow!("raw robot {me}: the raw world is gone"));
            }
        }
        if ipc_types::lifecycle::termination_requested() {
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::scenario::Topology;

    /// Two robots 2 m apart come within range at the second recorded tick: the replay gives
    /// each the other as a candidate from that tick on, as the world's near table does.
    #[test]
    fn a_replay_follows_the_near_table_as_the_robots_move() {
        let dir = std::env::temp_dir().join(format!("fleet-replay-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = Scenario::default();
        s.robots.count = 2;
        s.comms.topology = Topology::Range;
        s.comms.range_m = 0.5;
        s.obstacles.clear();
        let s = s.resolved();
        let scen = dir.join("s.toml");
        std::fs::write(&scen, toml::to_string(&s).unwrap()).unwrap();
        let traj = dir.join("trajectory.csv");
        std::fs::write(
            &traj,
            "sim_time_s,robot,x,y,theta,v,omega,light,alive\n\
             0,0,-1,0,0,0,0,0,1\n0,1,1,0,0,0,0,0,1\n\
             0.01,0,-0.2,0,0,0,0,0,1\n0.01,1,0.2,0,0,0,0,0,1\n",
        )
        .unwrap();
        let near = replayed_near(&scen, &traj).unwrap();
        assert_eq!(near.len(), 2);
        assert!(!bits::get(&near[0][0], 1) && !bits::get(&near[0][1], 0));
        assert!(bits::get(&near[1][0], 1) && bits::get(&near[1][1], 0));
        // A row out of order is refused, not guessed at.
        std::fs::write(
            &traj,
            "sim_time_s,robot,x,y,theta,v,omega,light,alive\n0,1,1,0,0,0,0,0,1\n",
        )
        .unwrap();
        assert!(replayed_near(&scen, &traj).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
