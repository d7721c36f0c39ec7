//! Wake-up latency: a bare absolute-deadline timer loop, cyclictest, and the plant's loop.

use super::*;

impl Bench {
    pub(super) fn jitter(&mut self) -> Result<()> {
        let secs = self.seconds(5.0, 30.0);
        let ticks = (secs * 1000.0) as u64;
        let core = default_core();
        let pb = self.bar(3, "jitter");
        pb.set_message("jitter: bare timer loop");
        let timer = self.peer(&[
            "timer".into(),
            "--core".into(),
            core.to_string(),
            "--priority".into(),
            "80".into(),
            "--ticks".into(),
            ticks.to_string(),
        ])?;
        let bare = crate::hist::decode(Self::peer_output(timer, "timer loop")?.trim())?;
        pb.inc(1);
        pb.set_message("jitter: cyclictest");
        let cyclic = crate::cyclictest::run(core, 80, 1000, ticks)?;
        pb.inc(1);
        pb.set_message("jitter: the plant's loop in a real run");
        let run = self.rt_run("jitter-plant", &["paper-trapezoid".into(), "--duration".into(), secs.to_string()])?;
        let plant = run.histogram("plant_wake")?;
        pb.finish_and_clear();
        let mut named: Vec<(&str, &LatencyHistogram)> = vec![("bare timer loop (baseline)", &bare)];
        if let Some(c) = &cyclic {
            named.push(("cyclictest", c));
        }
        named.push(("plant loop (real run, 3 robots)", &plant));
        let table = rows(&named);
        print_table(
            &format!("jitter: wake-up latency at 1 kHz, SCHED_FIFO 80, core {core}, {secs} s each"),
            &table,
            self.common.quiet,
        );
        let (bp, pp) = (bare.percentiles().p99, plant.percentiles().p99);
        let goal = self.goal(
            "plant p99 wake-up ≤ 1.1 × bare timer's",
            pp <= 1.1 * bp,
            format!("{pp:.1} µs vs {bp:.1} µs ({:.2}×)", pp / bp),
        );
        self.hlog("jitter", secs, &named)?;
        let plot = self.percentile_plot("jitter.png", "Wake-up latency (1 kHz, SCHED_FIFO 80)", &named)?;
        self.save(
            "jitter",
            json!({ "seconds": secs, "core": core, "rows": table, "cyclictest_installed": cyclic.is_some(), "goal": goal, "plot": plot, "run": run.dir }),
        );
        Ok(())
    }
}
