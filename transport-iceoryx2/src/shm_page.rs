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
    /// and maps it. `/dev/shm` is open to every user and its names are predictable: a symbolic
    /// link there is never followed, and a file that is not this user's own regular file is
    /// refused before it is written.
    pub(crate) fn create(path: &Path, len: usize, zeroed: bool) -> io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(path)
            .map_err(|e| io::Error::new(e.kind(), format!("creating {}: {e}", path.display())))?;
        owned_regular(&file, path)?;
        if zeroed {
            file.set_len(0).map_err(|e| io::Error::new(e.kind(), format!("emptying {}: {e}", path.display())))?;
        }
        file.set_len(len as u64).map_err(|e| io::Error::new(e.kind(), format!("sizing {}: {e}", path.display())))?;
        Self::map(file, len)
    }

    /// Maps an existing page of at least `len` bytes (`None` while it is not there).
    pub(crate) fn open(path: &Path, len: usize) -> Option<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let file = OpenOptions::new().read(true).write(true).custom_flags(libc::O_NOFOLLOW).open(path).ok()?;
        owned_regular(&file, path).ok()?;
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

/// Checks that `file` (opened at `path`) is a regular file of this user's with one name: not
/// another user's file planted under a domain's name, nor a second name of some other file.
fn owned_regular(file: &File, path: &Path) -> io::Result<()> {
    use std::os::unix::fs::MetadataExt;
    let m = file.metadata()?;
    let me = crate::domain::uid();
    if !m.file_type().is_file() || m.uid() != me || m.nlink() != 1 {
        return Err(io::Error::new(
            io::ErrorKind::PermissionDenied,
            format!(
                "{} is not a file of yours (owner uid {}, you are uid {me}, {} name(s)): another user may have made it first; remove it (as its owner or root) or pick another --domain",
                path.display(),
                m.uid(),
                m.nlink()
            ),
        ));
    }
    Ok(())
}

impl Drop for SharedPage {
    fn drop(&mut self) {
        // SAFETY: unmaps what `map` mapped.
        unsafe { libc::munmap(self.ptr.cast(), self.len) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_symbolic_link_or_a_second_name_is_refused_and_its_target_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("precious");
        std::fs::write(&target, b"keep me").unwrap();
        let link = dir.path().join("page-link");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = SharedPage::create(&link, 4096, true).err().expect("a symbolic link is refused");
        assert!(e.to_string().contains(&link.display().to_string()), "{e}");
        assert!(SharedPage::open(&link, 8).is_none());
        let hard = dir.path().join("page-hard");
        std::fs::hard_link(&target, &hard).unwrap();
        let e = SharedPage::create(&hard, 4096, true).err().expect("a second name is refused");
        assert!(e.to_string().contains("not a file of yours"), "{e}");
        assert!(SharedPage::open(&hard, 8).is_none());
        assert_eq!(std::fs::read(&target).unwrap(), b"keep me");
        // A page of one's own is created, sized and opened.
        let own = dir.path().join("page");
        let p = SharedPage::create(&own, 4096, true).unwrap();
        assert!(SharedPage::open(&own, 4096).is_some());
        drop(p);
        assert_eq!(std::fs::metadata(&own).unwrap().len(), 4096);
    }
}
