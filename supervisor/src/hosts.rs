//! The supervisor's side of the other hosts: per host, its agent's order and report ports,
//! the scenario hand-over, the reliable order stream, heartbeats, the link's round trip, and
//! the agent's death (silence).
//!
//! The protocol (payloads in `ipc_types::agent`): the supervisor beats every
//! `BEAT_EVERY_MS`; once the agent is heard, the supervisor sends it the resolved scenario
//! until the agent's beat says it holds it; acting orders (spawn, signal, end) carry sequence
//! numbers and are resent until the agent's beat acknowledges them. An agent silent for longer
//! than the silence limit is lost: its robots are dead for good (they are not moved).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::agent::{
    AgentOrder, AgentReport, ScenarioHeader, AGENT_HAS_SCENARIO, BEAT_EVERY_MS, ORDER_BEAT,
    ORDER_END, ORDER_SIGNAL, ORDER_SPAWN, REPORT_BEAT, REPORT_BYE, REPORT_EXITED,
    REPORT_SPAWN_FAILED,
};
use ipc_types::clock::monotonic_ns;
use ipc_types::ids::{HostName, RunId};
use ipc_types::latency;
use ipc_types::services::{self, Ipc};

/// What a host's agent said (or its silence said) since the last look.
#[derive(Debug, Clone)]
pub enum News {
    /// Robot `robot`'s process (that incarnation) ended.
    Exited {
        robot: u32,
        success: bool,
        how: String,
    },
    /// Robot `robot` could not be started there.
    SpawnFailed { robot: u32 },
    /// The agent fell silent: the host is lost.
    Lost,
}

/// One other host of the run.
pub struct HostLink {
    /// Its name.
    pub name: HostName,
    /// The robots it runs.
    pub robots: Vec<u32>,
    order: Publisher<Ipc, AgentOrder, ()>,
    order_wake: Notifier<Ipc>,
    reports: Subscriber<Ipc, AgentReport, ()>,
    scenario: Publisher<Ipc, [u8], ScenarioHeader>,
    /// When the agent was last heard.
    pub last_heard: Option<Instant>,
    /// The agent holds the scenario.
    pub has_scenario: bool,
    next_seq: u64,
    unacked: VecDeque<AgentOrder>,
    last_resend: Instant,
    last_beat: Option<Instant>,
    last_scenario: Option<Instant>,
    /// The agent fell silent.
    pub lost: bool,
    /// The agent said goodbye.
    pub bye: bool,
    /// Half round trips of the beats, ns (the link's latency on the supervisor's clock).
    pub rtt_half: Vec<u64>,
    rtt_max: u64,
}

impl HostLink {
    /// Opens the ports of host `name`'s agent on the supervisor's node.
    pub fn open(node: &Node<Ipc>, run: &RunId, name: HostName, robots: Vec<u32>) -> Result<Self> {
        let (order, order_event) = services::open_order(node, run, &name)?;
        let order = order
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("order publisher: {e:?}"))?;
        let order_wake = order_event
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("order notifier: {e:?}"))?;
        let reports = services::open_report(node, run, &name)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("report subscriber: {e:?}"))?;
        let scenario = services::open_scenario(node, run, &name)?
            .publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("scenario publisher: {e:?}"))?;
        Ok(Self {
            name,
            robots,
            order,
            order_wake,
            reports,
            scenario,
            last_heard: None,
            has_scenario: false,
            next_seq: 1,
            unacked: VecDeque::new(),
            last_resend: Instant::now(),
            last_beat: None,
            last_scenario: None,
            lost: false,
            bye: false,
            rtt_half: vec![0; latency::BUCKETS],
            rtt_max: 0,
        })
    }

    fn send(&self, o: AgentOrder) {
        if let Err(e) = self.order.send_copy(o) {
            tracing::warn!("host {}: cannot send an order: {e:?}", self.name);
        }
        let _ = self.order_wake.notify();
    }

    fn queue(&mut self, mut o: AgentOrder) {
        o.seq = self.next_seq;
        self.next_seq += 1;
        self.send(o);
        self.unacked.push_back(o);
    }

    /// Orders robot `robot`'s `incarnation`-th start.
    pub fn spawn(&mut self, robot: u32, incarnation: u32) {
        self.queue(AgentOrder {
            robot,
            incarnation,
            ..AgentOrder::new(ORDER_SPAWN)
        });
    }

    /// Orders `signal` to robot `robot`'s process.
    pub fn signal(&mut self, robot: u32, signal: i32) {
        self.queue(AgentOrder {
            robot,
            signal,
            ..AgentOrder::new(ORDER_SIGNAL)
        });
    }

    /// Orders the end of the run.
    pub fn end(&mut self) {
        self.queue(AgentOrder::new(ORDER_END));
    }

    /// Beats, hands over the scenario, resends, reads the reports; what happened goes to `news`.
    pub fn tend(&mut self, scenario_text: &str, silence: Duration, news: &mut Vec<News>) {
        let now = Instant::now();
        if self
            .last_beat
            .is_none_or(|t| now.duration_since(t) >= Duration::from_millis(BEAT_EVERY_MS))
        {
            self.last_beat = Some(now);
            self.send(AgentOrder {
                stamp_ns: monotonic_ns(),
                ..AgentOrder::new(ORDER_BEAT)
            });
        }
        while let Ok(Some(s)) = self.reports.receive() {
            let r = *s.payload();
            if r.validate().is_err() {
                tracing::warn!("host {}: rejected a malformed report", self.name);
                continue;
            }
            self.last_heard = Some(Instant::now());
            while self.unacked.front().is_some_and(|o| o.seq <= r.acked) {
                self.unacked.pop_front();
            }
            match r.kind {
                REPORT_BEAT => {
                    self.has_scenario = r.flags & AGENT_HAS_SCENARIO != 0;
                    let t = monotonic_ns();
                    if r.echo_stamp_ns != 0 && r.echo_stamp_ns <= t {
                        let half = (t - r.echo_stamp_ns).saturating_sub(r.echo_hold_ns) / 2;
                        self.rtt_half[latency::bucket(half)] += 1;
                        self.rtt_max = self.rtt_max.max(half);
                    }
                }
                REPORT_EXITED => news.push(News::Exited {
                    robot: r.robot,
                    success: r.code == 0 && r.signal == 0,
                    how: if r.signal != 0 {
                        format!("killed by signal {} on host {}", r.signal, self.name)
                    } else {
                        format!("exited with code {} on host {}", r.code, self.name)
                    },
                }),
                REPORT_SPAWN_FAILED => news.push(News::SpawnFailed { robot: r.robot }),
                REPORT_BYE => self.bye = true,
                _ => {}
            }
        }
        if self.last_heard.is_some()
            && !self.has_scenario
            && self
                .last_scenario
                .is_none_or(|t| t.elapsed() >= Duration::from_millis(200))
        {
            self.last_scenario = Some(Instant::now());
            self.send_scenario(scenario_text);
        }
        if !self.unacked.is_empty() && self.last_resend.elapsed() >= Duration::from_millis(200) {
            self.last_resend = Instant::now();
            for o in self.unacked.clone() {
                self.send(o);
            }
        }
        if !self.lost && !self.bye && self.last_heard.is_some_and(|t| t.elapsed() > silence) {
            self.lost = true;
            news.push(News::Lost);
        }
    }

    fn send_scenario(&self, text: &str) {
        let bytes = text.as_bytes();
        match self.scenario.loan_slice_uninit(bytes.len()) {
            Ok(sample) => {
                let mut sample = sample.write_from_slice(bytes);
                *sample.user_header_mut() = ScenarioHeader {
                    version: ipc_types::SCHEMA_VERSION,
                    len: bytes.len() as u32,
                };
                let _ = sample.send();
            }
            Err(e) => tracing::warn!("host {}: cannot send the scenario: {e:?}", self.name),
        }
    }

    /// The link's latency (half the beats' round trip) as a histogram and its maximum.
    pub fn rtt(&self) -> (&[u64], u64) {
        (&self.rtt_half, self.rtt_max)
    }
}
