//! The Zenoh links' certificates of a run (docs/ZENOH.md, "Nobody gets in"). A run with robots
//! over Zenoh and no `--certs` gets short-lived ones (the run's length and two days), made by
//! the launcher in the domain's private (0700) directory, valid for the endpoints' hosts; they
//! go with the domain's files when the run ends. With `--certs`, every role the run starts is
//! checked before anything starts, to be valid until the run ends. `--insecure` needs none.

use cotransport_certs::{MakeOptions, Role};
use cotransport_runtime::{net, Domain};
use cotransport_scenario::ConfigError;

use crate::config::RunConfig;

/// How long a run's own certificates are valid beyond the run's length [days].
const RUN_CERT_MARGIN_DAYS: u32 = 2;

/// Makes (without `--certs`) and checks the certificates of every role `cfg` starts: the
/// plant's and each Zenoh robot's. Nothing to do without Zenoh robots or with `--insecure`.
pub fn prepare(cfg: &RunConfig, domain: &Domain) -> Result<(), ConfigError> {
    let p = &cfg.placement;
    if p.zenoh_robots.is_empty() || p.insecure {
        return Ok(());
    }
    if p.certs.is_none() {
        let mut hosts: Vec<String> = p.listen_endpoints(domain).iter().filter_map(|e| net::endpoint_host(e)).collect();
        hosts.extend(
            cfg.robots()
                .filter(|r| p.over_zenoh(*r))
                .filter_map(|r| net::endpoint_host(&p.connect_endpoint(domain, r))),
        );
        hosts.sort();
        hosts.dedup();
        let dir = p.certs_dir(domain);
        // At most a century: a longer run's certificates end with the century (refused at start).
        let days = (cfg.scenario.duration_s / 86_400.0).ceil().min(36_500.0) as u32 + RUN_CERT_MARGIN_DAYS;
        let opts = MakeOptions::valid_for_days(cfg.scenario.robots.len(), hosts, days);
        cotransport_certs::make(&dir, &opts)
            .map_err(|e| ConfigError::value("the run's certificates", e.to_string()))?;
    }
    for role in std::iter::once(Role::Plant).chain(p.zenoh_robots.iter().map(|r| Role::Robot(r.number()))) {
        p.link_security(role, domain, cfg.scenario.duration_s)?;
    }
    Ok(())
}
