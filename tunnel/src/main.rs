//! `fleet-tunnel`: the bridge between the hosts of one run — iceoryx2's link tunnel over Zenoh
//! (`iceoryx2-link-tunnel` with the Zenoh carrier, 0.10), embedded the way upstream's
//! `iox2-link-tunnel-zenoh` embeds it, restricted to the run's own services.
//!
//! ```text
//! fleet-tunnel --run <id> [--host <name>] --robots <n> (--listen <endpoint> | --connect <endpoint>)…
//! ```
//!
//! It joins the iceoryx2 system of the run's part on this host (the prefix
//! `ipc_types::services::prefix(run, host)`, with the fleet's `Config`, so that every service the
//! tunnel mirrors is created with the fleet's per-service limits), opens a Zenoh peer session
//! on the given endpoints only (multicast and gossip scouting off), and bridges every
//! publish-subscribe and event service whose name matches `fleet/<run>/*`. Nothing else crosses:
//! the tunnel 0.10 carries neither blackboards nor request-response nor node liveness.
//!
//! It stops on SIGTERM/SIGINT, and when its parent (the supervisor or the agent that started it)
//! is gone. Upstream marks the link a prototype that trusts the joined systems and the network
//! between them (docs/multihost.md).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_backend::AllowList;
use iceoryx2_link_tunnel::Tunnel;
use ipc_types::ids::{HostName, RunId};
use ipc_types::{lifecycle, services};

/// The tunnel between the hosts of one fleet run.
#[derive(Debug, Parser)]
#[command(name = "fleet-tunnel")]
struct Cli {
    /// The run whose services are bridged (only `fleet/<run>/*`).
    #[arg(long)]
    run: RunId,
    /// This host's name in the run; omitted on the host that runs the world and the supervisor.
    #[arg(long)]
    host: Option<HostName>,
    /// The run's fleet size (sets the per-service limits of mirrored services).
    #[arg(long)]
    robots: usize,
    /// Zenoh endpoint to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. `tcp/10.0.0.1:7447` (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// Polling period for discovery and propagation, ms; the tunnel also wakes whenever the
    /// peer has sent something.
    #[arg(long, default_value_t = 1)]
    poll_ms: u64,
    /// Period of service discovery (new and gone services on either side), ms.
    #[arg(long, default_value_t = 50)]
    discover_ms: u64,
    /// Period of service discovery once the run's services on this host have not changed for
    /// a while, ms.
    #[arg(long, default_value_t = 1000)]
    settled_discover_ms: u64,
}

/// How long the run's services must stay unchanged (and the tunnel must have run) before
/// discovery slows to `--settled-discover-ms`.
const SETTLE: Duration = Duration::from_secs(3);

/// How many service files of `prefix` this host's iceoryx2 root holds (a cheap directory
/// listing on tmpfs, unlike a discovery).
fn local_services(prefix: &str) -> usize {
    let dir = std::path::Path::new(services::IOX_ROOT).join("services");
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .count()
        })
        .unwrap_or(0)
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|e| format!("{e:?}")).collect();
    format!("[{}]", quoted.join(","))
}

fn zenoh_config(cli: &Cli) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(&mut c, "listen/endpoints", &json_list(&cli.listen))?;
    set(&mut c, "connect/endpoints", &json_list(&cli.connect))?;
    // Keep trying the peer for as long as the tunnel lives (the other host may start later).
    set(&mut c, "connect/timeout_ms", "-1")?;
    set(&mut c, "connect/exit_on_failure", "false")?;
    set(&mut c, "listen/exit_on_failure", "true")?;
    Ok(c)
}

/// The tunnel 0.10 creates every mirror (a service the peer offers and this host does not have
/// yet) with the *defaults* of its `Config`, not the original's settings. A fleet process that
/// opens the mirror afterwards asks for its own settings (`services::pubsub`): at least its
/// buffer, two borrowed samples, safe overflow. So the defaults here are what every per-robot
/// fleet service asks for (the agent and recorder services are created by their owners before
/// the tunnel starts, on their own host).
fn mirror_config(mut cfg: iceoryx2::config::Config) -> iceoryx2::config::Config {
    let ps = &mut cfg.defaults.publish_subscribe;
    let buffer = [
        services::SENSE_QOS,
        services::CMD_QOS,
        services::BEACON_QOS,
        services::STATS_QOS,
        services::LINKS_QOS,
    ]
    .iter()
    .map(|q| q.buffer)
    .max()
    .unwrap_or(4);
    ps.subscriber_max_buffer_size = ps.subscriber_max_buffer_size.max(buffer);
    ps.subscriber_max_borrowed_samples = ps.subscriber_max_borrowed_samples.max(2);
    ps.enable_safe_overflow = true;
    cfg
}

type ZenohTunnel = Link<ipc::Service, Tunnel<ZenohCarrier>>;

fn run(cli: &Cli) -> anyhow::Result<()> {
    let cfg = mirror_config(services::config(&cli.run, cli.host.as_ref(), cli.robots));
    let node = NodeBuilder::new()
        .name(&services::tunnel_node_name(&cli.run))
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("cannot create the tunnel's node: {e:?}"))?;
    let carrier = ZenohCarrier::create(zenoh_config(cli)?)
        .map_err(|e| anyhow::anyhow!("cannot open the zenoh session: {e:?}"))?;
    let allow = AllowList::new(&[services::run_pattern(&cli.run)]);
    let mut tunnel: ZenohTunnel = Link::new(node, Tunnel::new(carrier, &cfg))
        .with_filter(move |name: &ServiceName| allow.admits(name.as_str()));
    let wake = tunnel
        .listener()
        .map_err(|e| anyhow::anyhow!("cannot create the tunnel's wake listener: {e:?}"))?;
    let parent = lifecycle::ParentWatch::new();
    let poll = Duration::from_millis(cli.poll_ms.max(1));
    // Discovery lists every service of the machine's iceoryx2 root and reads the details of
    // every node attached to each: far dearer than propagation (a pass over a 7-robot run's
    // services took milliseconds, during which nothing crossed), so it runs every
    // `discover_ms` only while the run's services are still changing — the first seconds,
    // or when this host's set of service files of the run changed lately — and every
    // `settled_discover_ms` once they have settled (a restarted robot reopens the services
    // its predecessor had, which stay bridged). Propagation runs at every wake.
    let prefix = services::prefix(&cli.run, cli.host.as_ref());
    let fast = Duration::from_millis(cli.discover_ms.max(1));
    let settled = Duration::from_millis(cli.settled_discover_ms.max(cli.discover_ms).max(1));
    let started = Instant::now();
    let mut local = local_services(&prefix);
    let mut last_change = Instant::now();
    let mut last_discovery: Option<Instant> = None;
    // The tunnel wakes when the peer sent something (the link's listener) and every `poll` to
    // see what the local processes published, through a WaitSet: its interval is a timer with
    // microsecond resolution. A listener's own timed wait (SO_RCVTIMEO) is rounded up to the
    // kernel's tick, so on a 250 Hz kernel a 1 ms wait took 8 ms, and every hop across the
    // tunnel waited that long.
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("cannot create the tunnel's wait set: {e:?}"))?;
    let _interval = waitset
        .attach_interval(poll)
        .map_err(|e| anyhow::anyhow!("cannot attach the polling interval: {e:?}"))?;
    let _peer = waitset
        .attach_notification(&wake)
        .map_err(|e| anyhow::anyhow!("cannot attach the wake listener: {e:?}"))?;
    let mut turn = || {
        let every = if started.elapsed() < SETTLE || last_change.elapsed() < SETTLE {
            fast
        } else {
            settled
        };
        if last_discovery.is_none_or(|t| t.elapsed() >= fast) {
            let now = local_services(&prefix);
            if now != local {
                local = now;
                last_change = Instant::now();
            }
        }
        if last_discovery.is_none_or(|t| t.elapsed() >= every || last_change > t) {
            if let Err(e) = tunnel.discover() {
                tracing_warn(&format!("discovery failed: {e}"));
            }
            last_discovery = Some(Instant::now());
        }
        if let Err(e) = tunnel.propagate() {
            tracing_warn(&format!("propagation failed: {e}"));
        }
    };
    while !lifecycle::termination_requested() && !parent.gone() {
        turn();
        let _ = waitset.wait_and_process_once(|_| {
            let _ = wake.try_wait(|_| {});
            CallbackProgression::Continue
        });
    }
    Ok(())
}

fn tracing_warn(msg: &str) {
    if std::env::var_os("FLEET_TUNNEL_VERBOSE").is_some() {
        eprintln!("fleet-tunnel: {msg}");
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    lifecycle::install_termination_handler();
    set_log_level_from_env_or(LogLevel::Error);
    if cli.listen.is_empty() && cli.connect.is_empty() {
        eprintln!("fleet-tunnel: give --listen or --connect (or both)");
        return ExitCode::from(2);
    }
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fleet-tunnel: run {}: {e:#}", cli.run);
            ExitCode::from(1)
        }
    }
}
