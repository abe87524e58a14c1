//! CIFAR-10 straight from the archives its authors ship (Krizhevsky 2009,
//! <https://www.cs.toronto.edu/~kriz/cifar.html>): `cifar-10-binary.tar.gz`, whose
//! `cifar-10-batches-bin/` holds the binary batches, and `cifar-10-python.tar.gz`, whose
//! `cifar-10-batches-py/` holds the pickled ones ([`crate::data::cifar`] reads both forms).
//!
//! The gzip stream is decoded by `flate2` and the tar entries by `tar`, one pass, in memory:
//! nothing is unpacked to disk, so an entry's path (`..`, absolute, a link) never reaches the
//! file system. Only regular-file entries named like a batch or a meta file are kept, whatever
//! folder they sit in (one folder of batches per archive); the reading stops once the split's
//! batches are in, and refuses an archive that decodes to more than [`MAX_DECODED_BYTES`]
//! (a gzip bomb) or an entry larger than a batch can be.

use crate::data::cifar::{self, Split, MAX_BATCH_BYTES, MAX_META_BYTES};
use crate::data::Dataset;
use crate::error::{Error, Result};
use crate::io::MemoryAccount;
use std::collections::BTreeMap;
use std::io::{BufRead, Read};
use std::path::Path;

/// The most bytes an archive may decode to (the real ones decode to 170 and 178 MiB).
pub const MAX_DECODED_BYTES: u64 = 4 << 30;

/// Whether `path` names a tar archive, gzipped or not, by its name (`.tar.gz`, `.tgz`, `.tar`).
pub fn is_archive(path: &Path) -> bool {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    path.is_file()
        && [".tar.gz", ".tgz", ".tar"]
            .iter()
            .any(|s| name.ends_with(s))
}

/// Reads the batches of `split` (`data_batch_1` … `data_batch_5`, or `test_batch`) and the
/// class names from the CIFAR-10 archive `path`, into rows as [`cifar::load_cifar`] gives.
///
/// # Errors
/// [`Error::Format`] naming the archive (and the member) when it is not a readable tar or
/// gzip stream, holds both forms or neither, misses a batch of the split, or holds a malformed
/// batch; [`Error::InvalidParameter`] above the memory limit.
pub fn load_archive(
    path: &Path,
    split: Split,
    size: usize,
    channels: usize,
) -> Result<Dataset<f32>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    read_archive(file, path, split, size, channels)
}

/// [`load_archive`] on the bytes of `stream` (gzipped or not); `path` is named in errors.
///
/// # Errors
/// As [`load_archive`].
pub fn read_archive(
    stream: impl Read,
    path: &Path,
    split: Split,
    size: usize,
    channels: usize,
) -> Result<Dataset<f32>> {
    let account = MemoryAccount::new();
    let members = read_members(stream, path, split, &account)?;
    let pickle = members.pickle()?;
    let members_bytes = members.files.values().map(|b| b.len() as u64).sum();
    let names = batch_names(split, pickle);
    let classes = match members.files.get(cifar::meta_name(pickle)) {
        Some(bytes) => {
            let origin = path.join(cifar::meta_name(pickle));
            let names = cifar::parse_label_names(bytes, pickle, &origin)?;
            cifar::check_class_names(&names, path)?;
            names
        }
        None => cifar::CLASSES.iter().map(|s| s.to_string()).collect(),
    };
    let (mut labels, mut images) = (Vec::new(), Vec::new());
    for name in &names {
        let origin = path.join(name);
        let bytes = members.files.get(name).ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "the archive has no {name} (a CIFAR-10 {} batch)",
                    split_word(split)
                ),
            )
        })?;
        let (l, i) = cifar::parse_batch_in(bytes, pickle, &origin, &account)?;
        cifar::check_labels(&l, classes.len(), &origin)?;
        labels.extend(l);
        cifar::append_images(&mut images, i, &origin)?;
    }
    drop(members);
    account.release(members_bytes);
    cifar::to_dataset(path, &labels, &images, classes, size, channels, &account)
}

/// The batch files of `split`, in order, in one of the two forms.
fn batch_names(split: Split, pickle: bool) -> Vec<String> {
    let suffix = if pickle { "" } else { ".bin" };
    match split {
        Split::Train => (1..=5).map(|i| format!("data_batch_{i}{suffix}")).collect(),
        Split::Test => vec![format!("test_batch{suffix}")],
    }
}

fn split_word(split: Split) -> &'static str {
    match split {
        Split::Train => "training",
        Split::Test => "test",
    }
}

/// The members of an archive this reader keeps, by file name.
struct Members {
    archive: std::path::PathBuf,
    files: BTreeMap<String, Vec<u8>>,
}

impl Members {
    /// Whether the archive holds the pickled form (else the binary one); both or neither is
    /// an error.
    fn pickle(&self) -> Result<bool> {
        let has = |pickle: bool| {
            self.files
                .keys()
                .any(|k| is_batch(k).is_some_and(|p| p == pickle))
        };
        match (has(true), has(false)) {
            (true, false) => Ok(true),
            (false, true) => Ok(false),
            (true, true) => Err(Error::format(
                &self.archive,
                "the archive holds both binary (.bin) and pickled batches: give one form",
            )),
            (false, false) => Err(Error::format(
                &self.archive,
                "the archive holds no CIFAR-10 batch (data_batch_1 … data_batch_5, test_batch, \
                 or their .bin forms)",
            )),
        }
    }
}

/// `Some(pickle)` when `name` is a batch file's name (`pickle`: without `.bin`).
fn is_batch(name: &str) -> Option<bool> {
    let stem = name.strip_suffix(".bin").unwrap_or(name);
    let batch = stem == "test_batch"
        || stem
            .strip_prefix("data_batch_")
            .is_some_and(|i| matches!(i, "1" | "2" | "3" | "4" | "5"));
    batch.then_some(stem.len() == name.len())
}

/// Whether a member is worth keeping for `split`: its batches (either form) and the meta files.
fn wanted(name: &str, split: Split) -> bool {
    let meta = name == cifar::meta_name(true) || name == cifar::meta_name(false);
    meta || (is_batch(name).is_some()
        && (name.starts_with("test_batch") == matches!(split, Split::Test)))
}

/// One pass over the archive, keeping the wanted regular files, until both forms' batches of
/// `split` could be complete (the meta file sits before the batches in the real archives).
fn read_members(
    stream: impl Read,
    path: &Path,
    split: Split,
    account: &MemoryAccount,
) -> Result<Members> {
    let bad = |e: std::io::Error| Error::format(path, format!("not a readable tar archive: {e}"));
    let mut buffered = std::io::BufReader::new(stream);
    let gzipped = buffered.fill_buf().map_err(bad)?.starts_with(&[0x1f, 0x8b]);
    let decoded: Box<dyn Read + '_> = if gzipped {
        Box::new(flate2::bufread::GzDecoder::new(buffered))
    } else {
        Box::new(buffered)
    };
    let mut archive = tar::Archive::new(Bounded {
        inner: decoded,
        left: MAX_DECODED_BYTES,
    });
    let mut files = BTreeMap::new();
    let needed = batch_names(split, false).len();
    for entry in archive.entries().map_err(bad)? {
        let entry = entry.map_err(bad)?;
        if !entry.header().entry_type().is_file() {
            continue; // links, folders, devices: never followed
        }
        let name = entry.path().map_err(bad)?;
        let Some(name) = name.file_name().map(|n| n.to_string_lossy().into_owned()) else {
            continue;
        };
        if !wanted(&name, split) {
            continue;
        }
        let limit = if is_batch(&name).is_some() {
            MAX_BATCH_BYTES
        } else {
            MAX_META_BYTES
        };
        let size = entry.header().size().map_err(bad)?;
        if size > limit {
            return Err(Error::format(
                path,
                format!("member {name}: {size} bytes, more than a CIFAR-10 batch can be ({limit})"),
            ));
        }
        let bytes = read_member(entry, size, path, &name, account)?;
        if files.insert(name.clone(), bytes).is_some() {
            return Err(Error::format(
                path,
                format!("the archive holds {name} twice"),
            ));
        }
        let batches = |pickle: bool| files.keys().filter(|k| is_batch(k) == Some(pickle)).count();
        if batches(true) == needed || batches(false) == needed {
            break; // the rest of the archive is the other split
        }
    }
    Ok(Members {
        archive: path.to_path_buf(),
        files,
    })
}

/// The bytes of one member (its header's `size`, checked against the limit already), charged
/// to `account`.
fn read_member(
    entry: impl Read,
    size: u64,
    path: &Path,
    name: &str,
    account: &MemoryAccount,
) -> Result<Vec<u8>> {
    let mut bytes = account.vec(&format!("{}: member {name}", path.display()), size as usize)?;
    entry
        .take(size)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::format(path, format!("member {name}: {e}")))?;
    Ok(bytes)
}

/// A reader that fails once more than `left` bytes have been read from `inner`.
struct Bounded<R> {
    inner: R,
    left: u64,
}

impl<R: Read> Read for Bounded<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.left = self.left.checked_sub(n as u64).ok_or_else(|| {
            std::io::Error::other(format!(
                "it decodes to more than {MAX_DECODED_BYTES} bytes (CIFAR-10's archives are \
                 under 200 MiB)"
            ))
        })?;
        Ok(n)
    }
}

/// A writer of small archives, for tests (this crate's and the fuzz seeds).
pub mod write {
    /// A tar archive (gzipped when `gz`) of `members` (name, bytes), each under
    /// `cifar-10-batches/` as the authors' archives put them under one folder.
    ///
    /// # Panics
    /// Never for names without NUL bytes (the archive is written to memory).
    pub fn archive(members: &[(&str, Vec<u8>)], gz: bool) -> Vec<u8> {
        let mut builder = tar::Builder::new(Vec::new());
        for (name, bytes) in members {
            let mut header = tar::Header::new_gnu();
            header.set_size(bytes.len() as u64);
            header.set_mode(0o644);
            header.set_cksum();
            builder
                .append_data(&mut header, format!("cifar-10-batches/{name}"), &bytes[..])
                .expect("an in-memory tar takes any member");
        }
        let tar = builder.into_inner().expect("an in-memory tar finishes");
        if !gz {
            return tar;
        }
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut enc, &tar).expect("gzip into memory");
        enc.finish().expect("gzip into memory")
    }
}

#[cfg(test)]
mod tests {
    use super::write::archive;
    use super::*;
    use crate::data::cifar::write;

    /// `n` planar images whose bytes depend on `seed`.
    fn images(n: usize, seed: u8) -> Vec<u8> {
        (0..n * cifar::IMAGE_BYTES)
            .map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed))
            .collect()
    }

    /// The six batches of both splits (two images each) and the meta file, in one form.
    fn members(pickle: bool) -> Vec<(String, Vec<u8>)> {
        let suffix = if pickle { "" } else { ".bin" };
        let batch = |labels: &[u8], seed| {
            let imgs = images(labels.len(), seed);
            if pickle {
                write::pickle(labels, &imgs)
            } else {
                write::binary(labels, &imgs)
            }
        };
        let mut out = vec![if pickle {
            (
                "batches.meta".to_string(),
                write::pickle_meta(&["a", "b", "c"]),
            )
        } else {
            ("batches.meta.txt".to_string(), b"a\nb\nc\n".to_vec())
        }];
        for i in 1..=5u8 {
            out.push((
                format!("data_batch_{i}{suffix}"),
                batch(&[i % 3, (i + 1) % 3], i),
            ));
        }
        out.push((format!("test_batch{suffix}"), batch(&[2, 0], 9)));
        out
    }

    fn write_archive(
        dir: &Path,
        name: &str,
        members: &[(String, Vec<u8>)],
        gz: bool,
    ) -> std::path::PathBuf {
        let refs: Vec<(&str, Vec<u8>)> = members
            .iter()
            .map(|(n, b)| (n.as_str(), b.clone()))
            .collect();
        let path = dir.join(name);
        std::fs::write(&path, archive(&refs, gz)).unwrap();
        path
    }

    #[test]
    fn both_archives_read_as_their_unpacked_folders() {
        let dir = tempfile::tempdir().unwrap();
        for pickle in [false, true] {
            let m = members(pickle);
            let folder = dir.path().join(format!("folder{pickle}"));
            std::fs::create_dir(&folder).unwrap();
            for (name, bytes) in &m {
                std::fs::write(folder.join(name), bytes).unwrap();
            }
            for gz in [true, false] {
                let path = write_archive(dir.path(), &format!("c{pickle}{gz}.tar.gz"), &m, gz);
                assert!(is_archive(&path));
                for split in [Split::Train, Split::Test] {
                    let a = load_archive(&path, split, 32, 3).unwrap();
                    let f = cifar::load_cifar(&folder, split, 32, 3).unwrap();
                    assert_eq!(a.labels, f.labels);
                    assert_eq!(a.inputs, f.inputs);
                    assert_eq!(a.class_names, vec!["a", "b", "c"]);
                    assert_eq!(a.len(), if split == Split::Train { 10 } else { 2 });
                }
            }
        }
    }

    #[test]
    fn a_missing_batch_names_the_archive_and_the_member() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = members(false);
        m.retain(|(n, _)| n != "data_batch_3.bin");
        let path = write_archive(dir.path(), "c.tar.gz", &m, true);
        let e = load_archive(&path, Split::Train, 32, 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.tar.gz") && e.contains("data_batch_3.bin"),
            "{e}"
        );
        assert!(load_archive(&path, Split::Test, 32, 1).is_ok());
    }

    #[test]
    fn a_bad_archive_is_one_line_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let m = members(true);
        let full = archive(
            &m.iter()
                .map(|(n, b)| (n.as_str(), b.clone()))
                .collect::<Vec<_>>(),
            true,
        );
        let cases: Vec<(&str, Vec<u8>)> = vec![
            ("truncated.tar.gz", full[..full.len() / 2].to_vec()),
            ("garbage.tar.gz", vec![0x1f, 0x8b, 1, 2, 3, 4, 5]),
            ("empty.tar", Vec::new()),
        ];
        for (name, bytes) in cases {
            let path = dir.path().join(name);
            std::fs::write(&path, bytes).unwrap();
            let e = load_archive(&path, Split::Train, 32, 1)
                .unwrap_err()
                .to_string();
            assert!(e.contains(name) && !e.contains('\n'), "{name}: {e}");
        }
        // Both forms at once are refused rather than mixed.
        let mut both = members(true);
        both.insert(1, members(false).swap_remove(1)); // data_batch_1.bin among the pickles
        let path = write_archive(dir.path(), "both.tar.gz", &both, true);
        let e = load_archive(&path, Split::Train, 32, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("both"), "{e}");
    }

    #[test]
    fn links_and_other_names_are_never_read() {
        let dir = tempfile::tempdir().unwrap();
        let mut builder = tar::Builder::new(Vec::new());
        let mut link = tar::Header::new_gnu();
        link.set_entry_type(tar::EntryType::Symlink);
        link.set_size(0);
        link.set_cksum();
        builder
            .append_link(&mut link, "x/batches.meta.txt", "/etc/passwd")
            .unwrap();
        for (name, bytes) in members(false).into_iter().skip(1) {
            // The builder refuses `..`: the name is written into the header by hand.
            let mut h = tar::Header::new_old();
            let path = format!("../{name}");
            h.as_old_mut().name[..path.len()].copy_from_slice(path.as_bytes());
            h.set_size(bytes.len() as u64);
            h.set_cksum();
            builder.append(&h, &bytes[..]).unwrap();
        }
        let path = dir.path().join("links.tar");
        std::fs::write(&path, builder.into_inner().unwrap()).unwrap();
        let ds = load_archive(&path, Split::Train, 32, 1).unwrap();
        assert_eq!(
            ds.class_names,
            cifar::CLASSES.to_vec(),
            "the link was followed"
        );
    }

    #[test]
    fn the_decoded_stream_is_bounded() {
        let mut r = Bounded {
            inner: std::io::repeat(0),
            left: 10,
        };
        let mut buf = [0u8; 4];
        for _ in 0..2 {
            assert_eq!(r.read(&mut buf).unwrap(), 4);
        }
        assert!(r.read(&mut buf).is_err());
    }
}
