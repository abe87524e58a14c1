//! The book's command-line reference (`docs/src/reference/cli.md`) against the binary's
//! `--help`. Its synopsis lists every command (sub-commands of sub-commands included, e.g.
//! `viz weights`) exactly once, each entry naming exactly the options its `--help` shows
//! (`--help` and `--version` aside); and each command's table (a `## bidirnet <command>`
//! section, one row per option) lists the same options, with, in its default column, exactly
//! the `[default: X]` that `--help` prints, in `code`. A default in plain words is one `--help`
//! describes in prose and is not compared; an empty cell is no default. A command, an option or
//! a default changed without updating the page fails here.

mod common;
use common::command;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The `--help` text of `bidirnet <path…>`.
fn help(path: &[String]) -> String {
    let out = command().args(path).arg("--help").output().unwrap();
    assert!(out.status.success(), "bidirnet {path:?} --help failed");
    String::from_utf8(out.stdout).unwrap()
}

/// The reference page.
fn page() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/src/reference/cli.md");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The lines of the `heading:` section of a help text (up to the next unindented line).
fn section<'a>(text: &'a str, heading: &str) -> Vec<&'a str> {
    let mut lines = text.lines().skip_while(|l| *l != heading).skip(1);
    let mut out = Vec::new();
    for l in lines.by_ref() {
        if !l.is_empty() && !l.starts_with(' ') {
            break;
        }
        out.push(l);
    }
    out
}

/// The sub-command names a help text lists (`help` aside).
fn subcommands(text: &str) -> Vec<String> {
    section(text, "Commands:")
        .iter()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_string)
        .collect()
}

/// The long options a help text lists (`--help`, `--version` aside), without the dashes.
/// clap indents an option by at most 6 spaces and its description lines by more.
fn help_options(text: &str) -> BTreeSet<String> {
    section(text, "Options:")
        .iter()
        .filter(|l| l.len() - l.trim_start().len() <= 6)
        .filter_map(|l| {
            let l = l.trim_start();
            let l = l
                .strip_prefix("-h, ")
                .or(l.strip_prefix("-V, "))
                .unwrap_or(l);
            l.strip_prefix("--").map(option_name)
        })
        .filter(|o| o != "help" && o != "version")
        .collect()
}

/// The `[default: X]` of each long option of a help text (clap puts it at the end of the
/// option's description, on its line or on a line of its own in the long form).
fn help_defaults(text: &str) -> BTreeMap<String, String> {
    let mut defaults = BTreeMap::new();
    let mut current: Option<String> = None;
    for l in section(text, "Options:") {
        let trimmed = l.trim_start();
        if l.len() - trimmed.len() <= 6 && trimmed.starts_with('-') {
            let t = trimmed
                .strip_prefix("-h, ")
                .or(trimmed.strip_prefix("-V, "))
                .unwrap_or(trimmed);
            current = t.strip_prefix("--").map(option_name);
        }
        if let (Some(o), Some((_, rest))) = (&current, l.split_once("[default: ")) {
            let value = rest.rsplit_once(']').map_or(rest, |(v, _)| v);
            defaults.insert(o.clone(), value.to_string());
        }
    }
    defaults
}

fn option_name(s: &str) -> String {
    s.chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
        .collect()
}

/// A leaf command's options and their `[default: X]`s, from its `--help`.
struct Help {
    options: BTreeSet<String>,
    defaults: BTreeMap<String, String>,
}

/// Every leaf command (`"eval"`, `"viz weights"`) with its options, from `--help`.
fn commands_from_help() -> BTreeMap<String, Help> {
    let mut found = BTreeMap::new();
    let mut todo: Vec<Vec<String>> = subcommands(&help(&[]))
        .into_iter()
        .map(|c| vec![c])
        .collect();
    while let Some(path) = todo.pop() {
        let text = help(&path);
        let subs = subcommands(&text);
        if subs.is_empty() {
            let help = Help {
                options: help_options(&text),
                defaults: help_defaults(&text),
            };
            found.insert(path.join(" "), help);
        }
        todo.extend(subs.into_iter().map(|s| [path.clone(), vec![s]].concat()));
    }
    found
}

/// The page's synopsis block (the first code block after `## Synopsis`): one entry per line
/// starting with `bidirnet `, with the indented lines after it.
fn synopsis_entries(page: &str) -> Vec<String> {
    let after = page
        .split_once("## Synopsis\n")
        .expect("the CLI reference has a '## Synopsis' section")
        .1;
    let block = after.split("```").nth(1).expect("a code block in it");
    let block = block.strip_prefix("text").unwrap_or(block);
    let mut entries: Vec<String> = Vec::new();
    for line in block.lines().filter(|l| !l.trim().is_empty()) {
        match (line.starts_with("bidirnet "), entries.last_mut()) {
            (true, _) => entries.push(line.to_string()),
            (false, Some(last)) if line.starts_with(' ') => {
                last.push(' ');
                last.push_str(line.trim());
            }
            _ => panic!("CLI reference synopsis: line outside an entry: {line:?}"),
        }
    }
    entries
}

/// A default as the page's table gives it: `Code(X)` for `` `X` `` (what `--help` prints as
/// `[default: X]`), `Prose` for words, `None` for an empty cell.
#[derive(Debug, PartialEq)]
enum PageDefault {
    Code(String),
    Prose,
    None,
}

/// Each `## bidirnet <command>` section's table: the options of its rows (the first cell's
/// `` `--name VALUE` ``) with their default cells, in order.
fn page_tables(page: &str) -> BTreeMap<String, Vec<(String, PageDefault)>> {
    let mut tables: BTreeMap<String, Vec<(String, PageDefault)>> = BTreeMap::new();
    let mut current: Option<String> = None;
    for line in page.lines() {
        if let Some(command) = line.strip_prefix("## bidirnet ") {
            assert!(
                tables
                    .insert(command.trim().to_string(), Vec::new())
                    .is_none(),
                "CLI reference: two sections for `bidirnet {command}`"
            );
            current = Some(command.trim().to_string());
        } else if line.starts_with("## ") {
            current = None;
        } else if let (Some(command), true) = (&current, line.starts_with("| `--")) {
            let cells = table_cells(line);
            assert!(
                cells.len() >= 3,
                "CLI reference, `{command}`: a row without 3 cells: {line:?}"
            );
            let name = option_name(cells[0].trim_matches('`').trim_start_matches("--"));
            let default = match cells[1].as_str() {
                "" => PageDefault::None,
                c if c.len() >= 2 && c.starts_with('`') && c.ends_with('`') => {
                    PageDefault::Code(c[1..c.len() - 1].to_string())
                }
                _ => PageDefault::Prose,
            };
            tables.get_mut(command).unwrap().push((name, default));
        }
    }
    tables
}

/// The cells of a Markdown table row, trimmed, with `\|` read as `|`.
fn table_cells(line: &str) -> Vec<String> {
    let inner = line.trim().trim_start_matches('|').trim_end_matches('|');
    let mut cells = vec![String::new()];
    let mut chars = inner.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'|') => {
                cells.last_mut().unwrap().push('|');
                chars.next();
            }
            '|' => cells.push(String::new()),
            c => cells.last_mut().unwrap().push(c),
        }
    }
    cells.into_iter().map(|c| c.trim().to_string()).collect()
}

/// The command of an entry (the plain words after `bidirnet`) and the options it names.
fn parse_entry(entry: &str) -> (String, BTreeSet<String>) {
    let words = entry.split_whitespace().skip(1);
    let command: Vec<&str> = words
        .take_while(|w| {
            w.chars().all(|c| c.is_ascii_lowercase() || c == '-') && !w.starts_with('-')
        })
        .collect();
    let options = entry
        .split("--")
        .skip(1)
        .map(option_name)
        .filter(|o| !o.is_empty())
        .collect();
    (command.join(" "), options)
}

#[test]
fn cli_reference_matches_help() {
    let from_help = commands_from_help();
    assert!(from_help.contains_key("reproduce") && from_help.contains_key("viz weights"));
    let page = page();
    let mut listed: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for entry in synopsis_entries(&page) {
        let (command, options) = parse_entry(&entry);
        assert!(
            listed.insert(command.clone(), options).is_none(),
            "CLI reference synopsis lists `bidirnet {command}` twice"
        );
    }
    let help_names: BTreeSet<_> = from_help.keys().cloned().collect();
    let synopsis_names: BTreeSet<_> = listed.keys().cloned().collect();
    assert_eq!(
        synopsis_names, help_names,
        "CLI reference synopsis commands (left) differ from --help's (right)"
    );
    for (command, help) in &from_help {
        let missing: Vec<_> = help.options.difference(&listed[command]).collect();
        let stale: Vec<_> = listed[command].difference(&help.options).collect();
        assert!(
            missing.is_empty() && stale.is_empty(),
            "CLI reference synopsis for `bidirnet {command}`: missing {missing:?}, not in --help {stale:?}"
        );
    }
    let tables = page_tables(&page);
    let table_names: BTreeSet<_> = tables.keys().cloned().collect();
    assert_eq!(
        table_names, help_names,
        "CLI reference sections `## bidirnet <command>` (left) differ from --help's commands (right)"
    );
    for (command, help) in &from_help {
        check_table(command, &tables[command], help).unwrap_or_else(|e| panic!("{e}"));
    }
}

/// One command's table against its `--help`: the same options, and each default cell as
/// `--help` says (see the module header).
fn check_table(command: &str, rows: &[(String, PageDefault)], help: &Help) -> Result<(), String> {
    let names: Vec<&String> = rows.iter().map(|(n, _)| n).collect();
    let in_table: BTreeSet<String> = names.iter().map(|n| n.to_string()).collect();
    if in_table.len() != names.len() {
        return Err(format!(
            "CLI reference table of `bidirnet {command}` lists an option twice"
        ));
    }
    let missing: Vec<_> = help.options.difference(&in_table).collect();
    let stale: Vec<_> = in_table.difference(&help.options).collect();
    if !missing.is_empty() || !stale.is_empty() {
        return Err(format!(
            "CLI reference table of `bidirnet {command}`: missing {missing:?}, not in --help {stale:?}"
        ));
    }
    for (name, default) in rows {
        match (help.defaults.get(name), default) {
            (Some(h), PageDefault::Code(p)) if h == p => {}
            (None, PageDefault::Prose | PageDefault::None) => {}
            (h, p) => {
                return Err(format!(
                    "CLI reference, `bidirnet {command} --{name}`: the page's default is {p:?}, \
                     --help's is {}",
                    h.map_or("none".to_string(), |h| format!("[default: {h}]"))
                ))
            }
        }
    }
    Ok(())
}
#[test]
fn entries_and_help_are_parsed_as_meant() {
    let (c, o) = parse_entry("bidirnet viz weights --model M [--layer K] (--a-b X | --c)");
    assert_eq!(c, "viz weights");
    assert_eq!(o, ["a-b", "c", "layer", "model"].map(String::from).into());
    let text = "Usage: x\n\nOptions:\n      --out <OUT>  Folder\n          --not-an-option? no\n  -h, --help  Help\n";
    let opts = help_options(text);
    assert_eq!(opts, ["out".to_string()].into());

    // defaults: on the option's line, and on a line of its own (clap's long help)
    let text = "Options:\n      --size <SIZE>  Side [default: 50]\n      --what <WHAT>\n          Which\n\n          \
                [default: poc]\n\n      --out <OUT>  Folder\n  -h, --help  Help\n";
    let defaults = help_defaults(text);
    assert_eq!(defaults.get("size").map(String::as_str), Some("50"));
    assert_eq!(defaults.get("what").map(String::as_str), Some("poc"));
    assert_eq!(defaults.get("out"), None);

    // a page's table, checked against that help: right, then a wrong default, a missing one,
    // a default the help lacks, and an option missing from the table
    let help = Help {
        options: ["size", "what", "out"].map(String::from).into(),
        defaults,
    };
    let page = "## bidirnet x\n\n| option | default | what |\n|---|---|---|\n\
                | `--size S` | `50` | Side |\n| `--what poc\\|office` | `poc` | Which |\n\
                | `--out DIR` | | Folder |\n## Other\n| `--size S` | `1` | not a table of x |\n";
    let tables = page_tables(page);
    assert_eq!(tables.len(), 1);
    assert_eq!(
        tables["x"][1],
        ("what".to_string(), PageDefault::Code("poc".into()))
    );
    assert!(check_table("x", &tables["x"], &help).is_ok());
    for (wrong, why) in [
        ("`--size S` | `51`", "the page's default is Code(\"51\")"),
        ("`--size S` | |", "the page's default is None"),
        ("`--size S` | about 50 |", "the page's default is Prose"),
    ] {
        let bad = page.replace("`--size S` | `50`", wrong);
        let err = check_table("x", &page_tables(&bad)["x"], &help).unwrap_err();
        assert!(err.contains(why), "{err}");
    }
    let bad = page.replace("| `--out DIR` | `results` |", "| `--out DIR` | |");
    let bad = bad.replace("| `--out DIR` | |", "| `--out DIR` | `results` |");
    let err = check_table("x", &page_tables(&bad)["x"], &help).unwrap_err();
    assert!(err.contains("--help's is none"), "{err}");
    let bad = page.replace("| `--out DIR` | | Folder |\n", "");
    let err = check_table("x", &page_tables(&bad)["x"], &help).unwrap_err();
    assert!(err.contains("missing [\"out\"]"), "{err}");
    assert_eq!(table_cells(r"| `a\|b` | c |"), ["`a|b`", "c"]);
}
