//! W-MSR, the weighted mean-subsequence-reduced consensus update (LeBlanc, Zhang,
//! Koutsoukos, Sundaram, "Resilient asymptotic consensus in robust networks", IEEE JSAC
//! 2013), and the shared source estimate nm-ssc and gradient agree on with it.
//!
//! Per coordinate, a robot sorts the values its neighbours report, drops the F largest of
//! those above its own value and the F smallest of those below it (fewer if fewer lie on that
//! side), and averages what is left together with its own value. A neighbour that reports an
//! extreme value is thereby ignored without anyone learning who it is; with at most F liars
//! in every neighbourhood of an (2F+1)-robust graph (all-to-all with at least 3F + 1 robots
//! is one) the honest values stay inside the range of the honest values and agree.

use ipc_types::MAX_ROBOTS;

use super::Neighbour;

/// One W-MSR step on one coordinate: `own` and the neighbours' `values` (sorted in place,
/// non-finite ones ignored), with at most `f` dropped on either side.
pub fn wmsr(own: f64, values: &mut [f64], f: usize) -> f64 {
    let mut n = 0;
    for i in 0..values.len() {
        if values[i].is_finite() {
            values.swap(n, i);
            n += 1;
        }
    }
    let finite = &mut values[..n];
    finite.sort_unstable_by(f64::total_cmp);
    let below = finite.iter().take_while(|&&v| v < own).count();
    let above = finite.iter().rev().take_while(|&&v| v > own).count();
    let kept = &finite[below.min(f)..finite.len() - above.min(f)];
    (own + kept.iter().sum::<f64>()) / (1 + kept.len()) as f64
}

/// Marks ids seen within one tick, so that a neighbour heard twice (a duplicated beacon)
/// counts once. Preallocated; no allocation per tick.
#[derive(Debug, Clone)]
pub struct Dedup {
    seen: Vec<u64>,
    stamp: u64,
}

impl Default for Dedup {
    fn default() -> Self {
        Self {
            seen: vec![0; MAX_ROBOTS],
            stamp: 0,
        }
    }
}

impl Dedup {
    /// Starts a new tick: nothing is seen.
    pub fn clear(&mut self) {
        self.stamp += 1;
    }

    /// Whether `id` is new in this tick (and marks it seen). Ids beyond
    /// [`MAX_ROBOTS`] are never new.
    pub fn first(&mut self, id: u32) -> bool {
        match self.seen.get_mut(id as usize) {
            Some(s) if *s != self.stamp => {
                *s = self.stamp;
                true
            }
            _ => false,
        }
    }
}

/// A robot's share of the team's source estimate: a W-MSR consensus state, pulled towards
/// the robot's own estimate (consensus plus innovation).
///
/// Each tick, x ← W-MSR(x, neighbours' reported x), then x ← x + η (ŝ_own − x). The state
/// starts at the first own estimate, or at the median of the neighbours' values once at
/// least 2F + 1 of them report one (F liars cannot move a median of 2F + 1 values outside the
/// honest range); until then the robot reports none (W-MSR needs its own value to know what
/// is extreme).
#[derive(Debug, Clone)]
pub struct SharedEstimate {
    x: Option<[f64; 2]>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    dedup: Dedup,
    /// Join on agreement: see [`SharedEstimate::joining_on_agreement`].
    agree_m: Option<f64>,
}

impl Default for SharedEstimate {
    fn default() -> Self {
        Self {
            x: None,
            xs: Vec::with_capacity(MAX_ROBOTS),
            ys: Vec::with_capacity(MAX_ROBOTS),
            dedup: Dedup::default(),
            agree_m: None,
        }
    }
}

/// The own estimate's standard deviation (metres) at or below which it pulls the shared
/// estimate at the full innovation weight ([`innovation`]).
pub const CONFIDENT_STD_M: f64 = 0.03;

/// However vague its own estimate, a robot still pulls the shared one with this share of the
/// full weight, so that a poor first value cannot lock the team in.
pub const MIN_INNOVATION_SHARE: f64 = 0.1;

/// The innovation weight of an own estimate with standard deviation `std_m`: `eta` for a
/// confident one, less in proportion to its precision (1/std²) for a vaguer one, so that the
/// shared estimate settles near the precision-weighted mean of the honest robots' estimates.
pub fn innovation(eta: f64, std_m: f64) -> f64 {
    let r = CONFIDENT_STD_M / std_m.max(CONFIDENT_STD_M);
    if r.is_finite() {
        eta * (r * r).max(MIN_INNOVATION_SHARE)
    } else {
        eta * MIN_INNOVATION_SHARE
    }
}

impl SharedEstimate {
    /// A robot without an own estimate also takes its first value from fewer than 2F + 1
    /// neighbours — at least F + 1 — where every value they report lies within `m` of every
    /// other in each coordinate: one of them at least is honest, so the median is within `m`
    /// of an honest estimate. A sparse graph (a ring hears two) never has 2F + 1.
    pub fn joining_on_agreement(mut self, m: f64) -> Self {
        self.agree_m = (m > 0.0).then_some(m);
        self
    }

    /// Forgets the own share: the robot has no estimate until it takes one again.
    pub fn forget(&mut self) {
        self.x = None;
    }

    /// The current state.
    pub fn get(&self) -> Option<[f64; 2]> {
        self.x
    }

    /// Moves the own share by `d` (nothing before it has a value); returns the new state.
    pub fn shift(&mut self, d: [f64; 2]) -> Option<[f64; 2]> {
        if let Some(x) = &mut self.x {
            x[0] += d[0];
            x[1] += d[1];
        }
        self.x
    }

    /// One consensus step with the robot's own estimate `own`, the `neighbours`' reported
    /// estimates, `f` values dropped on either side, and innovation weight `eta` ∈ [0, 1].
    pub fn update(
        &mut self,
        own: Option<[f64; 2]>,
        neighbours: &[Neighbour],
        f: usize,
        eta: f64,
    ) -> Option<[f64; 2]> {
        self.xs.clear();
        self.ys.clear();
        self.dedup.clear();
        for nb in neighbours {
            if let Some(e) = nb.estimate {
                if e[0].is_finite()
                    && e[1].is_finite()
                    && self.dedup.first(nb.id)
                    && self.xs.len() < self.xs.capacity()
                {
                    self.xs.push(e[0]);
                    self.ys.push(e[1]);
                }
            }
        }
        let Some(x) = self.x else {
            // The first value: the own estimate, else — once at least 2F + 1 neighbours report
            // one — the median of theirs, which F liars cannot move outside the honest range:
            // a robot that has learnt nothing yet joins the team instead of ignoring it.
            let agree = self.agree_m;
            let spread = |v: &[f64]| {
                v.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
                    - v.iter().fold(f64::INFINITY, |a, &b| a.min(b))
            };
            self.x = own.or_else(|| {
                let n = self.xs.len();
                // `||`: the agreement is looked at only when 2F + 1 do not report.
                let joins = n > 2 * f
                    || agree
                        .is_some_and(|m| n > f && spread(&self.xs) <= m && spread(&self.ys) <= m);
                joins.then(|| {
                    let k = (n - 1) / 2;
                    let (_, mx, _) = self.xs.select_nth_unstable_by(k, f64::total_cmp);
                    let mx = *mx;
                    let (_, my, _) = self.ys.select_nth_unstable_by(k, f64::total_cmp);
                    [mx, *my]
                })
            });
            return self.x;
        };
        let mut next = [wmsr(x[0], &mut self.xs, f), wmsr(x[1], &mut self.ys, f)];
        if let Some(s) = own {
            let eta = eta.clamp(0.0, 1.0);
            next = [
                next[0] + eta * (s[0] - next[0]),
                next[1] + eta * (s[1] - next[1]),
            ];
        }
        self.x = Some(next);
        self.x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(own: f64, values: &[f64], f: usize, expected: f64) {
        let mut v = values.to_vec();
        let got = wmsr(own, &mut v, f);
        assert!(
            (got - expected).abs() < 1e-12,
            "wmsr({own}, {values:?}, {f}) = {got}, expected {expected}"
        );
    }

    #[test]
    fn wmsr_drops_up_to_f_extremes_on_each_side_of_its_own_value() {
        // F = 0 is the plain average.
        check(1.0, &[2.0, 3.0], 0, 2.0);
        // Own in the middle: drop one each side.
        check(1.0, &[0.0, 2.0, 100.0, -100.0], 1, (1.0 + 0.0 + 2.0) / 3.0);
        // All above own: only the largest goes.
        check(0.0, &[1.0, 2.0, 9.0], 1, (0.0 + 1.0 + 2.0) / 3.0);
        // All below own: only the smallest goes.
        check(0.0, &[-1.0, -2.0, -9.0], 1, (0.0 - 1.0 - 2.0) / 3.0);
        // Fewer than F on a side: all of that side goes, none of the values equal to own.
        check(5.0, &[5.0, 6.0], 2, 5.0);
        check(5.0, &[5.0, 5.0, 7.0], 1, 5.0);
        // F = 2.
        check(0.0, &[-3.0, -2.0, -1.0, 1.0, 2.0, 3.0], 2, 0.0);
        check(0.0, &[-3.0, -2.0, -1.0, 1.0, 2.0, 30.0], 2, 0.0);
        // Nobody heard.
        check(4.0, &[], 1, 4.0);
        // Non-finite reports are ignored.
        check(
            1.0,
            &[f64::NAN, 3.0, f64::INFINITY, f64::NEG_INFINITY],
            0,
            2.0,
        );
    }

    fn nb(id: u32, e: [f64; 2]) -> Neighbour {
        Neighbour {
            id,
            tick: 0,
            pose: [0.0; 3],
            velocity: [0.0; 2],
            light: 0.0,
            estimate: Some(e),
        }
    }

    /// Seven robots, all-to-all, one of them reporting a fixed far-away estimate.
    fn run(f: usize) -> [Option<[f64; 2]>; 7] {
        let mut s: [SharedEstimate; 7] = Default::default();
        let own = |i: usize| [0.05 * i as f64 - 0.15, 0.02 * (i as f64 - 3.0)];
        let mut reported = [None; 7];
        for _ in 0..500 {
            let beacons: Vec<Neighbour> = (0..7)
                .filter_map(|j| {
                    let e = if j == 6 {
                        Some([2.0, -2.0])
                    } else {
                        reported[j]
                    };
                    e.map(|e| nb(j as u32, e))
                })
                .collect();
            let mut next = reported;
            for i in 0..6 {
                let others: Vec<Neighbour> = beacons
                    .iter()
                    .filter(|b| b.id != i as u32)
                    .copied()
                    .collect();
                next[i] = s[i].update(Some(own(i)), &others, f, 0.02);
            }
            reported = next;
        }
        reported
    }

    #[test]
    fn one_liar_cannot_drag_the_shared_estimate_when_f_is_one() {
        let r = run(1);
        for e in &r[..6] {
            let e = e.unwrap();
            assert!(e[0].abs() < 0.2 && e[1].abs() < 0.1, "{e:?}");
        }
        // The honest robots agree to within a few centimetres.
        let spread = r[..6]
            .iter()
            .map(|e| e.unwrap()[0])
            .fold(f64::NEG_INFINITY, f64::max)
            - r[..6]
                .iter()
                .map(|e| e.unwrap()[0])
                .fold(f64::INFINITY, f64::min);
        assert!(spread < 0.05, "{spread}");
        // Without trimming, the liar pulls everyone most of the way to its value.
        let r = run(0);
        for e in &r[..6] {
            assert!(e.unwrap()[0] > 1.0, "{e:?}");
        }
    }

    /// With F = 1, a robot without an own estimate that hears two neighbours (a ring) joins
    /// only on agreement, and only where that is turned on: two values within the tolerance
    /// give their median; one honest value and a liar's far away give nothing; without the
    /// rule, two never do, and three do (2F + 1).
    #[test]
    fn a_robot_hearing_two_joins_the_team_only_where_they_agree() {
        let first = |agree: f64, values: &[[f64; 2]]| {
            let nbs: Vec<Neighbour> = values
                .iter()
                .enumerate()
                .map(|(j, &e)| nb(j as u32 + 1, e))
                .collect();
            SharedEstimate::default()
                .joining_on_agreement(agree)
                .update(None, &nbs, 1, 0.02)
        };
        let close = [[0.50, -0.20], [0.56, -0.25]];
        assert_eq!(first(0.1, &close), Some([0.50, -0.25]));
        assert_eq!(first(0.0, &close), None, "off by default");
        assert_eq!(first(0.05, &close), None, "0.06 apart in x");
        assert_eq!(first(0.1, &[[0.50, -0.20], [2.0, -2.0]]), None);
        assert_eq!(first(0.1, &[[0.50, -0.20]]), None, "one could be the liar");
        let three = [[0.5, -0.2], [0.6, -0.3], [2.0, -2.0]];
        assert_eq!(first(0.0, &three), Some([0.6, -0.3]));
    }

    #[test]
    fn dedup_counts_an_id_once_per_tick() {
        let mut d = Dedup::default();
        d.clear();
        assert!(d.first(3) && !d.first(3) && d.first(4));
        assert!(!d.first(MAX_ROBOTS as u32));
        d.clear();
        assert!(d.first(3));
    }
}
