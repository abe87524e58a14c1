//! `bidirnet synth`: the built-in data written as image folders — the proof-of-concept shapes
//! and patterns (with the noise and sizes of the proof-of-concept experiment config), the
//! office objects, or office scenes with ground-truth boxes.

use anyhow::{Context, Result};
use bidirnet::experiments::config_or as experiment_or;
use bidirnet::experiments::office::OfficeExperiment;
use bidirnet::experiments::poc::PocExperiment;
use clap::{Args, ValueEnum};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum What {
    /// <out>/shapes/{train,test}/<class>/, <out>/patterns/{train,test}/<class>/ (Figures 5–8).
    Poc,
    /// <out>/<class>/ with the 8 office classes (Figure 12).
    Office,
    /// <out>/scene_NNNN.png and <out>/scenes.json (boxes of the office objects in each).
    Scenes,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Which data to write.
    #[arg(long, value_enum, default_value = "poc")]
    what: What,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    resources: super::Resources,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Training images per class (poc), images per class (office).
    #[arg(long)]
    train_per_class: Option<usize>,
    /// Test images per class (poc).
    #[arg(long)]
    test_per_class: Option<usize>,
    /// Number of scenes (scenes).
    #[arg(long, default_value_t = 50)]
    scenes: usize,
    /// Scene size, WIDTHxHEIGHT (scenes).
    #[arg(long, default_value = "320x240")]
    scene_size: String,
    /// Take the data tables of this experiment config instead of the built-in one
    /// (poc: experiments/poc_test1.toml [data]; office and scenes: experiments/office.toml
    /// [data] and [detector.scenes]).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn office_experiment(a: &SynthArgs) -> Result<OfficeExperiment> {
    experiment_or(a.config.as_deref(), OfficeExperiment::builtin)
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once('x')
        .with_context(|| format!("--scene-size '{s}' is not WIDTHxHEIGHT"))?;
    Ok((
        w.parse().with_context(|| format!("bad width in '{s}'"))?,
        h.parse().with_context(|| format!("bad height in '{s}'"))?,
    ))
}

/// Refuses `images` images of `width` × `height` pixels (8-bit, held until written, plus an
/// f32 canvas each while drawn) above the memory limit, before generating any.
fn check_images_memory(images: usize, width: u32, height: u32) -> Result<()> {
    let pixels = u64::from(width).saturating_mul(u64::from(height));
    let bytes = (images as u64)
        .saturating_mul(pixels)
        .saturating_add(pixels * 4 * 2);
    let what = format!("{images} images of {width} × {height} pixels");
    bidirnet::io::check_memory(&what, bytes)?;
    Ok(())
}

pub fn run(a: SynthArgs) -> Result<()> {
    a.resources.apply()?;
    // As `--scenes 0` is: a data set without images of a class is no data set.
    for (flag, n) in [
        ("--train-per-class", a.train_per_class),
        ("--test-per-class", a.test_per_class),
    ] {
        if n == Some(0) {
            anyhow::bail!("{flag} must be at least 1 (0 writes no image of any class)");
        }
    }
    bidirnet::io::prepare_out(&a.out, &[])?;
    bidirnet::io::check_folder_kind(&a.out, bidirnet::io::FolderKind::Results)?;
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    // Written aside and swapped in whole: a run that fails half-way leaves the folder as it was.
    let staged = bidirnet::io::StagedFolder::begin(&a.out, &[])?;
    let out = staged.path().to_path_buf();
    let n = (|| -> Result<usize> {
        Ok(match a.what {
            What::Poc => {
                let mut cfg =
                    experiment_or(a.config.as_deref(), || PocExperiment::builtin(1))?.data;
                cfg.train_per_class = a.train_per_class.unwrap_or(cfg.train_per_class);
                cfg.test_per_class = a.test_per_class.unwrap_or(cfg.test_per_class);
                // Shapes and patterns, 9 classes each, training and test images.
                let images = (cfg.train_per_class.saturating_add(cfg.test_per_class))
                    .saturating_mul(2 * synth::Shape::ALL.len());
                check_images_memory(images, cfg.size, cfg.size)?;
                synth::write_poc(&out, &synth::generate_poc(&cfg, &mut rng)?)?
            }
            What::Office => {
                let mut cfg = office_experiment(&a)?.data.generator;
                cfg.per_class = a.train_per_class.unwrap_or(cfg.per_class);
                let images = cfg.per_class.saturating_mul(synth::OfficeClass::ALL.len());
                check_images_memory(images, cfg.size, cfg.size)?;
                synth::write_office(
                    &out,
                    &cfg,
                    Some(a.seed),
                    &synth::generate_office(&cfg, &mut rng)?,
                )?
            }
            What::Scenes => {
                let (width, height) = parse_size(&a.scene_size)?;
                let cfg = synth::SceneConfig {
                    width,
                    height,
                    ..office_experiment(&a)?.detector.scenes
                };
                check_images_memory(a.scenes, width, height)?;
                synth::write_scenes(&out, &synth::generate_scenes(&cfg, a.scenes, &mut rng)?)?
            }
        })
    })()
    .map_err(|e| staged.rename_error(e))?;
    staged.commit()?;
    outln!("wrote {n} images to {}", a.out.display());
    Ok(())
}
