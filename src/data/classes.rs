//! `classes.json`, the labels of a model saved by the Python package
//! (`StackedAutoencoderClassifier.save`): their numpy dtype and values, so that a loaded model
//! gives back integer labels as integers (the model itself holds their text). The one reader
//! of the file, bounded: a regular file only (a FIFO would block, a link to `/dev/zero`
//! never ends), at most [`MAX_CLASSES_BYTES`], JSON nested no deeper than serde's limit, and a
//! dtype checked before anything is allocated from it: one of the kinds `save` writes
//! (integers, booleans, floats, text, objects holding text), text at most
//! [`MAX_LABEL_CHARS`] wide (a 70-byte file must not declare a 9 GB array), every value of
//! that kind and in its range.
//!
//! The record: `{"dtype": "<i8", "classes": [0, 1, 2]}`; the dtype is numpy's `dtype.str`
//! (byte order `<`, `>`, `|` or `=`, a kind, a size in bytes, in characters for `U`).

use crate::error::{Error, Result};
use std::path::Path;

/// The file name beside the model's own files.
pub const CLASSES_FILE: &str = "classes.json";

/// The largest `classes.json` read (one of 1000 long class names is under 100 kB).
pub const MAX_CLASSES_BYTES: u64 = 16 << 20;

/// The widest text label a `U` dtype may declare, in characters.
pub const MAX_LABEL_CHARS: usize = 4096;

/// The labels of a `classes.json`, of the kind its dtype says.
#[derive(Clone, Debug, PartialEq)]
pub enum Labels {
    /// `i1`, `i2`, `i4`, `i8`.
    Int(Vec<i64>),
    /// `u1`, `u2`, `u4`, `u8`.
    UInt(Vec<u64>),
    /// `b1`.
    Bool(Vec<bool>),
    /// `f2`, `f4`, `f8`: finite.
    Float(Vec<f64>),
    /// `U<n>` (at most n characters each) and `O` (objects, here text).
    Text(Vec<String>),
}

impl Labels {
    /// How many labels.
    pub fn len(&self) -> usize {
        match self {
            Self::Int(v) => v.len(),
            Self::UInt(v) => v.len(),
            Self::Bool(v) => v.len(),
            Self::Float(v) => v.len(),
            Self::Text(v) => v.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A checked `classes.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassesRecord {
    /// numpy's `dtype.str`, checked ([`Labels`] says which kinds).
    pub dtype: String,
    pub labels: Labels,
}

/// The kinds of dtype `save` writes, parsed from numpy's `dtype.str`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Int(u32),
    UInt(u32),
    Bool,
    Float,
    Text(usize),
    Object,
}

/// The kind of `dtype`, or why it is not one that `save` writes.
fn parse_dtype(dtype: &str) -> std::result::Result<Kind, String> {
    let shown: String = dtype.chars().take(24).collect();
    let bad = || format!("dtype {shown:?} is not one that save writes");
    let mut chars = dtype.chars();
    let (Some(order), Some(kind)) = (chars.next(), chars.next()) else {
        return Err(bad());
    };
    if !"<>|=".contains(order) {
        return Err(bad());
    }
    let size = chars.as_str();
    if size.len() > 19 || !size.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let n: Option<u64> = size.parse().ok();
    match (kind, n) {
        ('i', Some(n @ (1 | 2 | 4 | 8))) => Ok(Kind::Int(8 * n as u32)),
        ('u', Some(n @ (1 | 2 | 4 | 8))) => Ok(Kind::UInt(8 * n as u32)),
        ('b', Some(1)) => Ok(Kind::Bool),
        ('f', Some(2 | 4 | 8)) => Ok(Kind::Float),
        ('U', Some(n)) if n > MAX_LABEL_CHARS as u64 => Err(format!(
            "dtype {shown:?} is wider than {MAX_LABEL_CHARS} characters"
        )),
        ('U', Some(n)) if n >= 1 => Ok(Kind::Text(n as usize)),
        ('O', None) => Ok(Kind::Object),
        _ => Err(bad()),
    }
}

/// The value `v` (the `i`-th label) as shown in an error: at most 40 characters.
fn shown(v: &serde_json::Value) -> String {
    let text = v.to_string();
    match text.char_indices().nth(40) {
        Some((end, _)) => format!("{}…", &text[..end]),
        None => text,
    }
}

/// A `classes.json` from its bytes; `path` names it in errors.
///
/// # Errors
/// [`Error::Format`] naming `path`: not JSON (or nested too deep), not an object with a
/// `dtype` string and a `classes` list, a dtype that `save` does not write, a value not of
/// the dtype's kind or out of its range (the first one named).
pub fn parse_classes(bytes: &[u8], path: &Path) -> Result<ClassesRecord> {
    let bad = |m: String| Error::format(path, m);
    if bytes.len() as u64 > MAX_CLASSES_BYTES {
        return Err(bad(format!(
            "larger than the limit of {} MiB",
            MAX_CLASSES_BYTES >> 20
        )));
    }
    let value: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| bad(format!("not valid JSON: {e}")))?;
    let serde_json::Value::Object(record) = value else {
        return Err(bad("not a JSON object".into()));
    };
    let (Some(serde_json::Value::String(dtype)), Some(serde_json::Value::Array(values))) =
        (record.get("dtype"), record.get("classes"))
    else {
        return Err(bad("needs a \"dtype\" string and a \"classes\" list".into()));
    };
    let kind = parse_dtype(dtype).map_err(bad)?;
    let wrong = |i: usize, v: &serde_json::Value, what: &str| {
        bad(format!(
            "label {i} ({}) is not {what} (dtype {dtype})",
            shown(v)
        ))
    };
    let labels = match kind {
        Kind::Int(bits) => {
            let (lo, hi) = (-(1i128 << (bits - 1)), (1i128 << (bits - 1)) - 1);
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                match v.as_i64() {
                    Some(x) if (lo..=hi).contains(&i128::from(x)) => out.push(x),
                    _ => return Err(wrong(i, v, &format!("an integer of {bits} bits"))),
                }
            }
            Labels::Int(out)
        }
        Kind::UInt(bits) => {
            let hi = u64::MAX >> (64 - bits);
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                match v.as_u64() {
                    Some(x) if x <= hi => out.push(x),
                    _ => {
                        let what = format!("an unsigned integer of {bits} bits");
                        return Err(wrong(i, v, &what));
                    }
                }
            }
            Labels::UInt(out)
        }
        Kind::Bool => {
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                out.push(v.as_bool().ok_or_else(|| wrong(i, v, "a boolean"))?);
            }
            Labels::Bool(out)
        }
        Kind::Float => {
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                match v.as_f64() {
                    Some(x) if x.is_finite() && v.is_number() => out.push(x),
                    _ => return Err(wrong(i, v, "a finite number")),
                }
            }
            Labels::Float(out)
        }
        Kind::Text(width) => {
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                match v.as_str() {
                    Some(t) if t.chars().count() <= width => out.push(t.to_string()),
                    _ => {
                        let what = format!("text of at most {width} characters");
                        return Err(wrong(i, v, &what));
                    }
                }
            }
            Labels::Text(out)
        }
        Kind::Object => {
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                match v.as_str() {
                    Some(t) if t.chars().count() <= MAX_LABEL_CHARS => out.push(t.to_string()),
                    _ => {
                        let what = format!("text of at most {MAX_LABEL_CHARS} characters");
                        return Err(wrong(i, v, &what));
                    }
                }
            }
            Labels::Text(out)
        }
    };
    Ok(ClassesRecord {
        dtype: dtype.clone(),
        labels,
    })
}

/// Reads and checks `path` ([`parse_classes`]): a regular file (symbolic links followed;
/// opened without blocking, so that a FIFO is refused, not waited on) of at most
/// [`MAX_CLASSES_BYTES`], counted while reading too.
///
/// # Errors
/// [`Error::Io`] if it cannot be opened or read; [`Error::Format`] for a file that is not a
/// regular one, too long, or not a record [`parse_classes`] takes.
pub fn read_classes(path: &Path) -> Result<ClassesRecord> {
    use std::io::Read;
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::format(path, "not a regular file"));
    }
    let too_long = || {
        Error::format(
            path,
            format!("larger than the limit of {} MiB", MAX_CLASSES_BYTES >> 20),
        )
    };
    if meta.len() > MAX_CLASSES_BYTES {
        return Err(too_long());
    }
    let mut bytes = Vec::new();
    file.take(MAX_CLASSES_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > MAX_CLASSES_BYTES {
        return Err(too_long());
    }
    parse_classes(&bytes, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ClassesRecord> {
        parse_classes(text.as_bytes(), Path::new("m/classes.json"))
    }

    #[test]
    fn what_save_writes_is_read_back() {
        let cases = [
            (
                r#"{"dtype": "<i8", "classes": [0, -3, 9]}"#,
                Labels::Int(vec![0, -3, 9]),
            ),
            (
                r#"{"dtype": "|u1", "classes": [250, 255]}"#,
                Labels::UInt(vec![250, 255]),
            ),
            (
                r#"{"dtype": "<f8", "classes": [1.0, 2.5]}"#,
                Labels::Float(vec![1.0, 2.5]),
            ),
            (
                r#"{"dtype": "|b1", "classes": [false, true]}"#,
                Labels::Bool(vec![false, true]),
            ),
            (
                r#"{"dtype": "<U3", "classes": ["cat", "é"]}"#,
                Labels::Text(vec!["cat".into(), "é".into()]),
            ),
            (
                r#"{"dtype": "|O", "classes": ["a"]}"#,
                Labels::Text(vec!["a".into()]),
            ),
        ];
        for (text, labels) in cases {
            let r = parse(text).unwrap();
            assert_eq!(r.labels, labels, "{text}");
        }
    }

    #[test]
    fn hostile_records_are_one_clear_error_naming_the_file() {
        let deep = format!(
            r#"{{"dtype": "<i8", "classes": {}{}}}"#,
            "[".repeat(100_000),
            "]".repeat(100_000)
        );
        let cases = [
            (
                r#"{"dtype": "<U1000000000", "classes": ["0"]}"#,
                "wider than 4096",
            ),
            (
                r#"{"dtype": "V1000000000", "classes": [0]}"#,
                "not one that save writes",
            ),
            (
                r#"{"dtype": "<i3", "classes": [0]}"#,
                "not one that save writes",
            ),
            (r#"{"dtype": "<i8", "classes": "0"}"#, "a \"classes\" list"),
            (r#"[1, 2]"#, "not a JSON object"),
            (
                r#"{"dtype": "|i1", "classes": [128]}"#,
                "label 0 (128) is not an integer of 8",
            ),
            (
                r#"{"dtype": "<u2", "classes": [-1]}"#,
                "unsigned integer of 16",
            ),
            (
                r#"{"dtype": "<U2", "classes": ["abc"]}"#,
                "at most 2 characters",
            ),
            (r#"{"dtype": "|b1", "classes": [1]}"#, "a boolean"),
            (r#"{"dtype": "<f8", "classes": ["1"]}"#, "a finite number"),
            (r#"{"dtype": "<f8", "classes": [1e400]}"#, "not valid JSON"),
            (deep.as_str(), "not valid JSON"),
        ];
        for (text, needle) in cases {
            let e = parse(text).unwrap_err().to_string();
            assert!(
                e.starts_with("m/classes.json: ") && e.contains(needle),
                "{e}"
            );
            assert!(e.len() < 300 && !e.contains('\n'), "{e}");
        }
    }

    #[cfg(unix)]
    #[test]
    fn only_a_bounded_regular_file_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let zero = dir.path().join("zero.json");
        std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
        let e = read_classes(&zero).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let fifo = dir.path().join("fifo.json");
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a NUL-terminated path this test owns.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        let e = read_classes(&fifo).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let big = dir.path().join("big.json");
        let mut text = vec![b' '; (MAX_CLASSES_BYTES + 1) as usize];
        text.extend_from_slice(br#"{"dtype": "<i8", "classes": [0]}"#);
        std::fs::write(&big, text).unwrap();
        let e = read_classes(&big).unwrap_err().to_string();
        assert!(e.contains("larger than the limit of 16 MiB"), "{e}");
        let ok = dir.path().join("classes.json");
        std::fs::write(&ok, br#"{"dtype": "<i8", "classes": [4, 2]}"#).unwrap();
        assert_eq!(read_classes(&ok).unwrap().labels, Labels::Int(vec![4, 2]));
    }
}
