//! The floor's one shared-memory region: a file in `/dev/shm` made by the plant, mapped by it
//! before it forks the controllers (who inherit the mapping), removed when the plant drops it.
//!
//! Layout, every part on its own 128-byte block (two cache lines: the adjacent-line
//! prefetcher pulls pairs, so 64 bytes would still share):
//!
//! | part | written by | read by |
//! | --- | --- | --- |
//! | [`Header::tick`]: the 32-bit futex word (the tick sequence) and the broadcast stamp | plant | controllers |
//! | [`Header::waiters`]: how many controllers are in `FUTEX_WAIT` or about to be | controllers | plant |
//! | [`Header::control`]: ready count, stop flag | both | both |
//! | `robots` state slots, one [`RobotSample`] each, behind a version (a seqlock) | plant | controller i |
//! | `robots` reply slots, one [`RobotCommand`] each, with the tick it answers and its stamp | controller i | plant |

use std::cell::UnsafeCell;
use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};

use cotransport_runtime::{RobotCommand, RobotSample};

use crate::BenchError;

/// Where the regions live.
const SHM_DIR: &str = "/dev/shm";
/// File name prefix of a region: `cotransport-floor-<pid>-<n>`.
pub const FILE_PREFIX: &str = "cotransport-floor-";

/// A reply slot's tick before any reply (never a tick the plant asks about).
const NO_TICK: u64 = u64::MAX;

/// The futex word and what goes with it, written once per tick by the plant.
#[repr(C, align(128))]
pub(crate) struct TickLine {
    /// The tick sequence: bumped after each tick's states are written. The futex word.
    pub(crate) seq: AtomicU32,
    /// `CLOCK_MONOTONIC` stamp taken just before the bump [ns].
    pub(crate) woke_ns: AtomicU64,
}

/// The waiters' counter (the classic protocol: the plant issues `FUTEX_WAKE` only when it is
/// nonzero).
#[repr(C, align(128))]
pub(crate) struct WaitersLine {
    /// Controllers in, or about to enter, `FUTEX_WAIT`.
    pub(crate) count: AtomicU32,
}

/// Start and end of a run.
#[repr(C, align(128))]
pub(crate) struct ControlLine {
    /// Controllers that finished their setup and wait for the first tick.
    pub(crate) ready: AtomicU32,
    /// Nonzero: the run is over, controllers leave.
    pub(crate) stop: AtomicU32,
}

/// The region's head.
#[repr(C)]
pub(crate) struct Header {
    pub(crate) tick: TickLine,
    pub(crate) waiters: WaitersLine,
    pub(crate) control: ControlLine,
}

/// One robot's state, plant → controller: a seqlock (odd version while being written).
#[repr(C, align(128))]
pub(crate) struct StateSlot {
    version: AtomicU64,
    sample: UnsafeCell<RobotSample>,
}

/// Bits of [`ReplySlot::rt`]: what the controller's real-time request got.
pub(crate) const RT_PINNED: u32 = 1;
/// SCHED_FIFO granted.
pub(crate) const RT_FIFO: u32 = 2;
/// Memory locked.
pub(crate) const RT_LOCKED: u32 = 4;
/// The controller filled in [`ReplySlot::rt`].
pub(crate) const RT_REPORTED: u32 = 8;

/// One robot's reply, controller → plant.
#[repr(C, align(128))]
pub(crate) struct ReplySlot {
    /// The tick the reply answers, stored last (release).
    tick: AtomicU64,
    /// `CLOCK_MONOTONIC` when the controller wrote the reply [ns].
    stamp_ns: AtomicU64,
    /// [`RT_PINNED`] | [`RT_FIFO`] | [`RT_LOCKED`] | [`RT_REPORTED`], set once at setup.
    pub(crate) rt: AtomicU32,
    command: UnsafeCell<RobotCommand>,
}

impl StateSlot {
    /// Writes `s` (plant). Allocation-free.
    #[inline]
    pub(crate) fn write(&self, s: &RobotSample) {
        let v = self.version.load(Ordering::Relaxed);
        self.version.store(v | 1, Ordering::Relaxed);
        fence(Ordering::Release);
        // SAFETY: only the plant writes; readers detect a concurrent write by the version.
        unsafe { std::ptr::write_volatile(self.sample.get(), *s) };
        self.version.store((v | 1) + 1, Ordering::Release);
    }

    /// The sample, or `None` if the plant was writing it meanwhile (controller).
    #[inline]
    pub(crate) fn read(&self) -> Option<RobotSample> {
        let v1 = self.version.load(Ordering::Acquire);
        if v1 & 1 == 1 || v1 == 0 {
            return None;
        }
        // SAFETY: a torn copy is possible only during a write, and then the versions differ.
        let s = unsafe { std::ptr::read_volatile(self.sample.get()) };
        fence(Ordering::Acquire);
        (self.version.load(Ordering::Relaxed) == v1).then_some(s)
    }
}

impl ReplySlot {
    /// Writes the reply to `c.answers_tick` stamped `stamp_ns` (controller). Allocation-free.
    #[inline]
    pub(crate) fn put(&self, c: &RobotCommand, stamp_ns: u64) {
        // SAFETY: only this robot's controller writes; the plant reads after the release store
        // of the tick, and never while a reply to the tick it reads may still be written (the
        // next tick's states are not out yet).
        unsafe { std::ptr::write_volatile(self.command.get(), *c) };
        self.stamp_ns.store(stamp_ns, Ordering::Relaxed);
        self.tick.store(c.answers_tick, Ordering::Release);
    }

    /// The reply to `tick` and its stamp, if it is there (plant).
    #[inline]
    pub(crate) fn take(&self, tick: u64) -> Option<(RobotCommand, u64)> {
        if self.tick.load(Ordering::Acquire) != tick {
            return None;
        }
        let stamp = self.stamp_ns.load(Ordering::Relaxed);
        // SAFETY: see `put`.
        let c = unsafe { std::ptr::read_volatile(self.command.get()) };
        Some((c, stamp))
    }
}

/// Byte offsets of the parts: `(states, replies, total)`.
fn layout(robots: usize) -> (usize, usize, usize) {
    let states = std::mem::size_of::<Header>();
    let replies = states + robots * std::mem::size_of::<StateSlot>();
    let total = replies + robots * std::mem::size_of::<ReplySlot>();
    (states, replies, total)
}

/// The mapped region. Dropping it unmaps it and removes its file (the plant's copy; a forked
/// controller never drops its copy, it leaves with `_exit`).
pub(crate) struct Region {
    base: *mut u8,
    len: usize,
    robots: usize,
    path: PathBuf,
}

// SAFETY: the region is plain shared memory accessed through atomics and volatile copies.
unsafe impl Send for Region {}
unsafe impl Sync for Region {}

/// The next region's number in this process (several runs, e.g. tests, at once).
static NEXT: AtomicU32 = AtomicU32::new(0);

impl Region {
    /// Creates `/dev/shm/cotransport-floor-<pid>-<n>` (exclusively, mode 0600) for `robots`
    /// robots, maps it shared and initializes it (no reply yet).
    pub(crate) fn create(robots: usize) -> Result<Self, BenchError> {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path = Path::new(SHM_DIR).join(format!("{FILE_PREFIX}{}-{n}", std::process::id()));
        let (_, _, len) = layout(robots);
        let c = CString::new(path.as_os_str().as_bytes()).expect("no NUL in the path");
        let io = |what: &str| BenchError::io(format!("{what} {}", path.display()), std::io::Error::last_os_error());
        // SAFETY: plain system calls on a path and descriptor owned here.
        let fd =
            unsafe { libc::open(c.as_ptr(), libc::O_RDWR | libc::O_CREAT | libc::O_EXCL | libc::O_CLOEXEC, 0o600) };
        if fd < 0 {
            return Err(io("creating"));
        }
        // From here on the file is removed by the region's drop, or right here on failure.
        let mut region = Self { base: std::ptr::null_mut(), len, robots, path: path.clone() };
        // SAFETY: `fd` is open; the mapping is checked.
        let base = unsafe {
            if libc::ftruncate(fd, len as libc::off_t) != 0 {
                let e = io("sizing");
                libc::close(fd);
                return Err(e);
            }
            let p = libc::mmap(std::ptr::null_mut(), len, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_SHARED, fd, 0);
            let e = io("mapping");
            libc::close(fd);
            if p == libc::MAP_FAILED {
                return Err(e);
            }
            p as *mut u8
        };
        region.base = base;
        for i in 0..robots {
            region.reply(i).tick.store(NO_TICK, Ordering::Relaxed);
        }
        Ok(region)
    }

    /// Its file.
    #[cfg(test)]
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Its size [bytes].
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The head.
    #[inline]
    pub(crate) fn header(&self) -> &Header {
        // SAFETY: the mapping is page-aligned and holds a Header at offset 0.
        unsafe { &*(self.base as *const Header) }
    }

    /// Robot `i`'s (0-based) state slot.
    #[inline]
    pub(crate) fn state(&self, i: usize) -> &StateSlot {
        assert!(i < self.robots);
        let (states, _, _) = layout(self.robots);
        // SAFETY: in bounds (checked), aligned (offsets are multiples of 128).
        unsafe { &*(self.base.add(states + i * std::mem::size_of::<StateSlot>()) as *const StateSlot) }
    }

    /// Robot `i`'s (0-based) reply slot.
    #[inline]
    pub(crate) fn reply(&self, i: usize) -> &ReplySlot {
        assert!(i < self.robots);
        let (_, replies, _) = layout(self.robots);
        // SAFETY: in bounds (checked), aligned (offsets are multiples of 128).
        unsafe { &*(self.base.add(replies + i * std::mem::size_of::<ReplySlot>()) as *const ReplySlot) }
    }
}

impl Drop for Region {
    fn drop(&mut self) {
        if !self.base.is_null() {
            // SAFETY: the mapping made in `create`, unmapped once.
            unsafe { libc::munmap(self.base as *mut libc::c_void, self.len) };
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Regions of process `pid` still in `/dev/shm` (none once its runs have ended, unless it was
/// killed).
pub fn leftovers(pid: u32) -> Vec<PathBuf> {
    let prefix = format!("{FILE_PREFIX}{pid}-");
    std::fs::read_dir(SHM_DIR)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_part_has_its_own_lines() {
        assert_eq!(std::mem::size_of::<Header>(), 3 * 128);
        assert_eq!(std::mem::size_of::<StateSlot>() % 128, 0);
        assert_eq!(std::mem::size_of::<ReplySlot>() % 128, 0);
        assert!(std::mem::size_of::<StateSlot>() >= std::mem::size_of::<RobotSample>() + 8);
        assert!(std::mem::size_of::<ReplySlot>() >= std::mem::size_of::<RobotCommand>() + 20);
        let (s, r, t) = layout(3);
        assert_eq!((s % 128, r % 128, t % 128), (0, 0, 0));
    }

    #[test]
    fn a_region_is_removed_when_dropped() {
        let r = Region::create(2).unwrap();
        let path = r.path().to_path_buf();
        assert!(path.exists());
        assert_eq!(r.reply(1).take(0).map(|(_, s)| s), None, "no reply before the first tick");
        let s = RobotSample { tick: 7, robot: 2, ..Default::default() };
        r.state(1).write(&s);
        assert_eq!(r.state(1).read(), Some(s));
        assert_eq!(r.state(0).read(), None, "never written");
        let c = RobotCommand { answers_tick: 7, robot: 2, ..Default::default() };
        r.reply(1).put(&c, 42);
        assert_eq!(r.reply(1).take(7), Some((c, 42)));
        assert_eq!(r.reply(1).take(8), None);
        assert!(leftovers(std::process::id()).contains(&path));
        drop(r);
        assert!(!path.exists());
    }
}
