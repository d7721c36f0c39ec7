//! The stall watch (docs/DESIGN.md, "Stalls are the machine's"): one small thread per core
//! that the run uses, pinned to it at a SCHED_FIFO priority above every loop of the run, that
//! wakes on its own absolute grid every [`StallWatchConfig::beat_ns`] and stamps the time. The
//! project's own processes cannot delay it (they all run below it), so a beat that comes late
//! means the machine did not run that core: the host stalled the vCPU, a kernel thread or an
//! interrupt at a higher priority ran, or the whole process was stopped. The plant reads the
//! stamps (plain loads from memory, no system call) when a command is missing, to tell a
//! controller that had its period and did not answer from one that never got its CPU.
//!
//! What it can see: every stall of at least one beat (it always covers a beat time), and
//! shorter ones that cover a beat. A stall shorter than a beat that falls between two beats is
//! missed; with the default beat of half a period it leaves the controllers at least half
//! their period.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crate::clock::{monotonic_ns, sleep_until_ns};
use crate::rt::{self, RtRequest};

/// How the watch runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StallWatchConfig {
    /// Interval between beats [ns].
    pub beat_ns: u64,
    /// A beat later than this after its time marks a stall [ns].
    pub threshold_ns: u64,
    /// SCHED_FIFO priority of the watch threads (`None`: normal scheduling, which makes the
    /// watch see the run's own load as stalls too).
    pub priority: Option<u8>,
}

impl StallWatchConfig {
    /// The defaults for a loop of period `period_ns`: a beat every half period, a stall from
    /// 200 µs (or a fifth of the period, whichever is less) on.
    pub fn for_period(period_ns: u64, priority: Option<u8>) -> Self {
        Self { beat_ns: (period_ns / 2).max(50_000), threshold_ns: (period_ns / 5).min(200_000), priority }
    }
}

/// One core's stamps, on their own cache line.
#[repr(align(64))]
#[derive(Default)]
struct Beat {
    /// When the watch last ran on this core.
    last_ns: AtomicU64,
    /// The end of the latest stall seen (0: none yet).
    stall_end_ns: AtomicU64,
    /// Stalls seen so far.
    stalls: AtomicU64,
    /// The longest stall seen [ns].
    longest_ns: AtomicU64,
}

/// What the plant reads: the stamps of every watched core.
#[derive(Clone)]
pub struct StallView {
    beats: Arc<[Beat]>,
    cores: Arc<[usize]>,
    config: StallWatchConfig,
}

impl StallView {
    /// A view of `slots` cores whose stamps no thread writes: the simulator's stall watch,
    /// stamped by its driver through [`StallView::stamp`] as its stepped clock advances.
    pub fn stamped_by_driver(slots: usize, config: StallWatchConfig) -> Self {
        Self { beats: (0..slots).map(|_| Beat::default()).collect(), cores: (0..slots).collect(), config }
    }

    /// What the watch thread of core `slot` would have stamped by `now_ns`: a beat at
    /// `now_ns` if the core runs (`running`), and, when a stall of it ended at `stall_end_ns`
    /// (later than the last one recorded), that stall, from the last beat before it. A core
    /// that does not run keeps its last beat, which goes overdue.
    pub fn stamp(&self, slot: usize, now_ns: u64, running: bool, stall_end_ns: Option<u64>) {
        let b = &self.beats[slot];
        if let Some(end) = stall_end_ns.filter(|&e| e > b.stall_end_ns.load(Ordering::Relaxed)) {
            let length = end.saturating_sub(b.last_ns.load(Ordering::Relaxed));
            b.stall_end_ns.store(end, Ordering::Release);
            b.stalls.fetch_add(1, Ordering::Relaxed);
            b.longest_ns.fetch_max(length, Ordering::Relaxed);
        }
        if running {
            b.last_ns.store(now_ns, Ordering::Release);
        }
    }

    /// The slot of `core` in this view (`None`: not watched).
    pub fn slot(&self, core: usize) -> Option<usize> {
        self.cores.iter().position(|&c| c == core)
    }

    /// The watched cores, in slot order.
    pub fn cores(&self) -> &[usize] {
        &self.cores
    }

    /// The settings.
    pub fn config(&self) -> &StallWatchConfig {
        &self.config
    }

    /// When core `slot` was last unavailable, if that was after `since_ns`: `now_ns` while a
    /// stall is still going on (the beat is overdue), else the end of the latest stall if it
    /// ended after `since_ns`, else `None`. Plain loads; no system call.
    #[inline]
    pub fn unavailable_after(&self, slot: usize, since_ns: u64, now_ns: u64) -> Option<u64> {
        let b = &self.beats[slot];
        let last = b.last_ns.load(Ordering::Acquire);
        if last != 0 && now_ns > last + self.config.beat_ns + self.config.threshold_ns {
            return Some(now_ns);
        }
        let end = b.stall_end_ns.load(Ordering::Acquire);
        (end > since_ns).then_some(end)
    }

    /// Stalls seen on core `slot` so far, and the longest [ns].
    pub fn stalls(&self, slot: usize) -> (u64, u64) {
        let b = &self.beats[slot];
        (b.stalls.load(Ordering::Relaxed), b.longest_ns.load(Ordering::Relaxed))
    }
}

/// The running watch: its threads end when it is dropped.
pub struct StallWatch {
    view: StallView,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// Cores whose thread could not be pinned or raised (one line each).
    pub warnings: Vec<String>,
}

impl StallWatch {
    /// Starts one watch thread on each of `cores` (duplicates are watched once). Setup: it
    /// allocates, spawns and waits until every thread has made its first beat.
    pub fn start(cores: &[usize], config: StallWatchConfig) -> std::io::Result<Self> {
        let mut unique: Vec<usize> = Vec::new();
        for &c in cores {
            if !unique.contains(&c) {
                unique.push(c);
            }
        }
        let beats: Arc<[Beat]> = unique.iter().map(|_| Beat::default()).collect();
        let view = StallView { beats, cores: unique.clone().into(), config };
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = std::sync::mpsc::channel::<Option<String>>();
        let mut threads = Vec::new();
        for (slot, &core) in unique.iter().enumerate() {
            let (view, stop, tx) = (view.clone(), stop.clone(), tx.clone());
            threads.push(std::thread::Builder::new().name(format!("stall-watch-{core}")).spawn(move || {
                let req =
                    RtRequest { core: Some(core), fifo_priority: config.priority, lock_memory: false, require: false };
                let warning = match rt::apply(&req) {
                    Ok(g) if g.complete(&req) => None,
                    Ok(g) => Some(format!("stall watch on core {core}: {}", g.warnings.join("; "))),
                    Err(e) => Some(format!("stall watch on core {core}: {e}")),
                };
                let _ = tx.send(warning);
                beat(&view.beats[slot], &config, &stop);
            })?);
        }
        drop(tx);
        // One word from each thread once it has placed itself (its sender lives on with it).
        let warnings = rx.iter().take(unique.len()).flatten().collect();
        // Every thread beats once before the watch is handed out.
        for slot in 0..unique.len() {
            while view.beats[slot].last_ns.load(Ordering::Acquire) == 0 {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
        Ok(Self { view, stop, threads, warnings })
    }

    /// What the plant reads.
    pub fn view(&self) -> StallView {
        self.view.clone()
    }
}

impl Drop for StallWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A watch thread's loop: sleep to the next beat on an absolute grid, stamp; a late beat is a
/// stall from the previous beat (the latest moment the core is known to have run) to now. A
/// beat missed altogether is skipped, not made up.
fn beat(b: &Beat, c: &StallWatchConfig, stop: &AtomicBool) {
    let mut last = monotonic_ns();
    b.last_ns.store(last, Ordering::Release);
    let mut next = last + c.beat_ns;
    while !stop.load(Ordering::Relaxed) {
        let woke = sleep_until_ns(next);
        if woke > next + c.threshold_ns {
            let length = woke - last;
            b.stall_end_ns.store(woke, Ordering::Release);
            b.stalls.fetch_add(1, Ordering::Relaxed);
            b.longest_ns.fetch_max(length, Ordering::Relaxed);
        }
        b.last_ns.store(woke, Ordering::Release);
        last = woke;
        next += c.beat_ns;
        if next <= woke {
            next = woke + c.beat_ns - (woke - next) % c.beat_ns;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stopped process is what a host stall looks like from inside: the watch thread sees
    /// its beat come late and marks the core unavailable until it runs again.
    #[test]
    fn a_stopped_watch_reports_the_stall_when_it_runs_again() {
        let cfg = StallWatchConfig { beat_ns: 500_000, threshold_ns: 200_000, priority: None };
        let w = StallWatch::start(&[0, 0], cfg).unwrap();
        let v = w.view();
        assert_eq!(v.cores(), &[0]);
        let slot = v.slot(0).unwrap();
        let since = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(5));
        // Nothing stopped the core (normal scheduling may still be late now and then: only
        // the absence of an ongoing stall is asserted).
        let now = monotonic_ns();
        assert!(v.unavailable_after(slot, now, now).is_none_or(|t| t < now));
        // Stop the beats by hand, as a stall would: the beat goes overdue.
        let b = &v.beats[slot];
        w.stop.store(true, Ordering::Relaxed);
        std::thread::sleep(std::time::Duration::from_millis(5));
        let now = monotonic_ns();
        assert_eq!(v.unavailable_after(slot, since, now), Some(now), "an overdue beat is an ongoing stall");
        // A stall that ended is reported with its end, only after `since`.
        b.last_ns.store(now, Ordering::Release);
        b.stall_end_ns.store(now - 1_000, Ordering::Release);
        assert_eq!(v.unavailable_after(slot, since, now), Some(now - 1_000));
        assert_eq!(v.unavailable_after(slot, now, now), None);
    }
}
