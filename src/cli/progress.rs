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
}

impl Bars {
    pub fn new(quiet: bool, context: &str) -> Self {
        Self {
            quiet,
            terminal: std::io::stderr().is_terminal(),
            context: context.to_string(),
            bar: None,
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
    fn iteration(&mut self, _stage: &str, p: &Progress) {
        if let Some(bar) = &self.bar {
            bar.set_position(p.iteration as u64);
            bar.set_message(format!("loss {:.6}", p.cost));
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
