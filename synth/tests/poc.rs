//! Generation and writing of the proof-of-concept sets (section 4.1, Figures 5–8):
//! determinism, layout, configuration round trips and the image-folder tree.

use std::path::PathBuf;
use synth::{generate_poc, generate_poc_seeded, write_poc, PocConfig, Shape};

fn small() -> PocConfig {
    PocConfig {
        train_per_class: 3,
        test_per_class: 2,
        ..PocConfig::default()
    }
}

#[test]
fn sets_are_ordered_class_by_class_with_the_right_sizes() {
    let d = generate_poc_seeded(&small(), 1).unwrap();
    assert_eq!(d.shapes_train.len(), 27);
    assert_eq!(d.patterns_train.len(), 27);
    assert_eq!(d.shapes_test.len(), 18);
    assert_eq!(d.patterns_test.len(), 18);
    let labels: Vec<usize> = d.shapes_test.iter().map(|s| s.label).collect();
    let expected: Vec<usize> = (0..9).flat_map(|k| [k, k]).collect();
    assert_eq!(labels, expected);
    let s = &d.shapes_train[0];
    assert_eq!(s.image.dimensions(), (50, 50));
    let px = s.pixels_f32();
    assert_eq!(px.len(), 2500);
    assert!(px.iter().all(|v| (0.0..=1.0).contains(v)));
}

#[test]
fn same_seed_same_bytes_different_seed_different() {
    let a = generate_poc_seeded(&small(), 42).unwrap();
    let b = generate_poc_seeded(&small(), 42).unwrap();
    let c = generate_poc_seeded(&small(), 43).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.shapes_train, c.shapes_train);
    assert_ne!(a.patterns_test, c.patterns_test);
    // The caller's RNG drives everything: the same stream gives the same data.
    use rand::SeedableRng;
    let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let x = generate_poc(&small(), &mut r1).unwrap();
    let y = generate_poc(&small(), &mut r2).unwrap();
    assert_eq!(x, y);
    assert_eq!(x.seed, None);
    assert_eq!(a.seed, Some(42));
}

#[test]
fn changing_train_counts_leaves_test_sets_unchanged() {
    let a = generate_poc_seeded(&small(), 7).unwrap();
    let more = PocConfig {
        train_per_class: 5,
        ..small()
    };
    let b = generate_poc_seeded(&more, 7).unwrap();
    assert_eq!(a.shapes_test, b.shapes_test);
    assert_eq!(a.patterns_test, b.patterns_test);
}

#[test]
fn invalid_config_is_rejected() {
    let mut cfg = small();
    cfg.size = 4;
    assert!(generate_poc_seeded(&cfg, 0).is_err());
    let mut cfg = small();
    cfg.jitter.max_scale = -0.1;
    let e = generate_poc_seeded(&cfg, 0).unwrap_err().to_string();
    assert!(e.contains("jitter.max_scale"), "{e}");
}

#[test]
fn config_round_trips_and_rejects_unknown_fields() {
    let cfg = PocConfig::default();
    let text = serde_json::to_string(&cfg).unwrap();
    let back: PocConfig = serde_json::from_str(&text).unwrap();
    assert_eq!(back, cfg);
    // Missing fields take their defaults, so an experiment file may set only what it changes.
    let partial: PocConfig =
        serde_json::from_str(r#"{"train_per_class": 7, "test_noise": {"salt_pepper": 0.5}}"#)
            .unwrap();
    assert_eq!(partial.train_per_class, 7);
    assert_eq!(partial.test_noise.salt_pepper, 0.5);
    assert_eq!(partial.test_per_class, 30);
    assert!(serde_json::from_str::<PocConfig>(r#"{"trian_per_class": 7}"#).is_err());
    assert!(
        serde_json::from_str::<PocConfig>(r#"{"jitter": {"max_shift": 0.1, "skew": 1}}"#).is_err()
    );
}

/// A fresh folder under the system temporary directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let p =
            std::env::temp_dir().join(format!("synth-test-{tag}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// All files under `dir`, relative, sorted.
fn files(dir: &std::path::Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    out.sort();
    out
}

#[test]
fn write_poc_writes_the_image_tree_and_metadata() {
    let tmp = TempDir::new("write");
    let data = generate_poc_seeded(&small(), 11).unwrap();
    let n = write_poc(&tmp.0, &data).unwrap();
    // 9 classes × (3 train + 2 test) × 2 kinds.
    assert_eq!(n, 90);
    let all = files(&tmp.0);
    assert_eq!(all.len(), 91, "90 PNGs and synth.json, no temporaries");
    assert!(all.iter().all(|f| !f.contains(".tmp")));
    for kind in ["shapes", "patterns"] {
        for (split, count) in [("train", 3), ("test", 2)] {
            for s in Shape::ALL {
                for i in 0..count {
                    let f = format!("{kind}/{split}/{}/{i:04}.png", s.name());
                    assert!(all.contains(&f), "missing {f}");
                }
            }
        }
    }
    // The PNGs hold exactly the in-memory bytes.
    let p = tmp.0.join("patterns/test/star/0001.png");
    let img = image::open(&p).unwrap().to_luma8();
    assert_eq!(img, data.patterns_test[8 * 2 + 1].image);
    // synth.json records the seed and the config.
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.0.join("synth.json")).unwrap()).unwrap();
    assert_eq!(meta["seed"], 11);
    assert_eq!(meta["classes"][8], "star");
    let cfg: PocConfig = serde_json::from_value(meta["config"].clone()).unwrap();
    assert_eq!(cfg, small());
    // Writing again over the same tree works (rename replaces).
    assert_eq!(write_poc(&tmp.0, &data).unwrap(), 90);
}

#[test]
fn write_errors_name_the_path() {
    let tmp = TempDir::new("err");
    // A file where a directory is needed.
    let blocker = tmp.0.join("shapes");
    std::fs::write(&blocker, b"not a directory").unwrap();
    let data = generate_poc_seeded(&small(), 1).unwrap();
    let e = write_poc(&tmp.0, &data).unwrap_err().to_string();
    assert!(e.contains("shapes"), "{e}");
}
