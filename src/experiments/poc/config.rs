//! The proof of concept's experiment files (`experiments/poc_test1.toml`,
//! `poc_test2.toml`): the synthetic shapes and patterns, the two networks, the fusion.

use crate::error::{Error, Result};
use crate::experiments::config::{at_least_one, check_quick_sizes, parse, synth_ok, Experiment};
use crate::training::train::TrainConfig;
use serde::{Deserialize, Serialize};

/// The built-in experiment configs (the same files as in `experiments/`).
const TEST1: &str = include_str!("../../../experiments/poc_test1.toml");

const TEST2: &str = include_str!("../../../experiments/poc_test2.toml");

/// An experiment file of the proof of concept.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PocExperiment {
    pub name: String,
    /// The thesis figure this reproduces.
    pub reproduces: String,
    /// What the result should show.
    pub expects: String,
    pub seed: u64,
    pub data: synth::PocConfig,
    pub network: TrainConfig,
    pub fusion: FusionConfig,
    /// Overrides applied by `--quick`.
    pub quick: QuickOverrides,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionConfig {
    /// Candidates kept from the first classifier (Algorithm 2: 3).
    pub top_k: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    pub train_per_class: usize,
    pub test_per_class: usize,
    pub hidden_sizes: Vec<usize>,
    pub max_iterations: usize,
}

impl PocExperiment {
    /// The built-in config of test 1 or 2 (the files in `experiments/`).
    pub fn builtin(test: u32) -> Result<Self> {
        match test {
            1 => parse(TEST1, "experiments/poc_test1.toml"),
            2 => parse(TEST2, "experiments/poc_test2.toml"),
            t => Err(Error::InvalidParameter(format!(
                "--test must be 1 or 2, got {t}"
            ))),
        }
    }
    /// Applies the `[quick]` overrides.
    pub fn quick(mut self) -> Self {
        self.data.train_per_class = self.quick.train_per_class;
        self.data.test_per_class = self.quick.test_per_class;
        self.network.hidden_sizes = self.quick.hidden_sizes.clone();
        for o in self.network.stages_mut() {
            o.max_iterations = self.quick.max_iterations;
        }
        self
    }
}

impl PocExperiment {
    /// An upper estimate of the bytes a run needs: both data sets (train and test, f32) and
    /// both networks' training (see [`TrainConfig::memory_bytes`]).
    pub fn memory_bytes(&self) -> u64 {
        let classes = synth::Shape::ALL.len();
        let inputs = (self.data.size as usize).saturating_pow(2);
        let train = self.data.train_per_class.saturating_mul(classes);
        let all = (self.data.train_per_class + self.data.test_per_class).saturating_mul(classes);
        let data = (all as u64)
            .saturating_mul(inputs as u64)
            .saturating_mul(2 * 4);
        let net = self.network.memory_bytes(inputs, train, classes);
        data.saturating_add(net.saturating_mul(2))
    }
}

impl Experiment for PocExperiment {
    fn validate(&self) -> Result<()> {
        let q = &self.quick;
        check_quick_sizes(
            &[
                ("train_per_class", q.train_per_class),
                ("test_per_class", q.test_per_class),
                ("max_iterations", q.max_iterations),
            ],
            &q.hidden_sizes,
        )?;
        for (name, exp) in [("", self.clone()), ("quick: ", self.clone().quick())] {
            synth_ok(exp.data.validate())?;
            at_least_one(
                &format!("{name}data.train_per_class"),
                exp.data.train_per_class,
            )?;
            at_least_one(
                &format!("{name}data.test_per_class"),
                exp.data.test_per_class,
            )?;
            exp.network
                .validate()
                .map_err(|e| Error::InvalidParameter(format!("{name}network: {e}")))?;
            crate::io::check_memory(&format!("{name}the run"), exp.memory_bytes())?;
        }
        // Algorithm 2 keeps the top k of the 9 shape (or pattern) classes.
        if !(1..=synth::Shape::ALL.len()).contains(&self.fusion.top_k) {
            return Err(Error::InvalidParameter(format!(
                "fusion.top_k must be in 1..={}, got {}",
                synth::Shape::ALL.len(),
                self.fusion.top_k
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_experiments_are_valid_and_fit_in_a_gibibyte() {
        for test in [1, 2] {
            PocExperiment::builtin(test).unwrap().validate().unwrap();
        }
        assert!(PocExperiment::builtin(3).is_err());
        let poc = PocExperiment::builtin(2).unwrap().memory_bytes();
        eprintln!("memory estimate: poc test 2 {poc} B");
        assert!(poc < 1 << 30, "{poc}");
    }

    #[test]
    fn errors_name_the_origin_and_the_field() {
        let bad = TEST1.replace("top_k = 3", "top_k = 10");
        let e = parse::<PocExperiment>(&bad, "x.toml").unwrap_err();
        assert!(matches!(e, Error::Format { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(
            msg.starts_with("x.toml: ") && msg.contains("fusion.top_k"),
            "{msg}"
        );
    }
}
