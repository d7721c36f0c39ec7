//! A run's domain: one unique id that every iceoryx2 service name and the iceoryx2 config
//! (file prefix and root path) carry, so parallel runs and parallel tests never meet, and so
//! everything a run leaves in `/dev/shm` and under its root can be found and removed.
//!
//! Every user has a domains' root of their own ([`DomainsRoot`]): `$XDG_RUNTIME_DIR/cotransport`
//! where that directory is the user's and short enough, else `/tmp/cotransport-<uid>`; mode
//! 0700 and checked to belong to the user, so one user's runs neither see nor block another's.
//! The recorder's staging directories are per user too (`/dev/shm/cotransport-stage-<uid>/`).
//! Shared-memory objects in `/dev/shm` are listed and removed only when they are the user's.

use std::ffi::OsStr;
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use thiserror::Error;

/// Directory of POSIX shared memory objects.
pub const SHM_DIR: &str = "/dev/shm";
/// Longest path of a Unix socket: `sun_path` holds 108 bytes with the terminating NUL.
pub const SOCKET_PATH_MAX: usize = 107;
/// The iceoryx2 file prefix of every domain's files starts with this (then the id and `_`).
pub const FILE_PREFIX: &str = "ct-";
/// What an event listener's socket path, `<root>/<id>/ct-<id>_<listener id>.event`, adds to
/// the root and the id (twice): two slashes, `ct-` and `_`, a listener id of up to 39 digits
/// (a `u128`) and `.event`.
const SOCKET_OVERHEAD: usize = 2 + FILE_PREFIX.len() + 1 + 39 + 6;
/// Longest domains' root [bytes]: `$XDG_RUNTIME_DIR/cotransport` for the largest uid's
/// `/run/user/4294967295` (the fallback, `/tmp/cotransport-4294967295`, is 27); a longer one is
/// not used.
pub const MAX_ROOT_LEN: usize = 32;
/// Longest domain id: what the 107-byte socket path leaves for the id (twice) under the
/// longest root.
pub const MAX_ID_LEN: usize = (SOCKET_PATH_MAX - SOCKET_OVERHEAD - MAX_ROOT_LEN) / 2;

/// A domain that cannot be used, or a directory of the user's domains that cannot be.
#[derive(Debug, Error)]
pub enum DomainError {
    /// Empty, too long, or with characters other than `a-z`, `0-9` and `-`.
    #[error("domain '{0}' is not valid: use 1 to {MAX_ID_LEN} characters a-z, 0-9 and '-'")]
    BadName(String),
    /// An operating-system call on a path failed.
    #[error("{op} {}: {source}", path.display())]
    Io {
        /// What was being done (`creating`, `reading`, …).
        op: &'static str,
        /// On what.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// A directory that must be the user's belongs to someone else (another user created it
    /// first, in a directory every user may write to).
    #[error(
        "{} belongs to uid {owner}, not to you (uid {uid}): cotransport keeps each user's domains apart; remove it (as its owner or root){hint}",
        path.display()
    )]
    NotOwned {
        /// The directory.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// This process's effective uid.
        uid: u32,
        /// Another way out, where there is one (`, or …`).
        hint: &'static str,
    },
    /// Something other than a directory (a file, a symbolic link) is where a directory must be.
    #[error("{} is not a directory (a symbolic link or a file is there): remove it", .0.display())]
    NotADirectory(PathBuf),
    /// The domain's root directory exists already: another run holds the domain, or a dead
    /// one left it.
    #[error("domain {id} already exists ({})", path.display())]
    Taken {
        /// The domain id.
        id: String,
        /// Its root directory.
        path: PathBuf,
    },
}

impl DomainError {
    /// `op` on `path` failed: the error maker for `map_err`.
    pub fn io(op: &'static str, path: &Path) -> impl FnOnce(io::Error) -> Self {
        let path = path.to_path_buf();
        move |source| Self::Io { op, path, source }
    }
}

/// This process's effective user id: whose domains it sees.
pub fn uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Where a user's domains live (their iceoryx2 roots and the launchers' descriptors), and why
/// there.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DomainsRoot {
    /// The directory.
    pub path: PathBuf,
    /// Why it is not `$XDG_RUNTIME_DIR/cotransport` although `XDG_RUNTIME_DIR` is set.
    pub note: Option<String>,
}

impl DomainsRoot {
    /// The root of user `uid` whose `XDG_RUNTIME_DIR` is `xdg`: `<xdg>/cotransport` when `xdg`
    /// is an absolute directory of that user's that leaves the root at most [`MAX_ROOT_LEN`]
    /// bytes long, else `/tmp/cotransport-<uid>`.
    pub fn resolve(uid: u32, xdg: Option<&OsStr>) -> Self {
        let fallback = PathBuf::from(format!("/tmp/cotransport-{uid}"));
        let Some(xdg) = xdg.filter(|x| !x.is_empty()).map(Path::new) else {
            return Self { path: fallback, note: None };
        };
        let candidate = xdg.join("cotransport");
        let why = if xdg.is_absolute() {
            match std::fs::metadata(xdg) {
                Err(e) => Some(format!("cannot be used ({e})")),
                Ok(m) if !m.is_dir() => Some("is not a directory".to_string()),
                Ok(m) if m.uid() != uid => Some(format!("belongs to uid {}, not to uid {uid}", m.uid())),
                Ok(_) if candidate.as_os_str().len() > MAX_ROOT_LEN => Some(format!(
                    "is too long: {} would be {} bytes, and iceoryx2's {SOCKET_PATH_MAX}-byte socket paths leave {MAX_ROOT_LEN} for the root with ids of up to {MAX_ID_LEN} characters",
                    candidate.display(),
                    candidate.as_os_str().len()
                )),
                Ok(_) => None,
            }
        } else {
            Some("is not an absolute path".to_string())
        };
        match why {
            None => Self { path: candidate, note: None },
            Some(why) => Self {
                note: Some(format!("XDG_RUNTIME_DIR ({}) {why}: using {}", xdg.display(), fallback.display())),
                path: fallback,
            },
        }
    }

    /// This process's root (from its effective uid and `XDG_RUNTIME_DIR`), found once.
    pub fn current() -> &'static Self {
        static ROOT: OnceLock<DomainsRoot> = OnceLock::new();
        ROOT.get_or_init(|| Self::resolve(uid(), std::env::var_os("XDG_RUNTIME_DIR").as_deref()))
    }

    /// Creates the root (mode 0700) if it is missing and checks that it is the user's own
    /// and private; returns its path.
    pub fn ensure(&self) -> Result<&Path, DomainError> {
        private_dir(&self.path).map_err(|e| match e {
            DomainError::NotOwned { path, owner, uid, .. } => {
                DomainError::NotOwned { path, owner, uid, hint: ", or set XDG_RUNTIME_DIR to a directory of yours" }
            }
            e => e,
        })?;
        Ok(&self.path)
    }
}

/// Creates `path` (mode 0700, its parent must exist) if it is missing, and checks that it is
/// a directory of this user's that no one else may enter (making it so if it is ours).
pub fn private_dir(path: &Path) -> Result<(), DomainError> {
    match std::fs::DirBuilder::new().mode(0o700).create(path) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(DomainError::io("creating", path)(e)),
    }
    let m = std::fs::symlink_metadata(path).map_err(DomainError::io("inspecting", path))?;
    if !m.is_dir() {
        return Err(DomainError::NotADirectory(path.to_path_buf()));
    }
    if m.uid() != uid() {
        return Err(DomainError::NotOwned { path: path.to_path_buf(), owner: m.uid(), uid: uid(), hint: "" });
    }
    if m.mode() & 0o077 != 0 {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o700))
            .map_err(DomainError::io("making private", path))?;
    }
    Ok(())
}

/// Where this user's recorders stage their large files: `/dev/shm/cotransport-stage-<uid>`.
pub fn stage_root() -> PathBuf {
    Path::new(SHM_DIR).join(format!("cotransport-stage-{}", uid()))
}

/// Removes the user's [`stage_root`] if no run stages in it any more (nothing is left of this
/// user in `/dev/shm` after the last run); a root still in use is left alone.
pub fn remove_stage_root_if_empty() {
    // `remove_dir` only removes an empty directory: another run's staging keeps it.
    let _ = std::fs::remove_dir(stage_root());
}

/// A file in `/dev/shm` whose name starts with `prefix`, and its owner.
fn shm_objects(prefix: &str) -> Vec<(PathBuf, u32)> {
    std::fs::read_dir(SHM_DIR)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter_map(|e| Some((e.path(), e.metadata().ok()?.uid())))
        .collect()
}

/// The domain of every iceoryx2 shared-memory object of this user's in `/dev/shm` (the name
/// `ct-<id>_…` carries it; an id has no `_`).
pub fn own_shm_domains() -> Vec<Domain> {
    let me = uid();
    let mut ids: Vec<Domain> = shm_objects(FILE_PREFIX)
        .into_iter()
        .filter(|(_, owner)| *owner == me)
        .filter_map(|(p, _)| {
            let name = p.file_name()?.to_str()?.strip_prefix(FILE_PREFIX)?.to_string();
            Domain::named(name.split('_').next()?).ok()
        })
        .collect();
    ids.sort_by(|a, b| a.id.cmp(&b.id));
    ids.dedup();
    ids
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

    /// The iceoryx2 file prefix: every shared-memory object of the domain starts with it,
    /// `ct-<id>_`. An id has no `_`, so no domain's prefix starts another's.
    pub fn prefix(&self) -> String {
        format!("{FILE_PREFIX}{}_", self.id)
    }

    /// The domain's root directory (iceoryx2 root path and the launcher's descriptor), under
    /// this user's [`DomainsRoot`].
    pub fn root(&self) -> PathBuf {
        DomainsRoot::current().path.join(&self.id)
    }

    /// Claims the domain: creates its root directory (mode 0700, in the user's checked
    /// domains' root). Exactly one of several launchers that try at once succeeds; the others
    /// get [`DomainError::Taken`].
    pub fn create_root(&self) -> Result<PathBuf, DomainError> {
        let root = DomainsRoot::current().ensure()?.join(&self.id);
        match std::fs::DirBuilder::new().mode(0o700).create(&root) {
            Ok(()) => Ok(root),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                Err(DomainError::Taken { id: self.id.clone(), path: root })
            }
            Err(e) => Err(DomainError::io("creating", &root)(e)),
        }
    }

    /// Where a recorder of this domain stages its large files (under [`stage_root`]).
    pub fn stage_dir(&self) -> PathBuf {
        stage_root().join(&self.id)
    }

    /// Creates the domain's staging directory and the user's [`stage_root`] above it, both
    /// private. The root is removed again by the last run that leaves it empty
    /// ([`remove_stage_root_if_empty`]); should that happen between the two steps, the root is
    /// made again.
    pub fn create_stage_dir(&self) -> Result<PathBuf, DomainError> {
        let dir = self.stage_dir();
        for _ in 0..3 {
            private_dir(&stage_root())?;
            match private_dir(&dir) {
                Err(_) if !stage_root().exists() => continue,
                r => return r.map(|()| dir),
            }
        }
        private_dir(&dir).map(|()| dir)
    }

    /// The iceoryx2 configuration of the domain: its own prefix and root, nothing read from
    /// the machine's `iceoryx2.toml`. The user's domains' root is created (private) first if
    /// it is missing, so that iceoryx2 does not create it open to everyone; a root that cannot
    /// be used makes iceoryx2's own calls fail (the CLI checks it with
    /// [`DomainsRoot::ensure`] before, to say why).
    pub fn config(&self) -> Config {
        let _ = DomainsRoot::current().ensure();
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

    /// Everything of this domain that exists on the machine and is this user's: its
    /// shared-memory objects and, if present, its root directory.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let me = uid();
        let mut out: Vec<PathBuf> =
            shm_objects(&self.prefix()).into_iter().filter(|(_, owner)| *owner == me).map(|(p, _)| p).collect();
        if self.root().exists() {
            out.push(self.root());
        }
        out
    }

    /// Another user's shared-memory objects under this domain's name (`/dev/shm` is one
    /// namespace for every user): the first one found and its owner. A domain another user
    /// holds cannot be used.
    pub fn foreign_object(&self) -> Option<(PathBuf, u32)> {
        let me = uid();
        shm_objects(&self.prefix()).into_iter().find(|(_, owner)| *owner != me)
    }

    /// Removes every file of the domain (shared memory and root) that is this user's. Only
    /// call it when no process of the domain is alive. Returns what was removed.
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
        assert_eq!(d.prefix(), "ct-test-1_");
        assert!(!Domain::named("test-12").unwrap().prefix().starts_with(&d.prefix()));
        assert_eq!(d.root(), DomainsRoot::current().path.join("test-1"));
        assert_eq!(d.stage_dir(), Path::new(&format!("/dev/shm/cotransport-stage-{}/test-1", uid())));
        assert_eq!(d.service("robot/2/state").as_str(), "cotransport/test-1/robot/2/state");
        assert!(Domain::named("Bad_Name").is_err());
        assert!(Domain::named("").is_err());
        assert!(Domain::named("abcdefghijklm").is_err(), "13 characters");
        assert_ne!(Domain::unique(), Domain::unique());
        assert!(Domain::unique().id().len() <= MAX_ID_LEN);
    }

    /// The longest event socket path under the longest root allowed fits iceoryx2's limit.
    #[test]
    fn the_longest_socket_path_fits() {
        assert_eq!(MAX_ID_LEN, 12);
        assert!(format!("/run/user/{}/cotransport", u32::MAX).len() <= MAX_ROOT_LEN);
        let id = "a".repeat(MAX_ID_LEN);
        let d = Domain::named(&id).unwrap();
        let root = DomainsRoot::resolve(u32::MAX, None).path;
        assert!(root.as_os_str().len() <= MAX_ROOT_LEN, "{}", root.display());
        let root = format!("{}{}", root.display(), "x".repeat(MAX_ROOT_LEN - root.as_os_str().len()));
        let socket = format!("{root}/{id}/{}{}.event", d.prefix(), u128::MAX);
        assert_eq!(socket.len(), SOCKET_PATH_MAX, "{socket}");
    }

    /// A fresh directory under the system's temporary directory, removed on drop.
    struct Scratch(PathBuf);
    impl Scratch {
        fn new(tag: &str) -> Self {
            let p = std::env::temp_dir().join(format!("ct-domain-{tag}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir(&p).unwrap();
            Self(p)
        }
    }
    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn the_root_is_the_users_runtime_directory_or_a_per_uid_one() {
        let me = uid();
        assert_eq!(DomainsRoot::resolve(me, None).path, PathBuf::from(format!("/tmp/cotransport-{me}")));
        assert_eq!(DomainsRoot::resolve(me, Some(OsStr::new(""))).note, None);
        // A short runtime directory of the user's: used.
        let s = Scratch::new("x");
        let short = Path::new("/tmp").join(format!("ctx{}", me % 1000));
        let _ = std::fs::remove_dir_all(&short);
        std::fs::create_dir(&short).unwrap();
        let r = DomainsRoot::resolve(me, Some(short.as_os_str()));
        std::fs::remove_dir(&short).unwrap();
        assert_eq!((r.path, r.note), (short.join("cotransport"), None));
        // Someone else's (another uid), relative, missing or too long: the fallback, with why.
        for (xdg, why) in [
            (s.0.clone(), "belongs to uid"),
            (PathBuf::from("run/user"), "not an absolute path"),
            (s.0.join("missing"), "cannot be used"),
        ] {
            let other = if why == "belongs to uid" { me.wrapping_add(1) } else { me };
            let r = DomainsRoot::resolve(other, Some(xdg.as_os_str()));
            assert_eq!(r.path, PathBuf::from(format!("/tmp/cotransport-{other}")));
            assert!(r.note.as_deref().is_some_and(|n| n.contains(why)), "{:?}", r.note);
        }
        let long = s.0.join("a-runtime-directory-too-long");
        std::fs::create_dir(&long).unwrap();
        let r = DomainsRoot::resolve(me, Some(long.as_os_str()));
        assert!(r.note.as_deref().is_some_and(|n| n.contains("too long")), "{:?}", r.note);
    }

    #[test]
    fn a_private_directory_is_made_private_and_must_be_ours() {
        let s = Scratch::new("p");
        let d = s.0.join("root");
        private_dir(&d).unwrap();
        assert_eq!(std::fs::metadata(&d).unwrap().mode() & 0o777, 0o700);
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
        private_dir(&d).unwrap();
        assert_eq!(std::fs::metadata(&d).unwrap().mode() & 0o777, 0o700, "an open one of ours is closed");
        let link = s.0.join("link");
        std::os::unix::fs::symlink(&d, &link).unwrap();
        assert!(matches!(private_dir(&link), Err(DomainError::NotADirectory(_))));
        let e = private_dir(&s.0.join("no/such")).unwrap_err();
        assert!(e.to_string().starts_with(&format!("creating {}", s.0.join("no/such").display())), "{e}");
        if uid() == 0 {
            // SAFETY: chown of a directory this test created.
            let c = std::ffi::CString::new(d.as_os_str().as_encoded_bytes()).unwrap();
            assert_eq!(unsafe { libc::chown(c.as_ptr(), 65534, 65534) }, 0);
            let e = private_dir(&d).unwrap_err();
            assert!(matches!(e, DomainError::NotOwned { owner: 65534, .. }), "{e}");
            assert!(e.to_string().contains("belongs to uid 65534"), "{e}");
        }
    }
}
