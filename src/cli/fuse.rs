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
    #[command(flatten)]
    resources: super::Resources,
}

/// Refuses, before the association is built, a fusion whose S scenes and O objects (the
/// score files' columns) need more than the memory limit: the association
/// ([`Association::memory_bytes`]), the three methods' S × S confusion matrices, and with
/// `--save-association` its JSON text (at most 25 bytes a number, as pretty JSON writes
/// an f64 and its indentation).
fn check_fusion_memory(inputs: &FusionInputs, save: bool) -> Result<()> {
    let (s, o) = (inputs.scene_names.len(), inputs.object_names.len());
    let entries = Association::memory_bytes(s, o) / 8;
    let confusions = (s as u64).saturating_mul(s as u64).saturating_mul(3 * 8);
    let json = if save { entries.saturating_mul(25) } else { 0 };
    let bytes = (entries.saturating_mul(8))
        .saturating_add(confusions)
        .saturating_add(json);
    let what = format!("fusing {s} scenes with {o} objects");
    bidirnet::io::check_memory(&what, bytes)?;
    Ok(())
}

/// The files `fuse` writes into `--out`.
const OUT_FILES: [&str; 3] = ["predictions.csv", "table2.json", "table2.md"];

pub fn run(a: FuseArgs) -> Result<()> {
    a.resources.apply()?;
    if a.top_k == 0 {
        anyhow::bail!("--top-k must be at least 1");
    }
    bidirnet::io::prepare_out(&a.out, &[])?;
    bidirnet::io::check_folder_kind(&a.out, bidirnet::io::FolderKind::Results)?;
    let written = OUT_FILES.map(|name| a.out.join(name));
    let mut outputs: Vec<(&str, &std::path::Path)> =
        written.iter().map(|p| ("--out", p.as_path())).collect();
    outputs.extend(
        a.save_association
            .as_deref()
            .map(|p| ("--save-association", p)),
    );
    bidirnet::io::distinct_outputs(&outputs)?;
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
    check_fusion_memory(&inputs, a.save_association.is_some())?;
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
    // Written aside and swapped in whole: never new predictions beside an earlier table.
    let staged = bidirnet::io::StagedFolder::begin(&a.out, &[])?;
    let [predictions, table2_json, table2_md] = OUT_FILES.map(|name| staged.path().join(name));
    let md = outcome.table2.to_markdown();
    write_atomic(&predictions, outcome.predictions_csv().as_bytes())
        .and_then(|()| write_json(&table2_json, &outcome.table2))
        .and_then(|()| write_atomic(&table2_md, md.as_bytes()))
        .map_err(|e| staged.renamed(e))?;
    staged.commit()?;
    out!("{md}");
    outln!("wrote {}", a.out.display());
    Ok(())
}
