//! `gradient`: cooperative least-squares gradient ascent with a local quadratic fit that
//! settles the team at the source, a trimmed fit against lying light values, W-MSR on the
//! shared source estimate, and the CBF safety filter.
//!
//! Each tick the robot pairs its own reading with the readings its neighbours reported for
//! the same tick and fits a plane, ĝ = (Σ r rᵀ)⁻¹ Σ r (z − z̄), r the offsets from the group
//! centre. With `resilience_f = F` and at least 4 + F readings it first drops F neighbour
//! readings — those whose readings have misfitted the others' worst over the last tens of
//! seconds ([`Strikes`]; each tick's misfit is the standardised residual against a plane, or
//! with six readings or more an isotropic quadratic, which a smooth peak is locally) — and
//! refits. With 3 + F readings, where one tick's residuals cannot tell, the misfit
//! is how far each reading's deviation from the running fit has moved from that robot's
//! usual one, and a robot is dropped (and forgotten by the running fit) only where it stands
//! out; with fewer readings nothing can be told apart and all are used. The kept readings
//! also feed a running fit of an isotropic quadratic ([`QuadFit`]: one level per robot for
//! the sensors' offsets, a heading term for the detector's baseline, forgetting with travel
//! over `fit_memory_m`); where it has a well-determined peak, that peak is the robot's own
//! source estimate, which W-MSR merges with the neighbours' into the shared estimate
//! ([`SharedEstimate`], time constant `estimate_tau_s`). The
//! robot drives to its slot of the team's formation round the shared estimate when it has one
//! ([`Formation`]: this is what settles the team instead of orbiting), else up ĝ, at up to
//! v_max (gain `consensus_gain`), through the safety filter, backing up rather than turning
//! round when its goal lies behind it. With fewer than three robots in view, or no usable
//! plane and no estimate, it falls back to the ESC baseline ([`Esc`], with gradient's own
//! dither tunables), whose washout runs every tick so that it is ready.

use std::cell::OnceCell;

use ipc_types::MAX_ROBOTS;

use super::esc::Esc;
use super::route::{Leg, Route};
use super::safety::{SafetyFilter, SILENT_AFTER_TICKS};
use super::wmsr::{Dedup, SharedEstimate};
use super::{Clock, Controller, Neighbour, Output, Params, Sense};

/// The largest |a_ij| (NaNs ignored, 0 if there is nothing else), as
/// `a.iter().flatten().fold(0.0, |m, v| m.max(v.abs()))` but over one running maximum per
/// column: the maximum does not depend on the order, and one long chain of `max` (each
/// waiting on the last) cost an 8×8 factorisation half its time.
#[inline]
fn max_abs<const N: usize>(a: &[[f64; N]; N]) -> f64 {
    let mut col = [0.0f64; N];
    for row in a {
        for (m, v) in col.iter_mut().zip(row) {
            *m = m.max(v.abs());
        }
    }
    col.iter().fold(0.0f64, |m, &v| m.max(v))
}

/// Solves the n×n system `a x = b` by Gaussian elimination with partial pivoting; `None`
/// when a pivot is negligible against the matrix's scale or the solution is not finite.
pub fn solve<const N: usize>(a: [[f64; N]; N], b: [f64; N]) -> Option<[f64; N]> {
    Lu::factor(a)?.solve(b)
}

/// The elimination of [`solve`] kept for many right-hand sides: each [`Lu::solve`] does to its
/// `b` exactly what `solve` does (the same row swaps, multipliers and order of operations), so
/// its result is `solve(a, b)`'s bit for bit, without eliminating `a` again.
#[derive(Debug, Clone, Copy)]
pub struct Lu<const N: usize> {
    /// `a` after the elimination: U on and above the diagonal.
    u: [[f64; N]; N],
    /// The multiplier of step k for the row then at position i, at `mult[k][i]` (later swaps
    /// move the rows of `u`, not these).
    mult: [[f64; N]; N],
    /// The row swapped into position k at step k.
    pivot: [usize; N],
}

impl<const N: usize> Lu<N> {
    /// Eliminates `a`; `None` when a pivot is negligible against its scale.
    pub fn factor(mut a: [[f64; N]; N]) -> Option<Lu<N>> {
        let scale = max_abs(&a);
        if !(scale > 0.0 && scale.is_finite()) {
            return None;
        }
        let mut mult = [[0.0; N]; N];
        let mut pivot = [0; N];
        for k in 0..N {
            let p = (k..N).max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))?;
            if a[p][k].abs() <= 1e-13 * scale {
                return None;
            }
            a.swap(k, p);
            pivot[k] = p;
            for i in k + 1..N {
                let m = a[i][k] / a[k][k];
                for j in k..N {
                    a[i][j] -= m * a[k][j];
                }
                mult[k][i] = m;
            }
        }
        Some(Lu { u: a, mult, pivot })
    }

    /// x with `a x = b`; `None` if it is not finite.
    pub fn solve(&self, mut b: [f64; N]) -> Option<[f64; N]> {
        for k in 0..N {
            b.swap(k, self.pivot[k]);
            for i in k + 1..N {
                b[i] -= self.mult[k][i] * b[k];
            }
        }
        let a = &self.u;
        let mut x = [0.0; N];
        for k in (0..N).rev() {
            let s: f64 = (k + 1..N).map(|j| a[k][j] * x[j]).sum();
            x[k] = (b[k] - s) / a[k][k];
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}

/// The Cholesky factor L (M = L Lᵀ) of a symmetric positive definite matrix, or of its
/// leading `rank` × `rank` block, kept for many right-hand sides: a least-squares fit's
/// normal matrix, whose inverse gives the variances of parameter combinations,
/// jᵀ M⁻¹ j = |L⁻¹ j|², one forward substitution each (no pivoting and, with the diagonal's
/// reciprocals kept, no division). The factor of a leading block is the leading block of the
/// factor, so one factorisation serves nested models whose parameters come first.
#[derive(Debug, Clone, Copy)]
pub struct Chol<const N: usize> {
    /// L below and on the diagonal (row-major; the upper triangle is unused).
    l: [[f64; N]; N],
    /// 1 / L_kk.
    inv_diag: [f64; N],
    /// How many leading rows are factored.
    rank: usize,
}

impl<const N: usize> Chol<N> {
    /// Factors the symmetric `a` (its lower triangle is read) as far as it is positive
    /// definite: the largest leading block whose every pivot lies above 1e-13 of the matrix's
    /// scale (as [`solve`] refuses a negligible pivot), [`rank`](Self::rank) rows of it.
    pub fn factor(a: &[[f64; N]; N]) -> Chol<N> {
        let mut c = Chol {
            l: [[0.0; N]; N],
            inv_diag: [0.0; N],
            rank: 0,
        };
        let scale = max_abs(a);
        if !(scale > 0.0 && scale.is_finite()) {
            return c;
        }
        for i in 0..N {
            for j in 0..=i {
                let mut s = a[i][j];
                for k in 0..j {
                    s -= c.l[i][k] * c.l[j][k];
                }
                if i == j {
                    if !(s > 1e-13 * scale) {
                        return c;
                    }
                    let d = s.sqrt();
                    c.l[i][i] = d;
                    c.inv_diag[i] = 1.0 / d;
                } else {
                    c.l[i][j] = s * c.inv_diag[j];
                }
            }
            c.rank = i + 1;
        }
        c
    }

    /// How many leading rows are factored.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// L⁻¹ b in the leading `n` entries (n ≤ rank); the others are left as they are.
    fn forward(&self, mut b: [f64; N], n: usize) -> [f64; N] {
        for i in 0..n.min(self.rank) {
            let mut s = b[i];
            for k in 0..i {
                s -= self.l[i][k] * b[k];
            }
            b[i] = s * self.inv_diag[i];
        }
        b
    }

    /// Lᵀ⁻¹ z in the leading `n` entries, the others zero.
    fn backward(&self, z: [f64; N], n: usize) -> [f64; N] {
        let n = n.min(self.rank);
        let mut x = [0.0; N];
        for i in (0..n).rev() {
            let mut s = z[i];
            for k in i + 1..n {
                s -= self.l[k][i] * x[k];
            }
            x[i] = s * self.inv_diag[i];
        }
        x
    }

    /// jᵀ A⁻¹ j = |L⁻¹ j|² for the leading `n` × `n` block A of the factored matrix and the
    /// leading `n` entries of `j`; `None` unless that block is factored and the value finite.
    pub fn quadratic_form(&self, j: [f64; N], n: usize) -> Option<f64> {
        if n > self.rank {
            return None;
        }
        let z = self.forward(j, n);
        let q: f64 = z[..n].iter().map(|v| v * v).sum();
        q.is_finite().then_some(q)
    }
}

/// The smaller eigenvalue of the symmetric 2×2 matrix [[a, b], [b, d]].
pub fn min_eigen_2x2(a: f64, b: f64, d: f64) -> f64 {
    let m = 0.5 * (a + d);
    let r = (0.25 * (a - d).powi(2) + b * b).sqrt();
    m - r
}

/// Readings this far apart in the narrowest direction (RMS) span a plane; closer, the robots
/// are collinear for the fit.
pub const MIN_SPREAD_M: f64 = 0.02;

/// A plane z ≈ mean + gradient·(r − centre).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// The centre of the readings.
    pub centre: [f64; 2],
    /// Their mean value.
    pub mean: f64,
    /// The least-squares gradient ĝ.
    pub gradient: [f64; 2],
}

impl Plane {
    /// The plane's value at `p`.
    pub fn at(&self, p: [f64; 2]) -> f64 {
        self.mean
            + self.gradient[0] * (p[0] - self.centre[0])
            + self.gradient[1] * (p[1] - self.centre[1])
    }
}

/// The least-squares plane through the kept readings `[x, y, z]`; `None` with fewer than
/// three or when they are collinear.
pub fn fit_plane(pts: &[[f64; 3]], keep: &[bool]) -> Option<Plane> {
    fit_plane_weighted(pts, keep, |_| 1.0)
}

/// The weighted least-squares plane through the kept readings, reading k with weight
/// `weight(k)` > 0; `None` with fewer than three or when they are collinear.
pub fn fit_plane_weighted(
    pts: &[[f64; 3]],
    keep: &[bool],
    weight: impl Fn(usize) -> f64,
) -> Option<Plane> {
    let kept = || {
        pts.iter()
            .zip(keep)
            .enumerate()
            .filter(|(_, (_, k))| **k)
            .map(|(i, (p, _))| (weight(i), p))
            .filter(|(w, _)| *w > 0.0 && w.is_finite())
    };
    if kept().count() < 3 {
        return None;
    }
    let (sw, sx, sy, sz) = kept().fold((0.0, 0.0, 0.0, 0.0), |(w0, a, b, c), (w, p)| {
        (w0 + w, a + w * p[0], b + w * p[1], c + w * p[2])
    });
    let (cx, cy, mz) = (sx / sw, sy / sw, sz / sw);
    let (mut xx, mut xy, mut yy, mut xz, mut yz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (w, p) in kept() {
        let (dx, dy, dz) = (p[0] - cx, p[1] - cy, p[2] - mz);
        xx += w * dx * dx;
        xy += w * dx * dy;
        yy += w * dy * dy;
        xz += w * dx * dz;
        yz += w * dy * dz;
    }
    if min_eigen_2x2(xx, xy, yy) / sw < MIN_SPREAD_M * MIN_SPREAD_M {
        return None;
    }
    let g = solve([[xx, xy], [xy, yy]], [xz, yz])?;
    Some(Plane {
        centre: [cx, cy],
        mean: mz,
        gradient: g,
    })
}

/// A quadratic z ≈ a + b·(p − o) + h_xx (x − o_x)² + h_xy (x − o_x)(y − o_y) + h_yy (y − o_y)²
/// about an origin o: its Hessian is [[2h_xx, h_xy], [h_xy, 2h_yy]], not necessarily
/// isotropic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    /// Origin o.
    pub origin: [f64; 2],
    /// Value at the origin.
    pub a: f64,
    /// Gradient at the origin.
    pub b: [f64; 2],
    /// Second-order coefficients [h_xx, h_xy, h_yy] (an isotropic one is [c, 0, c]).
    pub h: [f64; 3],
}

impl Quad {
    /// The model's value at `p`.
    pub fn at(&self, p: [f64; 2]) -> f64 {
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        self.a
            + self.b[0] * d[0]
            + self.b[1] * d[1]
            + self.h[0] * d[0] * d[0]
            + self.h[1] * d[0] * d[1]
            + self.h[2] * d[1] * d[1]
    }

    /// The model's gradient at `p`.
    pub fn gradient(&self, p: [f64; 2]) -> [f64; 2] {
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        [
            self.b[0] + 2.0 * self.h[0] * d[0] + self.h[1] * d[1],
            self.b[1] + self.h[1] * d[0] + 2.0 * self.h[2] * d[1],
        ]
    }

    /// The Hessian [[H_xx, H_xy], [H_xy, H_yy]] as [H_xx, H_xy, H_yy].
    pub fn hessian(&self) -> [f64; 3] {
        [2.0 * self.h[0], self.h[1], 2.0 * self.h[2]]
    }

    /// Whether the model has a maximum: a negative definite Hessian.
    pub fn has_peak(&self) -> bool {
        let [xx, xy, yy] = self.hessian();
        xx < 0.0 && yy < 0.0 && xx * yy - xy * xy > 0.0
    }

    /// The stationary point, where the gradient vanishes, if the Hessian is regular.
    pub fn stationary(&self) -> Option<[f64; 2]> {
        let [xx, xy, yy] = self.hessian();
        let det = xx * yy - xy * xy;
        let scale = xx.abs().max(yy.abs()).max(xy.abs());
        if !(det.abs() > 1e-12 * scale * scale) {
            return None;
        }
        // H d = −b.
        let d = [
            -(yy * self.b[0] - xy * self.b[1]) / det,
            -(-xy * self.b[0] + xx * self.b[1]) / det,
        ];
        Some([self.origin[0] + d[0], self.origin[1] + d[1]])
    }
}

#[inline]
fn features(p: [f64; 2], o: [f64; 2]) -> [f64; 4] {
    let (dx, dy) = (p[0] - o[0], p[1] - o[1]);
    [1.0, dx, dy, dx * dx + dy * dy]
}

/// The least-squares isotropic quadratic through the kept readings, about their centre;
/// `None` with fewer than four or a degenerate layout.
pub fn fit_quad_points(pts: &[[f64; 3]], keep: &[bool]) -> Option<Quad> {
    let kept = || pts.iter().zip(keep).filter(|(_, k)| **k).map(|(p, _)| p);
    let n = kept().count();
    if n < 4 {
        return None;
    }
    let (sx, sy) = kept().fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let o = [sx / n as f64, sy / n as f64];
    let mut m = [[0.0; 4]; 4];
    let mut y = [0.0; 4];
    for p in kept() {
        let f = features([p[0], p[1]], o);
        for i in 0..4 {
            for j in 0..4 {
                m[i][j] += f[i] * f[j];
            }
            y[i] += f[i] * p[2];
        }
    }
    let t = solve(m, y)?;
    Some(Quad {
        origin: o,
        a: t[0],
        b: [t[1], t[2]],
        h: [t[3], 0.0, t[3]],
    })
}

/// The standardised residuals of the readings `pts` against a least-squares fit of those
/// whose `keep` is set — an isotropic quadratic with six readings or more, a plane with four
/// or five — written to `out`. Returns whether there was a fit.
///
/// The residual e_j of a reading in the fit is divided by √(1 − h_jj), h_jj its leverage: a
/// reading far from the others pulls the fit towards itself and shows a small residual
/// however wrong it is, and this puts every reading's residual on the same scale. A reading
/// left out of the fit gets its prediction error divided by √(1 + h_jj).
pub fn residuals(pts: &[[f64; 3]], keep: &[bool], out: &mut [f64]) -> bool {
    out.iter_mut().for_each(|r| *r = 0.0);
    let n = keep.iter().filter(|k| **k).count();
    if n < 4 {
        return false;
    }
    let kept = || {
        pts.iter()
            .zip(keep.iter())
            .filter(|(_, k)| **k)
            .map(|(p, _)| p)
    };
    let (sx, sy) = kept().fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let o = [sx / n as f64, sy / n as f64];
    // Features about the centre: [1, x, y, |p|²] for the quadratic, [1, x, y] for the plane.
    let quad = n >= 6;
    let feat = |p: &[f64; 3]| -> [f64; 4] {
        let f = features([p[0], p[1]], o);
        if quad {
            f
        } else {
            [f[0], f[1], f[2], 0.0]
        }
    };
    let mut m = [[0.0; 4]; 4];
    let mut y = [0.0; 4];
    for p in kept() {
        let fp = feat(p);
        for i in 0..4 {
            for j in 0..4 {
                m[i][j] += fp[i] * fp[j];
            }
            y[i] += fp[i] * p[2];
        }
    }
    if !quad {
        m[3][3] = 1.0;
    }
    // One elimination for the fit and every leverage (`Lu::solve` is `solve` bit for bit).
    let Some(lu) = Lu::factor(m) else {
        return false;
    };
    let Some(theta) = lu.solve(y) else {
        return false;
    };
    for (i, p) in pts.iter().enumerate() {
        let fp = feat(p);
        let e = p[2] - (0..4).map(|k| theta[k] * fp[k]).sum::<f64>();
        let h = lu
            .solve(fp)
            .map_or(1.0, |v| (0..4).map(|k| fp[k] * v[k]).sum::<f64>());
        out[i] = if !keep[i] {
            (e / (1.0 + h.max(0.0)).sqrt()).abs()
        } else if h < 1.0 - 1e-9 {
            (e / (1.0 - h).sqrt()).abs()
        } else {
            0.0
        };
    }
    true
}

/// Drops, among the readings `pts` whose `keep` is set, the `f` with the largest
/// standardised residuals ([`residuals`]), never reading `protect` (the robot's own, which
/// it trusts). Does nothing with fewer than 3 + f readings: then no reading can be told
/// apart from the others. `scratch` holds at least `pts.len()` values.
pub fn trim(pts: &[[f64; 3]], keep: &mut [bool], f: usize, protect: usize, scratch: &mut [f64]) {
    let n = keep.iter().filter(|k| **k).count();
    let r = &mut scratch[..pts.len()];
    if f == 0 || n < 3 + f || !residuals(pts, keep, r) {
        return;
    }
    for _ in 0..f {
        let worst = (0..pts.len())
            .filter(|&i| keep[i] && i != protect)
            .max_by(|&i, &j| r[i].total_cmp(&r[j]));
        if let Some(i) = worst {
            keep[i] = false;
        }
    }
}

/// The most one tick's squared residual (over the median one) adds to a misfit score.
pub const MISFIT_CAP: f64 = 100.0;

/// Time constant, seconds, of the misfit score that gives the trimmed fit a memory.
pub const MISFIT_TAU_S: f64 = 30.0;

/// Time constant, seconds, of the running mean that stands for a robot's level where the
/// trimmed fit has only 3 + F readings ([`Strikes::track`]).
pub const LEVEL_TAU_S: f64 = 10.0;

/// With 3 + F readings, the misfit score above which a robot may be dropped ([`Strikes`]):
/// an honest one scores about one.
pub const EXACT_MIN_SCORE: f64 = 2.0;

/// A robot dropped from the trimmed fit stays dropped until another one's misfit score is
/// this many times its own.
pub const MISFIT_HYSTERESIS: f64 = 2.0;

/// How badly each robot's readings have fitted the others', smoothed over time
/// ([`MISFIT_TAU_S`]): the mean of its squared standardised residual over the median one.
///
/// Trimming one tick at a time lets a liar back in whenever its lie happens to fit that
/// tick's readings, and near the peak, where every reading is close to the peak value, a lie
/// of the peak value fits well — while the liar still moves, and when the honest robots have
/// come to rest its readings along its path are the only news the fit gets, so its flat lie
/// would flatten the fitted field. So the F robots with the worst misfit score are the ones
/// dropped: an honest robot scores about one, a liar that was far off on the way in stays
/// out long after.
#[derive(Debug, Clone)]
pub struct Strikes {
    score: Vec<f64>,
    /// Per robot (the last entry the robot's own): the running mean of its deviation from
    /// the fit and the tick it was last updated ([`Strikes::track`]).
    level: Vec<(f64, u64)>,
    /// This tick's deviations less their robot's running mean, if [`Strikes::track`] ran.
    change: Vec<f64>,
    tracked: bool,
    /// The misfit scores of [`Strikes::trim_by_level`], kept apart from `score`.
    level_score: Vec<f64>,
    r: Vec<f64>,
    sorted: Vec<f64>,
    out: Vec<u32>,
}

impl Default for Strikes {
    fn default() -> Self {
        Self {
            score: vec![0.0; MAX_ROBOTS],
            level: vec![(0.0, u64::MAX); MAX_ROBOTS + 1],
            change: Vec::with_capacity(MAX_ROBOTS + 1),
            tracked: false,
            level_score: vec![0.0; MAX_ROBOTS],
            r: vec![0.0; MAX_ROBOTS + 1],
            sorted: Vec::with_capacity(MAX_ROBOTS + 1),
            out: Vec::with_capacity(MAX_ROBOTS + 1),
        }
    }
}

/// Adds this tick's misfits `r` of robots `ids` (index 0, the robot's own, not scored) to
/// their `scores`, weight `alpha`: each squared over the median squared misfit, the scale of
/// an honest misfit this tick, and capped, so that one tick's bad geometry cannot brand a
/// robot for long. `sorted` is scratch.
fn score_misfits(r: &[f64], ids: &[u32], sorted: &mut Vec<f64>, scores: &mut [f64], alpha: f64) {
    let n = r.len();
    sorted.clear();
    sorted.extend_from_slice(r);
    let (_, med, _) = sorted.select_nth_unstable_by(n / 2, f64::total_cmp);
    let scale = (*med * *med).max(1e-12);
    for k in 1..n {
        if let Some(sc) = scores.get_mut(ids[k] as usize) {
            let x = (r[k] * r[k] / scale).min(MISFIT_CAP);
            *sc += alpha * (x - *sc);
        }
    }
}

impl Strikes {
    /// The misfit score of robot `id`.
    pub fn score(&self, id: u32) -> f64 {
        self.score.get(id as usize).copied().unwrap_or(0.0)
    }

    /// The trim of 3 + F readings by this tick's misfits `self.r` against the running fit
    /// ([`track`](Self::track)), scored apart from the others ([`Strikes::level_score`]) so
    /// that a robot heard now by three, now by more, is judged on each scale by its own: a
    /// robot is dropped only where it stands out, from the next worst and from what an honest
    /// robot scores. Otherwise an honest robot would be, every tick.
    fn trim_by_level(&mut self, ids: &[u32], keep: &mut [bool], n: usize, f: usize, alpha: f64) {
        score_misfits(
            &self.r[..n],
            ids,
            &mut self.sorted,
            &mut self.level_score,
            alpha,
        );
        let score = |id: u32| self.level_score.get(id as usize).copied().unwrap_or(0.0);
        for _ in 0..f {
            let Some(w) = (1..n)
                .filter(|&k| keep[k])
                .max_by(|&a, &b| score(ids[a]).total_cmp(&score(ids[b])).then(b.cmp(&a)))
            else {
                break;
            };
            let next = (1..n)
                .filter(|&k| keep[k] && k != w)
                .map(|k| score(ids[k]))
                .fold(0.0, f64::max);
            let sw = score(ids[w]);
            if sw <= EXACT_MIN_SCORE || sw <= MISFIT_HYSTERESIS * next {
                break;
            }
            keep[w] = false;
        }
    }

    /// Follows each robot's deviation from the running fit (`deviations`, of robots `ids`,
    /// `u32::MAX` the robot's own, [`QuadFit::deviations`]) at tick `tick`: its running mean,
    /// weight `beta`, restarted after a gap of [`SILENT_AFTER_TICKS`], stands for its level,
    /// and what the deviation holds beyond it is kept for [`trim`](Self::trim). An honest
    /// robot's level stays put; a liar's moves as the field under it changes and its lie
    /// does not.
    pub fn track(&mut self, ids: &[u32], deviations: &[f64], tick: u64, beta: f64) {
        self.change.clear();
        for (&id, &d) in ids.iter().zip(deviations) {
            let slot = if id == u32::MAX {
                MAX_ROBOTS
            } else {
                id as usize
            };
            let Some((level, at)) = self.level.get_mut(slot) else {
                self.change.push(0.0);
                continue;
            };
            if *at == u64::MAX || tick.saturating_sub(*at) > SILENT_AFTER_TICKS {
                *level = d;
            }
            *level += beta * (d - *level);
            *at = tick;
            self.change.push(d - *level);
        }
        self.tracked = self.change.len() == ids.len();
    }

    /// Trims the readings `pts` of robots `ids` (index 0 is the robot's own, never trimmed):
    /// with at least 4 + `f` readings, drops this tick's `f` worst readings ([`trim`]), scores
    /// every neighbour's reading against the fit of the rest (weight `alpha` ∈ (0, 1]), then
    /// clears `keep` of the `f` neighbours with the worst score instead. With 3 + `f`
    /// readings, where one tick cannot tell, the scores come from what [`track`](Self::track)
    /// kept this tick, and a robot is dropped only where it stands out ([`EXACT_MIN_SCORE`]);
    /// without it, and with fewer readings (SPEC §4: no resilience is possible then),
    /// everything is kept. Returns whether the running fit told (and so whether a robot
    /// dropped was found out on strong evidence).
    pub fn trim(
        &mut self,
        pts: &[[f64; 3]],
        ids: &[u32],
        keep: &mut [bool],
        f: usize,
        alpha: f64,
    ) -> bool {
        let tracked = std::mem::take(&mut self.tracked);
        keep.iter_mut().for_each(|k| *k = true);
        let n = pts.len().min(self.r.len());
        if f == 0 || n < 3 + f {
            return false;
        }
        // Against the fit without this tick's worst readings, a lie shows at its full size,
        // and the honest readings are not blurred by it. With 3 + F readings the three left
        // determine no residuals, so that is not tried.
        let fitted = n > 3 + f && {
            trim(&pts[..n], &mut keep[..n], f, 0, &mut self.r[..n]);
            residuals(&pts[..n], &keep[..n], &mut self.r[..n])
        };
        keep.iter_mut().for_each(|k| *k = true);
        if !fitted {
            // With exactly 3 + F readings what is left after the drop is determined exactly
            // (a plane through three), and one tick cannot tell which reading is wrong: every
            // standardised residual of four readings against a plane is the same (so it is
            // where the readings' geometry determines no fit). The running fit can, from the
            // readings over time: how far each one's deviation from it has moved from its
            // robot's usual one, less the tick's median.
            if !tracked || self.change.len() < n {
                return false;
            }
            let d = &self.change;
            self.sorted.clear();
            self.sorted.extend_from_slice(&d[..n]);
            let (_, med, _) = self.sorted.select_nth_unstable_by(n / 2, f64::total_cmp);
            let med = *med;
            for k in 0..n {
                self.r[k] = (d[k] - med).abs();
            }
            self.trim_by_level(ids, keep, n, f, alpha);
            return true;
        }
        score_misfits(&self.r[..n], ids, &mut self.sorted, &mut self.score, alpha);
        // Those dropped last tick stay dropped unless another scores clearly worse.
        for k in 1..n {
            if self.out.contains(&ids[k]) {
                keep[k] = false;
            }
        }
        loop {
            let dropped = (1..n).filter(|&k| !keep[k]).count();
            let worst_in = (1..n).filter(|&k| keep[k]).max_by(|&a, &b| {
                self.score(ids[a])
                    .total_cmp(&self.score(ids[b]))
                    .then(b.cmp(&a))
            });
            let Some(w) = worst_in else { break };
            if dropped < f {
                keep[w] = false;
                continue;
            }
            let best_out = (1..n)
                .filter(|&k| !keep[k])
                .min_by(|&a, &b| self.score(ids[a]).total_cmp(&self.score(ids[b])));
            match best_out {
                Some(b) if self.score(ids[w]) > MISFIT_HYSTERESIS * self.score(ids[b]) => {
                    keep[w] = false;
                    keep[b] = true;
                }
                _ => break,
            }
        }
        self.out.clear();
        self.out
            .extend((1..n).filter(|&k| !keep[k]).map(|k| ids[k]));
        false
    }
}

/// Degrees of freedom (readings beyond the fitted parameters) a running fit needs before it
/// may name a peak: with fewer, its residuals say too little about the noise, and a fit of a
/// few readings along a short stretch of path looks sure of a peak it knows nothing about.
const MIN_FIT_DOF: f64 = 30.0;

/// A fitted peak more uncertain than this (standard deviation, metres) is no estimate.
pub const PEAK_STD_MAX_M: f64 = 0.1;

/// A fitted peak farther than this from the robot's newest own reading is no estimate: a local
/// model says nothing that far out.
const PEAK_REACH_M: f64 = 5.0;

/// When the robot's newest own reading is this far from the fit's origin, the origin moves to
/// it ([`QuadFit::add`]).
const RECENTRE_M: f64 = 1.0;

/// A source estimate from a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Where the model peaks.
    pub at: [f64; 2],
    /// Standard deviation of `at`, metres, from the fit's residuals.
    pub std_m: f64,
    /// The model.
    pub model: Quad,
}

/// How far up the slope (metres) the point lies that an ascending robot finds its way round
/// obstacles to ([`Route`]).
pub const ASCENT_REACH_M: f64 = 1.0;

/// The prior weight that keeps each robot's own offset near the others' (in readings): the
/// offsets of a fit with few readings per robot stay close together, and with many they are
/// free ([`QuadFit`]). (σ/τ)² for a reading noise σ ≈ 0.03 and offsets τ ≈ 0.04.
pub const OFFSET_PRIOR_READINGS: f64 = 0.5;

/// The prior weight (in readings) that keeps the heading term κ of a [`QuadFit`] small while
/// the robots' headings say nothing about it.
pub const HEADING_PRIOR_READINGS: f64 = 0.3;

/// Number of features of a [`QuadFit`].
const NF: usize = 8;

/// Index of the heading term's first feature in a [`QuadFit`].
const KAPPA: usize = 6;

/// What the heading term κ of fit `theta` adds to a reading taken with heading `h`.
#[inline]
fn heading_term(theta: &[f64; NF], h: f64) -> f64 {
    let (sn, cs) = h.sin_cos();
    heading_term_of(theta, cs, sn)
}

/// [`heading_term`] of a heading with cosine `cs` and sine `sn`.
#[inline]
fn heading_term_of(theta: &[f64; NF], cs: f64, sn: f64) -> f64 {
    theta[KAPPA] * cs + theta[KAPPA + 1] * sn
}

/// The features [1, dx, dy, dx², dx·dy, dy², cos θ, sin θ] (d = p − o) of a reading at `p`
/// with heading `theta`.
#[inline]
fn features8(p: [f64; 2], theta: f64, o: [f64; 2]) -> [f64; NF] {
    let (dx, dy) = (p[0] - o[0], p[1] - o[1]);
    let (s, c) = theta.sin_cos();
    [1.0, dx, dy, dx * dx, dx * dy, dy * dy, c, s]
}

/// One robot's readings in a [`QuadFit`]: the weighted sums of f fᵀ, f z and z².
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    m: [[f64; NF]; NF],
    y: [f64; NF],
    zz: f64,
}

/// A running least-squares fit of an isotropic quadratic with a heading term,
/// z ≈ a_j + b·(p − o) + c|p − o|² + κ·(cos θ, sin θ), about an origin o, with one level a_j
/// per robot j whose readings it holds.
///
/// Two things in a balanced detector's output are not the field and would move the fitted
/// peak by centimetres. Each robot's sensor has its own small offset (a gain mismatch leaves
/// δ_j·A of ambient light in main − ref), which between robots a few centimetres apart near
/// the peak looks like a slope: so each robot's readings get their own level, drawn towards
/// the common one by a prior worth [`OFFSET_PRIOR_READINGS`] readings, and the shape (b, c)
/// is learnt from how each robot's readings vary along its own path, and from the
/// differences between robots only while they have few readings. And the reference sensor
/// sits `ref_offset_m` behind the main one, so main − ref keeps the ambient gradient across
/// that baseline, A0·ref_offset·(g·e(θ)): a term in the heading that is the same vector κ
/// for every robot of the team (it shares the ambient light), and that a robot which turns
/// while it moves would otherwise read as a slope. The levels are eliminated in closed form
/// (the normal equations of the shared parameters are the per-robot sums less their
/// projections on the level), so the fit is one 8×8 factorisation whatever the number of robots.
///
/// Readings taken again and again at one spot then only pin that robot's level and say
/// nothing about the shape, as they should. Old readings fade with the distance the robot
/// itself travels (by its commands, which position noise does not blur), not with time: a
/// robot at rest keeps what it has learned instead of letting it fade into a degenerate fit.
///
/// The fit is solved once per change of its readings: [`fitted`](Self::fitted) keeps its
/// result (and the Cholesky factor of its normal matrix, for the variances that
/// [`misfit`](Self::misfit) and [`candidate`](Self::candidate) need) until the next
/// [`add`](Self::add) or [`fade`](Self::fade). One factorisation serves the isotropic and the
/// full model: in the nested basis of [`nested`] the isotropic parameters come first, and the
/// factor of a leading block is the leading block of the factor.
#[derive(Debug, Clone)]
pub struct QuadFit {
    origin: Option<[f64; 2]>,
    slots: Vec<Slot>,
    active: Vec<usize>,
    last: [f64; 2],
    /// The fit of the readings as they are, once asked for.
    cache: OnceCell<Option<Fitted>>,
}

impl Default for QuadFit {
    fn default() -> Self {
        Self {
            origin: None,
            slots: vec![Slot::default(); MAX_ROBOTS + 1],
            active: Vec::with_capacity(MAX_ROBOTS + 1),
            last: [0.0; 2],
            cache: OnceCell::new(),
        }
    }
}

/// The reduced normal equations of a [`QuadFit`]: matrix, right-hand side, residual sum of
/// squares at zero, total weight.
struct Normal {
    m: [[f64; NF]; NF],
    y: [f64; NF],
    zz: f64,
    w: f64,
}

impl QuadFit {
    /// Multiplies the weight of everything so far by `factor` ∈ [0, 1].
    pub fn fade(&mut self, factor: f64) {
        self.cache.take();
        let f = factor.clamp(0.0, 1.0);
        for &k in &self.active {
            let s = &mut self.slots[k];
            for row in &mut s.m {
                for v in row {
                    *v *= f;
                }
            }
            for v in &mut s.y {
                *v *= f;
            }
            s.zz *= f;
        }
    }

    /// Forgets every reading (without allocating: the slots are kept, emptied).
    pub fn clear(&mut self) {
        for &k in &self.active {
            self.slots[k] = Slot::default();
        }
        self.active.clear();
        self.origin = None;
        self.last = [0.0; 2];
        self.cache.take();
    }

    /// Forgets everything the robot in `slot` has said.
    pub fn forget(&mut self, slot: usize) {
        let Some(s) = self.slots.get_mut(slot) else {
            return;
        };
        if let Some(i) = self.active.iter().position(|&k| k == slot) {
            self.active.remove(i);
            *s = Slot::default();
            self.cache.take();
        }
    }

    /// Adds the reading `z` taken at `p` with heading `theta` by the robot in `slot` (see
    /// [`OWN`]) with weight `w` ∈ [0, 1].
    pub fn add(&mut self, slot: usize, p: [f64; 2], theta: f64, z: f64, w: f64) {
        let finite = p[0].is_finite() && p[1].is_finite() && theta.is_finite() && z.is_finite();
        if slot >= self.slots.len() || !finite || w.is_nan() || w <= 0.0 {
            return;
        }
        let w = w.min(1.0);
        self.cache.take();
        let o = *self.origin.get_or_insert(p);
        let f = features8(p, theta, o);
        if self.slots[slot].m[0][0] == 0.0 && !self.active.contains(&slot) {
            self.active.push(slot);
        }
        let s = &mut self.slots[slot];
        for i in 0..NF {
            for j in 0..NF {
                s.m[i][j] += w * f[i] * f[j];
            }
            s.y[i] += w * f[i] * z;
        }
        s.zz += w * z * z;
        // Where the robot is, for the origin and for how far out a peak may lie: its own
        // newest reading (any slot's, in a fit that holds none of its own). Following each
        // neighbour's reading, the origin moved on most readings of a widely spread team,
        // transforming every slot each time, and a peak was judged from wherever the last
        // neighbour stood.
        if slot == OWN || self.slots[OWN].m[0][0] == 0.0 {
            self.last = p;
            if (p[0] - o[0]).hypot(p[1] - o[1]) > RECENTRE_M {
                self.recentre(p);
            }
        }
    }

    /// Moves the origin to `o` without changing the fit: the features about the new origin
    /// are a linear map T of those about the old one, so M ← T M Tᵀ and y ← T y.
    fn recentre(&mut self, o: [f64; 2]) {
        let Some(old) = self.origin else { return };
        self.cache.take();
        let d = [old[0] - o[0], old[1] - o[1]];
        let mut t = [[0.0; NF]; NF];
        for (i, row) in t.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        t[1][0] = d[0];
        t[2][0] = d[1];
        t[3][0] = d[0] * d[0];
        t[3][1] = 2.0 * d[0];
        t[4][0] = d[0] * d[1];
        t[4][1] = d[1];
        t[4][2] = d[0];
        t[5][0] = d[1] * d[1];
        t[5][2] = 2.0 * d[1];
        // T's non-zero columns, row by row: the products with T's zeros are left out of each
        // sum, which leaves it as it was (adding ±0 to a sum changes at most the sign of a
        // zero), and each product costs a sixth of the dense one.
        const COLS: [&[usize]; NF] = [
            &[0],
            &[0, 1],
            &[0, 2],
            &[0, 1, 3],
            &[0, 1, 2, 4],
            &[0, 2, 5],
            &[6],
            &[7],
        ];
        for &k in &self.active {
            let s = &mut self.slots[k];
            let mut tm = [[0.0; NF]; NF];
            for (i, cols) in COLS.iter().enumerate() {
                for j in 0..NF {
                    tm[i][j] = cols.iter().map(|&l| t[i][l] * s.m[l][j]).sum();
                }
            }
            for i in 0..NF {
                for (j, cols) in COLS.iter().enumerate() {
                    s.m[i][j] = cols.iter().map(|&l| tm[i][l] * t[j][l]).sum();
                }
            }
            let y = s.y;
            for (i, cols) in COLS.iter().enumerate() {
                s.y[i] = cols.iter().map(|&l| t[i][l] * y[l]).sum();
            }
        }
        self.origin = Some(o);
    }

    /// Effective number of readings.
    pub fn weight(&self) -> f64 {
        self.active.iter().map(|&k| self.slots[k].m[0][0]).sum()
    }

    fn normal(&self) -> Normal {
        let mut n = Normal {
            m: [[0.0; NF]; NF],
            y: [0.0; NF],
            zz: 0.0,
            w: 0.0,
        };
        for &k in &self.active {
            let s = &self.slots[k];
            let wk = s.m[0][0];
            let d = wk + OFFSET_PRIOR_READINGS;
            for i in 0..NF {
                for j in 0..NF {
                    n.m[i][j] += s.m[i][j] - s.m[0][i] * s.m[0][j] / d;
                }
                n.y[i] += s.y[i] - s.m[0][i] * s.y[0] / d;
            }
            n.zz += s.zz - s.y[0] * s.y[0] / d;
            n.w += wk;
        }
        n.m[KAPPA][KAPPA] += HEADING_PRIOR_READINGS;
        n.m[KAPPA + 1][KAPPA + 1] += HEADING_PRIOR_READINGS;
        n
    }

    /// The residual variance per degree of freedom of the model fitted, once it has
    /// `MIN_FIT_DOF` (30) of them; `None` before.
    pub fn residual_var(&self) -> Option<f64> {
        let f = self.fitted()?;
        (f.chosen.dof >= MIN_FIT_DOF).then(|| f.chosen.rss / f.chosen.dof)
    }

    /// The fit: the isotropic model, or the full one where the readings reject the isotropic
    /// one ([`ANISOTROPY_F`]); `None` while the readings determine neither.
    fn fitted(&self) -> Option<&Fitted> {
        self.cache.get_or_init(|| self.fit()).as_ref()
    }

    fn fit(&self) -> Option<Fitted> {
        self.origin?;
        let n = self.normal();
        if n.w < NF as f64 {
            return None;
        }
        // In the nested basis the isotropic parameters come first, so one factorisation
        // serves both models, and the forward substitution of y gives both residual sums.
        let (m, y) = nested(&n.m, &n.y);
        let chol = Chol::factor(&m);
        if chol.rank() < NI {
            return None;
        }
        let z = chol.forward(y, NF);
        let explained = |k: usize| z[..k].iter().map(|v| v * v).sum::<f64>();
        let base = n.w - self.active.len() as f64;
        let model = |k: usize| {
            let t = chol.backward(z, k);
            t.iter().all(|v| v.is_finite()).then(|| Model {
                theta: unnest(&t),
                rss: (n.zz - explained(k)).max(0.0),
                dof: base - k as f64,
                params: k,
            })
        };
        let iso = model(NI);
        let full = (chol.rank() == NF).then(|| model(NF)).flatten();
        let anisotropic = match (&iso, &full) {
            (Some(i), Some(f)) if f.dof > 0.0 => {
                // The F statistic of the two anisotropic terms.
                let stat = 0.5 * (i.rss - f.rss) / (f.rss / f.dof).max(1e-300);
                stat > ANISOTROPY_F
            }
            (None, Some(_)) => true,
            _ => false,
        };
        let (chosen, alt) = if anisotropic {
            (full?, None)
        } else {
            (iso?, full)
        };
        Some(Fitted {
            chol,
            chosen,
            alt,
            candidate: OnceCell::new(),
        })
    }

    /// The fitted model (its level a is the common one), if the readings determine one.
    pub fn model(&self) -> Option<Quad> {
        let o = self.origin?;
        self.fitted().map(|f| quad(o, &f.chosen.theta))
    }

    /// Whether the readings reject an isotropic model (and the fit is the full quadratic).
    pub fn anisotropic(&self) -> bool {
        self.fitted().is_some_and(|f| f.chosen.full())
    }

    /// The fitted heading term κ.
    pub fn heading_term(&self) -> Option<[f64; 2]> {
        self.solution().map(|t| [t[KAPPA], t[KAPPA + 1]])
    }

    /// The solution [a, b_x, b_y, h_xx, h_xy, h_yy, κ_x, κ_y] of the fit, if the readings
    /// determine it.
    pub fn solution(&self) -> Option<[f64; NF]> {
        self.fitted().map(|f| f.chosen.theta)
    }

    /// Takes out of each reading of `pts` (of the robot in slot `slot(k)`, with heading
    /// `headings[k]`) what the fit says it holds besides the field ([`bias`](Self::bias)): its
    /// robot's level and the heading term. Only once the fit is settled, its chosen model
    /// having [`MIN_FIT_DOF`] degrees of freedom or more, so that what it says of each level is
    /// more than the prior; before, the readings are left as they are. Whether it corrected
    /// them.
    pub fn correct(
        &self,
        pts: &mut [[f64; 3]],
        headings: &[f64],
        slot: impl Fn(usize) -> usize,
    ) -> bool {
        let Some(theta) = self
            .fitted()
            .filter(|f| f.chosen.dof >= MIN_FIT_DOF)
            .map(|f| f.chosen.theta)
        else {
            return false;
        };
        for (k, p) in pts.iter_mut().enumerate() {
            p[2] -= self.bias(&theta, slot(k), headings[k]);
        }
        true
    }

    /// What the fit `theta` ([`solution`](Self::solution)) says a reading of the robot in
    /// `slot` with heading `heading` holds besides the field: that robot's own level offset
    /// and the heading term.
    pub fn bias(&self, theta: &[f64; NF], slot: usize, heading: f64) -> f64 {
        let (sn, cs) = heading.sin_cos();
        let level = self.slots.get(slot).map_or(0.0, |s| {
            let fit: f64 = (0..NF).map(|i| theta[i] * s.m[0][i]).sum();
            (s.y[0] - fit) / (s.m[0][0] + OFFSET_PRIOR_READINGS)
        });
        level + theta[KAPPA] * cs + theta[KAPPA + 1] * sn
    }

    /// What each reading `pts` ([x, y, z]) with headings `headings` holds beyond the fit:
    /// its value less the heading term and the model there (so its robot's level and its
    /// noise), written to `out`. `false` without a settled fit ([`MIN_FIT_DOF`]).
    pub fn deviations(&self, pts: &[[f64; 3]], headings: &[f64], out: &mut Vec<f64>) -> bool {
        let Some(o) = self.origin else {
            return false;
        };
        let Some(fitted) = self.fitted() else {
            return false;
        };
        let fit = &fitted.chosen;
        if fit.dof < MIN_FIT_DOF {
            return false;
        }
        let q = quad(o, &fit.theta);
        out.clear();
        for (p, &h) in pts.iter().zip(headings) {
            if out.len() == out.capacity() {
                break;
            }
            let kappa = heading_term(&fit.theta, h);
            out.push(p[2] - kappa - q.at([p[0], p[1]]));
        }
        out.len() == pts.len()
    }

    /// How badly the fit predicts simultaneous readings `pts` ([x, y, z]) of different robots
    /// with headings `headings`, those with `keep` set: what each reading holds beyond the
    /// model and the heading term (its robot's offset and its noise), less the median of that,
    /// over the spread the fit expects there — of offsets and noise, and of its own prediction
    /// where its readings say little (far from them) —, the median of that absolute ratio so
    /// that one bad reading does not count. About 1 where the model holds; `None` without a
    /// settled fit or with fewer than three readings. `scratch` holds at least `pts.len()`
    /// entries.
    ///
    /// A robot's own level soaks up whatever its readings at one spot hold, so readings taken
    /// at rest never contradict the fit; compared with each other, at the common level, they
    /// do where the model is wrong there.
    pub fn misfit(
        &self,
        pts: &[[f64; 3]],
        headings: &[f64],
        keep: &[bool],
        noise_std: f64,
        scratch: &mut Vec<[f64; 2]>,
    ) -> Option<f64> {
        self.misfit_scaled(pts, headings, keep, noise_std, |_| 1.0, scratch)
    }

    /// [`misfit`](Self::misfit) of readings whose noise is `noise_std` times `scale(i)` for
    /// the reading `pts[i]` (readings in a form of the field whose slope differs from reading
    /// to reading, as nm-ssc's lamp form).
    pub fn misfit_scaled(
        &self,
        pts: &[[f64; 3]],
        headings: &[f64],
        keep: &[bool],
        noise_std: f64,
        scale: impl Fn(usize) -> f64,
        scratch: &mut Vec<[f64; 2]>,
    ) -> Option<f64> {
        let o = self.origin?;
        let fitted = self.fitted()?;
        let fit = &fitted.chosen;
        if fit.dof < MIN_FIT_DOF {
            return None;
        }
        let q = quad(o, &fit.theta);
        // Offsets with variance σ²/OFFSET_PRIOR_READINGS (the prior of the levels) and the
        // noise σ² of a reading. σ is measured apart from the fit ([`NoiseLevel`]): the fit's
        // own residuals hold its misfit, which would excuse itself.
        let s2 = noise_std.max(1e-6).powi(2);
        let spread2 = s2 * (1.0 + 1.0 / OFFSET_PRIOR_READINGS);
        scratch.clear();
        for (i, ((p, &h), &k)) in pts.iter().zip(headings).zip(keep).enumerate() {
            if !k || scratch.len() == scratch.capacity() {
                continue;
            }
            // The features hold the heading's cosine and sine: no second `sin_cos`.
            let mut f = features8([p[0], p[1]], h, o);
            let kappa = heading_term_of(&fit.theta, f[KAPPA], f[KAPPA + 1]);
            let e = p[2] - kappa - q.at([p[0], p[1]]);
            // The variance of the model's prediction there (less the common level, which the
            // median takes out): σ² fᵀ M⁻¹ f.
            f[0] = 0.0;
            let var = fit.quadratic_form(&fitted.chol, f);
            let sd = (spread2 + s2 * var.unwrap_or(f64::INFINITY).max(0.0)).sqrt() * scale(i);
            scratch.push([e, sd]);
        }
        let n = scratch.len();
        if n < 3 {
            return None;
        }
        let (_, med, _) = scratch.select_nth_unstable_by(n / 2, |a, b| a[0].total_cmp(&b[0]));
        let med = med[0];
        for r in scratch.iter_mut() {
            r[0] = (r[0] - med).abs() / r[1];
        }
        let (_, mad, _) = scratch.select_nth_unstable_by(n / 2, |a, b| a[0].total_cmp(&b[0]));
        // 0.6745 is the median absolute deviation of a standard normal.
        Some(mad[0] / 0.6745)
    }

    /// The model's peak, if it has a well-determined one: a negative definite Hessian, enough
    /// readings, a standard deviation of at most [`PEAK_STD_MAX_M`], and not absurdly far.
    pub fn peak(&self) -> Option<Peak> {
        let p = self.candidate()?;
        let far = (p.at[0] - self.last[0]).hypot(p.at[1] - self.last[1]) > PEAK_REACH_M;
        (p.std_m <= PEAK_STD_MAX_M && !far).then_some(p)
    }

    /// [`peak`](Self::peak), but where the readings kept the isotropic model, only if the
    /// full quadratic through the same readings places a peak too, within [`PEAK_STD_MAX_M`]
    /// of its place and itself determined to that; the doubt is then the larger of the
    /// isotropic standard deviation and the distance between the two peaks. The F test keeps
    /// the isotropic model where the readings cannot reject it, not where the field is
    /// isotropic: readings along one robot's path, mostly along one axis, fit an isotropic
    /// model whose curvature is that axis's, and an elongated peak (curvature 3:1) then lands
    /// most of the way back towards the robot along the other axis, with a standard deviation
    /// that knows nothing of it (nm-ssc's own estimate, docs/controllers.md).
    pub fn peak_of_any_shape(&self) -> Option<Peak> {
        let p = self.peak()?;
        let fit = self.fitted()?;
        let Some(alt) = &fit.alt else {
            return fit.chosen.full().then_some(p);
        };
        let q = candidate_of(self.origin?, alt, &fit.chol)?;
        let apart = (p.at[0] - q.at[0]).hypot(p.at[1] - q.at[1]);
        let std_m = p.std_m.max(apart);
        (q.std_m <= PEAK_STD_MAX_M && std_m <= PEAK_STD_MAX_M).then_some(Peak { std_m, ..p })
    }

    /// The model's peak however uncertain its place: a negative definite Hessian whose
    /// largest curvature is negative beyond doubt, from enough readings.
    pub fn candidate(&self) -> Option<Peak> {
        let o = self.origin?;
        let fit = self.fitted()?;
        *fit.candidate
            .get_or_init(|| candidate_of(o, &fit.chosen, &fit.chol))
    }
}

/// The peak of `model` (its normal matrix factored in `chol`) about `o` however uncertain its
/// place: a negative definite Hessian whose largest curvature is negative beyond doubt, from
/// enough readings.
fn candidate_of(o: [f64; 2], model: &Model, chol: &Chol<NF>) -> Option<Peak> {
    if model.dof < MIN_FIT_DOF {
        return None;
    }
    let q = quad(o, &model.theta);
    if !q.has_peak() {
        return None;
    }
    let at = q.stationary()?;
    // A floor on the noise keeps an exact fit honest about its rounding.
    let sigma2 = (model.rss / model.dof).max(1e-8);
    // The peak p solves H (p − o) = −b; its derivatives with respect to the parameters
    // (delta method): ∂p/∂b = −H⁻¹, ∂p/∂h_k = −H⁻¹ (∂H/∂h_k) (p − o).
    let [xx, xy, yy] = q.hessian();
    let det = xx * yy - xy * xy;
    let inv = [[yy / det, -xy / det], [-xy / det, xx / det]];
    let d = [at[0] - o[0], at[1] - o[1]];
    // Columns ∂H/∂h_k · d for h_xx, h_xy, h_yy.
    let dh = [[2.0 * d[0], 0.0], [d[1], d[0]], [0.0, 2.0 * d[1]]];
    let mut var = 0.0;
    for row in inv {
        let mut j = [0.0; NF];
        j[1] = -row[0];
        j[2] = -row[1];
        for (k, col) in dh.iter().enumerate() {
            j[3 + k] = -(row[0] * col[0] + row[1] * col[1]);
        }
        var += model.quadratic_form(chol, j)?;
    }
    let std_m = (sigma2 * var).max(0.0).sqrt();
    // The largest curvature, λ = uᵀ H u with u its unit eigenvector (∂λ/∂h = uᵀ ∂H u),
    // must be negative beyond doubt: readings along a path that circles a point fit a
    // "peak" at its centre whatever the curvature, and a flat field then shows one.
    let half = 0.5 * (xx - yy);
    let lambda = 0.5 * (xx + yy) + half.hypot(xy);
    let u = if xy.abs() > 1e-12 * (xx.abs() + yy.abs()) {
        let v = [xy, lambda - xx];
        let n = v[0].hypot(v[1]);
        [v[0] / n, v[1] / n]
    } else if xx >= yy {
        [1.0, 0.0]
    } else {
        [0.0, 1.0]
    };
    let mut jl = [0.0; NF];
    jl[3] = 2.0 * u[0] * u[0];
    jl[4] = 2.0 * u[0] * u[1];
    jl[5] = 2.0 * u[1] * u[1];
    let var_l = model.quadratic_form(chol, jl)?;
    if lambda + PEAK_CURVATURE_Z * (sigma2 * var_l).max(0.0).sqrt() >= 0.0 {
        return None;
    }
    (std_m.is_finite() && at.iter().all(|v| v.is_finite())).then_some(Peak {
        at,
        std_m,
        model: q,
    })
}

/// A fitted peak counts only if its largest curvature is negative by this many standard
/// deviations.
pub const PEAK_CURVATURE_Z: f64 = 3.0;

/// Parameters of the isotropic model [a, b_x, b_y, c, κ_x, κ_y] of a [`QuadFit`].
const NI: usize = 6;

/// The F statistic (of the two anisotropic terms h_xx − h_yy and h_xy, against the
/// residuals of the full fit) above which a [`QuadFit`] takes the full quadratic instead of
/// the isotropic one: about the 0.1 % point of F(2, ∞), so that an isotropic field keeps the
/// better determined isotropic model, and a field that is not isotropic where the readings
/// are — an elongated peak, a radial field seen from one side — gets the model that fits.
pub const ANISOTROPY_F: f64 = 7.0;

/// A solved [`QuadFit`].
#[derive(Debug, Clone)]
struct Fitted {
    /// The normal matrix in the nested basis ([`nested`]), factored: the leading block of
    /// each model's parameters is that model's.
    chol: Chol<NF>,
    /// The model fitted: the isotropic one, or the full quadratic.
    chosen: Model,
    /// Where the isotropic model was chosen: the full quadratic through the same readings, if
    /// they determine it ([`QuadFit::peak_of_any_shape`]).
    alt: Option<Model>,
    /// The chosen model's [`candidate_of`], once asked for.
    candidate: OnceCell<Option<Peak>>,
}

/// One least-squares model of a [`QuadFit`]'s readings.
#[derive(Debug, Clone)]
struct Model {
    /// The solution in the full parameters.
    theta: [f64; NF],
    rss: f64,
    dof: f64,
    /// How many leading parameters of the nested basis are the model's: [`NI`] or [`NF`].
    params: usize,
}

impl Model {
    /// The full quadratic (else the isotropic one).
    fn full(&self) -> bool {
        self.params == NF
    }

    /// jᵀ M⁻¹ j for `j` in the full parameters, M the model's normal matrix (the leading
    /// block of the factored `chol`): a parameter combination's variance over σ². `None` if
    /// it is not finite.
    fn quadratic_form(&self, chol: &Chol<NF>, j: [f64; NF]) -> Option<f64> {
        // θ = Tᵀ θ' for the nested parameters θ', so jᵀ θ = (T j)ᵀ θ'.
        let jn = [j[0], j[1], j[2], j[3] + j[5], j[6], j[7], j[3] - j[5], j[4]];
        chol.quadratic_form(jn, self.params)
    }
}

/// The normal equations in the nested basis [a, b_x, b_y, c, κ_x, κ_y, e, g] of the
/// features [1, dx, dy, dx² + dy², cos θ, sin θ, dx² − dy², dx·dy]: the isotropic model is its
/// first six parameters (h_xx = c + e, h_yy = c − e, h_xy = g with e = g = 0), the full
/// quadratic all eight.
fn nested(m: &[[f64; NF]; NF], y: &[f64; NF]) -> ([[f64; NF]; NF], [f64; NF]) {
    // Each nested feature as a combination of the full ones: (indices, coefficients, count).
    // Fixed-size, so that the loops below unroll.
    const MAP: [([usize; 2], [f64; 2], usize); NF] = [
        ([0, 0], [1.0, 0.0], 1),
        ([1, 0], [1.0, 0.0], 1),
        ([2, 0], [1.0, 0.0], 1),
        ([3, 5], [1.0, 1.0], 2),
        ([6, 0], [1.0, 0.0], 1),
        ([7, 0], [1.0, 0.0], 1),
        ([3, 5], [1.0, -1.0], 2),
        ([4, 0], [1.0, 0.0], 1),
    ];
    let mut mn = [[0.0; NF]; NF];
    let mut yn = [0.0; NF];
    for (i, &(ki, ai, ni)) in MAP.iter().enumerate() {
        for (j, &(kj, aj, nj)) in MAP.iter().enumerate().take(i + 1) {
            let mut v = 0.0;
            for p in 0..ni {
                for q in 0..nj {
                    v += ai[p] * aj[q] * m[ki[p]][kj[q]];
                }
            }
            mn[i][j] = v;
            mn[j][i] = v;
        }
        yn[i] = (0..ni).map(|p| ai[p] * y[ki[p]]).sum();
    }
    (mn, yn)
}

/// A nested solution ([`nested`]) in the full parameters.
fn unnest(t: &[f64; NF]) -> [f64; NF] {
    [t[0], t[1], t[2], t[3] + t[6], t[7], t[3] - t[6], t[4], t[5]]
}

/// The model of a [`QuadFit`] solution about the origin `o`.
fn quad(o: [f64; 2], t: &[f64; NF]) -> Quad {
    Quad {
        origin: o,
        a: t[0],
        b: [t[1], t[2]],
        h: [t[3], t[4], t[5]],
    }
}

/// The slot of a fit that holds the robot's own readings (neighbour ids are below
/// [`MAX_ROBOTS`]).
pub const OWN: usize = MAX_ROBOTS;

/// The tick of the newest reading of each robot already in a fit, so that a beacon heard
/// again (a stale or duplicated one) adds nothing.
#[derive(Debug, Clone)]
pub struct Fresh {
    last: Vec<u64>,
}

impl Default for Fresh {
    fn default() -> Self {
        Self {
            last: vec![u64::MAX; MAX_ROBOTS + 1],
        }
    }
}

impl Fresh {
    /// Whether the reading of robot slot `id` at `tick` is new (and marks it).
    pub fn pass(&mut self, id: usize, tick: u64) -> bool {
        match self.last.get_mut(id) {
            Some(t) if *t != tick => {
                *t = tick;
                true
            }
            _ => false,
        }
    }
}

/// A cooperative command smaller than the pull of this distance (metres) is no command: it is
/// noise (of the measured positions) the robot would otherwise chase by turning on the spot.
pub const DEADBAND_M: f64 = 0.005;

/// How far, radians, a gradient robot's slot leads its place on its ring of the formation,
/// so that the rings turn, at about `consensus_gain` times this (0.3 rad/s at the default
/// gain), and every robot off the centre keeps taking readings round the estimate. At rest a
/// robot's readings are all alike, and the running fit, with one level per robot, learns
/// from them only that robot's level: the field's shape, and with it the peak, stays what the
/// team saw on its way in. A broad gaussian approached from one side put the team's peak
/// 6 cm short of the source in every seed looked at of `wide-gauss-11` (docs/results.md,
/// stop 37), and its outer ring outside the goal disc.
pub const RING_LEAD_RAD: f64 = 0.06;

/// The radius, in spacings, of a ring of `m` robots whose neighbours are one spacing apart
/// (a single robot sits at the centre).
fn ring_radius(m: usize) -> f64 {
    if m >= 2 {
        0.5 / (core::f64::consts::PI / m as f64).sin()
    } else {
        0.0
    }
}

/// The shells of the formation a team of `n` settles in round the shared estimate, written
/// to `out` innermost first as (slots, radius in units of the spacing), with the scratch
/// `radius` and `last` (at least n + 1 long).
///
/// Each shell is a ring whose neighbours are at least one spacing apart, and each ring lies at
/// least one spacing outside the one inside it (the rings turn independently, so that is what
/// keeps robots of different rings apart whatever their bearings). Of those layouts, the one
/// with the smallest outer radius: the team must fit into the goal disc, whatever its size.
/// Exactly (dynamic programming over the number of robots in the inner shells: the smallest
/// outer radius of m robots is the best over the size j of their outermost shell of
/// max(ring(j), R(m − j) + 1)). Three robots get a ring (radius 0.58 spacings), seven a centre
/// and a hexagon (1), twelve a ring of three inside one of nine (1.58; a centre, a hexagon and
/// a ring of five would need 2).
fn shells(n: usize, out: &mut Vec<(usize, f64)>, radius: &mut [f64], last: &mut [usize]) {
    out.clear();
    if n == 0 || radius.len() <= n || last.len() <= n {
        return;
    }
    radius[0] = f64::NEG_INFINITY;
    last[0] = 0;
    for m in 1..=n {
        let mut best = (f64::INFINITY, m);
        for j in 1..=m {
            let r = if m == j {
                ring_radius(j)
            } else {
                ring_radius(j).max(radius[m - j] + 1.0)
            };
            if r < best.0 - 1e-9 {
                best = (r, j);
            }
        }
        radius[m] = best.0;
        last[m] = best.1;
    }
    let mut m = n;
    while m > 0 {
        out.push((last[m], radius[m]));
        m -= last[m];
    }
    out.reverse();
}

/// The radius of the outermost slot of the formation of `n` robots at `spacing`.
pub fn formation_radius(n: usize, spacing: f64) -> f64 {
    let mut out = Vec::new();
    shells(n, &mut out, &mut vec![0.0; n + 1], &mut vec![0; n + 1]);
    out.last().map_or(0.0, |(_, r)| r * spacing)
}

/// Where in the team's formation round the shared estimate a robot settles.
///
/// A team pulled straight at one point jams: the first robot there sits on it, and the others
/// stop a whole barrier spacing out, held by the barrier where their pull points straight at
/// it. Instead each robot heads for its own slot of a packing round the estimate
/// (see `shells`): the robots nearest to the estimate take the inner shells; within a shell
/// they keep the order of their bearings from the estimate, and the ring is turned to where
/// they are (the circular mean of their bearings less their slots' bearings). Every robot
/// computes this from the same beacons, and the answer changes continuously with the
/// positions except where two robots swap order, so the robots agree on it without
/// negotiating.
#[derive(Debug, Clone)]
pub struct Formation {
    spacing: f64,
    pts: Vec<[f64; 2]>,
    /// The points' squared distances from the estimate and indices, nearest first.
    order: Vec<(f64, usize)>,
    /// A shell's members: bearing from the estimate, index, unit vector from it.
    ring: Vec<(f64, usize, [f64; 2])>,
    dedup: Dedup,
    /// The shells for `layout_n` robots, and the scratch that computes them.
    layout: Vec<(usize, f64)>,
    layout_n: usize,
    radius: Vec<f64>,
    last: Vec<usize>,
    /// [`Formation::outer_radius`]'s own shells and the team size they are for.
    outer: Vec<(usize, f64)>,
    outer_n: usize,
    /// How far, radians, each slot leads its robot's place on its ring ([`Formation::leading`]).
    lead: f64,
}

impl Formation {
    /// A formation with neighbours `spacing` apart.
    pub fn new(spacing: f64) -> Self {
        Self {
            spacing,
            pts: Vec::with_capacity(MAX_ROBOTS + 1),
            order: Vec::with_capacity(MAX_ROBOTS + 1),
            ring: Vec::with_capacity(MAX_ROBOTS + 1),
            dedup: Dedup::default(),
            layout: Vec::with_capacity(MAX_ROBOTS + 1),
            layout_n: 0,
            radius: vec![0.0; MAX_ROBOTS + 2],
            last: vec![0; MAX_ROBOTS + 2],
            outer: Vec::with_capacity(MAX_ROBOTS + 1),
            outer_n: 0,
            lead: 0.0,
        }
    }

    /// The same formation with each slot `lead` radians ahead (anticlockwise) of where its
    /// robot's ring is turned to: robots pulled to their slots then go round the estimate, and
    /// the ring keeps turning (gradient's [`RING_LEAD_RAD`]).
    pub fn leading(mut self, lead: f64) -> Self {
        self.lead = lead;
        self
    }

    /// [`formation_radius`] of `n` robots at this spacing, without allocating (the shells are
    /// kept until `n` changes).
    pub fn outer_radius(&mut self, n: usize) -> f64 {
        let n = n.min(MAX_ROBOTS + 1);
        if self.outer_n != n || self.outer.is_empty() {
            self.outer_n = n;
            shells(n, &mut self.outer, &mut self.radius, &mut self.last);
        }
        self.outer.last().map_or(0.0, |(_, r)| r * self.spacing)
    }

    /// The spacing of neighbouring slots.
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// The slot of the robot at `own` round the estimate `x`, given the neighbours it hears
    /// and the robots it senses without hearing them (`SenseFrame::sensed`, [x, y, θ]).
    ///
    /// The formation is of every robot the robot knows to be there: a ring robot hears two
    /// neighbours, but round the estimate it senses the rest of its team, and a formation of
    /// three would put them all on the same few slots (`ring-9`: robots jammed outside the
    /// goal disc round an agreed estimate).
    pub fn slot(
        &mut self,
        own: [f64; 2],
        neighbours: &[Neighbour],
        sensed: &[[f64; 3]],
        x: [f64; 2],
    ) -> [f64; 2] {
        self.pts.clear();
        self.dedup.clear();
        self.pts.push(own);
        for nb in neighbours {
            let p = [nb.pose[0], nb.pose[1]];
            if p[0].is_finite()
                && p[1].is_finite()
                && self.pts.len() < self.pts.capacity()
                && self.dedup.first(nb.id)
            {
                self.pts.push(p);
            }
        }
        // A sensed robot is one whose link is down, so it is none of the neighbours heard.
        for s in sensed {
            if s[0].is_finite() && s[1].is_finite() && self.pts.len() < self.pts.capacity() {
                self.pts.push([s[0], s[1]]);
            }
        }
        let d2 = |p: &[f64; 2]| (p[0] - x[0]).powi(2) + (p[1] - x[1]).powi(2);
        self.order.clear();
        self.order
            .extend(self.pts.iter().enumerate().map(|(i, p)| (d2(p), i)));
        // The robots by distance from x (ties by index: a strict order). Only the own rank
        // and the members of the own shell are needed, so nothing is sorted: the rank is a
        // count, and the shell's members are selected (their order does not matter; the ring
        // below orders them by bearing).
        let by_distance =
            |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        let own = self.order[0];
        let rank = self
            .order
            .iter()
            .filter(|o| by_distance(o, &own).is_lt())
            .count();
        if self.layout_n != self.pts.len() {
            self.layout_n = self.pts.len();
            shells(
                self.layout_n,
                &mut self.layout,
                &mut self.radius,
                &mut self.last,
            );
        }
        let mut start = 0;
        for shell in 0..self.layout.len() {
            let (m, radius) = self.layout[shell];
            if rank < start + m {
                if radius == 0.0 || m == 0 {
                    return x;
                }
                // The shell's members (sorted positions start .. start + m) in the order of
                // their bearings.
                if start > 0 {
                    self.order.select_nth_unstable_by(start, by_distance);
                }
                if start + m < self.order.len() {
                    self.order[start..].select_nth_unstable_by(m, by_distance);
                }
                self.ring.clear();
                for &(_, i) in &self.order[start..start + m] {
                    let p = self.pts[i];
                    let d = [p[0] - x[0], p[1] - x[1]];
                    let r = d[0].hypot(d[1]);
                    let u = if r > 0.0 {
                        [d[0] / r, d[1] / r]
                    } else {
                        [1.0, 0.0]
                    };
                    self.ring.push((d[1].atan2(d[0]), i, u));
                }
                self.ring
                    .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let step = core::f64::consts::TAU / m as f64;
                // Σ (cos, sin)(bearing − k·step): each bearing's unit vector turned back by
                // k·step, the turn (cos, sin)(k·step) itself advanced by one step at a time.
                let (s1, c1) = step.sin_cos();
                let (mut ck, mut sk) = (1.0, 0.0);
                let (mut c, mut sn) = (0.0, 0.0);
                let mut mine = 0;
                for (k, &(_, i, u)) in self.ring.iter().enumerate() {
                    c += u[0] * ck + u[1] * sk;
                    sn += u[1] * ck - u[0] * sk;
                    (ck, sk) = (ck * c1 - sk * s1, sk * c1 + ck * s1);
                    if i == 0 {
                        mine = k;
                    }
                }
                let turn = if c == 0.0 && sn == 0.0 {
                    0.0
                } else {
                    sn.atan2(c)
                };
                let a = turn + step * mine as f64 + self.lead;
                let r = radius * self.spacing;
                return [x[0] + r * a.cos(), x[1] + r * a.sin()];
            }
            start += m;
        }
        x
    }
}

/// `u` with a length below `limit` set to zero.
pub fn deadband(u: [f64; 2], limit: f64) -> [f64; 2] {
    if u[0].hypot(u[1]) < limit {
        [0.0, 0.0]
    } else {
        u
    }
}

/// The noise of a robot's own readings, measured without a model of the field: second
/// differences of consecutive readings, z_k − 2z_{k−1} + z_{k−2}, cancel what changes smoothly
/// along the path and hold 6σ² of white noise.
#[derive(Debug, Clone, Default)]
pub struct NoiseLevel {
    last: [f64; 2],
    seen: u32,
    var: f64,
}

/// Time constant, seconds, of [`NoiseLevel`]'s average.
const NOISE_TAU_S: f64 = 1.0;

impl NoiseLevel {
    /// Adds the reading `z` of a tick of `dt` seconds.
    pub fn add(&mut self, z: f64, dt: f64) {
        if !z.is_finite() {
            return;
        }
        if self.seen >= 2 {
            let d2 = z - 2.0 * self.last[1] + self.last[0];
            let mut x = d2 * d2 / 6.0;
            // After a start, one jolt (a turn on the spot, a bump) counts as at most a few σ.
            if self.seen > 20 {
                x = x.min(16.0 * self.var);
            }
            let a = if self.seen < 20 {
                1.0 / (self.seen - 1) as f64
            } else {
                (dt / NOISE_TAU_S).clamp(0.0, 1.0)
            };
            self.var += a * (x - self.var);
        }
        self.last = [self.last[1], z];
        self.seen = self.seen.saturating_add(1);
    }

    /// The standard deviation σ of a reading, once there are a few.
    pub fn std(&self) -> Option<f64> {
        (self.seen > 10).then(|| self.var.sqrt())
    }
}

/// The local slope of a robot weighs its neighbours on the scale of the distance to this
/// many-th nearest one.
const LOCAL_NEIGHBOURS: usize = 3;

/// A running fit whose model misfits a tick's readings by more than this ([`QuadFit::misfit`])
/// forgets its readings as if the robot drove at full speed.
pub const MISFIT_RATIO: f64 = 3.0;

/// Own readings kept for pairing with the neighbours' readings of the same tick, and for
/// [`own_track`].
pub const HISTORY: usize = 16;

/// Standard errors by which the slope a corrected plane predicts along the robot's own track
/// must miss the slope its own readings measure there before the correction is dropped
/// ([`own_track`]).
pub const TRACK_Z: f64 = 3.0;

/// The slope of the field along a robot's own recent track, from its own readings alone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// The unit direction of the track.
    pub dir: [f64; 2],
    /// The least-squares slope of the readings against the distance along `dir`.
    pub slope: f64,
    /// Its standard error, from the scatter of the readings about that line.
    pub se: f64,
}

impl Track {
    /// Whether the plane `p` predicts a slope along the track more than [`TRACK_Z`] standard
    /// errors from the measured one.
    pub fn contradicts(&self, p: &Plane) -> bool {
        self.miss(p).abs() > TRACK_Z * self.se
    }

    /// The slope `p` predicts along the track less the measured one.
    pub fn miss(&self, p: &Plane) -> f64 {
        p.gradient[0] * self.dir[0] + p.gradient[1] * self.dir[1] - self.slope
    }

    /// The gradient `g` with its component along the track replaced by the measured slope,
    /// where the track proves that component's sign wrong (the measured slope is more than
    /// [`TRACK_Z`] standard errors from zero, on the other side); else `g`. The component
    /// across the track, which the track cannot measure, stays. A track that only finds the
    /// field flatter than `g` says does not overrule it: in a field below the sensors' noise
    /// the team's plane is what keeps the team together.
    pub fn hold_to(&self, g: [f64; 2]) -> [f64; 2] {
        let along = g[0] * self.dir[0] + g[1] * self.dir[1];
        if self.slope.abs() > TRACK_Z * self.se && self.slope * along < 0.0 {
            let miss = along - self.slope;
            [g[0] - miss * self.dir[0], g[1] - miss * self.dir[1]]
        } else {
            g
        }
    }
}

/// The slope along the robot's own track of `history` (entries [tick, x, y, reading,
/// heading]): a line through the readings against the distance travelled along the line
/// from the oldest position to the newest. A robot's own level is the same in all its
/// readings, so this slope does not contain it, whatever the team's fit makes of the levels.
/// `None` unless every entry is of the `history.len()` ticks up to `tick` and the track
/// is at least [`MIN_SPREAD_M`] long.
pub fn own_track(history: &[[f64; 5]], tick: u64) -> Option<Track> {
    let n = history.len();
    let oldest = tick.checked_sub(n as u64 - 1)? as f64;
    let (mut first, mut last) = (None, None);
    for h in history {
        if !(h[0] >= oldest && h[0] <= tick as f64 && h[1..4].iter().all(|v| v.is_finite())) {
            return None;
        }
        if h[0] == oldest {
            first = Some(h);
        }
        if h[0] == tick as f64 {
            last = Some(h);
        }
    }
    let (a, b) = (first?, last?);
    let (dx, dy) = (b[1] - a[1], b[2] - a[2]);
    let len = dx.hypot(dy);
    if !(len >= MIN_SPREAD_M) {
        return None;
    }
    let dir = [dx / len, dy / len];
    let s = |h: &[f64; 5]| (h[1] - a[1]) * dir[0] + (h[2] - a[2]) * dir[1];
    let m = n as f64;
    let (ms, mj) = history
        .iter()
        .fold((0.0, 0.0), |(u, v), h| (u + s(h) / m, v + h[3] / m));
    let (sxx, sxy) = history.iter().fold((0.0, 0.0), |(u, v), h| {
        let d = s(h) - ms;
        (u + d * d, v + d * (h[3] - mj))
    });
    let slope = sxy / sxx;
    let rss: f64 = history
        .iter()
        .map(|h| (h[3] - mj - slope * (s(h) - ms)).powi(2))
        .sum();
    let se = (rss / (m - 2.0) / sxx).sqrt();
    (slope.is_finite() && se.is_finite()).then_some(Track { dir, slope, se })
}

/// A robot's own readings of the last [`HISTORY`] ticks, each [tick, x, y, reading, heading],
/// in a ring indexed by tick: what [`own_track`] reads.
#[derive(Clone, Debug)]
pub struct OwnHistory([[f64; 5]; HISTORY]);

impl Default for OwnHistory {
    fn default() -> Self {
        Self([[f64::NAN; 5]; HISTORY])
    }
}

impl OwnHistory {
    /// Keeps the reading `j` of tick `tick`, taken at `pos` with heading `heading`.
    pub fn record(&mut self, tick: u64, pos: [f64; 2], j: f64, heading: f64) {
        self.0[(tick % HISTORY as u64) as usize] = [tick as f64, pos[0], pos[1], j, heading];
    }

    /// The entry of tick `tick`, if it is still kept.
    pub fn at(&self, tick: u64) -> Option<[f64; 5]> {
        let h = self.0[(tick % HISTORY as u64) as usize];
        (h[0] == tick as f64).then_some(h)
    }

    /// [`own_track`] of the ticks up to `tick`.
    pub fn track(&self, tick: u64) -> Option<Track> {
        own_track(&self.0, tick)
    }
}

/// Clamps the length of `u` to `limit`.
pub fn clamp_norm(u: [f64; 2], limit: f64) -> [f64; 2] {
    let n = u[0].hypot(u[1]);
    if n > limit && n > 0.0 {
        [u[0] * limit / n, u[1] * limit / n]
    } else {
        u
    }
}

/// What the gradient controller did at its last step (for tests and logs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// No estimate and fewer than three robots in view, or nothing usable: the ESC baseline.
    Esc,
    /// Up the least-squares gradient; or, alone with no estimate, round the obstacle the own
    /// running fit's slope leads into.
    Ascend,
    /// To the shared source estimate.
    Settle,
    /// Hearing no one, with no estimate: back to where the neighbours were last heard.
    Rejoin,
}

/// The cooperative gradient controller.
#[derive(Debug, Clone)]
pub struct Gradient {
    f: usize,
    cancel: bool,
    gain: f64,
    v_max: f64,
    fit_memory_m: f64,
    estimate_tau_s: f64,
    esc: Esc,
    filter: SafetyFilter,
    fit: QuadFit,
    shared: SharedEstimate,
    dedup: Dedup,
    pts: Vec<[f64; 3]>,
    keep: Vec<bool>,
    ticks: Vec<u64>,
    ids: Vec<u32>,
    headings: Vec<f64>,
    corrected: Vec<[f64; 3]>,
    deviations: Vec<f64>,
    scratch: Vec<f64>,
    pairs: Vec<[f64; 2]>,
    noise: NoiseLevel,
    history: OwnHistory,
    fresh: Fresh,
    strikes: Strikes,
    last_v: f64,
    formation: Formation,
    mode: Mode,
    plane: Option<Plane>,
    route: Route,
    /// The centre of the neighbours of the last tick on which any was heard.
    last_heard: Option<[f64; 2]>,
}

impl Gradient {
    /// A gradient controller with the resolved tunables of `p`.
    pub fn new(p: &Params) -> Self {
        let t = p.cfg.tunables();
        let filter = SafetyFilter::new(p).with_reversing(true);
        let formation = Formation::new(filter.crowd_spacing()).leading(RING_LEAD_RAD);
        let route = Route::for_filter(&p.obstacles, &filter);
        Self {
            f: p.cfg.resilience_f as usize,
            cancel: p.cfg.noise_cancellation,
            gain: t.consensus_gain,
            v_max: p.v_max,
            fit_memory_m: t.fit_memory_m,
            estimate_tau_s: t.estimate_tau_s,
            esc: Esc::new(p),
            filter,
            fit: QuadFit::default(),
            shared: SharedEstimate::default()
                .joining_on_agreement(p.cfg.join_agreement_m.unwrap_or(0.0)),
            dedup: Dedup::default(),
            pts: Vec::with_capacity(MAX_ROBOTS + 1),
            keep: Vec::with_capacity(MAX_ROBOTS + 1),
            ticks: Vec::with_capacity(MAX_ROBOTS + 1),
            ids: Vec::with_capacity(MAX_ROBOTS + 1),
            headings: Vec::with_capacity(MAX_ROBOTS + 1),
            corrected: Vec::with_capacity(MAX_ROBOTS + 1),
            deviations: Vec::with_capacity(MAX_ROBOTS + 1),
            scratch: Vec::with_capacity(MAX_ROBOTS + 1),
            pairs: Vec::with_capacity(MAX_ROBOTS + 1),
            noise: NoiseLevel::default(),
            history: OwnHistory::default(),
            fresh: Fresh::default(),
            strikes: Strikes::default(),
            last_v: 0.0,
            formation,
            mode: Mode::Esc,
            plane: None,
            route,
            last_heard: None,
        }
    }

    /// What the last step did.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The plane of the last step's readings.
    pub fn plane(&self) -> Option<Plane> {
        self.plane
    }

    /// The robot's own running fit.
    pub fn fit(&self) -> &QuadFit {
        &self.fit
    }

    /// Which readings of the last step were kept (index 0 is the robot's own).
    pub fn kept(&self) -> &[bool] {
        &self.keep
    }
}

/// Where the straight line from `pos` to a point [`ASCENT_REACH_M`] up the slope `g` passes an
/// obstacle of `route`: the first leg of the way round it; `None` where that line is free or
/// `g` gives no direction.
pub(super) fn way_round_up(route: &mut Route, pos: [f64; 2], g: [f64; 2]) -> Option<Leg> {
    let n = g[0].hypot(g[1]);
    if !(n > 0.0 && n.is_finite()) {
        return None;
    }
    let ahead = [
        pos[0] + ASCENT_REACH_M * g[0] / n,
        pos[1] + ASCENT_REACH_M * g[1] / n,
    ];
    let leg = route.leg(pos, ahead);
    leg.round.then_some(leg)
}

/// A robot with nothing to head for climbs by ESC (`u`, its command as a velocity of the control
/// point); where the slope of its own running fit leads into an obstacle of `route`, it takes
/// the way round instead ([`way_round_up`]), at ESC's speed or `gain`·|ĝ|, whichever is more
/// (ESC alone presses into the obstacle's face, where the safety filter holds it). The
/// velocity of that way, unclamped; `None` where the fit has no model or the line is free.
pub(super) fn lone_climb_round(
    route: &mut Route,
    fit: &QuadFit,
    pos: [f64; 2],
    u: [f64; 2],
    gain: f64,
) -> Option<[f64; 2]> {
    let g = fit.model()?.gradient(pos);
    let leg = way_round_up(route, pos, g)?;
    let speed = u[0].hypot(u[1]).max(gain * g[0].hypot(g[1]));
    Some(leg.velocity(pos, speed))
}

impl Controller for Gradient {
    fn step(&mut self, sense: &Sense<'_>, neighbours: &[Neighbour], clock: &dyn Clock) -> Output {
        let j = if self.cancel {
            sense.light_main - sense.light_ref
        } else {
            sense.light_main
        };
        let pos = [sense.pose[0], sense.pose[1]];
        let esc_sense = Sense {
            light_main: j,
            ..*sense
        };
        let esc = self.esc.step(&esc_sense, neighbours, clock);
        self.history.record(sense.tick, pos, j, sense.pose[2]);

        // This tick's readings: the neighbours' of their (newest) tick, and our own of the
        // same tick where we still have it, so the readings are simultaneous.
        self.pts.clear();
        self.keep.clear();
        self.ticks.clear();
        self.ids.clear();
        self.headings.clear();
        self.dedup.clear();
        let newest = neighbours
            .iter()
            .filter(|nb| nb.tick <= sense.tick)
            .map(|nb| nb.tick)
            .max()
            .unwrap_or(sense.tick);
        let own = self
            .history
            .at(newest)
            .unwrap_or([0.0, pos[0], pos[1], j, sense.pose[2]]);
        self.pts.push([own[1], own[2], own[3]]);
        self.keep.push(true);
        self.ticks.push(sense.tick);
        self.ids.push(u32::MAX);
        self.headings.push(own[4]);
        for nb in neighbours {
            let ok = nb.light.is_finite() && nb.pose[0].is_finite() && nb.pose[1].is_finite();
            let fresh = sense.tick.saturating_sub(nb.tick) <= SILENT_AFTER_TICKS;
            if ok && fresh && self.pts.len() < self.pts.capacity() && self.dedup.first(nb.id) {
                self.pts.push([nb.pose[0], nb.pose[1], nb.light]);
                self.keep.push(true);
                self.ticks.push(nb.tick);
                self.ids.push(nb.id);
                self.headings.push(nb.pose[2]);
            }
        }
        let in_view = self.pts.len();
        if in_view > 1 {
            let n = (in_view - 1) as f64;
            let (sx, sy) = self.pts[1..]
                .iter()
                .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
            self.last_heard = Some([sx / n, sy / n]);
        }
        // Compared with each other, the readings are corrected for what the running fit knows
        // of each robot's offset and of the heading term, so that what is left is the field —
        // once the fit has readings enough to know more of the offsets than its prior. Far
        // from a faint source the offsets (gain mismatch times the ambient light) are all the
        // plane through uncorrected readings sees, and a team that climbs it together keeps
        // it: it ran away up it (`narrow-gauss-6`, docs/results.md). Until stop 25 the
        // corrections waited for an established peak (standard deviation 2 cm).
        self.corrected.clear();
        self.corrected.extend_from_slice(&self.pts);
        let ids = &self.ids;
        let corrected = self.fit.correct(&mut self.corrected, &self.headings, |k| {
            if k == 0 {
                OWN
            } else {
                ids[k] as usize
            }
        });
        // The correction is dropped for this tick where the robot's own track contradicts the
        // plane through the corrected readings and agrees better with the plane through the raw
        // ones: where the quadratic model cannot hold the field (at a wall, far off), the fit's
        // levels take up field, and subtracting them invents a slope (`hook-lamp-6`,
        // docs/results.md). Uncorrected readings have nothing to drop.
        // The own track is computed at most once a tick: this guard and the ascent ask for it.
        let track_cell = std::cell::OnceCell::new();
        let own = || *track_cell.get_or_init(|| self.history.track(sense.tick));
        let track = corrected.then(own).flatten();
        if let Some(track) = track {
            let corrected = fit_plane(&self.corrected, &self.keep);
            let raw = fit_plane(&self.pts, &self.keep);
            if let (Some(c), Some(r)) = (corrected, raw) {
                if track.contradicts(&c) && track.miss(&r).abs() < track.miss(&c).abs() {
                    self.corrected.copy_from_slice(&self.pts);
                }
            }
        }
        let alpha = (sense.dt_s / MISFIT_TAU_S).clamp(0.0, 1.0);
        if self.f > 0
            && self
                .fit
                .deviations(&self.pts, &self.headings, &mut self.deviations)
        {
            let beta = (sense.dt_s / LEVEL_TAU_S).clamp(0.0, 1.0);
            self.strikes
                .track(&self.ids, &self.deviations, sense.tick, beta);
        }
        let found_out =
            self.strikes
                .trim(&self.corrected, &self.ids, &mut self.keep, self.f, alpha);
        self.plane = fit_plane(&self.corrected, &self.keep);
        // A robot found out by the running fit is forgotten with all it said before.
        if found_out {
            for k in 1..self.pts.len() {
                if !self.keep[k] {
                    self.fit.forget(self.ids[k] as usize);
                }
            }
        }
        // The slope where the robot is: the plane through the readings weighted by their
        // nearness, on the scale of the third-nearest neighbour (a team spread round a peak
        // has no slope as a whole, but each of its robots has one).
        let local = if self.pts.len() > LOCAL_NEIGHBOURS + 1 {
            self.scratch.clear();
            for k in 1..self.pts.len() {
                if self.keep[k] && self.scratch.len() < self.scratch.capacity() {
                    let p = self.pts[k];
                    self.scratch.push((p[0] - pos[0]).hypot(p[1] - pos[1]));
                }
            }
            if self.scratch.len() >= LOCAL_NEIGHBOURS {
                let (_, rho, _) = self
                    .scratch
                    .select_nth_unstable_by(LOCAL_NEIGHBOURS - 1, f64::total_cmp);
                let two_rho2 = 2.0 * (*rho * *rho).max(1e-12);
                let pts = &self.pts;
                fit_plane_weighted(&self.corrected, &self.keep, |k| {
                    let p = pts[k];
                    (-((p[0] - pos[0]).powi(2) + (p[1] - pos[1]).powi(2)) / two_rho2).exp()
                })
            } else {
                self.plane
            }
        } else {
            self.plane
        };

        // The running fit: forget with our travel (by the command, which position noise does
        // not blur), then add what is new.
        let moved = self.last_v.abs() * sense.dt_s;
        // Where the model contradicts this tick's readings, the readings it was fitted to do
        // not describe the field here (a local quadratic of a peak that is not one, fitted
        // far away): forget them as fast as the robot would by driving at full speed.
        self.noise.add(j, sense.dt_s);
        let misfit = self.noise.std().and_then(|sd| {
            self.fit
                .misfit(&self.pts, &self.headings, &self.keep, sd, &mut self.pairs)
        });
        let forget = if misfit.is_some_and(|r| r > MISFIT_RATIO) {
            self.v_max * sense.dt_s
        } else {
            0.0
        };
        self.fit
            .fade((-(moved + forget) / self.fit_memory_m.max(1e-6)).exp());
        self.fit.add(OWN, pos, sense.pose[2], j, 1.0);
        for k in 1..self.pts.len() {
            let id = self.ids[k] as usize;
            let p = self.pts[k];
            if self.keep[k] && self.fresh.pass(id, self.ticks[k]) {
                self.fit.add(id, [p[0], p[1]], self.headings[k], p[2], 1.0);
            }
        }
        // The own estimate: the fit's peak; or, where the fit has none and contradicts this
        // tick's readings, a step up the team's slope from the shared estimate, as far as the
        // formation reaches (a trust region: the model is not to be trusted here, the slope
        // across the team is).
        let own_estimate = self.fit.peak().map(|p| p.at).or_else(|| {
            let x = self.shared.get()?;
            let g = self.plane?.gradient;
            let n = g[0].hypot(g[1]);
            let contradicted = misfit.is_some_and(|r| r > MISFIT_RATIO);
            (contradicted && n > 0.0).then(|| {
                let reach = self
                    .formation
                    .outer_radius(in_view)
                    .max(self.formation.spacing());
                [x[0] + reach * g[0] / n, x[1] + reach * g[1] / n]
            })
        });
        let eta = sense.dt_s / self.estimate_tau_s.max(sense.dt_s);
        // Every robot's fit holds the same readings, so no robot's estimate is worth more than
        // another's: the plain innovation weight.
        let shared = self.shared.update(own_estimate, neighbours, self.f, eta);

        // The nominal velocity: to the robot's slot round the shared estimate (whatever it
        // hears: a robot a wall cuts off from the team still knows where the team is going),
        // else up the gradient, else the ESC baseline; and the push that spreads a crowd.
        let push = self.filter.spread(sense, neighbours);
        let coop = |u: [f64; 2]| deadband([u[0] + push[0], u[1] + push[1]], self.gain * DEADBAND_M);
        // Where a robot that hears no one goes back to: where it last heard the team, while
        // that is more than a spacing away.
        let rejoin = self.last_heard.filter(|c| {
            in_view == 1 && (c[0] - pos[0]).hypot(c[1] - pos[1]) > self.formation.spacing()
        });
        let (mode, u_nom) = match (in_view >= 3, shared, self.plane, rejoin) {
            (_, Some(x), _, _) => {
                let slot = self.formation.slot(pos, neighbours, sense.sensed, x);
                // Straight at the slot, or, where an obstacle is in the way, at the next
                // corner of the way round it, as fast as the whole way's length asks.
                let leg = self.route.leg(pos, slot);
                let pull = leg.velocity(pos, self.gain * leg.length);
                (Mode::Settle, coop(clamp_norm(pull, self.v_max)))
            }
            (true, None, Some(_), _) if local.is_some() => {
                // Along its own track the robot measures the slope itself: where that proves
                // the plane's part along the track wrong in sign, the measured slope replaces
                // it. Readings of a team strung out along a wall fit no plane; the team
                // climbed one that fell along every robot's track (`hook-lamp-6`,
                // docs/results.md).
                let g = local.map_or([0.0; 2], |pl| pl.gradient);
                let g = own().map_or(g, |t| t.hold_to(g));
                let mut up = [self.gain * g[0], self.gain * g[1]];
                // Where the slope leads into an obstacle, the way round it, at the same speed.
                if let Some(leg) = way_round_up(&mut self.route, pos, g) {
                    up = leg.velocity(pos, up[0].hypot(up[1]));
                }
                (Mode::Ascend, coop(clamp_norm(up, self.v_max)))
            }
            (_, None, _, Some(c)) => {
                // Hearing no one and knowing nothing: the team went on without this robot
                // (out of range, behind a wall). Where it was last heard it was nearer to
                // whatever it climbed to; there the robot may hear it again.
                let leg = self.route.leg(pos, c);
                let pull = leg.velocity(pos, self.gain * leg.length);
                (Mode::Rejoin, coop(clamp_norm(pull, self.v_max)))
            }
            _ => {
                if in_view == 1 {
                    // Arrived where the team was last heard, and still alone.
                    self.last_heard = None;
                }
                // Alone, with no estimate: the ESC baseline, unless the slope of the robot's
                // own running fit (its readings along its own path) leads into an obstacle;
                // then, as an ascending team does, the way round it.
                let u = self.filter.to_u(sense.pose, esc.v, esc.omega);
                match lone_climb_round(&mut self.route, &self.fit, pos, u, self.gain) {
                    Some(v) => (Mode::Ascend, coop(clamp_norm(v, self.v_max))),
                    None => (Mode::Esc, [u[0] + push[0], u[1] + push[1]]),
                }
            }
        };
        self.mode = mode;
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

    fn grid(f: impl Fn(f64, f64) -> f64) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        for (x, y) in [
            (0.3, -0.2),
            (1.1, 0.4),
            (0.6, 1.0),
            (-0.5, 0.7),
            (-0.2, -0.9),
            (0.9, -0.6),
        ] {
            v.push([x, y, f(x, y)]);
        }
        v
    }

    #[test]
    fn small_systems_solve_exactly_and_singular_ones_are_refused() {
        let x = solve(
            [[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]],
            [3.0, 5.0, 5.0],
        )
        .unwrap();
        for (a, b) in x.iter().zip([1.0, 1.0, 1.0]) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 2.0]).is_none());
        assert!(solve([[0.0, 0.0], [0.0, 0.0]], [1.0, 2.0]).is_none());
        assert!((min_eigen_2x2(2.0, 0.0, 1.0) - 1.0).abs() < 1e-12);
        assert!(min_eigen_2x2(1.0, 1.0, 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_cholesky_factor_solves_gives_variances_and_stops_where_its_leading_block_does() {
        // A symmetric positive definite 4×4 matrix.
        let a = [
            [4.0, 1.0, 0.5, 0.2],
            [1.0, 3.0, 0.3, 0.1],
            [0.5, 0.3, 2.0, 0.4],
            [0.2, 0.1, 0.4, 1.5],
        ];
        let b = [1.0, -2.0, 0.5, 3.0];
        let c = Chol::factor(&a);
        assert_eq!(c.rank(), 4);
        let x = c.backward(c.forward(b, 4), 4);
        let x_lu = solve(a, b).unwrap();
        for (p, q) in x.iter().zip(x_lu) {
            assert!((p - q).abs() < 1e-12, "{x:?} against {x_lu:?}");
        }
        // jᵀ A⁻¹ j, and that of the leading 2×2 block alone.
        let j = [0.3, -1.0, 2.0, 0.5];
        let v = solve(a, j).unwrap();
        let q: f64 = (0..4).map(|i| j[i] * v[i]).sum();
        assert!((c.quadratic_form(j, 4).unwrap() - q).abs() < 1e-12);
        let v2 = solve([[4.0, 1.0], [1.0, 3.0]], [0.3, -1.0]).unwrap();
        let q2 = 0.3 * v2[0] - v2[1];
        assert!((c.quadratic_form(j, 2).unwrap() - q2).abs() < 1e-12);
        // A matrix whose third row repeats the first: its leading 2×2 block is all there is.
        let s = [
            [4.0, 1.0, 4.0, 0.2],
            [1.0, 3.0, 1.0, 0.1],
            [4.0, 1.0, 4.0, 0.4],
            [0.2, 0.1, 0.4, 1.5],
        ];
        let lead = Chol::factor(&s);
        assert_eq!(lead.rank(), 2);
        assert!(lead.quadratic_form(j, 4).is_none());
        assert!(lead.quadratic_form(j, 3).is_none());
        assert!((lead.quadratic_form(j, 2).unwrap() - q2).abs() < 1e-12);
        // Not positive definite.
        assert_eq!(Chol::factor(&[[1.0, 2.0], [2.0, 1.0]]).rank(), 1);
    }

    #[test]
    fn the_least_squares_gradient_of_an_exact_plane_is_its_slope() {
        let pts = grid(|x, y| 3.0 + 0.5 * x - 2.0 * y);
        for n in 3..=pts.len() {
            let keep = vec![true; n];
            let pl = fit_plane(&pts[..n], &keep).unwrap();
            assert!(
                (pl.gradient[0] - 0.5).abs() < 1e-12 && (pl.gradient[1] + 2.0).abs() < 1e-12,
                "{pl:?}"
            );
        }
    }

    #[test]
    fn collinear_or_too_few_readings_give_no_plane() {
        let line: Vec<[f64; 3]> = (0..5).map(|i| [i as f64, 2.0 * i as f64, 1.0]).collect();
        assert!(fit_plane(&line, &[true; 5]).is_none());
        let pts = grid(|x, _| x);
        assert!(fit_plane(&pts[..2], &[true; 2]).is_none());
        assert!(fit_plane(&pts[..3], &[true, false, true]).is_none());
    }

    #[test]
    fn a_quadratic_fit_finds_the_peak_of_an_exact_quadratic() {
        let f = |x: f64, y: f64| 10.0 - (x - 0.4).powi(2) - (y + 0.3).powi(2);
        let pts = grid(f);
        let q = fit_quad_points(&pts, &[true; 6]).unwrap();
        assert!((q.h[0] + 1.0).abs() < 1e-9 && (q.h[2] + 1.0).abs() < 1e-9);
        let g = q.gradient([0.4, -0.3]);
        assert!(g[0].abs() < 1e-9 && g[1].abs() < 1e-9);
        // The running fit, from readings along a curved path.
        let mut fit = QuadFit::default();
        for k in 0..200 {
            let t = k as f64 * 0.05;
            let p = [1.5 * t.cos() + 0.1 * t, 1.2 * t.sin()];
            fit.fade(0.99);
            fit.add(0, p, 0.0, f(p[0], p[1]), 1.0);
        }
        let peak = fit.peak().unwrap();
        assert!(
            (peak.at[0] - 0.4).abs() < 1e-6 && (peak.at[1] + 0.3).abs() < 1e-6,
            "{peak:?}"
        );
        assert!(peak.std_m < 1e-3);
    }

    #[test]
    fn an_elongated_peak_seen_along_one_axis_is_no_peak_of_any_shape() {
        // tilted-5's field (curvature 3:1), read along a path that swings mostly in y, 1.6 m
        // east of the peak at (−1, 1.1), with a little noise.
        let f = |x: f64, y: f64| 10.0 - 0.5 * (x + 1.0).powi(2) - 1.5 * (y - 1.1).powi(2);
        let mut fit = QuadFit::default();
        for k in 0..300 {
            let t = k as f64 * 0.05;
            let p = [0.6 + 0.08 * (2.3 * t).sin(), 1.1 + 0.5 * t.sin()];
            let noise = 0.02 * (k as f64 * 12.9898).sin();
            fit.add(0, p, 0.0, f(p[0], p[1]) + noise, 1.0);
        }
        // The F test keeps the isotropic model, whose peak is sure of itself and 1 m off in x.
        assert!(!fit.anisotropic());
        let iso = fit.peak().expect("the isotropic model has a peak");
        assert!(iso.std_m < 0.01 && iso.at[0] > -0.2, "{iso:?}");
        assert!(fit.peak_of_any_shape().is_none());
        // Nor can this path tell an isotropic field from an elongated one, so there too it
        // gives no peak of any shape; a path that swings in both axes gives one, on either.
        let swing = |k: usize, wide: f64| {
            let t = k as f64 * 0.05;
            [0.6 + wide * (2.3 * t).sin(), 1.1 + 0.5 * t.sin()]
        };
        for (q_x, wide, peak) in [(1.5, 0.08, false), (1.5, 0.5, true), (0.5, 0.5, true)] {
            let g = |x: f64, y: f64| 10.0 - q_x * (x + 1.0).powi(2) - 1.5 * (y - 1.1).powi(2);
            let mut fit = QuadFit::default();
            for k in 0..300 {
                let p = swing(k, wide);
                let noise = 0.02 * (k as f64 * 12.9898).sin();
                fit.add(0, p, 0.0, g(p[0], p[1]) + noise, 1.0);
            }
            let found = fit.peak_of_any_shape();
            assert_eq!(found.is_some(), peak, "q_x {q_x}, swing {wide}: {found:?}");
            if let Some(p) = found {
                assert!(
                    (p.at[0] + 1.0).hypot(p.at[1] - 1.1) < 0.05,
                    "q_x {q_x}, swing {wide}: {p:?}"
                );
            }
        }
    }

    #[test]
    fn a_straight_path_does_not_determine_a_peak() {
        let mut fit = QuadFit::default();
        for k in 0..100 {
            let p = [k as f64 * 0.01, 0.5];
            fit.add(0, p, 0.0, 10.0 - p[0] * p[0] - p[1] * p[1], 1.0);
        }
        assert!(fit.peak().is_none());
    }

    #[test]
    fn the_trimmed_fit_rejects_an_outlier() {
        // Seven readings of a quadratic, one of them a lie.
        let f = |x: f64, y: f64| 10.0 - x * x - y * y;
        let mut pts = grid(f);
        pts.push([-1.0, -0.3, f(-1.0, -0.3)]);
        pts[3][2] = 10.0;
        let mut keep = vec![true; pts.len()];
        trim(&pts, &mut keep, 1, 0, &mut [0.0; 16]);
        assert_eq!(keep.iter().filter(|k| !**k).count(), 1);
        assert!(!keep[3], "{keep:?}");
        let q = fit_quad_points(&pts, &keep).unwrap();
        assert!(q.gradient([0.0, 0.0])[0].abs() < 1e-9);
        // A plane with four readings: the outlier has the largest residual here too.
        let g = |x: f64, y: f64| 1.0 + x + y;
        let mut pts: Vec<[f64; 3]> = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)]
            .iter()
            .map(|&(x, y)| [x, y, g(x, y)])
            .collect();
        pts[4][2] += 3.0;
        let mut keep = vec![true; 5];
        trim(&pts, &mut keep, 1, 0, &mut [0.0; 16]);
        assert!(!keep[4], "{keep:?}");
        let pl = fit_plane(&pts, &keep).unwrap();
        assert!((pl.gradient[0] - 1.0).abs() < 1e-12 && (pl.gradient[1] - 1.0).abs() < 1e-12);
        // With fewer than 3 + F readings nothing is dropped.
        let mut keep = vec![true; 4];
        trim(&pts[..4], &mut keep, 2, 0, &mut [0.0; 16]);
        assert!(keep.iter().all(|k| *k));
    }

    #[test]
    fn the_own_reading_is_never_trimmed() {
        let f = |x: f64, y: f64| 10.0 - x * x - y * y;
        let mut pts = grid(f);
        pts[0][2] += 5.0;
        let mut keep = vec![true; pts.len()];
        trim(&pts, &mut keep, 1, 0, &mut [0.0; 16]);
        assert!(keep[0]);
    }

    #[test]
    fn recentring_the_fit_changes_nothing() {
        let f = |x: f64, y: f64| 7.0 - 0.5 * (x - 3.0).powi(2) - 0.5 * (y - 1.0).powi(2);
        let mut fit = QuadFit::default();
        for k in 0..400 {
            let t = k as f64 * 0.02;
            let p = [4.0 * t.cos() + t, 2.0 * t.sin()];
            fit.add(0, p, 0.0, f(p[0], p[1]), 1.0);
        }
        assert_peak_at(&fit, [3.0, 1.0]);
    }

    /// The fit has a peak, within 1 µm of `at`.
    fn assert_peak_at(fit: &QuadFit, at: [f64; 2]) {
        let peak = fit.peak().unwrap();
        assert!(
            (peak.at[0] - at[0]).abs() < 1e-6 && (peak.at[1] - at[1]).abs() < 1e-6,
            "{peak:?}"
        );
    }

    #[test]
    fn the_fit_origin_follows_the_robots_own_readings() {
        // A robot near the peak, its neighbours' readings 10 m away on either side: the origin
        // stays with the robot, and the fit is the exact quadratic's.
        let f = |x: f64, y: f64| 7.0 - 0.5 * (x - 0.3).powi(2) - 0.5 * (y - 0.1).powi(2);
        let mut fit = QuadFit::default();
        for k in 0..400 {
            let t = k as f64 * 0.02;
            let p = [0.8 * t.cos(), 0.6 * t.sin()];
            fit.add(OWN, p, t, f(p[0], p[1]), 1.0);
            let side = if k % 2 == 0 { 10.0 } else { -10.0 };
            let q = [side + 0.5 * t.sin(), 0.5 * t.cos()];
            fit.add(k % 5, q, -t, f(q[0], q[1]), 1.0);
        }
        let o = fit.origin.unwrap();
        let last = [0.8 * 7.98f64.cos(), 0.6 * 7.98f64.sin()];
        assert!(
            (o[0] - last[0]).hypot(o[1] - last[1]) <= RECENTRE_M,
            "origin {o:?}, robot at {last:?}"
        );
        assert_peak_at(&fit, [0.3, 0.1]);
    }

    #[test]
    fn lu_and_the_column_maximum_give_the_one_shot_elimination_bit_for_bit() {
        // The elimination `solve` did before `Lu` kept it, and its scale.
        fn reference<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
            let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            if !(scale > 0.0 && scale.is_finite()) {
                return None;
            }
            for k in 0..N {
                let p = (k..N).max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))?;
                if a[p][k].abs() <= 1e-13 * scale {
                    return None;
                }
                a.swap(k, p);
                b.swap(k, p);
                for i in k + 1..N {
                    let m = a[i][k] / a[k][k];
                    for j in k..N {
                        a[i][j] -= m * a[k][j];
                    }
                    b[i] -= m * b[k];
                }
            }
            let mut x = [0.0; N];
            for k in (0..N).rev() {
                let s: f64 = (k + 1..N).map(|j| a[k][j] * x[j]).sum();
                x[k] = (b[k] - s) / a[k][k];
            }
            x.iter().all(|v| v.is_finite()).then_some(x)
        }
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..500 {
            let mut a = [[0.0; 4]; 4];
            a.iter_mut()
                .flatten()
                .for_each(|v| *v = next() * 10f64.powf(3.0 * next()));
            let lu = Lu::factor(a);
            for _ in 0..4 {
                let b = [next(), next(), next(), next()];
                let want = reference(a, b);
                let got = lu.as_ref().and_then(|lu| lu.solve(b));
                assert_eq!(
                    want.map(|x| x.map(f64::to_bits)),
                    got.map(|x| x.map(f64::to_bits))
                );
            }
            let mut m = [[0.0; NF]; NF];
            m.iter_mut()
                .flatten()
                .for_each(|v| *v = next() * 10f64.powf(3.0 * next()));
            m[3][5] = f64::NAN;
            let fold = m.iter().flatten().fold(0.0f64, |x, v| x.max(v.abs()));
            assert_eq!(max_abs(&m).to_bits(), fold.to_bits());
        }
    }

    #[test]
    fn the_running_fit_sees_through_per_robot_offsets_and_the_heading_term() {
        // Three robots with sensor offsets of ±5 cm of light and a heading term as large,
        // each on its own curved path: exact readings otherwise.
        let f = |p: [f64; 2]| 10.0 - (p[0] - 0.3).powi(2) - (p[1] + 0.2).powi(2);
        let offsets = [0.05, -0.04, 0.0];
        let kappa = [0.03, -0.02];
        let mut fit = QuadFit::default();
        for k in 0..300 {
            let t = k as f64 * 0.02;
            for (i, off) in offsets.iter().enumerate() {
                let a = t + i as f64 * 2.1;
                let p = [1.2 * a.cos() * (1.0 - 0.1 * t), 0.9 * a.sin()];
                // Turning on the way, as a robot does, not only along its path.
                let heading = 3.7 * t + i as f64;
                let z = f(p) + off + kappa[0] * heading.cos() + kappa[1] * heading.sin();
                fit.add(i, p, heading, z, 1.0);
            }
        }
        let peak = fit.peak().unwrap();
        assert!(
            (peak.at[0] - 0.3).abs() < 1e-3 && (peak.at[1] + 0.2).abs() < 1e-3,
            "{peak:?}"
        );
        let k = fit.heading_term().unwrap();
        assert!(
            (k[0] - kappa[0]).abs() < 1e-3 && (k[1] - kappa[1]).abs() < 1e-3,
            "{k:?}"
        );
        // What the fit says a reading holds besides the field.
        let theta = fit.solution().unwrap();
        let b0 = fit.bias(&theta, 0, 0.0);
        let b1 = fit.bias(&theta, 1, 0.0);
        assert!(((b0 - b1) - 0.09).abs() < 1e-2, "{b0} {b1}");
    }

    #[test]
    fn formation_slots_are_distinct_spaced_and_agreed() {
        for n in [1usize, 2, 3, 5, 7, 12] {
            let x = [0.4, -0.3];
            let spacing = 0.17;
            // Robots scattered round the estimate.
            let pos: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let a = 2.4 * i as f64;
                    let r = 0.3 + 0.8 * ((i * 7) % 5) as f64 / 5.0;
                    [x[0] + r * a.cos(), x[1] + r * a.sin()]
                })
                .collect();
            let beacon = |j: usize| nb(j as u32, 0, pos[j], 0.0);
            // Every robot heard; or a ring: the two ring neighbours heard, the rest sensed
            // (their links down, their poses from onboard sensing).
            for ring in [false, true] {
                let mut slots = Vec::new();
                for i in 0..n {
                    let heard =
                        |j: usize| j != i && (!ring || (j + 1) % n == i || (i + 1) % n == j);
                    let others: Vec<Neighbour> = (0..n).filter(|&j| heard(j)).map(beacon).collect();
                    let sensed: Vec<[f64; 3]> = (0..n)
                        .filter(|&j| j != i && !heard(j))
                        .map(|j| [pos[j][0], pos[j][1], 0.0])
                        .collect();
                    slots.push(Formation::new(spacing).slot(pos[i], &others, &sensed, x));
                }
                let outer = formation_radius(n, spacing);
                for (i, a) in slots.iter().enumerate() {
                    assert!(
                        (a[0] - x[0]).hypot(a[1] - x[1]) <= outer + 1e-9,
                        "n {n}, ring {ring}: {a:?}"
                    );
                    for b in &slots[..i] {
                        let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                        assert!(
                            d >= spacing - 1e-9,
                            "n {n}, ring {ring}: slots {a:?} and {b:?} are {d} apart"
                        );
                    }
                }
            }
        }
        assert!((formation_radius(3, 1.0) - 1.0 / 3f64.sqrt()).abs() < 1e-12);
        assert!((formation_radius(7, 1.0) - 1.0).abs() < 1e-12);
        assert_eq!(formation_radius(1, 1.0), 0.0);
        let mut f = Formation::new(0.2);
        for n in [3, 7, 12, 3, 64] {
            assert_eq!(f.outer_radius(n), formation_radius(n, 0.2), "{n}");
        }
    }

    /// A leading formation turns every slot off the centre by the lead round the estimate,
    /// and leaves the centre slot and the slots' distances alone.
    #[test]
    fn a_leading_formation_turns_its_slots_round_the_estimate() {
        let x = [0.4, -0.3];
        let spacing = 0.17;
        let n = 7;
        let pos: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let a = 2.4 * i as f64;
                let r = 0.05 + 0.3 * i as f64 / n as f64;
                [x[0] + r * a.cos(), x[1] + r * a.sin()]
            })
            .collect();
        let beacon = |j: usize| nb(j as u32, 0, pos[j], 0.0);
        let lead = 0.06;
        for i in 0..n {
            let others: Vec<Neighbour> = (0..n).filter(|&j| j != i).map(beacon).collect();
            let still = Formation::new(spacing).slot(pos[i], &others, &[], x);
            let led = Formation::new(spacing)
                .leading(lead)
                .slot(pos[i], &others, &[], x);
            let (r0, r1) = (
                (still[0] - x[0]).hypot(still[1] - x[1]),
                (led[0] - x[0]).hypot(led[1] - x[1]),
            );
            assert!((r0 - r1).abs() < 1e-12, "robot {i}: {r0} against {r1}");
            if r0 < 1e-12 {
                assert_eq!(led, x, "the centre slot stays");
                continue;
            }
            let turned =
                (led[1] - x[1]).atan2(led[0] - x[0]) - (still[1] - x[1]).atan2(still[0] - x[0]);
            let turned = turned.sin().atan2(turned.cos());
            assert!((turned - lead).abs() < 1e-9, "robot {i}: turned {turned}");
        }
    }

    #[test]
    fn a_neighbour_whose_readings_keep_misfitting_stays_trimmed() {
        let f = |x: f64, y: f64| 10.0 - x * x - y * y;
        let mut strikes = Strikes::default();
        let ids = [u32::MAX, 1, 2, 3, 4, 5, 6];
        let mut keep = [true; 7];
        let mut dropped = Vec::new();
        for k in 0..400 {
            let t = k as f64 * 0.01;
            // Seven robots closing in; robot 6 always reports the peak value.
            let pts: Vec<[f64; 3]> = (0..7)
                .map(|i| {
                    let a = i as f64 * 0.9 + 0.3;
                    let r = 1.5 * (-t).exp() + 0.15 + 0.04 * i as f64;
                    let (x, y) = (r * a.cos(), r * a.sin());
                    let noise = 0.02 * ipc_types::rng::normal(1, 77, i as u64, k, 0);
                    [x, y, if i == 6 { 10.0 } else { f(x, y) + noise }]
                })
                .collect();
            strikes.trim(&pts, &ids, &mut keep, 1, 0.01 / MISFIT_TAU_S);
            assert!(keep[0]);
            dropped.push((1..7).find(|&i| !keep[i]).unwrap());
        }
        // Once near the peak the lie fits as well as the truth; it stays out all the same.
        assert!(dropped[20..].iter().all(|&i| i == 6), "{dropped:?}");
        // With F = 0 nothing is trimmed.
        let pts = vec![[0.0, 0.0, 1.0]; 7];
        strikes.trim(&pts, &ids, &mut keep, 0, 0.1);
        assert!(keep.iter().all(|k| *k));
    }

    #[test]
    fn with_three_plus_f_readings_the_running_fit_tells_the_liar() {
        // Four robots closing in on a peak, robot 2 always reporting the peak value: one tick's
        // four readings cannot tell it (against a plane, every standardised residual of four
        // readings is the same), what each reading holds beyond the running fit over time can.
        let f = |x: f64, y: f64| 10.0 - x * x - y * y;
        let ids = [u32::MAX, 1, 2, 3];
        for liar in [Some(2usize), None] {
            let mut strikes = Strikes::default();
            let mut keep = [true; 4];
            let mut kept_all = 0;
            for k in 0..1500 {
                let t = k as f64 * 0.01;
                let mut pts = [[0.0; 3]; 4];
                let mut dev = [0.0; 4];
                for (i, p) in pts.iter_mut().enumerate() {
                    let a = i as f64 * 1.6 + 0.3;
                    let r = 1.5 * (-t / 3.0).exp() + 0.15 + 0.04 * i as f64;
                    let (x, y) = (r * a.cos(), r * a.sin());
                    let noise = 0.02 * ipc_types::rng::normal(1, 77, i as u64, k, 0);
                    let z = if liar == Some(i) {
                        10.0
                    } else {
                        f(x, y) + noise
                    };
                    *p = [x, y, z];
                    // The fit knows the field (and a level of 0.5 for every robot).
                    dev[i] = z - f(x, y) + 0.5;
                }
                strikes.track(&ids, &dev, k, 0.01 / LEVEL_TAU_S);
                strikes.trim(&pts, &ids, &mut keep, 1, 0.01 / MISFIT_TAU_S);
                assert!(keep[0]);
                kept_all += keep.iter().all(|k| *k) as usize;
                if k >= 300 {
                    match liar {
                        Some(l) => assert!(!keep[l] && keep.iter().filter(|k| !**k).count() == 1),
                        None => assert!(keep.iter().all(|k| *k), "tick {k}: {keep:?}"),
                    }
                }
            }
            if liar.is_none() {
                assert_eq!(kept_all, 1500);
            }
            // Without a fit to compare with, nothing can be told and nothing is dropped.
            let mut untracked = Strikes::default();
            let pts = [
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 2.0],
                [0.0, 1.0, 3.0],
                [1.0, 1.0, 9.0],
            ];
            untracked.trim(&pts, &ids, &mut keep, 1, 1.0);
            assert!(keep.iter().all(|k| *k));
        }
    }

    fn params(robots: u32) -> Params {
        Params {
            id: 0,
            robots,
            seed: 2,
            radius_m: 0.05,
            v_max: 2.0,
            omega_max: 6.0,
            init_speed: 0.4,
            obstacles: Vec::new(),
            cfg: ipc_types::scenario::ControllerCfg {
                kind: ipc_types::scenario::ControllerKind::Gradient,
                ..Default::default()
            }
            .resolved(),
            topology: ipc_types::scenario::Topology::All,
        }
    }

    fn nb(id: u32, tick: u64, p: [f64; 2], light: f64) -> Neighbour {
        Neighbour {
            id,
            tick,
            pose: [p[0], p[1], 0.0],
            velocity: [0.0; 2],
            light,
            estimate: None,
        }
    }

    /// A tick's sense of a robot at `own`, heading +x, reading `light`, 10 ms a tick.
    fn sense_at(tick: u64, own: [f64; 2], light: f64) -> Sense<'static> {
        Sense {
            tick,
            dt_s: 0.01,
            light_main: light,
            light_ref: 0.0,
            pose: [own[0], own[1], 0.0],
            dead: &[],
            sensed: &[],
        }
    }

    #[test]
    fn gradient_falls_back_to_esc_with_fewer_than_three_robots_and_climbs_with_three() {
        use crate::controller::FixedClock;
        let f = |p: [f64; 2]| 10.0 - p[0] * p[0] - p[1] * p[1];
        let mut g = Gradient::new(&params(3));
        let own = [1.0, 0.5];
        let sense = |tick| sense_at(tick, own, f(own));
        let one = [nb(1, 0, [1.3, 0.2], f([1.3, 0.2]))];
        g.step(&sense(1), &one, &FixedClock(0.01));
        assert_eq!(g.mode(), Mode::Esc);
        let two = [one[0], nb(2, 1, [0.8, 0.9], f([0.8, 0.9]))];
        let out = g.step(&sense(2), &two, &FixedClock(0.02));
        assert_eq!(g.mode(), Mode::Ascend);
        // The plane through three readings of the quadratic points uphill, towards the source.
        let gr = g.plane().unwrap().gradient;
        assert!(gr[0] < 0.0 && gr[1] < 0.0, "{gr:?}");
        // Facing +x with the source behind it, it backs up rather than driving away.
        assert!(out.v <= 0.0, "{out:?}");
        // Collinear readings give no plane: ESC again.
        let line = [
            nb(1, 2, [1.5, 0.75], f([1.5, 0.75])),
            nb(2, 2, [2.0, 1.0], f([2.0, 1.0])),
        ];
        g.step(&sense(3), &line, &FixedClock(0.03));
        assert_eq!(g.mode(), Mode::Esc);
    }

    #[test]
    fn a_robot_that_lost_its_team_goes_back_to_where_it_last_heard_it_then_seeks_alone() {
        use crate::controller::FixedClock;
        let flat = 1.0;
        let mut g = Gradient::new(&params(3));
        let own = [0.0, 0.0];
        let two = [nb(1, 0, [0.8, 0.3], flat), nb(2, 0, [1.2, 0.7], flat)];
        g.step(&sense_at(0, own, flat), &two, &FixedClock(0.0));
        assert_ne!(g.mode(), Mode::Rejoin);
        // No one heard any more, no estimate: back to the neighbours' centre (1.0, 0.5),
        // ahead of a robot facing +x.
        let out = g.step(&sense_at(1, own, flat), &[], &FixedClock(0.01));
        assert_eq!(g.mode(), Mode::Rejoin);
        assert!(out.v > 0.0, "{out:?}");
        // Arrived (within a crowd spacing) and still alone: the ESC baseline, for good.
        g.step(&sense_at(2, [0.95, 0.5], flat), &[], &FixedClock(0.02));
        assert_eq!(g.mode(), Mode::Esc);
        g.step(&sense_at(3, own, flat), &[], &FixedClock(0.03));
        assert_eq!(g.mode(), Mode::Esc);
    }

    #[test]
    fn a_team_in_a_flat_field_sees_through_its_sensors_offsets_once_its_fit_is_settled() {
        use crate::controller::FixedClock;
        // Five robots in a fixed formation drive east together over a flat field; their
        // sensors' fixed offsets tilt the plane through one tick's readings by 0.1 per metre
        // eastwards. Each robot's readings along its own path are flat, so the settled
        // running fit puts the tilt in the levels, and the corrected plane loses it.
        use crate::controller::offset_team::{reading as z, FORMATION};
        let formation = &FORMATION[..5];
        let mut g = Gradient::new(&params(5));
        let mut slopes = Vec::new();
        for tick in 0..300u64 {
            let dx = 0.005 * tick as f64;
            let at = |k: usize| [formation[k][0] + dx, formation[k][1]];
            let nbs: Vec<Neighbour> = (1..5).map(|k| nb(k as u32, tick, at(k), z(k))).collect();
            g.step(
                &sense_at(tick, at(0), z(0)),
                &nbs,
                &FixedClock(tick as f64 * 0.01),
            );
            slopes.push(g.plane().map(|p| p.gradient[0].hypot(p.gradient[1])));
        }
        let first = slopes[0].unwrap();
        let last = slopes[299].unwrap();
        assert!((first - 0.1).abs() < 1e-9, "{first}");
        assert!(last < 0.02, "{last}");
    }

    #[test]
    fn a_robot_alone_goes_round_the_wall_its_own_slope_leads_into() {
        use crate::controller::lone_wall::{field, figure, wall};
        use crate::controller::FixedClock;
        use ipc_types::scenario::Obstacle;
        // The source is west, behind a wall 1.2 m long; the robot is alone (no neighbours, no
        // estimate) east of the wall's middle, and its own readings along a small figure
        // determine the slope.
        let run = |obstacles: Vec<Obstacle>| {
            let mut p = params(3);
            p.obstacles = obstacles;
            let mut g = Gradient::new(&p);
            let mut modes = Vec::new();
            for tick in 0..200u64 {
                let pose = figure(tick);
                let own = [pose[0], pose[1]];
                let sense = sense_at(tick, own, field(own));
                g.step(&sense, &[], &FixedClock(tick as f64 * 0.01));
                modes.push(g.mode());
            }
            (g, modes)
        };
        let (g, modes) = run(vec![wall()]);
        // Its own fit points west, through the wall.
        let slope = g.fit().model().unwrap().gradient([0.0, 0.0]);
        assert!(
            slope[0] < 0.0 && slope[1].abs() < -0.2 * slope[0],
            "{slope:?}"
        );
        // So it heads round the wall once its fit holds enough readings, before the fit finds
        // the peak (then it settles there, by the way round too), and never falls back to ESC.
        let first = modes
            .iter()
            .position(|m| *m == Mode::Ascend)
            .expect("goes round");
        assert!(modes[..first].iter().all(|m| *m == Mode::Esc), "{modes:?}");
        assert!(modes[first..].iter().all(|m| *m != Mode::Esc), "{modes:?}");
        // With nothing in the way the same readings leave it to the ESC baseline until then.
        let (_, open) = run(Vec::new());
        assert!(open.iter().all(|m| *m != Mode::Ascend), "{open:?}");
        assert_eq!(open[first], Mode::Esc);
    }
}

#[cfg(test)]
mod track_tests {
    use super::*;

    /// A straight track of `HISTORY` ticks ending at `tick`, the readings `f(x, y)` plus `level`
    /// and ±0.01 of noise, the ticks stored where the controller stores them.
    fn history(tick: u64, f: impl Fn(f64, f64) -> f64, level: f64) -> [[f64; 5]; HISTORY] {
        let mut h = [[f64::NAN; 5]; HISTORY];
        for k in 0..HISTORY as u64 {
            let t = tick - k;
            let (x, y) = (0.3 - 0.02 * k as f64, -0.5 + 0.01 * k as f64);
            let noise = if k % 2 == 0 { 0.01 } else { -0.01 };
            h[(t % HISTORY as u64) as usize] = [t as f64, x, y, f(x, y) + level + noise, 0.3];
        }
        h
    }

    fn plane(g: [f64; 2]) -> Plane {
        fit_plane(&grid_plane(|x, y| 1.0 + g[0] * x + g[1] * y), &[true; 4]).unwrap()
    }

    fn grid_plane(f: impl Fn(f64, f64) -> f64) -> Vec<[f64; 3]> {
        [(0.0, 0.0), (1.0, 0.2), (0.1, 1.0), (0.8, 0.9)]
            .iter()
            .map(|&(x, y)| [x, y, f(x, y)])
            .collect()
    }

    #[test]
    fn the_own_track_measures_the_field_along_it_without_the_robots_level() {
        let field = |x: f64, y: f64| 0.8 * x - 0.4 * y;
        let flat = own_track(&history(40, field, 0.0), 40).unwrap();
        let lifted = own_track(&history(40, field, 5.0), 40).unwrap();
        // The track runs from (0.0, -0.35) to (0.3, -0.5), direction (2, -1) / √5.
        let (dx, dy) = (2.0 / 5f64.sqrt(), -1.0 / 5f64.sqrt());
        assert!((flat.dir[0] - dx).abs() < 1e-9 && (flat.dir[1] - dy).abs() < 1e-9);
        let along = 0.8 * dx - 0.4 * dy;
        assert!(
            (flat.slope - along).abs() < 3.0 * flat.se,
            "{flat:?} against {along}"
        );
        assert!(
            (lifted.slope - flat.slope).abs() < 1e-9,
            "the level is in the slope"
        );
        assert!(flat.se > 0.0 && flat.se < 0.2, "{flat:?}");
        assert!(!flat.contradicts(&plane([0.8, -0.4])));
        assert!(flat.contradicts(&plane([-0.8, 0.4])));
        assert!(flat.miss(&plane([0.0, 0.0])).abs() < flat.miss(&plane([-0.8, 0.4])).abs());
    }

    #[test]
    fn a_gradient_the_own_track_contradicts_takes_the_tracks_slope_along_it() {
        let field = |x: f64, y: f64| 0.8 * x - 0.4 * y;
        let track = own_track(&history(40, field, 0.0), 40).unwrap();
        // Near the truth: kept as it is.
        assert_eq!(track.hold_to([0.8, -0.4]), [0.8, -0.4]);
        // Pointing back along the track: its part along the track becomes the measured slope,
        // and the part across it stays.
        let wrong = [-0.8, 0.4];
        let held = track.hold_to(wrong);
        let along = held[0] * track.dir[0] + held[1] * track.dir[1];
        assert!((along - track.slope).abs() < 1e-12, "{held:?}");
        let across = |g: [f64; 2]| -g[0] * track.dir[1] + g[1] * track.dir[0];
        assert!((across(held) - across(wrong)).abs() < 1e-12, "{held:?}");
        assert!(along > 0.0, "uphill along the track: {held:?}");
        // Steeper than the track, but uphill along it as well: kept.
        assert_eq!(track.hold_to([2.0, -1.0]), [2.0, -1.0]);
        // A track that finds no slope beyond its error overrules nothing.
        let flat = own_track(&history(40, |_, _| 0.0, 0.0), 40).unwrap();
        assert!(flat.slope.abs() < TRACK_Z * flat.se, "{flat:?}");
        assert_eq!(flat.hold_to(wrong), wrong);
    }

    #[test]
    fn the_own_track_needs_a_whole_recent_history_and_a_track_to_speak_of() {
        let field = |x: f64, _: f64| x;
        let mut h = history(40, field, 0.0);
        assert!(own_track(&h, 41).is_none(), "the newest tick is missing");
        h[3][3] = f64::NAN;
        assert!(own_track(&h, 40).is_none(), "a reading is missing");
        let mut still = [[0.0; 5]; HISTORY];
        for (k, e) in still.iter_mut().enumerate() {
            *e = [k as f64, 1.0, 1.0 + 0.001 * k as f64, 2.0, 0.0];
        }
        assert!(
            own_track(&still, HISTORY as u64 - 1).is_none(),
            "1.5 cm of track"
        );
        still[HISTORY - 1][2] = 1.05;
        assert!(
            own_track(&still, HISTORY as u64 - 1).is_some(),
            "5 cm of track"
        );
        assert!(
            own_track(&still, 3).is_none(),
            "before the history is whole"
        );
    }
}
