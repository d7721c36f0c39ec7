//! `fake-robot`: a stand-in for real robots — the paper's load model as a process of its own,
//! stepping on its own clock, which never pauses (a period missed is stepped late, as physics
//! would not wait), behind a Unix datagram socket (`own_plant::wire`). The plant program drives
//! it (`OWN_PLANT_MODEL=fake:SOCKET`, `own_plant::driver`).
//!
//! Its own watchdog, as a drive's: once commanded, if no command arrives for `--watchdog-ms`
//! (20) it goes safe by itself — every robot's force to zero, for good — whatever happened to the
//! runtime. It ends after `--seconds` and writes a report (JSON) of what it did.
//!
//! ```text
//! fake-robot --socket PATH --scenario NAME|FILE [--seconds S] [--watchdog-ms MS] [--report FILE]
//! ```

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use cotransport_kinematics::Planar;
use own_plant::wire::{decode_command, State, COMMAND_BYTES, MAX_ROBOTS, STATE_BYTES};

struct Args {
    socket: PathBuf,
    scenario: String,
    seconds: f64,
    watchdog: Duration,
    report: Option<PathBuf>,
}

fn args() -> Result<Args> {
    let usage = "usage: fake-robot --socket PATH --scenario NAME|FILE [--seconds S] [--watchdog-ms MS] [--report FILE]";
    let (mut socket, mut scenario, mut seconds, mut watchdog_ms, mut report) = (None, None, 10.0, 20.0, None);
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value; {usage}"));
        match a.as_str() {
            "--socket" => socket = Some(PathBuf::from(value()?)),
            "--scenario" => scenario = Some(value()?),
            "--seconds" => seconds = value()?.parse().context("--seconds")?,
            "--watchdog-ms" => watchdog_ms = value()?.parse().context("--watchdog-ms")?,
            "--report" => report = Some(PathBuf::from(value()?)),
            other => bail!("unknown argument {other}; {usage}"),
        }
    }
    Ok(Args {
        socket: socket.with_context(|| format!("--socket is missing; {usage}"))?,
        scenario: scenario.with_context(|| format!("--scenario is missing; {usage}"))?,
        seconds,
        watchdog: Duration::from_secs_f64(watchdog_ms / 1e3),
        report,
    })
}

fn main() -> Result<()> {
    let a = args()?;
    let s = cotransport_scenario::Scenario::load(&a.scenario)?;
    let n = s.robots.len();
    if n > MAX_ROBOTS {
        bail!("the fake robot carries at most {MAX_ROBOTS} robots; {} has {n}", a.scenario);
    }
    let mut plant = s.plant();
    let _ = std::fs::remove_file(&a.socket);
    let socket = UnixDatagram::bind(&a.socket).with_context(|| format!("binding {}", a.socket.display()))?;
    socket.set_nonblocking(true)?;
    let driver = a.socket.with_extension("driver");
    let period = Duration::from_secs_f64(s.period_s);
    let (mut state, mut frame, mut command) = (State::new(n), [0u8; STATE_BYTES], [0u8; COMMAND_BYTES]);
    let mut held = vec![Planar::zeros(); n];
    let (start, mut step) = (Instant::now(), 0u64);
    let (mut last_command, mut commands, mut longest_silence) = (None::<Instant>, 0u64, Duration::ZERO);
    // When it went safe: its step, and how long after the last command (its own clock).
    let mut safe_at: Option<(u64, Duration)> = None;
    let steps = (a.seconds / s.period_s).round() as u64;
    while step < steps {
        // Physical time: every period since the start is stepped, late ones at once.
        let due = start + period * step as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        while let Ok(len) = socket.recv(&mut command) {
            if safe_at.is_none() && decode_command(&command[..len], &mut held).is_some() {
                let now = Instant::now();
                if let Some(t) = last_command {
                    longest_silence = longest_silence.max(now - t);
                }
                (last_command, commands) = (Some(now), commands + 1);
            }
        }
        // The drive's own watchdog (module docs).
        if let (Some(t), None) = (last_command, safe_at) {
            if t.elapsed() > a.watchdog {
                safe_at = Some((step, t.elapsed()));
                held.iter_mut().for_each(|f| *f = Planar::zeros());
            }
        }
        state.step = step;
        plant.read_into(&mut state.readings);
        state.load = *plant.state();
        state.true_forces_n.copy_from_slice(plant.true_forces());
        let len = state.encode(&mut frame);
        let _ = socket.send_to(&frame[..len], &driver);
        plant.step(&held);
        step += 1;
    }
    let report = serde_json::json!({
        "steps": step,
        "commands": commands,
        "went_safe_at_step": safe_at.map(|(step, _)| step),
        "silence_before_safe_ms": safe_at.map(|(_, silence)| silence.as_secs_f64() * 1e3),
        "longest_silence_ms": longest_silence.as_secs_f64() * 1e3,
        "watchdog_ms": a.watchdog.as_secs_f64() * 1e3,
        "final_load_pose": plant.state().pose.as_slice(),
    });
    match &a.report {
        Some(p) => std::fs::write(p, report.to_string()).with_context(|| format!("writing {}", p.display()))?,
        None => println!("{report}"),
    }
    let _ = std::fs::remove_file(&a.socket);
    Ok(())
}
