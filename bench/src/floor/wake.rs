//! The broadcasts the floor compares: how the plant wakes N blocked controllers once a tick.
//!
//! - [`Broadcast::Futex`]: one `FUTEX_WAKE` (all waiters) on the region's tick word, issued
//!   only when the waiters' counter is nonzero: one system call for every robot.
//! - [`Broadcast::Eventfd`]: one `eventfd` per controller, the plant `write`s each (N system
//!   calls); a controller `poll`s its descriptor and `read`s it.
//! - [`Broadcast::Iceoryx2`]: the runtime's wake-up as it is today, one iceoryx2 event service
//!   `floor/<i>/wake` per robot with one notifier (plant) and one listener (controller); the
//!   controller `poll`s the listener's descriptor and drains it with `try_wait_all`, exactly
//!   as the runtime's controllers do.

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use cotransport_runtime::ipc::{self, Ipc};
use cotransport_runtime::Domain;
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use serde::{Deserialize, Serialize};

use super::region::Header;
use crate::BenchError;

/// How the floor's plant wakes its controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Broadcast {
    /// One `FUTEX_WAKE` on a shared 32-bit word (when someone waits).
    #[serde(rename = "futex")]
    Futex,
    /// One `eventfd` per controller, written one by one.
    #[serde(rename = "eventfd")]
    Eventfd,
    /// One iceoryx2 event per controller, notified one by one (the runtime's wake-up).
    #[serde(rename = "iceoryx2")]
    Iceoryx2,
}

impl Broadcast {
    /// Every broadcast.
    pub const ALL: [Broadcast; 3] = [Broadcast::Futex, Broadcast::Eventfd, Broadcast::Iceoryx2];

    /// `futex`, `eventfd` or `iceoryx2`.
    pub fn name(self) -> &'static str {
        match self {
            Broadcast::Futex => "futex",
            Broadcast::Eventfd => "eventfd",
            Broadcast::Iceoryx2 => "iceoryx2",
        }
    }
}

impl fmt::Display for Broadcast {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Broadcast {
    type Err = BenchError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Broadcast::ALL.into_iter().find(|b| b.name() == s).ok_or_else(|| BenchError::UnknownBroadcast(s.into()))
    }
}

/// `FUTEX_WAIT` on `word` while it holds `expected`, at most `timeout` (a shared futex: the
/// word lives in memory mapped by several processes, so not `FUTEX_PRIVATE_FLAG`).
#[inline]
fn futex_wait(word: &std::sync::atomic::AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as _ };
    // SAFETY: a valid futex word and timespec; the result (woken, EAGAIN, ETIMEDOUT, EINTR) is
    // judged by the caller re-reading the word.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAIT, expected, &ts as *const libc::timespec);
    }
}

/// `FUTEX_WAKE` of every waiter on `word`; `Err(errno)` if the call failed.
#[inline]
fn futex_wake_all(word: &std::sync::atomic::AtomicU32) -> Result<(), i32> {
    // SAFETY: a valid futex word.
    let r = unsafe { libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, i32::MAX) };
    if r < 0 {
        Err(errno())
    } else {
        Ok(())
    }
}

fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// Waits up to `timeout` for `fd` to be readable; `Ok(false)` on timeout or `EINTR`.
#[inline]
fn poll_in(fd: i32, timeout: Duration) -> Result<bool, i32> {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    // SAFETY: one valid pollfd.
    let r = unsafe { libc::poll(&mut pfd, 1, timeout.as_millis().min(i32::MAX as u128) as i32) };
    match r {
        0 => Ok(false),
        r if r > 0 => Ok(true),
        _ if errno() == libc::EINTR => Ok(false),
        _ => Err(errno()),
    }
}

/// One eventfd, closed on drop.
pub(crate) struct EventFd(i32);

impl EventFd {
    /// A non-blocking eventfd (`EFD_CLOEXEC`: a fork keeps it, an exec does not).
    pub(crate) fn new() -> Result<Self, BenchError> {
        // SAFETY: plain system call.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(BenchError::io("eventfd", std::io::Error::last_os_error()));
        }
        Ok(Self(fd))
    }

    #[inline]
    fn signal(&self) -> Result<(), i32> {
        let one = 1_u64;
        // SAFETY: writes 8 bytes from a live u64.
        let r = unsafe { libc::write(self.0, &one as *const u64 as *const libc::c_void, 8) };
        if r == 8 {
            Ok(())
        } else {
            Err(errno())
        }
    }

    #[inline]
    fn drain(&self) {
        let mut v = 0_u64;
        // SAFETY: reads 8 bytes into a live u64; EAGAIN (nothing there) is fine.
        unsafe { libc::read(self.0, &mut v as *mut u64 as *mut libc::c_void, 8) };
    }
}

impl Drop for EventFd {
    fn drop(&mut self) {
        // SAFETY: closes the descriptor owned here, once.
        unsafe { libc::close(self.0) };
    }
}

/// Service name (in the run's domain) of robot `robot`'s (1-based) wake-up event.
fn wake_service(domain: &Domain, robot: usize) -> ServiceName {
    domain.service(&format!("floor/{robot}/wake"))
}

fn iox_error(what: String, e: impl fmt::Debug) -> BenchError {
    BenchError::Iceoryx2 { what, cause: format!("{e:?}") }
}

/// Opens or creates robot `robot`'s wake event (either side may come first), retrying until
/// `deadline` while the other side is creating it.
fn event(node: &Node<Ipc>, domain: &Domain, robot: usize, deadline: Instant) -> Result<EventFactory<Ipc>, BenchError> {
    let name = wake_service(domain, robot);
    loop {
        match node.service_builder(&name).event().max_notifiers(1).max_listeners(1).open_or_create() {
            Ok(f) => return Ok(f),
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
            Err(e) => return Err(iox_error(format!("wake event {name}"), e)),
        }
    }
}

/// The plant's iceoryx2 side. Fields drop in order: notifiers, services, node.
pub(crate) struct IoxPlant {
    notifiers: Vec<Notifier<Ipc>>,
    _services: Vec<EventFactory<Ipc>>,
    _node: Node<Ipc>,
}

impl IoxPlant {
    /// A node `floor-plant` and a notifier on every robot's wake event.
    pub(crate) fn open(domain: &Domain, robots: usize, wait: Duration) -> Result<Self, BenchError> {
        let node = ipc::node(domain, "floor-plant")?;
        let deadline = Instant::now() + wait;
        let mut services = Vec::with_capacity(robots);
        let mut notifiers = Vec::with_capacity(robots);
        for robot in 1..=robots {
            let f = event(&node, domain, robot, deadline)?;
            notifiers.push(f.notifier_builder().create().map_err(|e| iox_error(format!("notifier {robot}"), e))?);
            services.push(f);
        }
        Ok(Self { notifiers, _services: services, _node: node })
    }
}

/// A controller's iceoryx2 side. Fields drop in order: listener, service, node.
pub(crate) struct IoxController {
    listener: Listener<Ipc>,
    fd: i32,
    _service: EventFactory<Ipc>,
    _node: Node<Ipc>,
}

impl IoxController {
    /// A node `floor-<robot>` and a listener on the robot's wake event.
    pub(crate) fn open(domain: &Domain, robot: usize, wait: Duration) -> Result<Self, BenchError> {
        let node = ipc::node(domain, &format!("floor-{robot}"))?;
        let service = event(&node, domain, robot, Instant::now() + wait)?;
        let listener = service.listener_builder().create().map_err(|e| iox_error(format!("listener {robot}"), e))?;
        // SAFETY: the descriptor stays owned by the listener, which lives as long as `self`.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        Ok(Self { listener, fd, _service: service, _node: node })
    }
}

/// The plant's side of a broadcast.
pub(crate) enum PlantWake {
    /// [`Broadcast::Futex`].
    Futex,
    /// [`Broadcast::Eventfd`]: one descriptor per robot.
    Eventfd(Vec<EventFd>),
    /// [`Broadcast::Iceoryx2`].
    Iceoryx2(IoxPlant),
}

impl PlantWake {
    /// Wakes every controller: the tick word has been bumped already. Allocation-free;
    /// `Err(errno)` of the first failed call (the others are still made).
    #[inline]
    pub(crate) fn wake_all(&mut self, header: &Header) -> Result<(), i32> {
        match self {
            PlantWake::Futex => {
                if header.waiters.count.load(Ordering::SeqCst) != 0 {
                    futex_wake_all(&header.tick.seq)
                } else {
                    Ok(())
                }
            }
            PlantWake::Eventfd(fds) => {
                let mut r = Ok(());
                for fd in fds.iter() {
                    r = r.and(fd.signal());
                }
                r
            }
            PlantWake::Iceoryx2(p) => {
                let mut r = Ok(());
                for n in &p.notifiers {
                    r = r.and(n.notify().map(|_| ()).map_err(|_| libc::EIO));
                }
                r
            }
        }
    }

    /// Wakes every controller whatever the waiters' counter says (the end of the run).
    pub(crate) fn wake_all_unconditionally(&mut self, header: &Header) {
        let _ = futex_wake_all(&header.tick.seq);
        let _ = self.wake_all(header);
    }
}

/// A controller's side of a broadcast.
pub(crate) enum ControllerWake<'a> {
    /// [`Broadcast::Futex`]: the tick word's value last seen.
    Futex(u32),
    /// [`Broadcast::Eventfd`]: this robot's descriptor.
    Eventfd(&'a EventFd),
    /// [`Broadcast::Iceoryx2`].
    Iceoryx2(Box<IoxController>),
}

impl ControllerWake<'_> {
    /// Blocks until the plant's next broadcast or `timeout`; `Ok(true)` if woken (for the
    /// futex: the tick word moved). Allocation-free.
    #[inline]
    pub(crate) fn wait(&mut self, header: &Header, timeout: Duration) -> Result<bool, i32> {
        match self {
            ControllerWake::Futex(last) => Ok(futex_wait_for_tick(header, last, timeout)),
            ControllerWake::Eventfd(fd) => {
                let ready = poll_in(fd.0, timeout)?;
                if ready {
                    fd.drain();
                }
                Ok(ready)
            }
            ControllerWake::Iceoryx2(c) => {
                let ready = poll_in(c.fd, timeout)?;
                if ready {
                    c.listener.try_wait_all(|_| {}).map_err(|_| libc::EIO)?;
                }
                Ok(ready)
            }
        }
    }
}

/// The waiters-counter protocol, controller side: if the word still holds `last`, count
/// ourselves in, check again, and only then `FUTEX_WAIT`. With SeqCst on both sides either the
/// plant's read of the counter sees us (and wakes) or our second read sees its bump (and we do
/// not sleep); the kernel's own compare in `FUTEX_WAIT` closes the rest. `true` (and `last`
/// updated) when the word moved.
#[inline]
fn futex_wait_for_tick(header: &Header, last: &mut u32, timeout: Duration) -> bool {
    let word = &header.tick.seq;
    let mut now = word.load(Ordering::SeqCst);
    if now == *last {
        header.waiters.count.fetch_add(1, Ordering::SeqCst);
        if word.load(Ordering::SeqCst) == *last {
            futex_wait(word, *last, timeout);
        }
        header.waiters.count.fetch_sub(1, Ordering::SeqCst);
        now = word.load(Ordering::SeqCst);
    }
    let moved = now != *last;
    *last = now;
    moved
}
