//! `bidirnet fuse`: a scene classifier's and an object detector's scores, read from CSV, fused
//! through the thesis' association (Algorithms 1 and 2); writes the predictions and Table 2.
//! The file formats and the averaging are documented in [`bidirnet::fusion::scores`].

use anyhow::{Context, Result};
use bidirnet::fusion::bam::{Association, DEFAULT_TOP_K};
use bidirnet::fusion::scores::{evaluate, FusionInputs};
use bidirnet::io::{write_atomic, write_json};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct FuseArgs {
    /// Scene scores: header `id,<scene 1>,...`, one row of scores per sample.
    #[arg(long)]
    scene_scores: PathBuf,
    /// Object scores: header `id,<object 1>,...`, one row of scores per sample.
    #[arg(long)]
    object_scores: PathBuf,
    /// True scenes of the test samples: header `id,scene`.
    #[arg(long)]
    labels: PathBuf,
    /// Build the association (Algorithm 1) from these training labels: header
    /// `id,scene,objects`, objects `;`-separated.
    #[arg(
        long,
        conflicts_with = "association",
        required_unless_present = "association"
    )]
    train_labels: Option<PathBuf>,
    /// Load the association from JSON (as written by --save-association).
    #[arg(long)]
    association: Option<PathBuf>,
    /// Write the association used as JSON here.
    #[arg(long)]
    save_association: Option<PathBuf>,
    /// Scene candidates kept by Algorithm 2 (the thesis' max3).
    #[arg(long, default_value_t = DEFAULT_TOP_K)]
    top_k: usize,
    /// Output folder: predictions.csv, table2.json, table2.md.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: FuseArgs) -> Result<()> {
    if a.top_k == 0 {
        anyhow::bail!("--top-k must be at least 1");
    }
    bidirnet::io::prepare_out(&a.out, &[])?;
    if let Some(p) = &a.save_association {
        let inputs = [&a.scene_scores, &a.object_scores, &a.labels];
        let given = a.train_labels.iter().chain(&a.association);
        let inputs: Vec<&std::path::Path> = inputs
            .into_iter()
            .chain(given)
            .map(|p| p.as_path())
            .collect();
        bidirnet::io::prepare_out_file(p, &inputs)?;
    }
    let inputs = FusionInputs::read(&a.scene_scores, &a.object_scores, &a.labels)?;
    let assoc = match (&a.train_labels, &a.association) {
        (Some(t), _) => inputs.build_association(t)?,
        (None, Some(m)) => {
            let assoc = Association::load_json(m)?;
            inputs.check_association(&assoc, m)?;
            assoc
        }
        (None, None) => anyhow::bail!("give --train-labels or --association"),
    };
    if let Some(p) = &a.save_association {
        assoc.save_json(p)?;
    }
    let outcome = evaluate(&inputs, &assoc, a.top_k)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create the folder", a.out.display()))?;
    write_atomic(
        &a.out.join("predictions.csv"),
        outcome.predictions_csv().as_bytes(),
    )?;
    write_json(&a.out.join("table2.json"), &outcome.table2)?;
    let md = outcome.table2.to_markdown();
    write_atomic(&a.out.join("table2.md"), md.as_bytes())?;
    print!("{md}");
    println!("wrote {}", a.out.display());
    Ok(())
}
