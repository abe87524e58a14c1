//! The arithmetic of a matrix product: [`Precision`] and the entry point [`gemm`] that takes it.
//!
//! - `f32`: [`crate::kernels::gemm::sgemm`], IEEE single precision throughout;
//! - `bf16`: inputs rounded to bfloat16 (8 significant bits, round to nearest even), products
//!   accumulated in f32, on AMX (`tdpbf16ps`) where the CPU and the OS allow it;
//! - `bf16x3`: each f32 operand split into a bf16 head and a bf16 tail, x ≈ hi + lo (≈ 16
//!   significant bits), and a·b ≈ hi·hi + hi·lo + lo·hi summed in f32 (the lo·lo term,
//!   ≤ 2⁻¹⁶·|a·b|, is dropped): three times the bf16 work for twice its significant bits.
//!
//! See [`crate::kernels::amx`] for the kernels and their error bounds.

use crate::error::Error;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// How a GEMM rounds its operands. Serialized (and parsed) as `"f32"`, `"bf16"`, `"bf16x3"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// IEEE f32 products and sums.
    #[default]
    F32,
    /// bf16 inputs (round to nearest even), f32 accumulation.
    Bf16,
    /// f32 inputs split into bf16 hi + lo; hi·hi + hi·lo + lo·hi in f32.
    Bf16x3,
}

impl Precision {
    /// Whether this is the default, `F32` (for `skip_serializing_if`: a config or report
    /// written by an f32 run reads as it did before the option existed).
    pub fn is_f32(&self) -> bool {
        *self == Precision::F32
    }

    /// The lowercase name (`f32`, `bf16`, `bf16x3`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
            Precision::Bf16x3 => "bf16x3",
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Precision {
    type Err = Error;
    /// Accepts `f32`, `bf16`, `bf16x3` (case-insensitive).
    fn from_str(s: &str) -> Result<Self, Error> {
        match s.trim().to_ascii_lowercase().as_str() {
            "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            "bf16x3" => Ok(Precision::Bf16x3),
            other => Err(Error::InvalidParameter(format!(
                "unknown precision {other:?} (expected f32, bf16 or bf16x3)"
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn precision_names_round_trip_through_display_fromstr_and_serde() {
        for (p, name) in [
            (Precision::F32, "f32"),
            (Precision::Bf16, "bf16"),
            (Precision::Bf16x3, "bf16x3"),
        ] {
            assert_eq!(p.to_string(), name);
            assert_eq!(name.parse::<Precision>().unwrap(), p);
            assert_eq!(name.to_uppercase().parse::<Precision>().unwrap(), p);
            assert_eq!(serde_json::to_string(&p).unwrap(), format!("\"{name}\""));
            assert_eq!(
                serde_json::from_str::<Precision>(&format!("\"{name}\"")).unwrap(),
                p
            );
        }
        assert!("fp16".parse::<Precision>().is_err());
        assert!(serde_json::from_str::<Precision>("\"F32\"").is_err());
    }
}
