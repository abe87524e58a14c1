//! `bidirnet viz`: figures of a saved model.

use anyhow::Result;
use bidirnet::data::model_io::Model;
use bidirnet::experiments::figures;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct VizArgs {
    #[command(subcommand)]
    what: VizCommand,
}

#[derive(Subcommand, Debug)]
enum VizCommand {
    /// The learned features of auto-encoder K as a grid of tiles (MATLAB's `plotWeights`).
    Weights {
        /// Model directory.
        #[arg(long)]
        model: PathBuf,
        /// Auto-encoder layer, 1 = the one on the input.
        #[arg(long, default_value_t = 1)]
        layer: usize,
        /// Show at most this many hidden units.
        #[arg(long, default_value_t = 100)]
        max_units: usize,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        resources: super::Resources,
    },
}

pub fn run(a: VizArgs) -> Result<()> {
    match a.what {
        VizCommand::Weights {
            model,
            layer,
            max_units,
            out,
            resources,
        } => {
            resources.apply()?;
            bidirnet::io::prepare_out_file(&out, &[&model])?;
            let m = Model::<f32>::load(&model)?;
            figures::weights(&m, layer, max_units, &out)?;
            outln!("wrote {}", out.display());
            Ok(())
        }
    }
}
