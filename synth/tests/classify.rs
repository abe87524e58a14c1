//! A nearest-clean-template classifier (Pearson correlation with the nine clean drawings) as a
//! yardstick for the noise levels: the thesis' training noise (Figures 5 and 6) should leave
//! the classes easy, its "excessive" test noise (Figures 7 and 8) should make a single
//! classifier err visibly while staying above chance (1/9).

use synth::{clean_pattern, generate_poc_seeded, Canvas, PocConfig, Sample, Shape};

/// Pearson correlation of two equally long vectors (0 if either is constant).
fn correlation(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let mb = b.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (dx, dy) = (f64::from(x) - ma, f64::from(y) - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa == 0.0 || sbb == 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Fraction of `samples` whose most correlated template has their label.
fn accuracy(samples: &[Sample], templates: &[Canvas]) -> f64 {
    let correct = samples
        .iter()
        .filter(|s| {
            let x = s.pixels_f32();
            let best = (0..templates.len())
                .max_by(|&i, &j| {
                    let ci = correlation(&x, &templates[i].pixels);
                    let cj = correlation(&x, &templates[j].pixels);
                    ci.total_cmp(&cj)
                })
                .unwrap();
            best == s.label
        })
        .count();
    correct as f64 / samples.len() as f64
}

#[test]
fn template_classifier_is_near_perfect_on_train_noise_and_worse_on_test_noise() {
    let cfg = PocConfig::default();
    let data = generate_poc_seeded(&cfg, 2017).unwrap();
    let shape_t: Vec<Canvas> = Shape::ALL.iter().map(|s| s.clean(cfg.size)).collect();
    let pattern_t: Vec<Canvas> = (0..9).map(|k| clean_pattern(cfg.size, k)).collect();
    let st = accuracy(&data.shapes_train, &shape_t);
    let ss = accuracy(&data.shapes_test, &shape_t);
    let pt = accuracy(&data.patterns_train, &pattern_t);
    let ps = accuracy(&data.patterns_test, &pattern_t);
    println!("template classifier, default PocConfig, seed 2017:");
    println!("  shapes   train {st:.3}  test {ss:.3}");
    println!("  patterns train {pt:.3}  test {ps:.3}");
    // Loose bounds from the brief: near perfect on training noise, above chance (1/9 ≈ 0.11,
    // with a margin) on test noise.
    assert!(st > 0.9, "shapes train accuracy {st}");
    assert!(pt > 0.9, "patterns train accuracy {pt}");
    assert!(ss > 0.3, "shapes test accuracy {ss}");
    assert!(ps > 0.3, "patterns test accuracy {ps}");
}
