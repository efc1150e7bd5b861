//! The robot's inbox: neighbours' beacons kept per sender and tick, the link table rows of
//! recent ticks, and the receiver-side link model that decides which beacons the controller
//! hears (pure; the shell feeds it from shared memory).
//!
//! Every impairment of a directed link j → i at send tick m comes from
//! [`ipc_types::faults::impairment`] (`[comms]` plus the active link faults), and every
//! random draw is keyed by (seed, j, i, m), so what a robot hears does not depend on when
//! the processes ran.
//!
//! Lockstep: beacon m of neighbour j arrives at tick a = m + 1 + delay + jitter(m); at tick k
//! the controller hears, from every neighbour, the newest beacon that arrives exactly at k, if
//! the link j → i was up at tick m and neither the Bernoulli nor the Gilbert–Elliott loss
//! drops it; a duplicated beacon is heard twice. With no jitter this is exactly the beacon of
//! tick k − 1 − delay (SPEC §2). Realtime: the newest beacon of each neighbour whose link was
//! up and that is at least its delay old, with the same loss and duplication.

use ipc_types::bits::{self, RobotBits};
use ipc_types::faults::{self, Impairment};
use ipc_types::latency;
use ipc_types::rng;
use ipc_types::robot_to_robot::{Beacon, LinkStat, BEACON_HAS_ESTIMATE};
use ipc_types::scenario::Scenario;

use crate::controller::Neighbour;

/// One stored beacon and when it arrived.
#[derive(Debug, Clone, Copy)]
struct Slot {
    beacon: Beacon,
    valid: bool,
}

/// Counters of one incoming link.
#[derive(Debug, Clone, Default)]
struct Counters {
    first_seq: Option<u64>,
    last_seq: u64,
    /// Beacons sent by the sender's earlier incarnations (its sequence restarts at 0).
    sent_before: u64,
    received: u64,
    delivered: u64,
    dropped: u64,
    duplicated: u64,
    hist: Vec<u64>,
    max_ns: u64,
}

/// Beacons, link rows and link statistics of the last few ticks, for every possible sender.
#[derive(Debug)]
pub struct Inbox {
    me: u32,
    seed: u64,
    scenario: Scenario,
    depth: usize,
    /// Lockstep: the most ticks a beacon can arrive after the tick after it was sent (the
    /// largest delay plus jitter); older slots can never be due. `depth` exceeds it.
    max_late: u64,
    slots: Vec<Slot>,
    links: Vec<(u64, RobotBits)>,
    /// Gilbert–Elliott state per sender, as (send tick it holds for, in the bad state).
    ge: Vec<(u64, bool)>,
    counters: Vec<Counters>,
    /// Realtime: the newest tick heard (or dropped) from each sender; older ones are stale.
    newest_used: Vec<Option<u64>>,
    /// Delivered latencies not yet counted into their links' histograms, as (sender, bucket),
    /// folded in when full and before the statistics are read. A robot that hears dozens of
    /// neighbours would otherwise touch one cold cache line of a 4 KiB histogram per beacon per
    /// tick; here it writes a few warm ones in a row.
    pending: Vec<(u32, u32)>,
}

/// Entries of [`Inbox::pending`] (fixed: it never grows on the hot path).
const PENDING: usize = 4096;

/// Link rows kept for realtime selection (beacons older than this many ticks are not used).
const LINK_HISTORY: usize = 64;

impl Inbox {
    /// An empty inbox for robot `me` of the fleet of `scenario`.
    pub fn new(me: u32, scenario: &Scenario) -> Self {
        let robots = scenario.robots.count as usize;
        // Deep enough to hold every beacon that may still be due: the largest lockstep delay,
        // or in realtime the largest delay in ticks, plus slack.
        let realtime_ticks =
            (faults::max_delay_ms(scenario) / (scenario.dt_s * 1e3)).ceil() as usize;
        let max_late = u64::from(faults::max_delay_ticks(scenario));
        let depth = (max_late as usize).max(realtime_ticks) + 3;
        let empty = Slot {
            beacon: Beacon::zeroed(0),
            valid: false,
        };
        Self {
            me,
            seed: scenario.seed,
            scenario: scenario.clone(),
            depth,
            max_late,
            slots: vec![empty; robots * depth],
            links: vec![(u64::MAX, bits::EMPTY); LINK_HISTORY.max(depth)],
            ge: vec![(0, false); robots],
            counters: vec![Counters::default(); robots],
            newest_used: vec![None; robots],
            pending: Vec::with_capacity(PENDING),
        }
    }

    /// Records which links into this robot were up at `tick`.
    pub fn set_links(&mut self, tick: u64, row: &RobotBits) {
        let n = self.links.len();
        self.links[(tick % n as u64) as usize] = (tick, *row);
    }

    fn link_up(&self, from: usize, tick: u64) -> bool {
        let n = self.links.len();
        let (t, row) = &self.links[(tick % n as u64) as usize];
        *t == tick && bits::get(row, from)
    }

    fn draw(&self, stream: u64, from: usize, tick: u64) -> f64 {
        rng::uniform(self.seed, stream, from as u64, self.me as u64, tick)
    }

    fn impairment(&self, from: usize, tick: u64) -> Impairment {
        faults::impairment(&self.scenario, from as u32, self.me, tick)
    }

    /// Whether the link model drops beacon `tick` of `from` (Bernoulli, then Gilbert–Elliott).
    fn lost(&mut self, from: usize, tick: u64, imp: &Impairment) -> bool {
        if imp.loss > 0.0 && self.draw(rng::stream::LINK_LOSS, from, tick) < imp.loss {
            return true;
        }
        let [p_gb, p_bg, loss_bad] = imp.ge;
        if p_gb <= 0.0 {
            return false;
        }
        // The chain steps once per send tick; beacons are asked about in tick order, so the
        // state is carried forward from the last tick asked (the good state before any).
        let (mut t, mut bad) = self.ge[from];
        if tick < t {
            (t, bad) = (0, false);
        }
        while t < tick {
            t += 1;
            let u = self.draw(rng::stream::LINK_LOSS ^ 0x6e, from, t);
            bad = if bad { u >= p_bg } else { u < p_gb };
        }
        self.ge[from] = (t, bad);
        bad && self.draw(rng::stream::LINK_LOSS ^ 0x6f, from, tick) < loss_bad
    }

    fn jitter_ticks(&self, from: usize, tick: u64, imp: &Impairment) -> u64 {
        if imp.jitter_ticks == 0 {
            return 0;
        }
        let u = self.draw(rng::stream::LINK_JITTER, from, tick);
        ((u * (imp.jitter_ticks as f64 + 1.0)) as u64).min(imp.jitter_ticks as u64)
    }

    /// Stores a beacon that has already been validated as coming from `from`.
    pub fn store(&mut self, from: usize, beacon: &Beacon) {
        let idx = from * self.depth + (beacon.tick % self.depth as u64) as usize;
        self.slots[idx] = Slot {
            beacon: *beacon,
            valid: true,
        };
        let c = &mut self.counters[from];
        if c.hist.is_empty() {
            c.hist = vec![0; latency::BUCKETS];
        }
        match c.first_seq {
            // A sequence number far below the last one: the sender was restarted.
            Some(first) if beacon.seq + 16 < c.last_seq => {
                c.sent_before += c.last_seq - first + 1;
                c.first_seq = Some(beacon.seq);
                c.last_seq = beacon.seq;
            }
            Some(first) => {
                c.first_seq = Some(first.min(beacon.seq));
                c.last_seq = c.last_seq.max(beacon.seq);
            }
            None => {
                c.first_seq = Some(beacon.seq);
                c.last_seq = beacon.seq;
            }
        }
        c.received += 1;
    }

    /// Forgets the beacons heard from `from` (it is out of range for good).
    pub fn forget(&mut self, from: usize) {
        for s in &mut self.slots[from * self.depth..(from + 1) * self.depth] {
            s.valid = false;
        }
    }

    /// Lockstep: the beacons the controller hears at tick `k`, into `out` (cleared first).
    /// `now_ns` (the monotonic clock) stamps the delivery for the link latency statistics.
    pub fn select_lockstep(
        &mut self,
        k: u64,
        now_ns: u64,
        candidates: &RobotBits,
        out: &mut Vec<Neighbour>,
    ) {
        out.clear();
        for j in bits::iter(candidates) {
            if j == self.me as usize || j * self.depth >= self.slots.len() {
                continue;
            }
            // Oldest first, so that the Gilbert–Elliott chain is asked in tick order and the
            // newest arrival wins. A beacon older than the largest delay plus jitter cannot
            // arrive now: its slot is not read.
            let mut heard: Option<(Beacon, bool)> = None;
            for back in (1..=self.max_late + 1).rev() {
                let Some(m) = k.checked_sub(back) else {
                    continue;
                };
                let slot = self.slots[j * self.depth + (m % self.depth as u64) as usize];
                if !slot.valid || slot.beacon.tick != m {
                    continue;
                }
                let imp = self.impairment(j, m);
                let arrival = m + 1 + imp.delay_ticks as u64 + self.jitter_ticks(j, m, &imp);
                if arrival != k {
                    continue;
                }
                if !self.link_up(j, m) || self.lost(j, m, &imp) {
                    self.counters[j].dropped += 1;
                    continue;
                }
                let dup =
                    imp.duplicate > 0.0 && self.draw(rng::stream::LINK_DUP, j, m) < imp.duplicate;
                heard = Some((slot.beacon, dup));
            }
            if let Some((b, dup)) = heard {
                self.deliver(j, &b, dup, now_ns, out);
            }
        }
    }

    /// Realtime: the newest usable beacon of every neighbour at wall time `now_ns`.
    pub fn select_realtime(
        &mut self,
        now_ns: u64,
        candidates: &RobotBits,
        out: &mut Vec<Neighbour>,
    ) {
        out.clear();
        for j in bits::iter(candidates) {
            if j == self.me as usize || j * self.depth >= self.slots.len() {
                continue;
            }
            let mut best: Option<Beacon> = None;
            for d in 0..self.depth {
                let s = self.slots[j * self.depth + d];
                let stale = self.newest_used[j].is_some_and(|t| s.beacon.tick <= t);
                if !s.valid || stale || best.is_some_and(|b| s.beacon.tick <= b.tick) {
                    continue;
                }
                let imp = self.impairment(j, s.beacon.tick);
                let jitter = if imp.jitter_ms > 0.0 {
                    self.draw(rng::stream::LINK_JITTER, j, s.beacon.tick) * imp.jitter_ms
                } else {
                    0.0
                };
                let delay_ns = ((imp.delay_ms + jitter) * 1e6) as u64;
                if s.beacon.stamp_ns.saturating_add(delay_ns) <= now_ns
                    && self.link_up(j, s.beacon.tick)
                {
                    best = Some(s.beacon);
                }
            }
            let Some(b) = best else { continue };
            // Each beacon meets the loss model once, when it is first the newest usable one.
            let idx = j * self.depth + (b.tick % self.depth as u64) as usize;
            let imp = self.impairment(j, b.tick);
            if self.slots[idx].valid {
                self.slots[idx].valid = false;
                self.newest_used[j] = Some(b.tick);
                if self.lost(j, b.tick, &imp) {
                    self.counters[j].dropped += 1;
                    continue;
                }
                let dup = imp.duplicate > 0.0
                    && self.draw(rng::stream::LINK_DUP, j, b.tick) < imp.duplicate;
                self.deliver(j, &b, dup, now_ns, out);
            }
        }
    }

    fn deliver(
        &mut self,
        j: usize,
        b: &Beacon,
        duplicate: bool,
        now_ns: u64,
        out: &mut Vec<Neighbour>,
    ) {
        let n = neighbour(b);
        out.push(n);
        let c = &mut self.counters[j];
        c.delivered += 1;
        let latency_ns = now_ns.saturating_sub(b.stamp_ns);
        c.max_ns = c.max_ns.max(latency_ns);
        if duplicate {
            out.push(n);
            c.duplicated += 1;
        }
        if self.pending.len() == self.pending.capacity() {
            self.fold();
        }
        self.pending
            .push((j as u32, latency::bucket(latency_ns) as u32));
    }

    /// Counts the pending latencies into their links' histograms.
    fn fold(&mut self) {
        for &(j, b) in &self.pending {
            // Only a stored beacon is delivered, and storing gave its sender a histogram.
            self.counters[j as usize].hist[b as usize] += 1;
        }
        self.pending.clear();
    }

    /// The statistics of every link this robot has heard on, into `out` (cleared first).
    pub fn link_stats(&mut self, out: &mut Vec<LinkStat>) {
        self.fold();
        out.clear();
        for (j, c) in self.counters.iter().enumerate() {
            let Some(first) = c.first_seq else { continue };
            out.push(LinkStat {
                from: j as u32,
                reserved: 0,
                sent: c.sent_before + c.last_seq - first + 1,
                received: c.received,
                delivered: c.delivered,
                dropped: c.dropped,
                duplicated: c.duplicated,
                p50_ns: latency::quantile(&c.hist, 0.5).unwrap_or(0),
                p99_ns: latency::quantile(&c.hist, 0.99).unwrap_or(0),
                max_ns: c.max_ns,
            });
        }
    }
}

fn neighbour(b: &Beacon) -> Neighbour {
    Neighbour {
        id: b.robot,
        tick: b.tick,
        pose: b.pose,
        velocity: b.velocity,
        light: b.light,
        estimate: (b.flags & BEACON_HAS_ESTIMATE != 0).then_some(b.estimate),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(extra: &str) -> Scenario {
        toml::from_str(&format!("name = \"x\"\nduration_s = 1000.0\n{extra}")).unwrap()
    }

    fn beacon(from: u32, tick: u64) -> Beacon {
        Beacon {
            tick,
            seq: tick,
            light: tick as f64,
            ..Beacon::zeroed(from)
        }
    }

    fn all(n: usize) -> RobotBits {
        let mut b = bits::EMPTY;
        for j in 0..n {
            bits::set(&mut b, j, true);
        }
        b
    }

    /// Feeds `ticks` beacons of sender 1 into robot 0's inbox and returns the ticks heard.
    fn heard(s: &Scenario, ticks: u64) -> Vec<(u64, u64)> {
        let mut inbox = Inbox::new(0, s);
        let mut out = Vec::new();
        let mut heard = Vec::new();
        for t in 0..ticks {
            inbox.set_links(t, &all(2));
            inbox.select_lockstep(t, t * 10, &all(2), &mut out);
            heard.extend(out.iter().map(|n| (t, n.tick)));
            inbox.store(1, &beacon(1, t));
        }
        heard
    }

    #[test]
    fn lockstep_hears_exactly_the_beacons_of_tick_k_minus_one_minus_delay() {
        let s = scenario("[robots]\ncount = 3\n[comms]\ndelay_ticks = 2");
        let mut inbox = Inbox::new(0, &s);
        for t in 0..10 {
            inbox.set_links(t, &all(3));
            inbox.store(1, &beacon(1, t));
            inbox.store(2, &beacon(2, t));
        }
        let mut out = Vec::new();
        inbox.select_lockstep(9, 0, &all(3), &mut out);
        assert_eq!(
            out.iter().map(|n| (n.id, n.tick)).collect::<Vec<_>>(),
            vec![(1, 6), (2, 6)]
        );
        inbox.select_lockstep(2, 0, &all(3), &mut out);
        assert!(out.is_empty(), "nothing from before tick 0");
    }

    #[test]
    fn a_link_that_was_down_when_the_beacon_was_sent_drops_it() {
        let s = scenario("[robots]\ncount = 3");
        let mut inbox = Inbox::new(0, &s);
        let mut row = all(3);
        bits::set(&mut row, 2, false);
        inbox.set_links(4, &row);
        inbox.store(1, &beacon(1, 4));
        inbox.store(2, &beacon(2, 4));
        let mut out = Vec::new();
        inbox.select_lockstep(5, 0, &all(3), &mut out);
        assert_eq!(out.iter().map(|n| n.id).collect::<Vec<_>>(), vec![1]);
        let mut stats = Vec::new();
        inbox.link_stats(&mut stats);
        assert_eq!(stats.iter().find(|l| l.from == 2).unwrap().dropped, 1);
    }

    #[test]
    fn seeded_loss_drops_the_configured_share_the_same_way_every_time() {
        let s = scenario("[robots]\ncount = 2\n[comms]\nloss = 0.3");
        let a = heard(&s, 10_000);
        assert_eq!(a, heard(&s, 10_000));
        assert!((6800..7200).contains(&a.len()), "{}", a.len());
    }

    #[test]
    fn jitter_spreads_arrivals_and_never_hears_a_beacon_early() {
        let s = scenario(
            "[robots]\ncount = 2\n[[faults]]\nkind = \"link\"\nfrom_s = 0.0\ndelay_ticks = 1\njitter_ticks = 3",
        );
        let h = heard(&s, 2000);
        let lags: Vec<u64> = h.iter().map(|(t, m)| t - m).collect();
        assert!(
            lags.iter().all(|&l| (2..=5).contains(&l)),
            "lags {:?}",
            &lags[..10]
        );
        assert!(lags.iter().any(|&l| l == 2) && lags.iter().any(|&l| l == 5));
    }

    #[test]
    fn gilbert_elliott_losses_come_in_bursts() {
        let s = scenario(
            "[robots]\ncount = 2\n[[faults]]\nkind = \"link\"\nfrom_s = 0.0\nge_p_good_bad = 0.05\nge_p_bad_good = 0.2\nge_loss_bad = 1.0",
        );
        let h = heard(&s, 20_000);
        let got: std::collections::HashSet<u64> = h.iter().map(|(_, m)| *m).collect();
        let lost: Vec<u64> = (0..19_999).filter(|m| !got.contains(m)).collect();
        // Stationary bad share: p_gb / (p_gb + p_bg) = 0.2.
        let share = lost.len() as f64 / 19_999.0;
        assert!((share - 0.2).abs() < 0.03, "{share}");
        let runs = lost.windows(2).filter(|w| w[1] != w[0] + 1).count() + 1;
        let mean_burst = lost.len() as f64 / runs as f64;
        assert!(
            mean_burst > 3.0,
            "losses come in bursts of ~1/p_bg = 5: {mean_burst}"
        );
    }

    #[test]
    fn duplication_delivers_a_beacon_twice_and_counts_it() {
        let s = scenario("[robots]\ncount = 2\n[comms]\nduplicate = 1.0");
        let h = heard(&s, 10);
        assert_eq!(h.len(), 18, "ticks 1..9 each hear their beacon twice");
    }

    #[test]
    fn link_stats_count_what_was_sent_received_and_delivered() {
        let s = scenario("[robots]\ncount = 2\n[comms]\nloss = 0.5");
        let mut inbox = Inbox::new(0, &s);
        let mut out = Vec::new();
        for t in 0..1000u64 {
            inbox.set_links(t, &all(2));
            inbox.select_lockstep(t, t * 10, &all(2), &mut out);
            if t % 10 != 3 {
                let mut b = beacon(1, t);
                b.stamp_ns = t * 10;
                inbox.store(1, &b);
            }
        }
        let mut stats = Vec::new();
        inbox.link_stats(&mut stats);
        let l = stats[0];
        assert_eq!(l.sent, 1000);
        assert_eq!(l.received, 900);
        assert_eq!(
            l.delivered + l.dropped,
            899,
            "the last beacon is not due yet"
        );
        // Delivered one tick (10 ns of the test's clock) after it was stamped.
        assert!(l.p50_ns >= 9 && l.p50_ns <= 11 && l.max_ns == 10, "{l:?}");
    }

    /// The latencies wait in a buffer before they reach their link's histogram: over more
    /// deliveries than it holds, from two senders with different latencies, the quantiles are
    /// those of the whole histogram, asked at any time.
    #[test]
    fn link_latency_quantiles_are_those_of_every_delivered_beacon() {
        let s = scenario("[robots]\ncount = 3");
        let mut inbox = Inbox::new(0, &s);
        let mut out = Vec::new();
        let mut reference = [vec![0u64; latency::BUCKETS], vec![0u64; latency::BUCKETS]];
        let lat = |j: u64, m: u64| 1_000 + j * 40_000 + (m * 7_919) % 100_000;
        let ticks = PENDING as u64 * 3 / 2;
        let mut stats = Vec::new();
        for t in 0..ticks {
            inbox.set_links(t, &all(3));
            let now = 1_000_000 * t;
            inbox.select_lockstep(t, now, &all(3), &mut out);
            for n in &out {
                let j = n.id as u64;
                reference[j as usize - 1][latency::bucket(lat(j, n.tick))] += 1;
            }
            for j in 1..3u64 {
                let mut b = beacon(j as u32, t);
                // Stamped so that it is delivered `lat` after, at the next tick.
                b.stamp_ns = 1_000_000 * (t + 1) - lat(j, t);
                inbox.store(j as usize, &b);
            }
            if t == PENDING as u64 / 3 || t + 1 == ticks {
                inbox.link_stats(&mut stats);
                for (l, h) in stats.iter().zip(&reference) {
                    assert_eq!(l.delivered, h.iter().sum::<u64>());
                    assert_eq!(Some(l.p50_ns), latency::quantile(h, 0.5), "{l:?}");
                    assert_eq!(Some(l.p99_ns), latency::quantile(h, 0.99), "{l:?}");
                }
            }
        }
        assert_eq!(stats.len(), 2);
        assert!(stats[0].p50_ns < stats[1].p50_ns, "{stats:?}");
        assert!(stats[1].delivered > PENDING as u64, "{stats:?}");
    }

    #[test]
    fn realtime_takes_the_newest_beacon_old_enough_once() {
        let s = scenario("mode = \"realtime\"\n[robots]\ncount = 2\n[comms]\ndelay_ms = 0.0001");
        let mut inbox = Inbox::new(0, &s);
        for t in 0..3 {
            inbox.set_links(t, &all(2));
            let mut b = beacon(1, t);
            b.stamp_ns = 1000 + t * 50;
            inbox.store(1, &b);
        }
        let mut out = Vec::new();
        inbox.select_realtime(1160, &all(2), &mut out);
        assert_eq!(out[0].tick, 1, "tick 2 (stamp 1100) is not 100 ns old yet");
        inbox.select_realtime(1160, &all(2), &mut out);
        assert!(out.is_empty(), "a beacon is delivered once");
    }
}
