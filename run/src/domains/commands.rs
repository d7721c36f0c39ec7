//! `cotransport domains` and `cotransport clean`, with what they print.

use super::*;

/// `cotransport domains`.
pub fn domains(json: bool) -> Result<ExitCode> {
    let list = list_domains();
    if json {
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(ExitCode::SUCCESS);
    }
    let root = DomainsRoot::current();
    println!("domains of uid {} in {}", domain::uid(), root.path.display());
    if let Some(note) = &root.note {
        println!("note: {note}");
    }
    if list.is_empty() {
        println!("no domain");
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:14} {:8} {:>6} {:>9} {:>7}  {:28} run directory",
        "domain", "state", "procs", "age", "robots", "scenario"
    );
    for d in &list {
        println!(
            "{:14} {:8} {:>6} {:>9} {:>7}  {:28} {}",
            d.domain,
            d.state,
            d.processes.len(),
            d.age_s.map_or("?".into(), ago),
            d.robots.map_or("?".into(), |r| r.to_string()),
            d.scenario.clone().unwrap_or_else(|| "?".into()),
            d.run_dir.as_ref().map_or("?".into(), |p| p.display().to_string())
        );
        if let Some(r) = &d.recording {
            println!("{:14} {}", "", r.describe());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// How long `clean` waits for the processes of a domain whose launcher is gone (its recorder
/// finishing its files).
pub(super) const ENDING_WAIT: Duration = Duration::from_secs(30);

/// Waits for the processes of a domain whose launcher died: its plant and controllers die
/// with it, its recorder finishes its files first. A stopped one is continued (a stopped
/// process never sees the signal that ends it). True when they are all gone.
pub(super) fn wait_for_ending(d: &Domain) -> bool {
    let t = Instant::now();
    loop {
        let procs: Vec<OwnProcess> = own_processes().into_iter().filter(|p| names_domain(&p.args, d.id())).collect();
        if procs.is_empty() {
            return true;
        }
        if t.elapsed() > ENDING_WAIT {
            return false;
        }
        for p in procs.iter().filter(|p| p.stopped) {
            // SAFETY: continues a stopped process of this user's own domain, by pid.
            unsafe { libc::kill(p.pid as i32, libc::SIGCONT) };
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `cotransport clean [DOMAIN…]`: for each of this user's stale domains (those named, or
/// all), moves what its recorder staged into the run directory (repairing the recording), then
/// removes the domain's files. A domain whose launcher is gone but whose recorder still
/// finishes its files is waited for. Staged files with nowhere to go are left (and listed by
/// `cotransport domains`).
pub fn clean(only: &[String], dry_run: bool) -> Result<ExitCode> {
    for id in only {
        Domain::named(id).map_err(|e| ConfigError::Domain(e.to_string()))?;
    }
    let mut any = false;
    let mut failed = false;
    let mine = own_domains();
    for id in only.iter().filter(|id| !mine.iter().any(|d| d.id() == id.as_str())) {
        println!("no domain {id} of yours");
    }
    for d in mine.into_iter().filter(|d| only.is_empty() || only.iter().any(|id| id == d.id())) {
        let desc = RunDescriptor::read(&d);
        if !ready_to_clean(&d, desc.as_ref(), !only.is_empty(), dry_run) {
            continue;
        }
        let files = d.leftovers();
        let stage = d.stage_dir();
        let staged = stage.exists();
        if files.is_empty() && !staged {
            continue;
        }
        any = true;
        let what =
            if staged { format!("{} files, and staged data", files.len()) } else { format!("{} files", files.len()) };
        println!("{} domain {} ({what})", if dry_run { "stale" } else { "removing" }, d.id());
        let robots = desc.as_ref().map(|r| r.robots);
        if dry_run {
            match (staged, destination(&stage, desc.as_ref())) {
                (true, Some(to)) => println!("  would move {} into {}", stage.display(), to.display()),
                (true, None) => println!("  would leave {} (no run directory to move it into)", stage.display()),
                (false, _) => {}
            }
            continue;
        }
        // The recording first: nothing of the domain goes before it is safe.
        let rescued = match (staged, destination(&stage, desc.as_ref())) {
            (true, Some(to)) => Some(rescue(&stage, &to, robots).map(|r| (r, to))),
            (true, None) => {
                failed = true;
                eprintln!(
                    "error: domain {}: its staged files have no run directory to go to (no descriptor): left in {}",
                    d.id(),
                    stage.display()
                );
                None
            }
            (false, _) => desc
                .as_ref()
                .filter(|r| r.run_dir.is_dir())
                .map(|r| repair_run_dir(&r.run_dir, robots).map(|x| (x, r.run_dir.clone()))),
        };
        failed |= !report_rescue(&d, desc.as_ref(), &stage, rescued);
        d.remove_files().with_context(|| format!("removing domain {}", d.id()))?;
    }
    if !any && only.is_empty() {
        println!("no stale domain");
    }
    Ok(if failed { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

/// Whether domain `d` can be cleaned now: no process of it is left, or its launcher is gone and
/// its processes finished their files within [`ENDING_WAIT`]. Says why not (a running domain
/// only when it was `named`); with `dry_run`, waits for nothing.
fn ready_to_clean(d: &Domain, desc: Option<&RunDescriptor>, named: bool, dry_run: bool) -> bool {
    let procs = domain_processes(d);
    if procs.is_empty() {
        return true;
    }
    if desc.is_none_or(|r| r.launcher_alive()) {
        if named {
            println!("domain {} is running (processes {procs:?}): left alone", d.id());
        }
        return false;
    }
    if dry_run {
        println!("ending domain {} (its launcher is gone; processes {procs:?} still finishing)", d.id());
        return false;
    }
    println!("domain {}: its launcher is gone; waiting for processes {procs:?} to finish their files", d.id());
    if !wait_for_ending(d) {
        println!(
            "domain {}: processes {:?} still alive after {ENDING_WAIT:?}: left alone",
            d.id(),
            domain_processes(d)
        );
        return false;
    }
    true
}

/// Says what a rescue of domain `d` did (and rebuilds the summary of its interrupted run), or
/// why it failed (what is staged stays in `stage`). Returns false on a failure.
fn report_rescue(
    d: &Domain,
    desc: Option<&RunDescriptor>,
    stage: &Path,
    rescued: Option<Result<(Rescued, PathBuf)>>,
) -> bool {
    let mut ok = true;
    match rescued {
        Some(Ok((r, to))) => {
            for line in r.lines(&to) {
                println!("  {line}");
            }
            if let Some(desc) = desc.filter(|_| to.join("load.csv").is_file()) {
                let plant_tick = cotransport_runtime::status::PlantStatus::open(d).and_then(|s| s.tick());
                match summarize_interrupted(&to, desc, plant_tick) {
                    Ok(line) => println!("  {line}"),
                    // The recording is safe either way: a summary that cannot be rebuilt
                    // (a series without the columns of one) is said, not a failure.
                    Err(e) => {
                        eprintln!("warning: domain {}: {}/summary.json not rebuilt: {e:#}", d.id(), to.display())
                    }
                }
            }
        }
        Some(Err(e)) => {
            ok = false;
            eprintln!("error: domain {}: {e:#}; what is staged stays in {}", d.id(), stage.display());
        }
        None => {}
    }
    ok
}
