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

impl Hosts {
    pub fn make(tag: &str, block: u8, robots: usize) -> Result<Self, String> {
        let mut h = Hosts { tag: tag.into(), block, made: Vec::new() };
        for r in 1..=robots {
            let ns = h.ns(r);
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
