//! The plant's progress in shared memory, for the launcher (it times its faults and its
//! progress bar in ticks, which a slipped grid no longer equates with wall time) and for
//! observers: a page `/dev/shm/<domain prefix>plant_status` that the plant maps at setup and
//! writes with plain stores in its loop (no system call), read by anyone of the domain. It
//! carries the prefix, so the domain's cleanup removes it with the rest.

use std::io;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::domain::{Domain, SHM_DIR};
use crate::shm_page::SharedPage;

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
    page: SharedPage,
}

impl PlantStatus {
    /// The status page's path in `domain`.
    pub fn path(domain: &Domain) -> PathBuf {
        PathBuf::from(SHM_DIR).join(format!("{}plant_status", domain.prefix()))
    }

    /// Creates (or takes over) the page: the plant, at setup.
    pub fn create(domain: &Domain) -> io::Result<Self> {
        let s = Self { page: SharedPage::create(&Self::path(domain), SIZE, false)? };
        s.words().tick.store(u64::MAX, Ordering::Relaxed);
        s.words().slip_ns.store(0, Ordering::Relaxed);
        s.words().epoch_ns.store(0, Ordering::Relaxed);
        s.words().pid.store(std::process::id().into(), Ordering::Release);
        Ok(s)
    }

    /// Maps an existing page (`None` while the plant has not made it).
    pub fn open(domain: &Domain) -> Option<Self> {
        Some(Self { page: SharedPage::open(&Self::path(domain), SIZE)? })
    }

    fn words(&self) -> &Words {
        self.page.get()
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

impl cotransport_core::PlantStatusBoard for PlantStatus {
    fn set_epoch(&self, epoch_ns: u64) {
        PlantStatus::set_epoch(self, epoch_ns);
    }

    fn publish(&self, tick: u64, slip_ns: u64) {
        PlantStatus::publish(self, tick, slip_ns);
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
