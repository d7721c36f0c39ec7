//! The floor over iceoryx2 events, in a test binary of its own: the floor forks its
//! controllers, and a fork is only sound from a process whose other threads hold nothing the
//! child needs (here no other test runs iceoryx2 meanwhile).

use cotransport_bench::floor::{self, Broadcast, FloorConfig};

#[test]
fn iceoryx2_broadcast_answers_every_tick_and_leaves_nothing() {
    let mut cfg = FloorConfig::new(Broadcast::Iceoryx2, 2);
    cfg.ticks = 150;
    cfg.warmup = 20;
    cfg.period_ns = 10_000_000;
    let r = floor::run(&cfg).unwrap();
    assert_eq!(r.replies_expected, 300);
    assert_eq!(r.misrouted, 0);
    assert_eq!(r.missing, 0, "{} replies missing", r.missing);
    assert_eq!(r.per_reply.count(), 300);
    assert_eq!(r.last_reply.count(), 150);
    assert!(floor::leftovers(std::process::id()).is_empty());
    // The run's domain is `Domain::unique()`'s: its id starts with this process's pid in hex.
    let mine = format!("{:x}-", std::process::id());
    let stale: Vec<_> =
        cotransport_runtime::domain::own_shm_domains().into_iter().filter(|d| d.id().starts_with(&mine)).collect();
    assert!(stale.is_empty(), "iceoryx2 shared memory left: {stale:?}");
    let roots: Vec<_> = std::fs::read_dir(&cotransport_runtime::domain::DomainsRoot::current().path)
        .map(|d| d.filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().starts_with(&mine)).collect())
        .unwrap_or_default();
    assert!(roots.is_empty(), "iceoryx2 domain roots left: {roots:?}");
}
