//! Bits that hold across machines (issue #24): the quick runs of `poc`, `office`,
//! `office --features conv` and `office` on k-means and random-patch filters
//! (`tests/golden/office_{kmeans,random}.toml`) train the same models on every kernel path
//! this CPU runs (`BIDIRNET_KERNELS=scalar` and the default, widest path), and those models
//! have the sha256s committed in `tests/golden/quick_models.sha256`, so a CPU whose results differ
//! fails here.
//!
//! To regenerate the golden file (after a change meant to alter the models), run
//! `BIDIRNET_WRITE_GOLDEN=1 cargo test --release --test golden` and commit the file with the
//! CPU it was made on in its header.

mod common;
use bidirnet::kernels::dispatch::{KernelPath, ENV};
use common::command;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The committed golden values: `<sha256>  <run>/<model file>` per line, `#` comments.
const GOLDEN: &str = "tests/golden/quick_models.sha256";

/// Each quick run: its name in the golden file, and its arguments before `--out`.
const RUNS: [(&str, &[&str]); 5] = [
    ("poc", &["poc", "--test", "1", "--quick"]),
    ("office", &["office", "--quick"]),
    ("office_conv", &["office", "--quick", "--features", "conv"]),
    // The other dictionaries and the dual coordinate descent head (issue #32).
    (
        "office_kmeans",
        &["office", "--quick", "--config", OFFICE_KMEANS],
    ),
    (
        "office_random",
        &["office", "--quick", "--config", OFFICE_RANDOM],
    ),
];

/// k-means filters, the soft threshold, L2-SVMs by dual coordinate descent.
const OFFICE_KMEANS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/golden/office_kmeans.toml"
);
/// Random-patch filters, the sigmoid, the softmax by L-BFGS.
const OFFICE_RANDOM: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/golden/office_random.toml"
);

/// Runs `bidirnet` with `args --quiet --out out` on `path` (`None`: the default path).
fn run(args: &[&str], out: &Path, path: Option<KernelPath>) {
    let mut cmd = command();
    cmd.args(args).arg("--quiet").arg("--out").arg(out);
    match path {
        Some(p) => cmd.env(ENV, p.name()),
        None => cmd.env_remove(ENV),
    };
    let o = cmd.output().expect("the binary runs");
    assert!(
        o.status.success(),
        "bidirnet {args:?} ({path:?}) failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Every `model.safetensors` under `dir`, as paths relative to it, sorted.
fn model_files(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else if p.file_name().is_some_and(|n| n == "model.safetensors") {
                found.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    found.sort();
    found
}

fn sha256_hex(path: &Path) -> String {
    let digest = Sha256::digest(std::fs::read(path).unwrap());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// `<run>/<model file>` → sha256 of every model one run writes.
fn hashes(name: &str, args: &[&str], path: Option<KernelPath>) -> BTreeMap<String, String> {
    let dir = tempfile::tempdir().unwrap();
    run(args, dir.path(), path);
    let models = model_files(dir.path());
    assert!(!models.is_empty(), "{name} wrote no model.safetensors");
    models
        .iter()
        .map(|m| {
            let key = format!("{name}/{}", m.display());
            (key, sha256_hex(&dir.path().join(m)))
        })
        .collect()
}

fn read_golden() -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(GOLDEN))
        .unwrap_or_default();
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (hash, key) = l.split_once(char::is_whitespace).expect("<sha256>  <file>");
            (key.trim().to_string(), hash.to_string())
        })
        .collect()
}

fn write_golden(all: &BTreeMap<String, String>) {
    let mut text = String::from(
        "# sha256 of the models of the quick runs (tests/golden.rs), the same on every\n\
         # kernel path. Regenerate: BIDIRNET_WRITE_GOLDEN=1 cargo test --release --test golden\n",
    );
    text += &format!("# made on: {}\n", cpu_name());
    for (key, hash) in all {
        text += &format!("{hash}  {key}\n");
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(GOLDEN);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

/// The CPU's model name, family and model (Linux), for the golden file's header.
fn cpu_name() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == name).then(|| v.trim().to_string())
            })
            .unwrap_or_else(|| "?".into())
    };
    format!(
        "{} (family {}, model {}; {}, widest path {})",
        field("model name"),
        field("cpu family"),
        field("model"),
        std::env::consts::ARCH,
        KernelPath::widest().name()
    )
}

#[test]
fn quick_models_have_the_same_bits_on_every_path_and_the_golden_sha256s() {
    let widest = KernelPath::widest();
    let mut all = BTreeMap::new();
    for (name, args) in RUNS {
        let scalar = hashes(name, args, Some(KernelPath::Scalar));
        if widest != KernelPath::Scalar {
            let default = hashes(name, args, None);
            assert_eq!(
                scalar,
                default,
                "{name}: the scalar and {} kernels trained different models",
                widest.name()
            );
        }
        all.extend(scalar);
    }
    if std::env::var_os("BIDIRNET_WRITE_GOLDEN").is_some() {
        write_golden(&all);
        return;
    }
    let golden = read_golden();
    let differ: Vec<String> = all
        .iter()
        .filter(|(k, v)| golden.get(*k) != Some(*v))
        .map(|(k, v)| format!("{k}: {v} (golden {:?})", golden.get(k)))
        .collect();
    assert!(
        differ.is_empty() && golden.len() == all.len(),
        "models differ from {GOLDEN} on {}:\n{}",
        cpu_name(),
        differ.join("\n")
    );
}
