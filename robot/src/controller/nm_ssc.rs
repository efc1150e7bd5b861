//! `nm-ssc`: the seed paper's new modified source-seeking control as this project reads it
//! (docs/controllers.md): the ESC loop of [`esc`](super::esc) with (1) a per-robot modified
//! dither that shrinks as the gradient does, (2) balanced-detector noise cancellation,
//! (3) W-MSR resilient consensus on a shared source estimate that pulls the team together,
//! and (4) the CBF safety filter.
//!
//! 1. The modified dither is d_i(t) = D_i(t) + A_i(t) sin(ω t + φ_i), starting from
//!    D = `dither_offset`, A = `dither_amplitude`, ω = `dither_omega` (the paper's reference
//!    signal 0.5 + 1.5 sin(πt)), φ_i seeded per robot. D_i and A_i — and with them the
//!    demodulation gain and the constant turn ω0 that sweeps the dither's direction — are the
//!    initial values times a shrink factor σ_i ∈ [0, 1] that falls with the robot's gradient:
//!    σ_i = clamp((|ĝ|/2|ĉ| − d_slot − 3 cm)/(A/ω), 0, 1) ([`shrink`]). |ĝ|/2|ĉ| is the
//!    gradient in metres (the distance to the peak it implies, from the robot's own fit of
//!    the field, see 3.); d_slot is how far from the shared estimate the robot's slot in the
//!    team's formation lies (a crowd cannot all sit on one point); A/ω is how far the initial
//!    dither moves the robot. So the dither fades as the robot closes in and is off once it
//!    is where it should be: it stops instead of circling. A robot that has stopped (σ = 0)
//!    starts again only if its gradient says it is 15 cm beyond its slot.
//!    `dither_on = "speed"` (the default, the paper's Figure 3 text): v = σ(D + A sin ψ −
//!    c ξ cos ψ), θ' = σ ω0. `"heading"` (the paper's Eq. 8): v = σD, θ' = σ(A − c ξ) sin ψ.
//! 2. J = light_main − light_ref with `noise_cancellation`, else light_main. The washout
//!    ξ = J − ν is the ESC's; the same J goes into the fit and the beacon.
//! 3. Each robot fits an isotropic quadratic (with a heading term for the detector's
//!    baseline) to its own readings along its own path ([`QuadFit`], forgetting with travel
//!    over `fit_memory_m`) — with `controller.lamp_form`, twice: to J as it is, and to J in
//!    the form a point lamp makes a quadratic ([`lamp_form`]), taking the fit of the two whose
//!    residuals are the smaller ([`FitShape`]); the fit's well-determined peak, where the
//!    full quadratic places it too ([`QuadFit::peak_of_any_shape`]), is its own source
//!    estimate. Its
//!    share of the team estimate follows W-MSR over the neighbours' reported shares, pulled
//!    towards its own estimate with time constant `estimate_tau_s`, less for a vaguer fit
//!    ([`SharedEstimate`], [`innovation`]). The robot is pulled, with gain `consensus_gain`,
//!    to its slot of the team's formation round the shared estimate ([`Formation`]), by the
//!    way round the map's obstacles where the straight line is blocked ([`Route`], not in the
//!    paper); the pull is added to the ESC command as a velocity of the control point. A robot with no
//!    estimate at all, on a field flat to its own fit, stays within hearing of the team and
//!    climbs the team's slope with it ([`NmSsc::gather`]). A robot with no slot whose own
//!    fit's slope leads into an obstacle takes the way round it instead of the ESC climb, as
//!    gradient's lone robot does; a robot that has heard nobody for [`LONELY_S`] and has no
//!    peak of its own takes no slot from the estimate it holds and dithers at full size. A
//!    robot that hears fewer than 2F + 1, so that W-MSR can never give it a value, with no
//!    estimate and no peak, is pulled to a neighbour's estimate on probation, which it tests
//!    with its own readings and does not report ([`NmSsc::probation`]).
//! 4. The sum passes the safety filter ([`SafetyFilter`]) before it becomes (v, ω).

use std::f64::consts::FRAC_1_SQRT_2;

use ipc_types::scenario::DitherOn;

use super::esc::phase;
use ipc_types::MAX_ROBOTS;

use super::gradient::{
    clamp_norm, deadband, fit_plane, lone_climb_round, min_eigen_2x2, trim, Formation, Fresh,
    NoiseLevel, OwnHistory, Plane, QuadFit, DEADBAND_M, HISTORY, MISFIT_RATIO, OWN, TRACK_Z,
};
use super::route::Route;
use super::safety::{SafetyFilter, SILENT_AFTER_TICKS};
use super::wmsr::{innovation, Dedup, SharedEstimate};
use super::{Clock, Controller, Neighbour, Output, Params, Sense};

/// The modified dither's shrink factor σ for an `excess` gradient of so many metres (|ĝ|/2|ĉ|
/// less the distance of the robot's slot from the estimate), a dither `reach` (A/ω) and a
/// `dead` zone within which the dither is off.
pub fn shrink(excess: f64, reach: f64, dead: f64) -> f64 {
    if !excess.is_finite() {
        return 1.0;
    }
    ((excess - dead) / reach.max(1e-9)).clamp(0.0, 1.0)
}

/// The reading at which [`lamp_form`] has slope 1: readings near it keep their scale.
pub const LAMP_J0: f64 = 10.0;

/// Readings below this are taken as this in [`lamp_form`] (J^(−2/3) has no floor at 0).
pub const LAMP_FLOOR: f64 = 0.05;

/// The raw fit replaces the lamp form's once its residual variance (per degree of freedom, in
/// the units of J) is below this share of the lamp form's.
pub const RAW_SWITCH_RATIO: f64 = 0.7;

/// The lamp form's fit replaces the raw one once its residual variance (per degree of freedom,
/// in the units of J) is below this share of the raw fit's. A lamp's readings are an exact
/// paraboloid in the form and leave it only the noise, while a quadratic fit of them misses
/// their steep top; but a gaussian's are no paraboloid in either form, and in the lamp form they
/// leave about 0.4–0.8 of the raw fit's misfit (0.44 by its fourth-order term at the peak, more
/// away from it): with [`RAW_SWITCH_RATIO`] robots on a gaussian took the lamp form, sure of
/// peaks 0.1–0.2 m apart (docs/results.md, stops 34 and 35).
pub const LAMP_SWITCH_RATIO: f64 = 0.15;

/// The lamp form is taken only where the own reading is at least this many times its noise
/// σ: in the dark J^(−2/3) is mostly noise, and the floor, which flattens the noisiest
/// readings, makes its fit look better than it is.
pub const LAMP_MIN_SNR: f64 = 100.0;

/// A reading J in the form a point lamp makes an exact quadratic: by the cosine law
/// S = I·h0 / (d² + h0²)^(3/2), so S^(−2/3) = (d² + h0²) / (I·h0)^(2/3), a paraboloid in the
/// position, with its peak at the lamp. The map is −(3/2)·J0^(5/3)·J^(−2/3), increasing in J
/// (so the peak stays the peak) and of slope 1 at J = [`LAMP_J0`]. A quadratic fitted to raw
/// readings cannot follow a lamp's steep top to the sensor's noise: its misfit makes the
/// neighbours' readings "contradict" it and the fit is forgotten as fast as at full speed
/// (docs/controllers.md §3 step 3, docs/results.md stop 34).
pub fn lamp_form(j: f64) -> f64 {
    -1.5 * LAMP_J0.powf(5.0 / 3.0) * j.max(LAMP_FLOOR).powf(-2.0 / 3.0)
}

/// The slope of [`lamp_form`] at `j`: (J0/J)^(5/3) (clamped as the form is). A noise σ in J
/// is about σ times this in the lamp form.
pub fn lamp_slope(j: f64) -> f64 {
    (LAMP_J0 / j.max(LAMP_FLOOR)).powf(5.0 / 3.0)
}

/// Which form of the readings nm-ssc's fit in use holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitShape {
    /// J as it is: exact for a quadratic field.
    Raw,
    /// [`lamp_form`] of J: exact for a point lamp.
    Lamp,
}

impl FitShape {
    /// The other form.
    fn other(self) -> FitShape {
        match self {
            FitShape::Raw => FitShape::Lamp,
            FitShape::Lamp => FitShape::Raw,
        }
    }

    /// The share of this form's residual variance below which the other form's fit replaces
    /// it: [`LAMP_SWITCH_RATIO`] into the lamp form, [`RAW_SWITCH_RATIO`] back.
    fn leave_ratio(self) -> f64 {
        match self {
            FitShape::Raw => LAMP_SWITCH_RATIO,
            FitShape::Lamp => RAW_SWITCH_RATIO,
        }
    }

    /// A residual variance of a fit in this form, in the units of J, for readings whose
    /// [`lamp_slope`]s have the mean square `slope2`.
    fn in_units_of_j(self, var: f64, slope2: f64) -> f64 {
        match self {
            FitShape::Raw => var,
            FitShape::Lamp => var / slope2,
        }
    }
}

/// `controller.lamp_form`'s state beside the fit in use ([`NmSsc`]).
#[derive(Debug, Clone)]
struct OtherForm {
    /// The own readings in the form not in use (`shape.other()`), faded as the one in use.
    fit: QuadFit,
    /// This tick's readings in the lamp form, while the fit in use holds that form.
    pts: Vec<[f64; 3]>,
    /// The squared [`lamp_slope`]s of the readings the lamp form's fit holds, summed with its
    /// weights, and those weights summed: their ratio is the readings' mean square slope.
    slope2_sum: f64,
    weight_sum: f64,
}

/// Within this distance (metres) of what its slot implies, the dither is off: the own fit's
/// peak is not more accurate than a few centimetres.
pub const SETTLE_DEAD_M: f64 = 0.03;

/// A settled robot (σ = 0) starts dithering again only once its gradient implies it is this
/// far (metres) beyond its slot: otherwise a dither that pushes it out would raise the
/// gradient it sees and with it the dither.
pub const UNSETTLE_M: f64 = 0.15;

/// How many standard errors the team's slope must differ from zero to move a settled
/// estimate.
pub const SLOPE_Z: f64 = 3.0;

/// The largest angle, radians, between the slope of one plane of [`NmSsc::team_slope_of_few`]
/// and the mean of their directions.
pub const FEW_SLOPES_AGREE_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// How fast, m/s, a settled robot moves its share of the estimate up the team's slope.
pub const SLOPE_SPEED_M_S: f64 = 0.1;

/// A settled robot whose own model is not yet sure of its peak starts dithering again only
/// if that peak lies [`UNSETTLE_M`] beyond its slot by this many of its standard deviations.
pub const UNSETTLE_Z: f64 = 1.0;

/// A robot with no estimate, neither its own nor the team's, and a field flat to its own fit
/// keeps within this distance (metres) of the centre of the neighbours it hears, so that a
/// team exploring a field too flat to read stays within hearing of whoever finds the source
/// ([`NmSsc::gather`]).
pub const TETHER_M: f64 = 1.0;

/// A robot that has heard no neighbour for this long (seconds) and has no peak of its own has
/// nothing to confirm the team's estimate it holds: it seeks as one with no estimate does.
pub const LONELY_S: f64 = 1.0;

/// The least shrink factor σ of a robot's dither while its pull heads for a neighbour's
/// estimate on probation ([`NmSsc::probation`]).
pub const PROBATION_SIGMA_MIN: f64 = 0.3;

/// How long (seconds) a robot's pull heads for one neighbour's estimate on probation without
/// a peak of its own before it gives up on that neighbour for as long again
/// ([`NmSsc::probation`]).
pub const PROBATION_S: f64 = 5.0;

/// A probed estimate is found downhill ([`NmSsc::probation`]) only by two verdicts of the own
/// track, the second this many ticks or more after the first, so that the two tracks share no
/// reading, and within [`DOWNHILL_WITHIN_TICKS`] of it. One verdict was final: the test runs
/// every tick of a probe, and on a field flat to the noise, where a track's slope is noise
/// alone, one of hundreds of ticks passes it by chance (`ring-gauss-7` seed 40: t = −3.2 at
/// 4.6 m out, where the field's own slope is about 10⁻⁵ per metre), and the robot never
/// probed that neighbour again.
pub const DOWNHILL_CONFIRM_TICKS: u64 = HISTORY as u64;

/// How long (ticks) a first downhill verdict waits for its second ([`DOWNHILL_CONFIRM_TICKS`]).
pub const DOWNHILL_WITHIN_TICKS: u64 = 4 * HISTORY as u64;

/// A robot with no slot takes the way round an obstacle its own slope leads into only once
/// it is this close (metres) to one, and keeps to it while the slope still leads into it.
/// Acting wherever the line up the slope was blocked, the rule cost `paper-7` 1.00 → 0.97
/// of 100 seeds (with a liar 0.98 → 0.94); acting from 0.3 m, 1.00 and 0.96. The guess, not
/// traced run by run: an early fit's slope often turns before the robot gets to the obstacle
/// it pointed at (docs/results.md).
pub const NEAR_OBSTACLE_M: f64 = 0.3;

/// How fast, m/s, a robot with no estimate moves up the team's slope ([`NmSsc::gather`]).
pub const TEAM_ASCENT_M_S: f64 = 0.3;

/// The residual sum of squares of the readings `pts` whose `keep` is set about `plane`.
fn plane_rss(pts: &[[f64; 3]], keep: &[bool], plane: &Plane) -> f64 {
    pts.iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| {
            let e = p[2] - plane.at([p[0], p[1]]);
            e * e
        })
        .sum()
}

/// How [`NmSsc::team_slope`] drops the F readings it does not trust.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Trimming {
    /// Those with the largest standardised residuals against a quadratic through all of them
    /// (gradient's [`trim`]), else the farthest from the plane: the settled team's
    /// correction, where a robot stands still in a formation and a reading left out of a
    /// best-fitting subset would make spurious slopes look significant.
    Residuals,
    /// One at a time, each the one without which the plane through the rest fits best: the
    /// team without an estimate, spread unevenly, whose climb a liar must not steer.
    LeaveOneOut,
}

/// The nm-ssc controller.
#[derive(Debug, Clone)]
pub struct NmSsc {
    robots: usize,
    omega0: f64,
    amplitude: f64,
    omega_d: f64,
    offset: f64,
    c: f64,
    h: f64,
    phase: f64,
    v_max: f64,
    omega_max: f64,
    init_speed: f64,
    cancel: bool,
    f: usize,
    pull: f64,
    on: DitherOn,
    fit_memory_m: f64,
    estimate_tau_s: f64,
    reach: f64,
    formation: Formation,
    nu: Option<f64>,
    /// The running fit in use, of the own readings in the form `shape`.
    fit: QuadFit,
    shape: FitShape,
    /// With `controller.lamp_form`: the fit of the other form and what choosing needs.
    other: Option<OtherForm>,
    shared: SharedEstimate,
    filter: SafetyFilter,
    sigma: f64,
    settled: bool,
    last_v: f64,
    noise: NoiseLevel,
    pts: Vec<[f64; 3]>,
    headings: Vec<f64>,
    keep: Vec<bool>,
    /// Who took each reading of `pts` (the own one: [`OWN`]) and at which tick.
    ids: Vec<usize>,
    ticks: Vec<u64>,
    /// While the robot gathers ([`NmSsc::gather`]): a running fit of the team's readings with
    /// one level per robot, which tells each robot's sensor offset; empty otherwise.
    team: QuadFit,
    fresh: Fresh,
    scratch: Vec<[f64; 2]>,
    resid: Vec<f64>,
    dedup: Dedup,
    route: Route,
    heard_tick: u64,
    /// The own readings of the last ticks, for the own track ([`OwnHistory::track`]).
    history: OwnHistory,
    /// The neighbour whose estimate the pull heads for on probation, if any.
    probe: Option<u32>,
    /// The tick the probe of `probe` began.
    probe_since: u64,
    /// The tick from which each neighbour may be probed: after a pause where its probe ran its
    /// term, never (`u64::MAX`) where the own track proved its estimate downhill.
    probe_from: Vec<u64>,
    /// The tick of the own track's first downhill verdict on the probed estimate, while it
    /// waits for a second ([`DOWNHILL_CONFIRM_TICKS`]).
    downhill_since: Option<u64>,
    /// How many neighbours a robot hears at most where the topology fixes who hears whom
    /// ([`Topology::hears`](ipc_types::scenario::Topology::hears): `all` and `ring`), `None` in
    /// `range`.
    hears_at_most: Option<usize>,
}

impl NmSsc {
    /// An nm-ssc controller with the resolved tunables of `p`.
    pub fn new(p: &Params) -> Self {
        let t = p.cfg.tunables();
        let filter = SafetyFilter::new(p).with_kept_sides(true);
        // The pull to the slot goes round the map's obstacles the way gradient's does.
        let route = Route::for_filter(&p.obstacles, &filter);
        Self {
            robots: p.robots as usize,
            omega0: p.cfg.omega0,
            amplitude: t.dither_amplitude,
            omega_d: t.dither_omega,
            offset: t.dither_offset,
            c: t.gain,
            h: t.washout_h,
            phase: phase(p.seed, p.id),
            v_max: p.v_max,
            omega_max: p.omega_max,
            init_speed: p.init_speed,
            cancel: p.cfg.noise_cancellation,
            f: p.cfg.resilience_f as usize,
            pull: t.consensus_gain,
            on: p.cfg.dither_on,
            fit_memory_m: t.fit_memory_m,
            estimate_tau_s: t.estimate_tau_s,
            reach: (t.dither_amplitude / t.dither_omega.max(1e-9)).max(1e-3),
            formation: Formation::new(filter.crowd_spacing()),
            nu: None,
            fit: QuadFit::default(),
            shape: FitShape::Raw,
            other: p.cfg.lamp_form().then(|| OtherForm {
                fit: QuadFit::default(),
                pts: Vec::with_capacity(MAX_ROBOTS + 1),
                slope2_sum: 0.0,
                weight_sum: 0.0,
            }),
            shared: SharedEstimate::default()
                .joining_on_agreement(p.cfg.join_agreement_m.unwrap_or(0.0)),
            filter,
            sigma: 1.0,
            settled: false,
            last_v: 0.0,
            noise: NoiseLevel::default(),
            pts: Vec::with_capacity(MAX_ROBOTS + 1),
            headings: Vec::with_capacity(MAX_ROBOTS + 1),
            keep: Vec::with_capacity(MAX_ROBOTS + 1),
            ids: Vec::with_capacity(MAX_ROBOTS + 1),
            ticks: Vec::with_capacity(MAX_ROBOTS + 1),
            team: QuadFit::default(),
            fresh: Fresh::default(),
            scratch: Vec::with_capacity(MAX_ROBOTS + 1),
            resid: vec![0.0; MAX_ROBOTS + 1],
            dedup: Dedup::default(),
            route,
            heard_tick: 0,
            history: OwnHistory::default(),
            probe: None,
            probe_since: 0,
            probe_from: vec![0; MAX_ROBOTS],
            downhill_since: None,
            hears_at_most: p.topology.hears(p.robots as usize),
        }
    }

    /// The shrink factor σ of the last step.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Whether the last step, with no slot to head for, went round an obstacle that its own
    /// fit's slope leads into instead of climbing straight.
    pub fn went_round(&self) -> bool {
        self.filter.is_steered_by_route()
    }

    /// The form of the readings the own running fit holds.
    pub fn shape(&self) -> FitShape {
        self.shape
    }

    /// The robot's own running fit of the field.
    pub fn fit(&self) -> &QuadFit {
        &self.fit
    }

    /// This tick's readings (`pts`, `headings`, `keep` all set): the own one (reading `j` at
    /// `pose`) first, then each fresh neighbour's, once per id.
    fn readings(&mut self, tick: u64, pose: [f64; 3], j: f64, neighbours: &[Neighbour]) {
        self.pts.clear();
        self.headings.clear();
        self.keep.clear();
        self.ids.clear();
        self.ticks.clear();
        self.dedup.clear();
        self.pts.push([pose[0], pose[1], j]);
        self.headings.push(pose[2]);
        self.keep.push(true);
        self.ids.push(OWN);
        self.ticks.push(tick);
        for nb in neighbours {
            let fresh = tick.saturating_sub(nb.tick) <= SILENT_AFTER_TICKS;
            let ok = nb.light.is_finite() && nb.pose.iter().all(|v| v.is_finite());
            if ok && fresh && self.pts.len() < self.pts.capacity() && self.dedup.first(nb.id) {
                self.pts.push([nb.pose[0], nb.pose[1], nb.light]);
                self.headings.push(nb.pose[2]);
                self.keep.push(true);
                self.ids.push(nb.id as usize);
                self.ticks.push(nb.tick);
            }
        }
    }

    /// Where a robot with no estimate (neither its own nor the team's) and not even an
    /// uncertain peak in its own fit heads, as a velocity of the control point, while it does
    /// may drift out of hearing: back to within [`TETHER_M`] of the centre of the
    /// neighbours it hears, and, where the team's readings slope beyond doubt
    /// ([`team_slope`](Self::team_slope), leaving each reading out in turn), up that slope at
    /// [`TEAM_ASCENT_M_S`]. Positions only for the centre, which a liar does not falsify (it
    /// lies about its light and its estimate, and moves honestly). Where an obstacle stands
    /// between the robot and the centre, the pull takes the way round it (`route`), as the
    /// pull to a slot does: straight, the tether held robots against a wall's far side
    /// (`notch-lamp-8` seed 4, docs/results.md). In `all` and `ring` topology a robot that
    /// hears every neighbour the topology gives it (`hears_at_most`: the whole team in `all`,
    /// its two ring neighbours in `ring`) is left to its own dither and W-MSR: it cannot drift
    /// out of hearing, and with the climb on in `all` topology the testbed's paper-7 with robot
    /// 6 lying lost 3 of 20 runs. In a ring the team climb never runs anyway (three readings a
    /// tick, fewer than it needs), so the tether was all that was left: it pulled back every
    /// robot whose dither had carried it off the flat tail of a faint field towards the
    /// source, 0.7–0.9 m/s away from it (`ring-gauss-7` seeds 2 and 72; in seed 2 no robot ever
    /// came nearer than 2.1 m, and a fit finds a peak only within about 1.2 m). In `range` topology hearing the whole team now does not keep
    /// it in hearing, so the tether holds there too: robots in the dark, each hearing all,
    /// drifted apart until they heard none (`narrow-gauss-6`, `sharp-gauss-6`).
    /// The neighbours heard are this tick's [`readings`](Self::readings) after the own one.
    ///
    /// The slope is that of the readings less each robot's sensor offset, as a running fit of
    /// the team's readings with one level per robot knows it (`team`, fading with the robot's
    /// own `travel` in metres, as the own fit does), once that fit is settled. Far from a faint
    /// source the offsets (a gain mismatch leaves δ_i·A of ambient light in main − ref) are
    /// all that a plane through one tick's readings sees; they do not change from tick to
    /// tick, so no test of the slope against the noise rejects them, and a team that climbs
    /// them together keeps its formation and so the same tilt: it ran away up it
    /// (`narrow-gauss-6`, 20 m in 30 s; docs/results.md). gradient corrects its readings the
    /// same way, from its own fit, which holds the team's readings anyway. This rewrites this
    /// tick's readings (`pts`): nothing after the gathering reads them.
    fn gather(&mut self, pos: [f64; 2], dead: usize, travel: f64) -> [f64; 2] {
        let heard = self.pts.len() - 1;
        if heard == 0 || self.hears_at_most.is_some_and(|most| heard + dead >= most) {
            self.team.clear();
            return [0.0; 2];
        }
        let sum = self.pts[1..]
            .iter()
            .fold([0.0; 2], |s, p| [s[0] + p[0], s[1] + p[1]]);
        let centre = [sum[0] / heard as f64, sum[1] / heard as f64];
        let d = [centre[0] - pos[0], centre[1] - pos[1]];
        let r = d[0].hypot(d[1]);
        // Back towards the centre by the way round where an obstacle stands between (the
        // straight pull keeps its own formula, as the pull to the slot does). The route's
        // memory of the corner it heads for is shared with the lone climb's way round, which
        // may have asked for another goal this tick; measured so (docs/results.md, stop 36).
        let mut u = if r > TETHER_M {
            let leg = self.route.leg(pos, centre);
            if leg.round {
                leg.velocity(pos, self.pull * (leg.length - TETHER_M).max(0.0))
            } else {
                let k = self.pull * (r - TETHER_M) / r;
                [k * d[0], k * d[1]]
            }
        } else {
            [0.0; 2]
        };
        // What the team's running fit knows of each robot's offset (and of the heading term)
        // taken out, and where the readings then slope beyond doubt, the team climbs it
        // together.
        self.team
            .fade((-travel / self.fit_memory_m.max(1e-6)).exp());
        for k in 0..self.pts.len() {
            let (id, p) = (self.ids[k], self.pts[k]);
            if id == OWN || self.fresh.pass(id, self.ticks[k]) {
                self.team.add(id, [p[0], p[1]], self.headings[k], p[2], 1.0);
            }
        }
        let ids = &self.ids;
        self.team.correct(&mut self.pts, &self.headings, |k| ids[k]);
        if let Some(g) = self.team_slope(Trimming::LeaveOneOut) {
            u = [u[0] + TEAM_ASCENT_M_S * g[0], u[1] + TEAM_ASCENT_M_S * g[1]];
        }
        clamp_norm(u, self.v_max)
    }

    /// The settled team's slope from 3 + F readings, one too few for
    /// [`team_slope`](Self::team_slope) (a wall that cuts a team's links can leave it there
    /// for good, `maze-lamp-6`, docs/results.md). Every plane through the own reading and two
    /// of the neighbours' — F of them left out, every way round — must slope beyond doubt, and
    /// all within [`FEW_SLOPES_AGREE_RAD`] of their mean direction, which is then the answer.
    /// One of those planes holds no liar, so F liars can stop the estimate but not move it.
    /// An exact plane has no residuals to judge it by: the standard error of its slope is the
    /// readings' tick-to-tick noise (the own `noise`) over the narrowest spread of its three
    /// positions, so three robots nearly in a line prove nothing across it. `None` unless
    /// there are exactly 3 + F readings.
    fn team_slope_of_few(&self) -> Option<[f64; 2]> {
        let n = self.pts.len();
        if n != 3 + self.f {
            return None;
        }
        let sd = self.noise.std()?;
        let own = self.pts[0];
        // The unit slope of the plane through the own reading and neighbours a and b, if it
        // is beyond doubt.
        let slope = |a: usize, b: usize| -> Option<[f64; 2]> {
            let (pa, pb) = (self.pts[a], self.pts[b]);
            let c = [
                (own[0] + pa[0] + pb[0]) / 3.0,
                (own[1] + pa[1] + pb[1]) / 3.0,
                (own[2] + pa[2] + pb[2]) / 3.0,
            ];
            let (mut xx, mut xy, mut yy, mut xz, mut yz) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for p in [own, pa, pb] {
                let (dx, dy, dz) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
                xx += dx * dx;
                xy += dx * dy;
                yy += dy * dy;
                xz += dx * dz;
                yz += dy * dz;
            }
            let det = xx * yy - xy * xy;
            let lambda_min = min_eigen_2x2(xx, xy, yy);
            if !(det > 0.0 && lambda_min > 0.0) {
                return None;
            }
            let g = [(yy * xz - xy * yz) / det, (xx * yz - xy * xz) / det];
            let norm = g[0].hypot(g[1]);
            let se = sd / lambda_min.sqrt();
            (norm.is_finite() && norm > SLOPE_Z * se).then(|| [g[0] / norm, g[1] / norm])
        };
        let mut sum = [0.0; 2];
        for a in 1..n {
            for b in a + 1..n {
                let u = slope(a, b)?;
                sum = [sum[0] + u[0], sum[1] + u[1]];
            }
        }
        let norm = sum[0].hypot(sum[1]);
        if !(norm > 0.0) {
            return None;
        }
        let mean = [sum[0] / norm, sum[1] / norm];
        let agree = FEW_SLOPES_AGREE_RAD.cos();
        for a in 1..n {
            for b in a + 1..n {
                let u = slope(a, b)?;
                if u[0] * mean[0] + u[1] * mean[1] < agree {
                    return None;
                }
            }
        }
        Some(mean)
    }

    /// The estimate the pull heads for on probation this tick, where the robot `may` probe
    /// and hears fewer than 2F + 1 neighbours (this tick's [`readings`](Self::readings)): the
    /// estimate of the neighbour it probed last tick while that one still reports one, else of
    /// the first fresh neighbour that reports one and is neither distrusted nor paused. A
    /// liar's estimate cannot move the robot's own (it reports none, and W-MSR never takes
    /// it); it can only lead the robot, and the robot's own readings test where it is led:
    /// where its own track ([`OwnHistory::track`]) heads towards the estimate (within 45°)
    /// and its readings fall along it by more than [`TRACK_Z`] standard errors — on two ticks
    /// [`DOWNHILL_CONFIRM_TICKS`] to [`DOWNHILL_WITHIN_TICKS`] apart, so on two tracks that
    /// share no reading — the estimate lies downhill, and the neighbour that reports it is
    /// never probed again. The track
    /// judges only an estimate beyond the formation round it ([`Formation::outer_radius`] of
    /// the team): within that disc the robot stands where a slot of the formation may lie,
    /// the peak may lie between it and the estimate, and readings that fall towards the
    /// estimate say nothing of it.
    /// A neighbour that has led the robot for [`PROBATION_S`] (the robot has no peak yet, or
    /// it would not probe) has shown nothing against its estimate, only that the robot did not
    /// find a peak of its own there: it is not probed for as long again, and then may be.
    fn probation(
        &mut self,
        tick: u64,
        dt_s: f64,
        pos: [f64; 2],
        may: bool,
        neighbours: &[Neighbour],
    ) -> Option<[f64; 2]> {
        if !may || self.pts.len() - 1 > 2 * self.f {
            self.probe = None;
            return None;
        }
        let reports = |nb: &&Neighbour| {
            tick.saturating_sub(nb.tick) <= SILENT_AFTER_TICKS
                && nb
                    .estimate
                    .is_some_and(|e| e[0].is_finite() && e[1].is_finite())
        };
        let kept = self
            .probe
            .and_then(|id| neighbours.iter().filter(reports).find(|nb| nb.id == id));
        let nb = kept.or_else(|| {
            neighbours.iter().filter(reports).find(|nb| {
                self.probe_from
                    .get(nb.id as usize)
                    .is_some_and(|&t| tick >= t)
            })
        })?;
        let (id, at) = (nb.id, nb.estimate?);
        if self.probe != Some(id) {
            self.probe_since = tick;
            self.downhill_since = None;
        }
        // A term: led for PROBATION_S without a peak of its own, the robot gives up on it.
        let expired = (tick.saturating_sub(self.probe_since) as f64) * dt_s > PROBATION_S;
        let d = [at[0] - pos[0], at[1] - pos[1]];
        let r = d[0].hypot(d[1]);
        let falls = r > self.formation.outer_radius(self.robots)
            && self.history.track(tick).is_some_and(|t| {
                t.slope < -TRACK_Z * t.se && t.dir[0] * d[0] + t.dir[1] * d[1] > FRAC_1_SQRT_2 * r
            });
        // Downhill takes two verdicts from tracks that share no reading; a first verdict
        // with no second within DOWNHILL_WITHIN_TICKS is replaced by the next.
        let downhill = falls
            && match self.downhill_since {
                Some(t0) if tick <= t0 + DOWNHILL_WITHIN_TICKS => {
                    tick >= t0 + DOWNHILL_CONFIRM_TICKS
                }
                _ => {
                    self.downhill_since = Some(tick);
                    false
                }
            };
        if downhill || expired {
            if let Some(t) = self.probe_from.get_mut(id as usize) {
                *t = if downhill {
                    u64::MAX
                } else {
                    tick + (PROBATION_S / dt_s) as u64
                };
            }
            self.probe = None;
            return None;
        }
        self.probe = Some(id);
        Some(at)
    }

    /// `controller.lamp_form`: fades the lamp form's fit by `fade` and adds the own reading
    /// `j` at `pos` with `heading` to it where the reading is at least [`LAMP_MIN_SNR`] times
    /// its noise, then uses whichever of the two fits leaves the smaller residuals in the
    /// units of J, by the margin [`LAMP_SWITCH_RATIO`] into the lamp form and
    /// [`RAW_SWITCH_RATIO`] back. Without the option, nothing.
    fn fit_lamp_form(&mut self, fade: f64, pos: [f64; 2], heading: f64, j: f64) {
        let Some(o) = self.other.as_mut() else {
            return;
        };
        let bright = self.noise.std().is_some_and(|sd| j >= LAMP_MIN_SNR * sd);
        let lamp_fit = match self.shape {
            FitShape::Raw => &mut o.fit,
            FitShape::Lamp => &mut self.fit,
        };
        lamp_fit.fade(fade);
        o.slope2_sum *= fade;
        o.weight_sum *= fade;
        if bright {
            lamp_fit.add(OWN, pos, heading, lamp_form(j), 1.0);
            o.slope2_sum += lamp_slope(j).powi(2);
            o.weight_sum += 1.0;
        }
        let slope2 = o.slope2_sum / o.weight_sum;
        let var = |fit: &QuadFit, shape: FitShape| {
            fit.residual_var().map(|v| shape.in_units_of_j(v, slope2))
        };
        if let (Some(now), Some(other)) =
            (var(&self.fit, self.shape), var(&o.fit, self.shape.other()))
        {
            if other < self.shape.leave_ratio() * now && (bright || self.shape == FitShape::Lamp) {
                std::mem::swap(&mut self.fit, &mut o.fit);
                self.shape = self.shape.other();
            }
        }
    }

    /// Seeks on its own again: the full dither, not settled.
    fn seek_again(&mut self) {
        self.sigma = 1.0;
        self.settled = false;
    }

    /// Whether this tick's readings (`pts`) are enough for [`team_slope`](Self::team_slope):
    /// 4 + F of them, so that F can be dropped and the plane still has a degree of freedom.
    fn slope_testable(&self) -> bool {
        self.pts.len() >= 4 + self.f
    }

    /// The direction up the field where the team stands, from this tick's readings of the
    /// robot and its neighbours (`pts`): a least-squares plane through them after F readings
    /// are dropped (the own one never) as `trimming` says; `None` unless they are
    /// [`slope_testable`](Self::slope_testable) and the slope differs from zero by
    /// [`SLOPE_Z`] standard errors.
    fn team_slope(&mut self, trimming: Trimming) -> Option<[f64; 2]> {
        if !self.slope_testable() {
            return None;
        }
        let n = self.pts.len();
        self.keep.iter_mut().for_each(|k| *k = true);
        match trimming {
            Trimming::Residuals => {
                // Trim as gradient's fit does (standardised residuals against a quadratic
                // through the readings); where a formation puts every robot on one ring round
                // the estimate, a quadratic is undetermined there, and the readings farthest
                // from the plane are dropped instead, one by one.
                trim(&self.pts, &mut self.keep, self.f, 0, &mut self.resid);
                if self.keep.iter().filter(|k| !**k).count() < self.f {
                    self.keep.iter_mut().for_each(|k| *k = true);
                    for _ in 0..self.f {
                        let plane = fit_plane(&self.pts, &self.keep)?;
                        let off = |k: usize| {
                            let p = self.pts[k];
                            (p[2] - plane.at([p[0], p[1]])).abs()
                        };
                        let worst = (1..n)
                            .filter(|&i| self.keep[i])
                            .max_by(|&i, &j| off(i).total_cmp(&off(j)))?;
                        self.keep[worst] = false;
                    }
                }
            }
            Trimming::LeaveOneOut => {
                for _ in 0..self.f {
                    let mut best: Option<(f64, usize)> = None;
                    for i in 1..n {
                        if !self.keep[i] {
                            continue;
                        }
                        self.keep[i] = false;
                        if let Some(plane) = fit_plane(&self.pts, &self.keep) {
                            let rss = plane_rss(&self.pts, &self.keep, &plane);
                            if best.is_none_or(|(b, _)| rss < b) {
                                best = Some((rss, i));
                            }
                        }
                        self.keep[i] = true;
                    }
                    let (_, worst) = best?;
                    self.keep[worst] = false;
                }
            }
        }
        let plane = fit_plane(&self.pts, &self.keep)?;
        let ss = plane_rss(&self.pts, &self.keep, &plane);
        let rr: f64 = self
            .pts
            .iter()
            .zip(&self.keep)
            .filter(|(_, k)| **k)
            .map(|(p, _)| (p[0] - plane.centre[0]).powi(2) + (p[1] - plane.centre[1]).powi(2))
            .sum();
        // Exactly F were dropped, so m = n − F ≥ 4 readings remain: at least one degree of
        // freedom beyond the plane's three.
        let m = n - self.f;
        // The standard error of either component of the slope, for readings spread evenly
        // round their centre: s / √(Σ|r|²/2). The scatter s about the plane is never taken as
        // smaller than the robot's own tick-to-tick noise: with few degrees of freedom left
        // after the drop, which keeps the best-fitting subset, the residuals alone often
        // understate it, and a slope made of noise passed the test (`far-gauss-7`).
        let s = (ss / (m - 3) as f64).sqrt();
        let s = self.noise.std().map_or(s, |sd| s.max(sd));
        let se = s / (0.5 * rr).sqrt().max(1e-9);
        let g = plane.gradient;
        let norm = g[0].hypot(g[1]);
        (norm.is_finite() && norm > SLOPE_Z * se).then(|| [g[0] / norm, g[1] / norm])
    }
}

impl Controller for NmSsc {
    fn step(&mut self, sense: &Sense<'_>, neighbours: &[Neighbour], clock: &dyn Clock) -> Output {
        let j = if self.cancel {
            sense.light_main - sense.light_ref
        } else {
            sense.light_main
        };
        let pos = [sense.pose[0], sense.pose[1]];

        // Does the own fit still describe the field where the team is? The readings the
        // neighbours report, and the own one, at the fit's common level: where their spread
        // is well beyond what sensor offsets and noise explain, the own readings were taken
        // where the field is shaped otherwise ([`QuadFit::misfit`]).
        self.noise.add(j, sense.dt_s);
        self.history.record(sense.tick, pos, j, sense.pose[2]);
        self.readings(sense.tick, sense.pose, j, neighbours);
        // In the form the fit holds: the readings, and their noise (σ times the form's slope
        // at each reading).
        let raw = &self.pts;
        let (pts, lamp) = match (self.shape, self.other.as_mut()) {
            (FitShape::Lamp, Some(o)) => {
                o.pts.clear();
                o.pts
                    .extend(raw.iter().map(|p| [p[0], p[1], lamp_form(p[2])]));
                (&o.pts, true)
            }
            _ => (raw, false),
        };
        let rr = self.noise.std().and_then(|sd| {
            self.fit.misfit_scaled(
                pts,
                &self.headings,
                &self.keep,
                sd,
                |i| if lamp { lamp_slope(raw[i][2]) } else { 1.0 },
                &mut self.scratch,
            )
        });
        let contradicted = rr.is_some_and(|r| r > MISFIT_RATIO);
        // The local fit and the robot's own estimate: forget with travel (by the command, which
        // position noise does not blur) — and, where the team's readings contradict the fit, as
        // fast as if the robot drove at full speed. Both forms alike.
        let moved = self.last_v.abs() * sense.dt_s
            + if contradicted {
                self.v_max * sense.dt_s
            } else {
                0.0
            };
        let fade = (-moved / self.fit_memory_m.max(1e-6)).exp();
        let raw_fit = match (self.shape, self.other.as_mut()) {
            (FitShape::Lamp, Some(o)) => &mut o.fit,
            _ => &mut self.fit,
        };
        raw_fit.fade(fade);
        raw_fit.add(OWN, pos, sense.pose[2], j, 1.0);
        self.fit_lamp_form(fade, pos, sense.pose[2], j);
        // One robot's path seldom rejects an isotropic model even where the peak is elongated:
        // its own estimate needs the full quadratic to place the peak there too.
        let peak = self.fit.peak_of_any_shape();
        let eta = sense.dt_s / self.estimate_tau_s.max(sense.dt_s);
        let shared = self.shared.update(
            peak.map(|p| p.at),
            neighbours,
            self.f,
            innovation(eta, peak.map_or(1.0, |p| p.std_m)),
        );

        // A robot settled on the team's estimate without a peak of its own takes no readings
        // that could correct that estimate: if the team's readings round it still slope, the
        // peak is not where the team is, and the robot moves its share of the estimate up the
        // slope, at SLOPE_SPEED_M_S, until they no longer do.
        let shared = if peak.is_none() && self.settled {
            match self
                .team_slope(Trimming::Residuals)
                .or_else(|| self.team_slope_of_few())
            {
                Some(u) => {
                    let step = SLOPE_SPEED_M_S * sense.dt_s;
                    self.shared.shift([u[0] * step, u[1] * step])
                }
                None => shared,
            }
        } else {
            shared
        };

        // An estimate inside an obstacle, where no robot can stand and no reading came from,
        // is an extrapolation past a wall (a peak fitted along its far side): forgotten, the
        // robot seeks again, round the obstacle where its own slope leads into it.
        let shared = match shared {
            Some(x) if peak.is_none() && self.route.clearance(x) < 0.0 => {
                self.shared.forget();
                self.seek_again();
                None
            }
            other => other,
        };

        // A robot cut off from everyone (walls occlude links), with no peak of its own, has
        // nothing that confirms the team's estimate it holds, which may have been some
        // neighbour's early mistake: it keeps its share to report, but seeks on its own — no
        // slot, the full dither — until it hears someone again or finds a peak.
        // Heard: this tick's readings hold a neighbour's (fresh ones only, after the own one).
        if self.pts.len() > 1 {
            self.heard_tick = sense.tick;
        }
        let lonely = peak.is_none()
            && (sense.tick.saturating_sub(self.heard_tick) as f64) * sense.dt_s >= LONELY_S;
        if lonely {
            self.seek_again();
        }
        let shared_for_slot = if lonely { None } else { shared };
        // Too few neighbours for W-MSR ever to give the robot a value (fewer than 2F + 1
        // heard, so never 2F + 1 estimates), no estimate and no peak of its own: the pull
        // heads for a neighbour's estimate on probation ([`NmSsc::probation`]), which the
        // robot neither reports nor settles on; it keeps dithering on the way (below), until
        // its own fit finds a peak there.
        let probe = self.probation(
            sense.tick,
            sense.dt_s,
            pos,
            shared_for_slot.is_none() && peak.is_none() && !lonely,
            neighbours,
        );
        let pull_to = shared_for_slot.or(probe);

        // Where the robot is to settle: its slot of the team's formation round the shared
        // estimate.
        let slot = pull_to.map(|x| (x, self.formation.slot(pos, neighbours, sense.sensed, x)));

        // The modified dither's shrink factor, from the gradient (in metres: the distance to
        // the peak it implies) beyond what the robot's slot implies — the team's estimate
        // standing in for the peak while the own fit has none; held while there is neither,
        // and latched at zero once the robot has settled until it is pushed well away.
        // A settled robot that hears enough of its team to test the team's slope (4 + F
        // readings) leaves a wrong estimate to that test; its own fit, from a robot that
        // barely moves in its slot, does not unsettle it.
        let team_checks = self.settled && self.slope_testable();
        // How much farther a peak at `at` lies than the slot lies from the estimate it is round.
        let beyond_slot = |at: [f64; 2]| {
            let d = (at[0] - pos[0]).hypot(at[1] - pos[1]);
            d - slot.map_or(0.0, |(x, sl)| (sl[0] - x[0]).hypot(sl[1] - x[1]))
        };
        if let Some(at) = peak.map(|p| p.at).or(shared_for_slot) {
            // The Newton step of the model from here, |H⁻¹ ĝ|: the distance to its peak.
            let excess = beyond_slot(at);
            if !self.settled || (excess > UNSETTLE_M && !(peak.is_some() && team_checks)) {
                self.sigma = shrink(excess.abs(), self.reach, SETTLE_DEAD_M);
                self.settled = self.sigma == 0.0;
            }
        }
        if self.settled && peak.is_none() && !team_checks {
            // Settled on the team's estimate while the own model, not yet sure where, puts the
            // peak well beyond the slot even allowing for that doubt: dither again.
            if let Some(c) = self.fit.candidate() {
                let excess = beyond_slot(c.at);
                if excess - UNSETTLE_Z * c.std_m > UNSETTLE_M {
                    self.sigma = shrink(excess, self.reach, SETTLE_DEAD_M);
                    self.settled = self.sigma == 0.0;
                }
            }
        }
        // On probation the dither shrinks as it would round a share of the estimate, but not
        // below PROBATION_SIGMA_MIN (nor above the σ it holds), so that it keeps giving the own
        // fit readings to find the peak by; nothing is latched, and it is this tick's only.
        let s = probe.map_or(self.sigma, |at| {
            shrink(beyond_slot(at).abs(), self.reach, SETTLE_DEAD_M)
                .max(PROBATION_SIGMA_MIN)
                .min(self.sigma)
        });

        // The ESC loop.
        let (v, omega) = match self.nu {
            None => {
                // The first reading starts the washout at rest, and the robot moves off at its
                // initial speed.
                self.nu = Some(j);
                (self.init_speed, self.omega0)
            }
            Some(nu) => {
                let xi = j - nu;
                let beta = 1.0 - (-self.h * sense.dt_s).exp();
                self.nu = Some(nu + beta * xi);
                let psi = self.omega_d * clock.now_s() + self.phase;
                let (sn, cs) = psi.sin_cos();
                match self.on {
                    DitherOn::Speed => (
                        s * (self.offset + self.amplitude * sn - self.c * xi * cs),
                        s * self.omega0,
                    ),
                    DitherOn::Heading => (s * self.offset, s * (self.amplitude - self.c * xi) * sn),
                }
            }
        };
        let v = v.clamp(-self.v_max, self.v_max);
        let omega = omega.clamp(-self.omega_max, self.omega_max);
        let u_esc = self.filter.to_u(sense.pose, v, omega);
        // No slot to head for, already on the way round or within NEAR_OBSTACLE_M of an
        // obstacle, and the slope of the own running fit leads into one: the way round it, as
        // gradient's lone robot takes. The way has chosen the side of the obstacle, so the
        // filter keeps none of its own this tick. (With a slot, nothing of this is computed.)
        let round = (slot.is_none()
            && (self.filter.is_steered_by_route() || self.route.clearance(pos) < NEAR_OBSTACLE_M))
            .then(|| lone_climb_round(&mut self.route, &self.fit, pos, u_esc, self.pull))
            .flatten();
        self.filter.steered_by_route(round.is_some());
        let u_esc = round.map_or(u_esc, |u| clamp_norm(u, self.v_max));

        // The pull towards the shared estimate (on the centre, not the look-ahead point, so
        // that a robot at the estimate can turn on the spot without being dragged round it),
        // and the push that spreads a crowd round it.
        let mut u_coop = self.filter.spread(sense, neighbours);
        // No estimate and a field flat to the own fit: keep with the team and climb with it.
        if slot.is_none() && self.fit.candidate().is_none() {
            let gather = self.gather(pos, sense.dead.len(), self.last_v.abs() * sense.dt_s);
            u_coop = [u_coop[0] + gather[0], u_coop[1] + gather[1]];
        } else {
            self.team.clear();
        }
        if let Some((_, slot)) = slot {
            // Straight at the slot where nothing is in the way, else at the first corner of
            // the way round, as fast as the whole way's length asks. The straight pull keeps
            // its own formula, not `leg.velocity`, whose rounding differs: so a run whose
            // lines are all free repeats the straight pull's runs bit for bit.
            let leg = self.route.leg(pos, slot);
            let pull = if leg.round {
                leg.velocity(pos, self.pull * leg.length)
            } else {
                [
                    self.pull * (slot[0] - pos[0]),
                    self.pull * (slot[1] - pos[1]),
                ]
            };
            let pull = clamp_norm(pull, self.v_max);
            u_coop = [u_coop[0] + pull[0], u_coop[1] + pull[1]];
        }
        let u_coop = deadband(u_coop, self.pull * DEADBAND_M);
        let u_nom = [u_esc[0] + u_coop[0], u_esc[1] + u_coop[1]];
        let out = self.filter.filter(sense, neighbours, u_nom);
        self.last_v = out.v;
        Output {
            v: out.v,
            omega: out.omega,
            light: j,
            estimate: shared,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::gradient::HISTORY;
    use crate::controller::FixedClock;
    use ipc_types::scenario::{ControllerCfg, ControllerKind, Obstacle, Topology};

    fn params(cancel: bool) -> Params {
        Params {
            id: 0,
            robots: 1,
            seed: 5,
            radius_m: 0.05,
            v_max: 2.0,
            omega_max: 6.0,
            init_speed: 0.3,
            obstacles: Vec::new(),
            cfg: ControllerCfg {
                kind: ControllerKind::NmSsc,
                noise_cancellation: cancel,
                ..ControllerCfg::default()
            }
            .resolved(),
            topology: Topology::All,
        }
    }

    #[test]
    fn the_shrink_factor_falls_with_the_excess_gradient_and_is_off_in_the_dead_zone() {
        let check = |d: f64, expected: f64| {
            let s = shrink(d, 0.5, 0.1);
            assert!(
                (s - expected).abs() < 1e-12,
                "shrink({d}) = {s}, expected {expected}"
            );
        };
        check(3.0, 1.0);
        check(0.6, 1.0);
        check(0.35, 0.5);
        check(0.1, 0.0);
        check(0.0, 0.0);
        check(f64::NAN, 1.0);
    }

    fn sense(tick: u64, pose: [f64; 3], main: f64, reference: f64) -> Sense<'static> {
        Sense {
            tick,
            dt_s: 0.01,
            light_main: main,
            light_ref: reference,
            pose,
            dead: &[],
            sensed: &[],
        }
    }

    /// The team's slope: up a plane through six readings round a point, it points up the
    /// plane; on flat readings it says nothing; and one reading that lies (far too bright)
    /// is trimmed away with F = 1 but turns the slope with F = 0.
    #[test]
    fn with_three_plus_f_readings_the_team_slope_needs_every_plane_to_agree_so_a_liar_only_stops_it(
    ) {
        // The own reading at the origin, three neighbours round it 0.2 m away.
        let at = [[0.0, 0.0], [0.2, 0.0], [-0.1, 0.17], [-0.1, -0.17]];
        let jitter = [0.003, -0.002, 0.004, -0.003];
        let mut c = NmSsc::new(&params(true));
        assert_eq!(c.f, 1);
        // The own readings' tick-to-tick noise: about 0.01.
        own_noise(&mut c, 0.01);
        assert!(c.noise.std().is_some());
        let with = |c: &mut NmSsc, z: &dyn Fn([f64; 2]) -> f64, liar: Option<f64>| {
            c.pts.clear();
            for (k, p) in at.iter().enumerate() {
                let v = if k == 2 { liar.unwrap_or(z(*p)) } else { z(*p) };
                c.pts.push([p[0], p[1], v + jitter[k]]);
            }
        };
        // Up a clear slope east (1 per metre): every plane through the own reading and two
        // neighbours says east.
        let east = |p: [f64; 2]| 5.0 + p[0];
        with(&mut c, &east, None);
        assert!(
            !c.slope_testable(),
            "one reading too few for the trimmed plane"
        );
        let u = c.team_slope_of_few().expect("a clear slope");
        assert!(u[0] > 0.99 && u[1].abs() < 0.1, "{u:?}");
        // Flat readings: no plane slopes beyond doubt.
        with(&mut c, &|_| 5.0, None);
        assert_eq!(c.team_slope_of_few(), None, "flat readings");
        // On flat readings a liar (neighbour 2, north-west, far too bright) tilts the planes it
        // is in, but the plane without it is flat: the estimate stays.
        with(&mut c, &|_| 5.0, Some(9.0));
        assert_eq!(c.team_slope_of_few(), None, "a liar alone moves nothing");
        // Up the slope, the same liar makes the planes disagree: it stops the move.
        with(&mut c, &east, Some(9.0));
        assert_eq!(c.team_slope_of_few(), None, "a liar can stop it");
        // Three robots in a line say nothing across it.
        let line = [[0.0, 0.0], [0.2, 0.0], [-0.2, 0.0], [0.1, 0.0]];
        c.pts.clear();
        for (k, p) in line.iter().enumerate() {
            c.pts.push([p[0], p[1], 5.0 + p[1] + jitter[k]]);
        }
        assert_eq!(c.team_slope_of_few(), None, "collinear");
        // Only with exactly 3 + F readings.
        with(&mut c, &east, None);
        c.pts.truncate(3);
        assert_eq!(c.team_slope_of_few(), None, "too few");
    }

    #[test]
    fn the_team_slope_points_up_the_readings_trims_a_liar_and_ignores_a_flat_field() {
        let ring: Vec<[f64; 2]> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::PI / 3.0;
                [0.2 * a.cos(), 0.2 * a.sin()]
            })
            .collect();
        let noise = [0.004, -0.003, 0.002, -0.004, 0.003, -0.002];
        let with = |c: &mut NmSsc, z: &dyn Fn([f64; 2]) -> f64, liar: Option<f64>| {
            c.pts.clear();
            c.keep.clear();
            for (k, p) in ring.iter().enumerate() {
                let v = if k == 3 { liar.unwrap_or(z(*p)) } else { z(*p) };
                c.pts.push([p[0], p[1], v + noise[k]]);
                c.keep.push(true);
            }
        };
        let slope = |p: [f64; 2]| 5.0 + 1.0 * p[0] + 0.5 * p[1];
        let mut c = NmSsc::new(&params(true));
        assert_eq!(c.f, 1, "paper defaults: F = 1");
        with(&mut c, &slope, None);
        let u = c.team_slope(Trimming::Residuals).expect("a clear slope");
        let want = [1.0 / 1.25f64.sqrt(), 0.5 / 1.25f64.sqrt()];
        assert!(
            (u[0] - want[0]).abs() < 0.02 && (u[1] - want[1]).abs() < 0.02,
            "{u:?}"
        );
        with(&mut c, &|_| 5.0, None);
        assert_eq!(c.team_slope(Trimming::Residuals), None, "flat readings");
        // Reading 3 sits at (−0.2, 0) and claims 10: trimmed, the slope is the plane's.
        with(&mut c, &slope, Some(10.0));
        let u = c
            .team_slope(Trimming::Residuals)
            .expect("a clear slope without the liar");
        assert!(u[0] > 0.8, "{u:?}");
        let u = c
            .team_slope(Trimming::LeaveOneOut)
            .expect("left out in turn, too");
        assert!(u[0] > 0.8, "{u:?}");
        c.f = 0;
        with(&mut c, &slope, Some(10.0));
        assert!(
            c.team_slope(Trimming::Residuals).is_none_or(|u| u[0] < 0.0),
            "the lie turns it"
        );
        // Too few readings for F = 1 to trim anything: no slope at all.
        c.f = 1;
        with(&mut c, &slope, None);
        c.pts.truncate(4);
        c.keep.truncate(4);
        assert_eq!(c.team_slope(Trimming::Residuals), None);
    }

    /// The scatter about the plane is never taken as smaller than the robot's own noise:
    /// readings that happen to lie close to a gently tilted plane pass the test on their
    /// residuals alone, but not once the robot knows its own readings jitter by more.
    #[test]
    fn the_team_slope_is_tested_against_the_own_noise_at_least() {
        let mut c = NmSsc::new(&params(true));
        c.pts.clear();
        c.keep.clear();
        let jitter = [1e-4, -2e-4, 1e-4, -1e-4, 2e-4, -1e-4];
        for (k, d) in jitter.iter().enumerate() {
            let a = k as f64 * std::f64::consts::PI / 3.0;
            let p = [0.2 * a.cos(), 0.2 * a.sin()];
            c.pts.push([p[0], p[1], 5.0 + 0.1 * p[0] + d]);
            c.keep.push(true);
        }
        assert!(c.noise.std().is_none(), "no own noise known yet");
        let u = c
            .team_slope(Trimming::LeaveOneOut)
            .expect("on the residuals alone the tilt is beyond doubt");
        assert!(u[0] > 0.99, "{u:?}");
        own_noise(&mut c, 0.05);
        assert!(c.noise.std().is_some_and(|sd| sd > 0.02));
        assert_eq!(
            c.team_slope(Trimming::LeaveOneOut),
            None,
            "against the own noise it is not"
        );
    }

    /// A team spread unevenly, a gentle slope rising east, and the westernmost reading a
    /// liar's, far too bright: leaving each reading out in turn finds it.
    #[test]
    fn the_team_slope_finds_a_liar_at_the_edge_of_the_team() {
        let at = [
            [0.0, 0.0],
            [0.4, 0.3],
            [0.7, -0.2],
            [0.3, -0.6],
            [0.9, 0.5],
            [-0.9, 0.4],
        ];
        let offsets = [0.01, -0.02, 0.015, -0.01, 0.02, 0.0];
        let mut c = NmSsc::new(&params(true));
        c.pts.clear();
        c.keep.clear();
        for (k, p) in at.iter().enumerate() {
            let z = if k == 5 {
                10.0
            } else {
                0.2 * p[0] + offsets[k]
            };
            c.pts.push([p[0], p[1], z]);
            c.keep.push(true);
        }
        let u = c
            .team_slope(Trimming::LeaveOneOut)
            .expect("the honest readings slope east");
        assert!(u[0] > 0.9, "{u:?}");
        assert!(!c.keep[5], "the liar is the reading dropped");
        // Kept, it would turn the slope west.
        c.f = 0;
        assert!(c
            .team_slope(Trimming::LeaveOneOut)
            .is_none_or(|u| u[0] < 0.0));
    }

    /// Six robots of a team of eight, in a fixed formation, gather over a flat field, driving
    /// east together. Their sensors' fixed offsets tilt the plane through one tick's readings
    /// by 0.1 per metre eastwards, and that tilt is the same every tick, so the test of the
    /// slope against the noise takes it for the field: the team climbs east. Each robot's
    /// own readings along its path are flat, so once the team's running fit is settled it
    /// puts the tilt in the robots' levels, and the corrected readings no longer slope.
    #[test]
    fn a_gathering_team_sees_through_its_sensors_offsets_once_its_fit_is_settled() {
        use crate::controller::offset_team::{reading, FORMATION as formation};
        let mut p = params(true);
        p.robots = 8;
        let mut c = NmSsc::new(&p);
        assert_eq!(c.f, 1);
        let mut climbs = Vec::new();
        for tick in 0..300u64 {
            let dx = 0.005 * tick as f64;
            let at = |k: usize| [formation[k][0] + dx, formation[k][1]];
            // Sensor noise: uniform, ±0.01, keyed by tick and robot.
            let noise = |k: usize| 0.02 * (ipc_types::rng::uniform(0, 0, tick, k as u64, 0) - 0.5);
            let z = |k: usize| reading(k) + noise(k);
            let nbs: Vec<Neighbour> = (1..formation.len())
                .map(|k| Neighbour {
                    tick,
                    pose: [at(k)[0], at(k)[1], 0.0],
                    light: z(k),
                    ..neighbour(k as u32, at(k), None)
                })
                .collect();
            c.readings(tick, [at(0)[0], at(0)[1], 0.0], z(0), &nbs);
            climbs.push(c.gather(at(0), 0, 0.005));
        }
        let first = climbs[0];
        assert!(
            (first[0].hypot(first[1]) - TEAM_ASCENT_M_S).abs() < 1e-9
                && first[0] > 0.95 * TEAM_ASCENT_M_S,
            "uncorrected, the offsets' tilt is climbed: {first:?}"
        );
        assert!(climbs[..5].iter().all(|u| u[0] > 0.9 * TEAM_ASCENT_M_S));
        // Settled, what is left is the noise: five readings after one is left out slope
        // beyond 3 standard errors on many ticks, but every way, so the team does not go
        // anywhere on the whole (the uncorrected tilt: 0.3 m/s east on every tick).
        let n = climbs[100..].len() as f64;
        let mean = climbs[100..]
            .iter()
            .fold([0.0; 2], |s, u| [s[0] + u[0] / n, s[1] + u[1] / n]);
        assert!(
            mean[0].hypot(mean[1]) < 0.2 * TEAM_ASCENT_M_S,
            "the mean climb {mean:?}"
        );
    }

    /// A robot settled at the centre of a team of seven round their agreed estimate, which its
    /// own fit (from a robot that barely moves in its slot) puts 0.5 m east: with 4 + F
    /// readings in hearing the team's slope test guards the estimate, so the own fit does not
    /// unsettle the robot (`far-lamp-6`: a robot that left its slot at the end of the run).
    /// Hearing only three neighbours, it dithers again, as before.
    #[test]
    fn a_settled_robot_that_hears_enough_of_its_team_is_not_unsettled_by_its_own_fit() {
        let x = [0.3, -0.2];
        let field = |p: [f64; 2]| 10.0 - (p[0] - x[0]).powi(2) - (p[1] - x[1]).powi(2);
        let run = |heard: usize| {
            let mut p = params(true);
            p.robots = 7;
            let mut c = NmSsc::new(&p);
            let s = c.formation.spacing();
            // The hexagon round the robot at the centre: the formation of seven.
            let nbs = |tick: u64| -> Vec<Neighbour> {
                (0..heard)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::PI / 3.0;
                        let at = [x[0] + s * a.cos(), x[1] + s * a.sin()];
                        Neighbour {
                            tick,
                            light: field(at),
                            ..neighbour(k as u32 + 1, at, Some(x))
                        }
                    })
                    .collect()
            };
            let step = |c: &mut NmSsc, tick: u64| {
                c.step(
                    &sense(tick, [x[0], x[1], 0.0], field(x), 0.0),
                    &nbs(tick),
                    &FixedClock(tick as f64 * 0.01),
                )
            };
            for tick in 0..50 {
                step(&mut c, tick);
            }
            let settled_before = c.settled;
            // The own fit, now: a peak 0.5 m east of the team's estimate.
            let wrong = |q: [f64; 2]| 10.0 - (q[0] - x[0] - 0.5).powi(2) - (q[1] - x[1]).powi(2);
            c.fit.clear();
            for i in 0..20 {
                for j in 0..20 {
                    let q = [x[0] - 0.1 + 0.01 * i as f64, x[1] - 0.1 + 0.01 * j as f64];
                    c.fit.add(OWN, q, 0.0, wrong(q), 1.0);
                }
            }
            let peak = c.fit.peak_of_any_shape().expect("the own fit has a peak");
            assert!((peak.at[0] - x[0] - 0.5).abs() < 0.05, "{:?}", peak.at);
            step(&mut c, 50);
            (settled_before, c.settled, c.sigma)
        };
        assert_eq!(run(6), (true, true, 0.0), "six neighbours: stays settled");
        let (_, settled, sigma) = run(3);
        assert!(
            !settled && sigma > 0.0,
            "three neighbours: dithers again ({sigma})"
        );
    }

    fn neighbour(id: u32, p: [f64; 2], estimate: Option<[f64; 2]>) -> Neighbour {
        Neighbour {
            id,
            tick: 0,
            pose: [p[0], p[1], 0.0],
            velocity: [0.0; 2],
            light: 1.0,
            estimate,
        }
    }

    /// Three neighbours report one estimate (2F + 1 with F = 1), which a robot without one
    /// takes. Inside a wall it is forgotten again at once — the robot reports none and seeks
    /// — and next to the wall it is kept.
    #[test]
    fn an_estimate_inside_an_obstacle_is_forgotten_and_one_beside_it_kept() {
        use ipc_types::scenario::Obstacle;
        let wall = Obstacle::Rect {
            min: [0.0, 0.45],
            max: [1.0, 0.6],
        };
        let run = |x: [f64; 2]| {
            let mut p = params(true);
            p.robots = 4;
            p.obstacles = vec![wall.clone()];
            let mut c = NmSsc::new(&p);
            let at = [[0.2, 0.2], [0.4, 0.2], [0.3, 0.05]];
            let mut told = Vec::new();
            for tick in 0..5u64 {
                let nbs: Vec<Neighbour> = (0..3)
                    .map(|k| Neighbour {
                        tick,
                        ..neighbour(k as u32 + 1, at[k], Some(x))
                    })
                    .collect();
                let out = c.step(
                    &sense(tick, [0.3, 0.3, 0.0], 5.0, 2.0),
                    &nbs,
                    &FixedClock(tick as f64 * 0.01),
                );
                told.push(out.estimate);
            }
            told
        };
        let inside = run([0.5, 0.5]);
        assert!(inside.iter().all(|e| e.is_none()), "{inside:?}");
        let beside = run([0.5, 0.44]);
        assert!(beside.iter().all(|e| e == &Some([0.5, 0.44])), "{beside:?}");
    }

    /// A robot alone, with no estimate, just east of a wall with the peak behind it: once its
    /// own fit holds enough readings to slope, it goes round the wall (before the fit finds
    /// the peak) instead of climbing into it. With the wall farther than NEAR_OBSTACLE_M, or
    /// nothing in the way, it never does.
    #[test]
    fn a_robot_alone_goes_round_the_wall_its_own_slope_leads_into() {
        use crate::controller::lone_wall::{field, figure, wall};
        use ipc_types::scenario::Obstacle;
        let run = |obstacles: Vec<Obstacle>| {
            let mut p = params(true);
            p.robots = 1;
            p.obstacles = obstacles;
            let mut c = NmSsc::new(&p);
            let mut round = Vec::new();
            for tick in 0..200u64 {
                let pose = figure(tick);
                c.step(
                    &sense(tick, pose, field([pose[0], pose[1]]) + 2.0, 2.0),
                    &[],
                    &FixedClock(tick as f64 * 0.01),
                );
                round.push(c.went_round());
            }
            (c, round)
        };
        // The figure keeps within 0.1 m of the origin: the east face of the shared case's
        // wall stays at least NEAR_OBSTACLE_M away; moved 0.15 m east, it comes within 0.15 m.
        let Obstacle::Rect { min, max } = wall() else {
            unreachable!("the shared wall is a rectangle")
        };
        assert!(-0.1 - max[0] >= NEAR_OBSTACLE_M);
        let near = Obstacle::Rect {
            min: [min[0] + 0.15, min[1]],
            max: [max[0] + 0.15, max[1]],
        };
        let (c, round) = run(vec![near]);
        let slope = c.fit().model().unwrap().gradient([0.0, 0.0]);
        assert!(
            slope[0] < 0.0 && slope[1].abs() < -0.2 * slope[0],
            "{slope:?}"
        );
        let first = round.iter().position(|r| *r).expect("goes round");
        assert!(first > 0, "not before the fit slopes");
        let (_, far) = run(vec![wall()]);
        assert!(
            far.iter().all(|r| !r),
            "the wall is not near yet: ESC climbs"
        );
        let (_, open) = run(Vec::new());
        assert!(
            open.iter().all(|r| !r),
            "nothing in the way: ESC climbs straight"
        );
    }

    /// A robot settled on the team's estimate that then hears nobody for LONELY_S, with no
    /// peak of its own (a flat field), dithers again at full size; until then it stays settled.
    #[test]
    fn a_robot_that_hears_nobody_seeks_again_on_its_own() {
        let mut p = params(true);
        p.robots = 4;
        let mut c = NmSsc::new(&p);
        let x = [1.0, 0.0];
        let mates = |tick: u64| -> Vec<Neighbour> {
            [[1.2, 0.1], [0.85, 0.2], [0.95, -0.2]]
                .iter()
                .zip(1u32..)
                .map(|(&q, id)| Neighbour {
                    tick,
                    light: 5.0,
                    ..neighbour(id, q, Some(x))
                })
                .collect()
        };
        let mut pose = [0.8, -0.1, 0.0];
        let mut step = |k: u64, heard: u64, c: &mut NmSsc| {
            let out = c.step(
                &sense(k, pose, 7.0, 2.0),
                &mates(heard),
                &FixedClock(k as f64 * 0.01),
            );
            pose = crate::controller::safety::advance(pose, out.v, out.omega, 0.01);
        };
        for k in 0..1000 {
            step(k, k, &mut c);
        }
        assert_eq!(
            c.sigma(),
            0.0,
            "settled in its slot round the team's estimate"
        );
        // The beacons stop at tick 999 (the robot keeps the last ones it had).
        for k in 1000..1099 {
            step(k, 999, &mut c);
            assert_eq!(c.sigma(), 0.0, "tick {k}: still settled");
        }
        for k in 1099..1110 {
            step(k, 999, &mut c);
        }
        assert_eq!(c.sigma(), 1.0, "nobody heard for a second: the full dither");
    }

    /// Forty own readings round 5.0 that alternate by ± `amplitude`: the robot's tick-to-tick
    /// noise becomes known.
    fn own_noise(c: &mut NmSsc, amplitude: f64) {
        for k in 0..40 {
            c.noise
                .add(5.0 + if k % 2 == 0 { amplitude } else { -amplitude }, 0.01);
        }
    }

    /// This tick's readings for a robot at `own` among `nbs`, every light 1.0 (flat).
    fn flat(c: &mut NmSsc, own: [f64; 2], tick: u64, nbs: &[Neighbour]) {
        c.readings(tick, [own[0], own[1], 0.0], 1.0, nbs);
    }

    /// Without an estimate a robot keeps within TETHER_M of the centre of those it hears,
    /// unless it hears the whole team; inside that it is left alone (on flat readings: no
    /// slope to climb).
    #[test]
    fn a_robot_without_an_estimate_stays_within_hearing() {
        let mut p = params(true);
        p.robots = 10;
        let mut c = NmSsc::new(&p);
        let nbs = [
            neighbour(1, [0.0, 0.0], None),
            neighbour(2, [0.0, 0.3], Some([5.0, 5.0])),
            neighbour(3, [0.3, 0.0], None),
            neighbour(4, [-0.3, -0.3], None),
        ];
        // 2 m east of the centre (0, 0): pulled back west by pull · (2 − TETHER_M).
        flat(&mut c, [2.0, 0.0], 0, &nbs);
        let u = c.gather([2.0, 0.0], 0, 0.0);
        let want = (c.pull * (2.0 - TETHER_M)).min(c.v_max);
        assert!((u[0] + want).abs() < 1e-9 && u[1].abs() < 1e-9, "{u:?}");
        // Within the tether: nothing.
        flat(&mut c, [0.5, 0.0], 0, &nbs);
        assert_eq!(c.gather([0.5, 0.0], 0, 0.0), [0.0; 2]);
        // Hearing every live teammate (four neighbours, five dead, itself): nothing either.
        flat(&mut c, [2.0, 0.0], 0, &nbs);
        assert_eq!(c.gather([2.0, 0.0], 5, 0.0), [0.0; 2]);
        // A neighbour silent too long does not count.
        let stale = [neighbour(1, [3.0, 0.0], None)];
        flat(&mut c, [0.0, 0.0], 1000, &stale);
        assert_eq!(c.gather([0.0, 0.0], 0, 0.0), [0.0; 2]);
        // On a team slope rising north, it climbs north at TEAM_ASCENT_M_S.
        let mut sloped = nbs.to_vec();
        sloped.push(neighbour(5, [0.2, -0.4], None));
        for nb in &mut sloped {
            nb.light = 1.0 + 0.5 * nb.pose[1];
        }
        c.readings(0, [0.5, 0.0, 0.0], 1.0, &sloped);
        let u = c.gather([0.5, 0.0], 0, 0.0);
        assert!(
            u[0].abs() < 1e-6 && (u[1] - TEAM_ASCENT_M_S).abs() < 1e-6,
            "{u:?}"
        );
    }

    /// In a ring a robot that hears both its ring neighbours hears all it ever can, wherever it
    /// goes: no tether pulls it back towards them. One that hears only one of them (the other
    /// silent) is still held.
    #[test]
    fn in_a_ring_a_robot_that_hears_both_its_neighbours_is_not_tethered() {
        let mut p = params(true);
        p.robots = 7;
        p.topology = Topology::Ring;
        let mut c = NmSsc::new(&p);
        let both = [
            neighbour(1, [0.0, 0.3], None),
            neighbour(6, [0.0, -0.3], None),
        ];
        flat(&mut c, [2.0, 0.0], 0, &both);
        assert_eq!(c.gather([2.0, 0.0], 0, 0.0), [0.0; 2]);
        // Neighbour 6 silent: pulled back west towards neighbour 1.
        let one = [neighbour(1, [0.0, 0.0], None)];
        flat(&mut c, [2.0, 0.0], 0, &one);
        let u = c.gather([2.0, 0.0], 0, 0.0);
        let want = (c.pull * (2.0 - TETHER_M)).min(c.v_max);
        assert!((u[0] + want).abs() < 1e-9 && u[1].abs() < 1e-9, "{u:?}");
        // The same two neighbours heard in `range` topology: held.
        p.topology = Topology::Range;
        let mut r = NmSsc::new(&p);
        flat(&mut r, [2.0, 0.0], 0, &both);
        assert!(r.gather([2.0, 0.0], 0, 0.0)[0] < 0.0);
    }

    /// In `range` topology the tether holds even for a robot that hears the whole team (in
    /// `all` it is left alone, as above); and with a wall between the robot and the centre,
    /// the tether takes the way round it rather than pressing the robot into the wall.
    #[test]
    fn in_range_the_tether_holds_though_all_are_heard_and_goes_round_a_wall() {
        let nbs = [
            neighbour(1, [0.0, 0.0], None),
            neighbour(2, [0.0, 0.3], None),
            neighbour(3, [0.3, 0.0], None),
        ];
        let mut p = params(true);
        p.robots = 4;
        let mut all = NmSsc::new(&p);
        flat(&mut all, [2.0, 0.0], 0, &nbs);
        assert_eq!(
            all.gather([2.0, 0.0], 0, 0.0),
            [0.0; 2],
            "all: hears all, left alone"
        );
        p.topology = Topology::Range;
        let mut range = NmSsc::new(&p);
        flat(&mut range, [2.0, 0.0], 0, &nbs);
        let u = range.gather([2.0, 0.0], 0, 0.0);
        // Straight back at the centre (0.1, 0.1), from 1.9 m east and 0.1 m south of it.
        assert!(u[0] < -0.1, "range: pulled back, {u:?}");
        assert!(
            (u[1] / u[0] + 0.1 / 1.9).abs() < 1e-9,
            "at the centre: {u:?}"
        );

        // A wall 1.4 m long between the robot (2 m east) and the centre (0.1, 0.1).
        p.obstacles = vec![Obstacle::Rect {
            min: [0.9, -0.6],
            max: [1.0, 0.8],
        }];
        let mut walled = NmSsc::new(&p);
        flat(&mut walled, [2.0, 0.0], 0, &nbs);
        let u = walled.gather([2.0, 0.0], 0, 0.0);
        let speed = u[0].hypot(u[1]);
        // Towards a corner of the wall: west, and clearly north or south of the straight line
        // (heading straight at the centre would point within 3 degrees of due west).
        assert!(u[0] < 0.0 && speed > 0.1, "{u:?}");
        assert!(
            u[1].abs() / speed > 0.2,
            "heads for a corner, not into the wall: {u:?}"
        );
    }

    /// The pull on probation: with fewer than 2F + 1 neighbours heard and nothing of its own,
    /// the robot heads for a neighbour's estimate; where its own track heads that way and its
    /// readings fall, that neighbour is never probed again and the next one is; a flat track
    /// proves nothing, and a probe ends for good after PROBATION_S; 2F + 1 neighbours heard, or
    /// a robot that may not probe, probes nothing.
    #[test]
    fn a_robot_that_cannot_join_probes_a_neighbours_estimate_and_drops_one_its_track_finds_downhill(
    ) {
        let mut p = params(true);
        p.robots = 5;
        p.cfg.resilience_f = 1;
        let mut c = NmSsc::new(&p);
        let at = |id, p, e| Neighbour {
            tick: 100,
            ..neighbour(id, p, e)
        };
        let east = at(1, [0.3, 0.0], Some([2.0, 0.0]));
        let west = at(2, [-0.3, 0.0], Some([-2.0, 0.0]));
        let nbs = [east, west];
        // The two neighbours as heard at `tick`.
        let now = |tick: u64| [Neighbour { tick, ..east }, Neighbour { tick, ..west }];
        // The last HISTORY ticks up to `tick`, driving east 1 cm a tick from x = 0, readings
        // `light(x)` with a wiggle of ±0.01, so that the track's standard error is not zero.
        let drive = |c: &mut NmSsc, tick: u64, light: &dyn Fn(f64) -> f64| {
            for k in 0..HISTORY as u64 {
                let t = tick - (HISTORY as u64 - 1) + k;
                let x = 0.01 * k as f64;
                let wiggle = if k % 2 == 0 { 0.01 } else { -0.01 };
                c.history.record(t, [x, 0.0], light(x) + wiggle, 0.0);
            }
            let pos = [0.01 * (HISTORY - 1) as f64, 0.0];
            c.readings(tick, [pos[0], pos[1], 0.0], light(pos[0]), &now(tick));
            pos
        };
        let falling = |x: f64| 1.0 - 2.0 * x;
        // A flat track proves nothing: the first neighbour's estimate, east, is probed.
        let pos = drive(&mut c, 100, &|_| 1.0);
        assert_eq!(
            c.probation(100, 0.01, pos, true, &now(100)),
            Some([2.0, 0.0])
        );
        // Readings falling 2 per metre as it drives east, towards that estimate: one verdict,
        // and every tick after it whose track shares readings with the first, keep it...
        let first = 101;
        let confirm = first + DOWNHILL_CONFIRM_TICKS;
        for tick in first..confirm {
            let pos = drive(&mut c, tick, &falling);
            assert_eq!(
                c.probation(tick, 0.01, pos, true, &now(tick)),
                Some([2.0, 0.0]),
                "tick {tick}"
            );
        }
        // ... and a second verdict, from a track that shares none, drops it.
        let pos = drive(&mut c, confirm, &falling);
        assert_eq!(c.probation(confirm, 0.01, pos, true, &now(confirm)), None);
        // The next tick the other neighbour's (west, behind the track, so not tested by it).
        let next = confirm + 1;
        let pos = drive(&mut c, next, &falling);
        assert_eq!(
            c.probation(next, 0.01, pos, true, &now(next)),
            Some([-2.0, 0.0])
        );
        // The first is never probed again, however its readings look.
        let lone = [Neighbour {
            tick: next + 1,
            ..east
        }];
        c.readings(next + 1, [0.0, 0.0, 0.0], 1.0, &lone);
        assert_eq!(c.probation(next + 1, 0.01, [0.0, 0.0], true, &lone), None);
        // A verdict with no second within DOWNHILL_WITHIN_TICKS is forgotten: a verdict after
        // that is a first one again.
        let mut once = NmSsc::new(&p);
        let pos = drive(&mut once, 100, &falling);
        assert_eq!(
            once.probation(100, 0.01, pos, true, &now(100)),
            Some([2.0, 0.0])
        );
        let again = 100 + DOWNHILL_WITHIN_TICKS + 1;
        let pos = drive(&mut once, again, &falling);
        assert_eq!(
            once.probation(again, 0.01, pos, true, &now(again)),
            Some([2.0, 0.0])
        );
        let second = again + DOWNHILL_CONFIRM_TICKS;
        let pos = drive(&mut once, second, &falling);
        assert_eq!(once.probation(second, 0.01, pos, true, &now(second)), None);
        // The second is followed for PROBATION_S, and not a tick beyond.
        let last = next + (PROBATION_S / 0.01).round() as u64;
        for tick in [last, last + 1] {
            let later = [Neighbour { tick, ..west }];
            let pos = drive(&mut c, tick, &|_| 1.0);
            let want = (tick == last).then_some([-2.0, 0.0]);
            assert_eq!(
                c.probation(tick, 0.01, pos, true, &later),
                want,
                "tick {tick}"
            );
        }
        let later = [Neighbour {
            tick: last + 2,
            ..west
        }];
        assert_eq!(c.probation(last + 2, 0.01, [0.0, 0.0], true, &later), None);
        // A term run out is a pause, not a verdict: PROBATION_S after it, and not a tick
        // before, the second is probed again.
        let again = last + 1 + (PROBATION_S / 0.01) as u64;
        for tick in [again - 1, again] {
            let later = [Neighbour { tick, ..west }];
            c.readings(tick, [0.0, 0.0, 0.0], 1.0, &later);
            let want = (tick == again).then_some([-2.0, 0.0]);
            assert_eq!(
                c.probation(tick, 0.01, [0.0, 0.0], true, &later),
                want,
                "tick {tick}"
            );
        }
        // Falling readings towards an estimate within the formation's disc round it prove
        // nothing: the peak may lie between the robot and the estimate.
        let mut near = NmSsc::new(&p);
        let close = [at(1, [0.3, 0.0], Some([0.25, 0.0])), west];
        let pos = drive(&mut near, 100, &|x| 1.0 - 2.0 * x);
        assert!(0.25 - pos[0] < near.formation.outer_radius(p.robots as usize));
        assert!(near
            .history
            .track(100)
            .is_some_and(|t| t.slope < -TRACK_Z * t.se));
        assert_eq!(
            near.probation(100, 0.01, pos, true, &close),
            Some([0.25, 0.0])
        );
        // Rising readings towards the estimate keep it.
        let mut fresh = NmSsc::new(&p);
        let pos = drive(&mut fresh, 100, &|x| 1.0 + 2.0 * x);
        assert_eq!(
            fresh.probation(100, 0.01, pos, true, &nbs),
            Some([2.0, 0.0])
        );
        // A robot that may not probe (it has an estimate or a peak of its own, or is lonely).
        assert_eq!(fresh.probation(100, 0.01, pos, false, &nbs), None);
        // 2F + 1 = 3 neighbours heard: W-MSR can give it a value, so no probation.
        let three = [east, west, at(3, [0.0, 0.3], None)];
        fresh.readings(101, [pos[0], pos[1], 0.0], 1.0, &three);
        assert_eq!(fresh.probation(101, 0.01, pos, true, &three), None);
    }

    #[test]
    fn noise_cancellation_reports_main_minus_reference() {
        for (cancel, expected) in [(true, 5.0), (false, 7.0)] {
            let mut c = NmSsc::new(&params(cancel));
            let out = c.step(&sense(0, [0.0; 3], 7.0, 2.0), &[], &FixedClock(0.0));
            assert_eq!(out.light, expected);
            assert_eq!(out.v, 0.3);
        }
    }

    /// By the cosine law a lamp's readings are a paraboloid in [`lamp_form`]: the form less
    /// its value at the foot of the lamp grows as d², with the slope the form's derivative.
    #[test]
    fn the_lamp_form_makes_a_lamps_readings_a_paraboloid() {
        let (i, h) = (10.0, 0.8);
        let s = |d: f64| i * h / (d * d + h * h).powf(1.5);
        let top = lamp_form(s(0.0));
        let per_d2: Vec<f64> = [0.1, 0.3, 0.7, 1.5, 3.0]
            .iter()
            .map(|&d| (lamp_form(s(d)) - top) / (d * d))
            .collect();
        for k in &per_d2 {
            assert!((k / per_d2[0] - 1.0).abs() < 1e-9, "{per_d2:?}");
        }
        // The raw readings are not: the same ratio falls by half from 0.1 m to 0.7 m.
        let raw = |d: f64| (s(d) - s(0.0)) / (d * d);
        assert!(raw(0.7) / raw(0.1) < 0.6, "{}", raw(0.7) / raw(0.1));
        assert_eq!(lamp_slope(LAMP_J0), 1.0);
        for j in [0.5, 3.0, 10.0, 15.6] {
            let e = 1e-6 * j;
            let fd = (lamp_form(j + e) - lamp_form(j - e)) / (2.0 * e);
            assert!((fd / lamp_slope(j) - 1.0).abs() < 1e-6, "{j}: {fd}");
        }
        // Below the floor the form is flat.
        assert_eq!(lamp_form(-1.0), lamp_form(LAMP_FLOOR));
    }

    /// A lone robot's shapes and path over 30 s from (1.0, −0.8) on a field of the squared
    /// distance from the origin, with `controller.lamp_form` as given. Its readings have a
    /// noise of σ = 0.02 (uniform, keyed by tick), the scenarios' usual `sensor_std`.
    fn alone_on(field: impl Fn(f64) -> f64, lamp_form: bool) -> (Vec<FitShape>, Vec<[f64; 3]>) {
        let mut p = params(true);
        p.cfg.lamp_form = Some(lamp_form);
        let mut c = NmSsc::new(&p);
        let mut pose = [1.0, -0.8, 0.4];
        let (mut shapes, mut path) = (Vec::new(), Vec::new());
        for k in 0..3000u64 {
            let noise = 0.02 * 12f64.sqrt() * (ipc_types::rng::uniform(0, 0, k, 0, 0) - 0.5);
            let z = field(pose[0] * pose[0] + pose[1] * pose[1]) + noise;
            let out = c.step(
                &sense(k, pose, z + 2.0, 2.0),
                &[],
                &FixedClock(k as f64 * 0.01),
            );
            shapes.push(c.shape());
            pose = crate::controller::safety::advance(pose, out.v, out.omega, 0.01);
            path.push(pose);
        }
        (shapes, path)
    }

    /// [`alone_on`] under a lamp (I = 10, h0 = 0.8 m) at the origin.
    fn under_a_lamp(lamp_form: bool) -> (Vec<FitShape>, Vec<[f64; 3]>) {
        alone_on(|d2| 10.0 * 0.8 / (d2 + 0.64).powf(1.5), lamp_form)
    }

    /// With `controller.lamp_form` on, a lone robot under a lamp takes the lamp form for its
    /// fit and settles at the lamp's foot; on a quadratic field (the test below) and on a
    /// gaussian (the next) it keeps the raw readings. Off, it never takes it.
    #[test]
    fn a_robot_under_a_lamp_fits_the_lamp_form_and_settles_at_its_foot() {
        let (shapes, path) = under_a_lamp(true);
        assert_eq!(shapes[0], FitShape::Raw);
        let switched = shapes.iter().position(|&s| s == FitShape::Lamp);
        assert!(switched.is_some(), "never took the lamp form");
        assert!(shapes[switched.unwrap_or(0)..]
            .iter()
            .all(|&s| s == FitShape::Lamp));
        for p in &path[2000..] {
            assert!(p[0].hypot(p[1]) < 0.05, "{p:?}");
        }
        // Off, the same robot keeps the raw form throughout.
        let (shapes, _) = under_a_lamp(false);
        assert!(shapes.iter().all(|&s| s == FitShape::Raw));
    }

    /// On a gaussian (peak 9, σ = 1.1 m, `ring-gauss-8`'s) the lamp form fits the readings
    /// better than the raw form does, but not by [`LAMP_SWITCH_RATIO`]: the robot keeps the
    /// raw readings and settles near the peak (within 0.2 m, the papers' goal radius: the
    /// noise on so flat a top leaves it about 0.1 m off).
    #[test]
    fn a_robot_on_a_gaussian_keeps_the_raw_form() {
        let (shapes, path) = alone_on(|d2| 9.0 * (-d2 / (2.0 * 1.1 * 1.1)).exp(), true);
        assert!(
            shapes.iter().all(|&s| s == FitShape::Raw),
            "took the lamp form"
        );
        for p in &path[2000..] {
            assert!(p[0].hypot(p[1]) < 0.2, "{p:?}");
        }
    }

    /// A lone robot on an exact quadratic: far away it dithers at full strength, at the source
    /// the dither has shrunk away and the robot stays put.
    #[test]
    fn the_dither_shrinks_near_the_source_and_the_robot_stops_there() {
        let mut p = params(true);
        // The lamp form on (the default), a quadratic field still keeps the raw readings (below).
        p.cfg.lamp_form = Some(true);
        let mut c = NmSsc::new(&p);
        let mut pose = [1.2, -0.9, 0.4];
        let mut sigmas = Vec::new();
        let mut path = Vec::new();
        for k in 0..3000u64 {
            let t = k as f64 * 0.01;
            let z = 10.0 - pose[0] * pose[0] - pose[1] * pose[1];
            let out = c.step(&sense(k, pose, z + 2.0, 2.0), &[], &FixedClock(t));
            sigmas.push(c.sigma());
            pose = crate::controller::safety::advance(pose, out.v, out.omega, 0.01);
            path.push(pose);
        }
        assert_eq!(sigmas[0], 1.0);
        assert!(sigmas[2999] < 0.05, "σ at the end {}", sigmas[2999]);
        // A quadratic field: the raw readings are the exact form, and the fit keeps them.
        assert_eq!(c.shape(), FitShape::Raw);
        let r = |p: &[f64; 3]| p[0].hypot(p[1]);
        for p in &path[2000..] {
            assert!(r(p) < 0.05, "{p:?}");
        }
        // It has stopped: the last second moves it by less than a centimetre.
        let last = &path[2900..];
        let travel: f64 = last
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum();
        assert!(travel < 0.01, "{travel}");
    }

    /// The pull to the slot goes round the map: a robot inside a cup that opens east, whose
    /// three teammates sit at the peak west of it, reporting it as their estimate, leaves the
    /// cup and reaches them by the way round; pulled straight at its slot it would slide along
    /// the cup's back into a corner and stay there. With nothing in the way it goes straight.
    #[test]
    fn the_pull_to_the_slot_goes_round_the_map() {
        use ipc_types::scenario::Obstacle;
        let peak = [-2.0, 0.0];
        let f = |p: [f64; 2]| 10.0 - 0.5 * ((p[0] - peak[0]).powi(2) + (p[1] - peak[1]).powi(2));
        let rect = |min: [f64; 2], max: [f64; 2]| Obstacle::Rect { min, max };
        let cup = vec![
            rect([-0.9, -1.2], [-0.8, 1.2]),
            rect([-0.9, 1.1], [0.6, 1.2]),
            rect([-0.9, -1.2], [0.6, -1.1]),
        ];
        let inside = |p: &[f64; 3]| cup.iter().any(|o| o.signed_distance([p[0], p[1]]) < 0.0);
        let run = |obstacles: Vec<Obstacle>| {
            let mut p = params(true);
            p.robots = 4;
            p.obstacles = obstacles;
            let mut c = NmSsc::new(&p);
            let mut pose = [0.0, 0.0, std::f64::consts::PI];
            let mut path = Vec::new();
            for k in 0..3000u64 {
                let mates: Vec<Neighbour> = [[-2.0, 0.3], [-2.3, -0.2], [-1.8, -0.3]]
                    .iter()
                    .zip(1u32..)
                    .map(|(&q, id)| Neighbour {
                        tick: k,
                        light: f(q),
                        ..neighbour(id, q, Some(peak))
                    })
                    .collect();
                let own = [pose[0], pose[1]];
                let out = c.step(
                    &sense(k, pose, f(own) + 2.0, 2.0),
                    &mates,
                    &FixedClock(k as f64 * 0.01),
                );
                pose = crate::controller::safety::advance(pose, out.v, out.omega, 0.01);
                path.push(pose);
            }
            path
        };
        let near_peak = |p: &[f64; 3]| (p[0] - peak[0]).hypot(p[1] - peak[1]) < 0.6;
        let walled = run(cup.clone());
        // It never enters the cup's walls, leaves by its mouth and ends with its team.
        assert!(walled.iter().all(|p| !inside(p)));
        assert!(walled.iter().any(|p| p[0] > 0.6), "left by the mouth");
        assert!(near_peak(walled.last().unwrap()), "{:?}", walled.last());
        // In the open it goes nearly straight there.
        let open = run(Vec::new());
        assert!(near_peak(open.last().unwrap()), "{:?}", open.last());
        assert!(open.iter().all(|p| p[1].abs() < 0.8), "straight");
    }
}
