//! Merged sweep tables reduced to one row per parameter point, with errors over the
//! samples (not the per-run fit errors).
//!
//! A point is a distinct combination of a table's swept keys (the columns before
//! `run.index`); its samples are its finished runs. Per point: the mean of D and its
//! standard error over samples, the mean shape index q, and with the rigidity
//! observers f_r, phi and the susceptibility `chi = <phi^2> - <phi>^2` (from each
//! run's time averages of phi and phi^2, over samples) with a bootstrap error. The
//! table's `scene.*` columns say what each point simulated.

use super::stats::{bootstrap_stream, mean_se, pick, spread};
use anyhow::{Context, Result, bail};
use std::path::Path;

/// Bootstrap resamples for the error of chi.
const BOOTSTRAP: usize = 1000;

/// What a point simulated: the scene keys the analysis needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenery {
    /// `disorder.kind`: none, cell or substrate.
    pub kind: String,
    /// `tissue.cells`.
    pub cells: u64,
    /// `tissue.shape_index`: p0 (H) or p0bar.
    pub p0bar: f64,
    /// `disorder.sigma`.
    pub sigma: f64,
    /// `disorder.xi` (0: tiles unaveraged).
    pub xi: f64,
    /// `disorder.normalize`.
    pub normalize: bool,
    /// `observe.threshold`: the p0* of the rigidity definitions.
    pub threshold: f64,
    /// The sd of the shape indices the cells see: sigma, or for an averaged
    /// substrate read as written sigma/sqrt(n) with n the tiles in the disk (the
    /// runs' `substrate.disk_tiles`); 0 without disorder.
    pub sd: f64,
}

impl Scenery {
    /// The family a point belongs to: the same kind, N, xi and reading; its
    /// points differ in p0bar and sigma. Collapses, peaks and onsets are per family.
    pub fn family(&self) -> Family {
        Family {
            kind: self.kind.clone(),
            cells: self.cells,
            xi: self.xi,
            normalize: self.normalize,
        }
    }
}

/// Points of one kind, N, xi and substrate reading.
#[derive(Clone, Debug, PartialEq)]
pub struct Family {
    /// `disorder.kind`.
    pub kind: String,
    /// `tissue.cells`.
    pub cells: u64,
    /// `disorder.xi`.
    pub xi: f64,
    /// `disorder.normalize`.
    pub normalize: bool,
}

impl Family {
    /// A short name: `substrate N=1024 xi=2 normalized`.
    pub fn name(&self) -> String {
        let mut s = format!("{} N={}", self.kind, self.cells);
        if self.kind == "substrate" && self.xi > 0.0 {
            s.push_str(&format!(" xi={}", self.xi));
            if self.normalize {
                s.push_str(" normalized");
            }
        }
        s
    }

    /// The family without its N (the percolation extrapolates over N).
    pub fn same_but_n(&self, other: &Family) -> bool {
        self.kind == other.kind && self.xi == other.xi && self.normalize == other.normalize
    }
}

/// One parameter point of a table.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Which of the tables (0-based, in the order given).
    pub table: usize,
    /// The table's swept keys and this point's values of them.
    pub keys: Vec<(String, String)>,
    /// What it simulated.
    pub scene: Scenery,
    /// Finished runs.
    pub samples: usize,
    /// Runs of the point that did not finish (failed, unfinished or missing).
    pub unfinished: usize,
    /// Each finished run's D, for bootstraps over samples.
    pub d_runs: Vec<f64>,
    /// `(mean, standard error over samples)` per quantity, in [`COLUMNS`] order
    /// (NaN where the table has no observers).
    pub values: Vec<(f64, f64)>,
}

/// The quantities of a point: the first two always, the rest with the observers.
pub const COLUMNS: [&str; 10] = [
    "D",
    "q",
    "f_r_pref",
    "phi_pref",
    "chi_pref",
    "f_r_shape",
    "phi_shape",
    "chi_shape",
    "tau_mean",
    "tau_var",
];

impl Point {
    /// The `(mean, error)` of a quantity of [`COLUMNS`].
    pub fn get(&self, name: &str) -> (f64, f64) {
        let i = COLUMNS
            .iter()
            .position(|c| *c == name)
            .expect("a quantity of COLUMNS");
        self.values[i]
    }

    /// `key = value, ...` of the swept keys, for messages.
    pub fn name(&self) -> String {
        self.keys
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Reads merged tables and reduces each per point. Errors name the table and what
/// is missing: a column, any finished run, or a second sample where an error needs
/// two.
pub fn read_points(tables: &[&Path]) -> Result<Vec<Point>> {
    if tables.is_empty() {
        bail!("analyze needs at least one table");
    }
    let mut points = Vec::new();
    for (t, path) in tables.iter().enumerate() {
        let found = read_table(t, path).with_context(|| format!("in {}", path.display()))?;
        if found.is_empty() {
            bail!("{} holds no runs", path.display());
        }
        points.extend(found);
    }
    Ok(points)
}

fn read_table(t: usize, path: &Path) -> Result<Vec<Point>> {
    let mut r = csv::Reader::from_path(path).context("reading the table")?;
    let header: Vec<String> = r
        .headers()
        .context("reading the table")?
        .iter()
        .map(String::from)
        .collect();
    let mut rows: Vec<Vec<String>> = Vec::new();
    for rec in r.records() {
        rows.push(
            rec.context("reading the table")?
                .iter()
                .map(String::from)
                .collect(),
        );
    }
    let col = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str| {
        col(name).with_context(|| {
            format!("the table has no `{name}` column (is it a table of `confluent merge`?)")
        })
    };
    let index = need("run.index")?;
    let status = need("status")?;
    let d = need("D")?;
    let q = need("q_mean")?;
    let scene_col = |key: &str| {
        col(&format!("scene.{key}")).with_context(|| {
            format!(
                "the table has no `scene.{key}` column: merge the sweep again with this version (`confluent merge`)"
            )
        })
    };
    let kind = scene_col("disorder.kind")?;
    let cells = scene_col("tissue.cells")?;
    let p0 = scene_col("tissue.shape_index")?;
    let sigma = scene_col("disorder.sigma")?;
    let xi = scene_col("disorder.xi")?;
    let normalize = scene_col("disorder.normalize")?;
    let threshold = scene_col("observe.threshold")?;
    let disk = col("substrate.disk_tiles");
    let keys: Vec<String> = header[..index].to_vec();
    let observed = col("observables.phi_pref").is_some();
    let num = |row: &[String], c: usize| -> f64 { row[c].parse().unwrap_or(f64::NAN) };
    // Points in order of first appearance, with their finished rows.
    // (the swept values, the finished rows, the unfinished count)
    type Group<'r> = (Vec<String>, Vec<&'r Vec<String>>, usize);
    let mut groups: Vec<Group<'_>> = Vec::new();
    for row in &rows {
        let k = row[..index].to_vec();
        let g = match groups.iter().position(|g| g.0 == k) {
            Some(i) => i,
            None => {
                groups.push((k, Vec::new(), 0));
                groups.len() - 1
            }
        };
        if row[status] == "finished" {
            groups[g].1.push(row);
        } else {
            groups[g].2 += 1;
        }
    }
    let mut points = Vec::new();
    for (k, runs, unfinished) in groups {
        let name = keys
            .iter()
            .zip(&k)
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ");
        if runs.len() < 2 {
            bail!(
                "the point {name} has {} finished runs: an error over samples needs at least 2 (give the sweep `samples` >= 2, or finish its runs)",
                runs.len()
            );
        }
        let first = runs[0];
        let same = |c: usize| runs.iter().all(|r| r[c] == first[c]);
        for c in [kind, cells, p0, sigma, xi, normalize, threshold] {
            if !same(c) {
                bail!(
                    "the runs of the point {name} differ in `{}`: one point, one scene",
                    header[c]
                );
            }
        }
        let number = |c: usize| -> Result<f64> {
            first[c]
                .parse()
                .with_context(|| format!("`{}` = {:?} is not a number", header[c], first[c]))
        };
        let series = |c: usize| -> Vec<f64> { runs.iter().map(|r| num(r, c)).collect() };
        let mut scene = Scenery {
            kind: first[kind].clone(),
            cells: number(cells)? as u64,
            p0bar: number(p0)?,
            sigma: number(sigma)?,
            xi: number(xi)?,
            normalize: first[normalize] == "true",
            threshold: number(threshold)?,
            sd: 0.0,
        };
        scene.sd = match scene.kind.as_str() {
            "none" => 0.0,
            "substrate" if !scene.normalize => {
                let n = disk.map_or(1.0, |c| mean_se(&series(c)).0);
                scene.sigma / n.max(1.0).sqrt()
            }
            _ => scene.sigma,
        };
        let d_runs = series(d);
        let mut values = vec![mean_se(&d_runs), mean_se(&series(q))];
        if observed {
            for def in ["pref", "shape"] {
                let f = series(need(&format!("observables.f_r_{def}"))?);
                let phi = series(need(&format!("observables.phi_{def}"))?);
                let phi2 = series(need(&format!("observables.phi2_mean_{def}"))?);
                values.push(mean_se(&f));
                values.push(mean_se(&phi));
                values.push(chi(&phi, &phi2));
            }
            values.push(mean_se(&series(need("observables.tau_mean")?)));
            values.push(mean_se(&series(need("observables.tau_var")?)));
        } else {
            values.resize(COLUMNS.len(), (f64::NAN, f64::NAN));
        }
        points.push(Point {
            table: t,
            keys: keys.iter().cloned().zip(k).collect(),
            scene,
            samples: runs.len(),
            unfinished,
            d_runs,
            values,
        });
    }
    Ok(points)
}

/// `chi = <phi^2> - <phi>^2` over the samples, and its bootstrap standard error
/// (resampling runs; a fixed stream, so the error repeats bit for bit).
fn chi(phi: &[f64], phi2: &[f64]) -> (f64, f64) {
    let n = phi.len();
    let of = |idx: &mut dyn Iterator<Item = usize>| {
        let (mut s, mut s2) = (0.0, 0.0);
        for i in idx {
            s += phi[i];
            s2 += phi2[i];
        }
        s2 / n as f64 - (s / n as f64).powi(2)
    };
    let value = of(&mut (0..n));
    let mut rng = bootstrap_stream(0);
    let boot: Vec<f64> = (0..BOOTSTRAP)
        .map(|_| {
            let picks: Vec<usize> = (0..n).map(|_| pick(&mut rng, n)).collect();
            of(&mut picks.into_iter())
        })
        .collect();
    (value, spread(&boot))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_of_constant_phi_is_its_time_variance() {
        // Runs with phi averaging 0.5 and <phi^2> = 0.3: chi = 0.3 - 0.25.
        let (c, e) = chi(&[0.5; 8], &[0.3; 8]);
        assert!((c - 0.05).abs() < 1e-15 && e < 1e-15);
    }
}
