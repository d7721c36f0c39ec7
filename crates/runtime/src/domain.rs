//! A run's domain: one unique id that every iceoryx2 service name and the iceoryx2 config
//! (file prefix and root path) carry, so parallel runs and parallel tests never meet, and so
//! everything a run leaves in `/dev/shm` and under its root can be found and removed.

use std::io;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use thiserror::Error;

/// Where every domain keeps its iceoryx2 root (sockets, node and service files) and the
/// launcher's descriptor.
pub const DOMAINS_ROOT: &str = "/tmp/cotransport";
/// Directory of POSIX shared memory objects.
pub const SHM_DIR: &str = "/dev/shm";
/// Longest domain id. iceoryx2's event listener is a Unix socket at
/// `<root><prefix><port id>.event`, and a socket path has at most 107 bytes: with the root
/// `/tmp/cotransport/<id>/` and the prefix `iox2ct_<id>_`, 12 characters leave room.
pub const MAX_ID_LEN: usize = 12;

/// A domain name that cannot be used.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum DomainError {
    /// Empty, too long, or with characters other than `a-z`, `0-9` and `-`.
    #[error("domain '{0}' is not valid: use 1 to {MAX_ID_LEN} characters a-z, 0-9 and '-'")]
    BadName(String),
}

/// A run's domain.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Domain {
    id: String,
}

impl Domain {
    /// A fresh domain id (at most 11 characters) from the process id, the time and a counter:
    /// unique on this machine.
    pub fn unique() -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        let n = COUNTER.fetch_add(1, Ordering::Relaxed) as u64;
        // Mix the clock and the counter into 16 bits; the pid (at most 6 hex digits) keeps
        // processes apart.
        let mix = ((now.as_nanos() as u64 >> 10) ^ (n.wrapping_mul(0x9e37_79b9))) & 0xffff;
        Self { id: format!("{:x}-{mix:04x}", std::process::id()) }
    }

    /// The domain called `id` (as given to `--domain`).
    pub fn named(id: &str) -> Result<Self, DomainError> {
        let ok = !id.is_empty()
            && id.len() <= MAX_ID_LEN
            && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-');
        if ok {
            Ok(Self { id: id.to_string() })
        } else {
            Err(DomainError::BadName(id.to_string()))
        }
    }

    /// The id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The iceoryx2 file prefix: every shared-memory object of the domain starts with it.
    pub fn prefix(&self) -> String {
        format!("iox2ct_{}_", self.id.replace('-', "_"))
    }

    /// The domain's root directory (iceoryx2 root path and the launcher's descriptor).
    pub fn root(&self) -> PathBuf {
        Path::new(DOMAINS_ROOT).join(&self.id)
    }

    /// The iceoryx2 configuration of the domain: its own prefix and root, nothing read from
    /// the machine's `iceoryx2.toml`.
    pub fn config(&self) -> Config {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix().as_bytes()).expect("valid prefix");
        let root = format!("{}/", self.root().display());
        config.global.set_root_path(&iceoryx2::prelude::Path::new(root.as_bytes()).expect("valid root path"));
        config
    }

    /// A service name in this domain: `cotransport/<id>/<what>`.
    pub fn service(&self, what: &str) -> ServiceName {
        ServiceName::new(&format!("cotransport/{}/{what}", self.id)).expect("valid service name")
    }

    /// Everything of this domain that exists on the machine: its shared-memory objects and,
    /// if present, its root directory.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let prefix = self.prefix();
        let mut out: Vec<PathBuf> = std::fs::read_dir(SHM_DIR)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect();
        if self.root().exists() {
            out.push(self.root());
        }
        out
    }

    /// Removes every file of the domain (shared memory and root). Only call it when no process
    /// of the domain is alive. Returns what was removed.
    pub fn remove_files(&self) -> io::Result<Vec<PathBuf>> {
        let found = self.leftovers();
        for p in &found {
            let r = if p.is_dir() { std::fs::remove_dir_all(p) } else { std::fs::remove_file(p) };
            match r {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(io::Error::new(e.kind(), format!("removing {}: {e}", p.display()))),
            }
        }
        Ok(found)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_the_domain() {
        let d = Domain::named("test-1").unwrap();
        assert_eq!(d.prefix(), "iox2ct_test_1_");
        assert_eq!(d.root(), Path::new("/tmp/cotransport/test-1"));
        assert_eq!(d.service("robot/2/state").as_str(), "cotransport/test-1/robot/2/state");
        assert!(Domain::named("Bad_Name").is_err());
        assert!(Domain::named("").is_err());
        assert!(Domain::named("abcdefghijklm").is_err(), "13 characters");
        assert_ne!(Domain::unique(), Domain::unique());
        assert!(Domain::unique().id().len() <= MAX_ID_LEN);
    }
}
