//! Product names → object classes, by the rules of `experiments/rooms.toml` (`[[objects]]`).
//!
//! A name is lower-cased and split into words at every character that is not a letter, a
//! digit or an apostrophe. It maps to the class whose `items` lists the name exactly; failing
//! that, to the first class (in config order) one of whose `words` phrases occurs in the name
//! as whole consecutive words; failing that, to nothing.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

/// One object class of the config and the product names it takes.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectRule {
    pub class: String,
    /// Phrases: a product whose words contain one of them maps here (first class wins).
    pub words: Vec<String>,
    /// Exact product names that map here whatever their words (checked first).
    #[serde(default)]
    pub items: Vec<String>,
}

/// The rules, with each phrase split into words once.
pub struct ProductMapping {
    exact: Vec<Vec<String>>,
    phrases: Vec<Vec<Vec<String>>>,
}

/// Lower-cased words: runs of letters, digits and apostrophes.
pub fn words_of(name: &str) -> Vec<String> {
    name.to_lowercase()
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(String::from)
        .collect()
}

/// Whether `phrase` occurs in `words` as consecutive whole words.
fn contains_phrase(words: &[String], phrase: &[String]) -> bool {
    words.windows(phrase.len()).any(|w| w == phrase)
}

impl ProductMapping {
    /// Checks the rules: unique class names, no phrase without a word, no exact name listed
    /// under two classes.
    pub fn new(rules: &[ObjectRule]) -> Result<Self> {
        let mut phrases = Vec::with_capacity(rules.len());
        for (i, r) in rules.iter().enumerate() {
            if rules[..i].iter().any(|o| o.class == r.class) {
                bail!("object class '{}' is defined twice", r.class);
            }
            let split: Vec<Vec<String>> = r.words.iter().map(|p| words_of(p)).collect();
            if let Some(k) = split.iter().position(Vec::is_empty) {
                bail!(
                    "object class '{}': the phrase '{}' has no word",
                    r.class,
                    r.words[k]
                );
            }
            phrases.push(split);
            for item in &r.items {
                if let Some(o) = rules[..i].iter().find(|o| o.items.contains(item)) {
                    bail!(
                        "the product '{item}' is listed under both '{}' and '{}'",
                        o.class,
                        r.class
                    );
                }
            }
        }
        Ok(Self {
            exact: rules.iter().map(|r| r.items.clone()).collect(),
            phrases,
        })
    }

    /// The class index of a product name, if any rule takes it.
    pub fn class_of(&self, name: &str) -> Option<usize> {
        if let Some(c) = self
            .exact
            .iter()
            .position(|items| items.iter().any(|i| i == name))
        {
            return Some(c);
        }
        let words = words_of(name);
        self.phrases
            .iter()
            .position(|ps| ps.iter().any(|p| contains_phrase(&words, p)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(class: &str, words: &[&str], items: &[&str]) -> ObjectRule {
        let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect();
        ObjectRule {
            class: class.into(),
            words: own(words),
            items: own(items),
        }
    }

    #[test]
    fn exact_names_then_the_first_phrase_as_whole_words() {
        let m = ProductMapping::new(&[
            rule("lamp", &["lamp"], &[]),
            rule("sofa", &["sofa"], &[]),
            rule("bed", &["bed", "bed frame"], &[]),
            rule("table", &["table"], &["tray thing"]),
            rule("toy", &["children's"], &[]),
        ])
        .unwrap();
        assert_eq!(
            words_of("Three-seat sofa-bed"),
            ["three", "seat", "sofa", "bed"]
        );
        // lamp comes first, so a table lamp is a lamp.
        assert_eq!(m.class_of("table lamp"), Some(0));
        // sofa comes before bed.
        assert_eq!(m.class_of("three-seat sofa-bed"), Some(1));
        // "bed" is not the word "bedside".
        assert_eq!(m.class_of("bedside table"), Some(3));
        assert_eq!(m.class_of("ext bed frame with slatted bed base"), Some(2));
        assert_eq!(m.class_of("tray thing"), Some(3));
        assert_eq!(m.class_of("children's stool"), Some(4));
        assert_eq!(m.class_of("cord set"), None);
    }

    #[test]
    fn bad_rules_are_refused() {
        let twice = ProductMapping::new(&[rule("a", &["x"], &[]), rule("a", &["y"], &[])]);
        assert!(twice
            .err()
            .unwrap()
            .to_string()
            .contains("'a' is defined twice"));
        let empty = ProductMapping::new(&[rule("a", &["--"], &[])]);
        assert!(empty
            .err()
            .unwrap()
            .to_string()
            .contains("'--' has no word"));
        let both = ProductMapping::new(&[rule("a", &[], &["p"]), rule("b", &[], &["p"])]);
        assert!(both
            .err()
            .unwrap()
            .to_string()
            .contains("'p' is listed under both"));
    }
}
