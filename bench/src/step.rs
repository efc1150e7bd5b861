//! `step`: micro-benchmarks of the pure hot path, in one process and without iceoryx2.
//!
//! For one scenario (written by `fleet bench step`) and each controller kind, a closed loop
//! runs the way the fleet does per tick: the world's [`Sim::sense`] for every robot; every
//! robot's [`Controller::step`] on its frame and on the beacons its neighbours (those the
//! frame's link row lets through) sent the tick before; the commands into the sim; then
//! [`Sim::truth`] and [`Sim::step`]. It times the controller steps one by one and the world's
//! part as a whole, and counts the allocations of both after warm-up.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use ipc_types::bits;
use ipc_types::scenario::{ControllerKind, Scenario};
use ipc_types::world_to_robot::SenseFrame;
use ipc_types::world_to_supervisor::{RobotTruth, TruthHeader};
use robot::controller::{self, Controller, FixedClock, Neighbour, Params, Sense};
use world::sim::Sim;

use ipc_types::alloc_count::Count;

/// `step`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The (resolved) scenario to step.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Ticks to time.
    #[arg(long, default_value_t = 1000)]
    pub ticks: u64,
    /// Ticks run first and not timed.
    #[arg(long, default_value_t = 100)]
    pub warmup: u64,
    /// Where to write the result (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// The controllers to time, in this order (`fleet bench step` passes its `--controller`).
    #[arg(long, value_delimiter = ',', required = true, value_parser = parse_kind)]
    pub controller: Vec<ControllerKind>,
    /// Before each timed controller step, write one byte of every cache line of a buffer this
    /// many KiB large (0: off): the step then runs with cold caches and TLB.
    #[arg(long, default_value_t = 0)]
    pub evict_kib: u32,
}

fn parse_kind(s: &str) -> Result<ControllerKind, String> {
    ControllerKind::from_name(s).ok_or_else(|| format!("unknown controller {s:?}"))
}

/// The timings of one controller kind.
#[derive(Debug, Clone, Default)]
struct Timing {
    controller_ns: u128,
    world_ns: u128,
    steps: u64,
    ticks: u64,
    heard: u64,
    controller_allocs: u64,
    world_allocs: u64,
}

/// Runs the micro-benchmarks of one scenario for every controller kind.
pub fn run(a: &Args) -> Result<()> {
    let text = std::fs::read_to_string(&a.scenario)
        .with_context(|| format!("cannot read {}", a.scenario.display()))?;
    let base: Scenario = toml::from_str(&text)
        .with_context(|| format!("{} is not a resolved scenario", a.scenario.display()))?;
    let mut rows = Vec::new();
    for &kind in &a.controller {
        let mut s = base.clone();
        s.controller.kind = kind;
        let t = time_one(&s, a.warmup, a.ticks, a.evict_kib as usize * 1024)?;
        let n = s.robots.count as f64;
        rows.push(serde_json::json!({
            "controller": kind.as_str(),
            "robots": s.robots.count,
            "mean_neighbours": t.heard as f64 / t.steps.max(1) as f64,
            "controller_ns_per_robot": t.controller_ns as f64 / t.steps.max(1) as f64,
            "world_ns_per_robot": t.world_ns as f64 / (t.ticks.max(1) as f64 * n),
            "controller_allocs_per_tick": t.controller_allocs as f64 / t.ticks.max(1) as f64,
            "world_allocs_per_tick": t.world_allocs as f64 / t.ticks.max(1) as f64,
            "evict_kib": a.evict_kib,
        }));
    }
    std::fs::write(&a.out, serde_json::Value::Array(rows).to_string())
        .with_context(|| format!("cannot write {}", a.out.display()))
}

fn time_one(s: &Scenario, warmup: u64, ticks: u64, evict_bytes: usize) -> Result<Timing> {
    let n = s.robots.count as usize;
    let starts = s
        .start_states()
        .map_err(|p| anyhow!("no valid starts: {}", p.message))?;
    let mut sim = Sim::new(s, &starts);
    let cfg = s.controller.resolved();
    let mut ctrls: Vec<Box<dyn Controller>> = (0..n)
        .map(|i| {
            controller::build(&Params {
                id: i as u32,
                robots: n as u32,
                seed: s.seed,
                radius_m: s.robots.radius_m,
                v_max: s.robots.v_max,
                omega_max: s.robots.omega_max,
                init_speed: starts[i].speed,
                obstacles: s.obstacles.clone(),
                cfg: cfg.clone(),
                topology: s.comms.topology,
            })
        })
        .collect();
    let mut frames: Vec<SenseFrame> = (0..n).map(|i| SenseFrame::zeroed(i as u32)).collect();
    let mut last: Vec<Option<Neighbour>> = vec![None; n];
    let mut next: Vec<Option<Neighbour>> = vec![None; n];
    let mut heard: Vec<Neighbour> = Vec::with_capacity(n);
    let mut header = TruthHeader::new(n as u32);
    let mut truth = vec![RobotTruth::ZERO; n];
    let mut t = Timing::default();
    let mut evict = vec![0u8; evict_bytes];
    for k in 0..warmup + ticks {
        let timed = k >= warmup;
        let a0 = Count::now();
        let w0 = Instant::now();
        for (i, f) in frames.iter_mut().enumerate() {
            sim.sense(i, f);
        }
        let mut world_ns = w0.elapsed().as_nanos();
        let mut world_allocs = Count::now().since(a0).allocs;
        for i in 0..n {
            let f = &frames[i];
            heard.clear();
            for j in bits::iter(&f.links_in) {
                if let Some(b) = last[j] {
                    heard.push(b);
                }
            }
            let sense = Sense {
                tick: k,
                dt_s: s.dt_s,
                light_main: f.light_main,
                light_ref: f.light_ref,
                pose: f.pose,
                dead: &f.dead[..f.dead_count as usize],
                sensed: &f.sensed[..f.sensed_count as usize],
            };
            let clock = FixedClock(f.sim_time_s);
            for b in evict.iter_mut().step_by(64) {
                *b = b.wrapping_add(1);
            }
            std::hint::black_box(&mut evict);
            let c0 = Count::now();
            let s0 = Instant::now();
            let out = ctrls[i].step(&sense, &heard, &clock);
            let ns = s0.elapsed().as_nanos();
            let allocs = Count::now().since(c0).allocs;
            if timed {
                t.controller_ns += ns;
                t.controller_allocs += allocs;
                t.steps += 1;
                t.heard += heard.len() as u64;
            }
            next[i] = Some(Neighbour {
                id: i as u32,
                tick: k,
                pose: f.pose,
                velocity: [out.v, out.omega],
                light: out.light,
                estimate: out.estimate,
            });
            sim.set_command(i, out.v, out.omega);
            sim.set_telemetry(i, out.estimate, 0);
        }
        core::mem::swap(&mut last, &mut next);
        let a1 = Count::now();
        let w1 = Instant::now();
        sim.truth(&mut header, &mut truth);
        sim.step();
        world_ns += w1.elapsed().as_nanos();
        world_allocs += Count::now().since(a1).allocs;
        if timed {
            t.world_ns += world_ns;
            t.world_allocs += world_allocs;
            t.ticks += 1;
        }
    }
    Ok(t)
}
