//! The plant's transport work per tick, through real iceoryx2 services and the real wake page,
//! in one process (no scheduling noise): publishing N samples, taking N commands, and the
//! futex wake-up with and without a waiter. At N = 64 this is most of a tick
//! (docs/BENCHMARKS.md, "The wake-up, the tick and the placement"); the services are sized as a
//! run sizes them (history and recorder buffers of `--record-buffer` 2 s), and also with the
//! smallest history, to show what the deep buffers cost.

use std::time::Duration;

use cotransport_runtime::ipc::{self, ControllerPorts, ControllerTransport, PlantPorts, PlantTransport};
use cotransport_runtime::{Domain, RobotCommand, RobotSample};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

/// A domain of its own for this benchmark process.
fn domain(tag: &str) -> Domain {
    Domain::named(&format!("tb{tag}{}", std::process::id() % 10_000)).expect("a valid domain id")
}

/// The plant's ports for `n` robots with `depth`-deep histories, and one controller per robot
/// (so that each state service has its loop's subscriber, as in a run).
fn wired(tag: &str, n: usize, depth: usize) -> (Domain, PlantPorts, Vec<ControllerPorts>) {
    ipc::quiet_logs();
    let d = domain(tag);
    d.remove_files().ok();
    let plant = PlantPorts::create(&d, n, depth).expect("the plant's services");
    let controllers: Vec<ControllerPorts> = (1..=n)
        .map(|r| ControllerPorts::open(&d, r, Duration::from_secs(5), false).expect("a controller's ports"))
        .collect();
    for c in &controllers {
        c.update_connections();
    }
    plant.update_connections();
    (d, plant, controllers)
}

fn publish(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant publishes N samples");
    let cases = [(3, 2000, "2 s history"), (64, 2000, "2 s history"), (64, 512, "512-sample history")];
    for (k, (n, depth, what)) in cases.into_iter().enumerate() {
        let (d, mut plant, mut controllers) = wired(&format!("p{k}"), n, depth);
        let mut sample = RobotSample::default();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new(what, n), &n, |b, &n| {
            b.iter(|| {
                for i in 0..n {
                    sample.robot = i as u32 + 1;
                    sample.tick += 1;
                    plant.publish(i, &sample).expect("publish");
                }
                // The controllers take theirs (outside what a plant pays, but it returns the
                // samples to the publisher, as in a run).
                for c in controllers.iter_mut() {
                    while c.next_sample().expect("receive").is_some() {}
                }
            })
        });
        drop((plant, controllers));
        d.remove_files().ok();
    }
    g.finish();
}

fn take(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant takes N commands");
    let n = 64;
    let (d, mut plant, mut controllers) = wired("t", n, 2000);
    let command = RobotCommand::default();
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function(BenchmarkId::from_parameter(n), |b| {
        b.iter(|| {
            for ctl in controllers.iter_mut() {
                ctl.send(&command).expect("send");
            }
            for i in 0..n {
                std::hint::black_box(plant.take(i).expect("take"));
            }
        })
    });
    drop((plant, controllers));
    d.remove_files().ok();
    g.finish();
}

fn wake(c: &mut Criterion) {
    let (d, mut plant, _controllers) = wired("w", 3, 512);
    c.bench_function("plant wakes a core nobody waits on", |b| b.iter(|| plant.wake(false)));
    drop(plant);
    d.remove_files().ok();
}

criterion_group!(benches, publish, take, wake);
criterion_main!(benches);
