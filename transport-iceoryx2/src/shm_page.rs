//! A page of shared memory in `/dev/shm` that the processes of a domain map: the plant's
//! status page ([`crate::status`]) and wake page ([`crate::wake`]). Its name carries the
//! domain's prefix, so the domain's cleanup removes it with the rest. Accessed through atomics
//! only.

use std::fs::{File, OpenOptions};
use std::io;
use std::path::Path;

/// A shared mapping of `len` bytes of a file.
pub(crate) struct SharedPage {
    ptr: *mut u8,
    len: usize,
    _file: File,
}

// SAFETY: the mapping is only accessed through atomics.
unsafe impl Send for SharedPage {}
// SAFETY: as above.
unsafe impl Sync for SharedPage {}

impl SharedPage {
    /// Creates the file at `path` (mode 0600; emptied first when `zeroed`), sizes it to `len`
    /// and maps it.
    pub(crate) fn create(path: &Path, len: usize, zeroed: bool) -> io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let file = OpenOptions::new().read(true).write(true).create(true).truncate(zeroed).mode(0o600).open(path)?;
        file.set_len(len as u64).map_err(|e| io::Error::new(e.kind(), format!("sizing {}: {e}", path.display())))?;
        Self::map(file, len)
    }

    /// Maps an existing page of at least `len` bytes (`None` while it is not there).
    pub(crate) fn open(path: &Path, len: usize) -> Option<Self> {
        let file = OpenOptions::new().read(true).write(true).open(path).ok()?;
        if file.metadata().ok()?.len() < len as u64 {
            return None;
        }
        Self::map(file, len).ok()
    }

    fn map(file: File, len: usize) -> io::Result<Self> {
        use std::os::fd::AsRawFd;
        // SAFETY: maps `len` bytes of a file of at least that size, shared; checked below.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Self { ptr: p.cast(), len, _file: file })
    }

    /// The page as a `T` (of atomics) at its start.
    pub(crate) fn get<T>(&self) -> &T {
        assert!(std::mem::size_of::<T>() <= self.len && std::mem::align_of::<T>() <= 4096);
        // SAFETY: the mapping lives as long as self, is page-aligned and holds a T (checked
        // above); T is made of atomics, valid for any bit pattern incl. zeroes.
        unsafe { &*self.ptr.cast::<T>() }
    }
}

impl Drop for SharedPage {
    fn drop(&mut self) {
        // SAFETY: unmaps what `map` mapped.
        unsafe { libc::munmap(self.ptr.cast(), self.len) };
    }
}
