//! Nothing lost on kill: a process that saves a model over and over (alternately model A and
//! model B into the same directory) is killed with SIGKILL at random moments, many times;
//! after every kill the directory must load, and hold exactly A or exactly B.
//!
//! The saving process is this test binary itself, re-run on the `save_loop_child` test with
//! `BIDIRNET_SAVE_LOOP` naming the directory (without it that test returns at once).

use bidirnet::data::model_io::{Model, Preprocessing};
use bidirnet::network::activation::Transfer;
use bidirnet::network::autoencoder::SparseAutoencoder;
use bidirnet::network::softmax::Softmax;
use bidirnet::network::stack::StackedNetwork;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const ENV: &str = "BIDIRNET_SAVE_LOOP";
/// Kills; each costs the child's start-up plus a random delay of 2–25 ms.
const KILLS: usize = 100;

/// Model A (seed 1) or B (seed 2): 400 → 60 → 5, about 200 kB of weights, so that a save
/// (two writes, two fsyncs, two renames) takes long enough for kills to land inside it.
fn model(seed: u64) -> Model<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let ae = SparseAutoencoder::<f32>::init(400, 60, Transfer::Logsig, &mut rng);
    Model {
        network: StackedNetwork::new(vec![ae], Softmax::init(60, 5, &mut rng)).unwrap(),
        class_names: (0..5).map(|c| format!("class{c}-{seed}")).collect(),
        preprocessing: Preprocessing::image(20, 20, "catmull-rom"),
        training: serde_json::json!({ "seed": seed }),
        features: None,
    }
}

/// The child: save A, B, A, B, … into `$BIDIRNET_SAVE_LOOP` until killed.
#[test]
fn save_loop_child() {
    let Some(dir) = std::env::var_os(ENV) else {
        return;
    };
    let models = [model(1), model(2)];
    for i in 0.. {
        models[i % 2].save(Path::new(&dir)).unwrap();
    }
}

#[test]
fn a_killed_save_leaves_the_old_or_the_new_model() {
    let (a, b) = (model(1), model(2));
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("model");
    a.save(&target).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (mut seen_a, mut seen_b) = (0, 0);
    let start = Instant::now();
    for kill in 0..KILLS {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args(["save_loop_child", "--exact", "--test-threads=1"])
            .env(ENV, &target)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_micros(rng.random_range(2_000..25_000)));
        child.kill().unwrap(); // SIGKILL on Unix
        child.wait().unwrap();
        let left = Model::<f32>::load(&target)
            .unwrap_or_else(|e| panic!("after kill {kill}: the model does not load: {e}"));
        match () {
            _ if left == a => seen_a += 1,
            _ if left == b => seen_b += 1,
            _ => panic!("after kill {kill}: the model is neither A nor B"),
        }
    }
    eprintln!(
        "{KILLS} kills in {:.1} s: {seen_a} left A, {seen_b} left B",
        start.elapsed().as_secs_f64()
    );
    // Both occur: the child did save B (and A again) before many of the kills.
    assert!(
        seen_a > 0 && seen_b > 0,
        "A {seen_a} times, B {seen_b} times"
    );
}
