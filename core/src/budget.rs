//! The loop-timing budget: per tick, the critical path from the plant's deadline to the last
//! controller's command — the plant's wake-up latency, its work before the samples go out, and
//! the slowest round trip — must fit in the period (or a tighter configured budget). A run
//! breaks the budget when the critical path's p99.9 exceeds it, or (if so configured) when any
//! command is late. The verdict gates a deployment: `cotransport bench budget` exits 1.

use serde::{Deserialize, Serialize};

use crate::stats::{LatencyHistogram, Percentiles};

/// One tick's timing, in nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TickTiming {
    /// Tick `k`.
    pub tick: u64,
    /// Plant wake-up latency (woke − deadline).
    pub wake_ns: i64,
    /// Plant work from waking to the samples' publication (taking the commands, sampling).
    pub before_publish_ns: i64,
    /// Slowest robot's state publish → command send.
    pub round_trip_max_ns: i64,
    /// Plant compute for the whole tick (wake to the end of its step).
    pub plant_compute_ns: i64,
    /// Commands found late at this tick.
    pub late: u32,
}

impl TickTiming {
    /// The critical path: deadline → the last command sent.
    #[inline]
    pub fn critical_ns(&self) -> i64 {
        self.wake_ns + self.before_publish_ns + self.round_trip_max_ns
    }
}

/// What breaks the budget.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetRule {
    /// The budget for the critical path [µs] (default: the period).
    pub budget_us: f64,
    /// Which percentile must stay within it (0.999: p99.9).
    pub quantile: f64,
    /// Any late command breaks the budget too.
    pub fail_on_late: bool,
}

/// The budget check of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetVerdict {
    /// The rule applied.
    pub rule: BudgetRule,
    /// Percentiles of each component and of the critical path [µs].
    pub wake_us: Percentiles,
    /// Plant work before publishing [µs].
    pub before_publish_us: Percentiles,
    /// Slowest round trip per tick [µs].
    pub round_trip_max_us: Percentiles,
    /// Plant compute per tick (off the critical path after publishing) [µs].
    pub plant_compute_us: Percentiles,
    /// The critical path [µs].
    pub critical_us: Percentiles,
    /// The critical path at the rule's quantile [µs].
    pub critical_at_quantile_us: f64,
    /// Late commands in the run.
    pub late: u64,
    /// Ticks whose critical path exceeded the budget.
    pub ticks_over_budget: u64,
    /// Ticks checked.
    pub ticks: u64,
    /// The budget holds.
    pub pass: bool,
    /// Why not, in one line (empty when it passes).
    pub reason: String,
}

/// Checks per-tick timings against a rule.
pub fn check(ticks: &[TickTiming], rule: BudgetRule) -> BudgetVerdict {
    let mut h = [(); 5].map(|_| LatencyHistogram::new());
    let mut late = 0u64;
    let mut over = 0u64;
    let budget_ns = rule.budget_us * 1e3;
    for t in ticks {
        h[0].record_ns(t.wake_ns);
        h[1].record_ns(t.before_publish_ns);
        h[2].record_ns(t.round_trip_max_ns);
        h[3].record_ns(t.plant_compute_ns);
        h[4].record_ns(t.critical_ns());
        late += t.late as u64;
        if t.critical_ns() as f64 > budget_ns {
            over += 1;
        }
    }
    let at_q = h[4].quantile_ns(rule.quantile) as f64 / 1e3;
    let mut reasons = Vec::new();
    if ticks.is_empty() {
        reasons.push("no ticks to check".to_string());
    }
    if at_q > rule.budget_us {
        reasons.push(format!(
            "critical path p{} = {at_q:.1} µs exceeds the budget of {:.1} µs",
            rule.quantile * 100.0,
            rule.budget_us
        ));
    }
    if rule.fail_on_late && late > 0 {
        reasons.push(format!("{late} late commands"));
    }
    BudgetVerdict {
        rule,
        wake_us: h[0].percentiles(),
        before_publish_us: h[1].percentiles(),
        round_trip_max_us: h[2].percentiles(),
        plant_compute_us: h[3].percentiles(),
        critical_us: h[4].percentiles(),
        critical_at_quantile_us: at_q,
        late,
        ticks_over_budget: over,
        ticks: ticks.len() as u64,
        pass: reasons.is_empty(),
        reason: reasons.join("; "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ticks(critical_us: impl Fn(u64) -> i64, late_at: Option<u64>) -> Vec<TickTiming> {
        (0..10_000)
            .map(|k| TickTiming {
                tick: k,
                wake_ns: 30_000,
                before_publish_ns: 10_000,
                round_trip_max_ns: critical_us(k) * 1000 - 40_000,
                plant_compute_ns: 25_000,
                late: u32::from(late_at == Some(k)),
            })
            .collect()
    }

    const RULE: BudgetRule = BudgetRule { budget_us: 1000.0, quantile: 0.999, fail_on_late: false };

    #[test]
    fn within_budget_passes() {
        let v = check(&ticks(|_| 100, None), RULE);
        assert!(v.pass, "{v:?}");
        assert_eq!(v.ticks_over_budget, 0);
        assert!((v.critical_us.p50 - 100.0).abs() < 0.2);
    }

    #[test]
    fn a_synthetic_over_budget_tail_fails_and_says_why() {
        // 0.2 % of the ticks take 1.5 ms: the p99.9 is over a 1 ms budget.
        let v = check(&ticks(|k| if k % 500 == 0 { 1500 } else { 100 }, None), RULE);
        assert!(!v.pass);
        assert_eq!(v.ticks_over_budget, 20);
        assert!(v.reason.contains("exceeds the budget of 1000.0 µs"), "{}", v.reason);
        // 0.05 % over: the p99.9 still holds.
        let v = check(&ticks(|k| if k % 2000 == 0 { 1500 } else { 100 }, None), RULE);
        assert!(v.pass, "{v:?}");
        // A tighter budget breaks it again.
        let v = check(&ticks(|_| 100, None), BudgetRule { budget_us: 50.0, ..RULE });
        assert!(!v.pass);
    }

    #[test]
    fn late_commands_fail_only_when_configured() {
        let t = ticks(|_| 100, Some(7));
        assert!(check(&t, RULE).pass);
        let v = check(&t, BudgetRule { fail_on_late: true, ..RULE });
        assert!(!v.pass && v.reason.contains("1 late commands"), "{}", v.reason);
    }
}
