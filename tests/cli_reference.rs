//! The README's CLI reference against the binary's `--help`: every command (sub-commands of
//! sub-commands included, e.g. `viz weights`) is listed exactly once, and each entry names
//! exactly the options its `--help` shows (`--help` and `--version` aside). A command or an
//! option added, renamed or removed without updating the README fails here.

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

fn option_name(s: &str) -> String {
    s.chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
        .collect()
}

/// Every leaf command (`["eval"]`, `["viz", "weights"]`) with its options, from `--help`.
fn commands_from_help() -> BTreeMap<String, BTreeSet<String>> {
    let mut found = BTreeMap::new();
    let mut todo: Vec<Vec<String>> = subcommands(&help(&[]))
        .into_iter()
        .map(|c| vec![c])
        .collect();
    while let Some(path) = todo.pop() {
        let text = help(&path);
        let subs = subcommands(&text);
        if subs.is_empty() {
            found.insert(path.join(" "), help_options(&text));
        }
        todo.extend(subs.into_iter().map(|s| [path.clone(), vec![s]].concat()));
    }
    found
}

/// The README's CLI reference block: one entry per line starting with `bidirnet `, with the
/// indented lines after it.
fn readme_entries() -> Vec<String> {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let after = readme
        .split_once("## CLI reference\n")
        .expect("README.md has a '## CLI reference' section")
        .1;
    let block = after.split("```").nth(1).expect("a code block in it");
    let mut entries: Vec<String> = Vec::new();
    for line in block.lines().filter(|l| !l.trim().is_empty()) {
        match (line.starts_with("bidirnet "), entries.last_mut()) {
            (true, _) => entries.push(line.to_string()),
            (false, Some(last)) if line.starts_with(' ') => {
                last.push(' ');
                last.push_str(line.trim());
            }
            _ => panic!("README CLI reference: line outside an entry: {line:?}"),
        }
    }
    entries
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
fn readme_cli_reference_matches_help() {
    let from_help = commands_from_help();
    assert!(from_help.contains_key("reproduce") && from_help.contains_key("viz weights"));
    let mut listed: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for entry in readme_entries() {
        let (command, options) = parse_entry(&entry);
        assert!(
            listed.insert(command.clone(), options).is_none(),
            "README CLI reference lists `bidirnet {command}` twice"
        );
    }
    let (help_names, readme_names): (BTreeSet<_>, BTreeSet<_>) =
        (from_help.keys().collect(), listed.keys().collect());
    assert_eq!(
        readme_names, help_names,
        "README CLI reference commands (left) differ from --help's (right)"
    );
    for (command, options) in &from_help {
        let missing: Vec<_> = options.difference(&listed[command]).collect();
        let stale: Vec<_> = listed[command].difference(options).collect();
        assert!(
            missing.is_empty() && stale.is_empty(),
            "README CLI reference for `bidirnet {command}`: missing {missing:?}, not in --help {stale:?}"
        );
    }
}

#[test]
fn entries_and_help_are_parsed_as_meant() {
    let (c, o) = parse_entry("bidirnet viz weights --model M [--layer K] (--a-b X | --c)");
    assert_eq!(c, "viz weights");
    assert_eq!(o, ["a-b", "c", "layer", "model"].map(String::from).into());
    let text = "Usage: x\n\nOptions:\n      --out <OUT>  Folder\n          --not-an-option? no\n  -h, --help  Help\n";
    let opts = help_options(text);
    assert_eq!(opts, ["out".to_string()].into());
}
