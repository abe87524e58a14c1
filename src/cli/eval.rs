//! `bidirnet eval`: a saved model on labelled data — confusion matrix, per-class table, JSON
//! (the work: [`bidirnet::experiments::evaluate`]).

use super::progress::Bars;
use super::Resources;
use anyhow::Result;
use bidirnet::experiments::evaluate::{self, Evaluation};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Model directory written by `bidirnet train`.
    #[arg(long)]
    model: PathBuf,
    /// Labelled data: an image folder or an IDX images file.
    #[arg(long)]
    data: PathBuf,
    /// IDX labels file for --data.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Write the evaluation as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also draw the confusion matrix as a PNG here.
    #[arg(long)]
    png: Option<PathBuf>,
    #[command(flatten)]
    resources: Resources,
}

pub fn run(a: EvalArgs) -> Result<()> {
    a.resources.apply()?;
    let evaluation = Evaluation {
        model: a.model,
        data: a.data,
        labels: a.labels,
        json: a.json,
        png: a.png,
    };
    let cm = evaluate::run(&evaluation, &mut Bars::new(false, ""))?;
    // The table opens with the accuracy and the number of examples.
    out!("{}", cm.to_markdown());
    Ok(())
}
