//! CIFAR-10 in the two forms its authors distribute (Krizhevsky, *Learning Multiple Layers of
//! Features from Tiny Images*, 2009; <https://www.cs.toronto.edu/~kriz/cifar.html>):
//!
//! - the binary batches (`cifar-10-batches-bin/`): `data_batch_1.bin` … `data_batch_5.bin` and
//!   `test_batch.bin`, each a run of 3073-byte records — one label byte, then the 32×32 image
//!   as three planes (1024 red bytes, 1024 green, 1024 blue), each row-major — and
//!   `batches.meta.txt`, the class names one a line;
//! - the Python pickle batches (`cifar-10-batches-py/`): `data_batch_1` … `data_batch_5` and
//!   `test_batch`, each a pickled dict whose `data` is a numpy uint8 array (10000 × 3072, the
//!   same planar layout) and whose `labels` is a list of ints, and `batches.meta`, whose
//!   `label_names` lists the classes. The pickles are read by `serde-pickle`; a numpy array
//!   arrives as the state of its `BUILD` opcode, `(version, shape, dtype, fortran, bytes)`.
//!
//! Every image becomes a row like an image folder's ([`crate::data::dataset::preprocess_channels`]:
//! resized to `size × size` when that is not 32, RGB channels last or gray, values in [0, 1]),
//! so a model trained on the JPEG folder reads the batches and the other way round.

use crate::data::dataset::preprocess_channels;
use crate::data::Dataset;
use crate::error::{Error, Result};
use ndarray::Array2;
use rayon::prelude::*;
use serde_pickle::{HashableValue, Value};
use std::path::{Path, PathBuf};

/// Side of a CIFAR image.
pub const SIDE: usize = 32;
/// Bytes of one image: three 32×32 planes.
pub const IMAGE_BYTES: usize = 3 * SIDE * SIDE;
/// Bytes of one record of a binary batch: the label, then the image.
pub const RECORD_BYTES: usize = 1 + IMAGE_BYTES;
/// CIFAR-10's classes, in label order (used when no meta file sits beside a batch).
pub const CLASSES: [&str; 10] = [
    "airplane",
    "automobile",
    "bird",
    "cat",
    "deer",
    "dog",
    "frog",
    "horse",
    "ship",
    "truck",
];
/// The largest batch file read (a real one is 30 MiB).
const MAX_BATCH_BYTES: u64 = 1 << 30;

/// Which half of a batch folder a path stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// `data_batch_1` … `data_batch_5` (`--data`).
    Train,
    /// `test_batch` (`--test`).
    Test,
}

/// The two batch formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Binary,
    Pickle,
}

/// The batch files `path` names for `split`, with their format, or `None` when `path` is
/// neither a batch file nor a folder of batches (an image folder, an IDX file).
fn batch_files(path: &Path, split: Split) -> Option<(Format, Vec<PathBuf>)> {
    if path.is_file() {
        let name = path.file_name()?.to_string_lossy().into_owned();
        let stem = name.strip_suffix(".bin").unwrap_or(&name);
        let is_batch = stem == "test_batch" || stem.starts_with("data_batch_");
        let format = if name.ends_with(".bin") {
            Format::Binary
        } else {
            Format::Pickle
        };
        return is_batch.then(|| (format, vec![path.to_path_buf()]));
    }
    let names: Vec<String> = match split {
        Split::Train => (1..=5).map(|i| format!("data_batch_{i}")).collect(),
        Split::Test => vec!["test_batch".into()],
    };
    for (format, suffix) in [(Format::Binary, ".bin"), (Format::Pickle, "")] {
        // A folder is a batch folder when its first batch is there; the others must be too.
        if path.join(format!("{}{suffix}", names[0])).is_file() {
            let files = names
                .iter()
                .map(|n| path.join(format!("{n}{suffix}")))
                .collect();
            return Some((format, files));
        }
    }
    None
}

/// Whether `path` is a CIFAR batch file or a folder of batches.
pub fn is_cifar(path: &Path) -> bool {
    batch_files(path, Split::Train).is_some() || batch_files(path, Split::Test).is_some()
}

/// One batch: its labels and its planar images (n × 3072 bytes).
struct Batch {
    labels: Vec<usize>,
    images: Vec<u8>,
}

/// Reads the CIFAR-10 batches of `path` (a batch file, or a batch folder and `split`) into
/// rows of `size × size × channels` values in [0, 1].
///
/// # Errors
/// [`Error::Format`] naming the file (and the record) of a malformed batch, a missing batch
/// of a batch folder, or a label outside the classes; [`Error::InvalidParameter`] above the
/// memory limit.
pub fn load_cifar(path: &Path, split: Split, size: usize, channels: usize) -> Result<Dataset<f32>> {
    let (format, files) = batch_files(path, split)
        .ok_or_else(|| Error::format(path, "not a CIFAR-10 batch file or folder of batches"))?;
    let classes = class_names(path, format)?;
    let mut labels = Vec::new();
    let mut images = Vec::new();
    for file in &files {
        let batch = match format {
            Format::Binary => read_binary(file)?,
            Format::Pickle => read_pickle(file)?,
        };
        if let Some((i, &l)) = batch
            .labels
            .iter()
            .enumerate()
            .find(|(_, &l)| l >= classes.len())
        {
            return Err(Error::format(
                file,
                format!(
                    "record {i}: label {l}, but there are {} classes",
                    classes.len()
                ),
            ));
        }
        labels.extend(batch.labels);
        images.extend(batch.images);
    }
    to_dataset(path, &labels, &images, classes, size, channels)
}

/// The rows of the planar images, preprocessed as an image folder's.
fn to_dataset(
    path: &Path,
    labels: &[usize],
    images: &[u8],
    class_names: Vec<String>,
    size: usize,
    channels: usize,
) -> Result<Dataset<f32>> {
    if size == 0 || !(channels == 1 || channels == 3) {
        return Err(Error::InvalidParameter(format!(
            "images need a positive size and 1 or 3 channels, got {size} and {channels}"
        )));
    }
    let n = labels.len();
    let len = size * size * channels;
    crate::io::check_memory(
        &format!(
            "{}: {n} images of {size} × {size} × {channels}",
            path.display()
        ),
        (n as u64).saturating_mul(len as u64).saturating_mul(4),
    )?;
    let what = format!("{}: the data set", path.display());
    let mut inputs = Array2::from_shape_vec((n, len), crate::io::try_zeroed(&what, n * len)?)
        .map_err(|e| Error::format(path, e.to_string()))?;
    inputs
        .as_slice_mut()
        .expect("a new matrix is contiguous")
        .par_chunks_mut(len.max(1))
        .zip(images.par_chunks(IMAGE_BYTES))
        .for_each(|(row, planes)| row.copy_from_slice(&image_row(planes, size, channels)));
    Ok(Dataset {
        inputs,
        labels: labels.to_vec(),
        class_names,
        image_size: Some((size, size)),
    })
}

/// One planar CIFAR image as a row of the toolkit's preprocessing.
fn image_row(planes: &[u8], size: usize, channels: usize) -> Vec<f32> {
    let plane = SIDE * SIDE;
    let rgb = image::RgbImage::from_fn(SIDE as u32, SIDE as u32, |x, y| {
        let i = y as usize * SIDE + x as usize;
        image::Rgb([planes[i], planes[plane + i], planes[2 * plane + i]])
    });
    preprocess_channels(&image::DynamicImage::ImageRgb8(rgb), size, channels)
}

/// The class names from the meta file beside the batches (`batches.meta.txt` or
/// `batches.meta`), or CIFAR-10's own when there is none.
fn class_names(path: &Path, format: Format) -> Result<Vec<String>> {
    let dir = if path.is_file() {
        path.parent().unwrap_or(Path::new("."))
    } else {
        path
    };
    let names = match format {
        Format::Binary => {
            let meta = dir.join("batches.meta.txt");
            if !meta.is_file() {
                return Ok(CLASSES.iter().map(|s| s.to_string()).collect());
            }
            let text = crate::io::read_text(&meta)?;
            text.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(String::from)
                .collect::<Vec<_>>()
        }
        Format::Pickle => {
            let meta = dir.join("batches.meta");
            if !meta.is_file() {
                return Ok(CLASSES.iter().map(|s| s.to_string()).collect());
            }
            pickle_label_names(&meta)?
        }
    };
    check_class_names(&names, dir)?;
    Ok(names)
}

/// At least two classes, none empty, none twice.
fn check_class_names(names: &[String], dir: &Path) -> Result<()> {
    if names.len() < 2 || names.len() > 256 {
        return Err(Error::format(
            dir,
            format!(
                "the meta file lists {} classes (2 to 256 expected)",
                names.len()
            ),
        ));
    }
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(Error::format(
                dir,
                format!("class '{n}' is listed twice in the meta file"),
            ));
        }
    }
    Ok(())
}

/// Parses the bytes of one batch (`pickle`: the Python form, else the binary one) into its
/// labels and planar images (3072 bytes each); `origin` is named in errors.
pub fn parse_batch(bytes: &[u8], pickle: bool, origin: &Path) -> Result<(Vec<usize>, Vec<u8>)> {
    let batch = if pickle {
        parse_pickle(bytes, origin)?
    } else {
        parse_binary(bytes, origin)?
    };
    Ok((batch.labels, batch.images))
}

/// A binary batch file.
fn read_binary(path: &Path) -> Result<Batch> {
    parse_binary(&crate::io::read_limited(path, MAX_BATCH_BYTES)?, path)
}

/// A binary batch: whole 3073-byte records.
fn parse_binary(bytes: &[u8], path: &Path) -> Result<Batch> {
    if bytes.is_empty() || !bytes.len().is_multiple_of(RECORD_BYTES) {
        return Err(Error::format(
            path,
            format!(
                "record {}: truncated ({} bytes, records are {RECORD_BYTES} bytes: a label and \
                 3 × 32 × 32 pixels)",
                bytes.len() / RECORD_BYTES,
                bytes.len()
            ),
        ));
    }
    let mut labels = Vec::with_capacity(bytes.len() / RECORD_BYTES);
    let mut images = Vec::with_capacity(bytes.len() / RECORD_BYTES * IMAGE_BYTES);
    for record in bytes.chunks_exact(RECORD_BYTES) {
        labels.push(record[0] as usize);
        images.extend_from_slice(&record[1..]);
    }
    Ok(Batch { labels, images })
}

/// Parses a pickle file into a value (numpy arrays as their `BUILD` state).
fn read_pickle_value(path: &Path) -> Result<Value> {
    pickle_value(&crate::io::read_limited(path, MAX_BATCH_BYTES)?, path)
}

/// Parses pickle bytes into a value.
fn pickle_value(bytes: &[u8], path: &Path) -> Result<Value> {
    let options = serde_pickle::DeOptions::new()
        .replace_unresolved_globals()
        .keep_restore_state();
    serde_pickle::value_from_slice(bytes, options)
        .map_err(|e| Error::format(path, format!("not a readable pickle: {e}")))
}

/// The entry `key` of a pickled dict (keys may be bytes or str, as Python 2 and 3 write them).
fn dict_entry<'a>(dict: &'a Value, key: &str) -> Option<&'a Value> {
    let Value::Dict(entries) = dict else {
        return None;
    };
    entries.iter().find_map(|(k, v)| match k {
        HashableValue::Bytes(b) if b == key.as_bytes() => Some(v),
        HashableValue::String(s) if s == key => Some(v),
        _ => None,
    })
}

/// A pickle batch file.
fn read_pickle(path: &Path) -> Result<Batch> {
    parse_pickle(&crate::io::read_limited(path, MAX_BATCH_BYTES)?, path)
}

/// A pickle batch: `labels` and the `data` array.
fn parse_pickle(bytes: &[u8], path: &Path) -> Result<Batch> {
    let value = pickle_value(bytes, path)?;
    let bad = |m: String| Error::format(path, m);
    if !matches!(value, Value::Dict(_)) {
        return Err(bad("the pickle is not a dict (a CIFAR batch is one)".into()));
    }
    let labels = dict_entry(&value, "labels").ok_or_else(|| bad("no 'labels' entry".into()))?;
    let Value::List(labels) = labels else {
        return Err(bad("'labels' is not a list".into()));
    };
    let labels = labels
        .iter()
        .enumerate()
        .map(|(i, l)| match l {
            Value::I64(v) if (0..256).contains(v) => Ok(*v as usize),
            other => Err(bad(format!(
                "record {i}: label {} is not an int in 0..256",
                short(other)
            ))),
        })
        .collect::<Result<Vec<_>>>()?;
    let data = dict_entry(&value, "data").ok_or_else(|| bad("no 'data' entry".into()))?;
    let (shape, images) = numpy_u8(data).map_err(bad)?;
    if shape != [labels.len(), IMAGE_BYTES] {
        return Err(bad(format!(
            "'data' has shape {shape:?}, expected [{}, {IMAGE_BYTES}] (one row of 3 × 32 × 32 \
             pixels per label)",
            labels.len()
        )));
    }
    Ok(Batch {
        labels,
        images: images.to_vec(),
    })
}

/// At most a few characters of a value, for an error message.
fn short(v: &Value) -> String {
    let s = format!("{v:?}");
    match s.char_indices().nth(24) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s,
    }
}

/// The shape and bytes of a C-ordered uint8 numpy array, from its `BUILD` state
/// `(version, shape, dtype, is_fortran, bytes)`.
fn numpy_u8(v: &Value) -> std::result::Result<(Vec<usize>, &[u8]), String> {
    let not = |what: &str| format!("'data' is not a numpy uint8 array ({what})");
    let Value::Tuple(state) = v else {
        return Err(not("no array state"));
    };
    let [_, Value::Tuple(shape), dtype, fortran, Value::Bytes(bytes)] = &state[..] else {
        return Err(not("an array state of 5 items with its bytes last"));
    };
    let shape = shape
        .iter()
        .map(|d| match d {
            Value::I64(n) if *n >= 0 => Ok(*n as usize),
            _ => Err(not("a shape of non-negative ints")),
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    if matches!(fortran, Value::Bool(true)) {
        return Err(not("Fortran order"));
    }
    if !is_u8_dtype(dtype) {
        return Err(not("another dtype"));
    }
    let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if count != Some(bytes.len()) {
        return Err(format!(
            "'data' holds {} bytes, its shape {shape:?} needs {}",
            bytes.len(),
            count.map_or("more".into(), |c| c.to_string())
        ));
    }
    Ok((shape, bytes))
}

/// Whether a dtype's pickled form is numpy's `u1` (the reduce arguments `('u1', 0, 1)`, or
/// their state once built).
fn is_u8_dtype(v: &Value) -> bool {
    let is_u1 = |x: &Value| match x {
        Value::String(s) => s == "u1",
        Value::Bytes(b) => b == b"u1",
        _ => false,
    };
    match v {
        Value::Tuple(items) => {
            items.first().is_some_and(is_u1)
                // The dtype's own BUILD state: (3, '|', None, None, None, -1, -1, 0); the
                // byte order '|' says "not applicable", which only 1-byte types have.
                || items.get(1).is_some_and(|b| matches!(b, Value::String(s) if s == "|")
                    || matches!(b, Value::Bytes(s) if s == b"|"))
        }
        _ => false,
    }
}

/// The `label_names` of a pickled `batches.meta`.
fn pickle_label_names(path: &Path) -> Result<Vec<String>> {
    let value = read_pickle_value(path)?;
    let names = dict_entry(&value, "label_names")
        .ok_or_else(|| Error::format(path, "no 'label_names' entry"))?;
    let Value::List(names) = names else {
        return Err(Error::format(path, "'label_names' is not a list"));
    };
    names
        .iter()
        .enumerate()
        .map(|(i, n)| match n {
            Value::String(s) => Ok(s.clone()),
            Value::Bytes(b) => String::from_utf8(b.clone())
                .map_err(|_| Error::format(path, format!("label name {i} is not UTF-8"))),
            other => Err(Error::format(
                path,
                format!("label name {i} is not a string: {}", short(other)),
            )),
        })
        .collect()
}

/// Writers of small batch files, for tests (this crate's and the fuzz seeds).
pub mod write {
    use super::*;

    /// A binary batch of `labels` and planar `images` (3072 bytes each).
    pub fn binary(labels: &[u8], images: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(labels.len() * RECORD_BYTES);
        for (l, img) in labels.iter().zip(images.chunks_exact(IMAGE_BYTES)) {
            out.push(*l);
            out.extend_from_slice(img);
        }
        out
    }

    /// A pickle (protocol 2) of the dict `{b'labels': [...], b'data': array}` as Python 2's
    /// cPickle writes a CIFAR batch with numpy: the array through
    /// `numpy.core.multiarray._reconstruct`, its state `(1, shape, dtype('u1'), False, bytes)`.
    pub fn pickle(labels: &[u8], images: &[u8]) -> Vec<u8> {
        let mut p = vec![0x80, 2, b'}', b'('];
        short_binstring(&mut p, b"labels");
        p.extend([b']', b'(']);
        for &l in labels {
            p.extend([b'K', l]);
        }
        p.push(b'e');
        short_binstring(&mut p, b"data");
        p.extend_from_slice(b"cnumpy.core.multiarray\n_reconstruct\n");
        p.extend_from_slice(b"cnumpy\nndarray\n");
        p.extend([b'K', 0, 0x85]); // (0,)
        short_binstring(&mut p, b"b");
        p.extend([0x87, b'R']); // (ndarray, (0,), 'b') → REDUCE
        p.extend([b'(', b'K', 1]);
        p.push(b'M');
        p.extend((labels.len() as u16).to_le_bytes());
        p.push(b'M');
        p.extend((IMAGE_BYTES as u16).to_le_bytes());
        p.push(0x86); // shape tuple
        p.extend_from_slice(b"cnumpy\ndtype\n");
        short_binstring(&mut p, b"u1");
        p.extend([b'K', 0, b'K', 1, 0x87, b'R']);
        p.extend([b'(', b'K', 3]);
        short_binstring(&mut p, b"|");
        p.extend([b'N', b'N', b'N', b'J']);
        p.extend((-1i32).to_le_bytes());
        p.push(b'J');
        p.extend((-1i32).to_le_bytes());
        p.extend([b'K', 0, b't', b'b']); // dtype BUILD
        p.push(0x89); // False
        p.push(b'T');
        p.extend((images.len() as u32).to_le_bytes());
        p.extend_from_slice(images);
        p.extend([b't', b'b']); // array BUILD
        p.extend([b'u', b'.']);
        p
    }

    /// A pickled `batches.meta` with `label_names`.
    pub fn pickle_meta(names: &[&str]) -> Vec<u8> {
        let mut p = vec![0x80, 2, b'}', b'('];
        short_binstring(&mut p, b"label_names");
        p.extend([b']', b'(']);
        for n in names {
            short_binstring(&mut p, n.as_bytes());
        }
        p.extend([b'e', b'u', b'.']);
        p
    }

    fn short_binstring(p: &mut Vec<u8>, s: &[u8]) {
        p.push(b'U');
        p.push(s.len() as u8);
        p.extend_from_slice(s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` planar images whose pixel values encode (image, channel, position).
    fn images(n: usize) -> Vec<u8> {
        (0..n * IMAGE_BYTES)
            .map(|i| ((i / IMAGE_BYTES) * 7 + (i % IMAGE_BYTES) / 1024 * 50 + i % 13) as u8)
            .collect()
    }

    fn folder(files: &[(&str, Vec<u8>)]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for (name, bytes) in files {
            std::fs::write(dir.path().join(name), bytes).unwrap();
        }
        dir
    }

    #[test]
    fn binary_and_pickle_batches_give_the_same_rows() {
        let (labels, imgs) = (vec![3u8, 0, 9], images(3));
        let bin = folder(&[("test_batch.bin", write::binary(&labels, &imgs))]);
        let pkl = folder(&[("test_batch", write::pickle(&labels, &imgs))]);
        let a = load_cifar(bin.path(), Split::Test, 32, 3).unwrap();
        let b = load_cifar(pkl.path(), Split::Test, 32, 3).unwrap();
        assert_eq!(a.labels, vec![3, 0, 9]);
        assert_eq!(a.labels, b.labels);
        assert_eq!(a.inputs, b.inputs);
        assert_eq!(a.class_names[9], "truck");
        // Channels last: pixel (y=1, x=2) of image 1 is planes[32 + 2], [1024 + 34], [2048 + 34].
        let row = a.inputs.row(1);
        let px = (SIDE + 2) * 3;
        for c in 0..3 {
            let want = imgs[IMAGE_BYTES + c * 1024 + SIDE + 2] as f32 / 255.0;
            assert_eq!(row[px + c], want);
        }
        // The same pixels as the image-folder reader would give for this picture.
        let gray = load_cifar(bin.path(), Split::Test, 16, 1).unwrap();
        assert_eq!(gray.n_features(), 256);
    }

    #[test]
    fn a_folder_reads_the_five_data_batches_and_its_meta_file() {
        let mut files: Vec<(String, Vec<u8>)> = (1..=5)
            .map(|i| {
                (
                    format!("data_batch_{i}.bin"),
                    write::binary(&[i as u8 % 2], &images(1)),
                )
            })
            .collect();
        files.push(("test_batch.bin".into(), write::binary(&[1, 1], &images(2))));
        files.push(("batches.meta.txt".into(), b"cat\ndog\n\n".to_vec()));
        let refs: Vec<(&str, Vec<u8>)> =
            files.iter().map(|(n, b)| (n.as_str(), b.clone())).collect();
        let dir = folder(&refs);
        let train = load_cifar(dir.path(), Split::Train, 32, 3).unwrap();
        assert_eq!(train.labels, vec![1, 0, 1, 0, 1]);
        assert_eq!(train.class_names, vec!["cat", "dog"]);
        assert_eq!(load_cifar(dir.path(), Split::Test, 32, 3).unwrap().len(), 2);
        assert!(is_cifar(dir.path()));
        std::fs::remove_file(dir.path().join("data_batch_4.bin")).unwrap();
        let err = load_cifar(dir.path(), Split::Train, 32, 3)
            .unwrap_err()
            .to_string();
        assert!(err.contains("data_batch_4.bin"), "{err}");
    }

    #[test]
    fn pickle_meta_names_the_classes() {
        let dir = folder(&[
            ("data_batch_1", write::pickle(&[1], &images(1))),
            ("batches.meta", write::pickle_meta(&["a", "b"])),
        ]);
        let file = dir.path().join("data_batch_1");
        let d = load_cifar(&file, Split::Train, 32, 3).unwrap();
        assert_eq!(d.class_names, vec!["a", "b"]);
    }

    fn error_of(name: &str, bytes: Vec<u8>) -> String {
        let dir = folder(&[(name, bytes)]);
        load_cifar(&dir.path().join(name), Split::Test, 32, 3)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn malformed_batches_name_the_file_and_the_record() {
        let mut truncated = write::binary(&[1, 2], &images(2));
        truncated.truncate(RECORD_BYTES + 100);
        let e = error_of("test_batch.bin", truncated);
        assert!(
            e.contains("test_batch.bin") && e.contains("record 1: truncated"),
            "{e}"
        );
        let e = error_of("test_batch.bin", write::binary(&[1, 12], &images(2)));
        assert!(e.contains("record 1: label 12"), "{e}");
        let e = error_of("test_batch", write::pickle(&[1, 2], &images(1)));
        assert!(
            e.contains("test_batch") && e.contains("shape [2, 3072]"),
            "{e}"
        );
        let e = error_of("test_batch", b"\x80\x02K\x05.".to_vec());
        assert!(e.contains("not a dict"), "{e}");
        let e = error_of("test_batch", b"garbage".to_vec());
        assert!(e.contains("not a readable pickle"), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    }
}
