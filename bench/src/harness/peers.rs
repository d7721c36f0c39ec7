//! The baselines' processes (`cotransport bench-peer`), started by the suites.

use super::*;

/// A baseline process.
#[derive(Debug, Clone)]
pub enum PeerRole {
    /// The bare timer loop: prints its encoded histogram.
    Timer {
        /// Core.
        core: usize,
        /// SCHED_FIFO priority.
        priority: u8,
        /// Ticks at 1 kHz.
        ticks: u64,
    },
    /// The plant side of a ping-pong: prints its result as JSON.
    Ping {
        /// Transport.
        transport: Transport,
        /// Endpoint name shared with the pong.
        endpoint: String,
        /// Core.
        core: usize,
        /// SCHED_FIFO priority.
        priority: u8,
        /// Exchanges at 1 kHz.
        exchanges: u64,
    },
    /// The controller side of a ping-pong.
    Pong {
        /// Transport.
        transport: Transport,
        /// Endpoint name shared with the ping.
        endpoint: String,
        /// Core.
        core: usize,
        /// SCHED_FIFO priority.
        priority: u8,
    },
    /// The machine's floor: a bare plant and N forked bare controllers woken once a tick by one
    /// broadcast; prints its result as JSON.
    Floor {
        /// How the plant wakes the controllers: futex, eventfd or iceoryx2.
        broadcast: Broadcast,
        /// Controllers.
        robots: usize,
        /// Ticks at 1 kHz.
        ticks: u64,
        /// The plant's core (SCHED_FIFO 80).
        plant_core: usize,
        /// The controllers' cores (SCHED_FIFO 79): robot i on the ((i − 1) mod count)-th.
        controller_cores: Vec<usize>,
    },
    /// A CPU and memory hog for `--stress` where stress-ng is missing.
    Hog {
        /// How long.
        seconds: u64,
    },
}

fn rt_request(core: usize, priority: u8) -> RtRequest {
    RtRequest { core: Some(core), fifo_priority: Some(priority), lock_memory: true, require: false }
}

/// Runs a baseline process.
pub fn peer(role: &PeerRole) -> Result<ExitCode> {
    match role {
        PeerRole::Timer { core, priority, ticks } => {
            let h = crate::timer::run(1_000_000, *ticks, &rt_request(*core, *priority))?;
            println!("{}", crate::hist::encode(&h));
        }
        PeerRole::Ping { transport, endpoint, core, priority, exchanges } => {
            let r = crate::pingpong::ping(&PingConfig {
                transport: *transport,
                endpoint: endpoint.clone(),
                exchanges: *exchanges,
                period_ns: 1_000_000,
                rt: rt_request(*core, *priority),
                warmup: 200,
            })?;
            println!("{}", r.to_json());
        }
        PeerRole::Pong { transport, endpoint, core, priority } => {
            crate::pingpong::pong(&PongConfig {
                transport: *transport,
                endpoint: endpoint.clone(),
                rt: rt_request(*core, *priority),
            })?;
        }
        PeerRole::Floor { broadcast, robots, ticks, plant_core, controller_cores } => {
            let mut cfg =
                FloorConfig::new(*broadcast, *robots).runtime_placement(*plant_core, controller_cores.clone());
            cfg.ticks = *ticks;
            println!("{}", crate::floor::run(&cfg)?.to_json());
        }
        PeerRole::Hog { seconds } => cpu_and_memory_load(*seconds),
    }
    Ok(ExitCode::SUCCESS)
}

/// Two spinning threads and one that churns 256 MiB, at normal priority, for `seconds`.
fn cpu_and_memory_load(seconds: u64) {
    let end = Instant::now() + Duration::from_secs(seconds);
    let mut threads = Vec::new();
    for _ in 0..2 {
        threads.push(std::thread::spawn(move || {
            let mut x = 1u64;
            while Instant::now() < end {
                for _ in 0..100_000 {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                std::hint::black_box(x);
            }
        }));
    }
    threads.push(std::thread::spawn(move || {
        while Instant::now() < end {
            let mut v = vec![0u8; 256 << 20];
            for i in (0..v.len()).step_by(4096) {
                v[i] = i as u8;
            }
            std::hint::black_box(&v);
        }
    }));
    for t in threads {
        let _ = t.join();
    }
}
