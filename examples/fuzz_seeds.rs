//! Writes the seed inputs of the fuzz targets (`fuzz/bodies.rs`) as files:
//! `cargo run --example fuzz_seeds -- fuzz/seeds` gives `fuzz/seeds/<target>/<name>`.

#[path = "../fuzz/bodies.rs"]
mod bodies;

use std::path::PathBuf;

fn main() -> bidirnet::Result<()> {
    let root = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "fuzz/seeds".into()),
    );
    for (target, name, bytes) in bodies::seeds() {
        let path = root.join(target).join(name);
        bidirnet::io::write_atomic(&path, &bytes)?;
        println!("{} ({} bytes)", path.display(), bytes.len());
    }
    Ok(())
}
