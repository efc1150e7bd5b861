//! Processes of a benchmark: starting `fleet-bench-peer`, waiting for it, and reading what
//! /proc and the shared-memory folders say about a running fleet.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};

use crate::children::{self, ChildProc, Role};

/// Where iceoryx2 keeps shared-memory segments.
const SHM_DIR: &str = "/dev/shm";
/// iceoryx2's root folder (services, nodes, event sockets).
const IOX_DIR: &str = ipc_types::services::IOX_ROOT;

/// The `fleet-bench-peer` binary, next to `fleet`.
pub fn peer_bin() -> PathBuf {
    children::bin_dir().join("fleet-bench-peer")
}

/// Starts `fleet-bench-peer ARGS` (a child that dies with the supervisor).
pub fn spawn_peer(role: Role, args: &[String]) -> Result<ChildProc> {
    Ok(children::spawn(role, &peer_bin(), args)?)
}

/// Waits up to `limit` for every child to exit (then kills the rest); fails if any did not
/// exit with 0.
pub fn wait_all(kids: &mut [ChildProc], limit: Duration) -> Result<()> {
    children::stop_all(kids, limit);
    for k in kids.iter() {
        match k.status {
            Some(s) if s.success() => {}
            Some(s) => bail!("{} {}", k.role, children::describe(s)),
            None => bail!("{} could not be reaped", k.role),
        }
    }
    Ok(())
}

/// Waits until `path` exists, up to `limit`, or until `kid` has exited.
pub fn wait_for_file(path: &Path, kid: &mut ChildProc, limit: Duration) -> Result<()> {
    let deadline = Instant::now() + limit;
    while !path.exists() {
        if let Some(s) = kid.poll_exit() {
            bail!("{} {} before it was ready", kid.role, children::describe(s));
        }
        if Instant::now() > deadline {
            bail!("{} was not ready within {limit:?}", kid.role);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

/// The pids of this process's children (of every thread).
pub fn my_children() -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return out;
    };
    for t in tasks.flatten() {
        if let Ok(text) = std::fs::read_to_string(t.path().join("children")) {
            out.extend(
                text.split_whitespace()
                    .filter_map(|p| p.parse::<u32>().ok()),
            );
        }
    }
    out
}

/// A process's command line, split at its NULs.
pub fn cmdline(pid: u32) -> Option<Vec<String>> {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    Some(
        raw.split(|&b| b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect(),
    )
}

/// The value of a `Key:   1234 kB` line of a /proc status file.
pub fn status_kib(status: &str, key: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// A process's peak resident set (VmHWM), KiB.
pub fn vm_hwm_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status_kib(&status, "VmHWM:")
}

/// Files of `prefix` now: (in /dev/shm, under iceoryx2's root).
pub fn count_files(prefix: &str) -> (usize, usize) {
    let shm = std::fs::read_dir(SHM_DIR)
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .count()
        })
        .unwrap_or(0);
    (shm, count_tree(Path::new(IOX_DIR), prefix))
}

fn count_tree(dir: &Path, prefix: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut n = 0;
    for e in entries.flatten() {
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        if is_dir {
            n += count_tree(&e.path(), prefix);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            n += 1;
        }
    }
    n
}

/// What a process is, for the sampler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The world (or the raw world).
    World,
    /// Robot 0 (or raw robot 0): the robot whose memory is reported.
    RobotZero,
}

/// Which of the fleet's processes a command line is: `fleet-world …`, `fleet-robot … --robot
/// 0 …`, and the bench peers' `raw-world`, `raw-robot --robot 0`.
pub fn classify(args: &[String]) -> Option<Kind> {
    let prog = args.first()?;
    let has = |w: &str| prog.ends_with(w) || args.iter().skip(1).take(1).any(|a| a == w);
    let robot_zero = args.windows(2).any(|w| w[0] == "--robot" && w[1] == "0");
    if has("fleet-world") || has("raw-world") {
        Some(Kind::World)
    } else if (has("fleet-robot") || has("raw-robot")) && robot_zero {
        Some(Kind::RobotZero)
    } else {
        None
    }
}

/// The peaks a [`Sampler`] saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Peaks {
    /// The world's VmHWM, KiB.
    pub world_rss_kib: Option<u64>,
    /// Robot 0's VmHWM, KiB.
    pub robot_rss_kib: Option<u64>,
    /// Most files of the prefix in /dev/shm at once.
    pub shm_files: usize,
    /// Most files of the prefix under iceoryx2's root at once.
    pub iox_files: usize,
}

/// A thread that looks at the running fleet every `every`: the world's and robot 0's peak
/// resident memory, and the run's files. Cheap: two status files and two directory listings
/// per look.
pub struct Sampler {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<Peaks>,
}

impl Sampler {
    /// Starts sampling the children of this process and the files of `prefix`.
    pub fn start(prefix: String, every: Duration) -> Sampler {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::spawn(move || {
            let mut peaks = Peaks::default();
            let mut world: Option<u32> = None;
            let mut robot: Option<u32> = None;
            let me = std::env::current_exe().ok();
            let mut seen: Vec<u32> = Vec::new();
            while !flag.load(Ordering::Relaxed) {
                if world.is_none() || robot.is_none() {
                    for pid in my_children() {
                        if seen.contains(&pid) {
                            continue;
                        }
                        let Some(args) = cmdline(pid) else { continue };
                        // A child that has not exec'd yet is still this program.
                        let exe = std::fs::read_link(format!("/proc/{pid}/exe")).ok();
                        if exe.is_none() || exe == me {
                            continue;
                        }
                        seen.push(pid);
                        match classify(&args) {
                            Some(Kind::World) => world = Some(pid),
                            Some(Kind::RobotZero) => robot = Some(pid),
                            None => {}
                        }
                    }
                }
                if let Some(k) = world.and_then(vm_hwm_kib) {
                    peaks.world_rss_kib = Some(k.max(peaks.world_rss_kib.unwrap_or(0)));
                }
                if let Some(k) = robot.and_then(vm_hwm_kib) {
                    peaks.robot_rss_kib = Some(k.max(peaks.robot_rss_kib.unwrap_or(0)));
                }
                let (shm, iox) = count_files(&prefix);
                peaks.shm_files = peaks.shm_files.max(shm);
                peaks.iox_files = peaks.iox_files.max(iox);
                std::thread::sleep(every);
            }
            peaks
        });
        Sampler { stop, handle }
    }

    /// Stops and returns the peaks.
    pub fn finish(self) -> Peaks {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split(' ').map(str::to_owned).collect()
    }

    #[test]
    fn the_sampler_knows_the_world_and_robot_zero_by_their_command_lines() {
        let check =
            |line: &str, kind: Option<Kind>| assert_eq!(classify(&args(line)), kind, "{line}");
        check("/x/fleet-world --run r --scenario s", Some(Kind::World));
        check(
            "/x/fleet-robot --run r --robot 0 --scenario s",
            Some(Kind::RobotZero),
        );
        check("/x/fleet-robot --run r --robot 10 --scenario s", None);
        check("/x/fleet-bench-peer raw-world --run r", Some(Kind::World));
        check(
            "/x/fleet-bench-peer raw-robot --run r --robot 0",
            Some(Kind::RobotZero),
        );
        check("/x/fleet-bench-peer raw-robot --run r --robot 3", None);
        check("/x/fleet-bench-peer counted-world --report d --run r", None);
    }

    #[test]
    fn status_lines_give_their_kib() {
        let s = "Name:\tx\nVmPeak:\t  100 kB\nVmHWM:\t    4321 kB\nVmRSS:\t 12 kB\n";
        assert_eq!(status_kib(s, "VmHWM:"), Some(4321));
        assert_eq!(status_kib(s, "VmSwap:"), None);
    }
}
