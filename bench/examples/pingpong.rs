//! Ping-pong between two processes over each transport, as the harness measures it.
//!
//! ```text
//! cargo run --release -p cotransport-bench --example pingpong -- \
//!     [--transports iceoryx2,uds,udp] [--exchanges 5000] [--warmup 100] [--core 1] \
//!     [--ping-priority 80] [--pong-priority 79] [--no-rt]
//! ```
//!
//! The driver starts itself twice per transport (`--role pong`, then `--role ping`, each a
//! fresh process from the current executable: iceoryx2 caches the process id, so never a
//! bare fork), pinned to `--core` at SCHED_FIFO with memory locked (required unless
//! `--no-rt`), reads both sides' JSON reports from their standard output and prints the
//! percentiles. Both processes count their heap allocations.

use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

use cotransport_bench::{machine, ping, pong, PingConfig, PingResult, PongConfig, PongReport, Transport};
use cotransport_runtime::alloc::CountingAllocator;
use cotransport_runtime::rt::RtRequest;
use cotransport_runtime::stats::LatencyHistogram;
use cotransport_runtime::Domain;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

struct Args {
    role: Option<String>,
    transports: Vec<Transport>,
    endpoint: String,
    exchanges: u64,
    warmup: u64,
    core: usize,
    ping_priority: u8,
    pong_priority: u8,
    rt: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        role: None,
        transports: Transport::ALL.to_vec(),
        endpoint: String::new(),
        exchanges: 5000,
        warmup: 100,
        core: 1,
        ping_priority: 80,
        pong_priority: 79,
        rt: true,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        if flag == "--no-rt" {
            a.rt = false;
            continue;
        }
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let num = |v: &str| v.parse::<u64>().map_err(|_| format!("{flag}: '{v}' is not a number"));
        match flag.as_str() {
            "--role" => a.role = Some(value),
            "--transports" | "--transport" => {
                a.transports = value
                    .split(',')
                    .map(str::parse)
                    .collect::<Result<_, cotransport_bench::BenchError>>()
                    .map_err(|e| e.to_string())?
            }
            "--endpoint" => a.endpoint = value,
            "--exchanges" => a.exchanges = num(&value)?,
            "--warmup" => a.warmup = num(&value)?,
            "--core" => a.core = num(&value)? as usize,
            "--ping-priority" => a.ping_priority = num(&value)? as u8,
            "--pong-priority" => a.pong_priority = num(&value)? as u8,
            _ => return Err(format!("unknown flag {flag}")),
        }
    }
    Ok(a)
}

fn rt_request(a: &Args, priority: u8) -> RtRequest {
    if a.rt {
        RtRequest { core: Some(a.core), fifo_priority: Some(priority), lock_memory: true, require: true }
    } else {
        RtRequest::default()
    }
}

/// One side, in a child process: its report as JSON on standard output.
fn child(a: &Args, role: &str) -> Result<String, String> {
    // Die with the driver.
    // SAFETY: plain system call.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    let transport = a.transports[0];
    match role {
        "ping" => {
            let mut cfg = PingConfig::new(transport, &a.endpoint);
            cfg.exchanges = a.exchanges;
            cfg.warmup = a.warmup;
            cfg.rt = rt_request(a, a.ping_priority);
            ping(&cfg).map(|r| r.to_json()).map_err(|e| format!("ping: {e}"))
        }
        "pong" => {
            let mut cfg = PongConfig::new(transport, &a.endpoint);
            cfg.rt = rt_request(a, a.pong_priority);
            pong(&cfg).map(|r| r.to_json()).map_err(|e| format!("pong: {e}"))
        }
        _ => Err(format!("unknown role {role}")),
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn row(what: &str, h: &LatencyHistogram) -> String {
    format!(
        "{what:<18} p50 {:>7.1}  p99 {:>7.1}  p99.9 {:>7.1}  max {:>7.1} µs  (n = {})",
        us(h.quantile_ns(0.5)),
        us(h.quantile_ns(0.99)),
        us(h.quantile_ns(0.999)),
        us(h.max_ns()),
        h.count()
    )
}

fn drive(a: &Args) -> Result<(), String> {
    let m = machine::describe();
    println!(
        "{} {} ({}{}), {} cores, {}, SCHED_FIFO {}",
        m.kernel_release,
        m.kernel_version,
        m.preemption,
        m.preempt_dynamic_mode.as_deref().map(|d| format!(" {d}")).unwrap_or_default(),
        m.cores,
        m.cpu_model,
        if m.sched_fifo { "granted" } else { "refused" }
    );
    println!(
        "{} exchanges at 1 kHz after {} warm-up; A: core {} FIFO {}, B: core {} FIFO {}{}",
        a.exchanges,
        a.warmup,
        a.core,
        a.ping_priority,
        a.core,
        a.pong_priority,
        if a.rt { "" } else { " (--no-rt: not applied)" }
    );
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    for &t in &a.transports {
        let endpoint = Domain::unique().id().to_string();
        let spawn = |role: &str| {
            let mut c = Command::new(&exe);
            c.args(["--role", role, "--transport", t.name(), "--endpoint", &endpoint])
                .args(["--exchanges", &a.exchanges.to_string(), "--warmup", &a.warmup.to_string()])
                .args(["--core", &a.core.to_string()])
                .args(["--ping-priority", &a.ping_priority.to_string()])
                .args(["--pong-priority", &a.pong_priority.to_string()])
                .stdout(Stdio::piped());
            if !a.rt {
                c.arg("--no-rt");
            }
            c.spawn().map_err(|e| format!("starting {role}: {e}"))
        };
        let b = spawn("pong")?;
        std::thread::sleep(Duration::from_millis(50));
        let a_child = spawn("ping")?;
        let a_out = a_child.wait_with_output().map_err(|e| e.to_string())?;
        let b_out = b.wait_with_output().map_err(|e| e.to_string())?;
        if !a_out.status.success() || !b_out.status.success() {
            return Err(format!("{t}: ping {} / pong {}", a_out.status, b_out.status));
        }
        let p = PingResult::from_json(&String::from_utf8_lossy(&a_out.stdout)).map_err(|e| e.to_string())?;
        let q = PongReport::from_json(&String::from_utf8_lossy(&b_out.stdout)).map_err(|e| e.to_string())?;
        println!("\n{t}:");
        println!("  {}", row("publish_to_reply", &p.publish_to_reply));
        println!("  {}", row("round_trip", &p.round_trip));
        println!("  {}", row("A's wake-up", &p.wake));
        println!(
            "  timeouts {} of {} ({} overruns of A), errors {} {}, probes {}, B answered {} ({:?}, {} idle wake-ups); allocations A {:?} B {:?}; \
             A {:?} B {:?}; leftovers {:?}",
            p.timeouts,
            p.exchanges,
            p.overruns,
            p.errors,
            p.first_error.as_deref().unwrap_or(""),
            p.probes,
            q.answered,
            q.ending,
            q.idle_wakeups,
            p.allocations_in_loop,
            q.allocations_in_loop,
            (p.granted.pinned, p.granted.fifo, p.granted.locked),
            (q.granted.pinned, q.granted.fifo, q.granted.locked),
            p.leftovers
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    cotransport_runtime::ipc::quiet_logs();
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("pingpong: {e}");
            return ExitCode::from(2);
        }
    };
    let r = match args.role.clone() {
        Some(role) => child(&args, &role).map(|json| println!("{json}")),
        None => drive(&args),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pingpong: {e}");
            ExitCode::FAILURE
        }
    }
}
