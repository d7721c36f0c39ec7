//! The timer loop and cyclictest.

use cotransport_bench::{cyclictest, timer, TimerResult};
use cotransport_runtime::rt::RtRequest;

#[test]
fn timer_loop_records_every_tick_after_the_warm_up() {
    let r = timer::measure(1_000_000, 200, &RtRequest::default()).unwrap();
    assert_eq!(r.latency.count(), 200);
    assert_eq!((r.period_ns, r.ticks), (1_000_000, 200));
    // Never early: latencies are at least 0 (the histogram would hold a negative one as 0, so
    // check the minimum is a real wake-up after the deadline).
    assert!(r.latency.histogram().min() > 0);
    let back = TimerResult::from_json(&r.to_json()).unwrap();
    assert_eq!(back.latency.histogram(), r.latency.histogram());
    assert_eq!(timer::run(500_000, 20, &RtRequest::default()).unwrap().count(), 20);
    assert!(timer::run(0, 20, &RtRequest::default()).is_err());
}

/// `cyclictest -m -a 1 -p 80 -i 1000 -l 300 -q -h 20` on this VM, most empty buckets cut.
const FIXTURE: &str = "\
# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000001 000000
000008 000002
000009 000021
000010 000103
000011 000080
000012 000040
000013 000020
000014 000010
000015 000006
000016 000005
000017 000003
000018 000002
000019 000000
# Total: 000000292
# Min Latencies: 00008
# Avg Latencies: 00011
# Max Latencies: 00041
# Histogram Overflows: 00008
# Histogram Overflow at cycle number:
# Thread 0: 00012 00077 00101 00150 00151 00201 00250 00299
";

#[test]
fn cyclictest_histogram_is_parsed() {
    let h = cyclictest::parse(FIXTURE).unwrap();
    assert_eq!(h.count(), 300);
    assert_eq!(h.histogram().min(), 8_000);
    // The overflows are counted at the reported maximum.
    assert_eq!(h.histogram().count_at(41_000), 8);
    assert!(h.histogram().equivalent(h.max_ns(), 41_000));
    assert!(h.histogram().equivalent(h.quantile_ns(0.5), 11_000), "{}", h.quantile_ns(0.5));
    assert_eq!(h.histogram().count_at(10_000), 103);
    // Two threads merge.
    let two = "000003 000001\t000002\n000004 000000\t000005\n# Max Latencies: 00009 00012\n# Histogram Overflows: 00001 00000\n";
    let h = cyclictest::parse(two).unwrap();
    assert_eq!(h.count(), 9);
    assert_eq!(h.histogram().count_at(4_000), 5);
    assert_eq!(h.histogram().count_at(12_000), 1);
    assert!(cyclictest::parse("# Total: 0\n").is_err());
    assert!(cyclictest::parse("000001 abc\n").is_err());
}

#[test]
fn cyclictest_runs_where_installed() {
    let core = cotransport_runtime::rt::cores() - 1;
    match cyclictest::run(core, 80, 1000, 200) {
        Ok(Some(h)) => assert_eq!(h.count(), 200),
        Ok(None) => assert!(cyclictest::path().is_none()),
        // Installed, but without the privileges for SCHED_FIFO / mlockall.
        Err(e) => assert!(!cotransport_bench::machine::describe().sched_fifo, "{e}"),
    }
}
