//! The way to a goal round the map's obstacles: gradient's nominal pull, and nm-ssc's pull to
//! its slot, head for the first corner of the shortest path to the goal instead of straight
//! at it where the straight line is blocked (docs/controllers.md, gradient and nm-ssc step 6).
//!
//! The safety filter keeps a robot out of an obstacle and slides it along the surface, but a
//! slide is local: a goal straight behind a long wall leaves a robot at the wall's face,
//! which is where gradient's teams ended on every long-wall scenario. The map is known to
//! every robot (SPEC §4's obstacles are the scenario's, the same list the filter uses), so
//! the way round is a shortest path in the visibility graph of the obstacles grown by the
//! robot's margin: its nodes are points just outside each grown obstacle (a rectangle's four
//! corners pushed out diagonally, eight points round a disc), an edge joins two points the
//! straight segment between which keeps the margin from every obstacle. The graph of the
//! static map is built once; a query adds the robot and its goal, and runs only where the
//! straight line is blocked. Nothing here allocates after [`Route::new`].

use ipc_types::scenario::Obstacle;

use super::safety::SafetyFilter;

/// Points round a disc obstacle.
const DISC_POINTS: usize = 8;

/// A new first corner replaces the one the robot is heading for only if its way is shorter
/// by this much (metres): near the middle of a wall both ends are about as far, and a robot
/// that switched each tick would stay there.
pub const SWITCH_M: f64 = 0.2;

/// How much more than the margin (metres) the straight line must keep before a robot on its
/// way round a corner takes it.
pub const RESUME_M: f64 = 0.15;

/// How much more than the margin (metres) the straight line to the next corner of the way
/// must keep before a robot heading for a corner skips it (taken back only where that line
/// keeps [`HOLD_M`] less than the margin): a robot whose noisy position decided it afresh each
/// tick turned back and forth at the corner (`maze-lamp-6`). Not more: round a disc the
/// way's sides keep only 15 cm more than the margin, and robots crowding one of its corners,
/// none within [`REACHED_M`] of it, waited there for the run (`far-disc-9` with 15 cm).
pub const ADVANCE_M: f64 = 0.075;

/// How much less than the margin (metres) the line to the corner a robot heads for may keep
/// before the robot gives that corner up: turning towards a corner it has just chosen, a
/// robot can drift towards the obstacle it is going round, and giving the corner up at the
/// margin itself brought the flip of [`ADVANCE_M`] back a few ticks later.
pub const HOLD_M: f64 = 0.075;

/// How much farther out than the way's margin its corners lie (metres), so that a robot
/// heading for a corner does not brush the obstacle's barrier on the way.
pub const ROUTE_EXTRA_M: f64 = 0.15;

/// A robot this close (metres) to a node is there.
pub const REACHED_M: f64 = 0.05;

/// Queries (a controller asks once a tick) after which a robot within [`ROUTE_EXTRA_M`] of the
/// corner it heads for, and no [`PROGRESS_M`] nearer to it, is as good as there: robots
/// crowding a corner keep each other further from it than [`REACHED_M`].
pub const STALLED_QUERIES: u32 = 50;

/// How much nearer (metres) to its corner a robot must get to count as getting there.
pub const PROGRESS_M: f64 = 0.01;

/// The grown map and its visibility graph.
#[derive(Debug, Clone)]
pub struct Route {
    obstacles: Vec<Obstacle>,
    /// How far from every obstacle a segment must keep to be free.
    free: f64,
    nodes: Vec<[f64; 2]>,
    /// `edge[i * n + j]`: how far apart nodes i and j are where they see each other, else
    /// infinite (the distances are fixed, so they are computed once).
    edge: Vec<f64>,
    /// Scratch of a query: each node's distance to the goal, and whether it is final.
    to_goal: Vec<f64>,
    done: Vec<bool>,
    /// The node the robot heads for, once it has chosen one.
    heading_for: Option<usize>,
    /// The nearest the robot has come to that node, and the queries since it came
    /// [`PROGRESS_M`] nearer.
    nearest: f64,
    stalled: u32,
}

/// Where to head for: the point, and the length of the way to the goal through it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// The next point of the way: the goal itself where the straight line is free.
    pub to: [f64; 2],
    /// The length of the whole way to the goal.
    pub length: f64,
    /// Whether `to` is a corner of a way round, not the goal.
    pub round: bool,
}

impl Leg {
    /// The velocity of `speed` from `from` towards [`to`](Self::to).
    pub fn velocity(&self, from: [f64; 2], speed: f64) -> [f64; 2] {
        let d = [self.to[0] - from[0], self.to[1] - from[1]];
        let k = speed / d[0].hypot(d[1]).max(1e-9);
        [k * d[0], k * d[1]]
    }
}

impl Route {
    /// The way round `obstacles` for a robot steered through `filter`: the centre follows the
    /// way and the look-ahead point, ℓ ahead of it, keeps the barrier's clearance, so the way
    /// keeps clearance + 2ℓ; nodes lie [`ROUTE_EXTRA_M`] beyond that.
    pub fn for_filter(obstacles: &[Obstacle], filter: &SafetyFilter) -> Self {
        Self::new(
            obstacles,
            filter.clearance() + 2.0 * filter.lookahead(),
            ROUTE_EXTRA_M,
        )
    }

    /// The visibility graph of `obstacles` for a robot that keeps `margin` (metres, between
    /// the obstacle's surface and the point it steers) from them: segments keep `margin`,
    /// nodes lie `margin + extra` out.
    pub fn new(obstacles: &[Obstacle], margin: f64, extra: f64) -> Self {
        let out = margin + extra.max(0.0);
        let mut nodes = Vec::new();
        for o in obstacles {
            match *o {
                Obstacle::Rect { min, max } => {
                    // Corners pushed out along both axes: the segment between two corners of
                    // one face keeps `out` from that face.
                    for (x, y) in [
                        (min[0] - out, min[1] - out),
                        (max[0] + out, min[1] - out),
                        (max[0] + out, max[1] + out),
                        (min[0] - out, max[1] + out),
                    ] {
                        nodes.push([x, y]);
                    }
                }
                Obstacle::Circle { center, radius_m } => {
                    // A regular polygon whose sides keep `out` from the disc.
                    let step = std::f64::consts::TAU / DISC_POINTS as f64;
                    let r = (radius_m.max(0.0) + out) / (0.5 * step).cos();
                    for k in 0..DISC_POINTS {
                        let a = k as f64 * step;
                        nodes.push([center[0] + r * a.cos(), center[1] + r * a.sin()]);
                    }
                }
            }
        }
        let mut route = Self {
            obstacles: obstacles.to_vec(),
            free: margin,
            nodes: Vec::new(),
            edge: Vec::new(),
            to_goal: Vec::new(),
            done: Vec::new(),
            heading_for: None,
            nearest: f64::INFINITY,
            stalled: 0,
        };
        // A node inside another grown obstacle (where two touch) is no way round.
        nodes.retain(|&p| route.clear_of_all(p, margin));
        let n = nodes.len();
        let mut edge = vec![f64::INFINITY; n * n];
        for i in 0..n {
            for j in i + 1..n {
                if route.segment_free(nodes[i], nodes[j]) {
                    // `hypot` takes absolute values: one distance serves both directions.
                    let d = dist(nodes[i], nodes[j]);
                    edge[i * n + j] = d;
                    edge[j * n + i] = d;
                }
            }
        }
        route.nodes = nodes;
        route.edge = edge;
        route.to_goal = vec![0.0; n];
        route.done = vec![false; n];
        route
    }

    /// Whether `p` keeps `d` from every obstacle.
    fn clear_of_all(&self, p: [f64; 2], d: f64) -> bool {
        self.obstacles.iter().all(|o| o.signed_distance(p) >= d)
    }

    /// Whether the segment from `a` to `b` keeps the margin from every obstacle — or, from one
    /// that `a` or `b` is already nearer than the margin, as much as they keep.
    fn segment_free(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.segment_keeps(a, b, self.free)
    }

    /// Whether the segment from `a` to `b` keeps `free` from every obstacle, or as much as its
    /// ends keep.
    fn segment_keeps(&self, a: [f64; 2], b: [f64; 2], free: f64) -> bool {
        self.obstacles.iter().all(|o| {
            // Boxes further apart than `free` (and the 1 mm below) decide it without a
            // distance: the segment and both its ends are at least that gap away.
            if free > 0.0 && box_gap(o, a, b) > free + 2e-3 {
                return true;
            }
            let near = o.signed_distance(a).min(o.signed_distance(b));
            let keep = free.min(near - 1e-3);
            keep > 0.0 && segment_distance(o, a, b) >= keep
        })
    }

    /// Where a robot at `from` heads for on its way to `goal`. The goal itself where the
    /// straight line is free or no way round is known; else the first node of the shortest
    /// way, kept while it is within [`SWITCH_M`] of the best — unless the best way leads on
    /// through it.
    pub fn leg(&mut self, from: [f64; 2], goal: [f64; 2]) -> Leg {
        let straight = Leg {
            to: goal,
            length: dist(from, goal),
            round: false,
        };
        // A robot on its way round takes the straight line again only once it keeps
        // [`RESUME_M`] more: where it only just clears, heading for the corner and heading
        // straight alternate, and a robot that keeps turning one way and the other goes nowhere.
        let free = if self.heading_for.is_some() {
            self.free + RESUME_M
        } else {
            self.free
        };
        if self.nodes.is_empty() || self.segment_keeps(from, goal, free) {
            self.head_for(None, f64::INFINITY);
            return straight;
        }
        // Dijkstra from the goal over the nodes (a dense graph of a few dozen).
        let n = self.nodes.len();
        for i in 0..n {
            self.to_goal[i] = if self.segment_free(self.nodes[i], goal) {
                dist(self.nodes[i], goal)
            } else {
                f64::INFINITY
            };
            self.done[i] = false;
        }
        loop {
            let mut best: Option<usize> = None;
            for i in 0..n {
                if !self.done[i]
                    && self.to_goal[i].is_finite()
                    && best.is_none_or(|b| self.to_goal[i] < self.to_goal[b])
                {
                    best = Some(i);
                }
            }
            let Some(u) = best else { break };
            self.done[u] = true;
            for v in 0..n {
                let e = self.edge[u * n + v];
                if !self.done[v] && e.is_finite() {
                    let d = self.to_goal[u] + e;
                    if d < self.to_goal[v] {
                        self.to_goal[v] = d;
                    }
                }
            }
        }
        // A node the robot is at is no place to head for: it heads on from there.
        let cost_keeping = |r: &Self, i: usize, keep: f64| -> f64 {
            let there = dist(from, r.nodes[i]) < REACHED_M;
            if !there && r.to_goal[i].is_finite() && r.segment_keeps(from, r.nodes[i], keep) {
                dist(from, r.nodes[i]) + r.to_goal[i]
            } else {
                f64::INFINITY
            }
        };
        let cost = |r: &Self, i: usize| cost_keeping(r, i, r.free);
        // Of ways equally short, the one whose next node is furthest along: a robot at a node
        // heads on to the next.
        let mut best: Option<(usize, f64)> = None;
        for i in 0..n {
            let c = cost(self, i);
            let better = |(b, bc): (usize, f64)| {
                c < bc - 1e-9 || (c <= bc + 1e-9 && self.to_goal[i] < self.to_goal[b])
            };
            if c.is_finite() && best.is_none_or(better) {
                best = Some((i, c));
            }
        }
        let Some((mut pick, mut length)) = best else {
            self.head_for(None, f64::INFINITY);
            return straight;
        };
        if let Some(k) = self.heading_for.filter(|&k| k != pick) {
            // The best way may lead through the kept node itself (the robot is past it or
            // at it): then it is the same way, further on, and it is taken.
            let through =
                self.to_goal[k] - dist(self.nodes[k], self.nodes[pick]) - self.to_goal[pick];
            // The kept node stays reachable while its line keeps HOLD_M less than the margin.
            let c = cost_keeping(self, k, self.free - HOLD_M);
            // Within the band by which corners lie beyond the margin, a robot that gets no
            // nearer to its corner is as good as there, and the best way on is taken. Robots
            // crowding a corner keep each other further from it than REACHED_M, and the rules
            // below held them there for the run (`far-disc-9`, `maze-lamp-6`,
            // docs/results.md).
            let at_corner =
                dist(from, self.nodes[k]) <= ROUTE_EXTRA_M && self.stalled >= STALLED_QUERIES;
            let keep = !at_corner
                && if through.abs() > 1e-9 {
                    c <= length + SWITCH_M
                } else {
                    // The same way, past the kept corner: skip it only with room to spare.
                    c.is_finite()
                        && !self.segment_keeps(from, self.nodes[pick], self.free + ADVANCE_M)
                };
            if keep {
                (pick, length) = (k, c);
            }
        }
        self.head_for(Some(pick), dist(from, self.nodes[pick]));
        Leg {
            to: self.nodes[pick],
            length,
            round: true,
        }
    }

    /// Heads for `node`, now `d` from it: the count of stalled queries starts again with a
    /// new node, and again whenever the robot gets [`PROGRESS_M`] nearer.
    fn head_for(&mut self, node: Option<usize>, d: f64) {
        if node != self.heading_for || d < self.nearest - PROGRESS_M {
            self.nearest = d;
            self.stalled = 0;
        } else {
            self.stalled = self.stalled.saturating_add(1);
        }
        self.heading_for = node;
    }

    /// How far `p` is from the nearest obstacle's surface (metres; negative inside one,
    /// infinite on a map without obstacles). The obstacles as the scenario gives them, not
    /// grown by the margin.
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        self.obstacles
            .iter()
            .map(|o| o.signed_distance(p))
            .fold(f64::INFINITY, f64::min)
    }

    /// The nodes of the graph (for tests and figures).
    pub fn nodes(&self) -> &[[f64; 2]] {
        &self.nodes
    }
}

/// How far apart, along x or y, the bounding boxes of the obstacle `o` and of the segment
/// `a`–`b` are (not positive where they overlap): a lower bound of every distance between the
/// segment and the obstacle.
fn box_gap(o: &Obstacle, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (lo, hi) = match *o {
        Obstacle::Circle { center, radius_m } => (
            [center[0] - radius_m, center[1] - radius_m],
            [center[0] + radius_m, center[1] + radius_m],
        ),
        Obstacle::Rect { min, max } => (min, max),
    };
    let gap = |k: usize| (lo[k] - a[k].max(b[k])).max(a[k].min(b[k]) - hi[k]);
    gap(0).max(gap(1))
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The distance of `p` from the segment `a`–`b`.
fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + t * ab[0], a[1] + t * ab[1]])
}

/// The distance between the segment `a`–`b` and the obstacle `o` (0 where they meet).
pub fn segment_distance(o: &Obstacle, a: [f64; 2], b: [f64; 2]) -> f64 {
    match *o {
        Obstacle::Circle { center, radius_m } => (point_segment(center, a, b) - radius_m).max(0.0),
        Obstacle::Rect { min, max } => {
            // Liang–Barsky: does the segment enter the rectangle?
            let d = [b[0] - a[0], b[1] - a[1]];
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            let mut meets = true;
            for (p, q) in [
                (-d[0], a[0] - min[0]),
                (d[0], max[0] - a[0]),
                (-d[1], a[1] - min[1]),
                (d[1], max[1] - a[1]),
            ] {
                if p == 0.0 {
                    if q < 0.0 {
                        meets = false;
                        break;
                    }
                } else {
                    let r = q / p;
                    if p < 0.0 {
                        t0 = t0.max(r);
                    } else {
                        t1 = t1.min(r);
                    }
                    if t0 > t1 {
                        meets = false;
                        break;
                    }
                }
            }
            if meets {
                return 0.0;
            }
            // Apart: the nearest pair is an end of the segment and the rectangle, or a corner
            // of the rectangle and the segment.
            let corners = [min, [max[0], min[1]], max, [min[0], max[1]]];
            corners
                .iter()
                .map(|&c| point_segment(c, a, b))
                .chain([o.signed_distance(a), o.signed_distance(b)])
                .fold(f64::INFINITY, f64::min)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall() -> Obstacle {
        Obstacle::Rect {
            min: [-1.0, 0.2],
            max: [0.8, 0.35],
        }
    }

    /// The clearance is to the nearest surface as given (not grown by the margin), negative
    /// inside, and infinite with nothing on the map.
    #[test]
    fn the_clearance_is_to_the_nearest_surface() {
        let disc = Obstacle::Circle {
            center: [0.0, -1.0],
            radius_m: 0.25,
        };
        let route = Route::new(&[wall(), disc], 0.2, 0.15);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(route.clearance([0.0, 0.5]), 0.15), "above the wall");
        assert!(
            close(route.clearance([0.0, -0.5]), 0.25),
            "the disc, not the wall"
        );
        assert!(route.clearance([0.0, 0.3]) < 0.0, "inside the wall");
        assert_eq!(
            Route::new(&[], 0.2, 0.15).clearance([0.0, 0.0]),
            f64::INFINITY
        );
    }

    #[test]
    fn segment_distances_of_discs_and_rectangles() {
        let disc = Obstacle::Circle {
            center: [0.0, 0.0],
            radius_m: 0.5,
        };
        assert!((segment_distance(&disc, [-2.0, 1.0], [2.0, 1.0]) - 0.5).abs() < 1e-12);
        assert_eq!(segment_distance(&disc, [-2.0, 0.0], [2.0, 0.0]), 0.0);
        let w = wall();
        // Straight through, along a face 0.1 off, past a corner.
        assert_eq!(segment_distance(&w, [0.0, -1.0], [0.0, 1.0]), 0.0);
        assert!((segment_distance(&w, [-2.0, 0.1], [2.0, 0.1]) - 0.1).abs() < 1e-12);
        let d = segment_distance(&w, [1.0, 0.0], [1.0, 1.0]);
        assert!((d - 0.2).abs() < 1e-12, "{d}");
        let diag = segment_distance(&w, [1.1, 0.0], [0.9, 0.5]);
        assert!(diag > 0.0 && diag < 0.2, "{diag}");
    }

    /// The boxes' gap that lets `segment_keeps` skip an obstacle is never more than the
    /// segment's distance or either end's (random segments round a disc and the wall).
    #[test]
    fn the_box_gap_is_a_lower_bound_of_every_distance() {
        let mut st = 3u64;
        let mut r = || {
            st = st
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (st >> 11) as f64 / (1u64 << 53) as f64 * 6.0 - 3.0
        };
        let disc = Obstacle::Circle {
            center: [0.3, -0.2],
            radius_m: 0.5,
        };
        let mut apart = 0;
        for o in [disc, wall()] {
            for _ in 0..5000 {
                let (a, b) = ([r(), r()], [r(), r()]);
                let gap = box_gap(&o, a, b);
                apart += usize::from(gap > 0.0);
                for d in [
                    segment_distance(&o, a, b),
                    o.signed_distance(a),
                    o.signed_distance(b),
                ] {
                    assert!(gap <= d + 1e-12, "{o:?} {a:?} {b:?}: gap {gap} > {d}");
                }
            }
        }
        assert!(apart > 1000, "{apart}");
    }

    #[test]
    fn a_free_straight_line_is_the_way_and_a_wall_is_gone_round_its_nearer_end() {
        let mut r = Route::new(&[wall()], 0.2, 0.1);
        // Beside the wall: straight.
        let leg = r.leg([1.5, -1.0], [1.5, 1.0]);
        assert_eq!(leg.to, [1.5, 1.0]);
        assert!((leg.length - 2.0).abs() < 1e-12);
        // Behind it, nearer its east end: round that end, past the corner 0.3 out.
        let leg = r.leg([0.5, -0.5], [0.3, 1.0]);
        assert!(
            (leg.to[0] - 1.1).abs() < 1e-12 && (leg.to[1] + 0.1).abs() < 1e-12,
            "{leg:?}"
        );
        let direct = dist([0.5, -0.5], [0.3, 1.0]);
        assert!(leg.length > direct && leg.length < direct + 1.5, "{leg:?}");
        // Nearer the west end: round that one.
        let mut r = Route::new(&[wall()], 0.2, 0.1);
        let leg = r.leg([-0.6, -0.5], [-0.4, 1.0]);
        assert!((leg.to[0] + 1.3).abs() < 1e-12, "{leg:?}");
    }

    /// `far-disc-9`: two discs side by side, a robot coming from the south-west (-0.45, -0.05)
    /// heads for the west corner of the first. Kept from that corner by another robot standing
    /// on it, it takes the shorter way on once within ROUTE_EXTRA_M of it and stalled there,
    /// not before.
    #[test]
    fn a_robot_kept_off_its_corner_takes_the_shorter_way_on_once_it_is_near_it() {
        let discs = [
            Obstacle::Circle {
                center: [0.2, 0.3],
                radius_m: 0.35,
            },
            Obstacle::Circle {
                center: [0.9, -0.1],
                radius_m: 0.35,
            },
        ];
        let goal = [1.64, 1.12];
        let mut r = Route::new(&discs, 0.085, ROUTE_EXTRA_M);
        let first = r.leg([-0.45, -0.05], goal);
        assert!(
            first.round && (first.to[0] + 0.433).abs() < 0.01 && (first.to[1] - 0.3).abs() < 0.01,
            "the west corner: {first:?}"
        );
        // 0.2 m from the corner a shorter way round the north is within SWITCH_M: kept.
        let mut off = r.clone();
        let held = off.leg([-0.29, 0.44], goal);
        assert_eq!(held.to, first.to, "{held:?}");
        // 7.5 cm from it (another robot stands on it): kept while the robot gets there, and
        // after STALLED_QUERIES queries without getting nearer, the shorter way on.
        let at = [-0.36, 0.33];
        for q in 0..=STALLED_QUERIES {
            assert_eq!(r.leg(at, goal).to, first.to, "query {q}");
        }
        let near = r.leg(at, goal);
        assert!(near.round && near.to[1] > 0.6, "{near:?}");
        assert!(near.length < held.length, "{near:?} {held:?}");
    }

    #[test]
    fn a_hooked_wall_is_gone_round_its_open_end_and_the_first_corner_is_kept_near_a_tie() {
        // A short hook at the east end lengthens the east way; a long one closes it.
        let free = Route::new(&[wall()], 0.2, 0.1).leg([0.6, -0.6], [0.3, 1.0]);
        let hook = |top: f64| Obstacle::Rect {
            min: [0.65, 0.35],
            max: [0.8, top],
        };
        let short = Route::new(&[wall(), hook(0.9)], 0.2, 0.1).leg([0.6, -0.6], [0.3, 1.0]);
        assert!(
            short.to[0] > 0.8 && short.length > free.length + 0.3,
            "{short:?} {free:?}"
        );
        let long = Route::new(&[wall(), hook(4.0)], 0.2, 0.1).leg([0.6, -0.6], [0.3, 1.0]);
        assert!(long.to[0] < -1.0, "{long:?}");
        // Once heading west, a slightly better east way does not turn the robot round.
        let mut r = Route::new(&[wall()], 0.2, 0.1);
        let first = r.leg([-0.15, -0.5], [-0.1, 1.0]);
        assert!(first.to[0] < 0.0, "{first:?}");
        let next = r.leg([-0.05, -0.5], [-0.1, 1.0]);
        assert_eq!(next.to, first.to, "kept within SWITCH_M");
        // At the corner headed for, the robot heads on along the wall to the next one.
        let mut r2 = r.clone();
        let at = r2.leg(first.to, [-0.1, 1.0]);
        assert!(
            (at.to[0] - first.to[0]).abs() < 1e-12 && at.to[1] > first.to[1],
            "{at:?}"
        );
        let far = r.leg([0.6, -0.5], [-0.1, 1.0]);
        assert!(far.to[0] > 0.8, "switched once clearly shorter: {far:?}");
    }

    #[test]
    fn nodes_inside_a_neighbouring_obstacle_are_dropped_and_an_unreachable_goal_is_straight() {
        // A post just off the wall's north-east corner covers that corner's node, and the
        // wall one of the post's.
        let post = Obstacle::Circle {
            center: [1.1, 0.65],
            radius_m: 0.1,
        };
        let r = Route::new(&[wall(), post.clone()], 0.2, 0.1);
        assert_eq!(r.nodes().len(), 4 + 8 - 2, "{:?}", r.nodes());
        assert!(!r.nodes().contains(&[1.1, 0.65]));
        for &p in r.nodes() {
            assert!(wall().signed_distance(p) >= 0.2 && post.signed_distance(p) >= 0.2);
        }
        // A goal inside a wall cannot be reached: the robot is left to the safety filter.
        let mut r = Route::new(&[wall()], 0.2, 0.1);
        let leg = r.leg([0.0, -1.0], [0.0, 0.3]);
        assert_eq!(leg.to, [0.0, 0.3]);
    }

    /// Round a wall's end, a robot on its way to the corner keeps heading for it until the
    /// straight line to its goal clears the margin by [`RESUME_M`]: a robot just past the end
    /// of a wall whose goal lies back along it (`notch-lamp-8`) used to take the straight line
    /// as soon as it cleared by 5 cm, turn back into the blocked side and flip every few ticks.
    #[test]
    fn a_robot_going_round_a_corner_keeps_heading_for_it_until_the_straight_line_clears_well() {
        let w = Obstacle::Rect {
            min: [0.0, 0.1],
            max: [1.3, 0.25],
        };
        let margin = 0.1;
        let mut route = Route::new(std::slice::from_ref(&w), margin, 0.15);
        let goal = [0.78, -0.3];
        // North of the wall the straight line is blocked: round, by the east end.
        let first = route.leg([1.0, 0.6], goal);
        assert!(first.round && first.to[0] > 1.3, "{first:?}");
        // The robot's points below the wall's east end, by how far the line to the goal clears.
        let clear = |p: [f64; 2]| segment_distance(&w, p, goal);
        let at = |extra: f64| {
            (0..2000)
                .map(|k| [1.3 + k as f64 * 0.0005, 0.05])
                .find(|&p| clear(p) > margin + extra)
                .expect("a point that clears")
        };
        // Clear of the margin by 10 cm: still heading for the corner.
        let near = route.leg(at(0.10), goal);
        assert!(near.round, "{near:?}");
        // Clear by more than RESUME_M: straight.
        let far = route.leg(at(RESUME_M + 0.01), goal);
        assert!(!far.round, "{far:?}");
        // Once straight, the line is blocked again only below the margin itself.
        assert!(!route.leg(at(0.01), goal).round);
    }

    /// A robot heading for a corner skips it for the next corner of its way only once the
    /// line to that corner keeps [`ADVANCE_M`] more than the margin; back it goes only where
    /// that line keeps [`HOLD_M`] less than the margin. `maze-lamp-6`: a robot just off the
    /// outer corner of a wall, where the line to the wall's far corner cleared the margin by
    /// millimetres, headed for the far corner and for the near one on alternate ticks, as
    /// position noise put it on one side of the margin or the other, and stayed there for the
    /// run.
    #[test]
    fn a_robot_skips_a_corner_only_with_room_and_does_not_flip_on_position_noise() {
        // `maze-lamp-6`'s corridor: two walls open to the east, closed at the west.
        let w = Obstacle::Rect {
            min: [-0.5, 0.45],
            max: [1.0, 0.6],
        };
        let maze = [
            w.clone(),
            Obstacle::Rect {
                min: [-0.5, -0.6],
                max: [1.0, -0.45],
            },
            Obstacle::Rect {
                min: [-0.5, -0.45],
                max: [-0.35, 0.45],
            },
        ];
        let margin = 0.085;
        let fresh = || Route::new(&maze, margin, ROUTE_EXTRA_M);
        let goal = [0.2, 0.0];
        // West of the corridor: round the north wall's west end first.
        let mut route = fresh();
        let first = route.leg([-0.8, 0.3], goal);
        assert!(
            first.round && first.to[0] < -0.5 && first.to[1] > 0.6,
            "{first:?}"
        );
        let near_corner = first.to;
        let out = margin + ROUTE_EXTRA_M;
        let far_corner = [1.0 + out, 0.6 + out];
        // Points just off the north wall's west end whose line to the far corner keeps the
        // margin by `extra` (searched along a vertical line at x = x0): at -0.55, more than
        // ROUTE_EXTRA_M from the near corner.
        let clear = |p: [f64; 2]| segment_distance(&w, p, far_corner);
        let at_x = |x0: f64, extra: f64| {
            (0..4000)
                .map(|k| [x0, 0.5 + k as f64 * 0.0001])
                .find(|&p| clear(p) > margin + extra)
                .expect("a point that clears")
        };
        let at = |extra: f64| at_x(-0.55, extra);
        assert!(dist(at(0.0), near_corner) > ROUTE_EXTRA_M);
        let (above, below) = (at(0.003), at(-0.003));
        // Position noise of a few millimetres either side of the margin, tick after tick:
        // the robot keeps heading for the near corner.
        for _ in 0..10 {
            for p in [above, below] {
                let leg = route.leg(p, goal);
                assert_eq!(leg.to, near_corner, "{p:?} {leg:?}");
            }
        }
        // With room to spare it heads on to the far corner, and a few millimetres back do
        // not turn it back.
        let skip = route.leg(at(ADVANCE_M + 0.005), goal);
        assert_eq!(skip.to, far_corner, "{skip:?}");
        assert_eq!(route.leg(at(ADVANCE_M - 0.005), goal).to, far_corner);
        assert_eq!(route.leg(above, goal).to, far_corner);
        assert_eq!(route.leg(below, goal).to, far_corner);
        // Heading for it, the robot gives the far corner up only where the line keeps HOLD_M
        // less than the margin (its turn towards the corner moved it that way).
        assert_eq!(route.leg(at(-HOLD_M + 0.005), goal).to, far_corner);
        assert_eq!(route.leg(at(-HOLD_M - 0.005), goal).to, near_corner);
        // A robot new to the way (heading for nothing yet) takes the way the margin allows.
        assert_eq!(fresh().leg(above, goal).to, far_corner);
        // Within ROUTE_EXTRA_M of the near corner and no nearer to it for STALLED_QUERIES
        // queries (kept off it by another robot, say), the robot is as good as there: it heads
        // on wherever the line keeps the margin, and position noise does not turn it back.
        let mut route = fresh();
        assert_eq!(route.leg([-0.8, 0.3], goal).to, near_corner);
        let (above, below) = (at_x(-0.6, 0.003), at_x(-0.6, -0.003));
        assert!(dist(above, near_corner) < ROUTE_EXTRA_M);
        for q in 0..=STALLED_QUERIES {
            let p = if q % 2 == 0 { above } else { below };
            assert_eq!(route.leg(p, goal).to, near_corner, "query {q}");
        }
        for _ in 0..10 {
            for p in [above, below] {
                assert_eq!(route.leg(p, goal).to, far_corner, "{p:?}");
            }
        }
    }
}
