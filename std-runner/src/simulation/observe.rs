//! The rigidity observers of a run (`[observe]`): one row per observation, the
//! tension histogram over the run, and the final state's cluster labels.

use crate::config::ObserveConfig;
use anyhow::Result;
use confluent_core::mesh::{Buffer, Mesh};
use confluent_core::rigidity::{ClusterNode, observe};
use confluent_core::{CellsRef, PeriodicBox};
use serde::{Deserialize, Serialize};

/// One observation: a row of `observables.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Time since the start of production.
    pub t: f64,
    /// Fraction of rigid cells by preference (p0_i < p0*).
    pub f_r_pref: f64,
    /// Fraction of those in the largest cluster of them.
    pub phi_pref: f64,
    /// Directions (0, 1, 2) in which that cluster wraps around the torus.
    pub wraps_pref: u8,
    /// Fraction of rigid cells by shape (P_i / sqrt(A_i) < p0*).
    pub f_r_shape: f64,
    /// Fraction of those in the largest cluster of them.
    pub phi_shape: f64,
    /// Directions in which that cluster wraps.
    pub wraps_shape: u8,
    /// Mean tension tau_i = P_i / sqrt(A_0) - p0_i.
    pub tau_mean: f64,
    /// Its variance.
    pub tau_var: f64,
    /// Its skewness (JSON null: NaN, no spread).
    #[serde(deserialize_with = "super::sample::nan_if_null")]
    pub tau_skew: f64,
    /// Mean measured shape p_i = P_i / sqrt(A_i).
    pub p_mean: f64,
    /// Its standard deviation.
    pub p_sd: f64,
    /// Mean preferred shape index p0_i.
    pub p0_mean: f64,
    /// Its standard deviation.
    pub p0_sd: f64,
}

impl Row {
    /// The CSV header, in the order of [`Row::csv`].
    pub const HEADER: &'static str = "t,f_r_pref,phi_pref,wraps_pref,f_r_shape,phi_shape,wraps_shape,tau_mean,tau_var,tau_skew,p_mean,p_sd,p0_mean,p0_sd";

    /// The row as CSV (a NaN as an empty field).
    pub fn csv(&self) -> String {
        let f = |v: f64| {
            if v.is_nan() {
                String::new()
            } else {
                v.to_string()
            }
        };
        [
            f(self.t),
            f(self.f_r_pref),
            f(self.phi_pref),
            self.wraps_pref.to_string(),
            f(self.f_r_shape),
            f(self.phi_shape),
            self.wraps_shape.to_string(),
            f(self.tau_mean),
            f(self.tau_var),
            f(self.tau_skew),
            f(self.p_mean),
            f(self.p_sd),
            f(self.p0_mean),
            f(self.p0_sd),
        ]
        .join(",")
    }
}

/// The tension histogram over a run: fixed bins, and the counts outside them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Lower edge of the first bin.
    pub min: f64,
    /// Upper edge of the last bin.
    pub max: f64,
    /// Cell-observations per bin.
    pub counts: Vec<u64>,
    /// Cell-observations below `min`.
    pub below: u64,
    /// Cell-observations at or above `max` (or NaN).
    pub above: u64,
}

impl Histogram {
    fn new(cfg: &ObserveConfig) -> Self {
        Self {
            min: cfg.tension_min,
            max: cfg.tension_max,
            counts: vec![0; cfg.tension_bins as usize],
            below: 0,
            above: 0,
        }
    }

    fn add(&mut self, v: f64) {
        let bins = self.counts.len();
        let k = (v - self.min) / (self.max - self.min) * bins as f64;
        if k < 0.0 {
            self.below += 1;
        } else if k < bins as f64 {
            self.counts[k as usize] += 1;
        } else {
            self.above += 1;
        }
    }
}

/// What the observers keep over a run (checkpointed).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Observed {
    /// One row per observation.
    pub rows: Vec<Row>,
    /// The tension of every cell at every observation.
    pub tension: Histogram,
}

/// Cluster labels (core's, in the simulation's numbering) in the scene's numbering
/// `ids` ([`super::Simulation::ids`]), with the outputs' rule: -1 not rigid, 0 the
/// largest cluster (of equally large ones, the one with the lowest cell), then 1, 2,
/// ... by lowest cell, all in the scene's numbers. Core's labels follow that rule in
/// its own numbering, so a renumbered run relabels them here.
pub fn scene_labels(ids: &[u32], labels: &[i32]) -> Vec<i32> {
    let labels = super::scene_order(ids, labels).into_owned();
    if ids.is_empty() {
        return labels;
    }
    let count = labels.iter().max().map_or(0, |&m| (m + 1).max(0) as usize);
    let mut size = vec![0usize; count];
    for &l in labels.iter().filter(|&&l| l >= 0) {
        size[l as usize] += 1;
    }
    let largest = size.iter().copied().max().unwrap_or(0);
    let mut new = vec![-1i32; count];
    if let Some(&first) = labels
        .iter()
        .find(|&&l| l >= 0 && size[l as usize] == largest)
    {
        new[first as usize] = 0;
    }
    let mut next = 1;
    for &l in labels.iter().filter(|&&l| l >= 0) {
        if new[l as usize] < 0 {
            new[l as usize] = next;
            next += 1;
        }
    }
    labels
        .iter()
        .map(|&l| if l < 0 { -1 } else { new[l as usize] })
        .collect()
}

/// The observers' buffers: the union-find workspace and the final labels.
pub struct Observers {
    cfg: ObserveConfig,
    nodes: Vec<ClusterNode>,
    /// Cluster labels of the final state by preference and by shape (-1: not
    /// rigid, 0: the largest cluster).
    pub labels: [Vec<i32>; 2],
}

impl Observers {
    /// The observers of a scene, for `cells` cells.
    pub fn new(cfg: &ObserveConfig, cells: usize) -> Self {
        Self {
            cfg: cfg.clone(),
            nodes: vec![ClusterNode::default(); cells],
            labels: [vec![-1; cells], vec![-1; cells]],
        }
    }

    /// The record of a run that has observed nothing yet.
    pub fn empty(cfg: &ObserveConfig) -> Observed {
        Observed {
            rows: Vec::new(),
            tension: Histogram::new(cfg),
        }
    }

    /// Observes the measured tissue at production time `t` into `into`; with
    /// `labels`, also labels every cell's cluster (the final state's, for the
    /// outputs: a third of an observation's cost, so not at every one).
    #[allow(clippy::too_many_arguments)]
    pub fn observe<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &mut self,
        labels: bool,
        t: f64,
        mesh: &Mesh<T, C>,
        bx: &PeriodicBox,
        cells: &CellsRef<'_>,
        perimeter_unit: f64,
        into: &mut Observed,
    ) -> Result<()> {
        let [lp, ls] = &mut self.labels;
        let wanted = if labels {
            [Some(&mut lp[..]), Some(&mut ls[..])]
        } else {
            [None, None]
        };
        let o = observe(
            mesh,
            bx,
            cells,
            perimeter_unit,
            self.cfg.threshold,
            &mut self.nodes,
            wanted,
        )?;
        for (&p, &p0) in cells.perimeter.iter().zip(cells.p0) {
            into.tension.add(p / perimeter_unit - p0);
        }
        into.rows.push(Row {
            t,
            f_r_pref: o.f_r[0],
            phi_pref: o.phi[0],
            wraps_pref: o.wraps[0],
            f_r_shape: o.f_r[1],
            phi_shape: o.phi[1],
            wraps_shape: o.wraps[1],
            tau_mean: o.tau.mean(),
            tau_var: o.tau.variance(),
            tau_skew: o.tau.skewness(),
            p_mean: o.p.mean(),
            p_sd: o.p.sd(),
            p0_mean: o.p0.mean(),
            p0_sd: o.p0.sd(),
        });
        Ok(())
    }
}

/// Time averages of the observation rows, and the means of phi^2 (for the
/// susceptibility `chi = <phi^2> - <phi>^2` over samples and runs).
#[derive(Clone, Debug, Serialize)]
pub struct Averages {
    /// Observations averaged.
    pub observations: usize,
    /// Means of each column of `observables.csv` (t excluded).
    pub f_r_pref: f64,
    /// See `f_r_pref`.
    pub phi_pref: f64,
    /// See `f_r_pref`.
    pub wraps_pref: f64,
    /// See `f_r_pref`.
    pub f_r_shape: f64,
    /// See `f_r_pref`.
    pub phi_shape: f64,
    /// See `f_r_pref`.
    pub wraps_shape: f64,
    /// See `f_r_pref`.
    pub tau_mean: f64,
    /// See `f_r_pref`.
    pub tau_var: f64,
    /// See `f_r_pref`.
    pub tau_skew: f64,
    /// See `f_r_pref`.
    pub p_mean: f64,
    /// See `f_r_pref`.
    pub p_sd: f64,
    /// See `f_r_pref`.
    pub p0_mean: f64,
    /// See `f_r_pref`.
    pub p0_sd: f64,
    /// Mean of phi_pref^2.
    pub phi2_mean_pref: f64,
    /// Mean of phi_shape^2.
    pub phi2_mean_shape: f64,
    /// The tension histogram over the run.
    pub tension_histogram: Histogram,
}

impl Observed {
    /// The run's averages (NaN for a column without finite values).
    pub fn averages(&self) -> Averages {
        let rows = &self.rows;
        let mean = |f: &dyn Fn(&Row) -> f64| {
            let v: Vec<f64> = rows.iter().map(f).filter(|v| v.is_finite()).collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        Averages {
            observations: rows.len(),
            f_r_pref: mean(&|r| r.f_r_pref),
            phi_pref: mean(&|r| r.phi_pref),
            wraps_pref: mean(&|r| f64::from(r.wraps_pref)),
            f_r_shape: mean(&|r| r.f_r_shape),
            phi_shape: mean(&|r| r.phi_shape),
            wraps_shape: mean(&|r| f64::from(r.wraps_shape)),
            tau_mean: mean(&|r| r.tau_mean),
            tau_var: mean(&|r| r.tau_var),
            tau_skew: mean(&|r| r.tau_skew),
            p_mean: mean(&|r| r.p_mean),
            p_sd: mean(&|r| r.p_sd),
            p0_mean: mean(&|r| r.p0_mean),
            p0_sd: mean(&|r| r.p0_sd),
            phi2_mean_pref: mean(&|r| r.phi_pref * r.phi_pref),
            phi2_mean_shape: mean(&|r| r.phi_shape * r.phi_shape),
            tension_histogram: self.tension.clone(),
        }
    }
}
