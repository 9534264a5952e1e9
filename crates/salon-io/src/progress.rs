//! What a long job tells the person waiting for it, on standard error. On a terminal: one line
//! rewritten in place, a bar, the share done and the time left at the rate so far. In a log
//! file (standard error not a terminal): a plain line with a UTC timestamp every
//! [`LOG_EVERY_S`] seconds, and never a carriage return.

use std::io::IsTerminal;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Seconds between redraws on a terminal: often enough to look alive, rarely enough to cost
/// nothing.
pub const TERMINAL_EVERY_S: f64 = 0.25;
/// Seconds between lines in a log: a ten-minute job writes 60 of them.
pub const LOG_EVERY_S: f64 = 10.0;
/// Characters in the bar.
const BAR_WIDTH: usize = 24;

/// One long job's progress: `done` of `total` in `unit`s (seconds driven, laps, runs).
pub struct Progress {
    label: String,
    total: f64,
    unit: &'static str,
    start: Instant,
    last_shown: Option<Instant>,
    terminal: bool,
    drawn: bool,
}

impl Progress {
    /// A job of `total` `unit`s (a total that is not positive and finite is unknown: no bar, no
    /// time left). Draws on a terminal or logs, as standard error is.
    pub fn new(label: impl Into<String>, total: f64, unit: &'static str) -> Self {
        Progress {
            label: label.into(),
            total,
            unit,
            start: Instant::now(),
            last_shown: None,
            terminal: std::io::stderr().is_terminal(),
            drawn: false,
        }
    }

    /// `done` units so far, with a `note` after them (interventions, rows); shown when the last
    /// showing is old enough.
    pub fn update(&mut self, done: f64, note: &str) {
        let every = if self.terminal { TERMINAL_EVERY_S } else { LOG_EVERY_S };
        if self.last_shown.is_some_and(|t| t.elapsed() < Duration::from_secs_f64(every)) {
            return;
        }
        self.last_shown = Some(Instant::now());
        self.show(done, note);
    }

    /// A line of its own (a run's result) above the bar: on a terminal the bar's line is
    /// cleared first and the bar drawn again at the next update; in a log, a timestamped line.
    pub fn say(&mut self, text: &str) {
        if self.terminal {
            eprintln!("\r{text}\x1b[K");
            self.last_shown = None;
        } else {
            eprintln!("{} {text}", utc_timestamp(SystemTime::now()));
        }
    }

    /// The job is over: the last line, always shown, ending the terminal's line.
    pub fn finish(&mut self, done: f64, note: &str) {
        self.show(done, note);
        if self.terminal && self.drawn {
            eprintln!();
        }
    }

    fn show(&mut self, done: f64, note: &str) {
        let line = progress_line(&self.label, done, self.total, self.unit, self.start.elapsed().as_secs_f64(), note);
        if self.terminal {
            // Back to the line's start, the line, and clear what a longer line left.
            eprint!("\r{line}\x1b[K");
            self.drawn = true;
        } else {
            eprintln!("{} {line}", utc_timestamp(SystemTime::now()));
        }
    }
}

/// `label [#####...] 42 % · 126 of 300 s · 1m20s so far, 1m50s left · note`; without a known
/// total, `label: 126 s · 1m20s so far · note`.
pub fn progress_line(label: &str, done: f64, total: f64, unit: &str, elapsed_s: f64, note: &str) -> String {
    let note = if note.is_empty() { String::new() } else { format!(" · {note}") };
    if !(total.is_finite() && total > 0.0) {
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

/// `2026-12-17T19:40:05Z` (UTC, whole seconds), from the days since 1970 by the civil-calendar
/// conversion (proleptic Gregorian), so that no date crate is needed.
pub fn utc_timestamp(time: SystemTime) -> String {
    let secs = time.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Days since 0000-03-01, in eras of 400 years (146,097 days).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, (rem % 3600) / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_match_known_dates() {
        // Values from `date -u -d @N +%FT%TZ`.
        let at = |s: u64| utc_timestamp(UNIX_EPOCH + Duration::from_secs(s));
        assert_eq!(at(0), "1970-01-01T00:00:00Z");
        assert_eq!(at(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(at(1_709_251_199), "2024-02-29T23:59:59Z");
        assert_eq!(at(1_797_536_405), "2026-12-17T19:40:05Z");
        assert_eq!(at(4_107_542_400), "2100-03-01T00:00:00Z");
    }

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
}
