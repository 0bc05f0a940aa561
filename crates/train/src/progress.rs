//! Progress reporting for long commands: an indicatif bar on a terminal, plain lines on stderr
//! otherwise (CI logs and redirected output would show nothing of a hidden bar), or nothing.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Where progress goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressMode {
    /// A bar on a terminal, plain lines on stderr otherwise.
    Auto,
    /// Nothing (library use, tests).
    Silent,
}

/// A progress reporter for one phase of work with a known total.
pub struct Progress {
    bar: Option<ProgressBar>,
    plain: bool,
    label: String,
    total: u64,
    position: u64,
    started: Instant,
    last_line: Option<Instant>,
    every: Duration,
}

impl Progress {
    /// Starts reporting `label` out of `total` units.
    pub fn new(mode: ProgressMode, label: &str, total: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (mode == ProgressMode::Auto && terminal).then(|| {
            let bar = ProgressBar::new(total);
            let style = ProgressStyle::with_template(
                "{prefix:>12} [{bar:30}] {pos}/{len} {per_sec:>10} eta {eta:>4} {msg}",
            )
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style);
            bar.set_prefix(label.to_string());
            bar
        });
        Self {
            bar,
            plain: mode == ProgressMode::Auto && !terminal,
            label: label.to_string(),
            total,
            position: 0,
            started: Instant::now(),
            last_line: None,
            every: Duration::from_secs(5),
        }
    }

    /// A reporter that shows nothing.
    pub fn silent() -> Self {
        Self::new(ProgressMode::Silent, "", 0)
    }

    /// Changes the total (when it becomes known after the start).
    pub fn set_length(&mut self, total: u64) {
        self.total = total;
        if let Some(bar) = &self.bar {
            bar.set_length(total);
        }
    }

    /// Moves to `position` with a short status message (e.g. the loss).
    pub fn set(&mut self, position: u64, message: &str) {
        self.position = position;
        if let Some(bar) = &self.bar {
            bar.set_position(position);
            bar.set_message(message.to_string());
        }
        if self.plain {
            let due = self.last_line.is_none_or(|t| t.elapsed() >= self.every);
            if due || position >= self.total {
                self.print_line(message);
            }
        }
    }

    /// Prints a line above the bar (or on stderr in plain mode); silent mode drops it.
    pub fn println(&self, line: &str) {
        if let Some(bar) = &self.bar {
            bar.println(line);
        } else if self.plain {
            eprintln!("{line}");
        }
    }

    /// Ends the phase with a final message.
    pub fn finish(&mut self, message: &str) {
        if let Some(bar) = &self.bar {
            bar.finish_with_message(message.to_string());
        } else if self.plain {
            self.print_line(message);
        }
    }

    /// Units per second since the start.
    pub fn rate(&self) -> f64 {
        let s = self.started.elapsed().as_secs_f64();
        if s > 0.0 {
            self.position as f64 / s
        } else {
            0.0
        }
    }

    fn print_line(&mut self, message: &str) {
        self.last_line = Some(Instant::now());
        let pct = if self.total > 0 {
            100.0 * self.position as f64 / self.total as f64
        } else {
            100.0
        };
        eprintln!(
            "{}: {}/{} ({pct:.0}%, {:.2}/s, {:.0} s) {message}",
            self.label,
            self.position,
            self.total,
            self.rate(),
            self.started.elapsed().as_secs_f64()
        );
    }
}
