//! Progress on stderr for every phase longer than a second: a bar on a terminal; elsewhere (a
//! Slurm log file, a pipe) a plain line with the same counts every [`PLAIN_PROGRESS_EVERY`],
//! since a bar that is never drawn shows nothing. Library pipelines (the sampling check of
//! `marvel train`) and the command-line layer use the same bars.

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on stderr. When stderr is not a terminal (a Slurm log file, a pipe), the bar
/// is not drawn; a plain line with the same counts is printed every few seconds instead.
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let style = ProgressStyle::with_template(&format!(
        "{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} ({{eta}})"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    with_plain_lines(ProgressBar::new(len).with_style(style), what)
}

/// How often a plain progress line is printed when stderr is not a terminal.
pub const PLAIN_PROGRESS_EVERY: std::time::Duration = std::time::Duration::from_secs(5);

/// `bar` as it is on a terminal; elsewhere hidden, with a line `what: pos/len msg (elapsed)` on
/// stderr every [`PLAIN_PROGRESS_EVERY`] until the bar is finished.
pub fn with_plain_lines(bar: ProgressBar, what: &str) -> ProgressBar {
    use std::io::IsTerminal;
    if bar.is_hidden() || std::io::stderr().is_terminal() {
        return bar;
    }
    bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    let watched = bar.clone();
    let what = what.to_string();
    std::thread::spawn(move || {
        let mut last = std::time::Instant::now();
        while !watched.is_finished() {
            std::thread::sleep(std::time::Duration::from_millis(100));
            if last.elapsed() < PLAIN_PROGRESS_EVERY || watched.is_finished() {
                continue;
            }
            last = std::time::Instant::now();
            let len = watched.length().map_or(String::new(), |l| format!("/{l}"));
            let msg = watched.message();
            eprintln!(
                "{what}: {}{len}{} ({:.0} s)",
                watched.position(),
                if msg.is_empty() {
                    String::new()
                } else {
                    format!(" {msg}")
                },
                watched.elapsed().as_secs_f64()
            );
        }
    });
    bar
}

/// A spinner that counts iterations (`{prefix} iteration {pos} {msg}`), hidden when `quiet`;
/// where stderr is not a terminal (a Slurm log), a plain line every few seconds instead.
pub fn iteration_spinner(quiet: bool, what: &str) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {prefix} iteration {pos} {msg} [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    with_plain_lines(bar, what)
}
