//! Experiment files (`experiments/*.toml`): the one reader every experiment's config goes
//! through, and the range checks they share. Each experiment owns its schema (`poc`,
//! `office`, `rooms`, `real_detector`, `trained` for `train --config`, `front_end` for
//! `experiments/conv.toml`).
//!
//! [`parse`] is the one reader: TOML with unknown keys refused (every table is
//! `deny_unknown_fields`), then every range checked by [`Experiment::validate`] — for the
//! full run and for its `[quick]` variant — so that a bad value is a one-line error naming
//! the file before any work starts, never a panic halfway through a run.

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;
use std::path::Path;

/// A config that can check its own ranges.
pub trait Experiment: DeserializeOwned {
    /// [`Error::InvalidParameter`] naming the first field out of range.
    fn validate(&self) -> Result<()>;
}

/// Parses and validates an experiment config; `origin` (a file name) is named in errors.
///
/// # Errors
/// [`Error::Format`] for `origin`: invalid TOML, an unknown key, a missing or mistyped field,
/// or a value out of range.
pub fn parse<T: Experiment>(text: &str, origin: &str) -> Result<T> {
    let bad = |m: String| Error::format(origin, format!("invalid experiment config: {m}"));
    let exp: T = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
    require_optimizers(text).map_err(bad)?;
    exp.validate().map_err(|e| bad(e.to_string()))?;
    Ok(exp)
}

/// Every stage's optimizer table of every `network` table (`[network]`,
/// `[scene.network]`, ...), with its `kind`, must be written out: a missing table would
/// silently be another optimizer (the defaults of `TrainConfig` and `OptimizerConfig` differ).
fn require_optimizers(text: &str) -> std::result::Result<(), String> {
    match text.parse::<toml::Table>() {
        Ok(table) => require_in(&table, ""),
        Err(_) => Ok(()), // already parsed once: cannot fail here
    }
}

/// [`require_optimizers`] under the table `t` named `prefix`.
fn require_in(t: &toml::Table, prefix: &str) -> std::result::Result<(), String> {
    for (key, value) in t {
        let Some(sub) = value.as_table() else {
            continue;
        };
        let name = format!("{prefix}{key}");
        if key == "network" {
            for stage in ["pretrain", "softmax", "finetune"] {
                match sub.get(stage).and_then(|v| v.as_table()) {
                    Some(o) if o.contains_key("kind") => {}
                    Some(_) => return Err(format!("[{name}.{stage}] must name its `kind`")),
                    None => {
                        return Err(format!(
                        "missing table [{name}.{stage}] (its optimizer would be a silent default)"
                    ))
                    }
                }
            }
        } else {
            require_in(sub, &format!("{name}."))?;
        }
    }
    Ok(())
}

/// Reads `path` and [`parse`]s it.
pub fn read<T: Experiment>(path: &Path) -> Result<T> {
    let text = crate::io::read_text(path)?;
    parse(&text, &path.display().to_string())
}

pub(crate) fn synth_ok(r: synth::Result<()>) -> Result<()> {
    r.map_err(|e| Error::InvalidParameter(e.to_string()))
}

pub(crate) fn at_least_one(name: &str, v: usize) -> Result<()> {
    if v == 0 {
        return Err(Error::InvalidParameter(format!(
            "{name} must be ≥ 1, got 0"
        )));
    }
    Ok(())
}

/// Refuses a `[quick]` size of 0 or a hidden layer of 0 units, naming its key (`quick.KEY`):
/// `--quick` would otherwise run on nothing, or fail halfway.
pub fn check_quick_sizes(sizes: &[(&str, usize)], hidden_sizes: &[usize]) -> Result<()> {
    for &(key, v) in sizes {
        at_least_one(&format!("quick.{key}"), v)?;
    }
    if hidden_sizes.contains(&0) {
        return Err(Error::InvalidParameter(format!(
            "quick.hidden_sizes must be ≥ 1 each, got {hidden_sizes:?}"
        )));
    }
    Ok(())
}

/// `lo ≤ v ≤ hi` and finite.
pub(crate) fn in_range(name: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if !(v.is_finite() && lo <= v && v <= hi) {
        return Err(Error::InvalidParameter(format!(
            "{name} must be in [{lo}, {hi}], got {v}"
        )));
    }
    Ok(())
}
