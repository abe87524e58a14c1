//! The import graph of the library (and of `synth`): no cycle between modules, and no import
//! from a lower layer of `src/` back up to a higher one (the map of layers is in `src/lib.rs`).
//!
//! Every `crate::…` and `super::…` path in the code (comments stripped, `use` groups
//! expanded, inline `mod` blocks followed) is resolved to the module file that defines it;
//! an edge runs from the file that names the path to that module. The crate root (`lib.rs`,
//! which only declares and re-exports) is left out.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Layers of `src/`, bottom up: the first segment of a module path decides its layer.
const LAYERS: &[&[&str]] = &[
    &["error", "io", "threads"],
    &["kernels"],
    &["network"],
    &["optim"],
    &["data"],
    &["eval"],
    &["training"],
    &["fusion"],
    &["figures"],
    &["vision"],
    &["experiments"],
];

type Module = Vec<String>;

fn layer_of(m: &Module) -> usize {
    LAYERS
        .iter()
        .position(|l| l.contains(&m[0].as_str()))
        .unwrap_or_else(|| panic!("module {} is in no layer: add it to LAYERS", m.join("::")))
}

/// The module path of a source file under `root` (`a/b.rs` and `a/b/mod.rs` are `a::b`).
fn module_of(root: &Path, file: &Path) -> Module {
    let rel = file.strip_prefix(root).unwrap().with_extension("");
    let mut parts: Module = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    if parts.last().map(String::as_str) == Some("mod") {
        parts.pop();
    }
    parts
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The text without comments, string and char literals (each replaced by a space).
fn strip(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            while i < b.len() {
                if b[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if b[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push(' ');
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push(' ');
        } else if b[i] == b'\'' && i + 2 < b.len() && (b[i + 2] == b'\'' || b[i + 1] == b'\\') {
            // A char literal ('x' or '\n'); lifetimes ('a) are left alone.
            i += 1;
            while i < b.len() && b[i] != b'\'' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push(' ');
        } else {
            let c = src[i..].chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Reads `a::b::{c, d::e}` starting at `s[i..]`: every full path it names, appended to `prefix`.
fn read_tree(s: &[char], mut i: usize, prefix: Vec<String>, out: &mut Vec<Vec<String>>) -> usize {
    let mut path = prefix;
    loop {
        while i < s.len() && s[i].is_whitespace() {
            i += 1;
        }
        if i < s.len() && s[i] == '{' {
            i += 1;
            loop {
                while i < s.len() && (s[i].is_whitespace() || s[i] == ',') {
                    i += 1;
                }
                if i >= s.len() || s[i] == '}' {
                    return i + 1;
                }
                i = read_tree(s, i, path.clone(), out);
            }
        }
        let start = i;
        while i < s.len() && is_ident(s[i]) {
            i += 1;
        }
        if start == i {
            out.push(path);
            return i;
        }
        path.push(s[start..i].iter().collect());
        if s[i..].starts_with(&[':', ':']) {
            i += 2;
        } else {
            out.push(path);
            return i;
        }
    }
}

/// The absolute paths (from the crate root) named in one file of module `module`, whose child
/// modules are `children` (a path may start with one of them, or with `self::`).
fn named_paths(text: &str, module: &Module, children: &BTreeSet<String>) -> Vec<Vec<String>> {
    let s: Vec<char> = strip(text).chars().collect();
    let mut out = Vec::new();
    // Inline `mod name {` blocks: (name, brace depth inside the block).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    while i < s.len() {
        let at_word = i == 0 || !is_ident(s[i - 1]);
        let rest = &s[i..];
        if s[i] == '{' {
            depth += 1;
        } else if s[i] == '}' {
            if inline.last().is_some_and(|(_, d)| *d == depth) {
                inline.pop();
            }
            depth = depth.saturating_sub(1);
        } else if at_word && rest.starts_with(&['m', 'o', 'd', ' ']) {
            let mut j = i + 4;
            let start = j;
            while j < s.len() && is_ident(s[j]) {
                j += 1;
            }
            let name: String = s[start..j].iter().collect();
            while j < s.len() && s[j].is_whitespace() {
                j += 1;
            }
            if j < s.len() && s[j] == '{' {
                depth += 1;
                inline.push((name, depth));
                i = j + 1;
                continue;
            }
        } else if at_word
            && (rest.starts_with(&['c', 'r', 'a', 't', 'e', ':', ':'])
                || rest.starts_with(&['s', 'u', 'p', 'e', 'r', ':', ':']))
        {
            // Where `self` is: the file's module plus the inline modules we are in.
            let mut base: Vec<String> = module.clone();
            base.extend(inline.iter().map(|(n, _)| n.clone()));
            let mut j = i;
            let prefix = if rest[0] == 'c' {
                j += 7;
                Vec::new()
            } else {
                while s[j..].starts_with(&['s', 'u', 'p', 'e', 'r', ':', ':']) {
                    base.pop();
                    j += 7;
                }
                base
            };
            i = read_tree(&s, j, prefix, &mut out);
            continue;
        } else if at_word && is_ident(s[i]) {
            // `self::x` or `child::x`, relative to where we are; other words are skipped whole.
            let mut j = i;
            while j < s.len() && is_ident(s[j]) {
                j += 1;
            }
            let word: String = s[i..j].iter().collect();
            let relative = word == "self" || (inline.is_empty() && children.contains(&word));
            let before_colon = i > 0 && s[i - 1] == ':';
            if relative && !before_colon && s[j..].starts_with(&[':', ':']) {
                let mut base: Vec<String> = module.clone();
                base.extend(inline.iter().map(|(n, _)| n.clone()));
                let start = if word == "self" { j + 2 } else { i };
                i = read_tree(&s, start, base, &mut out);
            } else {
                i = j;
            }
            continue;
        }
        i += 1;
    }
    out
}

/// The module a path lands in: its longest prefix that is a module file.
fn resolve(path: &[String], modules: &BTreeSet<Module>) -> Option<Module> {
    (0..=path.len())
        .rev()
        .map(|n| path[..n].to_vec())
        .find(|m| modules.contains(m))
}

/// Module → modules it imports, for the crate whose sources are under `root`.
fn graph(root: &Path) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let files: Vec<(Module, PathBuf)> = files
        .into_iter()
        .filter(|f| !f.starts_with(root.join("cli")) && !f.ends_with("main.rs"))
        .map(|f| (module_of(root, &f), f))
        .collect();
    let modules: BTreeSet<Module> = files.iter().map(|(m, _)| m.clone()).collect();
    let mut edges = BTreeMap::new();
    for (m, f) in &files {
        if m.len() == 1 && m[0] == "lib" {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        let children: BTreeSet<String> = modules
            .iter()
            .filter(|c| c.len() == m.len() + 1 && c.starts_with(m))
            .map(|c| c[m.len()].clone())
            .collect();
        let targets: BTreeSet<Module> = named_paths(&text, m, &children)
            .iter()
            .filter_map(|p| resolve(p, &modules))
            .filter(|t| t != m && !t.is_empty())
            .collect();
        edges.insert(m.clone(), targets);
    }
    edges
}

/// A cycle of the graph, if it has one (depth-first search with colours).
fn find_cycle(g: &BTreeMap<Module, BTreeSet<Module>>) -> Option<Vec<Module>> {
    fn visit(
        m: &Module,
        g: &BTreeMap<Module, BTreeSet<Module>>,
        state: &mut BTreeMap<Module, u8>,
        stack: &mut Vec<Module>,
    ) -> Option<Vec<Module>> {
        state.insert(m.clone(), 1);
        stack.push(m.clone());
        for t in g.get(m).into_iter().flatten() {
            match state.get(t).copied().unwrap_or(0) {
                1 => {
                    let at = stack.iter().position(|x| x == t).unwrap();
                    let mut cycle = stack[at..].to_vec();
                    cycle.push(t.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(t, g, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(m.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in g.keys() {
        if state.get(m).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(m, g, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

fn show(cycle: &[Module]) -> String {
    cycle
        .iter()
        .map(|m| m.join("::"))
        .collect::<Vec<_>>()
        .join(" -> ")
}

#[test]
fn the_checker_sees_groups_super_and_inline_modules() {
    let text = "use crate::{a::b, c::{d, e::f}};\n// crate::x::y in a comment\n\
                mod tests { use super::super::g::h; fn t() { crate::i::j(); } }\n\
                let s = \"crate::k\"; pub use kid::{p, q}; other::kid::r; self::s::t;";
    let kids = BTreeSet::from(["kid".to_string()]);
    let paths = named_paths(text, &vec!["m".into(), "n".into()], &kids);
    let flat: Vec<String> = paths.iter().map(|p| p.join("::")).collect();
    let want = [
        "a::b",
        "c::d",
        "c::e::f",
        "m::g::h",
        "i::j",
        "m::n::kid::p",
        "m::n::kid::q",
    ];
    assert_eq!(flat, [&want[..], &["m::n::s::t"]].concat());
    let mut g = BTreeMap::new();
    let (a, b): (Module, Module) = (vec!["a".into()], vec!["b".into()]);
    g.insert(a.clone(), BTreeSet::from([b.clone()]));
    g.insert(b.clone(), BTreeSet::from([a.clone()]));
    assert_eq!(find_cycle(&g), Some(vec![a.clone(), b.clone(), a]));
}

#[test]
fn library_modules_have_no_cycle() {
    let g = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(g.len() > 40, "only {} modules found", g.len());
    if let Some(c) = find_cycle(&g) {
        panic!("import cycle: {}", show(&c));
    }
}

#[test]
fn no_import_runs_from_a_lower_layer_up() {
    let g = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let upward: Vec<String> = g
        .iter()
        .flat_map(|(m, ts)| ts.iter().map(move |t| (m, t)))
        .filter(|(m, t)| layer_of(t) > layer_of(m))
        .map(|(m, t)| format!("{} -> {}", m.join("::"), t.join("::")))
        .collect();
    assert!(
        upward.is_empty(),
        "imports from a lower layer up: {upward:#?}"
    );
}

#[test]
fn synth_modules_have_no_cycle() {
    let g = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("synth/src"));
    assert!(g.len() > 10, "only {} modules found", g.len());
    if let Some(c) = find_cycle(&g) {
        panic!("import cycle in synth: {}", show(&c));
    }
}

/// The files of `src/cli/` that every sub-command may use: the dispatcher (`mod.rs`, which
/// re-exports the shared options), what they share, progress bars and checkpoint options.
const CLI_SHARED: &[&str] = &["common", "progress", "checkpoints"];

/// Module → modules it imports, among the files of `src/cli/`.
fn cli_graph(src: &Path) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut files = Vec::new();
    rust_files(&src.join("cli"), &mut files);
    let files: Vec<(Module, PathBuf)> =
        files.into_iter().map(|f| (module_of(src, &f), f)).collect();
    let modules: BTreeSet<Module> = files.iter().map(|(m, _)| m.clone()).collect();
    let mut edges = BTreeMap::new();
    for (m, f) in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let children: BTreeSet<String> = modules
            .iter()
            .filter(|c| c.len() == m.len() + 1 && c.starts_with(m))
            .map(|c| c[m.len()].clone())
            .collect();
        let targets = named_paths(&text, m, &children)
            .iter()
            .filter_map(|p| resolve(p, &modules))
            .filter(|t| t != m)
            .collect();
        edges.insert(m.clone(), targets);
    }
    edges
}

/// The sub-command files that `g` shows importing another sub-command's file.
fn cross_command_imports(g: &BTreeMap<Module, BTreeSet<Module>>) -> Vec<String> {
    let is_command = |m: &Module| m.len() == 2 && !CLI_SHARED.contains(&m[1].as_str());
    g.iter()
        .filter(|(m, _)| is_command(m))
        .flat_map(|(m, ts)| ts.iter().filter(|t| is_command(t)).map(move |t| (m, t)))
        .map(|(m, t)| format!("{} -> {}", m.join("::"), t.join("::")))
        .collect()
}

#[test]
fn no_sub_command_file_imports_another() {
    let g = cli_graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(g.len() > 10, "only {} cli files found", g.len());
    let cross = cross_command_imports(&g);
    assert!(
        cross.is_empty(),
        "sub-command files importing another's: {cross:#?}"
    );
}

#[test]
fn the_cli_check_sees_a_sub_command_importing_another() {
    let a: Module = vec!["cli".into(), "office".into()];
    let b: Module = vec!["cli".into(), "train".into()];
    let shared: Module = vec!["cli".into(), "common".into()];
    let g = BTreeMap::from([
        (a.clone(), BTreeSet::from([shared.clone(), b.clone()])),
        (b.clone(), BTreeSet::from([shared])),
    ]);
    assert_eq!(cross_command_imports(&g), ["cli::office -> cli::train"]);
    let text = "use super::train::apply_features; fn f() { super::Common::x(); }";
    let modules = BTreeSet::from([vec!["cli".to_string()], a.clone(), b.clone()]);
    let found: BTreeSet<Module> = named_paths(text, &a, &BTreeSet::new())
        .iter()
        .filter_map(|p| resolve(p, &modules))
        .collect();
    assert!(found.contains(&b), "{found:?}");
}
