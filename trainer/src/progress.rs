//! Progress of the long jobs (data gen, train, eval, experiment): a live bar when stderr is a
//! terminal, else plain lines a log keeps (CI, Slurm), one every `every` units and one at the end.
//!
//! Every bar joins one process-wide [`MultiProgress`], so an experiment's bar over its cells
//! stays on screen above the bar of the job running inside it.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Bar,
    Lines,
    /// Nothing at all (library callers and tests that drive a step themselves).
    Quiet,
}

impl Mode {
    /// A bar on a terminal, lines otherwise.
    pub fn detect() -> Self {
        if std::io::stderr().is_terminal() {
            Mode::Bar
        } else {
            Mode::Lines
        }
    }
}

fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// Print a line that stays (above any live bar, so the bar is not torn).
pub fn say(line: &str) {
    if Mode::detect() == Mode::Lines || bars().println(line).is_err() {
        eprintln!("{line}");
    }
}

/// Run `f` (which writes to stdout or stderr itself) with the live bars out of its way.
pub fn suspend<R>(f: impl FnOnce() -> R) -> R {
    bars().suspend(f)
}

/// One job's progress over `len` units (scenes, demonstrations, samples, cells).
pub struct Progress {
    mode: Mode,
    label: String,
    unit: &'static str,
    len: u64,
    every: u64,
    done: AtomicU64,
    bar: Option<ProgressBar>,
}

impl Progress {
    /// Progress of `label` over `len` units, shown as [`Mode::detect`] says; lines every tenth.
    pub fn new(label: impl Into<String>, len: u64, unit: &'static str) -> Self {
        Self::with_mode(Mode::detect(), label, len, unit)
    }

    pub fn with_mode(mode: Mode, label: impl Into<String>, len: u64, unit: &'static str) -> Self {
        let label = label.into();
        let bar = (mode == Mode::Bar).then(|| {
            let style = ProgressStyle::with_template(&format!(
                "{label} [{{bar:30}}] {{pos}}/{{len}} {unit}, {{per_sec}}, {{eta}} left {{msg}}"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
            bars().add(ProgressBar::new(len).with_style(style))
        });
        Self {
            mode,
            label,
            unit,
            len,
            every: len.div_ceil(10).max(1),
            done: AtomicU64::new(0),
            bar,
        }
    }

    /// Progress that shows nothing.
    pub fn quiet() -> Self {
        Self::with_mode(Mode::Quiet, "", 0, "")
    }

    /// Print a line every `every` units instead of every tenth of the job (`len`: only at the end).
    pub fn lines_every(mut self, every: u64) -> Self {
        self.every = every.max(1);
        self
    }

    /// `n` more units done (from any thread).
    pub fn inc(&self, n: u64) {
        let before = self.done.fetch_add(n, Ordering::Relaxed);
        self.advanced(before, before + n);
    }

    /// `pos` units done in all.
    pub fn set_position(&self, pos: u64) {
        let before = self.done.swap(pos, Ordering::Relaxed);
        self.advanced(before, pos);
    }

    fn advanced(&self, before: u64, after: u64) {
        match (&self.bar, self.mode) {
            (Some(bar), _) => bar.set_position(after),
            (None, Mode::Lines) => {
                if let Some(line) = self.line(before, after) {
                    eprintln!("{line}");
                }
            }
            (None, _) => {}
        }
    }

    /// The line a log gets when the count moves from `before` to `after`: when it crosses a
    /// multiple of `every`, short of the end (the end has [`Progress::finish`]'s line).
    fn line(&self, before: u64, after: u64) -> Option<String> {
        (after / self.every > before / self.every && after < self.len)
            .then(|| format!("{}: {after}/{} {}", self.label, self.len, self.unit))
    }

    /// A live detail beside the bar (the last batch's loss); logs do not get it.
    pub fn message(&self, msg: String) {
        if let Some(bar) = &self.bar {
            bar.set_message(msg);
        }
    }

    /// End the job with a line that stays: "`label`: `summary`".
    pub fn finish(&self, summary: &str) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
            bars().remove(bar);
        }
        if self.mode != Mode::Quiet {
            say(&format!("{}: {summary}", self.label));
        }
    }
}

impl Drop for Progress {
    /// A job that fails midway leaves no half-drawn bar behind.
    fn drop(&mut self) {
        if let Some(bar) = &self.bar {
            if !bar.is_finished() {
                bar.finish_and_clear();
                bars().remove(bar);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(p: &Progress, steps: &[u64]) -> Vec<String> {
        let mut before = 0;
        let mut out = Vec::new();
        for &s in steps {
            out.extend(p.line(before, s));
            before = s;
        }
        out
    }

    #[test]
    fn a_log_gets_a_line_each_tenth_and_none_at_the_end() {
        let p = Progress::with_mode(Mode::Lines, "eval", 50, "scenes");
        let got = lines(&p, &(1..=50).collect::<Vec<_>>());
        assert_eq!(got.len(), 9, "{got:?}");
        assert_eq!(got[0], "eval: 5/50 scenes");
        assert_eq!(got[8], "eval: 45/50 scenes");
    }

    #[test]
    fn jumps_across_several_multiples_give_one_line() {
        let p = Progress::with_mode(Mode::Lines, "data gen", 1000, "demos").lines_every(100);
        assert_eq!(lines(&p, &[50, 350, 360]), ["data gen: 350/1000 demos"]);
    }

    #[test]
    fn every_len_means_only_the_finish_line() {
        let p = Progress::with_mode(Mode::Lines, "epoch 1/3", 64, "samples").lines_every(64);
        assert!(lines(&p, &[16, 32, 48, 64]).is_empty());
    }

    #[test]
    fn counts_from_many_threads_add_up() {
        let p = Progress::with_mode(Mode::Lines, "t", 1000, "x").lines_every(1000);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| (0..250).for_each(|_| p.inc(1)));
            }
        });
        assert_eq!(p.done.load(Ordering::Relaxed), 1000);
    }
}
