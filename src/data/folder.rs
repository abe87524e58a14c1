//! Image-folder data sets: `dir/<class>/<image>`, one sub-folder per class.
//!
//! Class names are the sub-folder names, sorted; files are sorted by name, so the example
//! order is deterministic. Images are decoded by content (not extension) in parallel, turned
//! upright by their EXIF orientation, then preprocessed by
//! [`super::dataset::preprocess_channels`] (gray, or RGB with the channels last).

use super::dataset::{preprocess_channels, Dataset};
use crate::error::{Error, Result};
use crate::kernels::real::Real;
use ndarray::Array2;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The largest image side (pixels) the loader decodes; larger images are refused from their
/// header, before any pixel buffer is allocated.
pub const MAX_IMAGE_SIDE: u32 = 16_384;
/// The most bytes a decoder may allocate for one image (`image`'s own default, 512 MiB).
pub const MAX_IMAGE_ALLOC: u64 = 512 * 1024 * 1024;

/// Loads every class sub-folder of `dir`, each image resized to `size×size`.
///
/// Hidden entries (leading `.`) and plain files directly in `dir` are ignored. Inside a class
/// folder only files are read (one level, directories and directory symlinks are skipped, so a
/// symlink loop cannot recurse); every non-hidden file must be a decodable image.
///
/// # Errors
/// [`Error::Io`] or [`Error::Format`] naming the path: `dir` unreadable, fewer than 2 class
/// folders, an empty class folder, a broken symlink or symlink loop, a non-image or corrupt
/// image, an image larger than [`MAX_IMAGE_SIDE`]. [`Error::InvalidParameter`] if `size == 0`.
pub fn load_image_folder<F: Real>(dir: &Path, size: usize) -> Result<Dataset<F>> {
    load_image_folder_channels(dir, None, size, 1)
}

/// [`load_image_folder`] (every class folder, `classes = None`) or
/// [`load_image_folder_classes`] with `channels` 1 (gray) or 3 (RGB: rows of `3·size²`
/// values, channels last).
///
/// # Errors
/// Those of [`load_image_folder`]; [`Error::InvalidParameter`] if `channels` is not 1 or 3.
pub fn load_image_folder_channels<F: Real>(
    dir: &Path,
    classes: Option<&[String]>,
    size: usize,
    channels: usize,
) -> Result<Dataset<F>> {
    if channels != 1 && channels != 3 {
        return Err(Error::InvalidParameter(format!(
            "images have 1 (gray) or 3 (RGB) channels, not {channels}"
        )));
    }
    match classes {
        Some(classes) => {
            check_class_folders(dir, classes)?;
            load_classes(dir, classes, size, channels)
        }
        None => load_classes(dir, &list_class_folders(dir)?, size, channels),
    }
}

/// Like [`load_image_folder`] but only the named class folders, in the order given (which
/// fixes the labels: `classes[i]` gets label `i`).
pub fn load_image_folder_classes<F: Real>(
    dir: &Path,
    classes: &[String],
    size: usize,
) -> Result<Dataset<F>> {
    load_image_folder_channels(dir, Some(classes), size, 1)
}

fn check_class_folders(dir: &Path, classes: &[String]) -> Result<()> {
    for c in classes {
        let p = dir.join(c);
        let meta = std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?;
        if !meta.is_dir() {
            return Err(Error::format(&p, "the class is not a folder"));
        }
    }
    Ok(())
}

fn load_classes<F: Real>(
    dir: &Path,
    classes: &[String],
    size: usize,
    channels: usize,
) -> Result<Dataset<F>> {
    if size == 0 {
        return Err(Error::InvalidParameter(
            "image size must be positive".into(),
        ));
    }
    if classes.len() < 2 {
        return Err(Error::format(
            dir,
            format!(
                "found {} class folder(s); an image-folder data set needs at least 2{}",
                classes.len(),
                split_hint(dir, classes)
            ),
        ));
    }
    let mut files = Vec::new();
    for (label, class) in classes.iter().enumerate() {
        let class_dir = dir.join(class);
        let images = list_image_files(&class_dir)?;
        if images.is_empty() {
            return Err(Error::format(
                &class_dir,
                format!(
                    "the class folder has no image file{}",
                    split_hint(dir, classes)
                ),
            ));
        }
        files.extend(images.into_iter().map(|p| (p, label)));
    }
    warn_links_out(dir, files.iter().map(|(p, _)| p.as_path()));
    // The rows, decoded and then copied into the matrix: twice the data set.
    let n_features = size.saturating_mul(size).saturating_mul(channels);
    let values = (files.len() as u64).saturating_mul(n_features as u64);
    crate::io::check_memory(
        &format!(
            "{}: {} images of {size} × {size} × {channels}",
            dir.display(),
            files.len()
        ),
        values.saturating_mul(2 * std::mem::size_of::<F>() as u64),
    )?;
    // `collect` on an indexed parallel iterator keeps the input order: deterministic.
    let rows: Vec<Result<Vec<F>>> = files
        .par_iter()
        .map(|(p, _)| decode_image(p).map(|img| preprocess_channels(&img, size, channels)))
        .collect();
    let what = format!("{}: the data set", dir.display());
    let zeros = crate::io::try_zeroed(&what, files.len() * n_features)?;
    let mut inputs = Array2::from_shape_vec((files.len(), n_features), zeros)
        .map_err(|e| Error::format(dir, e.to_string()))?;
    for (mut row, values) in inputs.rows_mut().into_iter().zip(rows) {
        row.assign(&ndarray::ArrayView1::from(&values?));
    }
    Ok(Dataset {
        inputs,
        labels: files.iter().map(|&(_, l)| l).collect(),
        class_names: classes.to_vec(),
        image_size: Some((size, size)),
    })
}

/// Warns once on stderr when images of `dir` are symbolic links that lead out of it: a
/// folder of links is a common way to make a data set, so they are read, but the user hears
/// that the data set is not all inside the folder given.
fn warn_links_out<'a>(dir: &Path, files: impl Iterator<Item = &'a Path>) {
    let Ok(base) = dir.canonicalize() else {
        return;
    };
    let mut out = files.filter(|p| p.canonicalize().is_ok_and(|real| !real.starts_with(&base)));
    if let Some(first) = out.next() {
        eprintln!(
            "warning: {}: {} images are symbolic links out of the folder (the first: {}); \
             read all the same",
            dir.display(),
            1 + out.count(),
            first.display()
        );
    }
}

fn is_hidden(name: &std::ffi::OsStr) -> bool {
    name.to_string_lossy().starts_with('.')
}

/// The sorted, non-hidden entries of `dir` with their metadata (symlinks followed once).
fn sorted_entries(dir: &Path) -> Result<Vec<(PathBuf, std::fs::Metadata)>> {
    let reader = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut paths = Vec::new();
    for entry in reader {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        if !is_hidden(&entry.file_name()) {
            paths.push(entry.path());
        }
    }
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            // `metadata` follows the link once: a loop or dangling link is reported here.
            let meta = std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?;
            Ok((p, meta))
        })
        .collect()
}

fn list_class_folders(dir: &Path) -> Result<Vec<String>> {
    let mut classes = Vec::new();
    for (p, meta) in sorted_entries(dir)? {
        if meta.is_dir() {
            // The class name is the folder's: one that is not UTF-8 cannot name a class.
            let name = p.file_name().and_then(|n| n.to_str()).ok_or_else(|| {
                Error::format(
                    &p,
                    "the class folder's name is not UTF-8 text (a class name is); rename it",
                )
            })?;
            classes.push(name.to_string());
        }
    }
    if classes.is_empty() {
        return Err(Error::format(dir, "no class sub-folder found"));
    }
    Ok(classes)
}

/// The names of split folders (compared without case) that a set of classes should not hold.
const SPLIT_NAMES: [&str; 6] = ["train", "training", "test", "testing", "val", "validation"];

/// When `dir` looks like it holds train/test splits rather than classes (a "class" is named
/// like a split and holds folders), a hint to name the splits: `"; … looks like …"`; else
/// nothing.
fn split_hint(dir: &Path, classes: &[String]) -> String {
    let is_split = |c: &&String| {
        SPLIT_NAMES.contains(&c.to_lowercase().as_str())
            && sorted_entries(&dir.join(c.as_str()))
                .is_ok_and(|e| e.iter().any(|(_, meta)| meta.is_dir()))
    };
    let splits: Vec<&String> = classes.iter().filter(is_split).collect();
    let find = |names: &[&str]| {
        let hit = splits
            .iter()
            .find(|c| names.contains(&c.to_lowercase().as_str()));
        hit.map(|c| dir.join(c.as_str()).display().to_string())
    };
    match (find(&["train", "training"]), find(&["test", "testing"])) {
        (Some(train), Some(test)) => format!(
            "; {} looks like it holds train/test splits, not classes: give --data {train} \
             --test {test}",
            dir.display()
        ),
        _ if !splits.is_empty() => {
            format!(
            "; {} looks like it holds data splits ({}), not classes: give one of them as --data",
            dir.display(),
            splits.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(", ")
        )
        }
        _ => String::new(),
    }
}

fn list_image_files(class_dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(sorted_entries(class_dir)?
        .into_iter()
        .filter(|(_, meta)| meta.is_file())
        .map(|(p, _)| p)
        .collect())
}

/// The decoding limits: a huge image is refused from its header.
fn limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(MAX_IMAGE_SIDE);
    l.max_image_height = Some(MAX_IMAGE_SIDE);
    l.max_alloc = Some(MAX_IMAGE_ALLOC);
    l
}

/// Decodes one image by content, under the loader limits ([`MAX_IMAGE_SIDE`],
/// [`MAX_IMAGE_ALLOC`]): a huge image is refused from its header, before its pixels are
/// allocated. The image is turned upright by its EXIF orientation (JPEG, TIFF, WebP, PNG),
/// as a camera's portrait photo is shown.
///
/// # Errors
/// [`Error::Io`] if `path` cannot be read; [`Error::Format`] naming it if it is not an image,
/// is corrupt, or exceeds the limits.
pub fn decode_image(path: &Path) -> Result<image::DynamicImage> {
    use image::ImageDecoder;
    let file = std::io::BufReader::new(crate::io::open_regular(path)?);
    let mut reader = image::ImageReader::new(file)
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    reader.limits(limits());
    if reader.format().is_none() {
        return Err(Error::format(path, "not an image file (unknown format)"));
    }
    let refused = |e: image::ImageError| match e {
        image::ImageError::Limits(_) => Error::format(
            path,
            format!(
                "cannot decode image: {e} (at most {MAX_IMAGE_SIDE} pixels a side and {} MiB)",
                MAX_IMAGE_ALLOC >> 20
            ),
        ),
        e => Error::format(path, format!("cannot decode image: {e}")),
    };
    let mut decoder = reader.into_decoder().map_err(refused)?;
    // `ImageReader::decode`'s own check, which `into_decoder` leaves to the caller.
    limits().reserve(decoder.total_bytes()).map_err(refused)?;
    // The pixels and the converted copy every reader makes (gray, RGB), under the memory
    // limit as well as the decoder's.
    let (w, h) = decoder.dimensions();
    crate::io::check_memory(
        &format!("{}: an image of {w} × {h} pixels", path.display()),
        decoder.total_bytes().saturating_mul(2),
    )?;
    // An unreadable EXIF block leaves the pixels as stored.
    let orientation = decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms);
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(refused)?;
    img.apply_orientation(orientation);
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage, Rgba, RgbaImage};
    use std::fs;

    fn write_png_file<P, C>(path: &Path, img: &ImageBuffer<P, C>)
    where
        P: image::PixelWithColorType,
        [P::Subpixel]: image::EncodableLayout,
        C: std::ops::Deref<Target = [P::Subpixel]>,
    {
        crate::io::write_png(path, img).unwrap();
    }

    /// Two classes: RGB PNG + RGBA PNG + 16-bit gray PNG (odd sizes) and a JPEG.
    fn make_folder(root: &Path) {
        let a = root.join("alpha");
        let b = root.join("beta");
        fs::create_dir_all(&a).unwrap();
        fs::create_dir_all(&b).unwrap();
        write_png_file(
            &a.join("1.png"),
            &RgbImage::from_pixel(7, 3, Rgb([255, 255, 255])),
        );
        write_png_file(
            &a.join("2.png"),
            &RgbaImage::from_pixel(5, 9, Rgba([0, 0, 0, 128])),
        );
        let g16: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_pixel(11, 13, Luma([65535]));
        write_png_file(&b.join("a16.png"), &g16);
        let mut jpeg = Vec::new();
        GrayImage::from_pixel(8, 8, Luma([128]))
            .write_to(
                &mut std::io::Cursor::new(&mut jpeg),
                image::ImageFormat::Jpeg,
            )
            .unwrap();
        // A misleading extension: decoding is by content.
        fs::write(b.join("b.dat"), jpeg).unwrap();
        fs::write(b.join(".hidden"), b"not an image").unwrap();
        fs::write(root.join("README.md"), b"ignored").unwrap();
    }

    #[test]
    fn loads_mixed_formats_deterministically() {
        let dir = tempfile::tempdir().unwrap();
        make_folder(dir.path());
        let d: Dataset<f32> = load_image_folder(dir.path(), 4).unwrap();
        d.validate().unwrap();
        assert_eq!(d.class_names, vec!["alpha", "beta"]);
        assert_eq!(d.labels, vec![0, 0, 1, 1]);
        assert_eq!((d.n_features(), d.image_size), (16, Some((4, 4))));
        let mean = |r: usize| d.inputs.row(r).mean().unwrap();
        // White RGB → 1; black RGBA (alpha dropped) → 0; 16-bit full scale → 1;
        // JPEG gray 128 → ≈ 128/255 ≈ 0.502 (JPEG is lossy, so a tolerance).
        assert!((mean(0) - 1.0).abs() < 1e-6);
        assert!(mean(1).abs() < 1e-6);
        assert!((mean(2) - 1.0).abs() < 1e-6);
        assert!((mean(3) - 0.502).abs() < 0.02);
        let again: Dataset<f32> = load_image_folder(dir.path(), 4).unwrap();
        assert_eq!(again, d);
    }

    #[test]
    fn explicit_classes_fix_the_labels() {
        let dir = tempfile::tempdir().unwrap();
        make_folder(dir.path());
        let names = vec!["beta".to_string(), "alpha".to_string()];
        let d: Dataset<f64> = load_image_folder_classes(dir.path(), &names, 3).unwrap();
        assert_eq!(d.labels, vec![0, 0, 1, 1]);
        assert_eq!(d.class_names, names);
        let bad = vec!["alpha".to_string(), "gamma".to_string()];
        let e = load_image_folder_classes::<f64>(dir.path(), &bad, 3).unwrap_err();
        assert!(e.to_string().contains("gamma"), "{e}");
    }

    #[test]
    fn train_test_splits_get_a_hint() {
        let dir = tempfile::tempdir().unwrap();
        for split in ["train", "test"] {
            make_folder(&dir.path().join(split));
            fs::remove_file(dir.path().join(split).join("README.md")).unwrap();
        }
        let e = load_image_folder::<f32>(dir.path(), 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no image file"), "{e}");
        assert!(
            e.contains("train/test splits") && e.contains("--test"),
            "{e}"
        );
        assert!(
            e.contains(&dir.path().join("test").display().to_string()),
            "{e}"
        );
        assert_eq!(e.lines().count(), 1, "{e}");
        // Only a training split: the other error, with the hint too.
        fs::remove_dir_all(dir.path().join("test")).unwrap();
        let e = load_image_folder::<f32>(dir.path(), 4)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("at least 2") && e.contains("splits (train)"),
            "{e}"
        );
        // An empty class folder that is no split: no hint.
        let plain = tempfile::tempdir().unwrap();
        make_folder(plain.path());
        fs::create_dir(plain.path().join("gamma")).unwrap();
        let e = load_image_folder::<f32>(plain.path(), 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no image file") && !e.contains("split"), "{e}");
    }

    fn expect_error(dir: &Path, needle: &str) {
        let e = load_image_folder::<f32>(dir, 4).unwrap_err();
        assert!(
            matches!(e, Error::Format { .. } | Error::Io { .. }),
            "{e:?}"
        );
        eprintln!("{e}");
        assert!(
            e.to_string().contains(needle),
            "`{e}` should name `{needle}`"
        );
    }

    #[test]
    fn structural_errors_name_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("root");
        fs::create_dir_all(&root).unwrap();
        expect_error(&root, "root");
        fs::create_dir_all(root.join("only")).unwrap();
        write_png_file(&root.join("only/x.png"), &GrayImage::new(2, 2));
        expect_error(&root, "at least 2");
        fs::create_dir_all(root.join("empty")).unwrap();
        expect_error(&root, "empty");
        expect_error(&dir.path().join("missing"), "missing");
    }

    #[cfg(unix)]
    #[test]
    fn a_class_folder_whose_name_is_not_utf8_is_named_in_the_error() {
        use std::os::unix::ffi::OsStrExt;
        let dir = tempfile::tempdir().unwrap();
        let odd = std::ffi::OsStr::from_bytes(b"caf\xe9");
        for c in [std::ffi::OsStr::new("a"), odd] {
            fs::create_dir_all(dir.path().join(c)).unwrap();
            write_png_file(&dir.path().join(c).join("ok.png"), &GrayImage::new(3, 3));
        }
        let e = load_image_folder::<f32>(dir.path(), 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("caf\u{fffd}") && e.contains("not UTF-8"), "{e}");
    }

    /// A class folder with one good image and `name` holding `bytes`.
    fn folder_with(name: &str, bytes: &[u8]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for c in ["a", "b"] {
            fs::create_dir_all(dir.path().join(c)).unwrap();
            write_png_file(&dir.path().join(c).join("ok.png"), &GrayImage::new(3, 3));
        }
        fs::write(dir.path().join("b").join(name), bytes).unwrap();
        dir
    }

    #[test]
    fn color_folders_give_rgb_rows() {
        let dir = tempfile::tempdir().unwrap();
        for (class, rgb) in [("red", [255, 0, 0]), ("teal", [0, 128, 128])] {
            fs::create_dir(dir.path().join(class)).unwrap();
            write_png_file(
                &dir.path().join(class).join("x.png"),
                &RgbImage::from_pixel(5, 3, Rgb(rgb)),
            );
        }
        let d: Dataset<f32> = load_image_folder_channels(dir.path(), None, 2, 3).unwrap();
        assert_eq!(
            (d.n_features(), d.channels(), d.image_size),
            (12, 3, Some((2, 2)))
        );
        let teal = d.inputs.row(1).to_vec();
        for px in teal.chunks(3) {
            assert_eq!(px[0], 0.0, "{teal:?}");
            assert!(
                px[1..].iter().all(|&v| (v - 128.0 / 255.0).abs() < 1e-6),
                "{teal:?}"
            );
        }
        let gray: Dataset<f32> = load_image_folder(dir.path(), 2).unwrap();
        assert_eq!((gray.n_features(), gray.channels()), (4, 1));
        let e = load_image_folder_channels::<f32>(dir.path(), None, 2, 2).unwrap_err();
        assert!(e.to_string().contains("1 (gray) or 3 (RGB)"), "{e}");
    }

    #[test]
    fn bad_files_name_the_file() {
        let d = folder_with("notes.txt", b"hello, not an image");
        expect_error(d.path(), "notes.txt");
        let mut png = Vec::new();
        GrayImage::from_pixel(40, 40, Luma([9]))
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        let d = folder_with("cut.png", &png[..png.len() / 2]);
        expect_error(d.path(), "cut.png");
    }

    /// A minimal EXIF block (a little-endian TIFF header and one IFD entry) holding only the
    /// orientation tag 0x0112 = `value`.
    fn exif_orientation(value: u16) -> Vec<u8> {
        let mut t = b"II*\0".to_vec();
        t.extend_from_slice(&8u32.to_le_bytes()); // the IFD follows the header
        t.extend_from_slice(&1u16.to_le_bytes()); // one entry
        t.extend_from_slice(&0x0112u16.to_le_bytes()); // Orientation
        t.extend_from_slice(&3u16.to_le_bytes()); // SHORT
        t.extend_from_slice(&1u32.to_le_bytes()); // one value
        t.extend_from_slice(&value.to_le_bytes());
        t.extend_from_slice(&[0, 0, 0, 0, 0, 0]); // padding, then no next IFD
        t
    }

    #[test]
    fn exif_orientation_turns_the_photo_upright() {
        use image::ImageEncoder;
        // Stored 4 wide, 2 high, left half black, right half white; EXIF 6 ("rotate 90°
        // clockwise to view") makes it 2 wide, 4 high, the top half black.
        let stored = GrayImage::from_fn(4, 2, |x, _| Luma([if x < 2 { 0 } else { 255 }]));
        let mut jpeg = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 100);
        enc.set_exif_metadata(exif_orientation(6)).unwrap();
        enc.write_image(stored.as_raw(), 4, 2, image::ExtendedColorType::L8)
            .unwrap();
        let d = folder_with("portrait.jpg", &jpeg);
        let img = decode_image(&d.path().join("b").join("portrait.jpg"))
            .unwrap()
            .to_luma8();
        assert_eq!(img.dimensions(), (2, 4));
        assert!(img.get_pixel(0, 0)[0] < 60 && img.get_pixel(1, 3)[0] > 200);
    }

    /// A PNG header (signature, IHDR, IEND) claiming `w×h` 8-bit gray, with valid CRCs.
    fn png_header_only(w: u32, h: u32) -> Vec<u8> {
        let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
        let chunk = |out: &mut Vec<u8>, kind: &[u8], data: &[u8]| {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let mut crc = flate2::Crc::new();
            crc.update(kind);
            crc.update(data);
            out.extend_from_slice(kind);
            out.extend_from_slice(data);
            out.extend_from_slice(&crc.sum().to_be_bytes());
        };
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&w.to_be_bytes());
        ihdr.extend_from_slice(&h.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // depth 8, gray, deflate, filter 0, no interlace
        chunk(&mut out, b"IHDR", &ihdr);
        chunk(&mut out, b"IEND", &[]);
        out
    }

    #[test]
    fn huge_image_is_refused_from_its_header() {
        // 20000 > MAX_IMAGE_SIDE; 20000² bytes = 400 MB would be allocated otherwise.
        let d = folder_with("huge.png", &png_header_only(20_000, 20_000));
        expect_error(d.path(), "huge.png");
    }

    #[cfg(unix)]
    #[test]
    fn symlink_loops_do_not_hang() {
        let d = folder_with("zz.png", &png_header_only(1, 1));
        fs::remove_file(d.path().join("b/zz.png")).unwrap();
        // A directory link back to its parent: skipped (no recursion).
        std::os::unix::fs::symlink("..", d.path().join("b/up")).unwrap();
        let ok: Dataset<f32> = load_image_folder(d.path(), 2).unwrap();
        assert_eq!(ok.len(), 2);
        // A link to itself: the OS reports a loop, named in the error.
        std::os::unix::fs::symlink("self", d.path().join("b/self")).unwrap();
        expect_error(d.path(), "self");
    }

    /// Copies a few real IKEA photos (if the shared data is present) and loads them at 50×50.
    #[test]
    fn loads_real_ikea_photos_if_present() {
        let src = Path::new("/work/shared/data/ikea");
        if !src.join("chair").is_dir() || !src.join("couch").is_dir() {
            eprintln!("skipped: {} not present", src.display());
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        for class in ["chair", "couch"] {
            let to = dir.path().join(class);
            fs::create_dir_all(&to).unwrap();
            let files = list_image_files(&src.join(class)).unwrap();
            for f in files.iter().take(5) {
                fs::copy(f, to.join(f.file_name().unwrap())).unwrap();
            }
        }
        let d: Dataset<f32> = load_image_folder(dir.path(), 50).unwrap();
        d.validate().unwrap();
        assert_eq!(d.class_counts(), vec![5, 5]);
        assert_eq!(d.n_features(), 2500);
        assert!(d.inputs.iter().all(|&v| (0.0..=1.0).contains(&v)));
    }
}
