//! Salt-and-pepper and Gaussian noise (section 4.1): densities and σ do what they say, and
//! outputs stay in [0, 1].

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use synth::noise::{add_gaussian, add_salt_pepper};
use synth::{Canvas, NoiseConfig, Shape};

/// A uniformly mid-grey canvas: every salt or pepper hit changes it, so the changed fraction
/// is the density itself.
fn grey(side: u32) -> Canvas {
    let mut c = Canvas::black(side, side);
    c.pixels.fill(0.5);
    c
}

#[test]
fn salt_and_pepper_changes_a_fraction_d_of_pixels() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for d in [0.05, 0.3, 0.8] {
        let mut c = grey(200);
        add_salt_pepper(&mut c, d, &mut rng);
        let n = c.pixels.len() as f64;
        let changed = c.pixels.iter().filter(|&&v| v != 0.5).count() as f64 / n;
        let salt = c.pixels.iter().filter(|&&v| v == 1.0).count() as f64 / n;
        // 40 000 pixels: the binomial standard deviation is at most 0.0025, so 0.01 is 4σ.
        assert!((changed - d).abs() < 0.01, "d {d}: changed {changed}");
        assert!((salt - d / 2.0).abs() < 0.01, "d {d}: salt {salt}");
        assert!(c.pixels.iter().all(|&v| v == 0.0 || v == 0.5 || v == 1.0));
    }
}

#[test]
fn gaussian_noise_has_the_requested_sigma() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut c = grey(200);
    // σ = 0.05 around 0.5: clipping at 10σ is negligible.
    add_gaussian(&mut c, 0.05, &mut rng);
    let n = c.pixels.len() as f64;
    let mean = c.pixels.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = c
        .pixels
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    // The sample σ over 40 000 draws is within 1 % of the true one with overwhelming odds.
    assert!((mean - 0.5).abs() < 0.002, "mean {mean}");
    assert!((var.sqrt() - 0.05).abs() < 0.002, "sigma {}", var.sqrt());
}

#[test]
fn no_noise_leaves_the_image_unchanged() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let clean = Shape::Star.clean(50);
    let mut c = clean.clone();
    NoiseConfig::NONE.apply(&mut c, &mut rng);
    assert_eq!(c, clean);
}

#[test]
fn heavy_noise_stays_in_unit_range() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut c = Shape::Circle.clean(50);
    NoiseConfig {
        salt_pepper: 0.2,
        gaussian_sigma: 2.0,
    }
    .apply(&mut c, &mut rng);
    assert!(c.pixels.iter().all(|&v| (0.0..=1.0).contains(&v)));
}

#[test]
fn out_of_range_noise_is_rejected_naming_the_field() {
    let bad = NoiseConfig {
        salt_pepper: 1.5,
        gaussian_sigma: 0.0,
    };
    let e = bad.validate("test_noise").unwrap_err().to_string();
    assert!(e.contains("test_noise.salt_pepper"), "{e}");
    let bad = NoiseConfig {
        salt_pepper: 0.0,
        gaussian_sigma: f64::NAN,
    };
    assert!(bad.validate("x").is_err());
}
