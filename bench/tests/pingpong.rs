//! Ping-pong over every transport between two threads, and the result's JSON round trip.

use std::time::Duration;

use cotransport_bench::pingpong::{self, leftovers};
use cotransport_bench::{
    hist, ping, ping_with, pong, pong_with, PingConfig, PingResult, PongConfig, PongEnding, PongReport, Timeouts,
    Transport,
};
use cotransport_runtime::rt::{RtGranted, RtRequest};
use cotransport_runtime::stats::LatencyHistogram;
use cotransport_runtime::Domain;

const QUANTILES: [f64; 7] = [0.0, 0.5, 0.9, 0.99, 0.999, 0.9999, 1.0];

/// Runs B on a thread and A on this one; `pong_first`: B starts 300 ms before A, else after.
fn run(transport: Transport, exchanges: u64, pong_first: bool) -> (PingResult, PongReport, String) {
    let endpoint = Domain::unique().id().to_string();
    let mut a = PingConfig::new(transport, &endpoint);
    a.exchanges = exchanges;
    a.warmup = 20;
    a.rt = RtRequest::default();
    let b = PongConfig::new(transport, &endpoint);
    let (ping_result, pong_result) = std::thread::scope(|s| {
        let delay = |first: bool| if first { Duration::ZERO } else { Duration::from_millis(300) };
        let pong_thread = s.spawn(move || {
            std::thread::sleep(delay(pong_first));
            pong(&b)
        });
        std::thread::sleep(delay(!pong_first));
        let r = ping(&a);
        (r, pong_thread.join().expect("pong thread"))
    });
    let p = ping_result.unwrap_or_else(|e| panic!("{transport}: ping: {e}"));
    let q = pong_result.unwrap_or_else(|e| panic!("{transport}: pong: {e}"));
    (p, q, endpoint)
}

fn check(transport: Transport, exchanges: u64, pong_first: bool) {
    let (p, q, endpoint) = run(transport, exchanges, pong_first);
    assert_eq!(p.transport, transport);
    assert_eq!(p.exchanges, exchanges);
    assert!(p.probes >= 1);
    assert_eq!(p.wake.count(), exchanges);
    assert!(p.overruns <= p.timeouts);
    let answered = p.round_trip.count();
    assert_eq!(answered, p.publish_to_reply.count());
    assert_eq!(answered + p.timeouts, exchanges, "{transport}: {p:?}");
    // The transport carries exchanges both ways (a broken one answers none). How many time
    // out is not this test's business: these threads run at normal priority, so on a loaded
    // machine each wake-up waits for the scheduler for milliseconds, and Zenoh needs several
    // (its runtime's threads) per exchange — under three compilers a quarter of Zenoh's
    // exchanges missed their 1 ms period. The sum above proves that none is lost uncounted;
    // the figures under SCHED_FIFO are the harness's (`cotransport bench roundtrip`).
    assert!(answered > 0, "{transport}: no exchange answered of {exchanges} ({} timeouts)", p.timeouts);
    for q in QUANTILES {
        let (a, b) = (p.publish_to_reply.quantile_ns(q), p.round_trip.quantile_ns(q));
        assert!(a > 0 && a <= b, "{transport}: quantile {q}: publish→reply {a} ns, round trip {b} ns");
    }
    assert_eq!(q.ending, PongEnding::Stopped, "{transport}: {q:?}");
    assert!(
        q.answered >= answered && q.answered <= exchanges,
        "{transport}: B answered {}, A got {answered}",
        q.answered
    );
    // B answered the probe A heard, and no more than every probe and warm-up sample; a VM stall
    // may fold two warm-up samples into one (newest-sample buffers), so not necessarily all 20.
    assert!(q.warmup_answered >= 1 && q.warmup_answered <= p.probes + 20, "{transport}: {q:?}");
    assert!(p.leftovers.is_empty(), "{transport}: {:?}", p.leftovers);
    assert!(leftovers(transport, &endpoint).is_empty(), "{transport}: {:?}", leftovers(transport, &endpoint));
    assert!(Domain::named(&endpoint).unwrap().leftovers().is_empty());
    assert!(!pingpong::uds_dir(&endpoint).exists());
    // What the glue gets back.
    let back = PingResult::from_json(&p.to_json()).unwrap();
    assert_eq!(back.round_trip.histogram(), p.round_trip.histogram());
    assert_eq!(PongReport::from_json(&q.to_json()).unwrap(), q);
}

#[test]
fn iceoryx2_ping_pong() {
    check(Transport::Iceoryx2, 200, true);
}

#[test]
fn unix_socket_ping_pong() {
    check(Transport::UnixSocket, 200, true);
}

#[test]
fn udp_ping_pong() {
    check(Transport::Udp, 200, true);
}

#[test]
fn zenoh_ping_pong() {
    check(Transport::Zenoh, 200, true);
}

#[test]
fn ping_may_start_before_pong() {
    for t in Transport::ALL {
        check(t, 100, false);
    }
}

#[test]
fn nobody_answering_is_an_error_and_leaves_nothing() {
    for t in Transport::ALL {
        let endpoint = Domain::unique().id().to_string();
        let short = Timeouts { connect: Duration::from_millis(200), idle: Duration::from_millis(200) };
        let e = ping_with(&PingConfig::new(t, &endpoint), &short).expect_err("nobody answers");
        assert!(e.to_string().contains("pong side"), "{t}: {e}");
        match pong_with(&PongConfig::new(t, &endpoint), &short) {
            // UDP and Zenoh (whose peer retries its connection) have no connection to fail: B
            // serves, hears nothing, and ends idle.
            Ok(r) => assert!(
                matches!(t, Transport::Udp | Transport::Zenoh) && r.ending == PongEnding::Idle && r.answered == 0,
                "{t}: {r:?}"
            ),
            Err(e) => assert!(e.to_string().contains("ping side"), "{t}: {e}"),
        }
        assert!(leftovers(t, &endpoint).is_empty(), "{t}: {:?}", leftovers(t, &endpoint));
    }
}

#[test]
fn result_json_round_trip_keeps_every_percentile() {
    let mut publish_to_reply = LatencyHistogram::new();
    let mut round_trip = LatencyHistogram::new();
    for i in 1..=1000_i64 {
        publish_to_reply.record_ns(10_000 + 37 * i);
        round_trip.record_ns(15_000 + 41 * i + if i % 100 == 0 { 400_000 } else { 0 });
    }
    hist::record_n(&mut round_trip, 2_500_000, 3);
    let r = PingResult {
        transport: Transport::UnixSocket,
        endpoint: "json-test".into(),
        period_ns: 1_000_000,
        warmup: 100,
        exchanges: 1005,
        timeouts: 2,
        overruns: 1,
        errors: 1,
        first_error: Some("Connection refused (os error 111)".into()),
        probes: 3,
        publish_to_reply,
        round_trip,
        wake: LatencyHistogram::new(),
        allocations_in_loop: Some(0),
        granted: RtGranted { pinned: true, fifo: false, locked: true, warnings: vec!["SCHED_FIFO refused".into()] },
        leftovers: Vec::new(),
    };
    let json = r.to_json();
    let back = PingResult::from_json(&json).unwrap();
    for (a, b) in [(&r.publish_to_reply, &back.publish_to_reply), (&r.round_trip, &back.round_trip)] {
        assert_eq!(a.count(), b.count());
        assert_eq!(a.max_ns(), b.max_ns());
        for q in QUANTILES {
            assert_eq!(a.quantile_ns(q), b.quantile_ns(q), "quantile {q}");
        }
        assert_eq!(a.percentiles(), b.percentiles());
    }
    assert_eq!(back.round_trip.count(), 1003);
    assert_eq!(
        (back.transport, back.timeouts, back.overruns, back.errors, back.probes, back.allocations_in_loop),
        (Transport::UnixSocket, 2, 1, 1, 3, Some(0))
    );
    assert_eq!(back.wake.count(), 0);
    assert_eq!(back.granted, r.granted);
    assert_eq!(back.first_error, r.first_error);
    assert_eq!(back.to_json(), json);
    assert!(json.contains("\"transport\":\"uds\""), "{json}");
    assert!(PingResult::from_json("{}").is_err());
    assert!(PingResult::from_json(&json.replace("\"round_trip\":\"", "\"round_trip\":\"!")).is_err());
}
