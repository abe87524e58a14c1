//! IDX files (the MNIST format, <http://yann.lecun.com/exdb/mnist/>), plain or gzip (one
//! member or several, as pigz and bgzip write them).
//!
//! Layout: bytes 0–1 are zero, byte 2 is the element type (`0x08` = u8, the only one
//! supported), byte 3 the number of dimensions `d`, then `d` big-endian `u32` sizes, then the
//! data in row-major order. Images are `n×rows×cols` (magic `0x00000803`), labels `n`
//! (magic `0x00000801`).
//!
//! The header is checked (magic, type, dimension count, overflow-free size) before anything is
//! allocated; the size it announces must fit in the file (a plain file: its length less the
//! header; gzip: at most 1100 times its length, above deflate's best ratio) before any data is
//! read, and the data are read through `take(expected + 1)` into a growing buffer, so a lying
//! header (or a gzip bomb) cannot make the loader allocate more than the file holds.

use super::dataset::Dataset;
use crate::error::{Error, Result};
use crate::kernels::real::Real;
use ndarray::Array2;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

/// Loads IDX images (`n×rows×cols` u8) and, optionally, their IDX labels (`n` u8).
///
/// Pixels are scaled to `[0, 1]`; `image_size = (rows, cols)`. With labels, the classes are
/// `"0"..="max label"`; without, every label is 0 and the only class is `"0"`.
///
/// # Errors
/// [`Error::Io`] if a file cannot be read; [`Error::Format`] naming the file for a bad magic,
/// an unsupported element type, a wrong number of dimensions, an overflowing or zero size, a
/// size the file cannot hold, truncated or trailing data, or a label count different from the
/// image count.
pub fn load_idx<F: Real>(images: &Path, labels: Option<&Path>) -> Result<Dataset<F>> {
    let (dims, pixels) = read_idx_file(images, 3)?;
    let labels = match labels {
        Some(path) => Some((path, read_idx_file(path, 1)?)),
        None => None,
    };
    assemble(images, dims, pixels, labels)
}

/// [`load_idx`] on bytes already in memory (plain or gzip), e.g. for fuzzing; errors name
/// the images `<images>` and the labels `<labels>`.
pub fn parse_idx<F: Real>(images: &[u8], labels: Option<&[u8]>) -> Result<Dataset<F>> {
    let (img_name, lab_name) = (Path::new("<images>"), Path::new("<labels>"));
    let (dims, pixels) = read_idx_bytes(images, img_name, 3)?;
    let labels = match labels {
        Some(bytes) => Some((lab_name, read_idx_bytes(bytes, lab_name, 1)?)),
        None => None,
    };
    assemble(img_name, dims, pixels, labels)
}

type Idx = (Vec<usize>, Vec<u8>);

/// Images (and labels) as a data set, checking that the counts agree.
fn assemble<F: Real>(
    images: &Path,
    dims: Vec<usize>,
    pixels: Vec<u8>,
    labels: Option<(&Path, Idx)>,
) -> Result<Dataset<F>> {
    let (n, rows, cols) = (dims[0], dims[1], dims[2]);
    if n == 0 || rows == 0 || cols == 0 {
        return Err(Error::format(
            images,
            format!("empty image set {n}x{rows}x{cols}"),
        ));
    }
    let labels = match labels {
        Some((path, (ldims, bytes))) => {
            if ldims[0] != n {
                return Err(Error::format(
                    path,
                    format!("{} labels for {n} images", ldims[0]),
                ));
            }
            bytes.into_iter().map(usize::from).collect()
        }
        None => vec![0; n],
    };
    let n_classes = labels.iter().max().map_or(1, |m| m + 1);
    let what = format!("{}: the images as values", images.display());
    let mut values = crate::io::try_with_capacity(&what, pixels.len())?;
    values.extend(pixels.iter().map(|&p| F::lit(f64::from(p) / 255.0)));
    let inputs = Array2::from_shape_vec((n, rows * cols), values)
        .map_err(|e| Error::format(images, e.to_string()))?;
    Ok(Dataset {
        inputs,
        labels,
        class_names: (0..n_classes).map(|c| c.to_string()).collect(),
        image_size: Some((rows, cols)),
    })
}

/// The name of an IDX element type code, for error messages.
fn type_name(code: u8) -> &'static str {
    match code {
        0x08 => "u8",
        0x09 => "i8",
        0x0B => "i16",
        0x0C => "i32",
        0x0D => "f32",
        0x0E => "f64",
        _ => "unknown",
    }
}

/// The most a gzip stream can expand: deflate's best ratio is about 1032 : 1.
const MAX_GZIP_RATIO: u64 = 1100;

/// Where the IDX bytes come from: their stored size and whether they are gzip.
struct Source<R> {
    reader: R,
    stored_len: u64,
    gzip: bool,
}

/// Opens `path`, gzip if it has the `.gz` extension or the `1f 8b` magic.
fn read_idx_file(path: &Path, want_dims: usize) -> Result<Idx> {
    let file = crate::io::open_regular(path)?;
    let stored_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut reader = BufReader::new(file);
    let head = reader.fill_buf().map_err(|e| Error::io(path, e))?;
    let gz_ext = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    let gzip = gz_ext || head.starts_with(&[0x1f, 0x8b]);
    read_idx(
        Source {
            reader,
            stored_len,
            gzip,
        },
        want_dims,
        path,
    )
}

fn read_idx_bytes(bytes: &[u8], name: &Path, want_dims: usize) -> Result<Idx> {
    let source = Source {
        reader: bytes,
        stored_len: bytes.len() as u64,
        gzip: bytes.starts_with(&[0x1f, 0x8b]),
    };
    read_idx(source, want_dims, name)
}

fn read_idx<R: BufRead>(src: Source<R>, want_dims: usize, path: &Path) -> Result<Idx> {
    let mut r: Box<dyn Read + '_> = if src.gzip {
        Box::new(flate2::bufread::MultiGzDecoder::new(src.reader))
    } else {
        Box::new(src.reader)
    };
    let dims = read_dims(&mut r, want_dims, path)?;
    let expected = dims
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| Error::format(path, format!("dimensions {dims:?} overflow")))?;
    check_room(
        expected,
        &src_room(src.stored_len, src.gzip, want_dims),
        path,
    )?;
    // The bytes, and the values they become (at most 8 bytes each).
    crate::io::check_memory(
        &format!("{}: the data its header announces", path.display()),
        (expected as u64).saturating_mul(9),
    )?;
    let data = read_exactly(r, expected, path)?;
    Ok((dims, data))
}

/// The most data bytes a source of `stored_len` bytes can hold after the header.
struct Room {
    max_bytes: u64,
    gzip: bool,
}

fn src_room(stored_len: u64, gzip: bool, dims: usize) -> Room {
    let max_bytes = if gzip {
        stored_len.saturating_mul(MAX_GZIP_RATIO)
    } else {
        stored_len.saturating_sub(4 + 4 * dims as u64)
    };
    Room { max_bytes, gzip }
}

/// Refuses a header that announces more data than the file can hold, before reading it.
fn check_room(expected: usize, room: &Room, path: &Path) -> Result<()> {
    if (expected as u64) <= room.max_bytes {
        return Ok(());
    }
    Err(Error::format(
        path,
        if room.gzip {
            format!(
                "the header announces {expected} data bytes, more than this gzip file can \
                 hold (at most {})",
                room.max_bytes
            )
        } else {
            format!(
                "truncated: the header announces {expected} data bytes, the file holds {}",
                room.max_bytes
            )
        },
    ))
}

/// Checks the magic (`00 00 08 d`) and reads the `d = want_dims` big-endian sizes.
fn read_dims(r: &mut dyn Read, want_dims: usize, path: &Path) -> Result<Vec<usize>> {
    let bad = |m: String| Error::format(path, m);
    let mut magic = [0u8; 4];
    read_header(r, &mut magic, path)?;
    if magic[0] != 0 || magic[1] != 0 {
        return Err(bad(format!(
            "not an IDX file (magic {:02x}{:02x}{:02x}{:02x})",
            magic[0], magic[1], magic[2], magic[3]
        )));
    }
    if magic[2] != 0x08 {
        return Err(bad(format!(
            "IDX element type 0x{:02x} ({}) is not supported, only 0x08 (u8)",
            magic[2],
            type_name(magic[2])
        )));
    }
    if usize::from(magic[3]) != want_dims {
        return Err(bad(format!(
            "expected {want_dims} dimension(s), the file has {}",
            magic[3]
        )));
    }
    let mut dims = Vec::with_capacity(want_dims);
    for _ in 0..want_dims {
        let mut d = [0u8; 4];
        read_header(r, &mut d, path)?;
        dims.push(u32::from_be_bytes(d) as usize);
    }
    Ok(dims)
}

fn read_header(r: &mut dyn Read, buf: &mut [u8], path: &Path) -> Result<()> {
    r.read_exact(buf).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => Error::format(path, "truncated IDX header"),
        std::io::ErrorKind::InvalidInput | std::io::ErrorKind::InvalidData => {
            Error::format(path, format!("corrupt gzip stream: {e}"))
        }
        _ => Error::io(path, e),
    })
}

/// Reads exactly `expected` bytes, rejecting a short or a longer stream. The buffer grows with
/// what is actually read, never pre-sized from the (untrusted) header.
fn read_exactly(r: Box<dyn Read + '_>, expected: usize, path: &Path) -> Result<Vec<u8>> {
    let mut data =
        crate::io::try_with_capacity(&format!("{}: the data", path.display()), expected)?;
    let limit = u64::try_from(expected)
        .unwrap_or(u64::MAX)
        .saturating_add(1);
    r.take(limit)
        .read_to_end(&mut data)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidInput | std::io::ErrorKind::InvalidData => {
                Error::format(path, format!("corrupt gzip stream: {e}"))
            }
            // Only a decompressor reports a stream that ends early as an error.
            std::io::ErrorKind::UnexpectedEof => Error::format(path, "truncated gzip stream"),
            _ => Error::io(path, e),
        })?;
    match data.len().cmp(&expected) {
        std::cmp::Ordering::Less => Err(Error::format(
            path,
            format!(
                "truncated: {} data bytes, the header says {expected}",
                data.len()
            ),
        )),
        std::cmp::Ordering::Greater => Err(Error::format(
            path,
            format!("trailing bytes after the {expected} data bytes the header announces"),
        )),
        std::cmp::Ordering::Equal => Ok(data),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// An IDX file: zero, zero, `ty`, dims count, big-endian dims, data.
    fn idx_bytes(ty: u8, dims: &[u32], data: &[u8]) -> Vec<u8> {
        let mut out = vec![0, 0, ty, dims.len() as u8];
        for d in dims {
            out.extend_from_slice(&d.to_be_bytes());
        }
        out.extend_from_slice(data);
        out
    }

    fn gzip(bytes: &[u8]) -> Vec<u8> {
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(bytes).unwrap();
        e.finish().unwrap()
    }

    /// Three 2×2 images with pixels 0, 51, 102, ... (51 = 255/5, exact fifths).
    fn three_images() -> Vec<u8> {
        let px: Vec<u8> = (0..12).map(|i| (i % 6) as u8 * 51).collect();
        idx_bytes(0x08, &[3, 2, 2], &px)
    }

    #[test]
    fn loads_plain_and_gzip() {
        let dir = tempfile::tempdir().unwrap();
        let (img, lab) = (dir.path().join("img.idx"), dir.path().join("lab.idx.gz"));
        std::fs::write(&img, three_images()).unwrap();
        std::fs::write(&lab, gzip(&idx_bytes(0x08, &[3], &[2, 0, 2]))).unwrap();
        let d: Dataset<f64> = load_idx(&img, Some(&lab)).unwrap();
        d.validate().unwrap();
        assert_eq!(d.labels, vec![2, 0, 2]);
        // max label 2 → classes "0", "1", "2".
        assert_eq!(d.class_names, vec!["0", "1", "2"]);
        assert_eq!(d.image_size, Some((2, 2)));
        assert_eq!(d.inputs.row(0).to_vec(), vec![0.0, 0.2, 0.4, 0.6]);
        assert_eq!(d.inputs.row(1).to_vec(), vec![0.8, 1.0, 0.0, 0.2]);
        // gzip detected by magic even without the extension; no labels → one class.
        let gz_no_ext = dir.path().join("img2");
        std::fs::write(&gz_no_ext, gzip(&three_images())).unwrap();
        let d2: Dataset<f32> = load_idx(&gz_no_ext, None).unwrap();
        assert_eq!(
            (d2.labels, d2.class_names),
            (vec![0; 3], vec!["0".to_string()])
        );
    }

    #[test]
    fn multi_member_gzip_reads_every_member() {
        // pigz and bgzip write one gzip member per block; the file is their concatenation.
        let plain = three_images();
        let members: Vec<u8> = [&plain[..5], &plain[5..17], &plain[17..]]
            .iter()
            .flat_map(|part| gzip(part))
            .collect();
        let one: Dataset<f32> = parse_idx(&plain, None).unwrap();
        assert_eq!(parse_idx::<f32>(&members, None).unwrap(), one);
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("img.idx.gz");
        std::fs::write(&file, &members).unwrap();
        assert_eq!(load_idx::<f32>(&file, None).unwrap(), one);
        // A member that is not gzip after the first is still refused.
        let mut junk = members.clone();
        junk.extend_from_slice(b"not gzip");
        assert!(parse_idx::<f32>(&junk, None).is_err());
    }

    fn expect_error(bytes: &[u8], labels: Option<&[u8]>, needle: &str) {
        let dir = tempfile::tempdir().unwrap();
        let img = dir.path().join("images-file");
        std::fs::write(&img, bytes).unwrap();
        let lab = dir.path().join("labels-file");
        if let Some(l) = labels {
            std::fs::write(&lab, l).unwrap();
        }
        let e = load_idx::<f32>(&img, labels.map(|_| lab.as_path())).unwrap_err();
        assert!(matches!(e, Error::Format { .. }), "{e:?}");
        let msg = e.to_string();
        let file = if labels.is_some() && msg.contains("labels-file") {
            "labels-file"
        } else {
            "images-file"
        };
        assert!(
            msg.contains(file) && msg.contains(needle),
            "`{msg}` lacks `{needle}`"
        );
    }

    #[test]
    fn corrupt_files_are_refused() {
        let good = three_images();
        let mut wrong_magic = good.clone();
        wrong_magic[0] = 0x50;
        expect_error(&wrong_magic, None, "not an IDX");
        expect_error(&idx_bytes(0x0D, &[3, 2, 2], &[0; 48]), None, "f32");
        expect_error(&idx_bytes(0x08, &[12], &[0; 12]), None, "dimension");
        expect_error(&good[..good.len() - 1], None, "truncated");
        expect_error(&good[..6], None, "truncated IDX header");
        let mut trailing = good.clone();
        trailing.push(0);
        expect_error(&trailing, None, "trailing");
        // 2³² − 1 cubed overflows usize (even on 64 bit: ≈ 7.9·10²⁸ > 1.8·10¹⁹).
        expect_error(&idx_bytes(0x08, &[u32::MAX; 3], &[]), None, "overflow");
        // A plausible-but-huge header with no data: refused without allocating 1 GB.
        expect_error(
            &idx_bytes(0x08, &[1000, 1000, 1000], &[1, 2]),
            None,
            "truncated",
        );
        expect_error(&idx_bytes(0x08, &[0, 2, 2], &[]), None, "empty");
        let two_labels = idx_bytes(0x08, &[2], &[0, 1]);
        expect_error(&good, Some(&two_labels), "2 labels for 3 images");
        // 10⁹ bytes announced by a gzip file of a few dozen: refused before decompressing.
        let bomb = gzip(&idx_bytes(0x08, &[1000, 1000, 1000], &[0; 4]));
        expect_error(&bomb, None, "more than this gzip file can hold");
        let cut = gzip(&good);
        expect_error(&cut[..cut.len() - 12], None, "truncated gzip stream");
    }

    #[test]
    fn bytes_and_files_read_the_same() {
        let labels = idx_bytes(0x08, &[3], &[1, 0, 1]);
        let from_bytes: Dataset<f32> = parse_idx(&gzip(&three_images()), Some(&labels)).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (img, lab) = (dir.path().join("i.gz"), dir.path().join("l"));
        std::fs::write(&img, gzip(&three_images())).unwrap();
        std::fs::write(&lab, &labels).unwrap();
        assert_eq!(from_bytes, load_idx::<f32>(&img, Some(&lab)).unwrap());
        let e = parse_idx::<f32>(&three_images(), Some(&labels[..5])).unwrap_err();
        assert!(e.to_string().starts_with("<labels>: truncated"), "{e}");
    }
}
