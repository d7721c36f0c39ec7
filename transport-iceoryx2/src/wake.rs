//! The plant's wake-up of its controllers: one futex word per core in a shared page, one
//! `FUTEX_WAKE` per core that has a waiter (docs/DESIGN.md, "The tick").
//!
//! The samples go through iceoryx2 (zero-copy, one service per robot: a controller subscribes
//! to its own robot's only); what this page carries is only *that* the tick's samples are out.
//! iceoryx2 0.9.3's event sends one Unix datagram per listener — 64 `sendto`s a tick for 64
//! robots, and a `poll` plus a `recvfrom` on every controller's wake. Here a controller waits
//! with `FUTEX_WAIT` on its core's word; the plant bumps each core's word after that core's
//! robots' samples are published (the other cores first: they run in parallel with the plant
//! while it publishes for its own core) and calls `FUTEX_WAKE` only where someone waits. A
//! free-running controller never waits: no system call is made for it.
//!
//! On a core other than the plant's, the wake-ups are made on that core: a [`CoreWaker`]
//! thread of the plant's process, pinned there one priority above the controllers, is woken
//! once (one cross-core wake-up instead of one per controller, which costs several times a
//! local one: docs/BENCHMARKS.md, "The wake-up, the tick and the placement") and wakes its
//! core's waiters with local wake-ups, while the plant goes on publishing.
//!
//! The page is `/dev/shm/<domain prefix>wake`: it carries the prefix, so the domain's cleanup
//! removes it with the rest. Each group is a cache line: `seq` (bumped once a tick) and
//! `waiters` (controllers inside `FUTEX_WAIT`). The waiter counts make the protocol lossless:
//! a waiter increments `waiters` then re-reads `seq` before sleeping; the plant bumps `seq`
//! then reads `waiters` — with sequentially consistent atomics one of them sees the other.

use std::io;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use crate::domain::{Domain, SHM_DIR};
use crate::shm_page::SharedPage;

/// Wake groups: one per core (cores beyond it share groups modulo), and one for the
/// controllers that are not pinned to a single core; one bit each in a 64-bit set.
pub const CORE_GROUPS: usize = 63;
/// The group of a controller that is not pinned to a single core.
pub const UNPINNED_GROUP: usize = CORE_GROUPS;
const GROUPS: usize = CORE_GROUPS + 1;
/// Robots the page has a slot for (the domain's limit).
pub const MAX_ROBOTS: usize = crate::message::MAX_RT_ROBOTS;
/// A robot slot's value before its controller's first wait.
const NO_GROUP: u32 = u32::MAX;

/// One core's word and its waiters, on a cache line of its own.
#[repr(C, align(64))]
struct Group {
    seq: AtomicU32,
    waiters: AtomicU32,
    /// Bumped by the plant for the group's [`CoreWaker`], which waits on it.
    relay: AtomicU32,
    /// A waker serves the group (1) or not (0: the plant wakes the waiters itself).
    relayed: AtomicU32,
}

#[repr(C)]
struct Page {
    groups: [Group; GROUPS],
    /// The groups that have (had) a controller: bit g for group g.
    used: AtomicU64,
    /// Per robot (0-based), the group its controller waits in ([`NO_GROUP`] before it does).
    robot_group: [AtomicU32; MAX_ROBOTS],
}

const SIZE: usize = std::mem::size_of::<Page>().next_multiple_of(4096);

fn group_bit(g: usize) -> u64 {
    1u64 << g
}

/// A mapping of the wake page.
pub struct WakeBoard {
    page: SharedPage,
}

impl WakeBoard {
    /// The wake page's path in `domain`.
    pub fn path(domain: &Domain) -> PathBuf {
        PathBuf::from(SHM_DIR).join(format!("{}wake", domain.prefix()))
    }

    /// Creates (or takes over, zeroed) the page: the plant, at setup.
    pub fn create(domain: &Domain) -> io::Result<Self> {
        let b = Self { page: SharedPage::create(&Self::path(domain), SIZE, true)? };
        for r in &b.page().robot_group {
            r.store(NO_GROUP, Ordering::Relaxed);
        }
        b.page().used.store(0, Ordering::Release);
        Ok(b)
    }

    /// Maps the page the plant made (`None` while it has not).
    pub fn open(domain: &Domain) -> Option<Self> {
        Some(Self { page: SharedPage::open(&Self::path(domain), SIZE)? })
    }

    fn page(&self) -> &Page {
        self.page.get()
    }

    /// The plant: the tick's samples for `group`'s controllers are out. Bumps the group's
    /// word and wakes its waiters (one `FUTEX_WAKE`, only if anyone waits). Returns whether a
    /// system call was made.
    #[inline]
    pub fn wake(&self, group: usize) -> bool {
        let g = &self.page().groups[group];
        g.seq.fetch_add(1, Ordering::SeqCst);
        if g.waiters.load(Ordering::SeqCst) == 0 {
            return false;
        }
        if g.relayed.load(Ordering::Relaxed) == 1 {
            g.relay.fetch_add(1, Ordering::SeqCst);
            futex_wake(&g.relay, 1);
        } else {
            futex_wake(&g.seq, i32::MAX);
        }
        true
    }

    /// The groups with a controller, as a bit set (bit g for group g; see [`Self::wake`]).
    #[inline]
    pub fn used_groups(&self) -> u64 {
        self.page().used.load(Ordering::SeqCst)
    }

    /// The group robot `robot`'s (0-based) controller waits in, if it has waited yet.
    #[inline]
    pub fn robot_group(&self, robot: usize) -> Option<usize> {
        let g = self.page().robot_group[robot].load(Ordering::Relaxed);
        (g != NO_GROUP).then_some(g as usize)
    }

    /// A controller's (or bridge's) membership of `group` for robot `robot` (0-based):
    /// it waits on that group's word from now on (setup; the page stays mapped in it).
    pub fn listen(self, robot: usize, group: usize) -> WakeListener {
        let p = self.page();
        p.used.fetch_or(group_bit(group), Ordering::SeqCst);
        p.robot_group[robot].store(group as u32, Ordering::Relaxed);
        let seen = p.groups[group].seq.load(Ordering::SeqCst);
        WakeListener { board: self, group, seen }
    }
}

/// The wake group of the calling thread: the core it is pinned to (modulo
/// [`CORE_GROUPS`]), or [`UNPINNED_GROUP`]. One system call: for setup, not for a loop.
pub fn own_group() -> usize {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity fills it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: the calling thread's mask, into a set of the right size.
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return UNPINNED_GROUP;
    }
    let max = 8 * std::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: CPU_ISSET reads the set within its size.
    let cpus: Vec<usize> = (0..max).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect();
    match cpus.as_slice() {
        [one] => one % CORE_GROUPS,
        _ => UNPINNED_GROUP,
    }
}

/// A waiter in one group: remembers the last tick word it saw.
pub struct WakeListener {
    board: WakeBoard,
    group: usize,
    seen: u32,
}

impl WakeListener {
    /// Waits up to `timeout` until the plant has bumped the group's word since the last call
    /// (at once if it already has). `true` if it did. No allocation; one `FUTEX_WAIT` when
    /// nothing is out yet.
    #[inline]
    pub fn wait(&mut self, timeout: Duration) -> bool {
        if self.advanced() {
            return true;
        }
        let g = &self.board.page().groups[self.group];
        g.waiters.fetch_add(1, Ordering::SeqCst);
        if g.seq.load(Ordering::SeqCst) == self.seen {
            futex_wait(&g.seq, self.seen, timeout);
        }
        g.waiters.fetch_sub(1, Ordering::SeqCst);
        self.advanced()
    }

    /// The group it waits in.
    pub fn group(&self) -> usize {
        self.group
    }

    #[inline]
    fn advanced(&mut self) -> bool {
        let now = self.board.page().groups[self.group].seq.load(Ordering::Acquire);
        if now == self.seen {
            return false;
        }
        self.seen = now;
        true
    }
}

/// `FUTEX_WAIT` on a word of a shared mapping (not `FUTEX_PRIVATE_FLAG`: the waker is another
/// process) while it holds `expected`, for at most `timeout`. Returns on a wake, a changed
/// word, a signal or the timeout alike: the caller looks at the word.
#[inline]
fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as _ };
    // SAFETY: a valid, aligned word of a live mapping and a valid timespec.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAIT, expected, &ts as *const libc::timespec);
    }
}

/// `FUTEX_WAKE` of up to `count` waiters on a word of a shared mapping.
#[inline]
fn futex_wake(word: &AtomicU32, count: i32) {
    // SAFETY: a valid, aligned word of a live mapping.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, count);
    }
}

/// The wake-up of one core's controllers made on that core (module docs): a thread of the
/// plant's process pinned to the core at a SCHED_FIFO priority above the controllers'. It
/// waits on its group's relay word and wakes the group's waiters when the plant bumps it.
/// Dropping it stops the thread; the plant then wakes the group itself again.
pub struct CoreWaker {
    board: std::sync::Arc<WakeBoard>,
    group: usize,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl CoreWaker {
    /// Starts the waker of `core` at SCHED_FIFO `priority` on the page of `domain`. Setup: it
    /// spawns, and returns once the thread is in place (or why it could not be: then nothing
    /// is relayed and the plant wakes the group itself).
    pub fn start(domain: &Domain, core: usize, priority: u8) -> io::Result<Self> {
        let board =
            std::sync::Arc::new(WakeBoard::open(domain).ok_or_else(|| io::Error::other("the wake page is not there"))?);
        let group = core % CORE_GROUPS;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (tx, rx) = std::sync::mpsc::channel::<Result<(), String>>();
        let (b, st) = (board.clone(), stop.clone());
        let thread = std::thread::Builder::new().name(format!("waker-{core}")).spawn(move || {
            let req = crate::rt::RtRequest {
                core: Some(core),
                fifo_priority: Some(priority),
                lock_memory: false,
                require: false,
            };
            match crate::rt::apply(&req) {
                Ok(g) if g.complete(&req) => {
                    let _ = tx.send(Ok(()));
                }
                Ok(g) => {
                    let _ = tx.send(Err(g.warnings.join("; ")));
                    return;
                }
                Err(e) => {
                    let _ = tx.send(Err(e.to_string()));
                    return;
                }
            }
            relay(&b.page().groups[group], &st);
        })?;
        match rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(why)) => {
                let _ = thread.join();
                return Err(io::Error::other(format!("waker on core {core}: {why}")));
            }
            Err(_) => return Err(io::Error::other(format!("waker on core {core} ended at its start"))),
        }
        board.page().groups[group].relayed.store(1, Ordering::SeqCst);
        Ok(Self { board, group, stop, thread: Some(thread) })
    }
}

impl Drop for CoreWaker {
    fn drop(&mut self) {
        let g = &self.board.page().groups[self.group];
        g.relayed.store(0, Ordering::SeqCst);
        self.stop.store(true, Ordering::Relaxed);
        g.relay.fetch_add(1, Ordering::SeqCst);
        futex_wake(&g.relay, 1);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The waker's loop: wait for the plant's bump of the relay word, wake the group's waiters.
/// A bump it was too late to sleep for is seen at once (the word changed).
fn relay(g: &Group, stop: &std::sync::atomic::AtomicBool) {
    let mut seen = g.relay.load(Ordering::SeqCst);
    while !stop.load(Ordering::Relaxed) {
        futex_wait(&g.relay, seen, Duration::from_millis(100));
        let now = g.relay.load(Ordering::SeqCst);
        if now != seen {
            seen = now;
            futex_wake(&g.seq, i32::MAX);
        }
    }
    // Whoever still waits is woken by the plant itself from now on (`relayed` is 0).
    futex_wake(&g.seq, i32::MAX);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_waiter_sees_every_bump_and_times_out_without_one() {
        let d = Domain::named(&format!("wk{}", std::process::id() % 100_000)).unwrap();
        let board = WakeBoard::create(&d).unwrap();
        let other = WakeBoard::open(&d).unwrap();
        let mut w = other.listen(3, 1);
        assert_eq!(board.robot_group(3), Some(1));
        assert_eq!(board.robot_group(2), None);
        assert_eq!(board.used_groups(), 1 << 1);
        assert!(!w.wait(Duration::from_millis(20)), "nothing out yet: the wait times out");
        assert!(!board.wake(1), "nobody waits: no system call");
        assert!(w.wait(Duration::from_secs(5)), "a bump before the wait is seen at once");
        let waker = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            let mut called = false;
            for _ in 0..200 {
                called |= board.wake(1);
                if called {
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            called
        });
        assert!(w.wait(Duration::from_secs(5)), "woken by the plant");
        assert!(waker.join().unwrap(), "a waiter in FUTEX_WAIT is woken with one system call");
        let _ = std::fs::remove_file(WakeBoard::path(&d));
    }
}
