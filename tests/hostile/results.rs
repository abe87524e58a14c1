//! Results folders (issue #35, round four): every command that writes several files into one
//! `--out` folder (`poc`, `office`, `detector`, `rooms`, `reproduce`, `fuse`, `synth`) writes
//! them aside and swaps the folder in whole. A run that fails half-way leaves the earlier
//! run's folder as it was, byte for byte, and no stage beside it.
//!
//! Each case: a first run, then a folder put where a file that the next run writes late
//! goes, then a second run (another seed), which fails on it. Every case fails on the old
//! binary, which had replaced the earlier files one by one before it reached that one.

use crate::common::{refused, run, s};
use crate::folders::{no_stage_left, snapshot, succeeded};
use std::fs;
use std::path::Path;

/// Runs `args` + `--seed 1` into `out`, blocks `late` (a file under `out`) with a folder,
/// runs `args` + `--seed 5` and checks that it fails on `late` and leaves `out` whole.
fn fails_half_way_and_leaves(out: &Path, late: &str, args: &[&str]) {
    let with_seed = |seed: &'static str| {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--seed", seed]);
        run(&a)
    };
    succeeded(&with_seed("1"));
    let blocked = out.join(late);
    match blocked.is_dir() {
        true => {}
        false => {
            let _ = fs::remove_file(&blocked);
            fs::create_dir_all(&blocked).unwrap();
        }
    }
    let before = snapshot(out);
    let o = with_seed("5");
    let name = Path::new(late).file_name().unwrap().to_str().unwrap();
    refused(&o, &[name]);
    let err = String::from_utf8_lossy(&o.stderr);
    let stage = format!(".{}.tmp", out.file_name().unwrap().to_str().unwrap());
    assert!(
        !err.contains(&stage),
        "{args:?}: the error names the stage: {err}"
    );
    let after = snapshot(out);
    // The checkpoints of `--checkpoint-every` are the run's, to resume from: not results.
    let checkpoint = |k: &&std::path::PathBuf| k.ends_with("checkpoint.safetensors");
    let changed: std::collections::BTreeSet<_> = (before.keys().chain(after.keys()))
        .filter(|k| !checkpoint(k) && before.get(*k) != after.get(*k))
        .collect();
    assert!(
        changed.is_empty(),
        "{args:?}: the failed run changed the earlier folder: {changed:?}"
    );
    no_stage_left(out.parent().unwrap());
}

#[test]
fn poc_and_office_that_fail_half_way_leave_the_earlier_results_whole() {
    let dir = tempfile::tempdir().unwrap();
    let poc = dir.path().join("poc");
    let args = ["poc", "--quick", "--quiet", "--out", s(&poc)];
    fails_half_way_and_leaves(&poc, "summary.json", &args);
    // With checkpoints too: they are the run's to resume from, not results.
    let office = dir.path().join("office");
    let args = [
        "office",
        "--quick",
        "--quiet",
        "--checkpoint-every",
        "1",
        "--out",
        s(&office),
    ];
    fails_half_way_and_leaves(&office, "localizer.json", &args);
    // The failed run's checkpoints are where `--resume` looks; it finishes the run, and
    // deletes them.
    let checkpoint = office.join("model/checkpoint.safetensors");
    assert!(checkpoint.is_file(), "no checkpoint to resume from");
    fs::remove_dir(office.join("localizer.json")).unwrap();
    let mut resume = args.to_vec();
    resume.extend_from_slice(&["--seed", "5", "--resume"]);
    succeeded(&run(&resume));
    assert!(office.join("localizer.json").is_file() && !checkpoint.exists());
    no_stage_left(dir.path());
}

#[test]
fn a_reproduction_that_fails_half_way_leaves_every_earlier_experiment_whole() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let args = [
        "reproduce",
        "--quick",
        "--quiet",
        "--no-cifar",
        "--out",
        s(&out),
    ];
    fails_half_way_and_leaves(&out, "REPORT.html", &args);
    // A sub-run's own late file: the experiments before it are not replaced either.
    fs::remove_dir(out.join("REPORT.html")).unwrap();
    let args = [
        "reproduce",
        "--quick",
        "--quiet",
        "--no-cifar",
        "--out",
        s(&out),
    ];
    fails_half_way_and_leaves(&out, "office_conv/localizer.json", &args);
}

#[test]
fn a_detector_that_fails_half_way_leaves_the_earlier_results_whole() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let cfg = dir.path().join("exp.toml");
    fs::write(&cfg, crate::tiny_detector(&data, "4", "4", "20")).unwrap();
    let out = dir.path().join("det");
    let args = [
        "detector",
        "--config",
        s(&cfg),
        "--data",
        s(&data),
        "--out",
        s(&out),
        "--quiet",
    ];
    fails_half_way_and_leaves(&out, "report.json", &args);
}

#[test]
fn fuse_and_synth_that_fail_half_way_leave_the_earlier_folder_whole() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let train = write(
        "train.csv",
        "id,scene,objects\nt1,kitchen,cup\nt2,office,monitor\n",
    );
    let scenes = write("s.csv", "id,kitchen,office\ns1,0.7,0.3\ns2,0.4,0.6\n");
    let objects = write("o.csv", "id,cup,monitor\ns1,0.9,0.1\ns2,0.2,0.8\n");
    let labels = write("l.csv", "id,scene\ns1,kitchen\ns2,office\n");
    let fused = dir.path().join("fused");
    let args = [
        "fuse",
        "--scene-scores",
        &scenes,
        "--object-scores",
        &objects,
        "--labels",
        &labels,
        "--train-labels",
        &train,
        "--out",
        s(&fused),
    ];
    // fuse has no seed: the second run reads other scores.
    let first = run(&args);
    succeeded(&first);
    fs::remove_file(fused.join("table2.md")).unwrap();
    fs::create_dir(fused.join("table2.md")).unwrap();
    let before = snapshot(&fused);
    write("s.csv", "id,kitchen,office\ns1,0.2,0.8\ns2,0.9,0.1\n");
    refused(&run(&args), &["table2.md"]);
    assert!(
        snapshot(&fused) == before,
        "the earlier fuse results changed"
    );
    no_stage_left(dir.path());

    let synth = dir.path().join("synth");
    let args = [
        "synth",
        "--what",
        "poc",
        "--train-per-class",
        "1",
        "--test-per-class",
        "1",
        "--out",
        s(&synth),
    ];
    fails_half_way_and_leaves(&synth, "patterns/test/vertical_slabs/0000.png", &args);
}

/// The IKEA photos of the development data, or `None` (the test is then skipped).
fn ikea() -> Option<std::path::PathBuf> {
    let ikea = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ikea");
    let there = ikea.join("room_scenes.json").is_file() && ikea.join("chair").is_dir();
    if !there {
        eprintln!(
            "skipped: {} is absent (development data only)",
            ikea.display()
        );
    }
    there.then_some(ikea)
}

#[test]
fn rooms_that_fail_half_way_leave_the_earlier_results_whole() {
    let Some(ikea) = ikea() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rooms");
    let args = [
        "rooms",
        "--data",
        s(&ikea),
        "--quick",
        "--quiet",
        "--out",
        s(&out),
    ];
    fails_half_way_and_leaves(&out, "TABLE2.md", &args);
}
