//! What a measurement ran on: kernel, preemption model, CPU, whether real time is granted,
//! which reference tools exist, and the cotransport revision.

use std::ffi::CStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

/// The kernel's preemption model as its build reports it (`uname -v`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Preemption {
    /// `PREEMPT_RT`: fully preemptible (real-time) kernel.
    #[serde(rename = "PREEMPT_RT")]
    Rt,
    /// `PREEMPT_DYNAMIC`: the model is chosen at boot (`preempt=`) or at run time; see
    /// [`Machine::preempt_dynamic_mode`].
    #[serde(rename = "PREEMPT_DYNAMIC")]
    Dynamic,
    /// `PREEMPT`: low-latency desktop (fully preemptible outside critical sections).
    #[serde(rename = "PREEMPT")]
    Full,
    /// No preemption flag: voluntary or none.
    #[serde(rename = "none")]
    None,
}

impl std::fmt::Display for Preemption {
    /// `PREEMPT_RT`, `PREEMPT_DYNAMIC`, `PREEMPT` or `none`, as `uname -v` spells them.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Rt => "PREEMPT_RT",
            Self::Dynamic => "PREEMPT_DYNAMIC",
            Self::Full => "PREEMPT",
            Self::None => "none",
        })
    }
}

impl Preemption {
    /// The model named in a `uname -v` string (`#1 SMP PREEMPT_DYNAMIC …`).
    pub fn from_uname_version(version: &str) -> Self {
        let words: Vec<&str> = version.split_whitespace().collect();
        if words.contains(&"PREEMPT_RT") || words.windows(2).any(|w| w == ["PREEMPT", "RT"]) {
            Self::Rt
        } else if words.contains(&"PREEMPT_DYNAMIC") {
            Self::Dynamic
        } else if words.contains(&"PREEMPT") {
            Self::Full
        } else {
            Self::None
        }
    }
}

/// A description of the machine.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Machine {
    /// Host name.
    pub hostname: String,
    /// Kernel release (`uname -r`).
    pub kernel_release: String,
    /// Kernel version string (`uname -v`).
    pub kernel_version: String,
    /// Architecture (`uname -m`).
    pub arch: String,
    /// CPU model (`/proc/cpuinfo`), `unknown` if not found.
    pub cpu_model: String,
    /// Cores online.
    pub cores: usize,
    /// Cores this process may run on (its affinity mask).
    pub cores_allowed: usize,
    /// Preemption model from `uname -v`.
    pub preemption: Preemption,
    /// The active mode of a `PREEMPT_DYNAMIC` kernel (`none`, `voluntary`, `full`, `lazy`):
    /// the parenthesized entry of `/sys/kernel/debug/sched/preempt`, when readable (root,
    /// debugfs mounted, no lockdown).
    pub preempt_dynamic_mode: Option<String>,
    /// Whether SCHED_FIFO can be granted to this process (tried on a short-lived thread).
    pub sched_fifo: bool,
    /// Path of `cyclictest` on `PATH`.
    pub cyclictest: Option<PathBuf>,
    /// Path of `stress-ng` on `PATH`.
    pub stress_ng: Option<PathBuf>,
    /// `git rev-parse HEAD` in the current directory, if that works.
    pub git_revision: Option<String>,
}

/// Describes the machine this process runs on.
pub fn describe() -> Machine {
    let (release, version, arch) = uname();
    let preempt_dynamic_mode =
        std::fs::read_to_string("/sys/kernel/debug/sched/preempt").ok().and_then(|s| dynamic_mode(&s));
    Machine {
        hostname: hostname(),
        preemption: Preemption::from_uname_version(&version),
        kernel_release: release,
        kernel_version: version,
        arch,
        cpu_model: std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| cpu_model(&s))
            .unwrap_or_else(|| "unknown".into()),
        // SAFETY: plain query.
        cores: usize::try_from(unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }).unwrap_or(1).max(1),
        cores_allowed: cotransport_runtime::rt::cores(),
        preempt_dynamic_mode,
        sched_fifo: fifo_grantable(),
        cyclictest: which("cyclictest"),
        stress_ng: which("stress-ng"),
        git_revision: git_revision(),
    }
}

/// The parenthesized (active) entry of `/sys/kernel/debug/sched/preempt`'s
/// `none voluntary (full) lazy`.
pub fn dynamic_mode(text: &str) -> Option<String> {
    let start = text.find('(')?;
    let end = start + text[start..].find(')')?;
    let mode = text[start + 1..end].trim();
    (!mode.is_empty()).then(|| mode.to_string())
}

/// The CPU model in `/proc/cpuinfo` text: `model name` (x86), else `Hardware`, `cpu model`,
/// `Processor` or `uarch` (other architectures).
pub fn cpu_model(cpuinfo: &str) -> Option<String> {
    for key in ["model name", "Hardware", "cpu model", "Processor", "uarch"] {
        for line in cpuinfo.lines() {
            if let Some((k, v)) = line.split_once(':') {
                if k.trim() == key && !v.trim().is_empty() {
                    return Some(v.trim().to_string());
                }
            }
        }
    }
    None
}

/// The first executable `name` on `PATH`.
pub fn which(name: &str) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p: &PathBuf| std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0))
}

fn field(f: &[libc::c_char]) -> String {
    // SAFETY: uname NUL-terminates every field within its array.
    unsafe { CStr::from_ptr(f.as_ptr()) }.to_string_lossy().into_owned()
}

/// `(release, version, machine)`.
fn uname() -> (String, String, String) {
    // SAFETY: utsname is plain data; uname fills it.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointer.
    if unsafe { libc::uname(&mut u) } != 0 {
        return Default::default();
    }
    (field(&u.release), field(&u.version), field(&u.machine))
}

fn hostname() -> String {
    let mut buf = [0 as libc::c_char; 256];
    // SAFETY: the buffer's length is passed; the last byte stays NUL.
    if unsafe { libc::gethostname(buf.as_mut_ptr(), buf.len() - 1) } != 0 {
        return String::new();
    }
    field(&buf)
}

/// Tries SCHED_FIFO 1 on a thread of its own, which then ends (the caller's scheduling is
/// untouched).
fn fifo_grantable() -> bool {
    std::thread::spawn(|| {
        let fifo = libc::sched_param { sched_priority: 1 };
        // SAFETY: the calling thread's own scheduling.
        let ok = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &fifo) } == 0;
        if ok {
            let other = libc::sched_param { sched_priority: 0 };
            // SAFETY: as above; back to normal scheduling before the thread ends.
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &other) };
        }
        ok
    })
    .join()
    .unwrap_or(false)
}

fn git_revision() -> Option<String> {
    git_revision_in(Path::new("."))
}

fn git_revision_in(dir: &Path) -> Option<String> {
    let out = Command::new("git").args(["rev-parse", "HEAD"]).current_dir(dir).output().ok()?;
    let rev = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (out.status.success() && !rev.is_empty()).then_some(rev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preemption_models_are_told_apart() {
        use Preemption::*;
        assert_eq!(Preemption::from_uname_version("#1 SMP PREEMPT_DYNAMIC @0"), Dynamic);
        assert_eq!(Preemption::from_uname_version("#1 SMP PREEMPT_RT Thu Jan 1"), Rt);
        assert_eq!(Preemption::from_uname_version("#1 SMP PREEMPT RT Thu Jan 1"), Rt);
        assert_eq!(Preemption::from_uname_version("#1 SMP PREEMPT Thu Jan 1"), Full);
        assert_eq!(Preemption::from_uname_version("#1 SMP Thu Jan 1"), None);
        for p in [Rt, Dynamic, Full, None] {
            assert_eq!(serde_json::to_string(&p).unwrap(), format!("\"{p}\""));
        }
        assert_eq!(dynamic_mode("none voluntary (full) lazy\n").as_deref(), Some("full"));
        assert_eq!(dynamic_mode("none voluntary full"), Option::None);
    }

    #[test]
    fn cpu_model_and_description() {
        assert_eq!(
            cpu_model("processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t: fpu\n").as_deref(),
            Some("AMD EPYC 7B13")
        );
        assert_eq!(cpu_model("processor : 0\n"), Option::None);
        let m = describe();
        assert!(!m.kernel_release.is_empty() && m.cores >= 1 && m.cores_allowed >= 1, "{m:?}");
        assert_eq!(m.preemption, Preemption::from_uname_version(&m.kernel_version));
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<Machine>(&json).unwrap(), m);
        assert!(git_revision_in(Path::new("/")).is_none() || Path::new("/.git").exists());
    }
}
