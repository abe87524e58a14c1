//! Thread counts from the environment: `RAYON_NUM_THREADS` beyond the cap (4 × the cores, at
//! least 1024) is lowered to it with one warning line, never started whole (minutes, then a
//! panic inside rayon).

use crate::common::fixtures::scene_png;
use crate::common::models::save_model;
use crate::common::{bin, run_command};
use crate::localize_args;
use std::process::Command;

#[test]
fn rayon_num_threads_beyond_the_cap_is_lowered_with_one_warning() {
    let dir = tempfile::tempdir().unwrap();
    let model = save_model(dir.path(), "model", 16, &["sofa", "chair", "background"]);
    let scene = dir.path().join("scene.png");
    scene_png(&scene);
    for var in ["RAYON_NUM_THREADS", "RAYON_RS_NUM_CPUS"] {
        let mut cmd = Command::new(bin());
        cmd.args(localize_args(&model, &scene, &[]))
            .env_remove("RAYON_NUM_THREADS")
            .env(var, "100000");
        let o = run_command(cmd, &format!("localize under {var}=100000"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{var}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning: ")).collect();
        assert_eq!(warnings.len(), 1, "{err}");
        assert!(warnings[0].contains(&format!("{var}=100000")), "{err}");
        assert!(warnings[0].contains("more than the cap of"), "{err}");
    }
}
