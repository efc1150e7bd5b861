//! Test support: where the binaries are, unique run ids, and inspecting the processes and
//! shared-memory files of a run.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The directory holding `fleet`, `fleet-world` and `fleet-robot` (the target directory of
/// this build, where the fixture binaries of this package also land).
pub fn bin_dir() -> PathBuf {
    let fixture = PathBuf::from(env!("CARGO_BIN_EXE_fleet-fixture-garbage"));
    let dir = fixture
        .parent()
        .expect("binaries live in a directory")
        .to_path_buf();
    for b in ["fleet", "fleet-world", "fleet-robot"] {
        assert!(
            dir.join(b).exists(),
            "{} is missing: build the workspace first (cargo build --workspace)",
            dir.join(b).display()
        );
    }
    dir
}

/// A path to a fixture binary of this package.
pub fn fixture(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A run id no other test uses: the test process id and a counter.
pub fn run_id() -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A fresh, empty output folder for a test.
pub fn out_dir(run_id: &str) -> PathBuf {
    let d = std::env::temp_dir().join("fleet-tests").join(run_id);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `fleet` with arguments.
pub fn fleet(args: &[&str]) -> Command {
    let mut c = Command::new(bin_dir().join("fleet"));
    c.args(args).stdin(Stdio::null());
    c
}

/// Runs `fleet` to completion.
pub fn run_fleet(args: &[&str]) -> Output {
    fleet(args).output().expect("fleet starts")
}

/// The arguments of `fleet run` with `args` into `out` under run id `id`, quiet and without
/// plots.
pub fn run_args<'a>(args: &[&'a str], id: &'a str, out: &'a Path) -> Vec<&'a str> {
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.extend_from_slice(&[
        "--out",
        out.to_str().unwrap(),
        "--run-id",
        id,
        "-q",
        "--no-plots",
    ]);
    all
}

/// `fleet run` with `args` into a fresh folder under a fresh run id, quiet and without plots:
/// its output, the run id and the folder.
pub fn run_fresh(args: &[&str]) -> (Output, String, PathBuf) {
    let id = run_id();
    let out = out_dir(&id);
    let r = run_fleet(&run_args(args, &id, &out));
    (r, id, out)
}

/// Starts `fleet` in the background; its stderr goes to a file beside the test outputs
/// (`fleet-tests/stderr-<pid>-<n>.log`), so nothing blocks on a full pipe.
pub fn spawn_fleet(args: &[&str]) -> Child {
    static N: AtomicU32 = AtomicU32::new(0);
    let dir = std::env::temp_dir().join("fleet-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join(format!(
        "stderr-{}-{}.log",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    fleet(args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .env("RUST_LOG", "info")
        .spawn()
        .expect("fleet starts")
}

/// A process seen in /proc.
#[derive(Debug, Clone)]
pub struct Proc {
    pub pid: u32,
    pub ppid: u32,
    pub cmdline: Vec<String>,
}

/// Every live process whose command line names `run_id` (world and robots of that run).
pub fn processes_of_run(run_id: &str) -> Vec<Proc> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(raw) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let cmdline: Vec<String> = raw
            .split(|b| *b == 0)
            .filter(|s| !s.is_empty())
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect();
        if !cmdline
            .windows(2)
            .any(|w| w[0] == "--run" && w[1] == run_id)
        {
            continue;
        }
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // Fields after the parenthesised command name: state, ppid, ...
        let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.first() == Some(&"Z") {
            continue;
        }
        let ppid = fields.get(1).and_then(|p| p.parse().ok()).unwrap_or(0);
        out.push(Proc { pid, ppid, cmdline });
    }
    out
}

/// The live process of robot `robot` of run `run_id`.
pub fn robot_process(run_id: &str, robot: u32) -> Proc {
    let r = robot.to_string();
    processes_of_run(run_id)
        .into_iter()
        .find(|p| p.cmdline.windows(2).any(|w| w[0] == "--robot" && w[1] == r))
        .unwrap_or_else(|| panic!("robot {robot} of {run_id} runs"))
}

/// The live world process of run `run_id`.
pub fn world_process(run_id: &str) -> Proc {
    processes_of_run(run_id)
        .into_iter()
        .find(|p| p.cmdline[0].ends_with("fleet-world"))
        .unwrap_or_else(|| panic!("the world of {run_id} runs"))
}

/// The iceoryx2 prefix of a run (what `ipc_types::services::prefix` builds).
pub fn prefix(run_id: &str) -> String {
    let run = ipc_types::ids::RunId::new(run_id).expect("valid run id");
    ipc_types::services::prefix(&run, None)
}

/// Files of a run's prefix in /dev/shm (iceoryx2's root, `/dev/shm/iceoryx2`, included) and
/// in iceoryx2's default root /tmp/iceoryx2 (recursively).
pub fn shm_files(run_id: &str) -> Vec<PathBuf> {
    prefix_files(&prefix(run_id))
}

/// Files of an iceoryx2 prefix in /dev/shm and /tmp/iceoryx2 (recursively).
pub fn prefix_files(prefix: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for root in ["/dev/shm", "/tmp/iceoryx2"] {
        collect(Path::new(root), prefix, &mut out);
    }
    out
}

/// Every file under `dir` (recursively) whose name starts with `prefix`, into `out`.
fn collect(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let path = e.path();
        if path.is_dir() {
            collect(&path, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(path);
        }
    }
}

/// Polls `cond` until it holds or `limit` passes; returns whether it held. For things that
/// must happen (processes gone, files written), never as a stand-in for synchronisation.
pub fn eventually(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    loop {
        if cond() {
            return true;
        }
        if Instant::now() > end {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The parsed summary.json of a run.
pub fn summary(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json exists");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Sends a signal to a process.
pub fn kill(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) with a pid we read from /proc or spawned.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

/// Writes a scenario file for a test.
pub fn scenario_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The index of the first line at which two lists of lines differ (the shorter one's length
/// if it is the start of the other), `None` if they are equal: for failure messages that show
/// one difference, not thousands of lines.
pub fn first_difference<S: AsRef<str>>(a: &[S], b: &[S]) -> Option<usize> {
    let common = a.len().min(b.len());
    (0..common)
        .find(|&i| a[i].as_ref() != b[i].as_ref())
        .or((a.len() != b.len()).then_some(common))
}
