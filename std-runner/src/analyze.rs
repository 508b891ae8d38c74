//! `confluent analyze`, first part: merged sweep tables reduced to one row per
//! parameter point, with errors over the samples (not the per-run fit errors).
//!
//! A point is a distinct combination of the swept keys (the table's columns before
//! `run.index`); its samples are its finished runs. Per point: the mean of D and its
//! standard error over samples, the mean shape index q, and with the rigidity
//! observers f_r, phi and the susceptibility `chi = <phi^2> - <phi>^2` (from each
//! run's time averages of phi and phi^2, over samples) with a bootstrap error.

use anyhow::{Context, Result, bail};
use confluent_core::rng::{Purpose, Stream};
use std::path::Path;

/// Bootstrap resamples for the error of chi.
const BOOTSTRAP: usize = 1000;

/// One parameter point of a table.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// The swept keys' values (without `run.index`).
    pub keys: Vec<String>,
    /// Finished runs.
    pub samples: usize,
    /// Runs of the point that did not finish (failed, unfinished or missing).
    pub unfinished: usize,
    /// `(mean, standard error over samples)` per quantity, in [`Analysis::columns`]
    /// order.
    pub values: Vec<(f64, f64)>,
}

/// The analysis of one or several merged tables.
#[derive(Clone, Debug, PartialEq)]
pub struct Analysis {
    /// The swept keys.
    pub keys: Vec<String>,
    /// The quantities: `D`, `q`, and with observers `f_r_pref`, `phi_pref`,
    /// `chi_pref`, `f_r_shape`, `phi_shape`, `chi_shape`, `tau_mean`, `tau_var`.
    pub columns: Vec<String>,
    /// Points in the order of their first run.
    pub points: Vec<Point>,
}

/// Reads merged tables (all of one sweep layout: the same header) and reduces them
/// per point. Errors name the table and what is missing: a column, any finished run,
/// or a second sample where an error needs two.
pub fn analyze(tables: &[&Path]) -> Result<Analysis> {
    if tables.is_empty() {
        bail!("analyze needs at least one table");
    }
    let mut header: Option<Vec<String>> = None;
    let mut rows: Vec<Vec<String>> = Vec::new();
    for t in tables {
        let mut r =
            csv::Reader::from_path(t).with_context(|| format!("reading {}", t.display()))?;
        let h: Vec<String> = r
            .headers()
            .with_context(|| format!("reading {}", t.display()))?
            .iter()
            .map(String::from)
            .collect();
        match &header {
            Some(first) if *first != h => bail!(
                "{} has other columns than {}: analyze tables of one sweep layout together",
                t.display(),
                tables[0].display()
            ),
            _ => header = Some(h),
        }
        for rec in r.records() {
            let rec = rec.with_context(|| format!("reading {}", t.display()))?;
            rows.push(rec.iter().map(String::from).collect());
        }
    }
    let header = header.expect("at least one table");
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
    let keys: Vec<String> = header[..index].to_vec();
    let observed = col("observables.phi_pref").is_some();
    let mut columns = vec!["D".to_string(), "q".to_string()];
    if observed {
        for def in ["pref", "shape"] {
            columns.extend([
                format!("f_r_{def}"),
                format!("phi_{def}"),
                format!("chi_{def}"),
            ]);
        }
        columns.extend(["tau_mean".to_string(), "tau_var".to_string()]);
    }
    let num = |row: &[String], c: usize| -> f64 { row[c].parse().unwrap_or(f64::NAN) };
    // Points in order of first appearance, with their finished rows.
    struct Group<'r> {
        keys: Vec<String>,
        runs: Vec<&'r Vec<String>>,
        unfinished: usize,
    }
    let mut groups: Vec<Group<'_>> = Vec::new();
    for row in &rows {
        let k = row[..index].to_vec();
        let g = match groups.iter().position(|g| g.keys == k) {
            Some(i) => i,
            None => {
                groups.push(Group {
                    keys: k,
                    runs: Vec::new(),
                    unfinished: 0,
                });
                groups.len() - 1
            }
        };
        if row[status] == "finished" {
            groups[g].runs.push(row);
        } else {
            groups[g].unfinished += 1;
        }
    }
    let mut points = Vec::new();
    for Group {
        keys: k,
        runs,
        unfinished,
    } in groups
    {
        let name = || {
            keys.iter()
                .zip(&k)
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if runs.len() < 2 {
            bail!(
                "the point {} has {} finished runs: an error over samples needs at least 2 (give the sweep `samples` >= 2, or finish its runs)",
                name(),
                runs.len()
            );
        }
        let series = |c: usize| -> Vec<f64> { runs.iter().map(|r| num(r, c)).collect() };
        let mut values = vec![mean_se(&series(d)), mean_se(&series(q))];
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
        }
        points.push(Point {
            keys: k,
            samples: runs.len(),
            unfinished,
            values,
        });
    }
    if points.is_empty() {
        bail!("the tables hold no runs");
    }
    Ok(Analysis {
        keys,
        columns,
        points,
    })
}

/// The mean and its standard error (sample standard deviation over sqrt(n)).
pub fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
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
    let mut rng = Stream::new(0, 0, Purpose::Disorder);
    let boot: Vec<f64> = (0..BOOTSTRAP)
        .map(|_| {
            let picks: Vec<usize> = (0..n)
                .map(|_| ((rng.uniform() * n as f64) as usize).min(n - 1))
                .collect();
            of(&mut picks.into_iter())
        })
        .collect();
    let m = boot.iter().sum::<f64>() / BOOTSTRAP as f64;
    let var = boot.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (BOOTSTRAP - 1) as f64;
    (value, var.sqrt())
}

impl Analysis {
    /// One row per point: the keys, `samples`, `unfinished`, then each quantity and
    /// its error (`D`, `D_se`, ...).
    pub fn csv(&self) -> String {
        let mut head: Vec<String> = self.keys.clone();
        head.extend(["samples".to_string(), "unfinished".to_string()]);
        for c in &self.columns {
            head.push(c.clone());
            head.push(format!("{c}_se"));
        }
        let mut out = head.join(",");
        out.push('\n');
        for p in &self.points {
            let mut f: Vec<String> = p.keys.clone();
            f.push(p.samples.to_string());
            f.push(p.unfinished.to_string());
            for &(v, e) in &p.values {
                let show = |x: f64| {
                    if x.is_finite() {
                        x.to_string()
                    } else {
                        String::new()
                    }
                };
                f.push(show(v));
                f.push(show(e));
            }
            out.push_str(&f.join(","));
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The standard error of a mean over samples is right on synthetic data: over
    /// many synthetic sweeps, the error covers the truth as often as it should.
    #[test]
    fn sample_error_covers_the_truth() {
        let mut rng = Stream::new(5, 0, Purpose::Noise);
        let (truth, sd, n, trials) = (0.02, 0.004, 10, 2000);
        let (mut within, mut var) = (0, 0.0);
        for _ in 0..trials {
            let v: Vec<f64> = (0..n).map(|_| truth + sd * rng.normal()).collect();
            let (m, se) = mean_se(&v);
            var += se * se;
            if (m - truth).abs() < se {
                within += 1;
            }
        }
        // The squared error is unbiased for the variance of the mean, sd^2 / n.
        let ratio = var / trials as f64 / (sd * sd / n as f64);
        assert!((ratio - 1.0).abs() < 0.06, "{ratio}");
        // One standard error: 68% for a normal mean (a little less with t, n = 10).
        let f = within as f64 / trials as f64;
        assert!((0.62..0.72).contains(&f), "{f}");
    }

    #[test]
    fn chi_of_constant_phi_is_its_time_variance() {
        // Runs with phi averaging 0.5 and <phi^2> = 0.3: chi = 0.3 - 0.25.
        let (c, e) = chi(&[0.5; 8], &[0.3; 8]);
        assert!((c - 0.05).abs() < 1e-15 && e < 1e-15);
    }
}
