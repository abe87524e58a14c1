//! Progress on stderr: one bar per training stage with iteration, loss and ETA when stderr is
//! a terminal, one line per stage otherwise (logs, CI); nothing with `--quiet`.

use bidirnet::experiments::Observer;
use bidirnet::optim::Progress;
use bidirnet::training::train::{StageReport, TrainObserver};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// Draws a bar per stage (or plain lines, or nothing); prefixes stage names with `context`.
pub struct Bars {
    quiet: bool,
    terminal: bool,
    context: String,
    bar: Option<ProgressBar>,
    /// When the current counted stage ([`TrainObserver::items`]) started.
    items_start: Option<std::time::Instant>,
    /// Without a terminal: when the current stage started and when a line was last printed.
    stage_clock: Option<(std::time::Instant, std::time::Instant)>,
}

/// Seconds between two progress lines when stderr is not a terminal.
const LINE_EVERY: f64 = 30.0;

impl Bars {
    /// Without a terminal, a line every [`LINE_EVERY`] seconds: `done` of `total` and the ETA
    /// at the stage's mean rate so far.
    fn line(&mut self, stage: &str, done: usize, total: usize, what: &str) {
        if self.quiet || self.terminal {
            return;
        }
        let Some((start, last)) = self.stage_clock else {
            return;
        };
        if last.elapsed().as_secs_f64() < LINE_EVERY || done == 0 || done >= total {
            return;
        }
        let spent = start.elapsed().as_secs_f64();
        let eta = spent / done as f64 * (total - done) as f64;
        eprintln!(
            "{}: {done}/{total}{what} ({:.1}/s), {spent:.0} s, ETA {eta:.0} s",
            self.label(stage),
            done as f64 / spent.max(1e-9)
        );
        self.stage_clock = Some((start, std::time::Instant::now()));
    }
}

impl Bars {
    pub fn new(quiet: bool, context: &str) -> Self {
        Self {
            quiet,
            terminal: std::io::stderr().is_terminal(),
            context: context.to_string(),
            bar: None,
            items_start: None,
            stage_clock: None,
        }
    }
    fn label(&self, stage: &str) -> String {
        if self.context.is_empty() {
            stage.to_string()
        } else {
            format!("{} {stage}", self.context)
        }
    }
}

impl TrainObserver for Bars {
    fn stage_start(&mut self, stage: &str, max_iterations: usize) {
        let now = std::time::Instant::now();
        self.stage_clock = Some((now, now));
        if self.quiet || !self.terminal {
            return;
        }
        let bar = ProgressBar::with_draw_target(
            Some(max_iterations as u64),
            ProgressDrawTarget::stderr(),
        );
        bar.set_style(
            ProgressStyle::with_template("{prefix:>28} [{bar:30}] {pos}/{len} {msg} ETA {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(self.label(stage));
        self.bar = Some(bar);
    }
    fn iteration(&mut self, stage: &str, p: &Progress) {
        if let Some(bar) = &self.bar {
            bar.set_position(p.iteration as u64);
            bar.set_message(format!("loss {:.6}", p.cost));
        }
        let loss = format!(" iterations, loss {:.6}", p.cost);
        self.line(stage, p.iteration, p.max_iterations, &loss);
    }
    fn items(&mut self, stage: &str, done: usize, total: usize) {
        if self.quiet {
            return;
        }
        if done == 0 {
            let now = std::time::Instant::now();
            self.items_start = Some(now);
            self.stage_clock = Some((now, now));
            if self.terminal {
                let bar =
                    ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
                bar.set_style(
                    ProgressStyle::with_template(
                        "{prefix:>28} [{bar:30}] {pos}/{len} {per_sec} ETA {eta}",
                    )
                    .expect("valid template")
                    .progress_chars("=> "),
                );
                bar.set_prefix(self.label(stage));
                self.bar = Some(bar);
            }
            return;
        }
        if let Some(bar) = &self.bar {
            bar.set_position(done as u64);
        }
        self.line(stage, done, total, " images");
        if done == total {
            let seconds = self.items_start.map_or(0.0, |t| t.elapsed().as_secs_f64());
            let summary = format!(
                "{total} in {seconds:.1} s ({:.0}/s)",
                total as f64 / seconds.max(1e-9)
            );
            match self.bar.take() {
                Some(bar) => bar.finish_with_message(summary),
                None => eprintln!("{}: {summary}", self.label(stage)),
            }
        }
    }
    fn stage_end(&mut self, stage: &str, r: &StageReport) {
        let o = &r.optimization;
        let summary = format!(
            "loss {:.6} after {} iterations ({:?}, {:.1} s)",
            o.final_cost, o.iterations, o.stop, r.seconds
        );
        match self.bar.take() {
            Some(bar) => bar.finish_with_message(summary),
            None if !self.quiet => eprintln!("{}: {summary}", self.label(stage)),
            None => {}
        }
    }
}

impl Observer for Bars {
    fn network(&mut self, network: &str) {
        self.context = network.to_string();
    }
    /// A one-line message (suppressed when quiet).
    fn note(&mut self, text: &str) {
        if !self.quiet {
            eprintln!("{text}");
        }
    }
    /// A warning, shown even when quiet.
    fn warning(&mut self, text: &str) {
        eprintln!("{text}");
    }
}
