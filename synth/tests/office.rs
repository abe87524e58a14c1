//! The office objects of section 4.2 (Figure 12): every class draws something inside its
//! box, the variation is real, generation is deterministic, the tree on disk is complete,
//! and a nearest-class-mean classifier finds the classes separable but far from trivial.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use synth::{
    draw_object, generate_office_seeded, render_object, write_office, Canvas, NoiseConfig,
    OfficeClass, OfficeConfig, Rect, Sample,
};

/// Pixels that differ from the uniform background by more than 2 grey levels (of 255).
fn changed(c: &Canvas, bg: f32) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for y in 0..c.height {
        for x in 0..c.width {
            if (c.get(x, y) - bg).abs() > 2.0 / 255.0 {
                out.push((x, y));
            }
        }
    }
    out
}

/// Each class, drawn into a box on a flat grey canvas, paints a fair part of the box and
/// nothing outside it. The box is the whole 50 × 50 canvas (the training size) or a
/// 120 × 120 box (a large scene object, half of a 240-px scene height) inside 160 × 150.
#[test]
fn every_class_renders_inside_its_box() {
    let cases = [
        (50, 50, Rect::new(0, 0, 50, 50)),
        (160, 150, Rect::new(23, 17, 120, 120)),
    ];
    for (w, h, rect) in cases {
        for class in OfficeClass::ALL {
            for seed in 0..5 {
                let mut c = Canvas::black(w, h);
                c.pixels.fill(0.5);
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                draw_object(&mut c, rect, class, 1.0, &mut rng);
                let px = changed(&c, 0.5);
                // At least 3 % of the box: the thinnest drawing (an outlined table at 60 %
                // of the box) covers about 5 %.
                let area = (rect.w * rect.h) as usize;
                assert!(
                    px.len() * 100 > area * 3,
                    "{class:?} seed {seed}: {} px",
                    px.len()
                );
                for (x, y) in px {
                    assert!(
                        rect.contains(x, y),
                        "{class:?} seed {seed}: ({x}, {y}) outside"
                    );
                }
            }
        }
    }
}

#[test]
fn class_names_and_indices() {
    let names: Vec<_> = OfficeClass::ALL.iter().map(|c| c.name()).collect();
    // Section 4.2's list, in its order.
    let expected = [
        "sink", "stairs", "printer", "fridge", "sofa", "chair", "table", "monitor",
    ];
    assert_eq!(names, expected);
    for (i, c) in OfficeClass::ALL.into_iter().enumerate() {
        assert_eq!(c.index(), i);
        assert_eq!(OfficeClass::from_index(i), Some(c));
        assert_eq!(
            serde_json::to_string(&c).unwrap(),
            format!("\"{}\"", c.name())
        );
    }
}

#[test]
fn samples_vary_and_are_deterministic() {
    let cfg = OfficeConfig {
        per_class: 3,
        ..OfficeConfig::default()
    };
    let a = generate_office_seeded(&cfg, 11).unwrap();
    assert_eq!(a.len(), 24);
    assert_eq!(a, generate_office_seeded(&cfg, 11).unwrap());
    assert_ne!(a, generate_office_seeded(&cfg, 12).unwrap());
    for (k, chunk) in a.chunks(3).enumerate() {
        assert!(chunk.iter().all(|s| s.label == k), "ordered class by class");
        assert_ne!(
            chunk[0].image, chunk[1].image,
            "class {k}: two samples identical"
        );
    }
    // Without noise or clutter, two samples still differ: the drawing itself varies.
    let clean = OfficeConfig {
        noise: NoiseConfig::NONE,
        clutter: 0.0,
        ..cfg.clone()
    };
    for class in OfficeClass::ALL {
        let x = render_object(class, &clean, &mut ChaCha8Rng::seed_from_u64(1));
        let y = render_object(class, &clean, &mut ChaCha8Rng::seed_from_u64(2));
        assert_ne!(x, y, "{class:?}: variation is not real");
    }
    // Sample i of a class does not depend on how many come after it.
    let more = generate_office_seeded(
        &OfficeConfig {
            per_class: 4,
            ..cfg
        },
        11,
    )
    .unwrap();
    assert_eq!(a[0], more[0]);
    assert_eq!(a[3], more[4]);
}

#[test]
fn config_validation_and_serde() {
    assert!(OfficeConfig::default().validate().is_ok());
    let bad = [
        OfficeConfig {
            size: 8,
            ..Default::default()
        },
        OfficeConfig {
            clutter: 1.5,
            ..Default::default()
        },
        OfficeConfig {
            variation: f64::NAN,
            ..Default::default()
        },
    ];
    for b in bad {
        assert!(b.validate().is_err(), "{b:?}");
    }
    let cfg: OfficeConfig = serde_json::from_str(r#"{"per_class": 7}"#).unwrap();
    assert_eq!(
        cfg,
        OfficeConfig {
            per_class: 7,
            ..Default::default()
        }
    );
    assert!(serde_json::from_str::<OfficeConfig>(r#"{"perclass": 7}"#).is_err());
}

#[test]
fn write_office_tree() {
    let dir = std::env::temp_dir().join(format!("synth-office-{}", std::process::id()));
    let cfg = OfficeConfig {
        per_class: 2,
        ..Default::default()
    };
    let samples = generate_office_seeded(&cfg, 5).unwrap();
    assert_eq!(write_office(&dir, &cfg, Some(5), &samples).unwrap(), 16);
    let back = image::open(dir.join("monitor").join("0001.png"))
        .unwrap()
        .to_luma8();
    assert_eq!(back, samples[15].image);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("office.json")).unwrap()).unwrap();
    assert_eq!(meta["seed"], 5);
    assert_eq!(meta["classes"][4], "sofa");
    assert_eq!(meta["config"]["per_class"], 2);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Euclidean nearest-class-mean accuracy: means from `train`, scored on `test`.
fn nearest_mean_accuracy(train: &[Sample], test: &[Sample]) -> f64 {
    let n = train[0].image.as_raw().len();
    let mut means = vec![vec![0.0f64; n]; 8];
    let mut counts = [0usize; 8];
    for s in train {
        counts[s.label] += 1;
        for (m, &p) in means[s.label].iter_mut().zip(s.image.as_raw()) {
            *m += f64::from(p) / 255.0;
        }
    }
    for (m, &c) in means.iter_mut().zip(&counts) {
        m.iter_mut().for_each(|v| *v /= c as f64);
    }
    let dist = |m: &[f64], s: &Sample| -> f64 {
        m.iter()
            .zip(s.image.as_raw())
            .map(|(a, &b)| (a - f64::from(b) / 255.0).powi(2))
            .sum()
    };
    let correct = test
        .iter()
        .filter(|s| {
            let best = (0..8).min_by(|&i, &j| dist(&means[i], s).total_cmp(&dist(&means[j], s)));
            best == Some(s.label)
        })
        .count();
    correct as f64 / test.len() as f64
}

/// Separable but not trivially: 40 training and 20 test samples per class (the brief's
/// sizes), default config. Chance is 1/8; the band 0.3..0.97 only rules out "near chance"
/// and "trivially separable". The accuracy is printed (run with `--nocapture`).
#[test]
fn nearest_class_mean_is_above_chance_and_below_perfect() {
    let cfg = |n| OfficeConfig {
        per_class: n,
        ..Default::default()
    };
    let train = generate_office_seeded(&cfg(40), 2017).unwrap();
    let test = generate_office_seeded(&cfg(20), 4242).unwrap();
    let acc = nearest_mean_accuracy(&train, &test);
    println!("nearest-class-mean accuracy (40 train / 20 test per class): {acc:.3}");
    assert!(acc > 0.3 && acc < 0.97, "accuracy {acc}");
}
