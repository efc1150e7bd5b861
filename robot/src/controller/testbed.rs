//! A closed-loop test harness for the cooperative controllers: N robots in one process, no
//! IPC, the world reduced to what the controllers see.
//!
//! It reads the built-in scenarios, draws the starts with [`Scenario::start_states`], and
//! each tick gives every robot a sense frame — exact unicycle arcs; the quadratic field; the
//! ambient light A0(1 + g·p)(1 + m F(t)) + b(t) with an Ornstein–Uhlenbeck drift b and the
//! flicker F averaged over the sensor window ending at a seeded instant inside the tick; a
//! main sensor and a reference sensor `ref_offset_m` behind it with a per-robot gain
//! mismatch; independent Gaussian sensor noise; a noisy position — and the beacons every
//! other robot sent at the tick before (all-to-all). A liar's beacons carry the lie of
//! [`lie::fixed`]. It measures what SPEC §8 defines: the time from which every honest robot
//! stays within the goal radius, the normalised time, the smallest centre distance and the
//! contacts. Its noise draws use the world's seeded streams, keyed the same way, so a bench
//! run and a fleet run of one seed see the same noise; the fleet's world still differs in
//! details (start-up, sampling, IPC), so this harness is for regressions and for measuring
//! the controllers, not a substitute for `fleet sweep`.
//!
//! `FLEET_TESTBED_SEEDS=100 cargo test -p robot --lib testbed::tests::report -- --nocapture`
//! prints the table for more seeds; `FLEET_TESTBED_RUN="nm-ssc 7 5 1 1 6"` (controller,
//! robots, seed, cancellation 0/1, F, liar) with `FLEET_TESTBED_TRACE=50` (ticks between rows)
//! traces one run, and `FLEET_TESTBED_SET="gain=0,ref=0,k=3,on=heading,…"` overrides noise and
//! tunables for experiments (see [`setup`]).

use ipc_types::rng::{normal, uniform};
use ipc_types::scenario::{ControllerKind, Scenario};

use super::lie::{self, Told};
use super::safety::advance;
use super::{build, FixedClock, Neighbour, Params, Sense};

/// The seed paper's three-robot scenario, as the supervisor ships it.
pub fn paper(robots: u32) -> Scenario {
    let text = match robots {
        7 => include_str!("../../../supervisor/src/builtin/paper-7.toml"),
        _ => include_str!("../../../supervisor/src/builtin/paper-3.toml"),
    };
    let mut s: Scenario = toml::from_str(text).expect("the built-in scenario parses");
    s.robots.count = robots;
    s
}

/// The draws of the harness: the same seeded streams, keyed the same way, as the fleet's world
/// uses (`ipc_types::rng::stream`), so that a bench run and a fleet run of one seed see the
/// same noise and can be compared step by step.
mod stream {
    pub use ipc_types::rng::stream::{
        DRIFT, GAIN, POSITION, SAMPLE_TIME as SAMPLE, SENSOR_MAIN as MAIN, SENSOR_REF as REF,
    };
}

/// What one run measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunResult {
    /// SPEC §8 time_to_source_s.
    pub time_to_source: Option<f64>,
    /// SPEC §8 normalised_time.
    pub normalised: Option<f64>,
    /// Smallest centre distance over all ticks and pairs.
    pub min_pair: f64,
    /// Robot–robot contact events (a pair closer than r_i + r_j, counted when it begins).
    pub contacts: u32,
    /// Robot–obstacle contact events.
    pub obstacle_contacts: u32,
    /// The farthest honest robot from the source at the end.
    pub final_max_distance: f64,
}

/// Runs `scenario` (its controller, seed and noise) with robot `liar`, if any, lying
/// `fixed` about [2, −2] and the field's peak light (or `FLEET_TESTBED_LIE_LIGHT`).
pub fn run(scenario: &Scenario, liar: Option<u32>) -> RunResult {
    run_lying(scenario, liar, None)
}

/// [`run`], the liar telling light `light` where given.
pub fn run_lying(scenario: &Scenario, liar: Option<u32>, light: Option<f64>) -> RunResult {
    let s = scenario.resolved();
    let starts = s.start_states().expect("the starts can be drawn");
    let n = starts.len();
    let dt = s.dt_s;
    let seed = s.seed;
    let r = s.robots.radius_m;
    let (v_max, w_max) = (s.robots.v_max, s.robots.omega_max);
    let mut ctl: Vec<_> = (0..n)
        .map(|i| {
            build(&Params {
                id: i as u32,
                robots: n as u32,
                seed,
                radius_m: r,
                v_max,
                omega_max: w_max,
                init_speed: starts[i].speed,
                obstacles: s.obstacles.clone(),
                cfg: s.controller.clone(),
                topology: s.comms.topology,
            })
        })
        .collect();
    let nz = &s.noise;
    let field = &s.field;
    let gain: Vec<f64> = (0..n)
        .map(|i| nz.gain_mismatch_std * normal(seed, stream::GAIN, i as u64, 0, 0))
        .collect();
    let decay = (-dt / nz.drift_tau_s).exp();
    let kick = nz.drift_std * (1.0 - decay * decay).sqrt();
    let mut drift = nz.drift_std * normal(seed, stream::DRIFT, 0, 0, 0);
    let ambient = |p: [f64; 2], flicker: f64, drift: f64| {
        let g = nz.ambient_gradient;
        nz.ambient_level * (1.0 + g[0] * p[0] + g[1] * p[1]) * (1.0 + nz.flicker_depth * flicker)
            + drift
    };
    let flicker = |t: f64| {
        let k = core::f64::consts::TAU * nz.flicker_hz;
        let w = nz.sensor_window_s;
        if w > 0.0 {
            ((k * (t - w)).cos() - (k * t).cos()) / (k * w)
        } else {
            (k * t).sin()
        }
    };
    let honest = |i: usize| liar != Some(i as u32);
    let source = field.source;
    let dist = |p: [f64; 3]| (p[0] - source[0]).hypot(p[1] - source[1]);
    let goal = s.goal.radius_m;
    // The lie of scripts/results.sh is light 10.0; by default the testbed's is the peak value.
    let light_lie = light
        .or_else(|| {
            std::env::var("FLEET_TESTBED_LIE_LIGHT")
                .ok()
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or_else(|| field.peak_value());
    let lie = lie::fixed([2.0, -2.0], light_lie);

    let mut pose: Vec<[f64; 3]> = starts.iter().map(|st| st.pose).collect();
    let r0 = pose.iter().map(|p| dist(*p)).fold(0.0, f64::max);
    let mut beacons: Vec<Neighbour> = Vec::with_capacity(n);
    let mut next: Vec<Neighbour> = Vec::with_capacity(n);
    let mut heard: Vec<Neighbour> = Vec::with_capacity(n);
    let mut touching = vec![false; n * n];
    let mut touching_obstacle = vec![false; n * s.obstacles.len()];
    let mut result = RunResult {
        time_to_source: None,
        normalised: None,
        min_pair: f64::INFINITY,
        contacts: 0,
        obstacle_contacts: 0,
        final_max_distance: 0.0,
    };
    let mut last_out: Option<u64> = None;
    let ticks = s.ticks();
    let trace: Option<u64> = std::env::var("FLEET_TESTBED_TRACE")
        .ok()
        .and_then(|v| v.parse().ok());
    for k in 0..=ticks {
        // Contacts and the goal at tick k.
        for i in 0..n {
            for j in i + 1..n {
                let d = (pose[i][0] - pose[j][0]).hypot(pose[i][1] - pose[j][1]);
                result.min_pair = result.min_pair.min(d);
                let t = d < 2.0 * r;
                if t && !touching[i * n + j] {
                    result.contacts += 1;
                }
                touching[i * n + j] = t;
            }
            for (o, ob) in s.obstacles.iter().enumerate() {
                let t = ob.signed_distance([pose[i][0], pose[i][1]]) < r;
                if t && !touching_obstacle[i * s.obstacles.len() + o] {
                    result.obstacle_contacts += 1;
                }
                touching_obstacle[i * s.obstacles.len() + o] = t;
            }
            if honest(i) && dist(pose[i]) > goal {
                last_out = Some(k);
            }
        }
        if k == ticks {
            break;
        }
        // Sense, step, beacon.
        let t = k as f64 * dt;
        next.clear();
        let mut cmds = vec![[0.0; 2]; n];
        for i in 0..n {
            let (sn, cs) = pose[i][2].sin_cos();
            let off = s.robots.sensor_offset_m;
            let main_at = [pose[i][0] + off * cs, pose[i][1] + off * sn];
            let ref_at = [
                main_at[0] - nz.ref_offset_m * cs,
                main_at[1] - nz.ref_offset_m * sn,
            ];
            let ts = (k as f64 - uniform(seed, stream::SAMPLE, i as u64, k, 0)) * dt;
            let fl = flicker(ts);
            let main = field.value(main_at)
                + ambient(main_at, fl, drift)
                + nz.sensor_std * normal(seed, stream::MAIN, i as u64, k, 0);
            let reference = (1.0 + gain[i]) * ambient(ref_at, fl, drift)
                + nz.sensor_std * normal(seed, stream::REF, i as u64, k, 0);
            let measured = [
                pose[i][0] + nz.position_std_m * normal(seed, stream::POSITION, i as u64, k, 0),
                pose[i][1] + nz.position_std_m * normal(seed, stream::POSITION, i as u64, k, 1),
                pose[i][2],
            ];
            heard.clear();
            heard.extend(beacons.iter().filter(|b| b.id != i as u32).copied());
            let sense = Sense {
                tick: k,
                dt_s: dt,
                light_main: main,
                light_ref: reference,
                pose: measured,
                dead: &[],
                sensed: &[],
            };
            let out = ctl[i].step(&sense, &heard, &FixedClock(t));
            if trace.is_some_and(|e| k % e == 0) {
                eprintln!(
                    "t {t:5.2} robot {i} pose [{:6.3}, {:6.3}, {:6.2}] r {:5.3} J {:7.3} v {:6.3} w {:6.3} est {:?}",
                    pose[i][0], pose[i][1], pose[i][2], dist(pose[i]), out.light, out.v, out.omega,
                    out.estimate.map(|e| [(e[0] * 1000.0).round() / 1000.0, (e[1] * 1000.0).round() / 1000.0])
                );
            }
            assert!(
                out.v.is_finite() && out.omega.is_finite(),
                "robot {i} at tick {k}: {out:?}"
            );
            let v = out.v.clamp(-v_max, v_max);
            let w = out.omega.clamp(-w_max, w_max);
            cmds[i] = [v, w];
            let told = if honest(i) {
                Told {
                    light: out.light,
                    estimate: out.estimate,
                }
            } else {
                lie
            };
            next.push(Neighbour {
                id: i as u32,
                tick: k,
                pose: measured,
                velocity: [v, w],
                light: told.light,
                estimate: told.estimate,
            });
        }
        std::mem::swap(&mut beacons, &mut next);
        for i in 0..n {
            pose[i] = advance(pose[i], cmds[i][0], cmds[i][1], dt);
        }
        drift = drift * decay + kick * normal(seed, stream::DRIFT, k + 1, 0, 0);
    }
    result.final_max_distance = (0..n)
        .filter(|&i| honest(i))
        .map(|i| dist(pose[i]))
        .fold(0.0, f64::max);
    let inside_at_end = result.final_max_distance <= goal;
    if inside_at_end {
        let t = last_out.map_or(0.0, |k| (k + 1) as f64 * dt);
        result.time_to_source = Some(t);
        result.normalised = Some(t * v_max / r0);
    }
    result
}

/// What a sweep over seeds measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// Runs.
    pub runs: usize,
    /// Runs in which every honest robot reached the source and stayed.
    pub successes: usize,
    /// Median normalised time over the successful runs.
    pub median_normalised: Option<f64>,
    /// 90th percentile of the normalised time over the successful runs.
    pub p90_normalised: Option<f64>,
    /// Smallest centre distance over all runs.
    pub min_pair: f64,
    /// Robot–robot contacts over all runs.
    pub contacts: u32,
    /// Robot–obstacle contacts over all runs.
    pub obstacle_contacts: u32,
    /// The seeds that failed.
    pub failed: Vec<u64>,
}

impl Sweep {
    /// successes / runs.
    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.runs.max(1) as f64
    }
}

/// Runs `base` for every seed of `seeds`.
pub fn sweep(base: &Scenario, seeds: impl Iterator<Item = u64>, liar: Option<u32>) -> Sweep {
    sweep_lying(base, seeds, liar, None)
}

/// [`sweep`], the liar telling light `light` where given ([`run_lying`]).
pub fn sweep_lying(
    base: &Scenario,
    seeds: impl Iterator<Item = u64>,
    liar: Option<u32>,
    light: Option<f64>,
) -> Sweep {
    let mut times = Vec::new();
    let mut out = Sweep {
        runs: 0,
        successes: 0,
        median_normalised: None,
        p90_normalised: None,
        min_pair: f64::INFINITY,
        contacts: 0,
        obstacle_contacts: 0,
        failed: Vec::new(),
    };
    for seed in seeds {
        let mut s = base.clone();
        s.seed = seed;
        let r = run_lying(&s, liar, light);
        out.runs += 1;
        out.min_pair = out.min_pair.min(r.min_pair);
        out.contacts += r.contacts;
        out.obstacle_contacts += r.obstacle_contacts;
        match r.normalised {
            Some(t) => {
                out.successes += 1;
                times.push(t);
            }
            None => out.failed.push(seed),
        }
    }
    times.sort_by(f64::total_cmp);
    let pick = |q: f64| {
        times
            .get(((times.len() as f64 - 1.0) * q).round() as usize)
            .copied()
    };
    out.median_normalised = pick(0.5);
    out.p90_normalised = pick(0.9);
    out
}

/// A scenario for the harness: paper-3 or paper-7 with `kind` and the given switches.
pub fn setup(robots: u32, kind: ControllerKind, cancel: bool, f: u32) -> Scenario {
    let mut s = paper(robots);
    s.controller.kind = kind;
    s.controller.noise_cancellation = cancel;
    s.controller.resilience_f = f;
    experiment(&mut s);
    if kind != ControllerKind::NmSsc {
        // paper-3 and paper-7 set nm-ssc's dither; other controllers take their own defaults.
        s.controller.dither_amplitude = None;
        s.controller.dither_omega = None;
        s.controller.dither_offset = None;
    }
    s
}

/// The scenario file at `path` (as `fleet sweep FILE` reads it) with controller `kind`.
pub fn from_file(path: &str, kind: ControllerKind) -> Scenario {
    let text = std::fs::read_to_string(path).expect("the scenario file can be read");
    let mut s: Scenario = toml::from_str(&text).expect("the scenario file parses");
    s.controller.kind = kind;
    experiment(&mut s);
    s
}

/// Applies the overrides of `FLEET_TESTBED_SET` (experiments).
fn experiment(s: &mut Scenario) {
    if let Ok(set) = std::env::var("FLEET_TESTBED_SET") {
        // Experiments: "gain=0,ref=0.05,pos=0,drift=0,flicker=0,std=0.02".
        for kv in set.split(',') {
            let Some((k, v)) = kv.split_once('=') else {
                continue;
            };
            if k == "on" {
                s.controller.dither_on = if v == "heading" {
                    ipc_types::scenario::DitherOn::Heading
                } else {
                    ipc_types::scenario::DitherOn::Speed
                };
                continue;
            }
            let v: f64 = v.parse().unwrap();
            match k {
                "gain" => s.noise.gain_mismatch_std = v,
                "ref" => s.noise.ref_offset_m = v,
                "pos" => s.noise.position_std_m = v,
                "drift" => s.noise.drift_std = v,
                "flicker" => s.noise.flicker_depth = v,
                "std" => s.noise.sensor_std = v,
                "amb" => s.noise.ambient_level = v,
                "mem" => s.controller.fit_memory_m = Some(v),
                "ell" => s.controller.lookahead_m = Some(v),
                "k" => s.controller.consensus_gain = Some(v),
                "tau" => s.controller.estimate_tau_s = Some(v),
                "gamma" => s.controller.cbf_gamma = Some(v),
                _ => panic!("unknown {k}"),
            }
        }
    }
}

/// The counting allocator, so that a test can check that a controller's step allocates
/// nothing (it forwards every call to the system allocator).
#[global_allocator]
static ALLOCATOR: ipc_types::alloc_count::Counting = ipc_types::alloc_count::Counting;

#[cfg(test)]
mod tests {
    use super::*;

    const SEEDS: u64 = 20;

    fn seeds() -> impl Iterator<Item = u64> {
        1..=SEEDS
    }

    fn show(name: &str, w: &Sweep) {
        eprintln!(
            "{name:<34} success {:>3}/{:<3} median {:>6} p90 {:>6} min pair {:.3} contacts {} obstacle {} failed {:?}",
            w.successes,
            w.runs,
            w.median_normalised.map_or("-".into(), |t| format!("{t:.3}")),
            w.p90_normalised.map_or("-".into(), |t| format!("{t:.3}")),
            w.min_pair,
            w.contacts,
            w.obstacle_contacts,
            w.failed
        );
    }

    fn assert_safe(name: &str, w: &Sweep) {
        show(name, w);
        assert_eq!(w.contacts, 0, "{name}: robot contacts");
        assert_eq!(w.obstacle_contacts, 0, "{name}: obstacle contacts");
        assert!(w.min_pair >= 0.1, "{name}: {}", w.min_pair);
    }

    #[test]
    fn nm_ssc_brings_paper_3_to_the_source_without_contacts() {
        let w = sweep(&setup(3, ControllerKind::NmSsc, true, 1), seeds(), None);
        assert_safe("nm-ssc paper-3", &w);
        assert!(w.success_rate() >= 0.95, "{w:?}");
    }

    #[test]
    fn gradient_brings_paper_3_to_the_source_fast_without_contacts() {
        let w = sweep(&setup(3, ControllerKind::Gradient, true, 1), seeds(), None);
        assert_safe("gradient paper-3", &w);
        assert!(w.success_rate() >= 0.95, "{w:?}");
        assert!(w.median_normalised.unwrap() <= 1.5, "{w:?}");
    }

    #[test]
    fn nm_ssc_and_gradient_bring_paper_7_to_the_source_without_contacts() {
        for kind in [ControllerKind::NmSsc, ControllerKind::Gradient] {
            let w = sweep(&setup(7, kind, true, 1), seeds(), None);
            assert_safe(&format!("{} paper-7", kind.as_str()), &w);
            assert!(w.success_rate() >= 0.95, "{kind:?}: {w:?}");
        }
    }

    /// gradient's way round the map (`route.rs`): behind a long wall, without it, no run of
    /// these reached the source in the fleet (docs/results.md).
    #[test]
    fn gradient_tells_a_liar_among_four_that_all_hear_each_other() {
        // Four readings a tick, 3 + F: one tick's residuals cannot tell the liar (robot 2,
        // light 10 as in scripts/results.sh), the running fit can. Before it did, seeds 1..10
        // gave 1 success of 10.
        let path = format!(
            "{}/../scenarios/corner-lamp-4.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        let s = from_file(&path, ControllerKind::Gradient);
        let resilient = sweep_lying(&s, 1..=10, Some(2), Some(10.0));
        assert_safe("gradient corner-lamp-4 liar F=1", &resilient);
        assert!(resilient.success_rate() >= 0.6, "{resilient:?}");
        let mut naive = s.clone();
        naive.controller.resilience_f = 0;
        let naive = sweep_lying(&naive, 1..=10, Some(2), Some(10.0));
        assert!(
            naive.success_rate() <= resilient.success_rate() - 0.5,
            "F=1 {resilient:?}\nF=0 {naive:?}"
        );
    }

    #[test]
    fn gradient_goes_round_long_walls_without_contacts() {
        for file in ["wall-lamp-5", "dark-quad-6"] {
            let path = format!("{}/../scenarios/{file}.toml", env!("CARGO_MANIFEST_DIR"));
            let w = sweep(&from_file(&path, ControllerKind::Gradient), 1..=10, None);
            assert_safe(&format!("gradient {file}"), &w);
            assert!(w.success_rate() >= 0.9, "{file}: {w:?}");
        }
    }

    #[test]
    fn noise_cancellation_beats_the_door_light() {
        let with = sweep(&setup(3, ControllerKind::NmSsc, true, 1), seeds(), None);
        let without = sweep(&setup(3, ControllerKind::NmSsc, false, 1), seeds(), None);
        show("nm-ssc paper-3 cancelled", &with);
        show("nm-ssc paper-3 uncancelled", &without);
        assert!(
            with.success_rate() >= without.success_rate() + 0.3,
            "with {with:?}\nwithout {without:?}"
        );
    }

    #[test]
    fn one_fixed_liar_is_harmless_with_f_one_and_harmful_with_f_zero() {
        for kind in [ControllerKind::NmSsc, ControllerKind::Gradient] {
            let resilient = sweep(&setup(7, kind, true, 1), seeds(), Some(6));
            let naive = sweep(&setup(7, kind, true, 0), seeds(), Some(6));
            show(&format!("{} paper-7 liar F=1", kind.as_str()), &resilient);
            show(&format!("{} paper-7 liar F=0", kind.as_str()), &naive);
            assert_safe(&format!("{} paper-7 liar F=1", kind.as_str()), &resilient);
            assert!(resilient.success_rate() >= 0.95, "{kind:?}: {resilient:?}");
            assert!(
                naive.success_rate() <= resilient.success_rate() - 0.5,
                "{kind:?}: F=1 {resilient:?}\nF=0 {naive:?}"
            );
        }
    }

    #[test]
    fn a_control_step_allocates_nothing() {
        // The counter counts.
        let before = ipc_types::alloc_count::thread_count();
        let v = std::hint::black_box(vec![1u8; 3]);
        assert!(ipc_types::alloc_count::thread_count() > before && v.len() == 3);
        for kind in [ControllerKind::NmSsc, ControllerKind::Gradient] {
            let s = setup(7, kind, true, 1).resolved();
            let starts = s.start_states().unwrap();
            let n = starts.len();
            let mut ctl: Vec<_> = (0..n)
                .map(|i| {
                    build(&Params {
                        id: i as u32,
                        robots: n as u32,
                        seed: 1,
                        radius_m: 0.05,
                        v_max: 2.0,
                        omega_max: 6.0,
                        init_speed: 0.3,
                        obstacles: s.obstacles.clone(),
                        cfg: s.controller.clone(),
                        topology: s.comms.topology,
                    })
                })
                .collect();
            let mut pose: Vec<[f64; 3]> = starts.iter().map(|st| st.pose).collect();
            let mut beacons: Vec<Neighbour> = Vec::with_capacity(n);
            let mut heard: Vec<Neighbour> = Vec::with_capacity(n);
            let mut next: Vec<Neighbour> = Vec::with_capacity(n);
            let dead = [[0.9, -1.2, 0.05]];
            let mut allocations = 0;
            for k in 0..400u64 {
                next.clear();
                for i in 0..n {
                    heard.clear();
                    heard.extend(beacons.iter().filter(|b| b.id != i as u32).copied());
                    let z = s.field.value([pose[i][0], pose[i][1]]);
                    let sense = Sense {
                        tick: k,
                        dt_s: 0.01,
                        light_main: z + 2.0,
                        light_ref: 2.0,
                        pose: pose[i],
                        dead: &dead,
                        sensed: &[],
                    };
                    let before = ipc_types::alloc_count::thread_count();
                    let out = ctl[i].step(&sense, &heard, &FixedClock(k as f64 * 0.01));
                    // The first steps may size what they keep; after that, nothing.
                    if k >= 10 {
                        allocations += ipc_types::alloc_count::thread_count() - before;
                    }
                    next.push(Neighbour {
                        id: i as u32,
                        tick: k,
                        pose: pose[i],
                        velocity: [out.v, out.omega],
                        light: if i == 6 { 10.0 } else { out.light },
                        estimate: if i == 6 {
                            Some([2.0, -2.0])
                        } else {
                            out.estimate
                        },
                    });
                    pose[i] = advance(pose[i], out.v, out.omega, 0.01);
                }
                std::mem::swap(&mut beacons, &mut next);
            }
            assert_eq!(allocations, 0, "{kind:?}");
        }
    }

    /// Prints the table for `FLEET_TESTBED_SEEDS` seeds (default: a handful, so the suite
    /// stays quick); asserts only that the runs completed.
    #[test]
    fn trace() {
        let Ok(what) = std::env::var("FLEET_TESTBED_RUN") else {
            return;
        };
        // "kind robots seed cancel f liar"
        let w: Vec<&str> = what.split_whitespace().collect();
        let kind = if w[0] == "gradient" {
            ControllerKind::Gradient
        } else {
            ControllerKind::NmSsc
        };
        let mut s = setup(
            w[1].parse().unwrap(),
            kind,
            w[3] == "1",
            w[4].parse().unwrap(),
        );
        s.seed = w[2].parse().unwrap();
        let liar = w.get(5).and_then(|v| v.parse().ok());
        eprintln!("{:?}", run(&s, liar));
    }

    /// `FLEET_TESTBED_FILE="a.toml b.toml"` with `FLEET_TESTBED_KIND` (nm-ssc | gradient) and
    /// `FLEET_TESTBED_SEEDS` (default 8) prints a sweep of each file; `FLEET_TESTBED_SEED=N`
    /// runs that seed only (with `FLEET_TESTBED_TRACE` to trace it); `FLEET_TESTBED_LIAR=K`
    /// makes robot K lie ([`lie::fixed`]).
    #[test]
    fn files() {
        let Ok(files) = std::env::var("FLEET_TESTBED_FILE") else {
            return;
        };
        let kind = match std::env::var("FLEET_TESTBED_KIND").as_deref() {
            Ok("gradient") => ControllerKind::Gradient,
            _ => ControllerKind::NmSsc,
        };
        let n: u64 = std::env::var("FLEET_TESTBED_SEEDS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(8);
        let one: Option<u64> = std::env::var("FLEET_TESTBED_SEED")
            .ok()
            .and_then(|v| v.parse().ok());
        let liar: Option<u32> = std::env::var("FLEET_TESTBED_LIAR")
            .ok()
            .and_then(|v| v.parse().ok());
        for path in files.split_whitespace() {
            let s = from_file(path, kind);
            match one {
                Some(seed) => {
                    let mut s = s;
                    s.seed = seed;
                    eprintln!("{path} seed {seed}: {:?}", run(&s, liar));
                }
                None => show(
                    &format!("{} {path}", kind.as_str()),
                    &sweep(&s, 1..=n, liar),
                ),
            }
        }
    }

    #[test]
    fn report() {
        let n: u64 = std::env::var("FLEET_TESTBED_SEEDS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(2);
        use ControllerKind::{Gradient, NmSsc};
        // (name, robots, controller, noise cancellation, F, liar)
        type Row = (&'static str, u32, ControllerKind, bool, u32, Option<u32>);
        let rows: [Row; 10] = [
            ("nm-ssc paper-3", 3, NmSsc, true, 1, None),
            ("nm-ssc paper-3 uncancelled", 3, NmSsc, false, 1, None),
            ("gradient paper-3", 3, Gradient, true, 1, None),
            ("gradient paper-3 uncancelled", 3, Gradient, false, 1, None),
            ("nm-ssc paper-7", 7, NmSsc, true, 1, None),
            ("gradient paper-7", 7, Gradient, true, 1, None),
            ("nm-ssc paper-7 liar F=1", 7, NmSsc, true, 1, Some(6)),
            ("nm-ssc paper-7 liar F=0", 7, NmSsc, true, 0, Some(6)),
            ("gradient paper-7 liar F=1", 7, Gradient, true, 1, Some(6)),
            ("gradient paper-7 liar F=0", 7, Gradient, true, 0, Some(6)),
        ];
        for (name, robots, kind, cancel, f, liar) in rows {
            let w = sweep(&setup(robots, kind, cancel, f), 1..=n, liar);
            show(name, &w);
            assert_eq!(w.runs as u64, n);
        }
    }
}
