//! What a long job tells the person waiting for it, on standard error. On a terminal: one line
//! rewritten in place, a bar, the share done and the time left at the rate so far. In a log
//! file (standard error not a terminal): a plain line with a UTC timestamp every
//! [`LOG_EVERY_S`] seconds, and never a carriage return.

//! What a long job tells the person waiting for it, on standard error. On a terminal: an
//! [`indicatif`] bar redrawn in place, the share done and the time left at the rate so far. In a
//! log file (standard error not a terminal, where indicatif draws nothing): a plain line every
//! [`LOG_EVERY_S`] seconds, as a `tracing` event at INFO, which the binary's subscriber stamps
//! with the time.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Seconds between lines in a log: a ten-minute job writes 60 of them.
pub const LOG_EVERY_S: f64 = 10.0;
/// Redraws a second on a terminal: often enough to look alive, rarely enough to cost nothing.
const TERMINAL_REDRAWS_HZ: u8 = 4;
/// Characters in a log line's bar (the terminal's is as wide: `{bar:24}` in [`BAR_TEMPLATE`]).
const BAR_WIDTH: usize = 24;
/// The bar's positions are `done` in thousandths of a unit (indicatif counts in whole numbers).
const STEPS_PER_UNIT: f64 = 1000.0;

/// One long job's progress: `done` of `total` in `unit`s (seconds driven, laps, runs).
pub struct Progress {
    label: String,
    total: f64,
    unit: &'static str,
    start: Instant,
    last_logged: Option<Instant>,
    /// Standard error is a terminal: draw a bar.
    terminal: bool,
    /// The bar, from the first update on (so that what is logged before it is not drawn over).
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A job of `total` `unit`s (a total that is not positive and finite is unknown: a spinner,
    /// no time left). Draws on a terminal or logs, as standard error is.
    pub fn new(label: impl Into<String>, total: f64, unit: &'static str) -> Self {
        let terminal = std::io::stderr().is_terminal();
        Progress { label: label.into(), total, unit, start: Instant::now(), last_logged: None, terminal, bar: None }
    }

    /// `done` units so far, with a `note` after them (interventions, rows); in a log, a line when
    /// the last one is old enough.
    pub fn update(&mut self, done: f64, note: &str) {
        if let Some(bar) = self.terminal_bar() {
            draw(&bar, done, self.amounts(done, note));
            return;
        }
        if self.last_logged.is_some_and(|t| t.elapsed() < Duration::from_secs_f64(LOG_EVERY_S)) {
            return;
        }
        self.last_logged = Some(Instant::now());
        self.log(done, note);
    }

    /// A line of its own (a run's result): on a terminal above the bar, which is drawn again
    /// below it.
    pub fn say(&mut self, text: &str) {
        match &self.bar {
            Some(bar) => bar.suspend(|| tracing::info!("{text}")),
            None => tracing::info!("{text}"),
        }
    }

    /// The job is over: the last line, always shown; on a terminal the bar stays, full.
    pub fn finish(&mut self, done: f64, note: &str) {
        match self.terminal_bar() {
            Some(bar) => {
                draw(&bar, done, self.amounts(done, note));
                bar.finish();
            }
            None => self.log(done, note),
        }
    }

    /// The bar, drawn from now on, on a terminal.
    fn terminal_bar(&mut self) -> Option<ProgressBar> {
        if self.terminal && self.bar.is_none() {
            self.bar = Some(terminal_bar(&self.label, self.total, self.start.elapsed()));
        }
        self.bar.clone()
    }

    fn log(&self, done: f64, note: &str) {
        let line = progress_line(&self.label, done, self.total, self.unit, self.start.elapsed().as_secs_f64(), note);
        tracing::info!("{line}");
    }

    /// `126 of 300 s · note` (or `126 s · note` without a known total): the bar's message.
    fn amounts(&self, done: f64, note: &str) -> String {
        let note = if note.is_empty() { String::new() } else { format!(" · {note}") };
        if known(self.total) {
            format!("{} of {} {}{note}", amount(done), amount(self.total), self.unit)
        } else {
            format!("{} {}{note}", amount(done), self.unit)
        }
    }
}

fn known(total: f64) -> bool {
    total.is_finite() && total > 0.0
}

fn steps(done: f64) -> u64 {
    (done.max(0.0) * STEPS_PER_UNIT).round() as u64
}

/// indicatif's line with a known total and without one.
const BAR_TEMPLATE: &str = "{prefix} [{bar:24}] {percent:>3} % · {msg} · {elapsed} so far, {eta} left";
const SPINNER_TEMPLATE: &str = "{prefix}: {spinner} {msg} · {elapsed} so far";

/// A bar of `total` units, or a spinner when the total is unknown, drawn on standard error.
fn terminal_bar(label: &str, total: f64, elapsed: Duration) -> ProgressBar {
    // Hidden until its first position and message are in, so that it never shows empty.
    let (length, template) = if known(total) { (Some(steps(total)), BAR_TEMPLATE) } else { (None, SPINNER_TEMPLATE) };
    let bar = ProgressBar::with_draw_target(length, ProgressDrawTarget::hidden());
    // The templates are constants, checked by a test; the fallback is never used.
    let style =
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()).progress_chars("#.");
    bar.set_style(style);
    bar.set_prefix(label.to_string());
    bar.with_elapsed(elapsed)
}

/// Moves the bar to `done` with `message`, and starts drawing it if it was not yet drawn.
fn draw(bar: &ProgressBar, done: f64, message: String) {
    bar.set_message(message);
    bar.set_position(steps(done));
    if bar.is_hidden() {
        bar.set_draw_target(ProgressDrawTarget::stderr_with_hz(TERMINAL_REDRAWS_HZ));
    }
}

/// `label [#####...] 42 % · 126 of 300 s · 1m20s so far, 1m50s left · note`; without a known
/// total, `label: 126 s · 1m20s so far · note`.
pub fn progress_line(label: &str, done: f64, total: f64, unit: &str, elapsed_s: f64, note: &str) -> String {
    let note = if note.is_empty() { String::new() } else { format!(" · {note}") };
    if !known(total) {
        return format!("{label}: {} {unit} · {} so far{note}", amount(done), duration(elapsed_s));
    }
    let share = (done / total).clamp(0.0, 1.0);
    let filled = ((share * BAR_WIDTH as f64).round() as usize).min(BAR_WIDTH);
    let left = if share > 0.0 { duration(elapsed_s * (1.0 - share) / share) } else { "?".to_string() };
    format!(
        "{label} [{}{}] {:>3.0} % · {} of {} {unit} · {} so far, {left} left{note}",
        "#".repeat(filled),
        ".".repeat(BAR_WIDTH - filled),
        100.0 * share,
        amount(done),
        amount(total),
        duration(elapsed_s)
    )
}

/// Whole numbers without decimals, others with one.
fn amount(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{x:.0}")
    } else {
        format!("{x:.1}")
    }
}

/// `45s`, `3m05s`, `2h07m`.
pub fn duration(seconds: f64) -> String {
    if !seconds.is_finite() || seconds < 0.0 {
        return "?".to_string();
    }
    let s = seconds.round() as u64;
    match s {
        0..=59 => format!("{s}s"),
        60..=3599 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_says_share_and_time_left() {
        // A quarter done in 30 s: 90 s left at that rate.
        let line = progress_line("offline", 250.0, 1000.0, "s driven", 30.0, "2 worlds");
        assert_eq!(
            line,
            "offline [######..................]  25 % · 250 of 1000 s driven · 30s so far, 1m30s left · 2 worlds"
        );
        let unknown = progress_line("replay", 12.5, f64::NAN, "s", 3725.0, "");
        assert_eq!(unknown, "replay: 12.5 s · 1h02m so far");
        assert!(progress_line("x", 0.0, 10.0, "runs", 1.0, "").contains("? left"));
        // More than the total (a run past its estimate) is full, not past it.
        assert!(progress_line("x", 12.0, 10.0, "runs", 1.0, "").contains("[########################] 100 %"));
    }

    #[test]
    fn the_terminal_templates_parse() {
        for template in [BAR_TEMPLATE, SPINNER_TEMPLATE] {
            assert!(ProgressStyle::with_template(template).is_ok(), "{template}");
        }
        for total in [10.0, f64::NAN] {
            let bar = terminal_bar("x", total, Duration::ZERO);
            assert_eq!(bar.length(), known(total).then_some(10_000));
        }
    }
}
