//! A sweep's progress on stderr: a bar on a terminal, plain lines otherwise (a sweep run from
//! a script or a batch job shows where it is in its log), nothing for a library caller.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// At most one progress line per this interval (and one per tenth of the runs).
const LINE_INTERVAL: Duration = Duration::from_secs(5);

/// Where progress goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Show {
    Nothing,
    /// An indicatif bar or spinner (stderr is a terminal).
    Bar,
    /// One line per step (stderr is a file or a pipe).
    Lines,
}

impl Show {
    /// `wanted`: the command line asked for progress; its form follows what stderr is.
    pub fn of(wanted: bool) -> Show {
        if !wanted {
            Show::Nothing
        } else if std::io::stderr().is_terminal() {
            Show::Bar
        } else {
            Show::Lines
        }
    }

    /// A line on stderr in the `Lines` form (a closed stderr is not an error of the sweep).
    pub fn line(self, text: &str) {
        if self == Show::Lines {
            let _ = writeln!(std::io::stderr(), "sweep: {text}");
        }
    }

    /// A spinner for a step of unknown length (`Bar`), or a line saying it starts (`Lines`).
    pub fn step(self, msg: &str) -> ProgressBar {
        match self {
            Show::Bar => {
                let pb = ProgressBar::new_spinner();
                pb.set_style(ProgressStyle::with_template("{spinner} {msg} ({elapsed})").unwrap());
                pb.set_message(msg.to_string());
                pb.enable_steady_tick(Duration::from_millis(120));
                pb
            }
            Show::Lines => {
                self.line(msg);
                ProgressBar::hidden()
            }
            Show::Nothing => ProgressBar::hidden(),
        }
    }
}

/// Progress over the runs of a sweep.
pub struct RunProgress {
    show: Show,
    bar: ProgressBar,
    total: u64,
    done: AtomicU64,
    start: Instant,
    /// When the last line was printed, and the tenth of the runs it was in.
    last: Mutex<(Instant, u64)>,
}

impl RunProgress {
    pub fn new(show: Show, total: usize) -> RunProgress {
        let bar = if show == Show::Bar {
            let pb = ProgressBar::new(total as u64);
            pb.set_style(
                ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} runs  {elapsed_precise} (eta {eta})  {msg}",
                )
                .unwrap(),
            );
            pb.enable_steady_tick(Duration::from_millis(200));
            pb
        } else {
            ProgressBar::hidden()
        };
        let start = Instant::now();
        RunProgress {
            show,
            bar,
            total: total as u64,
            done: AtomicU64::new(0),
            start,
            last: Mutex::new((start, 0)),
        }
    }

    /// One run finished (`what`: its overrides).
    pub fn finished(&self, what: &str) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        self.bar.set_message(what.to_string());
        self.bar.inc(1);
        if self.show != Show::Lines {
            return;
        }
        let tenth = done * 10 / self.total.max(1);
        let now = Instant::now();
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if done < self.total && tenth == last.1 && now - last.0 < LINE_INTERVAL {
            return;
        }
        *last = (now, tenth);
        let elapsed = (now - self.start).as_secs_f64();
        let eta = elapsed / done as f64 * (self.total - done) as f64;
        self.show.line(&format!(
            "{done}/{} runs, {elapsed:.1} s, eta {eta:.0} s (last: {what})",
            self.total
        ));
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
