//! Progress bars for the commands that run longer than a couple of seconds (`run`, `identify`,
//! `paper`, `bench`): one look for all of them, drawn on stderr, and hidden when nobody watches
//! (stdout is not a terminal) or nobody wants them (`--quiet`, `--json`).
//!
//! Drawing is rate-limited by indicatif (at most 20 redraws a second), so updating the position
//! every iteration of a loop costs next to nothing. Anything printed while a bar is shown goes
//! through [`ProgressBar::suspend`] so that the bar does not garble it (`ProgressBar::println`
//! prints nothing when the bar is hidden).

use std::io::IsTerminal;

pub use indicatif::ProgressBar;
use indicatif::{ProgressDrawTarget, ProgressFinish, ProgressStyle};

/// Whether a bar should be drawn: not with `--quiet` or `--json`, and only when stdout is a
/// terminal (output piped or redirected to a file is read by a script, not watched).
pub fn wanted(quiet: bool, json: bool) -> bool {
    !quiet && !json && std::io::stdout().is_terminal()
}

/// A bar of `len` steps labelled `what` (`{pos}/{len}` without a unit), drawn on stderr;
/// hidden (it still counts) unless `enabled` and stdout is a terminal. Dropped unfinished (an
/// error on the way), it clears itself, so the error message stands alone.
pub fn bar(len: u64, what: &str, enabled: bool) -> ProgressBar {
    bar_in(len, what, "", enabled)
}

/// The same with a unit after the count, e.g. `" ticks"` or `" s"` (`1200/6000 ticks`).
pub fn bar_in(len: u64, what: &str, unit: &str, enabled: bool) -> ProgressBar {
    let target = if enabled && std::io::stdout().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let pb = ProgressBar::with_draw_target(Some(len), target).with_finish(ProgressFinish::AndClear);
    // The unit is literal text in the template: keep braces out of it.
    let unit = unit.replace(['{', '}'], "");
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {{wide_msg}} [{{bar:30}}] {{pos}}/{{len}}{unit} {{elapsed}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_disabled_bar_is_hidden_but_counts() {
        let pb = bar_in(10, "test", " ticks", false);
        assert!(pb.is_hidden());
        pb.set_position(4);
        pb.inc(1);
        assert_eq!(pb.position(), 5);
        assert_eq!(pb.length(), Some(10));
        pb.finish_and_clear();
        assert!(!wanted(true, false) && !wanted(false, true));
    }
}
