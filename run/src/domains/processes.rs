//! This user's processes that belong to a domain, read from `/proc`.

use super::*;

/// A live (not zombie) process of this user's: its pid and arguments.
pub(super) struct OwnProcess {
    pub(super) pid: u32,
    pub(super) args: Vec<String>,
    pub(super) stopped: bool,
}

/// Every live process of this user's but this one.
pub(super) fn own_processes() -> Vec<OwnProcess> {
    let me = domain::uid();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_string_lossy().parse().ok()?;
            if pid == std::process::id() || e.metadata().ok()?.uid() != me {
                return None;
            }
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            let state = stat.rsplit_once(") ")?.1.chars().next()?;
            let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
            let args = cmd.split(|&b| b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
            (state != 'Z').then_some(OwnProcess { pid, args, stopped: state == 'T' || state == 't' })
        })
        .collect()
}

/// Whether `args` name domain `id` (`--domain ID` or `--domain=ID`, exactly).
pub(super) fn names_domain(args: &[String], id: &str) -> bool {
    args.windows(2).any(|w| w[0] == "--domain" && w[1] == id)
        || args.iter().any(|a| a.strip_prefix("--domain=") == Some(id))
}

/// Pids of this user's live processes of a domain (its id is on their command line).
pub fn domain_processes(d: &Domain) -> Vec<u32> {
    own_processes().into_iter().filter(|p| names_domain(&p.args, d.id())).map(|p| p.pid).collect()
}

/// Whether any process of this user's in the domain is alive.
pub fn domain_alive(d: &Domain) -> bool {
    !domain_processes(d).is_empty()
}

/// When a live process of this user's started (Unix time, to the second).
pub(super) fn process_started_unix_s(pid: u32) -> Option<f64> {
    let dir = PathBuf::from(format!("/proc/{pid}"));
    if std::fs::metadata(&dir).ok()?.uid() != domain::uid() {
        return None;
    }
    let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
    let fields: Vec<&str> = stat.rsplit_once(") ")?.1.split_whitespace().collect();
    // After the command: state is field 3 of proc(5), starttime field 22.
    if fields.first() == Some(&"Z") {
        return None;
    }
    let ticks: f64 = fields.get(19)?.parse().ok()?;
    let boot: f64 = std::fs::read_to_string("/proc/stat")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("btime ")?.trim().parse().ok())?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some(boot + ticks / hz)
}
