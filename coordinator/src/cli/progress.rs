//! Progress on stderr: a bar on a terminal and plain lines otherwise for one
//! run ([`RunProgress`]), one line per finished run with the ETA for a sweep
//! ([`SweepProgressBar`]).

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};

use indicatif::{ProgressBar, ProgressStyle};

use crate::run::result::Progress;
use crate::run::rows::IterationRow;
use crate::study::exec::SweepProgress;
use crate::study::store::Row;

/// A run's progress: slots on a bar (on a terminal), a line per iteration.
pub struct RunProgress {
    bar: Option<ProgressBar>,
    done: AtomicU64,
    quiet: bool,
}

impl RunProgress {
    /// Nothing at all with `quiet`; a bar only on a terminal.
    pub fn new(quiet: bool) -> RunProgress {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::new(0);
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:40}] {pos}/{len} slots, eta {eta}",
                )
                .expect("the template is valid")
                .progress_chars("=> "),
            );
            bar
        });
        RunProgress {
            bar,
            done: AtomicU64::new(0),
            quiet,
        }
    }
}

impl Progress for RunProgress {
    fn start(&self, total: u64, _what: &str) {
        if let Some(bar) = &self.bar {
            bar.set_length(total);
        }
    }
    fn advance(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::Relaxed) + n;
        if let Some(bar) = &self.bar {
            bar.set_position(done);
        }
    }
    fn iteration(&self, row: &IterationRow) {
        if self.quiet {
            return;
        }
        let line = format!(
            "iteration {:>4}  evaluations {:>7}  best {:.4}  mean {:.4}  worst {:.4}",
            row.iteration, row.evaluations, row.best_fitness, row.mean_fitness, row.worst_fitness
        );
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }
    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// `s` seconds as `1h 02m`, `3m 20s` or `12 s`.
pub fn duration_text(s: f64) -> String {
    if !s.is_finite() {
        return "?".into();
    }
    let t = s.round() as u64;
    match t {
        0..=99 => format!("{t} s"),
        100..=3599 => format!("{}m {:02}s", t / 60, t % 60),
        _ => format!("{}h {:02}m", t / 3600, t % 3600 / 60),
    }
}

/// A sweep's progress: one line per finished run, with the robot-ticks per
/// second so far and the ETA of the whole sweep from them (from runs, for a
/// function sweep).
pub struct SweepProgressBar {
    quiet: bool,
    todo: AtomicU64,
    done: AtomicU64,
    ticks_todo: AtomicU64,
    ticks_done: AtomicU64,
    started: std::time::Instant,
}

impl SweepProgressBar {
    /// Nothing at all with `quiet`; the clock starts now.
    pub fn new(quiet: bool) -> SweepProgressBar {
        SweepProgressBar {
            quiet,
            todo: AtomicU64::new(0),
            done: AtomicU64::new(0),
            ticks_todo: AtomicU64::new(0),
            ticks_done: AtomicU64::new(0),
            started: std::time::Instant::now(),
        }
    }

    /// Seconds since the sweep started.
    pub fn elapsed(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}

impl SweepProgress for SweepProgressBar {
    fn start(&self, todo: usize, skipped: usize, robot_ticks: u64) {
        self.todo.store(todo as u64, Ordering::Relaxed);
        self.ticks_todo.store(robot_ticks, Ordering::Relaxed);
        if !self.quiet {
            eprintln!(
                "{todo} runs to do ({robot_ticks:.3e} robot-ticks), {skipped} already complete",
                robot_ticks = robot_ticks as f64
            );
        }
    }
    fn finished(&self, row: &Row, robot_ticks: u64) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        let ticks = self.ticks_done.fetch_add(robot_ticks, Ordering::Relaxed) + robot_ticks;
        if self.quiet {
            return;
        }
        let todo = self.todo.load(Ordering::Relaxed);
        let ticks_todo = self.ticks_todo.load(Ordering::Relaxed);
        let elapsed = self.elapsed();
        let (rate, eta) = if ticks_todo > 0 && ticks > 0 {
            let rate = ticks as f64 / elapsed;
            (
                format!(", {rate:.3e} robot-ticks/s"),
                ticks_todo.saturating_sub(ticks) as f64 / rate,
            )
        } else {
            (String::new(), elapsed / done as f64 * (todo - done) as f64)
        };
        eprintln!(
            "[{done}/{todo}] {} run {}: {:.4}  (elapsed {}{rate}, eta {})",
            row.point,
            row.run,
            row.y().unwrap_or(f64::NAN),
            duration_text(elapsed),
            duration_text(eta)
        );
    }
}
