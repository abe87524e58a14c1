//! Every experiment of `experiments/` on the built-in data — proof of
//! concept Tests 1 and 2, the office classifier (Table 1) and the localizer timing, and the
//! office classifier and the localizer's detector again on convolutional features (beyond
//! the thesis), and when CIFAR-10's photos are at hand a self-taught row (the same features
//! learned on them without labels and borrowed) — and a
//! `REPORT.md` that puts each of the thesis' results beside ours, with the figures to look at
//! first, and the same as one self-contained page, `REPORT.html`.

use super::front_end::{ConvExperiment, FrontEnd};
use super::localizer::BenchReport;
use super::office::DetectorFeatures;
use super::office::{
    table1_markdown, OfficeExperiment, OfficeInputs, Table1, THESIS_AFTER, THESIS_BEFORE,
};
use super::poc::{PocExperiment, PocSummary};
use super::{office, poc, Observer, RunOptions};
use crate::io::{write_atomic, write_json};
use crate::training::features::FeaturesConfig;
use anyhow::{bail, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where `reproduce` looks for CIFAR-10's training photos when no folder is named: as
/// `rooms`' default `--data`, relative to the working directory (the repository's root).
pub const DEFAULT_CIFAR: &str = "../shared/data/cifar10/train";

/// The CIFAR-10 folder of the self-taught row: `given`, else [`DEFAULT_CIFAR`] when it is
/// there and the run is not `quick` (a quick run stays a smoke test of the built-in data).
pub fn cifar_folder(given: Option<&Path>, quick: bool) -> Option<PathBuf> {
    match given {
        Some(p) => Some(p.to_path_buf()),
        None if !quick && Path::new(DEFAULT_CIFAR).is_dir() => Some(DEFAULT_CIFAR.into()),
        None => None,
    }
}

/// How long one experiment took.
#[derive(Serialize)]
pub struct StageTime {
    pub stage: String,
    pub seconds: f64,
}

/// `report.json`: the numbers of `REPORT.md`.
#[derive(Serialize)]
pub struct Reproduction {
    pub bidirnet_version: String,
    pub seed: u64,
    pub quick: bool,
    pub cores: usize,
    pub cpu: String,
    pub poc: Vec<PocSummary>,
    pub office: Table1,
    /// The same classifier on convolutional features (`office --features conv`):
    /// a row beside the thesis' dense one, not instead of it.
    pub office_conv: Table1,
    /// Its front end (`experiments/conv.toml`'s `[features]`, quick-sized with `--quick`).
    pub office_conv_features: FeaturesConfig,
    pub localizer: Option<BenchReport>,
    /// The localizer with the detector on convolutional features (`[detector] features =
    /// "conv"`, office.toml's `[detector.conv]`), in the `office_conv/` run: a row beside the
    /// thesis' dense detector.
    pub localizer_conv: Option<BenchReport>,
    /// The office classifier on `office_conv`'s features learned without labels on CIFAR-10
    /// photos and borrowed (`self_taught/`): a row beside `office_conv`, the same run
    /// without borrowed features. `null` without a CIFAR-10 folder.
    pub self_taught: Option<SelfTaughtRow>,
    pub stages: Vec<StageTime>,
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

/// The Markdown report.
pub fn report_markdown(r: &Reproduction) -> String {
    let mut s = format!(
        "# bidirnet reproduction of *Modelling of a Bidirectional Network* (2017)\n\n\
         bidirnet {}, seed {}, {}{} cores ({}). Rerun with `bidirnet reproduce{} --seed {}`.\n\n",
        r.bidirnet_version,
        r.seed,
        if r.quick {
            "**quick mode** (tiny data, few iterations: a smoke test, not the result), "
        } else {
            ""
        },
        r.cores,
        r.cpu,
        if r.quick { " --quick" } else { "" },
        r.seed
    );
    s += "## Proof of concept (section 4.1, Figures 10 and 11)\n\n\
          Test accuracy of each network alone and of the bidirectional network fusing them \
          (Algorithm 2, top-3), in both directions. The thesis gives the confusion matrices \
          only; its claim is that the fused result beats both networks.\n\n\
          | test | hidden | shape net | pattern net | fused → shape | fused → pattern | each direction improves | fused beats both | thesis |\n\
          |---|---|---|---|---|---|---|---|---|\n";
    for (p, fig) in r.poc.iter().zip(["Figure 10", "Figure 11"]) {
        s += &format!(
            "| {} | {:?} | {} | {} | {} | {} | {} | {} | fused beats both ({fig}) |\n",
            p.experiment,
            p.hidden_sizes,
            pct(p.shapes_accuracy),
            pct(p.patterns_accuracy),
            pct(p.fused_shapes_accuracy),
            pct(p.fused_patterns_accuracy),
            if p.each_direction_improves {
                "yes"
            } else {
                "no"
            },
            if p.fused_beats_both { "yes" } else { "no" }
        );
    }
    for p in &r.poc {
        s += &format!(
            "\n{}: training images with salt-and-pepper density {} and Gaussian σ {}, test images with density {} and σ {} (samples: `{}/figures/samples_*.png`).\n",
            p.experiment,
            p.train_noise.salt_pepper,
            p.train_noise.gaussian_sigma,
            p.test_noise.salt_pepper,
            p.test_noise.gaussian_sigma,
            if p.experiment.ends_with('1') { "poc1" } else { "poc2" }
        );
    }
    s += "\n## Office-object classifier (section 4.2, Table 1)\n\n";
    s += &format!(
        "| | thesis | bidirnet |\n|---|---|---|\n| accuracy before fine-tuning | {} | {} |\n| accuracy after fine-tuning | {} | {} |\n| training / test images | 2018 / 200 | {} / {} |\n\n",
        pct(THESIS_BEFORE),
        pct(r.office.accuracy_before_finetune),
        pct(THESIS_AFTER),
        pct(r.office.accuracy_after_finetune),
        r.office.training_images,
        r.office.testing_images
    );
    s += &table1_markdown(&r.office);
    s += &conv_markdown(r);
    s += "\n## Randomized block localizer (section 4.2, Figure 14)\n\n";
    match &r.localizer {
        Some(l) => {
            let time = l
                .time_ms
                .as_ref()
                .map_or("no correct detection".to_string(), |t| {
                    format!(
                        "median {:.1} ms (min {:.1}, p90 {:.1}, max {:.1} ms)",
                        t.median, t.min, t.p90, t.max
                    )
                });
            let rate = l.detection_rate.map_or("n/a".to_string(), pct);
            s += &format!(
                "| | thesis | bidirnet |\n|---|---|---|\n| time to find an object (correct detections) | 1 to 13 s | {time} |\n| right class, IoU ≥ 0.5 (every search) | not reported | {rate} of {} searches in {} scenes |\n",
                l.searches,
                l.scenes
            );
        }
        None => s += "not run\n",
    }
    s += &conv_localizer_markdown(r);
    s += &figures_markdown(r);
    s += "\n## Not run here\n\nThe thesis' Table 2 (places helped by objects, chapter 5) needs \
          real room photos: `bidirnet rooms --data ../shared/data/ikea --out results/rooms` runs \
          it on the IKEA rooms (docs/src/experiments/rooms.md); `reproduce` uses built-in \
          data only.\n";
    s += "\n## Time per stage\n\n| stage | seconds |\n|---|---|\n";
    for t in &r.stages {
        s += &format!("| {} | {:.1} |\n", t.stage, t.seconds);
    }
    s
}

/// The office classifier on the thesis' pixels and on convolutional features, side by side.
fn conv_markdown(r: &Reproduction) -> String {
    let (d, c, f) = (&r.office, &r.office_conv, &r.office_conv_features);
    format!(
        "\n### Beyond the thesis: convolutional features\n\n\
         The same data, split and network trained on learned convolutional features \
         (`office --features conv`, `experiments/conv.toml`: {}×{} patches, contrast-normalized \
         and ZCA-whitened, {} features, {}×{} {} pooling) instead of the pixels; results in \
         `office_conv/`, its filters in `office_conv/figures/weights_office_layer1.png`.\n\n\
         | front end | before fine-tuning | after fine-tuning | training / test images |\n\
         |---|---|---|---|\n\
         | pixels (the thesis') | {} | {} | {} / {} |\n\
         | convolutional features | {} | {} | {} / {} |\n{}",
        f.patch_size,
        f.patch_size,
        f.features,
        f.grid,
        f.grid,
        format!("{:?}", f.pooling).to_lowercase(),
        pct(d.accuracy_before_finetune),
        pct(d.accuracy_after_finetune),
        d.training_images,
        d.testing_images,
        pct(c.accuracy_before_finetune),
        pct(c.accuracy_after_finetune),
        c.training_images,
        c.testing_images,
        self_taught_markdown(r)
    )
}

/// The self-taught row under the convolutional one (the same run, its features borrowed
/// from CIFAR-10), and what it was; without CIFAR-10, how to get it.
fn self_taught_markdown(r: &Reproduction) -> String {
    let Some(st) = &r.self_taught else {
        return "\nA self-taught row (the same features learned without labels on CIFAR-10 \
                photos, then borrowed) joins this table when CIFAR-10's training photos are at \
                hand: `bidirnet reproduce --cifar DIR` (by default `../shared/data/cifar10/train` \
                when it is there, except with `--quick`).\n"
            .into();
    };
    let t = &st.office;
    let seconds = st.features.seconds.get("total").copied().unwrap_or(0.0);
    format!(
        "| convolutional features learned on CIFAR-10 photos without labels (self-taught, borrowed) | {} | {} | {} / {} |\n\n\
         Self-taught (Raina et al., ICML 2007): the {} features of the row above learned without \
         labels on {} CIFAR-10 photos of `{}` ({}×{} gray, {:.0} s; sha256 {}…), then borrowed \
         (`office --features-from`): only the classifier is trained here, and the features' \
         standardization fitted on the office images; results in `self_taught/`, the features \
         in `self_taught/features/`.\n",
        pct(t.accuracy_before_finetune),
        pct(t.accuracy_after_finetune),
        t.training_images,
        t.testing_images,
        st.features_config.features,
        st.features.source.images,
        st.cifar,
        st.features.source.image_height,
        st.features.source.image_width,
        seconds,
        st.features.sha256.chars().take(12).collect::<String>()
    )
}

/// The localizer with the thesis' dense detector and with the detector on convolutional
/// features, side by side (the two runs draw the same test scenes).
fn conv_localizer_markdown(r: &Reproduction) -> String {
    let (Some(d), Some(c)) = (&r.localizer, &r.localizer_conv) else {
        return String::new();
    };
    let row = |name: &str, l: &BenchReport| {
        let median = |s: &Option<super::localizer::Spread>| {
            s.as_ref()
                .map_or("n/a".into(), |t| format!("{:.1} ms", t.median))
        };
        format!(
            "| {name} | {} of {} | {} | {} |\n",
            l.detection_rate.map_or("n/a".to_string(), pct),
            l.searches,
            median(&l.time_ms),
            median(&l.time_ms_all)
        )
    };
    format!(
        "\n### Beyond the thesis: the detector on convolutional features\n\n\
         The localizer's detector trained on the same blocks' convolutional features \
         (`[detector] features = \"conv\"`, office.toml's `[detector.conv]`), every block's \
         features read from integral images of the scene's feature maps (`vision::conv_blocks`); \
         results in `office_conv/`, on the same test scenes as `office/`.\n\n\
         | detector | right class, IoU ≥ 0.5 | median time to find (correct) | median time (every search) |\n\
         |---|---|---|---|\n{}{}",
        row("pixels (the thesis')", d),
        row("convolutional features", c)
    )
}

/// The figures a reader looks for first, each with a line on what it shows (paths relative
/// to the results folder, shown inline).
fn figures_markdown(r: &Reproduction) -> String {
    let mut figs: Vec<(String, &str)> = vec![
        ("poc1/confusion_fused_shapes.png".into(), "Test 1: confusion of the bidirectional network, fused → shape (Figure 10); compare `confusion_shapes.png`, the shape network alone"),
        ("poc2/confusion_fused_patterns.png".into(), "Test 2: fused → pattern (Figure 11); `confusion_patterns.png` beside it is the pattern network alone"),
        ("poc1/figures/samples_shapes_test.png".into(), "the noisy test shapes (Figures 5–8): excessive salt-and-pepper and Gaussian noise"),
        ("office/confusion_after_finetune.png".into(), "office classifier after fine-tuning: the confusion behind Table 1"),
        ("office/figure12_samples.png".into(), "office training images per class (Figure 12)"),
        ("office/figures/weights_office_layer1.png".into(), "features learned by the first auto-encoder (UFLDL's `display_network`)"),
        ("office/figures/training_curves_office.png".into(), "loss per iteration of every training stage"),
        ("office/localizer_histogram.png".into(), "time per localizer search, every search counted (the caption says which the report's times count)"),
    ];
    let hit = r
        .localizer
        .as_ref()
        .and_then(|l| l.runs.iter().find(|run| run.correct));
    if let Some(run) = hit {
        let name = format!(
            "office/localized/{}_{}.png",
            run.scene.trim_end_matches(".png"),
            run.target
        );
        figs.insert(
            7,
            (
                name,
                "a search that found its object: the box, class, probability and time (Figure 14)",
            ),
        );
    }
    let mut s = String::from("\n## Figures\n\nEvery figure is a PNG in this folder; these are the ones to look at first.\n\n");
    for (path, what) in figs {
        s += &format!("- [`{path}`]({path}): {what}.\n\n  ![{path}]({path})\n\n");
    }
    s
}

/// `REPORT.html`: the Markdown report as one self-contained page, every image under `out`
/// inlined as a `data:` URI, so that it opens in a browser anywhere.
pub fn report_html(markdown: &str, out: &Path) -> String {
    use base64::Engine as _;
    let mut body = String::new();
    let parser = pulldown_cmark::Parser::new_ext(markdown, pulldown_cmark::Options::ENABLE_TABLES);
    pulldown_cmark::html::push_html(&mut body, parser);
    let mut html = String::with_capacity(body.len());
    let mut rest = body.as_str();
    while let Some(i) = rest.find("<img src=\"") {
        let start = i + "<img src=\"".len();
        let end = rest[start..].find('"').map_or(rest.len(), |e| start + e);
        let src = &rest[start..end];
        html += &rest[..start];
        match std::fs::read(out.join(src)) {
            Ok(bytes) if src.ends_with(".png") && !src.contains("..") => {
                html += "data:image/png;base64,";
                html += &base64::engine::general_purpose::STANDARD.encode(bytes);
            }
            _ => html += src,
        }
        rest = &rest[end..];
    }
    html += rest;
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>bidirnet reproduction</title><style>\
         body{{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:.2em .5em}}\
         img{{max-width:100%;border:1px solid #ddd}}code{{background:#f4f4f4}}\
         </style></head><body>\n{html}</body></html>\n"
    )
}

/// Runs every experiment on the built-in data into `out` (`poc1/`, `poc2/`, `office/`,
/// `office_conv/`) and
/// writes `report.json` and `REPORT.md`. `seed` replaces every experiment's own seed when
/// given; `quick` runs their `[quick]` variants. No self-taught row: [`run_with_cifar`].
pub fn run(
    seed: Option<u64>,
    quick: bool,
    out: &Path,
    obs: &mut dyn Observer,
) -> Result<Reproduction> {
    run_with_cifar(seed, quick, None, out, obs)
}

/// [`run`], and with `cifar` (CIFAR-10's training photos: an image folder or a batch
/// folder) the self-taught row in `self_taught/` ([`self_taught_row`]).
pub fn run_with_cifar(
    seed: Option<u64>,
    quick: bool,
    cifar: Option<&Path>,
    out: &Path,
    obs: &mut dyn Observer,
) -> Result<Reproduction> {
    if let Some(c) = cifar {
        if !c.exists() {
            anyhow::bail!(
                "--cifar {}: no such folder (CIFAR-10's training photos: an image folder or a \
                 folder of its batches)",
                c.display()
            );
        }
    }
    let inputs: Vec<&Path> = cifar.into_iter().collect();
    crate::io::prepare_out(out, &inputs)?;
    crate::io::check_folder_kind(out, crate::io::FolderKind::Results)?;
    // Every results folder of the run, checked before the first experiment starts.
    for dir in [
        out.to_path_buf(),
        out.join("poc1"),
        out.join("poc2"),
        out.join("office"),
        out.join("office_conv"),
        out.join("self_taught"),
    ] {
        super::check_run_mode(&dir, quick)?;
    }
    // Written aside and swapped in whole, every experiment's folder in it (each staged in
    // turn inside): never the new poc1/ beside an earlier report.json.
    super::staged_results(out, |out| run_into(seed, quick, cifar, out, obs))
}

/// [`run_with_cifar`] into the staged folder `out`.
fn run_into(
    seed: Option<u64>,
    quick: bool,
    cifar: Option<&Path>,
    out: &Path,
    obs: &mut dyn Observer,
) -> Result<Reproduction> {
    let mut stages = Vec::new();
    let mut poc = Vec::new();
    for (test, dir) in [(1, "poc1"), (2, "poc2")] {
        let start = Instant::now();
        let mut exp = PocExperiment::builtin(test)?;
        if quick {
            exp = exp.quick();
        }
        let opts = RunOptions {
            quick,
            ..RunOptions::new(seed.unwrap_or(exp.seed), out.join(dir))
        };
        poc.push(poc::run(&exp, &opts, obs)?);
        stages.push(StageTime {
            stage: format!("proof of concept, test {test}"),
            seconds: start.elapsed().as_secs_f64(),
        });
    }
    let start = Instant::now();
    let mut exp = OfficeExperiment::builtin()?;
    if quick {
        exp = exp.quick();
    }
    let inputs = OfficeInputs::builtin(true);
    let opts = RunOptions {
        quick,
        ..RunOptions::new(seed.unwrap_or(exp.seed), out.join("office"))
    };
    let office = office::run(&exp, &inputs, &opts, obs)?;
    stages.push(StageTime {
        stage: "office classifier + localizer".into(),
        seconds: start.elapsed().as_secs_f64(),
    });
    let start = Instant::now();
    ConvExperiment::builtin()?.apply(&mut exp.network, &mut exp.features);
    if quick {
        exp.features = exp.features.quick();
    }
    exp.detector.features = DetectorFeatures::Conv;
    let opts = RunOptions {
        out: out.join("office_conv"),
        ..opts
    };
    let office_conv = office::run(&exp, &inputs, &opts, obs)?;
    stages.push(StageTime {
        stage: "office classifier + localizer, convolutional features".into(),
        seconds: start.elapsed().as_secs_f64(),
    });
    let self_taught = match cifar {
        Some(c) => {
            let start = Instant::now();
            let opts = RunOptions {
                out: out.join("self_taught"),
                ..opts
            };
            let row = self_taught_row(c, &exp, &opts, obs)?;
            stages.push(StageTime {
                stage: "self-taught: features learned on CIFAR-10, office classifier".into(),
                seconds: start.elapsed().as_secs_f64(),
            });
            Some(row)
        }
        None => None,
    };
    let r = Reproduction {
        bidirnet_version: env!("CARGO_PKG_VERSION").into(),
        seed: seed.unwrap_or(1),
        quick,
        cores: rayon::current_num_threads(),
        cpu: crate::kernels::limits::cpu_model(),
        poc,
        office: office.table,
        office_conv: office_conv.table,
        office_conv_features: exp.features,
        localizer: office.localizer,
        localizer_conv: office_conv.localizer,
        self_taught,
        stages,
    };
    write_json(&out.join("report.json"), &r)?;
    let md = report_markdown(&r);
    write_atomic(&out.join("REPORT.md"), md.as_bytes())?;
    write_atomic(&out.join("REPORT.html"), report_html(&md, out).as_bytes())?;
    Ok(r)
}

/// CIFAR-10 photos the self-taught row of `reproduce` learns its features from (drawn with
/// the seed from the whole folder), and their size: CIFAR-10's own 32 × 32, read in gray as
/// the built-in office objects are drawn.
pub const ROW_IMAGES: usize = 10_000;
/// … and with `--quick` (a smoke test of the same code path).
pub const ROW_IMAGES_QUICK: usize = 400;
pub const ROW_SIZE: usize = 32;

/// The self-taught row of `reproduce`: features learned without labels on CIFAR-10 photos,
/// borrowed by the office classifier (Table 1's task, on its built-in images).
#[derive(Clone, Debug, Serialize)]
pub struct SelfTaughtRow {
    /// The CIFAR-10 folder, as given.
    pub cifar: String,
    /// The features learned there (`self_taught/features/report.json`).
    pub features: super::self_taught::FeaturesReport,
    /// Their `[features]`: the office run's own (`experiments/conv.toml`'s).
    pub features_config: FeaturesConfig,
    /// The office classifier on them (`self_taught/table1.json`).
    pub office: office::Table1,
}

/// The self-taught row: the `[features]` of `exp` (an office experiment with convolutional
/// features, the `office_conv` run of `reproduce`) learned without labels on
/// [`ROW_IMAGES`] photos of `cifar` (an image folder or CIFAR-10 batches) into
/// `opts.out/features/`, then borrowed by the same office run (same data, split, network
/// and seed; only the classifier is trained, its features' standardization fitted) into
/// `opts.out`, without the localizer. Its figures stand next to `exp`'s own run: the same
/// run without borrowed features.
pub fn self_taught_row(
    cifar: &Path,
    exp: &office::OfficeExperiment,
    opts: &RunOptions,
    obs: &mut dyn Observer,
) -> Result<SelfTaughtRow> {
    if exp.features.is_dense() {
        bail!("the self-taught row borrows convolutional features: give the office run conv ones");
    }
    let run = super::self_taught::FeaturesRun {
        data: vec![cifar.to_path_buf()],
        size: ROW_SIZE,
        channels: exp.data.channels(),
        max_images: Some(if opts.quick {
            ROW_IMAGES_QUICK
        } else {
            ROW_IMAGES
        }),
        features: FeaturesConfig {
            from: None,
            ..exp.features.clone()
        },
        seed: opts.seed,
    };
    let dir = opts.out.join("features");
    crate::io::prepare_out(&dir, &[cifar])?;
    obs.network("self-taught:");
    obs.note(&format!(
        "{} features learned without labels on {} photos of {}",
        run.features.features,
        run.max_images.unwrap_or(0),
        cifar.display()
    ));
    let features = super::self_taught::learn_features(&run, &dir, obs)?;
    let mut borrowed = exp.clone();
    // Borrowed under the name they have once the run's folder is in place (what the model,
    // its report and the resolved config record), read where they are now.
    let front_end = FrontEnd {
        features_from: Some(crate::io::final_location(&dir)),
        ..FrontEnd::default()
    };
    let applied = front_end.apply_to_network(&mut borrowed.network, &mut borrowed.features)?;
    debug_assert_eq!(applied.channels, Some(exp.data.channels()));
    let inputs = office::OfficeInputs::builtin(false);
    let office = office::run(&borrowed, &inputs, opts, obs)?;
    Ok(SelfTaughtRow {
        cifar: cifar.display().to_string(),
        features,
        features_config: run.features,
        office: office.table,
    })
}
