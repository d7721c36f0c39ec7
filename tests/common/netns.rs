//! Network namespaces as hosts of one machine (tests/zenoh.rs, tests/zenoh_tls.rs): one per
//! robot, joined to this one by a veth pair with link-local addresses; removed on drop.

use std::process::Command;

use cotransport_runtime::Domain;

/// A short tag of `d` for namespace and interface names (at most 15 characters in all).
pub fn short(d: &Domain) -> String {
    let id = d.id();
    format!("{}{}", &id[..2], &id[id.len() - 3..])
}

pub fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr).trim()))
    }
}

/// One network namespace per robot, `ct<tag><robot>`, joined to this one by a veth pair:
/// `ct<tag>h<robot>` here with 169.254.<10·block + robot>.1/24, `ct<tag>n<robot>` in the
/// namespace with .2. No route beyond the pair exists in the namespace. Removed on drop (the
/// veth pair goes with its namespace).
pub struct Hosts {
    tag: String,
    block: u8,
    made: Vec<String>,
}

/// Where each namespace's owner (the test process that made it) is written: a namespace whose
/// owner is gone was left by a killed test run (its drop never ran) and is removed by the next
/// [`Hosts::make`], since its addresses would take the new pairs' routes.
pub fn owners_dir() -> std::path::PathBuf {
    std::env::temp_dir().join("cotransport-test-netns")
}

/// Removes the namespaces of this file's pattern (`ct…`) whose owner process is dead, or that
/// have no owner written (made before owners were): a killed test run's leftovers.
fn reap_leftovers() {
    let o = Command::new("ip").args(["netns", "list"]).output();
    let Ok(o) = o else { return };
    for ns in String::from_utf8_lossy(&o.stdout).lines().filter_map(|l| l.split_whitespace().next()) {
        if !ns.starts_with("ct") || ns.len() != 8 {
            continue;
        }
        let owner = owners_dir().join(ns);
        let alive = std::fs::read_to_string(&owner)
            .ok()
            .and_then(|p| p.trim().parse::<i32>().ok())
            .is_some_and(|pid| unsafe { libc::kill(pid, 0) } == 0);
        if !alive {
            eprintln!("removing network namespace {ns}, left by a test run that was killed");
            // Its pair's host side first: deleting a link takes its address at once, while the
            // namespace's own end goes later, when the kernel frees the namespace.
            let (tag, r) = ns[2..].split_at(ns.len() - 3);
            let _ = ip(&["link", "del", &format!("ct{tag}h{r}")]);
            let _ = ip(&["netns", "del", ns]);
            let _ = std::fs::remove_file(owner);
        }
    }
}

/// The interface of this namespace that already has `addr`, if one has.
fn holder_of(addr: &str) -> Option<String> {
    let o = Command::new("ip").args(["-br", "-4", "addr"]).output().ok()?;
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .find(|l| l.split_whitespace().skip(2).any(|a| a.split('/').next() == Some(addr)))
        .and_then(|l| l.split_whitespace().next().map(String::from))
}

impl Hosts {
    /// Makes the namespaces, having removed a killed run's leftovers; an address already in
    /// use here (another live test's pairs) fails the test (panics) rather than adding a second
    /// route that would send the new pair's packets to the old one.
    pub fn make(tag: &str, block: u8, robots: usize) -> Result<Self, String> {
        reap_leftovers();
        let mut h = Hosts { tag: tag.into(), block, made: Vec::new() };
        for r in 1..=robots {
            // Not a reason to run over loopback instead ([`hosts`]): the test fails.
            if let Some(i) = holder_of(&h.host_ip(r)) {
                panic!("{} is already on interface {i}: another test's hosts are up", h.host_ip(r));
            }
        }
        std::fs::create_dir_all(owners_dir()).map_err(|e| format!("{}: {e}", owners_dir().display()))?;
        for r in 1..=robots {
            let ns = h.ns(r);
            std::fs::write(owners_dir().join(&ns), std::process::id().to_string())
                .map_err(|e| format!("{}: {e}", owners_dir().display()))?;
            ip(&["netns", "add", &ns])?;
            h.made.push(ns.clone());
            let (host, inner) = (h.host_if(r), format!("ct{tag}n{r}"));
            ip(&["link", "add", &host, "type", "veth", "peer", "name", &inner])?;
            ip(&["link", "set", &inner, "netns", &ns])?;
            ip(&["addr", "add", &format!("{}/24", h.host_ip(r)), "dev", &host])?;
            ip(&["link", "set", &host, "up"])?;
            ip(&["netns", "exec", &ns, "ip", "addr", "add", &format!("{}/24", h.inner_ip(r)), "dev", &inner])?;
            ip(&["netns", "exec", &ns, "ip", "link", "set", &inner, "up"])?;
            ip(&["netns", "exec", &ns, "ip", "link", "set", "lo", "up"])?;
        }
        Ok(h)
    }

    pub fn ns(&self, r: usize) -> String {
        format!("ct{}{r}", self.tag)
    }

    pub fn host_if(&self, r: usize) -> String {
        format!("ct{}h{r}", self.tag)
    }

    pub fn host_ip(&self, r: usize) -> String {
        format!("169.254.{}{r}.1", self.block)
    }

    pub fn inner_ip(&self, r: usize) -> String {
        format!("169.254.{}{r}.2", self.block)
    }

    /// `run` flags: the plant listens on every host-side address, robot r's controller runs in
    /// namespace r and connects to its own pair's host side.
    pub fn run_args(&self, robots: usize, port: u16) -> Vec<String> {
        let listen: Vec<String> = (1..=robots).map(|r| format!("tls/{}:{port}", self.host_ip(r))).collect();
        vec![
            "--transport".into(),
            "zenoh".into(),
            "--listen".into(),
            listen.join(","),
            "--connect".into(),
            format!("tls/169.254.{}{{robot}}.1:{port}", self.block),
            "--controller-wrapper".into(),
            format!("ip netns exec ct{}{{robot}}", self.tag),
        ]
    }

    /// The peers of every TCP connection in robot r's namespace.
    pub fn peers(&self, r: usize) -> Vec<String> {
        let o = Command::new("ip").args(["netns", "exec", &self.ns(r), "ss", "-Htn"]).output().unwrap();
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| l.split_whitespace().nth(4).map(|p| p.rsplit_once(':').map_or(p, |(a, _)| a).to_string()))
            .collect()
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.made {
            let _ = ip(&["netns", "del", ns]);
            let _ = std::fs::remove_file(owners_dir().join(ns));
        }
    }
}

/// Network namespaces, or `None` (said on stderr) where they are not permitted.
pub fn hosts(tag: &str, block: u8, robots: usize) -> Option<Hosts> {
    match Hosts::make(tag, block, robots) {
        Ok(h) => Some(h),
        Err(e) => {
            eprintln!("network namespaces are not permitted here ({e}): a test that can runs the same over loopback, one that cannot says it is skipped");
            None
        }
    }
}

pub fn namespaces_left(tag: &str) -> Vec<String> {
    let o = Command::new("ip").args(["netns", "list"]).output().unwrap();
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| n.starts_with(&format!("ct{tag}")))
        .map(String::from)
        .collect()
}
