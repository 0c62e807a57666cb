//! Progress of long work: an indicatif bar on a terminal; plain lines on stderr otherwise (a
//! log file, CI, `nohup`), where a bar draws nothing: the first update, then one line every
//! [`PLAIN_EVERY_S`] seconds, and the last.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Instant;

/// Seconds between plain progress lines.
pub const PLAIN_EVERY_S: f64 = 30.0;

/// A duration as `1h02m`, `3m05s` or `12s`.
pub fn hms(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    match (s / 3600, (s / 60) % 60, s % 60) {
        (0, 0, s) => format!("{s}s"),
        (0, m, s) => format!("{m}m{s:02}s"),
        (h, m, _) => format!("{h}h{m:02}m"),
    }
}

/// Writes one progress line to stderr, ignoring a failure to write it.
pub fn plain_log(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// When the last plain line was written, and since when the work runs.
struct Plain {
    started: Instant,
    last: Option<Instant>,
    /// The position of the last line (a line is not repeated for the same position).
    last_pos: Option<u64>,
}

/// Progress over `len` units of `what` (e.g. "maze eval", "episodes"); usable from rayon's
/// threads (`inc` takes `&self`).
pub struct Progress {
    pb: ProgressBar,
    what: String,
    unit: String,
    plain: Option<Mutex<Plain>>,
}

impl Progress {
    /// A bar `{what} {bar} {pos}/{len} {unit} ...` or, without a terminal, plain lines
    /// `{what}: {pos}/{len} {unit}, elapsed ..., eta ...`.
    pub fn new(what: &str, unit: &str, len: u64) -> Self {
        Self::with_plain(what, unit, len, !std::io::stderr().is_terminal())
    }

    fn with_plain(what: &str, unit: &str, len: u64, plain: bool) -> Self {
        let pb = ProgressBar::new(len);
        pb.set_style(
            ProgressStyle::with_template(&format!(
                "{what} {{bar:40}} {{pos}}/{{len}} {unit} {{msg}}({{elapsed}}, eta {{eta}})"
            ))
            .expect("a valid template"),
        );
        Progress {
            pb,
            what: what.to_string(),
            unit: unit.to_string(),
            plain: plain.then(|| {
                Mutex::new(Plain {
                    started: Instant::now(),
                    last: None,
                    last_pos: None,
                })
            }),
        }
    }

    /// `n` more units done.
    pub fn inc(&self, n: u64) {
        self.pb.inc(n);
        self.plain_line();
    }

    /// `pos` units done.
    pub fn set_position(&self, pos: u64) {
        self.pb.set_position(pos);
        self.plain_line();
    }

    /// A note shown beside the count (e.g. "412 candidates").
    pub fn set_message(&self, msg: String) {
        self.pb
            .set_message(if msg.is_empty() { msg } else { format!("({msg}) ") });
    }

    /// Removes the bar (plain lines stay: the last one was written when the count reached
    /// the end).
    pub fn finish(&self) {
        self.pb.finish_and_clear();
    }

    /// The plain line due now, if any (None on a terminal).
    fn plain_line(&self) {
        let Some(plain) = &self.plain else { return };
        if let Some(line) = self.due_line(&mut plain.lock().unwrap_or_else(|e| e.into_inner()), Instant::now()) {
            // Progress is not worth the run: a stderr that cannot be written (a full disk,
            // `2>/dev/full`) loses the line, not the report (`eprintln!` would panic).
            plain_log(&line);
        }
    }

    fn due_line(&self, p: &mut Plain, now: Instant) -> Option<String> {
        let (pos, len) = (self.pb.position(), self.pb.length().unwrap_or(0));
        let due = p
            .last
            .is_none_or(|t| now.duration_since(t).as_secs_f64() >= PLAIN_EVERY_S);
        if !(due || pos >= len) || p.last_pos == Some(pos) {
            return None;
        }
        p.last = Some(now);
        p.last_pos = Some(pos);
        let secs = now.duration_since(p.started).as_secs_f64();
        let rate = pos as f64 / secs.max(1e-9);
        let eta = if pos == 0 {
            "?".to_string()
        } else {
            hms(len.saturating_sub(pos) as f64 / rate)
        };
        let msg = self.pb.message();
        Some(format!(
            "{}: {pos}/{len} {} {msg}(elapsed {}, eta {eta})",
            self.what,
            self.unit,
            hms(secs)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn plain_lines_come_first_then_every_interval_and_at_the_end() {
        let p = Progress::with_plain("maze eval", "episodes", 10, true);
        let mut state = Plain {
            started: Instant::now(),
            last: None,
            last_pos: None,
        };
        let t0 = state.started;
        p.pb.set_position(1);
        let first = p.due_line(&mut state, t0 + Duration::from_secs(2)).unwrap();
        assert_eq!(first, "maze eval: 1/10 episodes (elapsed 2s, eta 18s)");
        p.pb.set_position(2);
        assert_eq!(p.due_line(&mut state, t0 + Duration::from_secs(4)), None);
        p.pb.set_position(5);
        let later = p.due_line(&mut state, t0 + Duration::from_secs(40)).unwrap();
        assert_eq!(later, "maze eval: 5/10 episodes (elapsed 40s, eta 40s)");
        p.set_message("3 candidates".into());
        p.pb.set_position(10);
        let last = p.due_line(&mut state, t0 + Duration::from_secs(41)).unwrap();
        assert_eq!(last, "maze eval: 10/10 episodes (3 candidates) (elapsed 41s, eta 0s)");
        // The end is written once.
        assert_eq!(p.due_line(&mut state, t0 + Duration::from_secs(99)), None);
    }

    #[test]
    fn durations_read_as_hours_minutes_seconds() {
        assert_eq!(hms(0.4), "0s");
        assert_eq!(hms(65.0), "1m05s");
        assert_eq!(hms(3725.0), "1h02m");
        assert_eq!(hms(f64::NAN), "0s");
    }
}
