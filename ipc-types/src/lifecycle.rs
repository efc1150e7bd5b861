//! How every fleet process learns it should stop: SIGTERM or SIGINT, or its parent gone.
//!
//! [`install_termination_handler`] replaces the default action of SIGTERM and SIGINT with a
//! flag, so that a process finishes the tick it is in, closes its ports (iceoryx2 then
//! removes their files) and exits, instead of dying with its shared memory half-owned.

use core::sync::atomic::{AtomicBool, Ordering};

static TERMINATE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    TERMINATE.store(true, Ordering::Relaxed);
}

/// Routes SIGTERM and SIGINT to [`termination_requested`]. Call once, early in `main`.
pub fn install_termination_handler() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: a plain handler that only stores to an atomic is async-signal-safe; the
        // sigaction struct is fully initialised.
        unsafe {
            let mut sa: libc::sigaction = core::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, core::ptr::null_mut());
        }
    }
}

/// Whether SIGTERM or SIGINT has arrived since [`install_termination_handler`].
#[inline]
pub fn termination_requested() -> bool {
    TERMINATE.load(Ordering::Relaxed)
}

/// The parent's pid now; [`ParentWatch`] compares it with the one read at start to see
/// whether the parent died (the child is re-parented). `PR_SET_PDEATHSIG` normally kills the
/// child first; this is the belt to its braces.
fn parent_pid() -> u32 {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() as u32 }
}

/// How often [`ParentWatch::gone`] asks the kernel. `getppid` is a system call, 0.65 µs
/// each on this project's 2-vCPU VM (its kernel clears CPU buffers on every return to user
/// space), and the world waits about once per robot per tick: asked on every wait it was
/// 9.5 calls a tick at 8 robots, the only system call the raw lockstep loop of `fleet bench
/// scale` does not make. `PR_SET_PDEATHSIG` ends a child the moment its parent dies; this
/// check is the belt, so 20 ms later is soon enough.
pub const PARENT_CHECK_EVERY: std::time::Duration = std::time::Duration::from_millis(20);

/// Whether the parent this process started under is gone, asked of the kernel at most every
/// [`PARENT_CHECK_EVERY`] (a monotonic clock read, no system call, in between).
#[derive(Debug)]
pub struct ParentWatch {
    parent: u32,
    next: core::cell::Cell<std::time::Instant>,
}

impl ParentWatch {
    /// Watches the parent of now.
    pub fn new() -> Self {
        Self {
            parent: parent_pid(),
            next: core::cell::Cell::new(std::time::Instant::now() + PARENT_CHECK_EVERY),
        }
    }

    /// True once the process has been re-parented (its parent died); checked at most every
    /// [`PARENT_CHECK_EVERY`], false in between.
    pub fn gone(&self) -> bool {
        let now = std::time::Instant::now();
        if now < self.next.get() {
            return false;
        }
        self.next.set(now + PARENT_CHECK_EVERY);
        parent_pid() != self.parent
    }
}

impl Default for ParentWatch {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_parent_is_not_gone() {
        let w = ParentWatch::new();
        w.next.set(std::time::Instant::now());
        assert!(!w.gone());
    }

    #[test]
    fn a_changed_parent_is_seen_when_due_and_not_asked_again_until_the_next_check() {
        // A parent pid the process never had stands for a re-parented child.
        let w = ParentWatch {
            parent: u32::MAX,
            next: core::cell::Cell::new(std::time::Instant::now() + PARENT_CHECK_EVERY),
        };
        assert!(!w.gone(), "asked before the check was due");
        w.next.set(std::time::Instant::now());
        assert!(w.gone(), "the check was due and the parent differs");
        assert!(!w.gone(), "asked again within PARENT_CHECK_EVERY");
        assert!(w.next.get() > std::time::Instant::now());
    }
}
