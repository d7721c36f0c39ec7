//! Real-time setup of a process (docs/DESIGN.md, "Real time"): memory locked and the stack pre-faulted, the
//! process pinned to a core, SCHED_FIFO at a priority. Where the machine does not allow it,
//! one warning and normal scheduling — or an error when real time is required.

use thiserror::Error;

/// What a process asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RtRequest {
    /// Pin to this core (as numbered by the OS).
    pub core: Option<usize>,
    /// SCHED_FIFO at this priority (1–99); `None` keeps normal scheduling.
    pub fifo_priority: Option<u8>,
    /// `mlockall` and pre-fault the stack.
    pub lock_memory: bool,
    /// Fail instead of warning when something is not granted.
    pub require: bool,
}

/// What the process got.
#[derive(Clone, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct RtGranted {
    /// Pinned to the requested core.
    pub pinned: bool,
    /// Running SCHED_FIFO.
    pub fifo: bool,
    /// Memory locked.
    pub locked: bool,
    /// What was asked for and refused, one line each.
    pub warnings: Vec<String>,
}

impl RtGranted {
    /// Everything requested was granted.
    pub fn complete(&self, req: &RtRequest) -> bool {
        (req.core.is_none() || self.pinned)
            && (req.fifo_priority.is_none() || self.fifo)
            && (!req.lock_memory || self.locked)
    }
}

/// Real time was required and not granted, or the request is impossible.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum RtError {
    /// The core does not exist on this machine.
    #[error("core {core} does not exist: this machine has cores 0 to {}", count.saturating_sub(1))]
    NoSuchCore {
        /// Requested core.
        core: usize,
        /// Cores available.
        count: usize,
    },
    /// The priority is outside 1–99.
    #[error("SCHED_FIFO priority {0} is outside 1 to 99")]
    BadPriority(u8),
    /// `--require-rt` and something was refused.
    #[error("real time required but not granted: {0}")]
    Refused(String),
}

/// Number of cores this process may run on.
pub fn cores() -> usize {
    core_affinity::get_core_ids().map_or(1, |c| c.len())
}

/// Checks a request against the machine without applying it.
pub fn check(req: &RtRequest) -> Result<(), RtError> {
    if let Some(core) = req.core {
        let ids = core_affinity::get_core_ids().unwrap_or_default();
        if !ids.iter().any(|c| c.id == core) {
            return Err(RtError::NoSuchCore { core, count: ids.len() });
        }
    }
    if let Some(p) = req.fifo_priority {
        if !(1..=99).contains(&p) {
            return Err(RtError::BadPriority(p));
        }
    }
    Ok(())
}

/// Touches `bytes` of stack so that the loop never page-faults on it.
#[inline(never)]
fn prefault_stack() {
    const BYTES: usize = 256 * 1024;
    let mut buf = [0u8; BYTES];
    for i in (0..BYTES).step_by(4096) {
        // SAFETY: in bounds; volatile so the writes are not elided.
        unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&buf);
}

/// The other half of locking memory (the classic real-time recipe, with `mlockall`): the
/// allocator never gives memory back (no heap trimming) and never maps a block of its own
/// (`M_MMAP_MAX` 0), so a thread that allocates — Zenoh's do, per message — reuses the pages it
/// has instead of shrinking its heap and growing it again: each growth of a locked heap is
/// faulted in at once inside `mprotect` (measured: docs/BENCHMARKS.md, "Measured reasons in the code"), and an unmapped block
/// likewise at its next `mmap`. Process-wide, from now on.
fn keep_heap() {
    // SAFETY: mallopt only sets the allocator's parameters.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_MMAP_MAX, 0);
    }
}

/// Largest file table [descriptors] [`reserve_file_table`] grows a process's to; a higher
/// open-files limit is lowered to it (256 kB of kernel memory per process at 32 768).
pub const FILE_TABLE_MAX: u64 = 65_536;

/// Grows this process's file descriptor table, at setup, to its open-files limit (at most
/// [`FILE_TABLE_MAX`], to which a higher soft limit is lowered), so that no descriptor it opens
/// later grows the table: growing the table of a process with threads waits for an RCU grace
/// period (the kernel's `expand_fdtable`), measured at 25–30 ms on this VM inside the `accept4`
/// of a Zenoh listener under a flood of handshakes, while that thread — the one that also
/// drives the established links' sockets — did nothing else (docs/ZENOH.md, "A flood of
/// handshakes"). The table never shrinks. Returns the limit it now covers.
pub fn reserve_file_table() -> std::io::Result<u64> {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: plain system calls on values that live across them.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        if lim.rlim_cur > FILE_TABLE_MAX {
            lim.rlim_cur = FILE_TABLE_MAX;
            if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
        let top = lim.rlim_cur.saturating_sub(1) as libc::c_int;
        // The lowest free descriptor at or above the last one the limit allows: the table is
        // grown to hold it (if it is in use, the table holds it already).
        let fd = libc::fcntl(libc::STDERR_FILENO, libc::F_DUPFD_CLOEXEC, top);
        if fd >= 0 {
            libc::close(fd);
        } else if std::io::Error::last_os_error().raw_os_error() != Some(libc::EMFILE) {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(lim.rlim_cur)
}

/// Runs `f` with the calling thread pinned to `req.core` and at SCHED_FIFO
/// `req.fifo_priority`, then restores the thread's own affinity and policy: the threads `f`
/// spawns inherit both (glibc's default `PTHREAD_INHERIT_SCHED`; the affinity mask is always
/// inherited), and so do the threads those spawn later. This is how a library's own threads
/// (Zenoh's runtime) are placed without a hook in the library. What is `None`, or refused, is
/// left as it was (`lock_memory` and `require` are not looked at). Returns `f`'s value and
/// whether everything asked for was granted.
pub fn spawning_at<R>(req: &RtRequest, f: impl FnOnce() -> R) -> (R, bool) {
    let size = std::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: plain system calls on the calling thread (0) into values that live across them.
    let (mut old_mask, mut old_param): (libc::cpu_set_t, _) =
        (unsafe { std::mem::zeroed() }, libc::sched_param { sched_priority: 0 });
    let saved =
        unsafe { libc::sched_getaffinity(0, size, &mut old_mask) == 0 && libc::sched_getparam(0, &mut old_param) == 0 };
    let policy = unsafe { libc::sched_getscheduler(0) };
    if !saved || policy < 0 {
        return (f(), false);
    }
    // The same setting as a loop's own (pin, then SCHED_FIFO), without memory locking.
    let one = RtRequest { core: req.core, fifo_priority: req.fifo_priority, lock_memory: false, require: false };
    let g = apply(&one).unwrap_or_default();
    let r = f();
    // SAFETY: restores what was read above, on the same thread.
    unsafe {
        if g.fifo {
            libc::sched_setscheduler(0, policy, &old_param);
        }
        if g.pinned {
            libc::sched_setaffinity(0, size, &old_mask);
        }
    }
    (r, g.complete(&one))
}

/// Applies a request to the calling process (its main thread). Call it after setup
/// allocations and before the first tick.
pub fn apply(req: &RtRequest) -> Result<RtGranted, RtError> {
    check(req)?;
    let mut g = RtGranted::default();
    if req.lock_memory {
        // SAFETY: plain system call.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r == 0 {
            g.locked = true;
        } else {
            g.warnings.push(format!("mlockall refused ({}); memory may page", std::io::Error::last_os_error()));
        }
        prefault_stack();
        keep_heap();
    }
    if let Some(core) = req.core {
        if core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            g.pinned = true;
        } else {
            g.warnings.push(format!("pinning to core {core} refused; running unpinned"));
        }
    }
    if let Some(p) = req.fifo_priority {
        use thread_priority::unix::{
            set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy, ThreadSchedulePolicy,
        };
        use thread_priority::{ThreadPriority, ThreadPriorityValue};
        let value = ThreadPriorityValue::try_from(p).map_err(|_| RtError::BadPriority(p))?;
        match set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        ) {
            Ok(()) => g.fifo = true,
            Err(e) => g.warnings.push(format!("SCHED_FIFO {p} refused ({e:?}); running with normal scheduling")),
        }
    }
    if req.require && !g.complete(req) {
        return Err(RtError::Refused(g.warnings.join("; ")));
    }
    Ok(g)
}

/// The calling thread's scheduling policy is SCHED_FIFO.
pub fn is_fifo() -> bool {
    // SAFETY: plain system call on the calling thread.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_table_is_grown_to_the_limit_once() {
        let limit = reserve_file_table().unwrap();
        assert!(limit > 0 && limit <= FILE_TABLE_MAX);
        // The table now holds the last descriptor the limit allows: the kernel's own count of
        // this process's table size says so.
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let fdsize: u64 = status.lines().find_map(|l| l.strip_prefix("FDSize:")).unwrap().trim().parse().unwrap();
        assert!(fdsize >= limit, "FDSize {fdsize} < the limit {limit}");
        assert_eq!(reserve_file_table().unwrap(), limit);
    }

    #[test]
    fn impossible_requests_are_refused_before_anything_changes() {
        assert_eq!(
            check(&RtRequest { core: Some(10_000), ..Default::default() }),
            Err(RtError::NoSuchCore { core: 10_000, count: cores() })
        );
        assert_eq!(check(&RtRequest { fifo_priority: Some(0), ..Default::default() }), Err(RtError::BadPriority(0)));
        assert!(check(&RtRequest { core: Some(0), fifo_priority: Some(50), ..Default::default() }).is_ok());
    }
}
