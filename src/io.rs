//! Crash-safe file output: every file is written to a temporary file in the same directory and
//! renamed into place, so that a run killed at any moment leaves the old file or the new one,
//! never a torn one. On the input side, [`open_regular`] refuses what is not a regular file
//! (a FIFO would block the reader forever, a directory fails obscurely), [`read_text`] is
//! the one reader of every text input (experiment files, CSV, JSON) with a size limit
//! ([`MAX_TEXT_FILE`]), and [`inside`] resolves a file name read from data inside the
//! folder it belongs to, symbolic links included ([`resolves_inside`]).

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// The memory limit in bytes; 0: not set yet (the default, [`default_memory_limit`]).
static MEMORY_LIMIT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The default memory limit: 3/4 of the smaller of the machine's physical memory
/// (`/proc/meminfo`'s `MemTotal`) and the process' address-space limit (`ulimit -v`);
/// 4 GiB where neither can be read.
pub fn default_memory_limit() -> u64 {
    let field = |text: &str, key: &str, unit: u64| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        let n: u64 = line[key.len()..].split_whitespace().next()?.parse().ok()?;
        Some(n.saturating_mul(unit))
    };
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| field(&t, "MemTotal:", 1024));
    // "Max address space  <soft> <hard> bytes"; "unlimited" does not parse.
    let ulimit = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|t| field(&t, "Max address space", 1));
    match (total, ulimit) {
        (None, None) => 4 << 30,
        (a, b) => a.unwrap_or(u64::MAX).min(b.unwrap_or(u64::MAX)) / 4 * 3,
    }
}

/// The memory limit every size read from input is checked against (`--max-memory`).
pub fn memory_limit() -> u64 {
    match MEMORY_LIMIT.load(std::sync::atomic::Ordering::Relaxed) {
        0 => {
            let d = default_memory_limit();
            MEMORY_LIMIT.store(d, std::sync::atomic::Ordering::Relaxed);
            d
        }
        n => n,
    }
}

/// Sets the memory limit (`--max-memory`); 0 restores the default.
pub fn set_memory_limit(bytes: u64) {
    MEMORY_LIMIT.store(bytes, std::sync::atomic::Ordering::Relaxed);
}

/// The process' peak resident memory in bytes (`VmHWM` of `/proc/self/status`), where the
/// system tells it.
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses `bytes` (what `what` would need) above the [`memory_limit`], before allocating.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `what`, the need and the limit.
pub fn check_memory(what: &str, bytes: u64) -> Result<()> {
    let limit = memory_limit();
    if bytes <= limit {
        return Ok(());
    }
    Err(Error::InvalidParameter(format!(
        "{what} needs about {} MiB, more than the memory limit of {} MiB \
         (--max-memory raises it)",
        bytes.div_ceil(1 << 20),
        limit >> 20
    )))
}

/// An empty vector with room for `n` elements, for a size read from input:
/// [`check_memory`]ed, then reserved fallibly (an allocation failure is an error, not an
/// abort).
pub fn try_with_capacity<T>(what: &str, n: usize) -> Result<Vec<T>> {
    let bytes = (n as u64).saturating_mul(std::mem::size_of::<T>() as u64);
    check_memory(what, bytes)?;
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        Error::InvalidParameter(format!("{what}: cannot allocate {} MiB", bytes >> 20))
    })?;
    Ok(v)
}

/// A zeroed vector of `n` elements for a size read from input (see [`try_with_capacity`]).
pub fn try_zeroed<T: Clone + Default>(what: &str, n: usize) -> Result<Vec<T>> {
    let mut v = try_with_capacity(what, n)?;
    v.resize(n, T::default());
    Ok(v)
}

/// The largest text input (experiment file, score CSV, JSON description) read: 256 MiB.
pub const MAX_TEXT_FILE: u64 = 256 << 20;

/// Writes `bytes` to `path` atomically (temporary file + fsync + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path
        .file_name()
        .ok_or_else(|| Error::format(path, "not a file name"))?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Opens `path` for reading if it is a regular file (symlinks followed).
///
/// # Errors
/// [`Error::Io`] if it cannot be inspected or opened; [`Error::Format`] if it is a directory,
/// a FIFO, a device or a socket.
pub fn open_regular(path: &Path) -> Result<std::fs::File> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::format(path, "not a regular file"));
    }
    std::fs::File::open(path).map_err(|e| Error::io(path, e))
}

/// Reads all of the regular file `path` (see [`open_regular`]).
pub fn read_regular(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let mut bytes = Vec::new();
    open_regular(path)?
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    Ok(bytes)
}

/// Reads the regular file `path`, refusing one longer than `max` bytes (counted while
/// reading, so that a file that grows, or a special file, cannot exhaust memory).
pub fn read_limited(path: &Path, max: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let file = open_regular(path)?;
    let mut bytes = Vec::new();
    file.take(max.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max {
        return Err(Error::format(
            path,
            format!("larger than the limit of {} MiB", max >> 20),
        ));
    }
    Ok(bytes)
}

/// Reads the regular UTF-8 text file `path` of at most [`MAX_TEXT_FILE`] bytes.
pub fn read_text(path: &Path) -> Result<String> {
    String::from_utf8(read_limited(path, MAX_TEXT_FILE)?)
        .map_err(|e| Error::format(path, format!("not UTF-8 text: {e}")))
}

/// `dir/name` for a file name `name` read from `origin` (a data file): a relative path of
/// normal components only, so that it stays inside `dir` — an absolute path, `..`, or an
/// empty name is refused, naming `origin` and the entry, and so is a path that leads out of
/// `dir` through a symbolic link ([`resolves_inside`]).
pub fn inside(dir: &Path, name: &str, origin: &Path) -> Result<PathBuf> {
    let rel = Path::new(name);
    let plain = !name.is_empty() && rel.components().all(|c| matches!(c, Component::Normal(_)));
    if !plain {
        return Err(Error::format(
            origin,
            format!(
                "entry {}: a file name must stay inside {} (no absolute path, no `..`)",
                crate::error::excerpt(name),
                dir.display()
            ),
        ));
    }
    let path = dir.join(rel);
    resolves_inside(dir, &path)?;
    Ok(path)
}

/// Refuses `path`, a file or folder of the data folder `root`, when it resolves (through
/// symbolic links) outside `root`: a downloaded data set stays inside its folder, so that it
/// cannot have a file elsewhere read (and quoted in an error message). A path that does not
/// exist passes (its reader says so).
pub fn resolves_inside(root: &Path, path: &Path) -> Result<()> {
    let (Ok(base), Ok(real)) = (root.canonicalize(), path.canonicalize()) else {
        return Ok(());
    };
    if real.starts_with(&base) {
        return Ok(());
    }
    Err(Error::format(
        path,
        format!(
            "a symbolic link out of the data folder {} (to {}); copy the file in, or give \
             its own folder",
            root.display(),
            real.display()
        ),
    ))
}

/// Checks an output folder before any work: `dir` is created if absent, must be a folder one
/// can write into, and must not lie inside (or be) one of the input folders `inputs` (a run
/// would otherwise mix its results into the next run's data). Input files are skipped.
pub fn prepare_out(dir: &Path, inputs: &[&Path]) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::format(dir, "the output folder is a file"));
    }
    // Resolved before the folder is created: a refused folder is not left inside the data
    // (an empty class folder in an image folder would change the next run's classes).
    let out = resolved(dir)?;
    for input in inputs.iter().filter(|p| p.is_dir()) {
        let data = input.canonicalize().map_err(|e| Error::io(*input, e))?;
        if out.starts_with(&data) {
            return Err(Error::format(
                dir,
                format!(
                    "the output folder lies inside the input data folder {}",
                    input.display()
                ),
            ));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let probe = dir.join(format!(".bidirnet-write-test{}", std::process::id()));
    std::fs::write(&probe, b"")
        .and_then(|()| std::fs::remove_file(&probe))
        .map_err(|e| Error::format(dir, format!("cannot write into the output folder: {e}")))
}

/// `path` absolute with its symbolic links resolved, also where its end does not exist yet:
/// its nearest existing ancestor canonicalized, the missing rest appended (`..` there taken
/// lexically, as creating the missing folders would give).
fn resolved(path: &Path) -> Result<PathBuf> {
    for base in path.ancestors() {
        let canonical = if base.as_os_str().is_empty() {
            std::env::current_dir().and_then(|d| d.canonicalize())
        } else {
            base.canonicalize()
        };
        let Ok(mut out) = canonical else {
            continue;
        };
        let rest = path.strip_prefix(base).unwrap_or(Path::new(""));
        for c in rest.components() {
            match c {
                Component::ParentDir => {
                    out.pop();
                }
                Component::Normal(n) => out.push(n),
                _ => {}
            }
        }
        return Ok(out);
    }
    Err(Error::format(path, "cannot resolve the folder"))
}

/// Checks an output file before any work: `path` must not be a folder, nor one of the input
/// files `inputs` (it would be overwritten), and its folder is checked as by [`prepare_out`]
/// (created if absent, writable, outside the input folders).
pub fn prepare_out_file(path: &Path, inputs: &[&Path]) -> Result<()> {
    if path.is_dir() {
        return Err(Error::format(path, "the output file is a folder"));
    }
    if path.file_name().is_none() {
        return Err(Error::format(path, "the output file has no file name"));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    prepare_out(dir, inputs)?;
    let Ok(target) = path.canonicalize() else {
        return Ok(()); // not there yet: no input can be it
    };
    for input in inputs.iter().filter(|p| p.is_file()) {
        if input.canonicalize().is_ok_and(|i| i == target) {
            return Err(Error::format(
                path,
                format!("the output file is the input {}", input.display()),
            ));
        }
    }
    Ok(())
}

/// Serializes `value` as pretty JSON and writes it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Encodes an image as PNG in memory and writes it atomically.
pub fn write_png<P, C>(path: &Path, img: &image::ImageBuffer<P, C>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, buf.get_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn sizes_above_the_memory_limit_are_refused_before_allocating() {
        assert!(default_memory_limit() >= 1 << 20);
        assert!(check_memory("x", 1024).is_ok());
        let e = check_memory("the data", u64::MAX).unwrap_err().to_string();
        assert!(
            e.contains("the data needs about") && e.contains("--max-memory"),
            "{e}"
        );
        assert!(try_zeroed::<f32>("v", usize::MAX / 8).is_err());
        assert_eq!(try_zeroed::<f32>("v", 3).unwrap(), vec![0.0; 3]);
    }

    #[test]
    fn names_from_data_stay_inside_their_folder() {
        let d = Path::new("/data");
        let o = Path::new("scenes.json");
        assert_eq!(inside(d, "a/b.png", o).unwrap(), Path::new("/data/a/b.png"));
        for bad in ["../x.png", "/etc/x.png", "a/../../x", "", "."] {
            let e = inside(d, bad, o).unwrap_err().to_string();
            assert!(e.starts_with("scenes.json: entry"), "{bad}: {e}");
        }
    }

    #[test]
    fn limited_reads_refuse_long_files_and_fifos() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read_limited(&p, 5).unwrap(), b"12345");
        assert!(read_limited(&p, 4)
            .unwrap_err()
            .to_string()
            .contains("limit"));
        assert!(read_text(Path::new("/dev/zero")).is_err());
    }

    #[test]
    fn output_files_are_checked_before_work() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        std::fs::create_dir(&data).unwrap();
        let input = dir.path().join("model.json");
        std::fs::write(&input, b"{}").unwrap();
        let fresh = dir.path().join("new/report.json");
        assert!(prepare_out_file(&fresh, &[&data, &input]).is_ok());
        let cases = [
            (dir.path().to_path_buf(), "is a folder"),
            (data.join("x.json"), "inside the input data folder"),
            (input.clone(), "is the input"),
        ];
        for (path, needle) in cases {
            let e = prepare_out_file(&path, &[&data, &input]).unwrap_err();
            assert!(e.to_string().contains(needle), "{}: {e}", path.display());
        }
    }
}
