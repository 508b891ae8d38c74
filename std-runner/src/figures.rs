//! The study's figures (model.md section 5), drawn from a figure's analysis and its
//! sweeps' run folders with the [`crate::plot`] primitives. Each figure also writes
//! the numbers it shows as CSV next to its images, so every plotted value reads in
//! pandas.

use crate::analyze::{Point, Report};
use crate::config::Scene;
use crate::output::{read_npy_f64, write_atomic};
use crate::plot::{
    Axis, Chart, ColorScale, Corner, FieldView, Figure, Grid, Heatmap, Line, Point as Dot, Series,
    TissueView, save, voronoi_polygons,
};
use crate::simulation::substrate_of;
use anyhow::{Context as _, Result, bail};
use confluent_core::PeriodicBox;
use std::path::{Path, PathBuf};

/// What a figure's drawing gets.
pub struct Inputs<'a> {
    /// N of the box the substrate's statistics are measured on.
    pub substrate_cells: usize,
    /// The analysis of the figure's tables.
    pub report: Option<&'a Report>,
    /// The sweeps' folders by name.
    pub sweeps: Vec<(&'static str, PathBuf)>,
    /// Where the images go.
    pub out: PathBuf,
}

impl Inputs<'_> {
    /// The folder of the sweep named `name`.
    pub fn sweep(&self, name: &str) -> Result<&Path> {
        self.sweeps
            .iter()
            .find(|s| s.0 == name)
            .map(|s| s.1.as_path())
            .with_context(|| format!("the figure has no sweep `{name}`"))
    }
}

/// Draws the figure `name` into `ctx.out`; the images written (PNG and SVG each).
pub fn draw(name: &str, ctx: &Inputs) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut put = |fig: &dyn Fn() -> Result<Box<dyn Saved>>, stem: &str| -> Result<()> {
        let f = fig()?;
        out.extend(f.save_to(&ctx.out.join(stem))?);
        Ok(())
    };
    match name {
        "phase-diagram" => put(&|| phase_diagram(report(ctx)?), "phase_diagram")?,
        "collapse" => {
            put(
                &|| {
                    collapse(
                        report(ctx)?,
                        &family_points(report(ctx)?, "substrate", 0.0, false),
                        "S",
                    )
                },
                "collapse",
            )?;
            put(&|| snapshots(ctx, "fig2_collapse"), "snapshots")?;
            put(&|| rigid_fraction_check(report(ctx)?), "f_r_check")?;
        }
        "percolation" => {
            for def in ["pref", "shape"] {
                put(
                    &|| percolation(report(ctx)?, def),
                    &format!("percolation_{def}"),
                )?;
            }
        }
        "disorder-types" => put(&|| disorder_types(report(ctx)?), "disorder_types")?,
        "xi" => put(&|| d_against_xi(report(ctx)?), "d_against_xi")?,
        "collapse-xi" => put(&|| collapse_xi(report(ctx)?), "collapse_xi")?,
        "substrate-pictures" => put(
            &|| substrate_pictures(ctx, "fig5_tension"),
            "substrate_pictures",
        )?,
        "tension" => put(&|| tension(ctx, "fig5_tension"), "tension")?,
        "substrate-stats" => put(&|| substrate_stats(ctx), "substrate_stats")?,
        other => bail!("no drawing for the figure `{other}`"),
    }
    Ok(out)
}

/// A figure that can be saved (a chart, a map, a grid of panels).
trait Saved {
    fn save_to(&self, stem: &Path) -> Result<[PathBuf; 2]>;
}

impl<F: Figure> Saved for F {
    fn save_to(&self, stem: &Path) -> Result<[PathBuf; 2]> {
        save(self, stem)
    }
}

fn report<'a>(ctx: &Inputs<'a>) -> Result<&'a Report> {
    ctx.report
        .context("the figure has no analysis (no sweeps ran)")
}

/// The points of one family (all N), sorted by sigma then p0bar.
fn family_points<'r>(r: &'r Report, kind: &str, xi: f64, normalize: bool) -> Vec<&'r Point> {
    let mut v: Vec<&Point> = r
        .points
        .iter()
        .filter(|p| {
            p.scene.kind == kind
                && p.scene.xi == xi
                && (xi == 0.0 || p.scene.normalize == normalize)
        })
        .collect();
    v.sort_by(|a, b| {
        (a.scene.sigma, a.scene.p0bar)
            .partial_cmp(&(b.scene.sigma, b.scene.p0bar))
            .expect("finite scene values")
    });
    v
}

fn distinct(v: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut s: Vec<f64> = v.collect();
    s.sort_by(f64::total_cmp);
    s.dedup();
    s
}

/// H, C, S or S(xi, reading).
fn family_label(f: &crate::analyze::Family) -> String {
    match f.kind.as_str() {
        "none" => "H".into(),
        "cell" => "C".into(),
        _ if f.xi == 0.0 => "S".into(),
        _ => format!("S(ξ = {}, {})", f.xi, reading(f.normalize)),
    }
}

fn reading(normalize: bool) -> &'static str {
    if normalize {
        "normalized"
    } else {
        "as written"
    }
}

/// Figure 1: D/D* over (p0bar, sigma) for S, and the onset lines.
fn phase_diagram(r: &Report) -> Result<Box<dyn Saved>> {
    let s = family_points(r, "substrate", 0.0, false);
    if s.is_empty() {
        bail!("the phase diagram needs the S sweep's points");
    }
    let xs = distinct(s.iter().map(|p| p.scene.p0bar));
    let ys = distinct(s.iter().map(|p| p.scene.sigma));
    let d_star = r.d_star_for(s[0].scene.cells);
    let mut values = vec![f64::NAN; xs.len() * ys.len()];
    for p in &s {
        let i = xs.iter().position(|&x| x == p.scene.p0bar).expect("listed");
        let j = ys.iter().position(|&y| y == p.scene.sigma).expect("listed");
        let d = p.get("D").0;
        values[j * xs.len() + i] = d / d_star.map_or(1.0, |e| e.value);
    }
    let label = if d_star.is_some() {
        "D / D*"
    } else {
        "D (no D* in the tables)"
    };
    let positive: Vec<f64> = values.iter().copied().filter(|v| *v > 0.0).collect();
    let scale = ColorScale::fit(label, &positive, true)?;
    let mut map = Heatmap::new(
        "Phase diagram, random substrate S",
        ("⟨p₀⟩", xs),
        ("σ", ys),
        values,
        scale,
    );
    for (f, o) in r.families.iter().zip(&r.onsets) {
        if let Some((o, fr, _)) = o
            && o.c1.value != 0.0
        {
            // p0bar_c = c0 + c1 sigma, drawn as sigma(p0bar).
            let name = family_label(f);
            map = map.line(Line::new(
                &format!("onset {name}, f_r* = {fr:.2}"),
                -o.c0.value / o.c1.value,
                1.0 / o.c1.value,
            ));
        }
    }
    Ok(Box::new(map))
}

/// D/sigma against f_r (at the collapse's p0*), one series per sigma, with the
/// inset D against p0bar.
fn collapse(r: &Report, points: &[&Point], name: &str) -> Result<Box<dyn Saved>> {
    Ok(Box::new(collapse_chart(r, points, name, true)?))
}

fn collapse_chart(r: &Report, points: &[&Point], name: &str, inset: bool) -> Result<Chart> {
    let Some(first) = points.first() else {
        bail!("the collapse of {name} has no points");
    };
    let c = r.collapse_of(first);
    let p0_star = c.map_or(first.scene.threshold, |c| c.p0_star);
    let title = match c {
        Some(c) => format!("{name}: p0* = {:.4} ± {:.4}", c.p0_star, c.p0_star_se),
        None => format!("{name}: no collapse (p0* = {p0_star})"),
    };
    let mut chart = Chart::new(&title, Axis::linear("f_r"), Axis::log("D / σ"));
    let mut inner = Chart::new("", Axis::linear("⟨p₀⟩"), Axis::log("D")).legend(None);
    for (k, sigma) in distinct(points.iter().map(|p| p.scene.sigma))
        .into_iter()
        .enumerate()
    {
        let row: Vec<&&Point> = points.iter().filter(|p| p.scene.sigma == sigma).collect();
        let dots = row
            .iter()
            .map(|p| {
                let (d, e) = p.get("D");
                let f = crate::analyze::stats::rigid_fraction(p.scene.p0bar, p.scene.sd, p0_star);
                Dot::new(f, d / sigma).y_err(e / sigma)
            })
            .collect();
        chart = chart.series(Series::markers(&format!("σ = {sigma}"), dots).color(k));
        let d: Vec<Dot> = row
            .iter()
            .map(|p| Dot::new(p.scene.p0bar, p.get("D").0).y_err(p.get("D").1))
            .collect();
        inner = inner.series(Series::line_markers("", d).color(k));
    }
    if inset {
        chart = chart
            .legend(Some(Corner::LowerLeft))
            .inset(inner, Corner::UpperRight);
    }
    Ok(chart)
}

/// The measured rigid fraction (both definitions) against the Gaussian's
/// prediction, with the line of equality.
fn rigid_fraction_check(r: &Report) -> Result<Box<dyn Saved>> {
    let mut chart = Chart::new(
        "Rigid fraction: measured against predicted",
        Axis::linear("f_r predicted, ½ erfc((⟨p₀⟩ − p0*) / (√2 sd))"),
        Axis::linear("f_r measured"),
    )
    .series(Series::line(
        "equality",
        vec![Dot::new(0.0, 0.0), Dot::new(1.0, 1.0)],
    ));
    for (k, def) in ["pref", "shape"].into_iter().enumerate() {
        let dots: Vec<Dot> = r
            .points
            .iter()
            .filter(|p| p.get(&format!("f_r_{def}")).0.is_finite())
            .map(|p| {
                let s = &p.scene;
                let (f, e) = p.get(&format!("f_r_{def}"));
                Dot::new(
                    crate::analyze::stats::rigid_fraction(s.p0bar, s.sd, s.threshold),
                    f,
                )
                .y_err(e)
            })
            .collect();
        let label = if def == "pref" {
            "p₀ < p0*"
        } else {
            "p < p0*"
        };
        chart = chart.series(Series::markers(label, dots).color(k + 1));
    }
    Ok(Box::new(chart.legend(Some(Corner::UpperLeft))))
}

/// Percolation for one definition: phi against f_r - f_r* (log axes) with chi as
/// the inset, phi against f_r, and the thresholds against N^(-3/8).
fn percolation(r: &Report, def: &str) -> Result<Box<dyn Saved>> {
    let obs: Vec<&Point> = r
        .points
        .iter()
        .filter(|p| p.get(&format!("chi_{def}")).0.is_finite())
        .collect();
    if obs.is_empty() {
        bail!("the percolation figure needs observed points (observe.rigidity)");
    }
    let what = if def == "pref" {
        "by preference (p₀ < p0*)"
    } else {
        "by shape (p < p0*)"
    };
    let mut above = Chart::new(
        &format!("Rigid cells {what}"),
        Axis::log("f_r − f_r*"),
        Axis::log("φ"),
    );
    let mut chi = Chart::new("", Axis::linear("f_r"), Axis::linear("χ")).legend(None);
    let mut phi = Chart::new("", Axis::linear("f_r"), Axis::linear("φ"));
    let mut shift = Vec::new();
    for (k, n) in distinct(obs.iter().map(|p| p.scene.cells as f64))
        .into_iter()
        .enumerate()
    {
        let mut pts: Vec<&&Point> = obs.iter().filter(|p| p.scene.cells as f64 == n).collect();
        pts.sort_by(|a, b| {
            a.get(&format!("f_r_{def}"))
                .0
                .total_cmp(&b.get(&format!("f_r_{def}")).0)
        });
        let at = |p: &Point, q: &str| p.get(&format!("{q}_{def}"));
        let peak = r
            .peaks
            .iter()
            .find(|x| x.cells as f64 == n && x.definition == def);
        let label = format!("N = {n}");
        phi = phi.series(
            Series::line_markers(
                &label,
                pts.iter()
                    .map(|p| Dot::new(at(p, "f_r").0, at(p, "phi").0).y_err(at(p, "phi").1))
                    .collect(),
            )
            .color(k),
        );
        chi = chi.series(
            Series::line_markers(
                "",
                pts.iter()
                    .map(|p| Dot::new(at(p, "f_r").0, at(p, "chi").0).y_err(at(p, "chi").1))
                    .collect(),
            )
            .color(k),
        );
        if let Some(pk) = peak {
            shift.push(Dot::new(n.powf(-3.0 / 8.0), pk.fr_star).y_err(pk.fr_star_se));
            let dots = pts
                .iter()
                .filter(|p| at(p, "f_r").0 > pk.fr_star)
                .map(|p| {
                    Dot::new(at(p, "f_r").0 - pk.fr_star, at(p, "phi").0).y_err(at(p, "phi").1)
                })
                .collect();
            above = above.series(Series::markers(&label, dots).color(k));
        }
    }
    if let Some(b) = r.betas.iter().find(|b| b.definition == def) {
        let dx: Vec<f64> = obs
            .iter()
            .filter(|p| p.scene.cells == b.cells)
            .map(|p| p.get(&format!("f_r_{def}")).0 - b.fr_star)
            .filter(|d| *d > 0.0)
            .collect();
        let lo = dx.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = dx.iter().copied().fold(0.0, f64::max);
        let line = (0..=20)
            .map(|k| {
                let x = lo * (hi / lo).powf(k as f64 / 20.0);
                Dot::new(x, (b.ln_amplitude + b.beta.value * x.ln()).exp())
            })
            .collect();
        above = above.series(Series::line(
            &format!(
                "β = {:.3} ± {:.3} (N = {})",
                b.beta.value, b.beta.se, b.cells
            ),
            line,
        ));
    }
    if shift.is_empty() {
        // No N has a chi peak (chi highest at an edge of the sampled f_r, or too few
        // rigid cells: the analysis notes say which): nothing to measure phi from,
        // so chi itself is the panel, saying so.
        let mut chi = chi;
        chi.title = format!("Rigid cells {what}: χ has no peak in the sampled f_r");
        return Ok(Box::new(Grid {
            panels: vec![chi, phi],
            columns: 2,
        }));
    }
    let above = above
        .legend(Some(Corner::LowerRight))
        .inset(chi, Corner::UpperLeft);
    let mut shift_chart = Chart::new(
        "Peak of χ against N^(−3/8)",
        Axis::linear("N^(−3/8)"),
        Axis::linear("f_r*"),
    )
    .series(Series::markers("f_r*(N)", shift));
    if let Some(e) = r.extrapolations.iter().find(|e| e.definition == def) {
        let xmax = e
            .cells
            .iter()
            .map(|&n| (n as f64).powf(-3.0 / 8.0))
            .fold(0.0, f64::max);
        let line = [0.0, xmax]
            .iter()
            .map(|&x| Dot::new(x, e.fr_star_infinite.value + e.a.value * x))
            .collect();
        shift_chart = shift_chart.series(Series::line(
            &format!(
                "f_r*(∞) = {:.3} ± {:.3}",
                e.fr_star_infinite.value, e.fr_star_infinite.se
            ),
            line,
        ));
    }
    Ok(Box::new(Grid {
        panels: vec![above, phi, shift_chart],
        columns: 3,
    }))
}

/// Figure 4: D against p0bar for each kind of disorder.
fn disorder_types(r: &Report) -> Result<Box<dyn Saved>> {
    let mut chart = Chart::new("Disorder types", Axis::linear("⟨p₀⟩"), Axis::log("D"));
    for (k, f) in r.families.iter().enumerate() {
        let mut pts: Vec<&Point> = r.points.iter().filter(|p| p.scene.family() == *f).collect();
        pts.sort_by(|a, b| a.scene.p0bar.total_cmp(&b.scene.p0bar));
        let label = match f.kind.as_str() {
            "none" => "H".to_string(),
            _ => format!("{}, σ = {}", family_label(f), pts[0].scene.sigma),
        };
        let dots = pts
            .iter()
            .map(|p| Dot::new(p.scene.p0bar, p.get("D").0).y_err(p.get("D").1))
            .collect();
        chart = chart.series(Series::line_markers(&label, dots).color(k));
    }
    Ok(Box::new(chart.legend(Some(Corner::LowerRight))))
}

/// Figure 4: D against xi at p0bar = 3.85, one series per sigma and reading.
fn d_against_xi(r: &Report) -> Result<Box<dyn Saved>> {
    let mut chart = Chart::new(
        "D against ξ, ⟨p₀⟩ = 3.85",
        Axis::linear("ξ"),
        Axis::log("D"),
    );
    let mut k = 0;
    for normalize in [false, true] {
        for sigma in distinct(r.points.iter().map(|p| p.scene.sigma)) {
            let mut pts: Vec<&Point> = r
                .points
                .iter()
                .filter(|p| {
                    p.scene.sigma == sigma && (p.scene.normalize == normalize || p.scene.xi == 0.0)
                })
                .collect();
            pts.sort_by(|a, b| a.scene.xi.total_cmp(&b.scene.xi));
            pts.dedup_by(|a, b| a.scene.xi == b.scene.xi);
            let dots = pts
                .iter()
                .map(|p| Dot::new(p.scene.xi, p.get("D").0).y_err(p.get("D").1))
                .collect();
            chart = chart.series(
                Series::line_markers(&format!("σ = {sigma}, {}", reading(normalize)), dots)
                    .color(k),
            );
            k += 1;
        }
    }
    Ok(Box::new(chart.legend(Some(Corner::LowerRight))))
}

/// Figure 4: the collapse for each xi and reading.
fn collapse_xi(r: &Report) -> Result<Box<dyn Saved>> {
    let xis = distinct(r.points.iter().map(|p| p.scene.xi));
    let mut panels = Vec::new();
    for normalize in [false, true] {
        for &xi in &xis {
            let pts = family_points(r, "substrate", xi, normalize);
            if !pts.is_empty() {
                panels.push(collapse_chart(
                    r,
                    &pts,
                    &format!("ξ = {xi}, {}", reading(normalize)),
                    false,
                )?);
            }
        }
    }
    let columns = xis.len().max(1);
    Ok(Box::new(Grid { panels, columns }))
}

/// A run of a sweep's table: its scene and folder.
struct Run {
    scene: Scene,
    folder: PathBuf,
}

/// The finished runs of a sweep, from its `table.csv`.
fn finished_runs(ctx: &Inputs, sweep: &str) -> Result<Vec<Run>> {
    let dir = ctx.sweep(sweep)?;
    let path = dir.join("table.csv");
    let mut rd =
        csv::Reader::from_path(&path).with_context(|| format!("reading {}", path.display()))?;
    let h = rd.headers()?.clone();
    let (status, folder) = (
        h.iter()
            .position(|c| c == "status")
            .context("no status column")?,
        h.iter()
            .position(|c| c == "folder")
            .context("no folder column")?,
    );
    let mut runs = Vec::new();
    for rec in rd.records() {
        let rec = rec?;
        if &rec[status] == "finished" {
            let f = dir.join(&rec[folder]);
            let path = f.join(crate::run::SCENE);
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            runs.push(Run {
                scene: Scene::from_toml(&text)?,
                folder: f,
            });
        }
    }
    Ok(runs)
}

/// A run's final configuration: box, positions, p0 and perimeters.
struct Cells {
    bx: PeriodicBox,
    x: Vec<f64>,
    y: Vec<f64>,
    p0: Vec<f64>,
    perimeter: Vec<f64>,
}

fn final_cells(run: &Run) -> Result<Cells> {
    let side = run.scene.box_side();
    let bx = PeriodicBox::new(side, side).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (_, pos) = read_npy_f64(&run.folder.join("positions.npy"))?;
    let x = pos.iter().step_by(2).copied().collect();
    let y = pos.iter().skip(1).step_by(2).copied().collect();
    let (_, p0) = read_npy_f64(&run.folder.join("p0.npy"))?;
    let (_, perimeter) = read_npy_f64(&run.folder.join("perimeter.npy"))?;
    Ok(Cells {
        bx,
        x,
        y,
        p0,
        perimeter,
    })
}

/// Figure 2's snapshots: the run nearest the middle of the transition (predicted
/// f_r closest to 1/2 at the median sigma), rigid cells black, for both definitions.
fn snapshots(ctx: &Inputs, sweep: &str) -> Result<Box<dyn Saved>> {
    let runs = finished_runs(ctx, sweep)?;
    let sigmas = distinct(runs.iter().map(|r| r.scene.disorder.sigma));
    let Some(&sigma) = sigmas.get(sigmas.len() / 2) else {
        bail!("the snapshots need a finished run of {sweep}");
    };
    let run = runs
        .iter()
        .filter(|r| r.scene.disorder.sigma == sigma)
        .min_by(|a, b| {
            let f = |r: &Run| {
                (crate::analyze::stats::rigid_fraction(
                    r.scene.tissue.shape_index,
                    sigma,
                    r.scene.observe.threshold,
                ) - 0.5)
                    .abs()
            };
            f(a).total_cmp(&f(b))
        })
        .expect("a run at the median sigma");
    let c = final_cells(run)?;
    let polys = voronoi_polygons(&c.bx, &c.x, &c.y)?;
    let t = run.scene.observe.threshold;
    let by_pref: Vec<bool> = c.p0.iter().map(|&p| p < t).collect();
    let by_shape: Vec<bool> = c.perimeter.iter().map(|&p| p < t).collect();
    let head = format!("⟨p₀⟩ = {}, σ = {sigma}", run.scene.tissue.shape_index);
    Ok(Box::new(Grid {
        panels: vec![
            TissueView::rigidity(&format!("{head}: p₀ < {t}"), &c.bx, polys.clone(), &by_pref),
            TissueView::rigidity(&format!("{head}: p < {t}"), &c.bx, polys, &by_shape),
        ],
        columns: 2,
    }))
}

/// The averaged substrate of a run of each xi (0.125, 0.5, 2 when present) and
/// reading, with the tissue's outlines on it.
fn substrate_pictures(ctx: &Inputs, sweep: &str) -> Result<Box<dyn Saved>> {
    let runs = finished_runs(ctx, sweep)?;
    let mut panels = Vec::new();
    let mut columns = 0;
    for normalize in [false, true] {
        let mut row = 0;
        for xi in [0.125, 0.5, 2.0] {
            let Some(run) = runs.iter().find(|r| {
                r.scene.disorder.xi == xi
                    && r.scene.disorder.normalize == normalize
                    && r.scene.run.index == 0
            }) else {
                continue;
            };
            let (field, n) = substrate_of(&run.scene, &|_, _, _| {})?;
            let field = field.context("a substrate scene")?.to_field();
            let c = final_cells(run)?;
            let polys = voronoi_polygons(&c.bx, &c.x, &c.y)?;
            let scale = ColorScale::fit("p₀ of the tile", &field.values, false)?;
            panels.push(
                FieldView::new(
                    &format!("ξ = {xi} ({n} tiles), {}", reading(normalize)),
                    &c.bx,
                    field.n,
                    field.values,
                    scale,
                )
                .with_outlines(polys),
            );
            row += 1;
        }
        columns = columns.max(row);
    }
    if panels.is_empty() {
        bail!("no finished run of {sweep} at xi = 0.125, 0.5 or 2");
    }
    Ok(Box::new(Grid { panels, columns }))
}

/// Tension distributions: each xi's histogram (summed over its runs, normalised to
/// a density), xi < 1 and xi > 1 in two panels, per reading.
fn tension(ctx: &Inputs, sweep: &str) -> Result<Box<dyn Saved>> {
    let runs = finished_runs(ctx, sweep)?;
    let mut csv = String::from("xi,normalize,tau,density\n");
    let mut panels = Vec::new();
    for normalize in [false, true] {
        for (side, below) in [("ξ < 1", true), ("ξ > 1", false)] {
            let mut chart = Chart::new(
                &format!("{side}, {}", reading(normalize)),
                Axis::linear("τ = p − p₀"),
                Axis::linear("density"),
            );
            for (k, xi) in distinct(runs.iter().map(|r| r.scene.disorder.xi))
                .into_iter()
                .enumerate()
            {
                if (xi < 1.0) != below {
                    continue;
                }
                let mut hist: Option<(f64, f64, Vec<f64>)> = None;
                for r in runs.iter().filter(|r| {
                    r.scene.disorder.xi == xi && r.scene.disorder.normalize == normalize
                }) {
                    let text = std::fs::read_to_string(r.folder.join("summary.json"))?;
                    let v: serde_json::Value = serde_json::from_str(&text)?;
                    let h = &v["observables"]["tension_histogram"];
                    let counts: Vec<f64> = h["counts"]
                        .as_array()
                        .context("a tension histogram (observe.rigidity)")?
                        .iter()
                        .filter_map(|c| c.as_f64())
                        .collect();
                    let (lo, hi) = (
                        h["min"].as_f64().unwrap_or(-1.0),
                        h["max"].as_f64().unwrap_or(1.0),
                    );
                    let e = hist.get_or_insert((lo, hi, vec![0.0; counts.len()]));
                    for (a, b) in e.2.iter_mut().zip(&counts) {
                        *a += b;
                    }
                }
                let Some((lo, hi, counts)) = hist else {
                    continue;
                };
                let total: f64 = counts.iter().sum();
                let w = (hi - lo) / counts.len() as f64;
                let dots: Vec<Dot> = counts
                    .iter()
                    .enumerate()
                    .map(|(i, c)| Dot::new(lo + (i as f64 + 0.5) * w, c / (total * w)))
                    .collect();
                for d in &dots {
                    csv.push_str(&format!("{xi},{normalize},{},{}\n", d.x, d.y));
                }
                chart = chart.series(Series::line(&format!("ξ = {xi}"), dots).color(k));
            }
            panels.push(chart.legend(Some(Corner::UpperRight)));
        }
    }
    write_atomic(&ctx.out.join("tension.csv"), csv.as_bytes())?;
    Ok(Box::new(Grid { panels, columns: 2 }))
}

/// The averaged substrate's sd against xi, next to sigma/sqrt(n), and its
/// correlation length (where the autocorrelation along a row falls to 1/e), for
/// sigma = 0.184 on the box of `ctx.substrate_cells` cells.
fn substrate_stats(ctx: &Inputs) -> Result<Box<dyn Saved>> {
    let cells = ctx.substrate_cells;
    let sigma = 0.184;
    let mut csv = String::from("xi,disk_tiles,sd,sigma_over_sqrt_n,correlation_length\n");
    let (mut sd, mut predicted, mut length) = (Vec::new(), Vec::new(), Vec::new());
    for xi in [0.0, 0.0625, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0] {
        let mut scene = Scene::default();
        scene.tissue.cells = cells;
        scene.disorder.kind = crate::config::DisorderKind::Substrate;
        scene.disorder.sigma = sigma;
        scene.disorder.xi = xi;
        scene
            .validate()
            .with_context(|| format!("the substrate at xi = {xi}"))?;
        let (field, n) = substrate_of(&scene, &|_, _, _| {})?;
        let field = field.expect("a substrate scene").to_field();
        let (_, s) = field.stats();
        let l = correlation_length(&field.values, field.n) * field.tile;
        let x = if xi == 0.0 { field.tile } else { xi };
        csv.push_str(&format!("{xi},{n},{s},{},{l}\n", sigma / (n as f64).sqrt()));
        sd.push(Dot::new(x, s));
        predicted.push(Dot::new(x, sigma / (n as f64).sqrt()));
        length.push(Dot::new(x, l));
    }
    write_atomic(&ctx.out.join("substrate_stats.csv"), csv.as_bytes())?;
    let a = Chart::new(
        &format!("sd of the averaged substrate, σ = {sigma}"),
        Axis::log("ξ (ξ = δ: no averaging)"),
        Axis::log("sd"),
    )
    .series(Series::markers("measured", sd))
    .series(Series::line("σ / √n", predicted))
    .legend(Some(Corner::LowerLeft));
    let b = Chart::new(
        "Correlation length",
        Axis::log("ξ"),
        Axis::log("ℓ (1/e of the autocorrelation)"),
    )
    .series(Series::line_markers("measured", length))
    .legend(Some(Corner::UpperLeft));
    Ok(Box::new(Grid {
        panels: vec![a, b],
        columns: 2,
    }))
}

/// The shift (in tiles, interpolated) at which the autocorrelation along rows of
/// a periodic `n x n` field first falls below 1/e.
fn correlation_length(values: &[f64], n: usize) -> f64 {
    let m = values.iter().sum::<f64>() / values.len() as f64;
    let d: Vec<f64> = values.iter().map(|v| v - m).collect();
    let var = d.iter().map(|v| v * v).sum::<f64>();
    let at = |s: usize| -> f64 {
        let mut c = 0.0;
        for j in 0..n {
            let row = &d[j * n..(j + 1) * n];
            for i in 0..n {
                c += row[i] * row[(i + s) % n];
            }
        }
        c / var
    };
    let target = (-1.0_f64).exp();
    let mut prev = 1.0;
    for s in 1..n / 2 {
        let c = at(s);
        if c < target {
            return (s - 1) as f64 + (prev - target) / (prev - c);
        }
        prev = c;
    }
    (n / 2) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A field that is a moving average of white noise over w tiles has a
    /// triangular autocorrelation 1 - s/w: it falls to 1/e at s = w (1 - 1/e).
    #[test]
    fn correlation_length_of_a_box_average() {
        let (n, w) = (256usize, 8usize);
        let mut rng = confluent_core::rng::Stream::new(1, 0, confluent_core::rng::Purpose::Noise);
        let white: Vec<f64> = (0..n * n).map(|_| rng.normal()).collect();
        let avg: Vec<f64> = (0..n * n)
            .map(|k| {
                let (i, j) = (k % n, k / n);
                (0..w).map(|s| white[j * n + (i + s) % n]).sum::<f64>() / w as f64
            })
            .collect();
        let l = correlation_length(&avg, n);
        let want = w as f64 * (1.0 - (-1.0_f64).exp());
        assert!((l - want).abs() < 0.2, "{l} against {want}");
    }
}
