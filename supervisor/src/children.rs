//! Starting, watching and stopping the world and robot processes.
//!
//! Every child gets `PR_SET_PDEATHSIG = SIGKILL`, so the kernel kills it the moment the
//! supervisor's thread that spawned it dies — however the supervisor goes, SIGKILL included —
//! and its own process group, so that a Ctrl-C at the terminal reaches only the supervisor,
//! which then shuts the fleet down in order and writes what it recorded.

use std::io;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Which process a child is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The world.
    World,
    /// Robot i.
    Robot(u32),
    /// A whole `fleet run` of a sweep, for this seed.
    Run(u64),
    /// The run's tunnel to the other hosts (`fleet-tunnel`).
    Tunnel,
    /// A `fleet agent` that `fleet bench scale --split` starts for its second host.
    Agent,
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Role::World => f.write_str("world"),
            Role::Robot(i) => write!(f, "robot {i}"),
            Role::Run(seed) => write!(f, "run of seed {seed}"),
            Role::Tunnel => f.write_str("tunnel"),
            Role::Agent => f.write_str("agent"),
        }
    }
}

/// A running child process.
#[derive(Debug)]
pub struct ChildProc {
    /// What it is.
    pub role: Role,
    child: Child,
    /// Its exit status once it has been reaped.
    pub status: Option<ExitStatus>,
}

/// Where the `fleet-world` and `fleet-robot` binaries are: `$FLEET_BIN_DIR`, else next to
/// the running `fleet` binary (where `cargo build` puts all three).
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("FLEET_BIN_DIR") {
        return PathBuf::from(d);
    }
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}

/// The command line of robot `i` of `run` (incarnation 0 is its first start), the same on
/// every host: `fleet-robot --run RUN --robot I --scenario FILE [--restart N]`.
pub fn robot_args(
    run: &ipc_types::ids::RunId,
    i: u32,
    scenario: &Path,
    incarnation: u32,
) -> Vec<String> {
    let mut args = vec![
        "--run".into(),
        run.to_string(),
        "--robot".into(),
        i.to_string(),
        "--scenario".into(),
        scenario.display().to_string(),
    ];
    if incarnation > 0 {
        args.push("--restart".into());
        args.push(incarnation.to_string());
    }
    args
}

/// The `fleet-tunnel` binary: `$FLEET_TUNNEL`, else next to the others ([`bin_dir`]).
pub fn tunnel_bin() -> PathBuf {
    match std::env::var_os("FLEET_TUNNEL") {
        Some(p) => PathBuf::from(p),
        None => bin_dir().join("fleet-tunnel"),
    }
}

/// Starts `program` with `args` as a child that dies with the supervisor.
pub fn spawn(role: Role, program: &Path, args: &[String]) -> io::Result<ChildProc> {
    let parent = std::process::id() as libc::pid_t;
    let mut cmd = Command::new(program);
    cmd.args(args).stdin(Stdio::null());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGKILL as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(io::Error::last_os_error());
            }
            // The supervisor may have died between fork and prctl: then nobody would kill us.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            libc::setpgid(0, 0);
            Ok(())
        });
    }
    let child = cmd.spawn().map_err(|e| {
        io::Error::new(e.kind(), format!("cannot start {}: {e}", program.display()))
    })?;
    Ok(ChildProc {
        role,
        child,
        status: None,
    })
}

impl ChildProc {
    /// Reaps the child if it has exited; returns its status the first time it is seen.
    pub fn poll_exit(&mut self) -> Option<ExitStatus> {
        if self.status.is_some() {
            return None;
        }
        match self.child.try_wait() {
            Ok(Some(s)) => {
                self.status = Some(s);
                Some(s)
            }
            _ => None,
        }
    }

    /// Waits for the child to exit (after a SIGKILL: at once) and reaps it.
    pub fn wait(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.wait().ok();
        }
        self.status
    }

    /// Whether the child has been reaped.
    pub fn exited(&self) -> bool {
        self.status.is_some()
    }

    /// Sends `signal` to the child, if it has not been reaped.
    pub fn signal(&self, signal: libc::c_int) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own unreaped child's pid.
            unsafe { libc::kill(self.child.id() as libc::pid_t, signal) };
        }
    }
}

/// How a child ended, in words.
pub fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".to_owned(),
    }
}

/// Waits until every child has exited, up to `grace`; then SIGKILLs the rest and reaps them.
pub fn stop_all(children: &mut [ChildProc], grace: Duration) {
    let deadline = Instant::now() + grace;
    loop {
        for c in children.iter_mut() {
            c.poll_exit();
        }
        if children.iter().all(ChildProc::exited) {
            return;
        }
        if Instant::now() >= deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for c in children.iter_mut() {
        if !c.exited() {
            c.signal(libc::SIGKILL);
            c.status = c.child.wait().ok();
        }
    }
}
