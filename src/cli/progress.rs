//! Progress on stderr: one bar per training stage with iteration, loss and ETA; silent with
//! `--quiet`.

use bidirnet::optim::Progress;
use bidirnet::train::{StageReport, TrainObserver};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Draws a bar per stage (or nothing when quiet); prefixes stage names with `context`.
pub struct Bars {
    quiet: bool,
    context: String,
    bar: Option<ProgressBar>,
}

impl Bars {
    pub fn new(quiet: bool, context: &str) -> Self {
        Self {
            quiet,
            context: context.to_string(),
            bar: None,
        }
    }
    /// A one-line message (suppressed when quiet).
    pub fn note(&self, text: &str) {
        if !self.quiet {
            eprintln!("{text}");
        }
    }
}

impl TrainObserver for Bars {
    fn stage_start(&mut self, stage: &str, max_iterations: usize) {
        if self.quiet {
            return;
        }
        let bar = ProgressBar::with_draw_target(Some(max_iterations as u64), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>28} [{bar:30}] {pos}/{len} {msg} ETA {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        let prefix = if self.context.is_empty() { stage.to_string() } else { format!("{} {stage}", self.context) };
        bar.set_prefix(prefix);
        self.bar = Some(bar);
    }
    fn iteration(&mut self, _stage: &str, p: &Progress) {
        if let Some(bar) = &self.bar {
            bar.set_position(p.iteration as u64);
            bar.set_message(format!("loss {:.6}", p.cost));
        }
    }
    fn stage_end(&mut self, _stage: &str, r: &StageReport) {
        if let Some(bar) = self.bar.take() {
            bar.finish_with_message(format!(
                "loss {:.6} ({:?}, {:.1} s)",
                r.optimization.final_cost, r.optimization.stop, r.seconds
            ));
        }
    }
}
