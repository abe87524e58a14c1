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
//!   `label_names` lists the classes. The pickles are read by the bounded decoder of
//!   [`crate::data::pickle`]; a numpy array is recognised in the calls that rebuild it
//!   (protocols 0 to 5), and only a `uint8` one is read.
//!
//! Every image becomes a row like an image folder's ([`crate::data::dataset::preprocess_channels`]:
//! resized to `size × size` when that is not 32, RGB channels last or gray, values in [0, 1]),
//! so a model trained on the JPEG folder reads the batches and the other way round.

use crate::data::dataset::preprocess_channels;
use crate::data::pickle::{self, Obj, Pickle};
use crate::data::Dataset;
use crate::error::excerpt;
use crate::error::{Error, Result};
use crate::io::MemoryAccount;
use ndarray::Array2;
use rayon::prelude::*;
use std::borrow::Cow;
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
pub(crate) const MAX_BATCH_BYTES: u64 = 1 << 30;
/// The largest meta file read (a real one is 158 bytes).
pub(crate) const MAX_META_BYTES: u64 = 1 << 20;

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
#[derive(Debug)]
struct Batch {
    labels: Vec<usize>,
    images: Vec<u8>,
}

/// Reads the CIFAR-10 batches of `path` (a batch file, or a batch folder and `split`) into
/// rows of `size × size × channels` values in [0, 1].
///
/// Every stage charges one [`MemoryAccount`] before it allocates: each batch file while it
/// is read and decoded, the images kept from all batches, then the rows, so that five large
/// batches are checked together against the memory limit.
///
/// # Errors
/// [`Error::Format`] naming the file (and the record) of a malformed batch, a missing batch
/// of a batch folder, or a label outside the classes; [`Error::InvalidParameter`] above the
/// memory limit.
pub fn load_cifar(path: &Path, split: Split, size: usize, channels: usize) -> Result<Dataset<f32>> {
    let (format, files) =
        batch_files(path, split).ok_or_else(|| not_a_batch_folder(path, split))?;
    let classes = class_names(path, format)?;
    let account = MemoryAccount::new();
    let mut labels = Vec::new();
    let mut images: Vec<u8> = Vec::new();
    for file in &files {
        let batch = read_batch(file, format, &account)?;
        check_labels(&batch.labels, classes.len(), file)?;
        labels.extend(batch.labels);
        append_images(&mut images, batch.images, file)?;
    }
    to_dataset(path, &labels, &images, classes, size, channels, &account)
}

/// Every label of a batch names one of `n_classes` classes.
pub(crate) fn check_labels(labels: &[usize], n_classes: usize, file: &Path) -> Result<()> {
    match labels.iter().enumerate().find(|(_, &l)| l >= n_classes) {
        Some((i, &l)) => Err(Error::format(
            file,
            format!("record {i}: label {l}, but there are {n_classes} classes"),
        )),
        None => Ok(()),
    }
}

/// Appends one batch's images to those of the batches before, refusing what cannot be
/// allocated instead of aborting.
pub(crate) fn append_images(images: &mut Vec<u8>, batch: Vec<u8>, file: &Path) -> Result<()> {
    if images.is_empty() {
        *images = batch;
        return Ok(());
    }
    images.try_reserve_exact(batch.len()).map_err(|_| {
        Error::InvalidParameter(format!(
            "{}: cannot allocate {} MiB for its images",
            file.display(),
            (images.len() + batch.len()) >> 20
        ))
    })?;
    images.extend_from_slice(&batch);
    Ok(())
}

/// Why `path` is no batch folder: the missing file named when it is a folder.
fn not_a_batch_folder(path: &Path, split: Split) -> Error {
    if !path.is_dir() {
        return Error::format(path, "not a CIFAR-10 batch file or folder of batches");
    }
    let (want, other) = match split {
        Split::Train => ("data_batch_1.bin (or data_batch_1)", "test_batch"),
        Split::Test => ("test_batch.bin (or test_batch)", "data_batch_1"),
    };
    Error::format(
        path,
        format!("a CIFAR-10 batch folder needs {want} here, and there is only {other}"),
    )
}

/// One batch file, its bytes and what decoding them builds charged to `account` while they
/// are held, its images charged after.
fn read_batch(file: &Path, format: Format, account: &MemoryAccount) -> Result<Batch> {
    let len = std::fs::metadata(file).map_or(0, |m| m.len());
    let what = format!(
        "{}: reading its {} MiB",
        file.display(),
        len.div_ceil(1 << 20)
    );
    account.charge(&what, len)?;
    let bytes = crate::io::read_limited(file, MAX_BATCH_BYTES);
    let batch = bytes.and_then(|b| match format {
        Format::Binary => parse_binary(&b, file, account),
        Format::Pickle => parse_pickle(&b, file, account),
    });
    account.release(len);
    batch
}

/// The rows of the planar images, preprocessed as an image folder's.
pub(crate) fn to_dataset(
    path: &Path,
    labels: &[usize],
    images: &[u8],
    class_names: Vec<String>,
    size: usize,
    channels: usize,
    account: &MemoryAccount,
) -> Result<Dataset<f32>> {
    if size == 0 || !(channels == 1 || channels == 3) {
        return Err(Error::InvalidParameter(format!(
            "images need a positive size and 1 or 3 channels, got {size} and {channels}"
        )));
    }
    let n = labels.len();
    let len = size * size * channels;
    let what = format!(
        "{}: {n} images of {size} × {size} × {channels}",
        path.display()
    );
    let mut rows: Vec<f32> = account.vec(&what, n.saturating_mul(len))?;
    rows.resize(n * len, 0.0);
    let mut inputs =
        Array2::from_shape_vec((n, len), rows).map_err(|e| Error::format(path, e.to_string()))?;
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
    let pickle = format == Format::Pickle;
    let meta = dir.join(meta_name(pickle));
    // Present in any form (a link, dangling or not, a FIFO), it is read or refused, never
    // passed over for the default names; a link must stay inside the data folder.
    if std::fs::symlink_metadata(&meta).is_err() {
        return Ok(CLASSES.iter().map(|s| s.to_string()).collect());
    }
    crate::io::resolves_inside(dir, &meta)?;
    let bytes = crate::io::read_limited(&meta, MAX_META_BYTES)?;
    let names = parse_label_names(&bytes, pickle, &meta)?;
    check_class_names(&names, dir)?;
    Ok(names)
}

/// The meta file's name: `batches.meta` beside pickles, `batches.meta.txt` beside binaries.
pub(crate) fn meta_name(pickle: bool) -> &'static str {
    if pickle {
        "batches.meta"
    } else {
        "batches.meta.txt"
    }
}

/// The class names of a meta file's bytes: one a line (binary form) or the `label_names` of
/// the pickled dict; `origin` is named in errors.
pub(crate) fn parse_label_names(bytes: &[u8], pickle: bool, origin: &Path) -> Result<Vec<String>> {
    if pickle {
        return pickle_label_names(bytes, origin);
    }
    let text = std::str::from_utf8(bytes).map_err(|_| Error::format(origin, "not UTF-8 text"))?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect())
}

/// At least two classes, none empty, none twice.
pub(crate) fn check_class_names(names: &[String], dir: &Path) -> Result<()> {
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
    parse_batch_in(bytes, pickle, origin, &MemoryAccount::new())
}

/// [`parse_batch`], charging what it builds to `account`.
pub(crate) fn parse_batch_in(
    bytes: &[u8],
    pickle: bool,
    origin: &Path,
    account: &MemoryAccount,
) -> Result<(Vec<usize>, Vec<u8>)> {
    let batch = if pickle {
        parse_pickle(bytes, origin, account)?
    } else {
        parse_binary(bytes, origin, account)?
    };
    Ok((batch.labels, batch.images))
}

/// A binary batch: whole 3073-byte records.
fn parse_binary(bytes: &[u8], path: &Path, account: &MemoryAccount) -> Result<Batch> {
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
    let n = bytes.len() / RECORD_BYTES;
    let what = format!("{}: its {n} images", path.display());
    let mut labels = account.vec(&what, n)?;
    let mut images = account.vec(&what, n * IMAGE_BYTES)?;
    for record in bytes.chunks_exact(RECORD_BYTES) {
        labels.push(record[0] as usize);
        images.extend_from_slice(&record[1..]);
    }
    Ok(Batch { labels, images })
}

/// Decodes pickle bytes ([`pickle::parse`]) within what `account` has left; what the
/// objects hold is charged until the caller is done with them ([`MemoryAccount::release`]).
fn pickle_value<'a>(bytes: &'a [u8], path: &Path, account: &MemoryAccount) -> Result<Pickle<'a>> {
    let value = pickle::parse(bytes, account.left())
        .map_err(|e| Error::format(path, format!("not a readable pickle: {e}")))?;
    account.charge(
        &format!("{}: its objects", path.display()),
        value.bytes_used,
    )?;
    Ok(value)
}

/// A pickle batch: `labels` and the `data` array.
fn parse_pickle(bytes: &[u8], path: &Path, account: &MemoryAccount) -> Result<Batch> {
    let value = pickle_value(bytes, path, account)?;
    let batch = batch_of(&value, path, account);
    account.release(value.bytes_used);
    batch
}

/// The labels and images of a decoded batch.
fn batch_of(pk: &Pickle, path: &Path, account: &MemoryAccount) -> Result<Batch> {
    let bad = |m: String| Error::format(path, m);
    let root = pk.root();
    if !matches!(pk.get(root), Obj::Dict(_)) {
        return Err(bad(format!(
            "the pickle is {}, not a dict (a CIFAR batch is one)",
            pk.kind(root)
        )));
    }
    let labels = pk
        .dict_entry(root, "labels")
        .ok_or_else(|| bad("no 'labels' entry".into()))?;
    let Some(labels) = pk.items(labels) else {
        return Err(bad(format!("'labels' is {}, not a list", pk.kind(labels))));
    };
    let labels = labels
        .iter()
        .enumerate()
        .map(|(i, &l)| match pk.get(l) {
            Obj::Int(v) if (0..256).contains(v) => Ok(*v as usize),
            _ => Err(bad(format!(
                "record {i}: label {} is not an int in 0..256",
                pk.kind(l)
            ))),
        })
        .collect::<Result<Vec<_>>>()?;
    let data = pk
        .dict_entry(root, "data")
        .ok_or_else(|| bad("no 'data' entry".into()))?;
    let (shape, images) = numpy_u8(pk, data).map_err(bad)?;
    if shape != [labels.len(), IMAGE_BYTES] {
        return Err(bad(format!(
            "'data' has shape {shape:?}, expected [{}, {IMAGE_BYTES}] (one row of 3 × 32 × 32 \
             pixels per label)",
            labels.len()
        )));
    }
    let mut out = account.vec(&format!("{}: its images", path.display()), images.len())?;
    out.extend_from_slice(&images);
    Ok(Batch {
        labels,
        images: out,
    })
}

/// The shape and bytes of a C-ordered uint8 numpy array, as numpy pickles one:
/// `numpy.core.multiarray._reconstruct(ndarray, (0,), b'b')` then `BUILD` with the state
/// `(version, shape, dtype, is_fortran, bytes)` (protocols 0 to 4), or, from protocol 5,
/// `numpy.core.numeric._frombuffer(buffer, dtype, shape, order)` (numpy ≥ 2 says
/// `numpy._core`). The dtype must be `uint8` (`|u1`) itself.
fn numpy_u8<'p>(
    pk: &'p Pickle,
    v: pickle::Id,
) -> std::result::Result<(Vec<usize>, Cow<'p, [u8]>), String> {
    let not = |what: String| format!("'data' is not a numpy uint8 array ({what})");
    let Some((module, name, args, state)) = pk.call(v) else {
        return Err(not(format!("it is {}", pk.kind(v))));
    };
    let numpy =
        |m: &str, sub: &str| m == format!("numpy.core.{sub}") || m == format!("numpy._core.{sub}");
    let (shape, dtype, fortran, bytes) = if numpy(module, "multiarray") && name == "_reconstruct" {
        let Some(state) = state.and_then(|s| pk.items(s)) else {
            return Err(not("an array without its state".into()));
        };
        let &[_, shape, dtype, fortran, bytes] = state else {
            return Err(not("an array state of 5 items with its bytes last".into()));
        };
        let fortran = matches!(pk.get(fortran), Obj::Bool(true) | Obj::Int(1));
        (shape, dtype, fortran, bytes)
    } else if numpy(module, "numeric") && name == "_frombuffer" {
        let Some(&[bytes, dtype, shape, order]) = pk.items(args) else {
            return Err(not("_frombuffer without its 4 arguments".into()));
        };
        (shape, dtype, pk.text(order) == Some(b"F"), bytes)
    } else {
        return Err(not(format!("it is {}", pk.kind(v))));
    };
    check_u8_dtype(pk, dtype).map_err(|d| not(format!("its dtype is {d}")))?;
    if fortran {
        return Err(not("Fortran order".into()));
    }
    let shape = pk
        .items(shape)
        .ok_or_else(|| not("no shape tuple".into()))?
        .iter()
        .map(|&d| match pk.get(d) {
            Obj::Int(n) if *n >= 0 => Ok(*n as usize),
            _ => Err(not("a shape of non-negative ints".into())),
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let bytes =
        array_bytes(pk, bytes).ok_or_else(|| not(format!("its data is {}", pk.kind(bytes))))?;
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

/// The bytes of an array: bytes (or a bytearray), or Python 3's protocol-2 form of bytes,
/// `_codecs.encode(text, 'latin1')`.
fn array_bytes<'p>(pk: &'p Pickle, id: pickle::Id) -> Option<Cow<'p, [u8]>> {
    match pk.get(id) {
        Obj::Bytes(b) => Some(Cow::Borrowed(b)),
        _ => {
            let (m, n, args, _) = pk.call(id)?;
            let &[text, codec] = pk.items(args)? else {
                return None;
            };
            let latin1 = matches!(pk.text(codec), Some(b"latin1" | b"latin-1"));
            let Obj::Str(s) = pk.get(text) else {
                return None;
            };
            if (m, n) != ("_codecs", "encode") || !latin1 {
                return None;
            }
            s.chars()
                .map(|c| u8::try_from(c as u32).ok())
                .collect::<Option<Vec<u8>>>()
                .map(Cow::Owned)
        }
    }
}

/// numpy's name of a dtype code (`'i1'` is `int8`), for the message that refuses it.
fn dtype_name(code: &[u8]) -> String {
    let known = [
        ("b1", "bool"),
        ("i1", "int8"),
        ("u2", "uint16"),
        ("i2", "int16"),
        ("u4", "uint32"),
        ("i4", "int32"),
        ("u8", "uint64"),
        ("i8", "int64"),
        ("f2", "float16"),
        ("f4", "float32"),
        ("f8", "float64"),
    ];
    match known.iter().find(|(c, _)| c.as_bytes() == code) {
        Some((c, name)) => format!("{name} ('{c}')"),
        None => excerpt(&String::from_utf8_lossy(code)),
    }
}

/// Checks that a pickled dtype is numpy's plain `uint8`: `numpy.dtype('u1', …)`, its state
/// (when built) with byte order `|` and no sub-array, names or fields; `Err` names the dtype.
fn check_u8_dtype(pk: &Pickle, v: pickle::Id) -> std::result::Result<(), String> {
    let Some((module, name, args, state)) = pk.call(v) else {
        return Err(pk.kind(v));
    };
    if module != "numpy" || name != "dtype" {
        return Err(pk.kind(v));
    }
    let code = pk
        .items(args)
        .and_then(|a| a.first())
        .and_then(|&c| pk.text(c))
        .ok_or_else(|| "a dtype without its code".to_string())?;
    if code != b"u1" {
        return Err(dtype_name(code));
    }
    if let Some(state) = state {
        let plain = pk.items(state).is_some_and(|s| {
            s.len() >= 5
                && pk.text(s[1]) == Some(b"|")
                && s[2..5].iter().all(|&x| matches!(pk.get(x), Obj::None))
        });
        if !plain {
            return Err("uint8 with a byte order, sub-array or fields".into());
        }
    }
    Ok(())
}

/// The `label_names` of a pickled `batches.meta`.
fn pickle_label_names(bytes: &[u8], path: &Path) -> Result<Vec<String>> {
    let account = MemoryAccount::new();
    let pk = pickle_value(bytes, path, &account)?;
    let names = pk
        .dict_entry(pk.root(), "label_names")
        .ok_or_else(|| Error::format(path, "no 'label_names' entry"))?;
    let Some(names) = pk.items(names) else {
        return Err(Error::format(
            path,
            format!("'label_names' is {}, not a list", pk.kind(names)),
        ));
    };
    names
        .iter()
        .enumerate()
        .map(|(i, &n)| match pk.text(n) {
            Some(b) => String::from_utf8(b.to_vec())
                .map_err(|_| Error::format(path, format!("label name {i} is not UTF-8"))),
            None => Err(Error::format(
                path,
                format!("label name {i} is {}, not a string", pk.kind(n)),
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

    /// A pickle of the same batch as Python 3's `pickle.dumps(batch, protocol=5)` writes it
    /// (`pickle.HIGHEST_PROTOCOL`), the array's dtype given by its code (`"u1"`: uint8): a
    /// frame, memo entries by `MEMOIZE`, globals by `STACK_GLOBAL`, the array through
    /// `numpy.core.numeric._frombuffer(bytearray, dtype, shape, 'C')`.
    pub fn pickle5(labels: &[u8], images: &[u8], dtype: &str) -> Vec<u8> {
        let mut p = vec![b'}', 0x94, b'('];
        let text = |p: &mut Vec<u8>, s: &str| {
            p.push(0x8c);
            p.push(s.len() as u8);
            p.extend_from_slice(s.as_bytes());
            p.push(0x94);
        };
        text(&mut p, "labels");
        p.extend([b']', 0x94, b'(']);
        for &l in labels {
            p.extend([b'K', l]);
        }
        p.push(b'e');
        text(&mut p, "data");
        text(&mut p, "numpy.core.numeric");
        text(&mut p, "_frombuffer");
        p.extend([0x93, 0x94, b'(', 0x96]);
        p.extend((images.len() as u64).to_le_bytes());
        p.extend_from_slice(images);
        p.push(0x94);
        text(&mut p, "numpy");
        text(&mut p, "dtype");
        p.extend([0x93, 0x94]);
        text(&mut p, dtype);
        p.extend([0x89, 0x88, 0x87, 0x94, b'R', 0x94, b'(', b'K', 3]);
        text(&mut p, "|");
        p.extend([b'N', b'N', b'N', b'J']);
        p.extend((-1i32).to_le_bytes());
        p.push(b'J');
        p.extend((-1i32).to_le_bytes());
        p.extend([b'K', 0, b't', 0x94, b'b']); // dtype BUILD
        p.push(b'M');
        p.extend((labels.len() as u16).to_le_bytes());
        p.push(b'M');
        p.extend((IMAGE_BYTES as u16).to_le_bytes());
        p.extend([0x86, 0x94]);
        text(&mut p, "C");
        p.extend([b't', 0x94, b'R', 0x94, b'u', b'.']);
        let mut out = vec![0x80, 5, 0x95];
        out.extend((p.len() as u64 - 1).to_le_bytes());
        out.extend(p);
        out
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
    fn protocol_5_batches_are_read_and_only_uint8_ones() {
        let (labels, imgs) = (vec![3u8, 0], images(2));
        let bin = folder(&[("test_batch.bin", write::binary(&labels, &imgs))]);
        let p5 = folder(&[("test_batch", write::pickle5(&labels, &imgs, "u1"))]);
        let a = load_cifar(bin.path(), Split::Test, 32, 3).unwrap();
        let b = load_cifar(p5.path(), Split::Test, 32, 3).unwrap();
        assert_eq!((a.labels, a.inputs), (b.labels, b.inputs));
        for (code, name) in [("i1", "int8 ('i1')"), ("b1", "bool ('b1')")] {
            let e = error_of("test_batch", write::pickle5(&labels, &imgs, code));
            assert!(e.contains(&format!("its dtype is {name}")), "{e}");
        }
        // The protocol-2 form with int8's code and the byte order '|' of every 1-byte type.
        let mut p2 = write::pickle(&labels, &imgs);
        let at = p2.windows(4).position(|w| w == b"U\x02u1").unwrap();
        p2[at + 2..at + 4].copy_from_slice(b"i1");
        let e = error_of("test_batch", p2);
        assert!(e.contains("its dtype is int8"), "{e}");
        // numpy's out-of-band buffers (protocol 5 with a buffer_callback).
        let e = error_of("test_batch", b"\x80\x05}\x94\x97.".to_vec());
        assert!(
            e.contains("out-of-band buffer") && e.contains("test_batch"),
            "{e}"
        );
    }

    #[test]
    fn batches_are_charged_together_against_the_memory_limit() {
        // Two batches of 100 images each (a bit over 300 kB each): each alone fits an
        // account of 1 MB, both with their rows (100 × 1024 × 4 bytes each) do not.
        let imgs = images(100);
        let labels = vec![1u8; 100];
        let account = MemoryAccount::with_limit(1 << 20);
        let dir = folder(&[("test_batch", write::pickle(&labels, &imgs))]);
        let file = dir.path().join("test_batch");
        let one = read_batch(&file, Format::Pickle, &account).unwrap();
        let two = read_batch(&file, Format::Pickle, &account).unwrap();
        let mut both = one.images;
        both.extend(two.images);
        let e = to_dataset(dir.path(), &[1; 200], &both, vec![], 32, 1, &account)
            .unwrap_err()
            .to_string();
        assert!(e.contains("beside the 1 MiB held already"), "{e}");
        let e = read_batch(&file, Format::Pickle, &account).err().unwrap();
        assert!(e.to_string().contains("memory limit"), "{e}");
    }

    #[test]
    fn a_folder_without_its_test_batch_names_the_missing_file() {
        let dir = folder(&[("data_batch_1.bin", write::binary(&[1], &images(1)))]);
        let e = load_cifar(dir.path(), Split::Test, 32, 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs test_batch.bin"), "{e}");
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
