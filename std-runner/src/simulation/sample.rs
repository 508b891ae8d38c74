//! Production samples: what a run records every `run.msd_every` steps.

use super::scene_order;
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

/// A trajectory frame as production records it: the state `step` production steps
/// in, at full precision (the trajectory writer rounds it for the file).
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Production steps done.
    pub step: u64,
    /// Positions, wrapped into the box.
    pub x: Vec<f64>,
    /// Positions, wrapped into the box.
    pub y: Vec<f64>,
    /// Unwrapped displacements since the start of production.
    pub dx: Vec<f64>,
    /// Unwrapped displacements since the start of production.
    pub dy: Vec<f64>,
    /// The scene's `output.trajectory_fields`, in its order.
    pub fields: Vec<(String, crate::gsd::Data)>,
}

/// The frame `k` production steps in, from the measured geometry, the motion and
/// (for the cluster fields) the labels of this step's observation, in the scene's
/// numbering of the cells (`ids`: [`super::Simulation::ids`]).
pub(super) fn snapshot<M: AsRef<[f64]>>(
    scene: &Scene,
    ids: &[u32],
    cells: &CellsRef<'_>,
    motion: &Motion<M>,
    labels: Option<&[Vec<i32>; 2]>,
    k: u64,
) -> Snapshot {
    use crate::gsd::Data;
    let fields = scene
        .output
        .trajectory_fields
        .iter()
        .map(|f| {
            let labels = || labels.expect("validated: cluster fields need the observers");
            let f64s = |col: &[f64]| Data::F64(scene_order(ids, col).into_owned());
            let data = match f.as_str() {
                "p0" => f64s(cells.p0),
                "area" => f64s(cells.area),
                "perimeter" => f64s(cells.perimeter),
                "theta" => f64s(motion.theta.as_ref()),
                "cluster_pref" => Data::I32(super::scene_labels(ids, &labels()[0])),
                "cluster_shape" => Data::I32(super::scene_labels(ids, &labels()[1])),
                other => unreachable!("validated: {other} is not a trajectory field"),
            };
            (f.clone(), data)
        })
        .collect();
    Snapshot {
        step: k,
        x: scene_order(ids, cells.x).into_owned(),
        y: scene_order(ids, cells.y).into_owned(),
        dx: scene_order(ids, motion.dx.as_ref()).into_owned(),
        dy: scene_order(ids, motion.dy.as_ref()).into_owned(),
        fields,
    }
}
