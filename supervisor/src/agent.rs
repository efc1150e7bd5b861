//! `fleet agent`: the supervisor's hands on another host.
//!
//! ```text
//! fleet agent --connect tcp/<home-address>:<port> --run <run-id> --host <name>
//! ```
//!
//! It cleans what dead runs left on this host, takes the lock of its prefix
//! (`services::prefix(run, Some(host))`), starts the run's tunnel to the home host
//! (`fleet-tunnel --connect …`), and then does what the supervisor orders over
//! `host/<name>/order`: start a robot (with the resolved scenario the supervisor sent over
//! `host/<name>/scenario`), signal one (kill, pause, continue), end. It reports every robot
//! that exits and beats every [`BEAT_EVERY_MS`] on `host/<name>/report`.
//!
//! It leaves nothing behind: at the end of the run, when the supervisor falls silent (the
//! supervisor or the link is gone), when its tunnel dies, or on SIGTERM/SIGINT it stops its
//! robots, stops the tunnel, removes its prefix's files and its scenario copy, and exits. Its
//! robots and its tunnel also die with it if it is SIGKILLed (`PR_SET_PDEATHSIG`); the next
//! `fleet` start on this host (agent or run) removes the shared memory they leave.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::agent::{
    AgentOrder, AgentReport, ScenarioHeader, AGENT_HAS_SCENARIO, BEAT_EVERY_MS, MAX_SCENARIO_BYTES,
    ORDER_BEAT, ORDER_END, ORDER_SIGNAL, ORDER_SPAWN, REPORT_BEAT, REPORT_BYE, REPORT_EXITED,
    REPORT_SPAWN_FAILED,
};
use ipc_types::clock::monotonic_ns;
use ipc_types::ids::{HostName, RunId};
use ipc_types::lifecycle;
use ipc_types::scenario::Scenario;
use ipc_types::services::{self, Ipc};

use crate::children::{self, ChildProc, Role};
use crate::cleanup;

/// How `fleet agent` was started.
#[derive(Debug, Clone)]
pub struct AgentArgs {
    /// Zenoh endpoint of the home host's tunnel.
    pub connect: String,
    /// The run to join.
    pub run: RunId,
    /// This host's name in the run.
    pub host: HostName,
    /// How long to wait for the supervisor's first word.
    pub join_timeout: Duration,
}

/// Silence of the supervisor after which the agent takes it (or the link) for gone, until
/// the scenario says otherwise.
const DEFAULT_SILENCE: Duration = Duration::from_secs(5);

struct Ports {
    _node: Node<Ipc>,
    orders: Subscriber<Ipc, AgentOrder, ()>,
    wake: Listener<Ipc>,
    reports: Publisher<Ipc, AgentReport, ()>,
    scenario: Subscriber<Ipc, [u8], ScenarioHeader>,
}

impl Ports {
    fn open(run: &RunId, host: &HostName) -> Result<Ports> {
        let cfg = services::config(run, Some(host), 0);
        let node = NodeBuilder::new()
            .name(&services::agent_node_name(run, host))
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow!("cannot create the agent's iceoryx2 node: {e:?}"))?;
        let (order, order_event) = services::open_order(&node, run, host)?;
        let orders = order
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("order subscriber: {e:?}"))?;
        let wake = order_event
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("order listener: {e:?}"))?;
        let reports = services::open_report(&node, run, host)?
            .publisher_builder()
            .backpressure_strategy(services::BACKPRESSURE)
            .create()
            .map_err(|e| anyhow!("report publisher: {e:?}"))?;
        let scenario = services::open_scenario(&node, run, host)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("scenario subscriber: {e:?}"))?;
        Ok(Ports {
            _node: node,
            orders,
            wake,
            reports,
            scenario,
        })
    }

    fn report(&self, r: AgentReport) {
        if let Err(e) = self.reports.send_copy(r) {
            tracing::warn!("cannot send a report: {e:?}");
        }
    }
}

struct Robot {
    id: u32,
    incarnation: u32,
    proc: ChildProc,
}

/// Runs the agent until the run ends or the supervisor goes; the exit code.
pub fn run(args: &AgentArgs) -> ExitCode {
    match run_inner(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("fleet agent: host {} of run {}: {e:#}", args.host, args.run);
            ExitCode::from(1)
        }
    }
}

fn run_inner(args: &AgentArgs) -> Result<ExitCode> {
    cleanup::remove_dead_agent_dirs();
    cleanup::remove_dead_runs_logged();
    let prefix = services::prefix(&args.run, Some(&args.host));
    let lock = cleanup::RunLock::acquire(&prefix).with_context(|| {
        format!(
            "host {} of run {} has a live agent here already",
            args.host, args.run
        )
    })?;
    let dir = std::env::temp_dir().join(format!("fleet-agent-{}-{}", args.run, args.host));
    std::fs::create_dir_all(&dir)?;
    let scenario_path = dir.join("scenario.toml");

    let ports = Ports::open(&args.run, &args.host)?;
    let mut tunnel = children::spawn(
        Role::Tunnel,
        &children::tunnel_bin(),
        &[
            "--run".into(),
            args.run.to_string(),
            "--host".into(),
            args.host.to_string(),
            "--robots".into(),
            ipc_types::MAX_ROBOTS.to_string(),
            "--connect".into(),
            args.connect.clone(),
        ],
    )?;
    eprintln!(
        "fleet agent: host {} of run {}: connecting to {}",
        args.host, args.run, args.connect
    );

    let mut a = Agent {
        args,
        ports: &ports,
        scenario_path: scenario_path.clone(),
        scenario: None,
        robots: Vec::new(),
        acked: 0,
        started: Instant::now(),
        last_heard: None,
        echo: None,
        last_beat: None,
        silence: DEFAULT_SILENCE,
        ended: false,
    };
    let why = a.serve(&mut tunnel);
    a.stop_robots();
    ports.report(AgentReport {
        acked: a.acked,
        ..AgentReport::new(REPORT_BYE)
    });
    // Give the tunnel a moment to carry the goodbye (it is a courtesy: the supervisor copes
    // with silence), then stop it.
    if why.is_none() {
        let until = Instant::now() + Duration::from_millis(300);
        while Instant::now() < until && tunnel.poll_exit().is_none() {
            services::wait_for_notification(&ports.wake, Duration::from_millis(20));
        }
    }
    tunnel.signal(libc::SIGTERM);
    children::stop_all(std::slice::from_mut(&mut tunnel), Duration::from_secs(2));
    drop(a);
    drop(ports);
    cleanup::remove_prefix(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
    drop(lock);
    match why {
        None => {
            eprintln!("fleet agent: host {}: the run is over", args.host);
            Ok(ExitCode::SUCCESS)
        }
        Some(why) => {
            eprintln!("fleet agent: host {}: {why}; robots stopped", args.host);
            Ok(ExitCode::from(1))
        }
    }
}

struct Agent<'a> {
    args: &'a AgentArgs,
    ports: &'a Ports,
    scenario_path: PathBuf,
    scenario: Option<Scenario>,
    robots: Vec<Robot>,
    acked: u64,
    started: Instant,
    last_heard: Option<Instant>,
    /// The last supervisor beat: its stamp, and when it arrived here (ns).
    echo: Option<(u64, u64)>,
    last_beat: Option<Instant>,
    silence: Duration,
    ended: bool,
}

impl Agent<'_> {
    /// Serves orders until the end; `None` for a clean end, else why it stopped.
    fn serve(&mut self, tunnel: &mut ChildProc) -> Option<String> {
        loop {
            services::wait_for_notification(&self.ports.wake, Duration::from_millis(20));
            if lifecycle::termination_requested() {
                return Some("interrupted (SIGINT or SIGTERM)".into());
            }
            if let Some(status) = tunnel.poll_exit() {
                return Some(format!("the tunnel {}", children::describe(status)));
            }
            self.take_scenario();
            self.take_orders();
            self.reap();
            self.beat();
            if self.ended {
                return None;
            }
            match self.last_heard {
                None if self.started.elapsed() > self.args.join_timeout => {
                    return Some(format!(
                        "no word from the supervisor within {} s",
                        self.args.join_timeout.as_secs()
                    ))
                }
                Some(t) if t.elapsed() > self.silence => {
                    return Some(format!(
                        "the supervisor has been silent for {:.1} s (it or the link is gone)",
                        t.elapsed().as_secs_f64()
                    ))
                }
                _ => {}
            }
        }
    }

    fn take_scenario(&mut self) {
        while let Ok(Some(s)) = self.ports.scenario.receive() {
            if self.scenario.is_some() {
                continue;
            }
            let h = *s.user_header();
            let bytes = s.payload();
            if h.version != ipc_types::SCHEMA_VERSION
                || h.len as usize != bytes.len()
                || bytes.len() > MAX_SCENARIO_BYTES
            {
                tracing::warn!("rejected a malformed scenario");
                continue;
            }
            let Ok(text) = std::str::from_utf8(bytes) else {
                tracing::warn!("rejected a scenario that is not UTF-8");
                continue;
            };
            let scenario: Scenario = match toml::from_str(text) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("rejected a scenario that does not parse: {e}");
                    continue;
                }
            };
            if let Err(e) = std::fs::write(&self.scenario_path, text) {
                tracing::warn!("cannot write {}: {e}", self.scenario_path.display());
                continue;
            }
            self.silence = Duration::from_secs_f64(
                (scenario.supervisor.lockstep_timeout_s * 2.0 + 2.0).max(3.0),
            );
            self.scenario = Some(scenario);
        }
    }

    fn take_orders(&mut self) {
        while let Ok(Some(s)) = self.ports.orders.receive() {
            let o = *s.payload();
            if o.validate().is_err() {
                tracing::warn!("rejected a malformed order");
                continue;
            }
            self.last_heard = Some(Instant::now());
            if o.kind == ORDER_BEAT {
                self.echo = Some((o.stamp_ns, monotonic_ns()));
                continue;
            }
            // Exactly once, in order: the supervisor resends until acknowledged.
            if o.seq != self.acked + 1 {
                continue;
            }
            match o.kind {
                ORDER_SPAWN => {
                    if self.scenario.is_none() {
                        // Not before the scenario: leave it unacknowledged; it comes again.
                        continue;
                    }
                    self.spawn(o.robot, o.incarnation);
                }
                ORDER_SIGNAL => {
                    if let Some(r) = self
                        .robots
                        .iter()
                        .rev()
                        .find(|r| r.id == o.robot && !r.proc.exited())
                    {
                        r.proc.signal(o.signal);
                    }
                }
                ORDER_END => self.ended = true,
                _ => {}
            }
            self.acked = o.seq;
        }
    }

    fn spawn(&mut self, i: u32, incarnation: u32) {
        let args = children::robot_args(&self.args.run, i, &self.scenario_path, incarnation);
        match children::spawn(
            Role::Robot(i),
            &children::bin_dir().join("fleet-robot"),
            &args,
        ) {
            Ok(proc) => self.robots.push(Robot {
                id: i,
                incarnation,
                proc,
            }),
            Err(e) => {
                tracing::warn!("cannot start robot {i}: {e:#}");
                self.ports.report(AgentReport {
                    robot: i,
                    incarnation,
                    acked: self.acked,
                    ..AgentReport::new(REPORT_SPAWN_FAILED)
                });
            }
        }
    }

    fn reap(&mut self) {
        use std::os::unix::process::ExitStatusExt;
        for r in &mut self.robots {
            if let Some(status) = r.proc.poll_exit() {
                self.ports.report(AgentReport {
                    robot: r.id,
                    incarnation: r.incarnation,
                    code: status.code().unwrap_or(-1),
                    signal: status.signal().unwrap_or(0),
                    acked: self.acked,
                    ..AgentReport::new(REPORT_EXITED)
                });
            }
        }
    }

    fn beat(&mut self) {
        if self
            .last_beat
            .is_some_and(|t| t.elapsed() < Duration::from_millis(BEAT_EVERY_MS))
        {
            return;
        }
        self.last_beat = Some(Instant::now());
        let (echo_stamp_ns, echo_hold_ns) = match self.echo.take() {
            Some((stamp, got)) => (stamp, monotonic_ns().saturating_sub(got)),
            None => (0, 0),
        };
        self.ports.report(AgentReport {
            acked: self.acked,
            echo_stamp_ns,
            echo_hold_ns,
            flags: if self.scenario.is_some() {
                AGENT_HAS_SCENARIO
            } else {
                0
            },
            ..AgentReport::new(REPORT_BEAT)
        });
    }

    /// SIGTERM (after SIGCONT, for paused ones) to every robot, then SIGKILL after a grace.
    fn stop_robots(&mut self) {
        for r in &self.robots {
            r.proc.signal(libc::SIGCONT);
            r.proc.signal(libc::SIGTERM);
        }
        let mut procs: Vec<ChildProc> = self.robots.drain(..).map(|r| r.proc).collect();
        children::stop_all(&mut procs, Duration::from_secs(3));
    }
}
