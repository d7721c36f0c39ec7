//! The plant's progress in shared memory, for the launcher (it times its faults and its
//! progress bar in ticks, which a slipped grid no longer equates with wall time) and for
//! observers: a page `/dev/shm/<domain prefix>plant_status` that the plant maps at setup and
//! writes with plain stores in its loop (no system call), read by anyone of the domain. It
//! carries the prefix, so the domain's cleanup removes it with the rest.

use std::fs::{File, OpenOptions};
use std::io;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::domain::{Domain, SHM_DIR};

/// The shared words.
#[repr(C)]
struct Words {
    /// The tick the plant is at (the next sample to publish), `u64::MAX` before tick 0.
    tick: AtomicU64,
    /// How far the tick grid has slipped so far [ns].
    slip_ns: AtomicU64,
    /// The run's epoch (deadline of tick 0) [ns], 0 before it is known.
    epoch_ns: AtomicU64,
    /// The plant's process id.
    pid: AtomicU64,
}

const SIZE: usize = 4096;

/// A mapping of the status page.
pub struct PlantStatus {
    ptr: *mut Words,
    _file: File,
}

// SAFETY: the mapping is only accessed through atomics.
unsafe impl Send for PlantStatus {}
// SAFETY: as above.
unsafe impl Sync for PlantStatus {}

impl PlantStatus {
    /// The status page's path in `domain`.
    pub fn path(domain: &Domain) -> PathBuf {
        PathBuf::from(SHM_DIR).join(format!("{}plant_status", domain.prefix()))
    }

    /// Creates (or takes over) the page: the plant, at setup.
    pub fn create(domain: &Domain) -> io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let path = Self::path(domain);
        let file = OpenOptions::new().read(true).write(true).create(true).truncate(false).mode(0o600).open(&path)?;
        file.set_len(SIZE as u64).map_err(|e| io::Error::new(e.kind(), format!("sizing {}: {e}", path.display())))?;
        let s = Self::map(file)?;
        s.words().tick.store(u64::MAX, Ordering::Relaxed);
        s.words().slip_ns.store(0, Ordering::Relaxed);
        s.words().epoch_ns.store(0, Ordering::Relaxed);
        s.words().pid.store(std::process::id().into(), Ordering::Release);
        Ok(s)
    }

    /// Maps an existing page (`None` while the plant has not made it).
    pub fn open(domain: &Domain) -> Option<Self> {
        let file = OpenOptions::new().read(true).write(true).open(Self::path(domain)).ok()?;
        if file.metadata().ok()?.len() < SIZE as u64 {
            return None;
        }
        Self::map(file).ok()
    }

    fn map(file: File) -> io::Result<Self> {
        use std::os::fd::AsRawFd;
        // SAFETY: maps SIZE bytes of a file of at least that size, shared; checked below.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Self { ptr: p.cast(), _file: file })
    }

    fn words(&self) -> &Words {
        // SAFETY: the mapping lives as long as self and is page-aligned, larger than Words.
        unsafe { &*self.ptr }
    }

    /// The plant: tick `k` is under way, the grid has slipped by `slip_ns`. Two stores.
    #[inline]
    pub fn publish(&self, tick: u64, slip_ns: u64) {
        let w = self.words();
        w.slip_ns.store(slip_ns, Ordering::Relaxed);
        w.tick.store(tick, Ordering::Release);
    }

    /// The plant: the run's epoch.
    pub fn set_epoch(&self, epoch_ns: u64) {
        self.words().epoch_ns.store(epoch_ns, Ordering::Release);
    }

    /// The tick the plant is at (`None` before tick 0).
    pub fn tick(&self) -> Option<u64> {
        let t = self.words().tick.load(Ordering::Acquire);
        (t != u64::MAX).then_some(t)
    }

    /// How far the grid has slipped so far [ns].
    pub fn slip_ns(&self) -> u64 {
        self.words().slip_ns.load(Ordering::Relaxed)
    }

    /// Whether the plant process that made the page still exists (it may be stopped: a paused
    /// plant is alive). A system call; not for a loop's every tick.
    pub fn plant_alive(&self) -> bool {
        let pid = self.words().pid.load(Ordering::Acquire) as i32;
        // SAFETY: signal 0 only checks that the process exists.
        pid > 0
            && (unsafe { libc::kill(pid, 0) } == 0
                || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
    }

    /// The run's epoch [ns] (`None` before it is known).
    pub fn epoch_ns(&self) -> Option<u64> {
        let e = self.words().epoch_ns.load(Ordering::Acquire);
        (e != 0).then_some(e)
    }
}

impl Drop for PlantStatus {
    fn drop(&mut self) {
        // SAFETY: unmaps what `map` mapped.
        unsafe { libc::munmap(self.ptr.cast(), SIZE) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_the_plant_writes_a_reader_sees() {
        let d = Domain::named(&format!("st-{}", std::process::id() % 100_000)).unwrap();
        let w = PlantStatus::create(&d).unwrap();
        let r = PlantStatus::open(&d).unwrap();
        assert_eq!(r.tick(), None);
        w.set_epoch(123);
        w.publish(42, 7_000_000);
        assert_eq!((r.tick(), r.slip_ns(), r.epoch_ns()), (Some(42), 7_000_000, Some(123)));
        drop((w, r));
        std::fs::remove_file(PlantStatus::path(&d)).unwrap();
    }
}
