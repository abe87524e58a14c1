//! The user docs against what they point at: `README.md`, `CHANGELOG.md`, `BENCHMARKS.md`,
//! `experiments/README.md` and every Markdown file under `docs/` (the book is `docs/src/`).
//! Runs without mdbook.
//!
//! 1. **Links.** Every relative link and image resolves to a file or folder of the repository.
//!    A `#anchor` into a Markdown file names one of its headings (the slug GitHub and mdBook
//!    both give it: lower case, spaces to `-`, other punctuation dropped, `-1`, `-2` … for
//!    repeats); a `#/json/pointer` into a JSON file names a value in it. External links
//!    (`http:`, `https:`, `mailto:`) are not fetched. Every page under `docs/src/` is in
//!    `SUMMARY.md`.
//! 2. **Figures.** A figure followed by a marker `<!-- r: FILE#/json/pointer -->` must equal
//!    the value at that pointer of that results file (one `reproduce` or another command
//!    wrote, committed under `docs/src/results/`). FILE is relative to the page, or a name
//!    that the page declared with `<!-- results: NAME=PATH -->` (or `NAME/file.json` for a
//!    NAME that is a folder); with FILE left out, the page's `<!-- results: PATH -->`. The figure is the number (with an optional unit, and an
//!    optional `± number`) right before the marker. How it is compared, by the JSON value:
//!    - a number: the page's number, with `%` read as hundredths, must be the value rounded
//!      to the page's decimals (`86.3%` for 0.86296…, `437 s` for 436.9);
//!    - `{"mean": m, "std": s}`: the page's `m ± s` (both in points with `%`), or `m` alone;
//!    - a string: the page's figure as written (a transcribed figure, or a range such as
//!      `1.27–1.43×`);
//!    - an array: the marker sits in the first cell of a table row, and the row's other
//!      cells are compared with the array's elements in turn by the rules above (`null`
//!      skips a cell).
//!
//!    Markers in code blocks and code spans are examples, not markers.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Markdown files the tests read, relative to the repository's root.
fn doc_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = [
        "README.md",
        "CHANGELOG.md",
        "BENCHMARKS.md",
        "experiments/README.md",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    let mut stack = vec![root().join("docs")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                if path.file_name() != Some("book".as_ref()) {
                    stack.push(path);
                }
            } else if path.extension() == Some("md".as_ref()) {
                files.push(path.strip_prefix(root()).unwrap().to_path_buf());
            }
        }
    }
    files.sort();
    files
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(root().join(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

// ---------------------------------------------------------------------------------------
// Links

/// The heading ids of a Markdown text, as GitHub and mdBook make them.
fn heading_ids(text: &str) -> BTreeSet<String> {
    use pulldown_cmark::{Event, Parser, Tag, TagEnd};
    let mut ids = BTreeSet::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut heading: Option<String> = None;
    for event in Parser::new_ext(text, pulldown_cmark::Options::all()) {
        match event {
            Event::Start(Tag::Heading { .. }) => heading = Some(String::new()),
            Event::Text(t) | Event::Code(t) => {
                if let Some(h) = heading.as_mut() {
                    h.push_str(&t);
                }
            }
            Event::End(TagEnd::Heading(_)) => {
                let slug = slug(&heading.take().unwrap());
                let n = seen.entry(slug.clone()).or_insert(0);
                ids.insert(if *n == 0 {
                    slug.clone()
                } else {
                    format!("{slug}-{n}")
                });
                *n += 1;
            }
            _ => {}
        }
    }
    ids
}

fn slug(heading: &str) -> String {
    heading
        .trim()
        .chars()
        .filter_map(|c| {
            if c.is_alphanumeric() || c == '_' || c == '-' {
                Some(c.to_lowercase().next().unwrap())
            } else if c.is_whitespace() {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

/// The destinations of a Markdown text's links and images.
fn link_targets(text: &str) -> Vec<String> {
    use pulldown_cmark::{Event, Parser, Tag};
    Parser::new_ext(text, pulldown_cmark::Options::all())
        .filter_map(|event| match event {
            Event::Start(Tag::Link { dest_url, .. })
            | Event::Start(Tag::Image { dest_url, .. }) => Some(dest_url.to_string()),
            _ => None,
        })
        .collect()
}

/// `dir/../x` → `x`, without touching the file system.
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// Why the link `target` of the page `page` (relative to the root) does not resolve, if it
/// does not.
fn check_link(page: &Path, page_text: &str, target: &str) -> Result<(), String> {
    if target.contains("://") || target.starts_with("mailto:") {
        return Ok(());
    }
    let (file, anchor) = match target.split_once('#') {
        Some((f, a)) => (f, Some(a)),
        None => (target, None),
    };
    let file = file.replace("%20", " ");
    let (path, text) = if file.is_empty() {
        (page.to_path_buf(), Some(page_text.to_string()))
    } else {
        let path = normalize(&page.parent().unwrap().join(&file));
        if path.starts_with("..") {
            return Err(format!("{target}: leaves the repository"));
        }
        if !root().join(&path).exists() {
            return Err(format!("{target}: no such file ({})", path.display()));
        }
        (path, None)
    };
    let Some(anchor) = anchor else { return Ok(()) };
    match path.extension().and_then(|e| e.to_str()) {
        Some("md") => {
            let text = text.unwrap_or_else(|| read(&path));
            if heading_ids(&text).contains(anchor) {
                Ok(())
            } else {
                Err(format!(
                    "{target}: no heading #{anchor} in {}",
                    path.display()
                ))
            }
        }
        Some("json") => {
            let value: Value =
                serde_json::from_str(&read(&path)).map_err(|e| format!("{target}: {e}"))?;
            value
                .pointer(anchor)
                .map(|_| ())
                .ok_or_else(|| format!("{target}: no value at {anchor} in {}", path.display()))
        }
        _ => Err(format!(
            "{target}: an anchor into a file that has no headings"
        )),
    }
}

#[test]
fn every_link_resolves() {
    let mut broken = Vec::new();
    for page in doc_files() {
        let text = read(&page);
        for target in link_targets(&text) {
            if let Err(e) = check_link(&page, &text, &target) {
                broken.push(format!("{}: {e}", page.display()));
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_summary_lists_every_page() {
    let summary = read(Path::new("docs/src/SUMMARY.md"));
    let listed: BTreeSet<PathBuf> = link_targets(&summary)
        .iter()
        .map(|t| Path::new("docs/src").join(t))
        .collect();
    let pages: Vec<PathBuf> = doc_files()
        .into_iter()
        .filter(|p| p.starts_with("docs/src") && p != Path::new("docs/src/SUMMARY.md"))
        .filter(|p| !listed.contains(p))
        .collect();
    assert!(
        pages.is_empty(),
        "pages of the book that SUMMARY.md does not list: {pages:?}"
    );
}

#[test]
fn links_and_anchors_are_checked_as_meant() {
    let page = Path::new("docs/src/reference/cli.md");
    let text = read(page);
    assert!(check_link(page, &text, "#synopsis").is_ok());
    assert!(check_link(page, &text, "#no-such-heading").is_err());
    assert!(check_link(page, &text, "configs.md#rules").is_ok());
    assert!(check_link(page, &text, "configs.md#nope").is_err());
    assert!(check_link(page, &text, "no-such-page.md").is_err());
    assert!(check_link(page, &text, "../../../Cargo.toml").is_ok());
    assert!(check_link(page, &text, "../../../../outside").is_err());
    assert!(check_link(page, &text, "https://example.org/#x").is_ok());
    assert_eq!(
        slug("Office objects and the localizer (Table 1)"),
        "office-objects-and-the-localizer-table-1"
    );
    assert_eq!(slug("`bidirnet features`: once"), "bidirnet-features-once");
    let ids = heading_ids("# A\n\n## A\n\n## B `c`\n");
    assert_eq!(ids, ["a", "a-1", "b-c"].map(String::from).into());
}

// ---------------------------------------------------------------------------------------
// Figures

/// A figure as a page writes it: `86.3%`, `437 s`, `0.245 ± 0.069`, `85.4% ± 1.4`.
#[derive(Debug, PartialEq)]
struct Figure {
    text: String,
    number: String,
    unit: String,
    plus_minus: Option<(String, String)>,
}

const UNITS: [&str; 12] = [
    "%", "×", "ms", "min", "s", "MiB", "MB", "GB/s", "GB", "KB", "GFLOP/s", "points",
];

/// `s` as a whole is a figure.
fn parse_figure(s: &str) -> Option<Figure> {
    let text = s.trim().replace('−', "-");
    let (number, rest) = take_number(&text)?;
    // a range, `1.27–1.43×`: compared as written (a transcribed string)
    let (number, rest) = match rest.strip_prefix('–').and_then(take_number) {
        Some((_, r)) => (&text[..text.len() - r.len()], r),
        None => (number, rest),
    };
    let (unit, rest) = take_unit(rest);
    let rest = rest.trim_start();
    let plus_minus = if let Some(r) = rest.strip_prefix('±') {
        let (n, r) = take_number(r.trim_start())?;
        let (u, r) = take_unit(r);
        if !r.trim().is_empty() {
            return None;
        }
        Some((n.to_string(), u.to_string()))
    } else if rest.is_empty() {
        None
    } else {
        return None;
    };
    Some(Figure {
        text: s.trim().to_string(),
        number: number.to_string(),
        unit: unit.to_string(),
        plus_minus,
    })
}

fn take_number(s: &str) -> Option<(&str, &str)> {
    let b = s.as_bytes();
    let mut i = usize::from(b.first() == Some(&b'-'));
    let digits = |i: &mut usize| {
        let start = *i;
        while *i < b.len() && b[*i].is_ascii_digit() {
            *i += 1;
        }
        *i > start
    };
    if !digits(&mut i) {
        return None;
    }
    if i + 1 < b.len() && b[i] == b'.' && b[i + 1].is_ascii_digit() {
        i += 1;
        digits(&mut i);
    }
    Some((&s[..i], &s[i..]))
}

fn take_unit(s: &str) -> (&str, &str) {
    let t = s.strip_prefix(' ').unwrap_or(s);
    for u in UNITS {
        if let Some(rest) = t.strip_prefix(u) {
            if !rest.starts_with(|c: char| c.is_alphanumeric()) {
                return (u, rest);
            }
        }
    }
    ("", s)
}

/// The figure that ends `prefix` (the text of its line before a marker), `**` and spaces
/// aside: the longest tail of it that is a figure and starts after a word boundary.
fn figure_before(prefix: &str) -> Option<Figure> {
    let p = prefix.trim_end().trim_end_matches('*').trim_end();
    let mut starts: Vec<usize> = p.char_indices().map(|(i, _)| i).collect();
    starts.retain(|&i| p.len() - i <= 40);
    for i in starts {
        let before = p[..i].chars().next_back();
        if before.is_some_and(|c| c.is_alphanumeric() || c == '.' || c == '-') {
            continue;
        }
        if let Some(f) = parse_figure(p[i..].trim_start_matches('*')) {
            return Some(f);
        }
    }
    None
}

fn decimals(number: &str) -> usize {
    number.split_once('.').map_or(0, |(_, d)| d.len())
}

/// `value` shown with the decimals of `shown` (a number as written).
fn same_number(shown: &str, value: f64) -> bool {
    let formatted = format!("{:.*}", decimals(shown), value);
    // a value just below zero rounds to "-0.0", which a page writes "0.0"
    formatted == shown
        || formatted
            .strip_prefix('-')
            .is_some_and(|f| f == shown && f.parse() == Ok(0.0))
}

/// Why `figure` is not `value` (see the module header), if it is not.
fn compare(figure: &Figure, value: &Value) -> Result<(), String> {
    let scale = |unit: &str| if unit == "%" { 100.0 } else { 1.0 };
    let wrong = |expected: String| {
        Err(format!(
            "the page says {}, the file {expected}",
            figure.text
        ))
    };
    match value {
        Value::Number(n) => {
            let v = n.as_f64().unwrap() * scale(&figure.unit);
            if figure.plus_minus.is_some() || figure.number.contains('–') {
                return wrong(format!("{v} (no ±)"));
            }
            if same_number(&figure.number, v) {
                Ok(())
            } else {
                wrong(format!(
                    "{v} ({:.*}{})",
                    decimals(&figure.number),
                    v,
                    figure.unit
                ))
            }
        }
        Value::Object(o) if o.contains_key("mean") && o.contains_key("std") => {
            let (Some(mean), Some(std)) = (o["mean"].as_f64(), o["std"].as_f64()) else {
                return wrong(format!("{value} (not numbers)"));
            };
            let Some((sd_number, sd_unit)) = &figure.plus_minus else {
                // the mean alone
                let m = mean * scale(&figure.unit);
                return if same_number(&figure.number, m) {
                    Ok(())
                } else {
                    wrong(format!("a mean of {:.*}", decimals(&figure.number), m))
                };
            };
            let s = if figure.unit == "%" {
                100.0
            } else {
                scale(sd_unit)
            };
            let (m, sd) = (mean * scale(&figure.unit), std * s);
            if same_number(&figure.number, m) && same_number(sd_number, sd) {
                Ok(())
            } else {
                wrong(format!(
                    "{:.*} ± {:.*}",
                    decimals(&figure.number),
                    m,
                    decimals(sd_number),
                    sd
                ))
            }
        }
        Value::String(s) => {
            let norm = |t: &str| t.split_whitespace().collect::<Vec<_>>().join(" ");
            if norm(s) == norm(&figure.text) {
                Ok(())
            } else {
                wrong(format!("{s:?}"))
            }
        }
        other => wrong(format!("{other} (not a figure)")),
    }
}

/// Cells of a Markdown table row (`\|` read as `|`), trimmed.
fn row_cells(line: &str) -> Vec<String> {
    let inner = line.trim().trim_start_matches('|');
    let inner = inner.strip_suffix('|').unwrap_or(inner);
    inner
        .replace("\\|", "\u{0}")
        .split('|')
        .map(|c| c.replace('\u{0}', "|").trim().to_string())
        .collect()
}

/// A marker's results: the file (resolved against the page's declarations) and the pointer.
struct Marker {
    file: PathBuf,
    pointer: String,
}

/// Every marked figure of a page checked against its file; the errors, one a line.
fn check_figures(page: &Path, text: &str, base: &Path) -> Vec<String> {
    let mut errors = Vec::new();
    let mut aliases: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut default: Option<PathBuf> = None;
    let mut files: BTreeMap<PathBuf, Result<Value, String>> = BTreeMap::new();
    let dir = page.parent().unwrap();
    let mut marked = 0;
    let mut fenced = false;
    for (n, line) in text.lines().enumerate() {
        let here = format!("{}:{}", page.display(), n + 1);
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        let mut offset = 0;
        while let Some(start) = rest.find("<!--") {
            let Some(len) = rest[start..].find("-->") else {
                break;
            };
            let comment = rest[start + 4..start + len].trim();
            let at = offset + start;
            offset += start + len + 3;
            rest = &rest[start + len + 3..];
            // in a code span: an example, not a marker
            if line[..at].matches('`').count() % 2 == 1 {
                continue;
            }
            if let Some(decl) = comment.strip_prefix("results:") {
                let decl = decl.trim();
                match decl.split_once('=') {
                    Some((name, path)) => {
                        aliases.insert(name.trim().to_string(), normalize(&dir.join(path.trim())));
                    }
                    None => default = Some(normalize(&dir.join(decl))),
                }
                continue;
            }
            let Some(reference) = comment.strip_prefix("r:") else {
                continue;
            };
            marked += 1;
            let reference = reference.trim();
            let Some((file, pointer)) = reference.split_once('#') else {
                errors.push(format!("{here}: marker {reference:?} has no #pointer"));
                continue;
            };
            let file = if file.is_empty() {
                match &default {
                    Some(d) => d.clone(),
                    None => {
                        errors.push(format!(
                            "{here}: marker {reference:?} but no <!-- results: FILE -->"
                        ));
                        continue;
                    }
                }
            } else {
                // a declared name, a declared name as a folder (`name/file.json`), or a path
                let (head, tail) = file.split_once('/').unwrap_or((file, ""));
                match (aliases.get(file), aliases.get(head)) {
                    (Some(path), _) => path.clone(),
                    (None, Some(folder)) => folder.join(tail),
                    (None, None) => normalize(&dir.join(file)),
                }
            };
            let marker = Marker {
                file,
                pointer: pointer.to_string(),
            };
            let json = files.entry(marker.file.clone()).or_insert_with(|| {
                let path = base.join(&marker.file);
                std::fs::read_to_string(&path)
                    .map_err(|e| format!("{}: {e}", marker.file.display()))
                    .and_then(|t| {
                        serde_json::from_str(&t)
                            .map_err(|e| format!("{}: {e}", marker.file.display()))
                    })
            });
            let value = match json {
                Ok(v) => match v.pointer(&marker.pointer) {
                    Some(v) => v,
                    None => {
                        errors.push(format!(
                            "{here}: no value at {} in {}",
                            marker.pointer,
                            marker.file.display()
                        ));
                        continue;
                    }
                },
                Err(e) => {
                    errors.push(format!("{here}: {e}"));
                    continue;
                }
            };
            let result = if let Value::Array(items) = value {
                check_row(line, at, items)
            } else {
                match figure_before(&line[..at]) {
                    Some(f) => compare(&f, value),
                    None => Err("no figure before the marker".to_string()),
                }
            };
            if let Err(e) = result {
                errors.push(format!(
                    "{here}: {e} ({}#{})",
                    marker.file.display(),
                    marker.pointer
                ));
            }
        }
    }
    if (default.is_some() || !aliases.is_empty()) && marked == 0 {
        errors.push(format!(
            "{}: declares results files but marks no figure",
            page.display()
        ));
    }
    errors
}

/// A row marker (at byte `at` of `line`, in its first cell) against an array.
fn check_row(line: &str, at: usize, items: &[Value]) -> Result<(), String> {
    let cells = row_cells(line);
    if !line.trim_start().starts_with('|') || row_cells(&line[..at]).len() != 1 {
        return Err("a marker of a row (an array) must be in the first cell of a table row".into());
    }
    if cells.len() - 1 != items.len() {
        return Err(format!(
            "the row has {} figures, the file {}",
            cells.len() - 1,
            items.len()
        ));
    }
    for (cell, item) in cells[1..].iter().zip(items) {
        if item.is_null() {
            continue;
        }
        let shown = cell.trim_matches('*').trim();
        let figure = match item {
            Value::String(_) => Figure {
                text: shown.to_string(),
                number: String::new(),
                unit: String::new(),
                plus_minus: None,
            },
            _ => parse_figure(shown).ok_or_else(|| format!("cell {cell:?} is not a figure"))?,
        };
        compare(&figure, item)?;
    }
    Ok(())
}

#[test]
fn every_marked_figure_is_its_results_file() {
    let mut errors = Vec::new();
    let mut marked_pages = 0;
    for page in doc_files() {
        let text = read(&page);
        if text.contains("<!-- r:") {
            marked_pages += 1;
        }
        errors.extend(check_figures(&page, &text, &root()));
    }
    assert!(
        errors.is_empty(),
        "figures that differ from their results files:\n{}",
        errors.join("\n")
    );
    assert!(
        marked_pages >= 8,
        "only {marked_pages} pages mark their figures"
    );
}

/// The README's headline results: every row of its table marks its figures.
#[test]
fn every_headline_figure_is_tied_to_a_file() {
    let readme = read(Path::new("README.md"));
    let table = readme
        .split_once("## Headline results")
        .expect("README.md has a '## Headline results' section")
        .1;
    let rows: Vec<&str> = table
        .lines()
        .take_while(|l| !l.starts_with("## "))
        .filter(|l| l.starts_with('|') && !l.starts_with("|---") && !l.starts_with("| result"))
        .collect();
    assert!(
        rows.len() >= 8,
        "the headline table has {} rows",
        rows.len()
    );
    for row in rows {
        assert!(
            row.contains("<!-- r:"),
            "a headline row without a results marker: {row}"
        );
    }
}

#[test]
fn figures_are_checked_as_meant() {
    assert_eq!(parse_figure("86.3%").unwrap().unit, "%");
    assert_eq!(parse_figure("437 s").unwrap().number, "437");
    assert_eq!(
        parse_figure("85.4% ± 1.4").unwrap().plus_minus,
        Some(("1.4".to_string(), String::new()))
    );
    assert!(parse_figure("86.3% of").is_none());
    assert_eq!(figure_before("fused **86.3%**").unwrap().text, "86.3%");
    assert_eq!(
        figure_before("Table 1 at 64.5% → 78.5%").unwrap().text,
        "78.5%"
    );
    assert_eq!(
        figure_before("| 0.245 ± 0.069 ").unwrap().text,
        "0.245 ± 0.069"
    );
    assert_eq!(figure_before("took 7.5 min").unwrap().text, "7.5 min");
    assert_eq!(figure_before("| 1.27–1.43×").unwrap().text, "1.27–1.43×");
    assert!(figure_before("seed1").is_none());

    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("docs/results")).unwrap();
    std::fs::write(
        dir.path().join("docs/results/r.json"),
        r#"{"acc": 0.86296, "t": 436.9, "m": {"mean": 0.4312, "std": 0.0601},
            "s": "0.245 ± 0.069", "row": [0.8, null, "n/a"]}"#,
    )
    .unwrap();
    let page = Path::new("docs/page.md");
    let check = |text: &str| check_figures(page, text, dir.path());
    let good = "<!-- results: results/r.json -->\n\
                fused 86.3%<!-- r: #/acc -->, in 437 s<!-- r: #/acc/../t -->\n\
                | a <!-- r: #/row --> | 80.0% | anything | n/a |\n\
                <!-- results: alias=results/r.json --><!-- results: dir=results -->\
                43.1% ± 6.0<!-- r: alias#/m --> and 0.245 ± 0.069<!-- r: dir/r.json#/s -->\n";
    // `#/acc/../t` is no JSON pointer: it must fail, the rest pass
    let errors = check(good);
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].contains("no value at /acc/../t"), "{errors:?}");
    let good = good.replace("#/acc/../t", "#/t");
    assert!(check(&good).is_empty(), "{:?}", check(&good));
    for (wrong, why) in [
        ("fused 86.3%", "fused 86.2%"),
        ("in 437 s", "in 436 s"),
        ("43.1% ± 6.0", "43.1% ± 6.1"),
        ("0.245 ± 0.069", "0.245 ± 0.07"),
        ("| 80.0% |", "| 81.0% |"),
        ("| n/a |", "| 1.0 |"),
        ("#/acc", "#/nothing"),
        ("fused 86.3%", "fused"),
    ] {
        let bad = good.replace(wrong, why);
        assert!(!check(&bad).is_empty(), "{why:?} passed");
    }
    let bad = good.replace("results/r.json -->", "results/none.json -->");
    assert!(!check(&bad).is_empty());
    // examples in code are not checked
    assert!(check("`1%<!-- r: x.json#/a -->`\n```\n2%<!-- r: x.json#/a -->\n```\n").is_empty());
}
