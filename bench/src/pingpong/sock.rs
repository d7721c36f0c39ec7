//! The socket transports: a connected Unix `SOCK_SEQPACKET` pair and loopback UDP.
//!
//! Payload: the raw bytes of the `#[repr(C)]` [`RobotSample`] and [`RobotCommand`], sent and
//! received through a byte view of the struct ([`Pod`]). Both sides are the same binary on
//! the same machine (same layout, same endianness); a message of any other size is refused.

use std::mem::{size_of, MaybeUninit};
use std::net::{Ipv4Addr, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::fs::DirBuilderExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use cotransport_runtime::message::Wire as Pod;
use cotransport_runtime::{RobotCommand, RobotSample};

use super::{no_peer, LinkError, PingLink, PongLink, Transport};
use crate::BenchError;

fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// Sends `v` as one message.
#[inline]
fn send_pod<T: Pod>(fd: RawFd, v: &T) -> Result<(), LinkError> {
    loop {
        // SAFETY: `T: Pod`, so all `size_of::<T>()` bytes behind `v` are initialized.
        let r = unsafe { libc::send(fd, (v as *const T).cast(), size_of::<T>(), libc::MSG_NOSIGNAL) };
        if r == size_of::<T>() as isize {
            return Ok(());
        }
        if r >= 0 {
            return Err(LinkError::Malformed(r as usize));
        }
        match errno() {
            libc::EINTR => continue,
            libc::EPIPE | libc::ECONNRESET => return Err(LinkError::Closed),
            e => return Err(LinkError::Os(e)),
        }
    }
}

/// Receives one message without blocking: `None` if there is none. `eof_on_empty`: an empty
/// message is the end of the connection (`SOCK_SEQPACKET`).
#[inline]
fn recv_pod<T: Pod>(fd: RawFd, eof_on_empty: bool) -> Result<Option<T>, LinkError> {
    let mut v = MaybeUninit::<T>::uninit();
    loop {
        // SAFETY: writes at most size_of::<T>() bytes into `v`; MSG_TRUNC only makes the
        // return value the message's real length.
        let r = unsafe { libc::recv(fd, v.as_mut_ptr().cast(), size_of::<T>(), libc::MSG_DONTWAIT | libc::MSG_TRUNC) };
        if r == size_of::<T>() as isize {
            // SAFETY: every byte was written, and every bit pattern is a valid `T` (`Pod`).
            return Ok(Some(unsafe { v.assume_init() }));
        }
        if r == 0 && eof_on_empty {
            return Err(LinkError::Closed);
        }
        if r >= 0 {
            return Err(LinkError::Malformed(r as usize));
        }
        match errno() {
            libc::EINTR => continue,
            libc::EAGAIN => return Ok(None),
            libc::ECONNRESET => return Err(LinkError::Closed),
            e => return Err(LinkError::Os(e)),
        }
    }
}

/// Blocks until `fd` is readable (or in error) or `CLOCK_MONOTONIC` reaches `deadline_ns`
/// (`ppoll`, nanosecond timeout).
#[inline]
pub(crate) fn poll_until(fd: RawFd, deadline_ns: u64) -> Result<bool, LinkError> {
    loop {
        let now = cotransport_runtime::monotonic_ns();
        if now >= deadline_ns {
            return Ok(false);
        }
        let left = deadline_ns - now;
        let ts = libc::timespec {
            tv_sec: (left / 1_000_000_000) as libc::time_t,
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd and timespec; no signal mask.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        match r {
            0 => return Ok(false),
            r if r > 0 => return Ok(true),
            _ if errno() == libc::EINTR => continue,
            _ => return Err(LinkError::Os(errno())),
        }
    }
}

/// Blocks until `fd` is readable or `timeout` passes (`poll`, millisecond timeout, as the
/// runtime's controller waits).
#[inline]
fn poll_for(fd: RawFd, timeout: Duration) -> Result<bool, LinkError> {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd.
    let r = unsafe { libc::poll(&mut pfd, 1, ms) };
    match r {
        0 => Ok(false),
        r if r > 0 => Ok(true),
        _ if errno() == libc::EINTR => Ok(false),
        _ => Err(LinkError::Os(errno())),
    }
}

/// The directory of endpoint `endpoint`'s Unix socket: `$TMPDIR/cotransport-bench-<endpoint>`
/// (`/tmp/…` without `TMPDIR`; both sides must see the same `TMPDIR`).
pub fn uds_dir(endpoint: &str) -> PathBuf {
    std::env::temp_dir().join(format!("cotransport-bench-{endpoint}"))
}

/// The path B listens at: `<uds_dir>/pong.sock`.
pub fn uds_path(endpoint: &str) -> PathBuf {
    uds_dir(endpoint).join("pong.sock")
}

/// The UDP ports of an endpoint, `(B's, A's)`: `P = 20000 + 2·(FNV-1a(endpoint) mod 6000)`
/// and `P + 1`, in 20000–31999, below the kernel's ephemeral range.
pub fn udp_ports(endpoint: &str) -> (u16, u16) {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in endpoint.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let base = 20_000 + 2 * (h % 6000) as u16;
    (base, base + 1)
}

fn sockaddr_un(path: &Path) -> Result<(libc::sockaddr_un, libc::socklen_t), BenchError> {
    use std::os::unix::ffi::OsStrExt;
    // SAFETY: plain data, all zeros is valid.
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    let bytes = path.as_os_str().as_bytes();
    if bytes.len() >= addr.sun_path.len() {
        return Err(BenchError::BadConfig(format!(
            "socket path {} is longer than {} bytes (set TMPDIR to a shorter directory)",
            path.display(),
            addr.sun_path.len() - 1
        )));
    }
    for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
        *d = *s as libc::c_char;
    }
    Ok((addr, std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t))
}

fn seqpacket() -> Result<OwnedFd, BenchError> {
    // SAFETY: plain system call.
    let fd = unsafe { libc::socket(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0) };
    if fd < 0 {
        return Err(BenchError::io("socket(AF_UNIX, SOCK_SEQPACKET)", std::io::Error::last_os_error()));
    }
    // SAFETY: a fresh descriptor this process owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

/// Removes the socket and its directory (ignoring what is already gone).
fn remove_uds_files(endpoint: &str) {
    let _ = std::fs::remove_file(uds_path(endpoint));
    let _ = std::fs::remove_dir(uds_dir(endpoint));
}

/// Removes the socket file and its directory when dropped.
struct UdsFiles<'a>(&'a str);

impl Drop for UdsFiles<'_> {
    fn drop(&mut self) {
        remove_uds_files(self.0);
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Ping,
    Pong,
}

/// A connected socket, either side.
pub(crate) struct SocketLink {
    fd: OwnedFd,
    transport: Transport,
    role: Role,
    endpoint: String,
    stopped: bool,
}

impl SocketLink {
    fn new(fd: OwnedFd, transport: Transport, role: Role, endpoint: &str) -> Self {
        Self { fd, transport, role, endpoint: endpoint.into(), stopped: false }
    }

    /// B's side of `uds`: binds and listens at [`uds_path`], accepts A's connection (until
    /// `deadline`), then removes the socket file and directory.
    pub(crate) fn uds_pong(endpoint: &str, started: Instant, deadline: Instant) -> Result<Self, BenchError> {
        let dir = uds_dir(endpoint);
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&dir)
            .map_err(|e| BenchError::io(format!("creating {}", dir.display()), e))?;
        let files = UdsFiles(endpoint);
        let path = uds_path(endpoint);
        // A socket file left by a run that died: nobody can connect to it any more.
        let _ = std::fs::remove_file(&path);
        let (addr, len) = sockaddr_un(&path)?;
        let listener = seqpacket()?;
        // SAFETY: valid socket and address.
        if unsafe { libc::bind(listener.as_raw_fd(), (&addr as *const libc::sockaddr_un).cast(), len) } != 0 {
            return Err(BenchError::io(format!("binding {}", path.display()), std::io::Error::last_os_error()));
        }
        // SAFETY: valid socket.
        if unsafe { libc::listen(listener.as_raw_fd(), 1) } != 0 {
            return Err(BenchError::io(format!("listening at {}", path.display()), std::io::Error::last_os_error()));
        }
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(no_peer(Transport::UnixSocket, endpoint, "ping", started));
            }
            match poll_for(listener.as_raw_fd(), left.min(Duration::from_millis(100))) {
                Ok(true) => {}
                Ok(false) => continue,
                Err(e) => return Err(BenchError::io(format!("waiting at {}", path.display()), os_error(e))),
            }
            // SAFETY: valid listening socket; the peer's address is not wanted.
            let fd = unsafe {
                libc::accept4(listener.as_raw_fd(), std::ptr::null_mut(), std::ptr::null_mut(), libc::SOCK_CLOEXEC)
            };
            if fd >= 0 {
                drop(files);
                // SAFETY: a fresh descriptor this process owns.
                let fd = unsafe { OwnedFd::from_raw_fd(fd) };
                return Ok(Self::new(fd, Transport::UnixSocket, Role::Pong, endpoint));
            }
            match errno() {
                libc::EINTR | libc::EAGAIN | libc::ECONNABORTED => continue,
                _ => {
                    return Err(BenchError::io(
                        format!("accepting at {}", path.display()),
                        std::io::Error::last_os_error(),
                    ))
                }
            }
        }
    }

    /// A's side of `uds`: connects to [`uds_path`], retrying until `deadline` while B is not
    /// listening yet.
    pub(crate) fn uds_ping(endpoint: &str, started: Instant, deadline: Instant) -> Result<Self, BenchError> {
        let path = uds_path(endpoint);
        let (addr, len) = sockaddr_un(&path)?;
        loop {
            let fd = seqpacket()?;
            // SAFETY: valid socket and address.
            if unsafe { libc::connect(fd.as_raw_fd(), (&addr as *const libc::sockaddr_un).cast(), len) } == 0 {
                return Ok(Self::new(fd, Transport::UnixSocket, Role::Ping, endpoint));
            }
            match errno() {
                libc::ENOENT | libc::ECONNREFUSED | libc::EAGAIN | libc::EINTR if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                libc::ENOENT | libc::ECONNREFUSED | libc::EAGAIN | libc::EINTR => {
                    return Err(no_peer(Transport::UnixSocket, endpoint, "pong", started))
                }
                _ => {
                    return Err(BenchError::io(
                        format!("connecting to {}", path.display()),
                        std::io::Error::last_os_error(),
                    ))
                }
            }
        }
    }

    fn udp(endpoint: &str, role: Role) -> Result<Self, BenchError> {
        let (pong, ping) = udp_ports(endpoint);
        let (mine, peer) = if role == Role::Ping { (ping, pong) } else { (pong, ping) };
        let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, mine)).map_err(|e| {
            BenchError::io(format!("binding UDP 127.0.0.1:{mine} (endpoint '{endpoint}'; is another run using it?)"), e)
        })?;
        socket
            .connect((Ipv4Addr::LOCALHOST, peer))
            .map_err(|e| BenchError::io(format!("connecting UDP to 127.0.0.1:{peer}"), e))?;
        Ok(Self::new(OwnedFd::from(socket), Transport::Udp, role, endpoint))
    }

    /// A's side of `udp`: `127.0.0.1:P+1` connected to B's `127.0.0.1:P` ([`udp_ports`]).
    pub(crate) fn udp_ping(endpoint: &str) -> Result<Self, BenchError> {
        Self::udp(endpoint, Role::Ping)
    }

    /// B's side of `udp`: `127.0.0.1:P` connected to A's `127.0.0.1:P+1`.
    pub(crate) fn udp_pong(endpoint: &str) -> Result<Self, BenchError> {
        Self::udp(endpoint, Role::Pong)
    }

    fn eof_on_empty(&self) -> bool {
        self.transport == Transport::UnixSocket
    }
}

fn os_error(e: LinkError) -> std::io::Error {
    match e {
        LinkError::Os(errno) => std::io::Error::from_raw_os_error(errno),
        e => std::io::Error::other(e.to_string()),
    }
}

impl PingLink for SocketLink {
    #[inline]
    fn send(&mut self, s: &RobotSample) -> Result<(), LinkError> {
        send_pod(self.fd.as_raw_fd(), s)
    }

    #[inline]
    fn wait(&mut self, deadline_ns: u64) -> Result<bool, LinkError> {
        poll_until(self.fd.as_raw_fd(), deadline_ns)
    }

    #[inline]
    fn take(&mut self) -> Result<Option<RobotCommand>, LinkError> {
        recv_pod(self.fd.as_raw_fd(), self.eof_on_empty())
    }

    fn stop(&mut self) {
        if !self.stopped {
            self.stopped = true;
            let stop = RobotSample { robot: 1, flags: RobotSample::FLAG_STOP, ..Default::default() };
            let _ = send_pod(self.fd.as_raw_fd(), &stop);
        }
    }
}

impl PongLink for SocketLink {
    #[inline]
    fn wait(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        poll_for(self.fd.as_raw_fd(), timeout)
    }

    #[inline]
    fn take(&mut self) -> Result<Option<RobotSample>, LinkError> {
        recv_pod(self.fd.as_raw_fd(), self.eof_on_empty())
    }

    #[inline]
    fn send(&mut self, c: &RobotCommand) -> Result<(), LinkError> {
        send_pod(self.fd.as_raw_fd(), c)
    }
}

impl Drop for SocketLink {
    fn drop(&mut self) {
        if self.role == Role::Ping {
            PingLink::stop(self);
            if self.transport == Transport::UnixSocket {
                // B removed them after accepting; again in case it could not.
                remove_uds_files(&self.endpoint);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn udp_ports_are_below_the_ephemeral_range_and_differ() {
        let (b, a) = udp_ports("abc");
        assert_eq!(a, b + 1);
        assert!((20_000..32_000).contains(&b) && b % 2 == 0);
        assert_eq!(udp_ports("abc"), (b, a));
        assert_ne!(udp_ports("abd"), (b, a));
    }

    #[test]
    fn messages_cross_a_socket_pair_as_bytes() {
        let mut fds = [0; 2];
        // SAFETY: valid array of two descriptors.
        assert_eq!(unsafe { libc::socketpair(libc::AF_UNIX, libc::SOCK_SEQPACKET, 0, fds.as_mut_ptr()) }, 0);
        // SAFETY: fresh descriptors this test owns.
        let (a, b) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
        let s = RobotSample { tick: 7, t_s: 0.5, position: [1.0, 2.0, 3.0], robot: 1, flags: 2, ..Default::default() };
        assert_eq!(recv_pod::<RobotSample>(b.as_raw_fd(), true), Ok(None));
        send_pod(a.as_raw_fd(), &s).unwrap();
        assert_eq!(recv_pod::<RobotSample>(b.as_raw_fd(), true), Ok(Some(s)));
        // A command is not a sample.
        send_pod(a.as_raw_fd(), &RobotCommand::default()).unwrap();
        assert_eq!(recv_pod::<RobotSample>(b.as_raw_fd(), true), Err(LinkError::Malformed(size_of::<RobotCommand>())));
        drop(a);
        assert!(poll_until(b.as_raw_fd(), cotransport_runtime::monotonic_ns() + 1_000_000_000).unwrap());
        assert_eq!(recv_pod::<RobotSample>(b.as_raw_fd(), true), Err(LinkError::Closed));
    }
}
