//! Checkpoints of training runs: where a greedy layer-wise run stands between two optimizer
//! iterations, as values ([`TrainSnapshot`] borrowed while training, [`TrainResume`] owned to
//! continue from) and as one file, so that a run interrupted at any checkpoint and resumed
//! ends with the model an uninterrupted run with the same seed and settings ends with, bit for
//! bit.
//!
//! **What a checkpoint holds.** The stages of a run are indexed 0..L−1 (auto-encoders), L
//! (softmax), L+1 (fine-tuning). A checkpoint holds θ and the [`StageReport`] of every finished
//! stage, and for the stage in progress its name, θ and optimizer state
//! ([`crate::optim::OptimState`]); and the state of the run's RNG ([`RngState`]: ChaCha seed,
//! stream and word position), which every later draw (initial weights of later stages, Adam's
//! shuffles) comes from.
//!
//! **The file** (`checkpoint.safetensors`) is one safetensors file, written atomically
//! ([`crate::io::write_atomic`]):
//! - tensors (1-D, F32 or F64): `finished.{i}` (θ of finished stage i), `current.theta`,
//!   `optimizer.{name}` (the optimizer's arrays: L-BFGS `g`, `s.{j}`, `y.{j}`; SCG `g`, `p`;
//!   Adam `m`, `v`, `last_good`);
//! - `__metadata__["bidirnet_checkpoint"]`: JSON with `format` ("bidirnet-checkpoint"),
//!   `format_version` ([`FORMAT_VERSION`]), `bidirnet_version`, `dtype`, `kind`
//!   ("resumable", or "non_finite" for the last finite parameters of a diverged run),
//!   `identity` (whatever ties the file to its run: the CLI stores the network, seed, resolved
//!   config and a checksum of the training data), `settings` (not part of the identity:
//!   `checkpoint_every`), `finished` (the stage reports), `current` (`stage`, `optimizer`
//!   {`kind`, `scalars`}) and `rng`. f64 values are exact (shortest round-trip decimal).
//!
//! [`first_difference`] names the first field where two identities differ, so that resuming
//! with other settings fails with an error that says which.

use crate::error::{Error, Result};
use crate::kernels::real::Real;
use crate::optim::{OptimState, OptimizerKind, StateRef};
use crate::training::report::StageReport;
use rand_chacha::{ChaCha12Rng, ChaCha20Rng, ChaCha8Rng};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// The newest checkpoint format this version reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// The `format` field of every checkpoint.
pub const FORMAT: &str = "bidirnet-checkpoint";
/// The key of the JSON header in the safetensors `__metadata__`.
const HEADER_KEY: &str = "bidirnet_checkpoint";

/// The exact state of a ChaCha RNG (`rand_chacha`): seed, stream and word position.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RngState {
    /// "chacha8", "chacha12" or "chacha20".
    pub algorithm: String,
    /// The 32-byte seed as 64 hex digits.
    pub seed: String,
    pub stream: u64,
    /// The position in the key stream, in 32-bit words (a u128, written in decimal).
    pub word_pos: String,
}

/// An RNG whose state a checkpoint can save and restore.
pub trait ResumableRng: rand::RngCore {
    /// The state, or `None` when this RNG cannot be saved.
    fn save_state(&self) -> Option<RngState>;
    /// Puts the RNG back in a saved state.
    fn restore_state(&mut self, state: &RngState) -> Result<()>;
}

macro_rules! resumable_chacha {
    ($t:ty, $name:literal) => {
        impl ResumableRng for $t {
            fn save_state(&self) -> Option<RngState> {
                let seed = self.get_seed().iter().map(|b| format!("{b:02x}")).collect();
                Some(RngState {
                    algorithm: $name.into(),
                    seed,
                    stream: self.get_stream(),
                    word_pos: self.get_word_pos().to_string(),
                })
            }
            fn restore_state(&mut self, s: &RngState) -> Result<()> {
                use rand::SeedableRng;
                if s.algorithm != $name {
                    return Err(Error::InvalidParameter(format!(
                        "the checkpoint's RNG is {}, this run's is {}",
                        s.algorithm, $name
                    )));
                }
                let mut rng = <$t>::from_seed(parse_seed(&s.seed)?);
                rng.set_stream(s.stream);
                rng.set_word_pos(s.word_pos.parse().map_err(|_| {
                    Error::InvalidParameter(format!("bad RNG word position {:?}", s.word_pos))
                })?);
                *self = rng;
                Ok(())
            }
        }
    };
}
resumable_chacha!(ChaCha8Rng, "chacha8");
resumable_chacha!(ChaCha12Rng, "chacha12");
resumable_chacha!(ChaCha20Rng, "chacha20");

fn parse_seed(hex: &str) -> Result<[u8; 32]> {
    let bad = || Error::InvalidParameter(format!("bad RNG seed {hex:?}"));
    if hex.len() != 64 || !hex.is_ascii() {
        return Err(bad());
    }
    let mut seed = [0u8; 32];
    for (i, b) in seed.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(seed)
}

/// Any RNG, used as it is, without a state a checkpoint could save (the plain training API).
pub struct Opaque<'a, R: ?Sized>(pub &'a mut R);

impl<R: rand::RngCore + ?Sized> rand::RngCore for Opaque<'_, R> {
    fn next_u32(&mut self) -> u32 {
        self.0.next_u32()
    }
    fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn fill_bytes(&mut self, dst: &mut [u8]) {
        self.0.fill_bytes(dst)
    }
}

impl<R: rand::RngCore + ?Sized> ResumableRng for Opaque<'_, R> {
    fn save_state(&self) -> Option<RngState> {
        None
    }
    fn restore_state(&mut self, _: &RngState) -> Result<()> {
        Err(Error::InvalidParameter(
            "resuming needs a ChaCha RNG whose state can be restored".into(),
        ))
    }
}

/// A finished stage: its parameters and its report.
#[derive(Clone, Debug, PartialEq)]
pub struct FinishedStage<F> {
    pub theta: Vec<F>,
    pub report: StageReport,
}

/// Where a run stands, borrowed from the training loop.
#[derive(Clone, Debug)]
pub struct TrainSnapshot<'a, F> {
    /// Every finished stage, in order; the stage in progress has index `finished.len()`.
    pub finished: &'a [FinishedStage<F>],
    /// The stage in progress; `None` between two stages.
    pub current: Option<CurrentStage<'a, F>>,
    /// The run's RNG; `None` only in a non-finite snapshot of an [`Opaque`] RNG.
    pub rng: Option<RngState>,
}

/// The stage in progress in a [`TrainSnapshot`].
#[derive(Clone, Copy, Debug)]
pub struct CurrentStage<'a, F> {
    /// "autoencoder 1", …, "softmax", "fine-tuning".
    pub name: &'a str,
    /// θ after the last iteration (after a non-finite loss: the last finite θ).
    pub theta: &'a [F],
    /// The optimizer's state; `None` when the loss became non-finite.
    pub optimizer: Option<StateRef<'a, F>>,
}

/// A checkpoint read back: what a run continues from.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainResume<F> {
    pub finished: Vec<FinishedStage<F>>,
    pub current: Option<ResumeStage<F>>,
    pub rng: Option<RngState>,
}

/// The stage in progress of a [`TrainResume`].
#[derive(Clone, Debug, PartialEq)]
pub struct ResumeStage<F> {
    pub name: String,
    pub theta: Vec<F>,
    pub optimizer: Option<OptimState<F>>,
}

/// Whether a file can be resumed from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckpointKind {
    /// Written every N iterations and at each stage's end.
    Resumable,
    /// The last finite parameters of a run whose loss became non-finite.
    NonFinite,
}

/// A checkpoint file's content.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint<F> {
    pub kind: CheckpointKind,
    /// What the writer tied the file to (compared with [`first_difference`] on resume).
    pub identity: Value,
    /// Settings that do not change the result (e.g. `checkpoint_every`).
    pub settings: Value,
    pub state: TrainResume<F>,
}

/// The JSON header of the file.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    format_version: u32,
    bidirnet_version: String,
    dtype: String,
    kind: CheckpointKind,
    identity: Value,
    settings: Value,
    finished: Vec<StageReport>,
    current: Option<CurrentHeader>,
    rng: Option<RngState>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CurrentHeader {
    stage: String,
    optimizer: Option<OptimizerHeader>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OptimizerHeader {
    kind: OptimizerKind,
    scalars: Value,
}

/// Writes `snapshot` to `path` atomically (see the module docs for the format).
pub fn write<F: Real>(
    path: &Path,
    kind: CheckpointKind,
    identity: &Value,
    settings: &Value,
    snapshot: &TrainSnapshot<'_, F>,
) -> Result<()> {
    let mut arrays: Vec<(String, &[F])> = Vec::new();
    for (i, f) in snapshot.finished.iter().enumerate() {
        arrays.push((format!("finished.{i}"), &f.theta));
    }
    let current = snapshot.current.map(|c| {
        arrays.push(("current.theta".into(), c.theta));
        let optimizer = c.optimizer.map(|o| {
            let parts = o.parts();
            for (name, a) in parts.arrays {
                arrays.push((format!("optimizer.{name}"), a));
            }
            OptimizerHeader {
                kind: parts.kind,
                scalars: parts.scalars,
            }
        });
        CurrentHeader {
            stage: c.name.to_string(),
            optimizer,
        }
    });
    let header = Header {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        bidirnet_version: env!("CARGO_PKG_VERSION").into(),
        dtype: F::DTYPE.into(),
        kind,
        identity: identity.clone(),
        settings: settings.clone(),
        finished: snapshot.finished.iter().map(|f| f.report.clone()).collect(),
        current,
        rng: snapshot.rng.clone(),
    };
    let json = serde_json::to_string(&header)
        .map_err(|e| Error::format(path, format!("cannot serialize the header: {e}")))?;
    let bytes = tensors_bytes(path, &arrays, json)?;
    crate::io::write_atomic(path, &bytes)
}

/// The safetensors bytes of 1-D `arrays` with the header in `__metadata__`.
fn tensors_bytes<F: Real>(
    path: &Path,
    arrays: &[(String, &[F])],
    header: String,
) -> Result<Vec<u8>> {
    let dtype = if F::DTYPE == "F32" {
        Dtype::F32
    } else {
        Dtype::F64
    };
    let data: Vec<Vec<u8>> = arrays.iter().map(|(_, a)| le_bytes(a)).collect();
    let views = arrays
        .iter()
        .zip(&data)
        .map(|((name, a), d)| TensorView::new(dtype, vec![a.len()], d).map(|v| (name.clone(), v)))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| Error::format(path, format!("cannot build tensors: {e}")))?;
    let meta = HashMap::from([(HEADER_KEY.to_string(), header)]);
    safetensors::serialize(views, &Some(meta))
        .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))
}

fn le_bytes<F: Real>(a: &[F]) -> Vec<u8> {
    let mut out = Vec::with_capacity(std::mem::size_of_val(a));
    for v in a {
        if F::DTYPE == "F32" {
            out.extend_from_slice(&(v.as_f64() as f32).to_le_bytes());
        } else {
            out.extend_from_slice(&v.as_f64().to_le_bytes());
        }
    }
    out
}

/// Reads a checkpoint written by [`write`] with the same `F`; every error names `path`.
pub fn read<F: Real>(path: &Path) -> Result<Checkpoint<F>> {
    let bytes = crate::io::read_regular(path)?;
    let tensors = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
    let header = read_header::<F>(path, &bytes)?;
    let mut array = |name: &str| tensor_values::<F>(&tensors, name, path);
    let finished = header
        .finished
        .into_iter()
        .enumerate()
        .map(|(i, report)| {
            Ok(FinishedStage {
                theta: array(&format!("finished.{i}"))?,
                report,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let current = match header.current {
        None => None,
        Some(c) => Some(read_current(path, c, &mut array)?),
    };
    Ok(Checkpoint {
        kind: header.kind,
        identity: header.identity,
        settings: header.settings,
        state: TrainResume {
            finished,
            current,
            rng: header.rng,
        },
    })
}

fn read_current<F: Real>(
    path: &Path,
    c: CurrentHeader,
    array: &mut dyn FnMut(&str) -> Result<Vec<F>>,
) -> Result<ResumeStage<F>> {
    let theta = array("current.theta")?;
    let optimizer = match c.optimizer {
        None => None,
        Some(o) => Some(OptimState::from_parts(path, o.kind, o.scalars, &mut |n| {
            array(&format!("optimizer.{n}"))
        })?),
    };
    Ok(ResumeStage {
        name: c.stage,
        theta,
        optimizer,
    })
}

/// Parses and checks the JSON header: format, version and dtype.
fn read_header<F: Real>(path: &Path, bytes: &[u8]) -> Result<Header> {
    let (_, meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(HEADER_KEY))
        .ok_or_else(|| Error::format(path, "not a bidirnet checkpoint (no header)"))?;
    let value: Value = serde_json::from_str(text)
        .map_err(|e| Error::format(path, format!("invalid checkpoint header: {e}")))?;
    if value.get("format").and_then(Value::as_str) != Some(FORMAT) {
        return Err(Error::format(path, "not a bidirnet checkpoint"));
    }
    let version = value.get("format_version").and_then(Value::as_u64);
    if version.is_none_or(|v| v > FORMAT_VERSION as u64) {
        return Err(Error::format(
            path,
            format!("checkpoint format version {version:?} is not one this bidirnet reads ({FORMAT_VERSION})"),
        ));
    }
    let header: Header = serde_json::from_value(value)
        .map_err(|e| Error::format(path, format!("invalid checkpoint header: {e}")))?;
    if header.dtype != F::DTYPE {
        return Err(Error::format(
            path,
            format!("holds {} values, expected {}", header.dtype, F::DTYPE),
        ));
    }
    Ok(header)
}

/// The 1-D tensor `name` as a vector of `F`.
fn tensor_values<F: Real>(t: &SafeTensors, name: &str, path: &Path) -> Result<Vec<F>> {
    let view = t
        .tensor(name)
        .map_err(|_| Error::format(path, format!("tensor '{name}' is missing")))?;
    let dtype_ok = matches!(
        (view.dtype(), F::DTYPE),
        (Dtype::F32, "F32") | (Dtype::F64, "F64")
    );
    if view.shape().len() != 1 || !dtype_ok {
        return Err(Error::format(
            path,
            format!("tensor '{name}' is not a 1-D {} vector", F::DTYPE),
        ));
    }
    let data = view.data();
    Ok(if F::DTYPE == "F32" {
        data.chunks_exact(4)
            .map(|c| F::lit(f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64))
            .collect()
    } else {
        data.chunks_exact(8)
            .map(|c| {
                let mut b = [0u8; 8];
                b.copy_from_slice(c);
                F::lit(f64::from_le_bytes(b))
            })
            .collect()
    })
}

/// The first field (a dotted path) where `a` and `b` differ, with both values; `None` when
/// they are equal.
pub fn first_difference(a: &Value, b: &Value) -> Option<String> {
    diff_at("", a, b)
}

fn diff_at(at: &str, a: &Value, b: &Value) -> Option<String> {
    let key = |k: &str| {
        if at.is_empty() {
            k.to_string()
        } else {
            format!("{at}.{k}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let null = Value::Null;
                diff_at(
                    &key(k),
                    x.get(k).unwrap_or(&null),
                    y.get(k).unwrap_or(&null),
                )
            })
        }
        _ if a == b => None,
        _ => Some(format!(
            "{} is {a} in the checkpoint but {b} in this run",
            if at.is_empty() { "the run" } else { at }
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::{minimize_resumable, OptimizerConfig, StopReason};
    use rand::{Rng, SeedableRng};

    #[test]
    fn rng_state_round_trips_mid_stream() {
        let mut a = ChaCha8Rng::seed_from_u64(3);
        let _: [u64; 5] = a.random();
        let _: u32 = a.random();
        let s = a.save_state().unwrap();
        let mut b = ChaCha8Rng::seed_from_u64(99);
        b.restore_state(&s).unwrap();
        let (x, y): ([u64; 8], [u64; 8]) = (a.random(), b.random());
        assert_eq!(x, y);
        let mut c = ChaCha20Rng::seed_from_u64(1);
        assert!(c.restore_state(&s).is_err(), "another algorithm is refused");
    }

    fn report(stage: &str) -> StageReport {
        StageReport {
            stage: stage.into(),
            optimizer: "lbfgs".into(),
            optimization: crate::optim::OptimReport {
                iterations: 3,
                evaluations: 5,
                initial_cost: 0.1 + 0.2, // not a short decimal: must come back exactly
                final_cost: 1.0 / 3.0,
                stop: StopReason::MaxIterations,
                history: vec![0.3, 1.0 / 7.0],
            },
            seconds: 0.25,
        }
    }

    #[test]
    fn file_round_trip_is_exact_and_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint.safetensors");
        let mut theta = vec![0.5f32, -1.25, 3.0, 1e-7];
        let cfg = OptimizerConfig {
            max_iterations: 5,
            grad_tol: 0.0,
            rel_tol: 0.0,
            ..OptimizerConfig::default()
        };
        let mut obj = crate::optim::testfns::Rosenbrock::new(4);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let finished = vec![FinishedStage {
            theta: vec![1.0f32 / 3.0, 2.0],
            report: report("autoencoder 1"),
        }];
        let identity = serde_json::json!({"seed": 1, "config": {"hidden_sizes": [4]}});
        let mut expected = None;
        minimize_resumable(
            &cfg,
            &mut obj,
            &mut theta,
            &mut rng,
            None,
            &mut |_| {},
            &mut |s, r| {
                if s.state.iteration() == 2 {
                    let snap = TrainSnapshot {
                        finished: &finished,
                        current: Some(CurrentStage {
                            name: "autoencoder 2",
                            theta: s.theta,
                            optimizer: Some(s.state),
                        }),
                        rng: r.save_state(),
                    };
                    let settings = serde_json::json!({"checkpoint_every": 2});
                    write(
                        &path,
                        CheckpointKind::Resumable,
                        &identity,
                        &settings,
                        &snap,
                    )?;
                    expected = Some((
                        s.theta.to_vec(),
                        OptimState::Lbfgs(match s.state {
                            StateRef::Lbfgs(l) => l.clone(),
                            _ => unreachable!("L-BFGS was configured"),
                        }),
                    ));
                }
                Ok(())
            },
        )
        .unwrap();
        let (theta2, state2) = expected.unwrap();
        let back = read::<f32>(&path).unwrap();
        assert_eq!(back.kind, CheckpointKind::Resumable);
        assert_eq!(back.identity, identity);
        assert_eq!(back.state.finished, finished);
        let cur = back.state.current.unwrap();
        assert_eq!(cur.name, "autoencoder 2");
        assert_eq!(cur.theta, theta2);
        assert_eq!(cur.optimizer, Some(state2));
        assert!(back.state.rng.is_some());

        // Another dtype, a torn file and a missing file are refused with the path named.
        let e = read::<f64>(&path).unwrap_err().to_string();
        assert!(
            e.contains("checkpoint.safetensors") && e.contains("F32"),
            "{e}"
        );
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = read::<f32>(&path).unwrap_err().to_string();
        assert!(e.contains("checkpoint.safetensors"), "{e}");
        let e = read::<f32>(&dir.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
    }

    #[test]
    fn first_difference_names_the_field() {
        let a = serde_json::json!({"seed": 1, "config": {"hidden_sizes": [30, 20], "rho": 0.1}});
        let b = serde_json::json!({"seed": 1, "config": {"hidden_sizes": [31, 20], "rho": 0.1}});
        assert_eq!(first_difference(&a, &a), None);
        let d = first_difference(&a, &b).unwrap();
        assert!(d.starts_with("config.hidden_sizes is [30,20]"), "{d}");
        let c = serde_json::json!({"seed": 2});
        assert!(first_difference(&a, &c).unwrap().starts_with("config is"));
    }
}
