//! Shell completions and man pages, generated from the command line's clap definitions
//! (`cotransport completions`, `cotransport man`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

/// The binary's name, as the completions and man pages call it.
const BIN: &str = "cotransport";

/// `cotransport completions SHELL`: the completion script on stdout.
pub fn completions(mut cli: clap::Command, shell: clap_complete::Shell) -> Result<ExitCode> {
    let mut script = Vec::new();
    clap_complete::generate(shell, &mut cli, BIN, &mut script);
    let mut out = std::io::stdout().lock();
    match out.write_all(&script).and_then(|()| out.flush()) {
        // `cotransport completions bash | head`: the reader has all it wanted.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(ExitCode::SUCCESS),
        r => r.map(|()| ExitCode::SUCCESS).context("writing the completion script to stdout"),
    }
}

/// `cotransport man --out DIR`: `cotransport.1` and one page per visible subcommand
/// (`cotransport-run.1`, `cotransport-bench-jitter.1`, …) in `DIR`; prints each file written.
pub fn man_pages(cli: clap::Command, out: &Path) -> Result<ExitCode> {
    std::fs::create_dir_all(out).with_context(|| format!("creating the man page directory {}", out.display()))?;
    let mut cmd = cli.disable_help_subcommand(true);
    cmd.build();
    for path in write_pages(cmd, out)? {
        println!("{}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes the page of `cmd` and, recursively, of its visible subcommands (as
/// `clap_mangen::generate_to` does, but saying which file could not be written).
fn write_pages(cmd: clap::Command, out: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let man = clap_mangen::Man::new(cmd.clone())
        .source(format!("{BIN} {}", env!("CARGO_PKG_VERSION")))
        .manual("cotransport manual");
    let path = out.join(man.get_filename());
    let mut page = Vec::new();
    man.render(&mut page).with_context(|| format!("rendering {}", path.display()))?;
    std::fs::write(&path, page).with_context(|| format!("writing the man page {}", path.display()))?;
    written.push(path);
    for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
        written.extend(write_pages(sub.clone(), out)?);
    }
    Ok(written)
}
