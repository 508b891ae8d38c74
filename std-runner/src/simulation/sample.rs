//! Production samples: what a run records every `run.msd_every` steps.

use crate::config::Scene;
use confluent_core::dynamics::Motion;
use confluent_core::{CellsRef, Moduli};
use serde::{Deserialize, Serialize};

/// One production sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time since the start of production.
    pub t: f64,
    /// Mean squared (unwrapped) displacement since the start of production.
    pub msd: f64,
    /// Mean observed shape index `<P_i / sqrt(A_i)>` (NaN without mechanics: no
    /// tessellation is kept; JSON writes it as null).
    #[serde(deserialize_with = "nan_if_null")]
    pub q: f64,
    /// Energy per cell (zero without mechanics).
    pub energy: f64,
}

/// Reads JSON's null (how serde_json writes NaN) back as NaN.
pub(super) fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The sample `k` production steps in, from the measured geometry and the motion.
pub(super) fn sample<M: AsRef<[f64]>>(
    scene: &Scene,
    moduli: &Moduli,
    cells: &CellsRef<'_>,
    motion: &Motion<M>,
    k: u64,
) -> Sample {
    let n = cells.x.len() as f64;
    let (q, energy) = if scene.has_mechanics() {
        let q = cells
            .perimeter
            .iter()
            .zip(cells.area)
            .map(|(p, a)| p / a.sqrt())
            .sum::<f64>()
            / n;
        (q, confluent_core::forces::energy(cells, moduli) / n)
    } else {
        // No tessellation is kept: q is undefined; the energy is zero exactly.
        (f64::NAN, 0.0)
    };
    Sample {
        t: k as f64 * scene.run.dt,
        msd: motion.msd(),
        q,
        energy,
    }
}
