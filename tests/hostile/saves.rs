//! What is saved loads (issue #35, class 9): a model the load would refuse is refused by
//! the save, through the library, before anything is written. (The CLI's `train` reaches
//! this case only through one huge borrowed weight, which no small fixture gives.)

use bidirnet::data::model_io::{Model, Preprocessing, META_FILE, WEIGHTS_FILE};
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::SparseAutoencoder;
use bidirnet::network::conv::{ConvFeatures, ConvGeometry, ConvParts};
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::StackedNetwork;
use ndarray::{Array1, Array2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// A random 6 → 4 → 2 model of vectors.
fn dense(rng: &mut ChaCha8Rng) -> Model<f32> {
    let aes = vec![SparseAutoencoder::init(6, 4, Transfer::Logsig, rng)];
    Model {
        network: StackedNetwork::new(aes, Softmax::init(4, 2, rng)).unwrap(),
        class_names: vec!["a".into(), "b".into()],
        preprocessing: Preprocessing::vector(),
        training: serde_json::json!({"seed": 1}),
        features: None,
    }
}

/// Issue #35, class 9: one huge borrowed weight gave a NaN `feature_mean`, which `train`
/// saved (exit 0) and `eval` refused. A model the load would refuse is not saved: the
/// error says why, and nothing is written (no folder; an earlier model left whole).
#[test]
fn a_model_the_load_would_refuse_is_not_saved() {
    let rng = &mut ChaCha8Rng::seed_from_u64(9);
    // Borrowed features: 4×4 gray images, 2×2 patches, 2 filters pooled over one cell.
    let geometry = ConvGeometry::mean_pooled((4, 4, 1), 2, 2, 1);
    let parts = ConvParts {
        zca_mean: Array1::zeros(4),
        zca: Array2::eye(4),
        weights: Array2::from_shape_fn((2, 4), |(i, j)| (i + j) as f32 * 0.1),
        bias: Array1::zeros(2),
        feature_mean: Array1::from(vec![0.5, f32::NAN]),
        feature_std: Array1::ones(2),
    };
    let aes = vec![SparseAutoencoder::init(2, 3, Transfer::Logsig, rng)];
    let nan_mean = Model {
        network: StackedNetwork::new(aes, Softmax::init(3, 2, rng)).unwrap(),
        class_names: vec!["sofa".into(), "background".into()],
        preprocessing: Preprocessing::image(4, 4, "catmull-rom"),
        training: serde_json::json!({"seed": 9}),
        features: Some(ConvFeatures::new(geometry, parts).unwrap()),
    };
    let mut nan_weight = dense(rng);
    nan_weight.network.softmax.b[1] = f32::NAN;
    for (bad, tensor) in [
        (
            &nan_mean,
            "'features.feature_mean' holds a non-finite value (NaN) at index 1",
        ),
        (
            &nan_weight,
            "'softmax.bias' holds a non-finite value (NaN) at index 1",
        ),
    ] {
        // Into a new folder: none is created.
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("model");
        let e = bad.save(&out).unwrap_err().to_string();
        assert!(e.contains("not saved: the model would not load"), "{e}");
        assert!(e.contains(tensor), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        assert!(!out.exists(), "{} was created", out.display());
        // Over an earlier model: its two files are left as they were.
        let good = dense(&mut ChaCha8Rng::seed_from_u64(1));
        good.save(&out).unwrap();
        let files = |p: &Path| [WEIGHTS_FILE, META_FILE].map(|f| std::fs::read(p.join(f)).unwrap());
        let before = files(&out);
        assert!(bad.save(&out).is_err());
        assert!(files(&out) == before, "the earlier model changed");
        assert_eq!(
            std::fs::read_dir(&out).unwrap().count(),
            2,
            "a file was left"
        );
        assert_eq!(Model::<f32>::load(&out).unwrap(), good);
    }
}
