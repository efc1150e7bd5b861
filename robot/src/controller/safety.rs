//! The control-barrier-function safety filter that nm-ssc and gradient share (Wang, Ames,
//! Egerstedt, "Safety barrier certificates for collisions-free multirobot systems", IEEE T-RO
//! 2017).
//!
//! A unicycle cannot move sideways, so the filter works on a look-ahead point
//! q = p + ℓ(cos θ, sin θ), which is fully actuated: a velocity u of q maps to
//! v = u·(cos θ, sin θ) and ω = u·(−sin θ, cos θ)/ℓ, and back. Every other robot j adds the
//! barrier h_ij = |q_i − q_j|² − (D_s + 2ℓ)² with the condition ḣ ≥ −γ h; since |p − q| = ℓ,
//! h_ij ≥ 0 keeps the centres at least D_s apart. Robot i takes half of each pairwise
//! condition, trusting j to take the other half; it takes all of it for a neighbour that has
//! gone silent (whose last command the world holds) — and dead robots and the static
//! obstacles enter as fixed obstacles, kept at the robot's clearance from their surface.
//! The speed and turn-rate limits are linear constraints on u as well, so the filter solves
//!
//!   min |u − u_nom|²  subject to  a_k·u ≥ b_k,
//!
//! a quadratic programme in two unknowns, exactly: the optimum is u_nom, the projection of
//! u_nom onto one constraint line, or a vertex where two lines meet. When every barrier is
//! non-negative, u = 0 satisfies every constraint, so the programme is feasible. When some
//! barrier is already negative (noise, a start inside the margin, a squeeze) and the
//! constraints conflict, the violated constraints are relaxed towards "do not get worse" by
//! the smallest common fraction that makes the programme feasible, which is the least
//! violating choice of that family; at full relaxation u = 0 is feasible again.
//!
//! Beyond the barrier proper, the filter turns a nominal velocity that points into a nearby
//! obstacle along its surface ([`DETOUR_RANGE_M`]), so a robot whose goal lies straight behind
//! one slides round it instead of stalling; it can let the robot back up (the control point
//! then sits ℓ behind the centre, [`SafetyFilter::with_reversing`]); and it offers a nominal
//! push that spreads a crowd ([`SafetyFilter::spread`]). None of these weakens the
//! constraints.
//!
//! The filter trusts reported poses (SPEC §4): they stand for onboard range sensing.

use ipc_types::scenario::Obstacle;
use ipc_types::{MAX_DEAD_OBSTACLES, MAX_ROBOTS, MAX_SENSED};

use super::{Neighbour, Params, Sense};

/// A neighbour whose latest beacon is older than this many ticks is treated as silent: the
/// robot takes its whole share of the barrier and extrapolates it with its last command (the
/// world holds a silent robot's last command).
pub const SILENT_AFTER_TICKS: u64 = 10;

/// A silent neighbour is extrapolated with its last command for at most this many ticks.
const MAX_EXTRAPOLATION_TICKS: u64 = 1000;

/// A neighbour whose last reported position is this close to a dead robot is that dead robot:
/// the dead list, which has its true resting place, stands for it.
const SAME_AS_DEAD_M: f64 = 0.06;

/// Neighbours closer than the barrier's spacing times 1 + this push each other apart in the
/// nominal command ([`SafetyFilter::spread`]).
pub const CROWD_MARGIN: f64 = 0.03;

/// Gain of that push, 1/s.
pub const CROWD_GAIN: f64 = 10.0;

/// Reversing switches when the nominal velocity points more than acos(−0.2) ≈ 100° away from
/// the current driving direction ([`SafetyFilter::with_reversing`]).
const REVERSE_COS: f64 = 0.2;

/// A nominal velocity slower than this (m/s) never switches the driving direction: noise.
const REVERSE_MIN_MPS: f64 = 0.2;

/// Within this distance (metres) of an obstacle's margin, a nominal velocity into the
/// obstacle is turned along it ([`SafetyFilter::filter`]).
pub const DETOUR_RANGE_M: f64 = 0.15;

/// A robot keeps the side it slides round a map obstacle to until it is this far (metres)
/// beyond that obstacle's margin ([`SafetyFilter::filter`]).
pub const DETOUR_RELEASE_M: f64 = 2.0 * DETOUR_RANGE_M;

/// The speed (m/s, along the constraint's normal) at which a broken barrier is restored; below
/// ℓ·ω_max, so that the robot can restore it sideways too.
pub const RECOVERY_MPS: f64 = 0.02;

/// Slack of the feasibility test, in the units of a·u.
const FEASIBILITY_TOL: f64 = 1e-9;

/// Bisection steps of the relaxation when the programme is infeasible.
const RELAX_STEPS: u32 = 30;

/// One linear constraint a·u ≥ b on the look-ahead velocity u.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    /// Normal a.
    pub a: [f64; 2],
    /// Bound b.
    pub b: f64,
}

/// The answer of [`solve_qp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSolution {
    /// The filtered velocity.
    pub u: [f64; 2],
    /// 0 when every constraint holds; otherwise the fraction by which the violated constraints
    /// (b > 0) were relaxed towards b = 0.
    pub relaxation: f64,
}

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// The bound of `c` relaxed by `s` ∈ [0, 1]: constraints that exclude u = 0 move towards
/// b = 0; the others stay.
#[inline]
fn bound(c: &HalfPlane, s: f64) -> f64 {
    if c.b > 0.0 {
        c.b * (1.0 - s)
    } else {
        c.b
    }
}

fn feasible(u: [f64; 2], cons: &[HalfPlane], s: f64) -> bool {
    cons.iter()
        .all(|c| dot(c.a, u) >= bound(c, s) - FEASIBILITY_TOL * (1.0 + c.b.abs()))
}

/// The exact minimiser of |u − u0|² over the constraints relaxed by `s`, if any point
/// satisfies them.
fn best(u0: [f64; 2], cons: &[HalfPlane], s: f64) -> Option<[f64; 2]> {
    if feasible(u0, cons, s) {
        return Some(u0);
    }
    // A feasible projection onto a violated constraint's line is optimal: the feasible set
    // lies inside that constraint's half-plane, whose nearest point to u0 it is.
    for c in cons {
        let b = bound(c, s);
        let n2 = dot(c.a, c.a);
        let viol = b - dot(c.a, u0);
        if viol > 0.0 && n2 > 0.0 {
            let u = [u0[0] + viol / n2 * c.a[0], u0[1] + viol / n2 * c.a[1]];
            if feasible(u, cons, s) {
                return Some(u);
            }
        }
    }
    // Otherwise the optimum is a vertex: the nearest feasible intersection of two lines.
    let mut out: Option<([f64; 2], f64)> = None;
    for (i, ci) in cons.iter().enumerate() {
        for cj in &cons[i + 1..] {
            let det = ci.a[0] * cj.a[1] - ci.a[1] * cj.a[0];
            let scale = dot(ci.a, ci.a).sqrt() * dot(cj.a, cj.a).sqrt();
            if det.abs() <= 1e-12 * scale {
                continue;
            }
            let (bi, bj) = (bound(ci, s), bound(cj, s));
            let u = [
                (bi * cj.a[1] - bj * ci.a[1]) / det,
                (ci.a[0] * bj - cj.a[0] * bi) / det,
            ];
            if feasible(u, cons, s) {
                let cost = dist2(u, u0);
                if out.is_none_or(|(_, c)| cost < c) {
                    out = Some((u, cost));
                }
            }
        }
    }
    out.map(|(u, _)| u)
}

/// min |u − u_nom|² subject to every `a·u ≥ b` of `cons`, solved exactly. When the
/// constraints conflict, those that exclude u = 0 are relaxed towards b = 0 by the smallest
/// common fraction that restores feasibility; `u = 0` is feasible at full relaxation, so an
/// answer always exists (with no constraints at all, it is u_nom).
pub fn solve_qp(u_nom: [f64; 2], cons: &[HalfPlane]) -> QpSolution {
    if let Some(u) = best(u_nom, cons, 0.0) {
        return QpSolution { u, relaxation: 0.0 };
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..RELAX_STEPS {
        let mid = 0.5 * (lo + hi);
        if best(u_nom, cons, mid).is_some() {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    QpSolution {
        u: best(u_nom, cons, hi).unwrap_or([0.0, 0.0]),
        relaxation: hi,
    }
}

/// The unit vector (cos θ, sin θ) of `pose`'s heading θ.
fn heading(pose: [f64; 3]) -> [f64; 2] {
    let (s, c) = pose[2].sin_cos();
    [c, s]
}

/// The barrier of two robots' control points q and q_j kept `reach` apart: its gradient in
/// q, a = 2(q − q_j), and its value h = |q − q_j|² − reach².
fn pair_barrier(q: [f64; 2], qj: [f64; 2], reach: f64) -> ([f64; 2], f64) {
    let d = [q[0] - qj[0], q[1] - qj[1]];
    ([2.0 * d[0], 2.0 * d[1]], dot(d, d) - reach * reach)
}

/// A pose advanced by `t` seconds of constant (v, ω) along the exact unicycle arc.
pub fn advance(pose: [f64; 3], v: f64, omega: f64, t: f64) -> [f64; 3] {
    advance_sin_cos(pose, v, omega, t).0
}

/// [`advance`], with the sine and cosine of the heading it arrives at.
pub fn advance_sin_cos(pose: [f64; 3], v: f64, omega: f64, t: f64) -> ([f64; 3], (f64, f64)) {
    let [x, y, th] = pose;
    let dth = omega * t;
    let (s0, c0) = th.sin_cos();
    if dth.abs() < 1e-9 {
        ([x + v * t * c0, y + v * t * s0, th + dth], (s0, c0))
    } else {
        let r = v / omega;
        let (s1, c1) = (th + dth).sin_cos();
        ([x + r * (s1 - s0), y - r * (c1 - c0), th + dth], (s1, c1))
    }
}

/// Signed distance from `q` to the obstacle's boundary (negative inside) and the outward unit
/// normal there, which is the gradient of the signed distance.
pub fn obstacle_distance(o: &Obstacle, q: [f64; 2]) -> (f64, [f64; 2]) {
    match o {
        Obstacle::Circle { center, radius_m } => {
            let d = [q[0] - center[0], q[1] - center[1]];
            let r = dot(d, d).sqrt();
            if r > 1e-12 {
                (r - radius_m, [d[0] / r, d[1] / r])
            } else {
                (-radius_m, [1.0, 0.0])
            }
        }
        Obstacle::Rect { min, max } => {
            let sd = o.signed_distance(q);
            if sd > 0.0 {
                let c = o.closest_point(q);
                let d = [q[0] - c[0], q[1] - c[1]];
                (sd, [d[0] / sd, d[1] / sd])
            } else {
                // Inside: the nearest face's outward normal.
                let faces = [
                    (q[0] - min[0], [-1.0, 0.0]),
                    (max[0] - q[0], [1.0, 0.0]),
                    (q[1] - min[1], [0.0, -1.0]),
                    (max[1] - q[1], [0.0, 1.0]),
                ];
                let (depth, n) = faces.into_iter().fold((f64::INFINITY, [1.0, 0.0]), |a, f| {
                    if f.0 < a.0 {
                        f
                    } else {
                        a
                    }
                });
                (-depth, n)
            }
        }
    }
}

/// What [`SafetyFilter::filter`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// Forward speed, within ±v_max.
    pub v: f64,
    /// Turn rate, within ±omega_max.
    pub omega: f64,
    /// The filtered look-ahead velocity.
    pub u: [f64; 2],
    /// The filter changed u_nom by more than rounding.
    pub active: bool,
    /// See [`QpSolution::relaxation`].
    pub relaxation: f64,
}

/// The safety filter of one robot, with its constraint buffer preallocated.
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    radius: f64,
    d_s: f64,
    ell: f64,
    gamma: f64,
    v_max: f64,
    omega_max: f64,
    /// The distance the centre keeps from an obstacle's or a dead robot's surface.
    clearance: f64,
    obstacles: Vec<Obstacle>,
    cons: Vec<HalfPlane>,
    reversing: bool,
    dir: f64,
    /// Keep the side of a detour round a map obstacle ([`SafetyFilter::with_kept_sides`]).
    keep_sides: bool,
    /// This tick's nominal follows a way round the map ([`SafetyFilter::steered_by_route`]):
    /// the way has chosen the side, and no kept side overrides it.
    routed: bool,
    /// Per map obstacle, the side (±1, 0 for none yet) the robot slides round it to, kept
    /// while the robot stays near it ([`DETOUR_RELEASE_M`]).
    sides: Vec<f64>,
    /// This tick's distance and outward normal of each map obstacle at the control point,
    /// from its barrier, for the detour.
    at_q: Vec<(f64, [f64; 2])>,
    /// Skip distant neighbours ([`never_active`](Self::never_active)); off only in the test
    /// that shows the skip changes nothing.
    skip_distant: bool,
}

impl SafetyFilter {
    /// The filter for the robot and tunables of `p`.
    pub fn new(p: &Params) -> Self {
        let t = p.cfg.tunables();
        let d_s = p.cfg.safety_distance_m.max(2.0 * p.radius_m);
        Self {
            radius: p.radius_m,
            d_s,
            ell: t.lookahead_m.max(1e-4),
            gamma: t.cbf_gamma,
            v_max: p.v_max,
            omega_max: p.omega_max,
            // Half the robot–robot safety distance, so that an obstacle gets the same margin
            // a robot gives another robot, but never less than the body radius.
            clearance: p.radius_m.max(0.5 * d_s),
            obstacles: p.obstacles.clone(),
            // Two per robot heard or sensed, dead robot and obstacle (look-ahead point and body
            // centre), four limits.
            cons: Vec::with_capacity(
                2 * (MAX_ROBOTS + MAX_SENSED + MAX_DEAD_OBSTACLES + p.obstacles.len()) + 4,
            ),
            reversing: false,
            dir: 1.0,
            keep_sides: false,
            routed: false,
            sides: vec![0.0; p.obstacles.len()],
            at_q: Vec::with_capacity(p.obstacles.len()),
            skip_distant: true,
        }
    }

    /// The look-ahead distance ℓ.
    pub fn lookahead(&self) -> f64 {
        self.ell
    }

    /// How far the body centre keeps from an obstacle's surface.
    pub fn clearance(&self) -> f64 {
        self.clearance
    }

    /// The centre distance D_s that robot pairs keep.
    pub fn safety_distance(&self) -> f64 {
        self.d_s
    }

    /// The centre distance below which neighbours push each other apart in the nominal
    /// command: the barrier's spacing D_s + 2ℓ times 1 + [`CROWD_MARGIN`].
    pub fn crowd_spacing(&self) -> f64 {
        (self.d_s + 2.0 * self.ell) * (1.0 + CROWD_MARGIN)
    }

    /// A nominal velocity that pushes the robot away from neighbours closer than
    /// [`crowd_spacing`](Self::crowd_spacing), [`CROWD_GAIN`] per metre of overlap.
    ///
    /// Not a safety measure (the barrier is): a team that crowds around one point would
    /// otherwise settle with the first arrival on the point and the others stuck behind it a
    /// whole spacing out, the barrier holding them where their pull points straight at it.
    /// Pushing apart makes the neighbours share the point, so the crowd centres on it.
    pub fn spread(&self, sense: &Sense<'_>, neighbours: &[Neighbour]) -> [f64; 2] {
        let range = self.crowd_spacing();
        let p = [sense.pose[0], sense.pose[1]];
        let mut u = [0.0, 0.0];
        for nb in neighbours {
            if !(nb.pose[0].is_finite() && nb.pose[1].is_finite()) {
                continue;
            }
            let d = [p[0] - nb.pose[0], p[1] - nb.pose[1]];
            // Well beyond the range on the squares, no `hypot` is needed to know it.
            if dot(d, d) > range * range * (1.0 + 1e-9) {
                continue;
            }
            let r = d[0].hypot(d[1]);
            if r < range && r > 1e-9 {
                let k = CROWD_GAIN * (range - r) / r;
                u = [u[0] + k * d[0], u[1] + k * d[1]];
            }
        }
        u
    }

    /// Lets the robot drive backwards when its nominal velocity points behind it (more than
    /// about 100° off its heading): the control point then sits ℓ behind the centre, and the
    /// robot backs up instead of first turning round on the spot. It switches back when the
    /// nominal points less than about 80° off the heading.
    pub fn with_reversing(mut self, on: bool) -> Self {
        self.reversing = on;
        self
    }

    /// Whether a detour round a map obstacle keeps the side it first took while the robot is
    /// near that obstacle alone ([`SafetyFilter::filter`]). nm-ssc's filter does: its dithered
    /// nominal swings from one side of the obstacle to the other and would pace along a long
    /// wall. gradient's does not: with kept sides it lost runs among posts (docs/results.md).
    pub fn with_kept_sides(mut self, on: bool) -> Self {
        self.keep_sides = on;
        self
    }

    /// Whether the next [`filter`](Self::filter)'s nominal follows a way round the map
    /// ([`Route`](super::route::Route)). The way has chosen the side of each obstacle, so the
    /// filter then turns along an obstacle as one without kept sides does, and forgets the
    /// sides it kept: a side kept from before, against the way's, would cancel the way's
    /// velocity and leave the robot at rest against the obstacle.
    pub fn steered_by_route(&mut self, on: bool) {
        self.routed = on;
    }

    /// Whether the last [`steered_by_route`](Self::steered_by_route) said so.
    pub fn is_steered_by_route(&self) -> bool {
        self.routed
    }

    /// +1 when the control point is ahead of the centre, −1 when it is behind (reversing).
    pub fn direction(&self) -> f64 {
        self.dir
    }

    /// `e`: the unit vector of the robot's heading.
    fn choose_direction(&mut self, e: [f64; 2], u_nom: [f64; 2]) {
        let speed = u_nom[0].hypot(u_nom[1]);
        if !self.reversing {
            self.dir = 1.0;
            return;
        }
        if speed < REVERSE_MIN_MPS {
            return;
        }
        let along = self.dir * (u_nom[0] * e[0] + u_nom[1] * e[1]) / speed;
        if along < -REVERSE_COS {
            self.dir = -self.dir;
        }
    }

    /// The control point q of `pose`: ℓ ahead of the centre (ℓ behind while reversing).
    pub fn point(&self, pose: [f64; 3]) -> [f64; 2] {
        self.point_along(pose, heading(pose))
    }

    /// [`point`](Self::point), with `e` the unit vector of the pose's heading.
    fn point_along(&self, pose: [f64; 3], e: [f64; 2]) -> [f64; 2] {
        let l = self.dir * self.ell;
        [pose[0] + l * e[0], pose[1] + l * e[1]]
    }

    /// The control-point velocity of a unicycle command.
    pub fn to_u(&self, pose: [f64; 3], v: f64, omega: f64) -> [f64; 2] {
        let [c, s] = heading(pose);
        let l = self.dir * self.ell;
        [v * c - l * omega * s, v * s + l * omega * c]
    }

    /// The unicycle command of a control-point velocity, clamped to the limits.
    pub fn to_unicycle(&self, pose: [f64; 3], u: [f64; 2]) -> (f64, f64) {
        self.to_unicycle_along(heading(pose), u)
    }

    /// [`to_unicycle`](Self::to_unicycle), with `e` the unit vector of the heading.
    fn to_unicycle_along(&self, e: [f64; 2], u: [f64; 2]) -> (f64, f64) {
        let [c, s] = e;
        let v = u[0] * c + u[1] * s;
        let w = self.dir * (-u[0] * s + u[1] * c) / self.ell;
        (
            v.clamp(-self.v_max, self.v_max),
            w.clamp(-self.omega_max, self.omega_max),
        )
    }

    /// The pair's barrier on the body centres, for the part of the command that moves the
    /// centre: v along the heading. The look-ahead point's barrier alone can be met by turning
    /// (ω moves the point sideways) while v creeps the body in: a robot chattering between
    /// ±ω_max kept its point clear tick by tick and closed on a neighbour from 0.15 m to
    /// contact (ring-9, seed 8). With u·e = v this is the half-plane ((a·e) e)·u ≥ b.
    /// `silent`: the other robot is not answering, so this one takes all of the constraint,
    /// with the other's held centre velocity `vj`; else half.
    fn push_centre(
        &mut self,
        pose: [f64; 3],
        pj: [f64; 2],
        silent: bool,
        vj: [f64; 2],
        e: [f64; 2],
        n: [f64; 2],
    ) {
        let (a, h) = pair_barrier([pose[0], pose[1]], pj, self.d_s);
        let along = dot(a, e);
        if along == 0.0 {
            return;
        }
        let b = if silent {
            -self.gamma * h + dot(a, vj)
        } else {
            -0.5 * self.gamma * h
        };
        self.push(
            HalfPlane {
                a: [along * e[0], along * e[1]],
                b,
            },
            e,
            n,
        );
    }

    /// Whether both barriers of a neighbour that is not silent — the pair's at the control
    /// points (`q` and the neighbour's, `reach` apart) and the centres' (`p` and the
    /// neighbour's, D_s apart) — are surely too far to be active, so that [`push`](Self::push)
    /// would drop them: the neighbour was at `at` and has moved at most `moved` since.
    ///
    /// A half-plane a·u ≥ b is dropped when −(v_max |a·e| + ℓ ω_max |a·n|) ≥ b, and
    /// v_max |a·e| + ℓ ω_max |a·n| ≤ K |a| with K = v_max + ℓ ω_max. For a barrier of points D
    /// apart, |a| ≤ 2D and b = −γ (D² − R²) / 2, so it is dropped once
    /// g(D) = γ (D² − R²) / 2 − 2 K D > 0, and g grows beyond D = 2K/γ: a lower bound D_lo of D
    /// there with g(D_lo) > 0 decides it. This skips the extrapolation and both barriers of
    /// every distant neighbour, and keeps exactly the half-planes kept without it.
    fn never_active(&self, q: [f64; 2], p: [f64; 2], at: [f64; 2], moved: f64, reach: f64) -> bool {
        if self.gamma.is_nan() || self.gamma <= 0.0 {
            return false;
        }
        let k = self.v_max + self.ell * self.omega_max;
        let never = |d_lo: f64, r: f64| {
            d_lo >= 2.0 * k / self.gamma
                && 0.5 * self.gamma * (d_lo * d_lo - r * r) - 2.0 * k * d_lo > 1e-9
        };
        let far = |x: [f64; 2]| {
            let d = [x[0] - at[0], x[1] - at[1]];
            dot(d, d).sqrt() - moved - 1e-9
        };
        // The neighbour's control point is within ℓ of its centre.
        never(far(q) - self.ell, reach) && never(far(p), self.d_s)
    }

    fn push(&mut self, mut c: HalfPlane, e: [f64; 2], n: [f64; 2]) {
        // A barrier already broken (h < 0, b > 0) asks to be restored at no more than
        // RECOVERY_MPS along its normal: γh of a few millimetres of noise would otherwise ask
        // for a speed the robot can only make along its heading, and send it off at v_max.
        c.b = c.b.min(RECOVERY_MPS * dot(c.a, c.a).sqrt());
        // A constraint that every u inside the speed/turn box satisfies can never be active.
        let reach = self.v_max * dot(c.a, e).abs() + self.ell * self.omega_max * dot(c.a, n).abs();
        if -reach >= c.b || self.cons.len() == self.cons.capacity() {
            return;
        }
        self.cons.push(c);
    }

    /// Filters the nominal look-ahead velocity `u_nom` of the robot at `sense.pose` against
    /// the neighbours, the dead robots and the obstacles, and maps it to (v, ω).
    pub fn filter(
        &mut self,
        sense: &Sense<'_>,
        neighbours: &[Neighbour],
        u_nom: [f64; 2],
    ) -> Filtered {
        let pose = sense.pose;
        // The heading's unit vector, once for the direction, the control point, the
        // constraints and the command.
        let e = heading(pose);
        let n = [-e[1], e[0]];
        self.choose_direction(e, u_nom);
        let q = self.point_along(pose, e);
        let gamma = self.gamma;
        self.cons.clear();
        // The speed and turn-rate limits.
        let w = self.ell * self.omega_max;
        for (a, b) in [
            (e, -self.v_max),
            ([-e[0], -e[1]], -self.v_max),
            (n, -w),
            ([-n[0], -n[1]], -w),
        ] {
            self.cons.push(HalfPlane { a, b });
        }
        // Other robots.
        let reach = self.d_s + 2.0 * self.ell;
        for nb in neighbours {
            if !nb.pose.iter().chain(&nb.velocity).all(|v| v.is_finite()) {
                continue;
            }
            if sense
                .dead
                .iter()
                .any(|d| dist2([d[0], d[1]], [nb.pose[0], nb.pose[1]]) < SAME_AS_DEAD_M.powi(2))
            {
                continue;
            }
            let stale = sense.tick.saturating_sub(nb.tick);
            let ahead = stale.min(MAX_EXTRAPOLATION_TICKS) as f64 * sense.dt_s;
            let silent = stale > SILENT_AFTER_TICKS;
            if self.skip_distant
                && !silent
                && self.never_active(
                    q,
                    [pose[0], pose[1]],
                    [nb.pose[0], nb.pose[1]],
                    nb.velocity[0].abs() * ahead,
                    reach,
                )
            {
                continue;
            }
            let (pj, (sj, cj)) = advance_sin_cos(nb.pose, nb.velocity[0], nb.velocity[1], ahead);
            // A neighbour backing up has its control point behind it; its velocity tells.
            let lj = if nb.velocity[0] < 0.0 {
                -self.ell
            } else {
                self.ell
            };
            let qj = [pj[0] + lj * cj, pj[1] + lj * sj];
            let (a, h) = pair_barrier(q, qj, reach);
            let b = if silent {
                // All of it, with the held command of the silent robot.
                let (vj, wj) = (nb.velocity[0], nb.velocity[1]);
                let uj = [vj * cj - lj * wj * sj, vj * sj + lj * wj * cj];
                -gamma * h + dot(a, uj)
            } else {
                -0.5 * gamma * h
            };
            if dot(a, a) > 0.0 {
                self.push(HalfPlane { a, b }, e, n);
            }
            let centre_vj = if silent {
                [nb.velocity[0] * cj, nb.velocity[0] * sj]
            } else {
                [0.0, 0.0]
            };
            self.push_centre(pose, [pj[0], pj[1]], silent, centre_vj, e, n);
        }
        // Robots it senses but does not hear: each takes half of the pair's constraint, as with
        // a neighbour it hears (they do not hear it either: links are symmetric), from the
        // sensed pose, with no velocity to extrapolate.
        for s in sense.sensed {
            if !s.iter().all(|v| v.is_finite()) {
                continue;
            }
            let (sn, cs) = s[2].sin_cos();
            let qj = [s[0] + self.ell * cs, s[1] + self.ell * sn];
            let (a, h) = pair_barrier(q, qj, reach);
            if dot(a, a) > 0.0 {
                self.push(
                    HalfPlane {
                        a,
                        b: -0.5 * gamma * h,
                    },
                    e,
                    n,
                );
            }
            self.push_centre(pose, [s[0], s[1]], false, [0.0, 0.0], e, n);
        }
        // Dead robots: discs that do not move.
        for d in sense.dead {
            if !d.iter().all(|v| v.is_finite()) {
                continue;
            }
            let o = Obstacle::Circle {
                center: [d[0], d[1]],
                radius_m: d[2].max(0.0),
            };
            let _ = self.push_obstacle(&o, q, [pose[0], pose[1]], e, n);
        }
        // The map.
        self.at_q.clear();
        for k in 0..self.obstacles.len() {
            let o = self.obstacles[k].clone();
            let at = self.push_obstacle(&o, q, [pose[0], pose[1]], e, n);
            self.at_q.push(at);
        }
        let u_nom = self.detour(sense, q, u_nom);
        let sol = solve_qp(u_nom, &self.cons);
        let (v, omega) = self.to_unicycle_along(e, sol.u);
        Filtered {
            v,
            omega,
            u: sol.u,
            active: dist2(sol.u, u_nom) > 1e-18,
            relaxation: sol.relaxation,
        }
    }

    /// The nominal velocity turned along the obstacles (and dead robots) it points into.
    ///
    /// The barrier only removes the part of the nominal velocity that points into an
    /// obstacle; a robot whose goal lies straight behind one is left with nothing and stalls
    /// against it. Near an obstacle the inward part is therefore also added along the
    /// obstacle's surface, to the side the nominal already leans to (counter-clockwise when
    /// it does not lean), so the robot slides round it. A filter built
    /// [`with_kept_sides`](Self::with_kept_sides) keeps, round a map obstacle, the side it
    /// first chose until the robot is [`DETOUR_RELEASE_M`] beyond the margin, and while within
    /// [`DETOUR_RANGE_M`] drops any lean of the nominal the other way: a goal straight behind a
    /// long wall would otherwise turn the robot back each time it passes the goal's bearing,
    /// and it would pace along the wall instead of going round its end. Near two map obstacles
    /// at once (a corner between them) it turns as it would without kept sides.
    fn detour(&mut self, sense: &Sense<'_>, q: [f64; 2], u_nom: [f64; 2]) -> [f64; 2] {
        let mut u = u_nom;
        let speed = u_nom[0].hypot(u_nom[1]);
        let (clearance, ell, keep) = (self.clearance, self.ell, self.keep_sides && !self.routed);
        let mut turn = |(d, n): (f64, [f64; 2]), kept: Option<&mut f64>| {
            let gap = d - clearance - ell;
            let into = -dot(n, u_nom);
            let t = [-n[1], n[0]];
            let lean = dot(t, u_nom);
            let chosen = if lean < -0.2 * speed { -1.0 } else { 1.0 };
            let Some(kept) = kept else {
                if gap < DETOUR_RANGE_M && into > 0.0 {
                    u = [u[0] + chosen * into * t[0], u[1] + chosen * into * t[1]];
                }
                return;
            };
            if gap >= DETOUR_RELEASE_M {
                *kept = 0.0;
            }
            if gap >= DETOUR_RANGE_M {
                return;
            }
            if into > 0.0 && *kept == 0.0 {
                *kept = chosen;
            }
            if *kept != 0.0 {
                let side = *kept;
                // Drop the part of the nominal that leans against the side kept, whether or
                // not it points into the obstacle this tick.
                let against = (side * lean).min(0.0) * side;
                let slide = side * into.max(0.0) - against;
                u = [u[0] + slide * t[0], u[1] + slide * t[1]];
            }
        };
        // Where two map obstacles are near at once (a corner between them), a side kept for
        // one can lead into the other: there the robot turns as it would without kept sides.
        let near = if keep {
            self.at_q
                .iter()
                .filter(|(d, _)| d - clearance - ell < DETOUR_RANGE_M)
                .count()
        } else {
            0
        };
        for (&at, kept) in self.at_q.iter().zip(self.sides.iter_mut()) {
            if near >= 2 || !keep {
                *kept = 0.0;
                turn(at, None);
            } else {
                turn(at, Some(kept));
            }
        }
        for d in sense.dead {
            if d.iter().all(|v| v.is_finite()) {
                let o = Obstacle::Circle {
                    center: [d[0], d[1]],
                    radius_m: d[2].max(0.0),
                };
                turn(obstacle_distance(&o, q), None);
            }
        }
        u
    }

    /// The obstacle's barriers on the control point `q` and the centre `p`; returns its
    /// distance and outward normal at `q`.
    fn push_obstacle(
        &mut self,
        o: &Obstacle,
        q: [f64; 2],
        p: [f64; 2],
        e: [f64; 2],
        n: [f64; 2],
    ) -> (f64, [f64; 2]) {
        // h = d(q) − (clearance + ℓ) ≥ 0 keeps the centre `clearance` off the surface; ḣ is the
        // outward normal times u.
        let (d, normal) = obstacle_distance(o, q);
        let h = d - (self.clearance + self.ell);
        self.push(
            HalfPlane {
                a: normal,
                b: -self.gamma * h,
            },
            e,
            n,
        );
        self.push_obstacle_centre(o, p, e, n);
        (d, normal)
    }

    /// The obstacle's barrier on the body centre p, for the part of the command that moves
    /// the centre (v along the heading), as [`push_centre`](Self::push_centre) for a pair:
    /// h = d(p) − clearance ≥ 0, ḣ = (normal·e) v = ((normal·e) e)·u. The look-ahead point's
    /// barrier alone can be met by turning while v creeps the body in.
    fn push_obstacle_centre(&mut self, o: &Obstacle, p: [f64; 2], e: [f64; 2], n: [f64; 2]) {
        let (d, normal) = obstacle_distance(o, p);
        let along = dot(normal, e);
        if along == 0.0 {
            return;
        }
        let h = d - self.clearance;
        self.push(
            HalfPlane {
                a: [along * e[0], along * e[1]],
                b: -self.gamma * h,
            },
            e,
            n,
        );
    }

    /// The body radius.
    pub fn radius(&self) -> f64 {
        self.radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::scenario::{ControllerCfg, ControllerKind};

    fn params(obstacles: Vec<Obstacle>) -> Params {
        Params {
            id: 0,
            robots: 2,
            seed: 1,
            radius_m: 0.05,
            v_max: 2.0,
            omega_max: 6.0,
            init_speed: 0.0,
            obstacles,
            cfg: ControllerCfg {
                kind: ControllerKind::Gradient,
                ..ControllerCfg::default()
            }
            .resolved(),
            topology: ipc_types::scenario::Topology::All,
        }
    }

    /// Skipping the neighbours whose barriers cannot be active changes no constraint and no
    /// command, over random crowds (positions, headings, commands, beacon ages) with the
    /// tunables of each controller; and it does skip some.
    #[test]
    fn skipping_distant_neighbours_changes_nothing() {
        let mut st = 11u64;
        let mut skipped = 0;
        for kind in [
            ControllerKind::Esc,
            ControllerKind::NmSsc,
            ControllerKind::Gradient,
        ] {
            let mut p = params(vec![Obstacle::Circle {
                center: [0.6, 0.2],
                radius_m: 0.2,
            }]);
            p.cfg = ControllerCfg {
                kind,
                ..ControllerCfg::default()
            }
            .resolved();
            for case in 0..400u64 {
                let mut with = SafetyFilter::new(&p);
                // Not a clone: a cloned buffer's capacity is its length, and a full buffer
                // takes no more constraints.
                let mut without = SafetyFilter::new(&p);
                without.skip_distant = false;
                let mut r = || lcg(&mut st);
                let pose = [0.4 * r() - 0.2, 0.4 * r() - 0.2, 7.0 * r() - 3.5];
                let nbs: Vec<Neighbour> = (0..12)
                    .map(|j| {
                        let far = if j % 3 == 0 { 3.0 } else { 0.8 };
                        Neighbour {
                            id: j + 1,
                            tick: 20 - (r() * 16.0) as u64,
                            pose: [far * (2.0 * r() - 1.0), far * (2.0 * r() - 1.0), 7.0 * r()],
                            velocity: [4.0 * r() - 2.0, 12.0 * r() - 6.0],
                            light: 1.0,
                            estimate: None,
                        }
                    })
                    .collect();
                let sense = Sense {
                    tick: 20,
                    dt_s: 0.01,
                    light_main: 0.0,
                    light_ref: 0.0,
                    pose,
                    dead: &[],
                    sensed: &[],
                };
                let u_nom = [4.0 * r() - 2.0, 4.0 * r() - 2.0];
                let a = with.filter(&sense, &nbs, u_nom);
                let b = without.filter(&sense, &nbs, u_nom);
                assert_eq!(with.cons, without.cons, "{kind:?} case {case}");
                assert_eq!(
                    (a.v.to_bits(), a.omega.to_bits(), a.u.map(f64::to_bits)),
                    (b.v.to_bits(), b.omega.to_bits(), b.u.map(f64::to_bits)),
                    "{kind:?} case {case}"
                );
                let q = with.point(pose);
                skipped += nbs
                    .iter()
                    .filter(|nb| {
                        let stale = 20 - nb.tick;
                        stale <= SILENT_AFTER_TICKS
                            && with.never_active(
                                q,
                                [pose[0], pose[1]],
                                [nb.pose[0], nb.pose[1]],
                                nb.velocity[0].abs() * stale as f64 * 0.01,
                                with.d_s + 2.0 * with.ell,
                            )
                    })
                    .count();
            }
        }
        assert!(skipped > 1000, "only {skipped} neighbours skipped");
    }

    /// Deterministic pseudo-random numbers for the property checks.
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn the_qp_returns_the_nominal_when_it_is_safe_and_projects_otherwise() {
        let check = |u0: [f64; 2], cons: &[HalfPlane], expected: [f64; 2]| {
            let s = solve_qp(u0, cons);
            assert!(
                dist2(s.u, expected) < 1e-18 && s.relaxation == 0.0,
                "{u0:?} {cons:?}: {s:?}, expected {expected:?}"
            );
        };
        let x_ge = |b| HalfPlane { a: [1.0, 0.0], b };
        let y_ge = |b| HalfPlane { a: [0.0, 1.0], b };
        check([1.0, 2.0], &[], [1.0, 2.0]);
        check([1.0, 2.0], &[x_ge(0.0)], [1.0, 2.0]);
        check([-1.0, 2.0], &[x_ge(0.0)], [0.0, 2.0]);
        check([-1.0, -2.0], &[x_ge(0.0), y_ge(0.5)], [0.0, 0.5]);
        // A wedge: the nearest point is on the diagonal's line, not at the vertex.
        let diag = HalfPlane {
            a: [-1.0, -1.0],
            b: -1.0,
        };
        check([2.0, 2.0], &[diag, x_ge(0.0), y_ge(0.0)], [0.5, 0.5]);
        check([3.0, -1.0], &[diag, x_ge(0.0), y_ge(0.0)], [1.0, 0.0]);
    }

    #[test]
    fn the_qp_never_violates_a_satisfiable_constraint_set() {
        let mut st = 7u64;
        for _ in 0..3000 {
            let m = 1 + (lcg(&mut st) * 8.0) as usize;
            let mut cons = [HalfPlane {
                a: [0.0; 2],
                b: 0.0,
            }; 8];
            for c in cons.iter_mut().take(m) {
                let th = lcg(&mut st) * core::f64::consts::TAU;
                let r = 0.1 + 2.0 * lcg(&mut st);
                // b ≤ 0: u = 0 is feasible, as when every barrier is non-negative.
                *c = HalfPlane {
                    a: [r * th.cos(), r * th.sin()],
                    b: -2.0 * lcg(&mut st),
                };
            }
            let u0 = [6.0 * lcg(&mut st) - 3.0, 6.0 * lcg(&mut st) - 3.0];
            let s = solve_qp(u0, &cons[..m]);
            assert_eq!(s.relaxation, 0.0);
            for c in &cons[..m] {
                assert!(dot(c.a, s.u) >= c.b - 1e-7, "{c:?} {s:?}");
            }
            // Optimality against random feasible points: none is nearer to u0.
            for _ in 0..20 {
                let p = [6.0 * lcg(&mut st) - 3.0, 6.0 * lcg(&mut st) - 3.0];
                if cons[..m].iter().all(|c| dot(c.a, p) >= c.b) {
                    assert!(dist2(p, u0) >= dist2(s.u, u0) - 1e-9);
                }
            }
        }
    }

    #[test]
    fn an_infeasible_qp_relaxes_the_violated_constraints_only_as_far_as_needed() {
        // x ≥ 1 and x ≤ −1 conflict; relaxing both by half meets at x = 0.
        let cons = [
            HalfPlane {
                a: [1.0, 0.0],
                b: 1.0,
            },
            HalfPlane {
                a: [-1.0, 0.0],
                b: 1.0,
            },
        ];
        let s = solve_qp([0.3, 0.7], &cons);
        assert!((s.relaxation - 1.0).abs() < 1e-6, "{s:?}");
        assert!(s.u[0].abs() < 1e-6 && (s.u[1] - 0.7).abs() < 1e-9, "{s:?}");
        let cons = [
            HalfPlane {
                a: [1.0, 0.0],
                b: 1.0,
            },
            HalfPlane {
                a: [-1.0, 0.0],
                b: -0.5,
            },
        ];
        let s = solve_qp([0.0, 0.0], &cons);
        assert!(s.relaxation > 0.0 && s.relaxation < 0.51, "{s:?}");
        assert!((s.u[0] - 0.5).abs() < 1e-6, "{s:?}");
    }

    #[test]
    fn look_ahead_velocity_and_unicycle_commands_round_trip() {
        let f = SafetyFilter::new(&params(Vec::new()));
        for pose in [[0.0, 0.0, 0.3], [1.0, -2.0, -2.5]] {
            let u = f.to_u(pose, 0.7, -1.3);
            let (v, w) = f.to_unicycle(pose, u);
            assert!((v - 0.7).abs() < 1e-12 && (w + 1.3).abs() < 1e-9);
        }
    }

    fn sense<'a>(tick: u64, pose: [f64; 3], dead: &'a [[f64; 3]]) -> Sense<'a> {
        Sense {
            tick,
            dt_s: 0.01,
            light_main: 0.0,
            light_ref: 0.0,
            pose,
            dead,
            sensed: &[],
        }
    }

    /// Two robots that do not hear each other (a ring's far side), driven head-on at full
    /// speed, each filtering against the other's sensed pose: they stop short of each other.
    #[test]
    fn robots_that_only_sense_each_other_do_not_collide() {
        let p = params(Vec::new());
        let mut fa = SafetyFilter::new(&p);
        let mut fb = SafetyFilter::new(&p);
        let mut a = [-0.6, 0.0, 0.0];
        let mut b = [0.6, 0.01, std::f64::consts::PI];
        let mut min_d = f64::INFINITY;
        for k in 0..300 {
            let sa = [b];
            let sb = [a];
            let mut ca = sense(k, a, &[]);
            ca.sensed = &sa;
            let mut cb = sense(k, b, &[]);
            cb.sensed = &sb;
            let oa = fa.filter(&ca, &[], [2.0, 0.0]);
            let ob = fb.filter(&cb, &[], [-2.0, 0.0]);
            a = advance(a, oa.v, oa.omega, 0.01);
            b = advance(b, ob.v, ob.omega, 0.01);
            min_d = min_d.min((a[0] - b[0]).hypot(a[1] - b[1]));
        }
        assert!(min_d >= p.cfg.safety_distance_m - 1e-3, "closest {min_d}");
        // And without sensing each other they would have met.
        let (mut a, mut b) = ([-0.6, 0.0, 0.0], [0.6, 0.01, std::f64::consts::PI]);
        let mut fa = SafetyFilter::new(&p);
        let mut fb = SafetyFilter::new(&p);
        let mut blind = f64::INFINITY;
        for k in 0..300 {
            let oa = fa.filter(&sense(k, a, &[]), &[], [2.0, 0.0]);
            let ob = fb.filter(&sense(k, b, &[]), &[], [-2.0, 0.0]);
            a = advance(a, oa.v, oa.omega, 0.01);
            b = advance(b, ob.v, ob.omega, 0.01);
            blind = blind.min((a[0] - b[0]).hypot(a[1] - b[1]));
        }
        assert!(blind < 0.05, "blind robots met: {blind}");
    }

    /// Two robots driven head-on at full speed, each filtering against the other's beacon of
    /// the previous tick, as in the fleet.
    #[test]
    fn head_on_robots_do_not_collide() {
        let p = params(Vec::new());
        let mut f = [SafetyFilter::new(&p), SafetyFilter::new(&p)];
        let mut pose = [[-1.0, 0.001, 0.0], [1.0, -0.001, core::f64::consts::PI]];
        let mut cmd = [[0.0; 2]; 2];
        let mut min_d = f64::INFINITY;
        for k in 1..400u64 {
            let beacons: [Neighbour; 2] = core::array::from_fn(|i| Neighbour {
                id: i as u32,
                tick: k - 1,
                pose: pose[i],
                velocity: cmd[i],
                light: 0.0,
                estimate: None,
            });
            let mut next = cmd;
            for i in 0..2 {
                // Each wants to drive through the other to the far side.
                let goal = [if i == 0 { 1.0 } else { -1.0 }, 0.0];
                let q = f[i].point(pose[i]);
                let u_nom = [2.0 * (goal[0] - q[0]), 2.0 * (goal[1] - q[1])];
                let other = [beacons[1 - i]];
                let out = f[i].filter(&sense(k, pose[i], &[]), &other, u_nom);
                assert!(out.v.abs() <= 2.0 && out.omega.abs() <= 6.0);
                next[i] = [out.v, out.omega];
            }
            cmd = next;
            for i in 0..2 {
                pose[i] = advance(pose[i], cmd[i][0], cmd[i][1], 0.01);
            }
            let d = dist2([pose[0][0], pose[0][1]], [pose[1][0], pose[1][1]]).sqrt();
            min_d = min_d.min(d);
        }
        assert!(min_d > 0.1, "centres came within {min_d} m");
        assert!(
            min_d > 0.14,
            "the safety distance 0.15 m was broken: {min_d}"
        );
    }

    #[test]
    fn a_robot_driven_at_an_obstacle_or_a_dead_robot_stops_short_of_it() {
        let rect = Obstacle::Rect {
            min: [0.5, -0.5],
            max: [1.0, 0.5],
        };
        for dead in [&[][..], &[[-0.8, 0.0, 0.05]][..]] {
            let p = params(vec![rect.clone()]);
            let mut f = SafetyFilter::new(&p);
            let mut pose = [0.0, 0.02, if dead.is_empty() { 0.0 } else { 3.1 }];
            let goal = if dead.is_empty() {
                [2.0, 0.0]
            } else {
                [-2.0, 0.0]
            };
            for k in 0..500 {
                let q = f.point(pose);
                let u_nom = [5.0 * (goal[0] - q[0]), 5.0 * (goal[1] - q[1])];
                let out = f.filter(&sense(k, pose, dead), &[], u_nom);
                pose = advance(pose, out.v, out.omega, 0.01);
                assert!(rect.signed_distance([pose[0], pose[1]]) > 0.05, "{pose:?}");
                for d in dead {
                    assert!(
                        dist2([pose[0], pose[1]], [d[0], d[1]]).sqrt() > 0.1,
                        "{pose:?}"
                    );
                }
            }
        }
    }

    /// A reversing robot by a wall, driven by a nominal that swings at random but leans into
    /// the wall: its body never reaches the wall, however its driving direction flips.
    #[test]
    fn a_swinging_reversing_robot_never_creeps_into_a_wall() {
        let wall = Obstacle::Rect {
            min: [0.2, -3.0],
            max: [0.35, 3.0],
        };
        for (start, lean) in [(std::f64::consts::PI, 1.0), (0.0, 1.0), (1.9, 0.6)] {
            let p = params(vec![wall.clone()]);
            let mut f = SafetyFilter::new(&p).with_reversing(true);
            let mut pose = [0.05, 0.0, start];
            let mut seed = 7u64;
            let mut worst = f64::INFINITY;
            for k in 0..20_000 {
                let a = 2.0 * std::f64::consts::PI * lcg(&mut seed);
                let s = 0.5 * lcg(&mut seed);
                let u_nom = [s * a.cos() + lean * 0.3, s * a.sin()];
                let out = f.filter(&sense(k, pose, &[]), &[], u_nom);
                pose = advance(pose, out.v, out.omega, 0.01);
                pose[1] = pose[1].clamp(-2.0, 2.0);
                worst = worst.min(wall.signed_distance([pose[0], pose[1]]));
            }
            assert!(
                worst > 0.05,
                "start {start}: the body came within {worst} m"
            );
        }
    }

    /// A robot by a long wall keeps the side it first slid to; a nominal that follows a way
    /// round the map is let through to the other side ([`SafetyFilter::steered_by_route`]),
    /// where the kept side would have turned it back.
    #[test]
    fn a_way_round_sets_the_side_over_a_kept_one() {
        let wall = Obstacle::Rect {
            min: [0.2, -1.0],
            max: [0.35, 1.0],
        };
        let p = params(vec![wall]);
        // 5 cm inside the detour range of the wall, heading along it.
        let pose = [0.07, 0.0, std::f64::consts::FRAC_PI_2];
        let side_after = |routed: bool| {
            let mut f = SafetyFilter::new(&p).with_kept_sides(true);
            // Into the wall, leaning north: the filter keeps the north side.
            for k in 0..20u64 {
                let out = f.filter(&sense(k, pose, &[]), &[], [0.5, 0.4]);
                assert!(out.u[1] > 0.0, "{:?}", out.u);
            }
            // Then into the wall leaning south.
            f.steered_by_route(routed);
            f.filter(&sense(20, pose, &[]), &[], [0.3, -0.5]).u[1]
        };
        let kept = side_after(false);
        assert!(
            kept > 0.1,
            "the kept north side turns the southward lean north: {kept}"
        );
        let routed = side_after(true);
        assert!(routed < -0.1, "the way round goes south: {routed}");
    }

    /// A goal straight behind a long wall and a nominal that swings from one side of it to
    /// the other (as a dither does): with kept sides the robot goes round the wall's end.
    #[test]
    fn a_kept_side_takes_a_swinging_robot_round_a_long_wall() {
        let wall = Obstacle::Rect {
            min: [0.2, -1.0],
            max: [0.35, 1.0],
        };
        let goal = [1.2, 0.0];
        let p = params(vec![wall.clone()]);
        let mut f = SafetyFilter::new(&p).with_kept_sides(true);
        let mut pose = [-0.5, 0.0, 0.0];
        let mut reached = None;
        for k in 0..6_000u64 {
            let q = f.point(pose);
            let to = [goal[0] - q[0], goal[1] - q[1]];
            let n = to[0].hypot(to[1]).max(1e-9);
            // Towards the goal, plus a sideways swing that changes sign every 0.4 s.
            let swing = if (k / 40) % 2 == 0 { 0.4 } else { -0.4 };
            let u_nom = [
                0.5 * to[0] / n - swing * to[1] / n,
                0.5 * to[1] / n + swing * to[0] / n,
            ];
            let out = f.filter(&sense(k, pose, &[]), &[], u_nom);
            pose = advance(pose, out.v, out.omega, 0.01);
            assert!(wall.signed_distance([pose[0], pose[1]]) > 0.05, "{pose:?}");
            if (pose[0] - goal[0]).hypot(pose[1] - goal[1]) < 0.1 {
                reached = Some(k);
                break;
            }
        }
        assert!(reached.is_some(), "still at {pose:?}");
    }

    #[test]
    fn a_robot_starting_inside_the_margin_backs_out_instead_of_freezing() {
        let circle = Obstacle::Circle {
            center: [0.0, 0.0],
            radius_m: 0.2,
        };
        let p = params(vec![circle.clone()]);
        let mut f = SafetyFilter::new(&p);
        let mut pose = [0.26, 0.0, core::f64::consts::PI];
        for k in 0..200 {
            let out = f.filter(&sense(k, pose, &[]), &[], [0.0, 0.0]);
            pose = advance(pose, out.v, out.omega, 0.01);
        }
        assert!(
            circle.signed_distance([pose[0], pose[1]]) > 0.074,
            "{pose:?}"
        );
    }

    #[test]
    fn rect_distances_have_outward_normals_inside_and_out() {
        let r = Obstacle::Rect {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        let check = |q: [f64; 2], d: f64, n: [f64; 2]| {
            let (dd, nn) = obstacle_distance(&r, q);
            assert!(
                (dd - d).abs() < 1e-12 && dist2(nn, n) < 1e-18,
                "{q:?}: {dd} {nn:?}"
            );
        };
        check([2.0, 0.5], 1.0, [1.0, 0.0]);
        check([0.5, -0.5], 0.5, [0.0, -1.0]);
        check([0.1, 0.5], -0.1, [-1.0, 0.0]);
        check([0.5, 0.8], -0.2, [0.0, 1.0]);
    }

    #[test]
    fn a_reversing_robot_backs_up_to_a_goal_behind_it() {
        let p = params(Vec::new());
        let mut f = SafetyFilter::new(&p).with_reversing(true);
        let mut pose = [0.0, 0.0, 0.0];
        let goal = [-1.0, 0.05];
        for k in 0..100 {
            let u = [5.0 * (goal[0] - pose[0]), 5.0 * (goal[1] - pose[1])];
            let out = f.filter(&sense(k, pose, &[]), &[], u);
            if k == 0 {
                assert!(out.v < -1.0 && f.direction() < 0.0, "{out:?}");
            }
            pose = advance(pose, out.v, out.omega, 0.01);
        }
        assert!(
            (pose[0] + 1.0).abs() < 0.02 && (pose[1] - 0.05).abs() < 0.02,
            "{pose:?}"
        );
        // Without reversing it first turns round.
        let mut f = SafetyFilter::new(&p);
        let out = f.filter(&sense(0, [0.0, 0.0, 0.0], &[]), &[], [-2.0, 0.1]);
        assert!(
            out.v <= 0.0 && out.omega.abs() == 6.0 && f.direction() > 0.0,
            "{out:?}"
        );
    }

    #[test]
    fn a_silent_neighbour_is_avoided_on_its_own_with_its_held_command() {
        let p = params(Vec::new());
        let mut f = SafetyFilter::new(&p);
        // A neighbour last heard 50 ticks ago, then 0.6 m ahead and driving at us at 1 m/s:
        // by now (held command) it is 0.1 m ahead, and the barrier makes us back off.
        let nb = Neighbour {
            id: 1,
            tick: 50,
            pose: [0.6, 0.0, core::f64::consts::PI],
            velocity: [1.0, 0.0],
            light: 0.0,
            estimate: None,
        };
        let out = f.filter(&sense(100, [0.0, 0.0, 0.0], &[]), &[nb], [0.0, 0.0]);
        assert!(out.v < 0.0, "{out:?}");
        // Heard just now at the same place, it is 0.6 m away and standing still is fine.
        let fresh = Neighbour { tick: 99, ..nb };
        let out = f.filter(&sense(100, [0.0, 0.0, 0.0], &[]), &[fresh], [0.0, 0.0]);
        assert_eq!((out.v, out.omega), (0.0, 0.0));
    }
}
