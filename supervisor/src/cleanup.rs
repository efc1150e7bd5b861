//! Removing what dead runs left in shared memory, without ever touching a live run (SPEC §2).
//!
//! A run is live while its supervisor holds the run's lock file (an `flock`, released by
//! the kernel however the supervisor dies) or while any iceoryx2 node of its prefix is alive.
//! Every `fleet` start calls [`remove_dead_runs`]; for each fleet prefix found in `/dev/shm`
//! or under iceoryx2's root ([`services::IOX_ROOT`]) whose run is not live, it lets iceoryx2 remove the stale resources of the
//! dead nodes first, then deletes what is left of the prefix (iceoryx2 keeps one
//! `*global_mgmt` file per prefix after its last node is gone). At the end of its own run the
//! supervisor does the same for its own prefix ([`remove_prefix`]).

use std::collections::BTreeSet;
use std::fs::{self, File};
use std::io;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use ipc_types::services::{self, Ipc};

/// Where iceoryx2 keeps shared-memory segments.
const SHM_DIR: &str = "/dev/shm";
/// iceoryx2's root directory for services, nodes and event sockets.
const IOX_DIR: &str = services::IOX_ROOT;

/// Directory of the fleet's run lock files.
fn lock_dir() -> PathBuf {
    std::env::temp_dir().join("fleet-locks")
}

/// The lock a live run holds on its prefix for as long as its supervisor lives.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Takes the lock of `prefix`; fails if another live supervisor holds it.
    pub fn acquire(prefix: &str) -> io::Result<RunLock> {
        let dir = lock_dir();
        fs::create_dir_all(&dir)?;
        let path = dir.join(format!("{prefix}lock"));
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)?;
        // SAFETY: flock on an fd we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(io::Error::new(
                io::ErrorKind::AddrInUse,
                format!("another live run holds {}", path.display()),
            ));
        }
        Ok(RunLock { _file: file, path })
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Whether a supervisor holds the lock of `prefix` right now.
fn lock_is_held(prefix: &str) -> bool {
    let path = lock_dir().join(format!("{prefix}lock"));
    let Ok(file) = File::options().write(true).open(&path) else {
        return false;
    };
    // SAFETY: flock on an fd we own; released when `file` closes.
    let got = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0;
    !got
}

/// Every fleet prefix that has a file in /dev/shm or under iceoryx2's root (or a lock file).
pub fn fleet_prefixes() -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for dir in [
        PathBuf::from(SHM_DIR),
        PathBuf::from(IOX_DIR),
        Path::new(IOX_DIR).join("services"),
        Path::new(IOX_DIR).join("nodes"),
        lock_dir(),
    ] {
        for name in file_names(&dir) {
            if let Some((prefix, _)) = services::parse_prefix(&name) {
                out.insert(prefix);
            }
        }
    }
    // Node directories are named by node id; a process killed while it created its node
    // (e.g. a robot that dies with its SIGKILLed agent) can leave only a `.details` file there.
    for dir in all_node_dirs() {
        for name in file_names(&dir) {
            if let Some((prefix, _)) = services::parse_prefix(&name) {
                out.insert(prefix);
            }
        }
    }
    out
}

/// Every directory under /tmp/iceoryx2/nodes.
fn all_node_dirs() -> Vec<PathBuf> {
    fs::read_dir(Path::new(IOX_DIR).join("nodes"))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default()
}

fn file_names(dir: &Path) -> Vec<String> {
    fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// What a cleanup did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Cleaned {
    /// Prefixes of dead runs that were removed.
    pub prefixes: Vec<String>,
    /// Files deleted (beyond what iceoryx2's own dead-node cleanup removed).
    pub files: usize,
    /// Prefixes left alone because their run is live.
    pub live: usize,
}

/// Removes the working folders (`$TMPDIR/fleet-agent-<run>-<host>`, the resolved scenario) that
/// SIGKILLed agents left: those whose host prefix no live agent holds the lock of.
pub fn remove_dead_agent_dirs() -> usize {
    let tmp = std::env::temp_dir();
    let mut removed = 0;
    for name in file_names(&tmp) {
        let Some(rest) = name.strip_prefix("fleet-agent-") else {
            continue;
        };
        // Run ids and host names may both hold '-': every split that parses must be dead.
        let prefixes: Vec<String> = rest
            .match_indices('-')
            .filter_map(|(i, _)| {
                let run = ipc_types::ids::RunId::new(&rest[..i]).ok()?;
                let host = ipc_types::ids::HostName::new(&rest[i + 1..]).ok()?;
                Some(services::prefix(&run, Some(&host)))
            })
            .collect();
        if !prefixes.is_empty()
            && !prefixes.iter().any(|p| lock_is_held(p))
            && fs::remove_dir_all(tmp.join(&name)).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// [`remove_dead_runs`], saying what it removed (at `info`): what every `fleet run` and
/// `fleet agent` does first.
pub fn remove_dead_runs_logged() {
    let cleaned = remove_dead_runs();
    if !cleaned.prefixes.is_empty() {
        tracing::info!(
            "removed {} files of {} dead run(s)",
            cleaned.files,
            cleaned.prefixes.len()
        );
    }
}

/// Removes every dead run's shared-memory files; leaves live runs alone.
pub fn remove_dead_runs() -> Cleaned {
    let mut report = Cleaned::default();
    for prefix in fleet_prefixes() {
        if lock_is_held(&prefix) {
            report.live += 1;
            continue;
        }
        match remove_prefix(&prefix) {
            Some(files) => {
                report.files += files;
                report.prefixes.push(prefix);
            }
            None => report.live += 1,
        }
    }
    report
}

/// Cleans one prefix: iceoryx2's dead-node cleanup, then every remaining file of it.
/// Returns `None` (and removes nothing) when a node of the prefix is still alive.
pub fn remove_prefix(prefix: &str) -> Option<usize> {
    let cfg = services::config_for_prefix(prefix, 1);
    let mut alive = false;
    let mut dead = Vec::new();
    let _ = Node::<Ipc>::list(&cfg, |state| {
        match state {
            NodeState::Alive(_) => alive = true,
            NodeState::Dead(view) => dead.push(view),
            // A node whose state cannot be read may belong to a live process: be safe.
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => alive = true,
        }
        CallbackProgression::Continue
    });
    if alive {
        return None;
    }
    let mut node_dirs = Vec::new();
    for view in dead {
        node_dirs.push(view.id().value().to_string());
        if let Err(e) = view.blocking_remove_stale_resources(Duration::from_secs(2)) {
            tracing::debug!("iceoryx2 could not clean a dead node of {prefix}: {e:?}");
        }
    }
    let mut files = 0;
    for dir in [
        PathBuf::from(SHM_DIR),
        PathBuf::from(IOX_DIR),
        Path::new(IOX_DIR).join("services"),
        Path::new(IOX_DIR).join("nodes"),
    ] {
        for name in file_names(&dir) {
            if name.starts_with(prefix) && fs::remove_file(dir.join(&name)).is_ok() {
                files += 1;
            }
        }
    }
    // A dead node's own directory carries no prefix in its name; it holds only files of the
    // prefix, and goes once those are gone.
    let nodes = Path::new(IOX_DIR).join("nodes");
    for id in node_dirs {
        let dir = nodes.join(&id);
        for name in file_names(&dir) {
            if name.starts_with(prefix) && fs::remove_file(dir.join(&name)).is_ok() {
                files += 1;
            }
        }
        let _ = fs::remove_dir(&dir);
    }
    // And what half-created nodes of the prefix left in directories iceoryx2 does not list.
    for dir in all_node_dirs() {
        let mut removed = false;
        for name in file_names(&dir) {
            if name.starts_with(prefix) && fs::remove_file(dir.join(&name)).is_ok() {
                files += 1;
                removed = true;
            }
        }
        if removed {
            let _ = fs::remove_dir(&dir);
        }
    }
    let _ = fs::remove_file(lock_dir().join(format!("{prefix}lock")));
    Some(files)
}
