//! Writes a proof-of-concept data set (section 4.1, Figures 5–8) as an image folder that any
//! tool can read:
//!
//! ```text
//! <out>/shapes/{train,test}/<class>/<index:04>.png
//! <out>/patterns/{train,test}/<class>/<index:04>.png
//! <out>/synth.json          (config, seed, class names, counts)
//! ```
//!
//! `<class>` is the shape name ([`Shape::name`]) and `<index>` counts from 0 within a class.
//! Every file is written to a hidden temporary name in its own directory and renamed into
//! place, so a crash never leaves a torn PNG under a final name. `synth.json` is removed at the
//! start and written (and fsynced) last: its presence marks a complete tree. Files of an
//! earlier, larger run under the same folder are not removed.

use crate::error::{Result, SynthError};
use crate::poc::{PocConfig, PocData, Sample};
use crate::shapes::Shape;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The name of the metadata file at the root of the tree.
pub const META_FILE: &str = "synth.json";

/// What `synth.json` holds.
#[derive(Debug, Serialize)]
struct Meta<'a> {
    generator: &'static str,
    version: &'static str,
    /// The thesis section the data reproduces.
    reference: &'static str,
    seed: Option<u64>,
    classes: Vec<&'static str>,
    config: &'a PocConfig,
}

/// Writes `data` under `out` (see the module header). Returns the number of PNGs written.
pub fn write_poc(out: &Path, data: &PocData) -> Result<usize> {
    let meta_path = out.join(META_FILE);
    remove_if_present(&meta_path)?;
    let mut written = 0;
    for (kind, split, samples) in data.sets() {
        written += write_set(&out.join(kind.name()).join(split), samples)?;
    }
    let meta = Meta {
        generator: env!("CARGO_PKG_NAME"),
        version: env!("CARGO_PKG_VERSION"),
        reference: "Modelling of a Bidirectional Network (2017), section 4.1, Figures 5-8",
        seed: data.seed,
        classes: Shape::ALL.iter().map(|s| s.name()).collect(),
        config: &data.config,
    };
    write_json(&meta_path, &meta)?;
    Ok(written)
}

/// Removes `path` if it exists (the completion marker of an earlier run); a node that is not a
/// regular file is refused, not removed.
pub(crate) fn remove_if_present(path: &Path) -> Result<()> {
    refuse_special(path)?;
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(SynthError::io(path, e)),
    }
}

/// Writes `value` as pretty JSON (with a final newline) atomically and fsynced: the JSON file
/// of a tree is its completion marker.
pub(crate) fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|source| SynthError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    text.push('\n');
    write_atomic(path, text.as_bytes(), true)
}

/// Writes one set as `<dir>/<class>/<index:04>.png`, numbering within each class.
fn write_set(dir: &Path, samples: &[Sample]) -> Result<usize> {
    let mut next_index = [0usize; 9];
    for s in samples {
        let class = Shape::from_index(s.label).ok_or_else(|| {
            SynthError::InvalidConfig(format!("sample label {} out of 0..9", s.label))
        })?;
        let path = dir
            .join(class.name())
            .join(format!("{:04}.png", next_index[s.label]));
        next_index[s.label] += 1;
        write_png(&path, &s.image)?;
    }
    Ok(samples.len())
}

/// Encodes `img` as PNG and writes it atomically (no fsync: thousands of small files, and
/// `synth.json`, fsynced last, is the completion marker).
pub(crate) fn write_png(path: &Path, img: &image::GrayImage) -> Result<()> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|source| SynthError::Encode {
            path: path.to_path_buf(),
            source,
        })?;
    write_atomic(path, buf.get_ref(), false)
}

/// Writes `bytes` to a temporary file beside `path` and renames it into place, creating the
/// parent directories. The temporary is removed on failure.
fn write_atomic(path: &Path, bytes: &[u8], fsync: bool) -> Result<()> {
    refuse_special(path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
    let tmp = temp_name(path);
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        if fsync {
            f.sync_all()?;
        }
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        SynthError::io(path, e)
    })
}

/// Refuses to replace `path` if it is there and not a regular file (a symbolic link, a FIFO,
/// a device, a folder): such a node is never replaced by a data set's file.
fn refuse_special(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.is_file() => Err(SynthError::io(
            path,
            std::io::Error::other("not a regular file; not replaced"),
        )),
        _ => Ok(()),
    }
}

/// `.<name>.tmp<pid>` in the same directory: hidden, and distinct per process so that two
/// concurrent writers never share a temporary.
fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}
