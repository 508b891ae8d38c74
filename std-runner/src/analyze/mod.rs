//! `confluent analyze`: merged sweep tables reduced per parameter point ([`table`]),
//! then the study's derived results per family of points (one kind, N, xi and
//! substrate reading): D* and D/D*, the predicted rigid fraction, the collapse of
//! D/sigma on f_r with the best p0* ([`collapse`]), the percolation threshold from
//! the peak of chi, its extrapolation in N and the exponent beta ([`percolation`]),
//! and the onset line ([`onset`]).
//!
//! Writes `points.csv` (a row per point), `collapse.csv` (each family's scan),
//! `percolation.csv` (the chi peaks), `onset.csv` (the crossings) and
//! `analysis.json` (everything derived, with the methods named).

pub mod collapse;
pub mod onset;
pub mod percolation;
pub mod stats;
pub mod table;

use anyhow::{Context, Result, bail};
use percolation::{Estimate, Sampled};
use serde::Serialize;
use serde_json::json;
use std::path::Path;
pub use table::{COLUMNS, Family, Point, Scenery, read_points};

/// What the user may set.
#[derive(Clone, Debug)]
pub struct Options {
    /// The range of the collapse's p0* search.
    pub p0_range: (f64, f64),
    /// The percolation threshold for the onset lines, when the tables have no
    /// observers to find it (or to override them).
    pub fr_star: Option<f64>,
    /// The width above f_r* of the beta fit.
    pub beta_width: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            p0_range: (3.70, 3.90),
            fr_star: None,
            beta_width: 0.3,
        }
    }
}

/// The threshold a family's chi peaks at, for one definition of rigid.
#[derive(Clone, Debug, Serialize)]
pub struct Peak {
    /// The family's name.
    pub family: String,
    /// `pref` or `shape`.
    pub definition: String,
    /// N.
    pub cells: u64,
    /// f_r* (measured f_r at the peak of chi) with its bootstrap error.
    pub fr_star: f64,
    /// Its error.
    pub fr_star_se: f64,
}

/// A family's thresholds extrapolated over N: `f_r*(N) = f_r* + a N^(-1/(2 nu))`.
#[derive(Clone, Debug)]
pub struct Extrapolation {
    /// The family without its N.
    pub family: String,
    /// `pref` or `shape`.
    pub definition: String,
    /// The N fitted.
    pub cells: Vec<u64>,
    /// f_r* at infinite N.
    pub fr_star_infinite: Estimate,
    /// The amplitude a.
    pub a: Estimate,
}

/// The fit `phi = A (f_r - f_r*)^beta` at a family's largest N.
#[derive(Clone, Debug)]
pub struct Beta {
    /// The family.
    pub family: String,
    /// `pref` or `shape`.
    pub definition: String,
    /// Its N.
    pub cells: u64,
    /// The exponent.
    pub beta: Estimate,
    /// ln A.
    pub ln_amplitude: f64,
    /// The threshold used (the chi peak at this N).
    pub fr_star: f64,
    /// Points in the fit.
    pub points: usize,
}

/// Everything `analyze` derives.
pub struct Report {
    /// The points.
    pub points: Vec<Point>,
    /// D* per N: the homogeneous D at p0 = 3.8.
    pub d_star: Vec<(u64, Estimate)>,
    /// The families, in order of first appearance.
    pub families: Vec<Family>,
    /// Per family (same order), its collapse.
    pub collapses: Vec<Option<collapse::Collapse>>,
    /// The chi peaks.
    pub peaks: Vec<Peak>,
    /// The thresholds extrapolated to infinite N.
    pub extrapolations: Vec<Extrapolation>,
    /// The exponents beta.
    pub betas: Vec<Beta>,
    /// The onsets per family (same order), with the f_r* used and where it came from.
    pub onsets: Vec<Option<(onset::Onset, f64, String)>>,
    /// Notes on what could not be derived and why, each once.
    pub notes: Vec<Note>,
    /// The analysis as JSON (`analysis.json`).
    pub json: serde_json::Value,
}

/// What a note of the analysis is about: a figure gives the notes of what it
/// draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    /// D*, the homogeneous D at p0 = 3.8 that D/D* divides by.
    DStar,
    /// The collapses of D/sigma on f_r.
    Collapse,
    /// The chi peaks, f_r* and the exponents beta.
    Percolation,
    /// The onset lines.
    Onset,
}

/// What the analysis could not derive, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Note {
    /// What it concerns.
    pub about: Topic,
    /// The note, in words.
    pub text: String,
}

impl Note {
    fn new(about: Topic, text: impl Into<String>) -> Self {
        Self {
            about,
            text: text.into(),
        }
    }
}

impl std::fmt::Display for Note {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

/// Analyses merged tables.
pub fn analyze(tables: &[&Path], opts: &Options) -> Result<Report> {
    let (lo, hi) = opts.p0_range;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        bail!("--p0-range {lo},{hi}: give two numbers, the first below the second");
    }
    if let Some(f) = opts.fr_star
        && !(f > 0.0 && f < 1.0)
    {
        bail!("--fr-star {f}: a rigid fraction between 0 and 1 (exclusive)");
    }
    let points = read_points(tables)?;
    let mut notes = Vec::new();
    let mut families: Vec<Family> = Vec::new();
    for p in &points {
        let f = p.scene.family();
        if !families.contains(&f) {
            families.push(f);
        }
    }
    let members =
        |f: &Family| -> Vec<&Point> { points.iter().filter(|p| p.scene.family() == *f).collect() };

    // D*: the homogeneous tissue at p0 = 3.8, per N.
    let mut d_star = Vec::new();
    for p in &points {
        if p.scene.kind == "none"
            && (p.scene.p0bar - 3.8).abs() < 1e-9
            && !d_star.iter().any(|(n, _)| *n == p.scene.cells)
        {
            let (value, se) = p.get("D");
            d_star.push((p.scene.cells, Estimate { value, se }));
        }
    }
    if d_star.is_empty() {
        notes.push(Note::new(Topic::DStar, "no homogeneous point at p0 = 3.8 in the tables: D/D* is left empty (add a sweep of `disorder.kind = \"none\"`, `tissue.shape_index = 3.8`)"));
    }

    // Collapses.
    let mut collapses = Vec::new();
    for f in &families {
        let m = members(f);
        let sigmas = {
            let mut s: Vec<f64> = m.iter().map(|p| p.scene.sigma).collect();
            s.sort_by(f64::total_cmp);
            s.dedup();
            s
        };
        if f.kind == "none" || sigmas.len() < 2 {
            collapses.push(None);
            if f.kind != "none" {
                notes.push(Note::new(
                    Topic::Collapse,
                    format!(
                        "{}: one sigma only, so no collapse (it needs two sigma curves or more)",
                        f.name()
                    ),
                ));
            }
            continue;
        }
        let cp = collapse::curve_points(&m);
        let input: Vec<(collapse::CurvePoint, f64, &[f64])> =
            cp.iter().map(|(c, s, d)| (*c, *s, d.as_slice())).collect();
        let c = collapse::search(&input, opts.p0_range);
        match &c {
            None => notes.push(Note::new(Topic::Collapse, format!(
                "{}: the collapse measure is nowhere defined (too few points with D > 0 overlap in f_r)",
                f.name()
            ))),
            Some(c) if c.at_edge => notes.push(Note::new(Topic::Collapse, format!(
                "{}: the best collapse is at the edge of the p0* range ({}): widen --p0-range",
                f.name(),
                c.p0_star
            ))),
            _ => {}
        }
        collapses.push(c);
    }

    // Chi peaks per family and definition; thresholds over N per family without N.
    let mut peaks = Vec::new();
    let observed = |p: &&Point| p.get("chi_pref").0.is_finite();
    for f in &families {
        let m: Vec<&Point> = members(f).into_iter().filter(observed).collect();
        if m.is_empty() {
            continue;
        }
        for def in ["pref", "shape"] {
            let mut pts = sampled(&m, &format!("f_r_{def}"), &format!("chi_{def}"));
            let before = pts.len();
            pts.retain(|p| p.x * f.cells as f64 >= percolation::MIN_RIGID_CELLS);
            if pts.len() < before {
                notes.push(Note::new(Topic::Percolation, format!(
                    "{}: {} {} with fewer than {} rigid cells on average left out of the chi peak ({def}): phi of a handful of rigid cells is 0 or 1 by chance, and its spread is no sign of percolation",
                    f.name(),
                    before - pts.len(),
                    if before - pts.len() == 1 { "point" } else { "points" },
                    percolation::MIN_RIGID_CELLS
                )));
            }
            match percolation::chi_peak(&pts) {
                Ok(e) => peaks.push(Peak {
                    family: f.name(),
                    definition: def.into(),
                    cells: f.cells,
                    fr_star: e.value,
                    fr_star_se: e.se,
                }),
                Err(percolation::NoPeak::TooFewPoints) => notes.push(Note::new(Topic::Percolation, format!(
                    "{}: fewer than three observed points, so no chi peak ({def})",
                    f.name()
                ))),
                Err(percolation::NoPeak::AtEdge(x)) => notes.push(Note::new(Topic::Percolation, format!(
                    "{}: chi is highest at the edge of the sampled f_r (f_r = {x:.4}), so no chi peak and no f_r* ({def}): sample f_r across the threshold",
                    f.name()
                ))),
            }
        }
    }
    let mut extrapolations = Vec::new();
    let mut betas = Vec::new();
    let mut seen: Vec<&Family> = Vec::new();
    for f in &families {
        if seen.iter().any(|s| s.same_but_n(f)) {
            continue;
        }
        seen.push(f);
        let group: Vec<&Family> = families.iter().filter(|g| g.same_but_n(f)).collect();
        for def in ["pref", "shape"] {
            let t: Vec<(u64, Estimate)> = group
                .iter()
                .filter_map(|g| {
                    peaks
                        .iter()
                        .find(|p| p.family == g.name() && p.definition == def)
                        .map(|p| {
                            (
                                g.cells,
                                Estimate {
                                    value: p.fr_star,
                                    se: p.fr_star_se,
                                },
                            )
                        })
                })
                .collect();
            if t.is_empty() {
                continue;
            }
            let base = Family {
                cells: 0,
                ..f.clone()
            }
            .name()
            .replace(" N=0", "");
            if let Some((inf, a)) = percolation::extrapolate(&t) {
                extrapolations.push(Extrapolation {
                    family: base,
                    definition: def.into(),
                    cells: t.iter().map(|x| x.0).collect(),
                    fr_star_infinite: inf,
                    a,
                });
            }
            // Beta at the largest N, above its own threshold.
            let (n, thr) = *t.iter().max_by_key(|x| x.0).expect("not empty");
            let g = group.iter().find(|g| g.cells == n).expect("listed");
            let m: Vec<&Point> = members(g).into_iter().filter(observed).collect();
            let pts = sampled(&m, &format!("f_r_{def}"), &format!("phi_{def}"));
            match percolation::beta(&pts, thr, opts.beta_width) {
                Some((b, ln_a, used)) => betas.push(Beta {
                    family: g.name(),
                    definition: def.into(),
                    cells: n,
                    beta: b,
                    ln_amplitude: ln_a,
                    fr_star: thr.value,
                    points: used,
                }),
                None => notes.push(Note::new(Topic::Percolation, format!(
                    "{}: fewer than three points above f_r* = {:.4} with phi below {} (phi saturated), so no beta ({def})",
                    g.name(),
                    thr.value,
                    percolation::PHI_SATURATED
                ))),
            }
        }
    }

    // Onsets.
    let mut onsets = Vec::new();
    for (f, c) in families.iter().zip(&collapses) {
        let Some(c) = c else {
            onsets.push(None);
            continue;
        };
        let own = peaks
            .iter()
            .find(|p| p.family == f.name() && p.definition == "pref");
        let same_n = peaks
            .iter()
            .find(|p| p.cells == f.cells && p.definition == "pref");
        let (fr, source) = match (opts.fr_star, own, same_n) {
            (Some(x), _, _) => (x, "--fr-star".to_string()),
            (None, Some(p), _) => (p.fr_star, format!("the chi peak of {}", p.family)),
            (None, None, Some(p)) => (p.fr_star, format!("the chi peak of {}", p.family)),
            (None, None, None) => {
                // Observed without a peak: the percolation notes say why.
                let why = if members(f).iter().any(observed) {
                    "no chi peak of its own or at its N, and no --fr-star"
                } else {
                    "turn on observe.rigidity, or give --fr-star"
                };
                notes.push(Note::new(
                    Topic::Onset,
                    format!(
                        "{}: no percolation threshold ({why}), so no onset line",
                        f.name()
                    ),
                ));
                onsets.push(None);
                continue;
            }
        };
        let o = onset::onset(&members(f), c.p0_star, fr);
        if o.is_none() {
            notes.push(Note::new(Topic::Onset, format!(
                "{}: fewer than two sigma curves cross the collapse's D at f_r* = {fr:.4}, so no onset line",
                f.name()
            )));
        }
        onsets.push(o.map(|o| (o, fr, source)));
    }

    // Two families can read alike (both readings of an unaveraged substrate).
    let mut seen = Vec::new();
    notes.retain(|n: &Note| {
        let new = !seen.contains(&n.text);
        seen.push(n.text.clone());
        new
    });
    let json = json!({
        "tables": tables.iter().map(|t| t.display().to_string()).collect::<Vec<_>>(),
        "points": points.len(),
        "d_star": d_star.iter().map(|(n, e)| json!({"cells": n, "D": e.value, "D_se": e.se})).collect::<Vec<_>>(),
        "collapse": families.iter().zip(&collapses).filter_map(|(f, c)| c.as_ref().map(|c| json!({
            "family": f.name(), "p0_star": c.p0_star, "p0_star_se": c.p0_star_se,
            "measure": c.measure, "at_edge": c.at_edge, "points": c.points,
            "method": format!("mean squared residual of ln(D/sigma) about a local linear smoother (Gaussian kernel, width {} in f_r) through the other sigma curves; p0* scanned over {lo}..{hi} and refined by a parabola; error: bootstrap over each point's samples", collapse::BANDWIDTH),
        }))).collect::<Vec<_>>(),
        "percolation": peaks,
        "extrapolation": extrapolations.iter().map(|e| json!({
            "family": e.family, "definition": e.definition,
            "form": format!("f_r*(N) = f_r* + a N^(-1/(2 nu)), nu = 4/3, weighted least squares over N = {:?}", e.cells),
            "fr_star_infinite": e.fr_star_infinite.value, "fr_star_infinite_se": e.fr_star_infinite.se,
            "a": e.a.value, "a_se": e.a.se,
        })).collect::<Vec<_>>(),
        "beta": betas.iter().map(|b| json!({
            "family": b.family, "definition": b.definition, "beta": b.beta.value, "beta_se": b.beta.se,
            "points": b.points, "fr_star": b.fr_star,
            "method": format!("weighted least squares of ln phi on ln(f_r - f_r*) for 0 < f_r - f_r* <= {} and phi < {} (saturated phi left out); error: parametric bootstrap of phi and f_r*", opts.beta_width, percolation::PHI_SATURATED),
            "random_percolation": 5.0 / 36.0,
        })).collect::<Vec<_>>(),
        "f_r_check": families.iter().filter_map(|f| {
            // The measured rigid fraction (by preference) against the Gaussian's.
            let d: Vec<f64> = points.iter().filter(|p| p.scene.family() == *f && p.get("f_r_pref").0.is_finite())
                .map(|p| p.get("f_r_pref").0 - stats::rigid_fraction(p.scene.p0bar, p.scene.sd, p.scene.threshold)).collect();
            (!d.is_empty()).then(|| json!({
                "family": f.name(), "points": d.len(),
                "mean_difference": d.iter().sum::<f64>() / d.len() as f64,
                "largest_difference": d.iter().fold(0.0_f64, |m, x| if x.abs() > m.abs() { *x } else { m }),
                "what": "measured f_r_pref minus the predicted (1/2) erfc((p0bar - p0*) / (sqrt 2 sd))",
            }))
        }).collect::<Vec<_>>(),
        "onset": families.iter().zip(&onsets).filter_map(|(f, o)| o.as_ref().map(|(o, fr, source)| json!({
            "family": f.name(), "fr_star": fr, "fr_star_from": source,
            "line": "p0bar_c = c0 + c1 sigma", "c0": o.c0.value, "c0_se": o.c0.se,
            "c1": o.c1.value, "c1_se": o.c1.se, "log_d_over_sigma_at_fr_star": o.log_d_over_sigma,
            "crossings": o.crossings.len(),
        }))).collect::<Vec<_>>(),
        "notes": notes.iter().map(|n| n.text.clone()).collect::<Vec<_>>(),
    });
    Ok(Report {
        points,
        d_star,
        families,
        collapses,
        peaks,
        extrapolations,
        betas,
        onsets,
        notes,
        json,
    })
}

/// The points' `(x, y)` quantities as sampled values.
fn sampled(points: &[&Point], x: &str, y: &str) -> Vec<Sampled> {
    points
        .iter()
        .map(|p| {
            let ((x, x_se), (y, y_se)) = (p.get(x), p.get(y));
            Sampled { x, x_se, y, y_se }
        })
        .collect()
}

impl Report {
    /// The collapse of a point's family, if any.
    pub fn collapse_of(&self, p: &Point) -> Option<&collapse::Collapse> {
        let f = p.scene.family();
        let i = self.families.iter().position(|g| *g == f)?;
        self.collapses[i].as_ref()
    }

    /// D* for N cells.
    pub fn d_star_for(&self, cells: u64) -> Option<Estimate> {
        self.d_star.iter().find(|(n, _)| *n == cells).map(|x| x.1)
    }

    /// `points.csv`: per point its table, scene, swept keys, sample counts, each
    /// quantity with its error, D/D*, and the predicted rigid fraction at the
    /// observers' threshold and at the collapse's p0*.
    pub fn points_csv(&self) -> String {
        let mut extra: Vec<String> = Vec::new();
        for p in &self.points {
            for (k, _) in &p.keys {
                let scene_key = crate::sweep::SCENE_COLUMNS.contains(&k.as_str());
                if !scene_key && !extra.contains(k) {
                    extra.push(k.clone());
                }
            }
        }
        let mut head: Vec<String> = [
            "table",
            "kind",
            "cells",
            "shape_index",
            "sigma",
            "xi",
            "normalize",
            "sd",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        head.extend(extra.iter().cloned());
        head.extend(["samples".to_string(), "unfinished".to_string()]);
        for c in COLUMNS {
            head.push(c.to_string());
            head.push(format!("{c}_se"));
        }
        head.extend(
            [
                "D_over_Dstar",
                "D_over_Dstar_se",
                "f_r_predicted",
                "f_r_collapse",
            ]
            .map(String::from),
        );
        let show = |x: f64| {
            if x.is_finite() {
                x.to_string()
            } else {
                String::new()
            }
        };
        let mut out = head.join(",");
        out.push('\n');
        for p in &self.points {
            let s = &p.scene;
            let mut f = vec![
                p.table.to_string(),
                s.kind.clone(),
                s.cells.to_string(),
                s.p0bar.to_string(),
                s.sigma.to_string(),
                s.xi.to_string(),
                s.normalize.to_string(),
                s.sd.to_string(),
            ];
            for k in &extra {
                f.push(
                    p.keys
                        .iter()
                        .find(|(key, _)| key == k)
                        .map_or(String::new(), |(_, v)| v.clone()),
                );
            }
            f.push(p.samples.to_string());
            f.push(p.unfinished.to_string());
            for &(v, e) in &p.values {
                f.push(show(v));
                f.push(show(e));
            }
            let (d, d_se) = p.get("D");
            match self.d_star_for(s.cells) {
                Some(ds) => {
                    let r = d / ds.value;
                    let se = r * ((d_se / d).powi(2) + (ds.se / ds.value).powi(2)).sqrt();
                    f.push(show(r));
                    f.push(show(se));
                }
                None => f.extend([String::new(), String::new()]),
            }
            f.push(show(stats::rigid_fraction(s.p0bar, s.sd, s.threshold)));
            f.push(show(self.collapse_of(p).map_or(f64::NAN, |c| {
                stats::rigid_fraction(s.p0bar, s.sd, c.p0_star)
            })));
            out.push_str(&f.join(","));
            out.push('\n');
        }
        out
    }

    /// Writes the tables and `analysis.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let put =
            |name: &str, text: &str| crate::output::write_atomic(&dir.join(name), text.as_bytes());
        put("points.csv", &self.points_csv())?;
        let mut c = String::from("family,p0_star,measure\n");
        for (f, col) in self.families.iter().zip(&self.collapses) {
            for (p, m) in col.iter().flat_map(|c| &c.scan) {
                c.push_str(&format!(
                    "{},{p},{}\n",
                    f.name(),
                    if m.is_finite() {
                        m.to_string()
                    } else {
                        String::new()
                    }
                ));
            }
        }
        put("collapse.csv", &c)?;
        let mut pc = String::from("family,definition,cells,fr_star,fr_star_se\n");
        for p in &self.peaks {
            pc.push_str(&format!(
                "{},{},{},{},{}\n",
                p.family, p.definition, p.cells, p.fr_star, p.fr_star_se
            ));
        }
        put("percolation.csv", &pc)?;
        let mut oc = String::from("family,fr_star,sigma,p0bar_c,p0bar_c_se\n");
        for (f, o) in self.families.iter().zip(&self.onsets) {
            if let Some((o, fr, _)) = o {
                for x in &o.crossings {
                    oc.push_str(&format!(
                        "{},{fr},{},{},{}\n",
                        f.name(),
                        x.sigma,
                        x.p0bar.value,
                        x.p0bar.se
                    ));
                }
            }
        }
        put("onset.csv", &oc)?;
        let mut j = serde_json::to_string_pretty(&self.json)?;
        j.push('\n');
        put("analysis.json", &j)
    }
}
