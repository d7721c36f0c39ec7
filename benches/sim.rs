//! Simulator cost: one tick at N = 3, 30, 64, 300 robots (it should grow linearly with N) and the
//! whole 10 s three-robot trapezoid (10 000 ticks), without file output.

use cotransport_record::summary::RunRecorder;
use cotransport_scenario::Scenario;
use cotransport_sim::Simulator;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn tick(c: &mut Criterion) {
    let mut g = c.benchmark_group("tick");
    for n in [3usize, 30, 64, 300] {
        let mut s = Scenario::load("paper-trapezoid").unwrap();
        if n != 3 {
            s.with_ring(n).unwrap();
        }
        s.set_duration(1e6).unwrap();
        let mut sim = Simulator::new(&s);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| b.iter(|| sim.tick(&mut ())));
    }
    g.finish();
}

fn scenario(c: &mut Criterion) {
    let s = Scenario::load("paper-trapezoid").unwrap();
    c.bench_function("paper-trapezoid 10 s", |b| b.iter(|| Simulator::new(&s).run(&mut ())));
    c.bench_function("paper-trapezoid 10 s + summary", |b| {
        b.iter(|| {
            let mut rec = RunRecorder::new(&s, "sim", None).unwrap();
            Simulator::new(&s).run(&mut rec);
            rec.finish().unwrap()
        })
    });
}

criterion_group!(benches, tick, scenario);
criterion_main!(benches);
