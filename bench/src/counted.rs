//! `counted-robot` and `counted-world`: the real robot and world shells
//! ([`robot::shell::run_with`], [`world::shell::run`]), run inside this binary so that its
//! counting allocator sees every allocation they make.
//!
//! `fleet bench alloc` puts two small scripts named `fleet-robot` and `fleet-world` into a
//! folder and points `FLEET_BIN_DIR` at it; each starts this binary with the real process's
//! arguments (so `ps` still shows `… counted-robot … --robot 3 …`). Both count per tick
//! through their shell's `Hooks` seam (`before_tick`): the allocations from the tick `warmup`
//! on, and a histogram of allocations per tick.

use std::path::PathBuf;

use anyhow::{Context, Result};
use ipc_types::ids::{RobotId, RunId};
use robot::shell::Hooks;

use ipc_types::alloc_count::Count;

/// `counted-robot`: the real robot's arguments, after `--report`.
#[derive(Debug, Clone, clap::Args)]
pub struct RobotArgs {
    /// Folder for the report (`robot-<i>-<incarnation>.json`).
    #[arg(long)]
    pub report: PathBuf,
    /// Tick frames to let pass before counting.
    #[arg(long, default_value_t = 50)]
    pub warmup: u64,
    /// The run this robot belongs to.
    #[arg(long)]
    pub run: RunId,
    /// This robot's id.
    #[arg(long)]
    pub robot: RobotId,
    /// The resolved scenario file the supervisor wrote.
    #[arg(long)]
    pub scenario: PathBuf,
    /// This is the robot's n-th restart.
    #[arg(long, default_value_t = 0)]
    pub restart: u32,
}

/// `counted-world`: the real world's arguments, after `--report`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldArgs {
    /// Folder for the report (`world.json`).
    #[arg(long)]
    pub report: PathBuf,
    /// Ticks to let pass before counting.
    #[arg(long, default_value_t = 50)]
    pub warmup: u64,
    /// The run this world belongs to.
    #[arg(long)]
    pub run: RunId,
    /// The resolved scenario file the supervisor wrote.
    #[arg(long)]
    pub scenario: PathBuf,
}

/// Per-tick allocation counts of this many or more share the last histogram bucket.
const HIST: usize = 64;

/// Allocations per tick, from the tick `warmup` on, counted between consecutive calls of the
/// shell's `before_tick` hook. Plain arrays: the hook itself must not allocate.
#[derive(Debug)]
struct PerTick {
    warmup: u64,
    start: Option<Count>,
    prev: Count,
    last: Count,
    ticks: u64,
    seen: u64,
    /// `hist[a]`: ticks with `a` allocations (the last bucket: `HIST - 1` or more).
    hist: [u64; HIST],
    max_per_tick: u64,
}

impl PerTick {
    fn new(warmup: u64) -> Self {
        Self {
            warmup,
            start: None,
            prev: Count::default(),
            last: Count::default(),
            ticks: 0,
            seen: 0,
            hist: [0; HIST],
            max_per_tick: 0,
        }
    }

    fn tick(&mut self) {
        let now = Count::now();
        let count = self.seen;
        self.seen += 1;
        if count == self.warmup {
            self.start = Some(now);
        } else if count > self.warmup && self.start.is_some() {
            let d = now.since(self.prev).allocs;
            self.hist[(d as usize).min(HIST - 1)] += 1;
            self.max_per_tick = self.max_per_tick.max(d);
            self.ticks = count - self.warmup;
            self.last = now;
        }
        self.prev = now;
    }

    /// The report: totals and the histogram as `{"allocations": ticks}`.
    fn report(&self) -> serde_json::Value {
        let counted = self.start.map(|s| self.last.since(s)).unwrap_or_default();
        let hist: serde_json::Map<String, serde_json::Value> = self
            .hist
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(a, &n)| {
                let key = if a == HIST - 1 {
                    format!("{a}+")
                } else {
                    a.to_string()
                };
                (key, n.into())
            })
            .collect();
        serde_json::json!({
            "warmup_ticks": self.warmup,
            "ticks": self.ticks,
            "allocs": counted.allocs,
            "bytes": counted.bytes,
            "per_tick_histogram": hist,
            "max_allocs_per_tick": self.max_per_tick,
            "process_allocs": Count::now().allocs,
            "rss_kib": crate::vm_hwm_kib(),
        })
    }
}

impl Hooks for PerTick {
    fn before_tick(&mut self, _tick: u64, _count: u64) {
        self.tick();
    }
}

impl world::shell::Hooks for PerTick {
    fn before_tick(&mut self, _tick: u64) {
        self.tick();
    }
}

/// Runs the real robot shell, counting.
pub fn robot(a: &RobotArgs) -> Result<()> {
    let args = robot::shell::Args {
        run: a.run.clone(),
        robot: a.robot,
        scenario: a.scenario.clone(),
        incarnation: a.restart,
    };
    let mut hooks = PerTick::new(a.warmup);
    let result = robot::shell::run_with(&args, &mut hooks);
    let mut doc = hooks.report();
    doc["robot"] = a.robot.index().into();
    doc["incarnation"] = a.restart.into();
    let path = a
        .report
        .join(format!("robot-{}-{}.json", a.robot.index(), a.restart));
    std::fs::write(&path, doc.to_string())
        .with_context(|| format!("cannot write {}", path.display()))?;
    result
}

/// Runs the real world shell, counting.
pub fn world(a: &WorldArgs) -> Result<()> {
    let args = world::shell::Args {
        run: a.run.clone(),
        scenario: a.scenario.clone(),
    };
    let mut hooks = PerTick::new(a.warmup);
    let result = world::shell::run_with(&args, &mut hooks);
    let doc = hooks.report();
    let path = a.report.join("world.json");
    std::fs::write(&path, doc.to_string())
        .with_context(|| format!("cannot write {}", path.display()))?;
    result
}
