//! `confluent plot RUN_DIR`: the figures of one run folder.
//!
//! A finished run gives the MSD with its fitted `4Dt`, `q(t)`, the final tissue
//! coloured by `p0`, and, with the rigidity observers on, `f_r` and `φ` over time
//! and the final tissue coloured by rigidity for both definitions (the labels the
//! observers wrote, `cluster_*.npy`: rigid black, fluid grey). An unfinished or
//! failed run has only its checkpoint: the MSD and `q` so far and the tissue at the
//! checkpoint, without the fit or the rigidity pictures, and the report says so.

use super::{Axis, Chart, ColorScale, Corner, Point, Series, TissueView, save, voronoi_polygons};
use crate::config::Scene;
use crate::output::{read_npy_f64, read_npy_i32};
use crate::run::{Folder, PLOTS, Saved, inspect};
use crate::simulation::{Sample, fit_diffusion};
use anyhow::{Context, Result, bail};
use confluent_core::PeriodicBox;
use std::path::{Path, PathBuf};

/// What [`plot_run`] wrote, and what it could not draw and why.
#[derive(Debug, Default)]
pub struct RunPlots {
    /// Every file written (each figure as PNG and SVG).
    pub written: Vec<PathBuf>,
    /// Figures left out, each with the reason.
    pub skipped: Vec<String>,
}

/// What a run folder holds for the figures.
struct RunData {
    scene: Scene,
    /// `None`: finished; `Some(step)`: plotted from the checkpoint at that step.
    unfinished_at: Option<u64>,
    t: Vec<f64>,
    msd: Vec<f64>,
    q: Vec<f64>,
    /// D and its standard error (finished runs).
    d: Option<(f64, f64)>,
    x: Vec<f64>,
    y: Vec<f64>,
    p0: Vec<f64>,
    /// Observables over time, and the final cluster labels by preference and by
    /// shape (observers on, finished).
    observed: Option<Observed>,
}

struct Observed {
    t: Vec<f64>,
    columns: Vec<(&'static str, Vec<f64>)>,
    labels_pref: Vec<i32>,
    labels_shape: Vec<i32>,
}

/// Writes the figures of the run in `dir` to `out` (default `dir/plots`). Errors
/// name the folder or file at fault: not a run folder, a run stopped before any
/// checkpoint, a file that does not parse.
pub fn plot_run(dir: &Path, out: Option<&Path>) -> Result<RunPlots> {
    let data = read_run(dir)?;
    let out = out.map_or_else(|| dir.join(PLOTS), Path::to_path_buf);
    let mut plots = RunPlots::default();
    let mut emit = |files: [PathBuf; 2]| plots.written.extend(files);
    let sc = &data.scene;
    let when = match data.unfinished_at {
        None => String::new(),
        Some(step) => format!(" (unfinished: checkpoint at step {step})"),
    };

    // MSD, log-log: the t = 0 sample is left out by the log axis.
    let msd_points = Point::xy(&data.t, &data.msd);
    let mut msd = Chart::new(
        &format!("Mean squared displacement{when}"),
        Axis::log("t"),
        Axis::log("MSD (A₀)"),
    )
    .series(Series::markers("MSD", msd_points));
    let t_fit = sc.run.fit_from_step as f64 * sc.run.dt;
    let fitted: Vec<(f64, f64)> = data
        .t
        .iter()
        .zip(&data.msd)
        .filter(|(t, m)| **t >= t_fit && m.is_finite())
        .map(|(&t, &m)| (t, m))
        .collect();
    // The summary's D for a finished run; a fit of the samples so far otherwise.
    let d = data.d.or_else(|| {
        let samples: Vec<Sample> = fitted
            .iter()
            .map(|&(t, msd)| Sample {
                t,
                msd,
                q: f64::NAN,
                energy: 0.0,
            })
            .collect();
        let (d, err) = fit_diffusion(&samples, t_fit);
        d.is_finite().then_some((d, err))
    });
    if let (Some((d, err)), false) = (d, fitted.is_empty()) {
        // The fit's intercept: the least-squares line through the window's mean.
        let n = fitted.len() as f64;
        let mean_t = fitted.iter().map(|p| p.0).sum::<f64>() / n;
        let mean_msd = fitted.iter().map(|p| p.1).sum::<f64>() / n;
        let a = mean_msd - 4.0 * d * mean_t;
        let (t0, t1) = (
            fitted[0].0.max(f64::MIN_POSITIVE),
            fitted[fitted.len() - 1].0,
        );
        // a + 4Dt bends on log axes: drawn through 64 points.
        let line: Vec<Point> = (0..64)
            .map(|k| {
                let t = t0 * (t1 / t0).powf(k as f64 / 63.0);
                Point::new(t, a + 4.0 * d * t)
            })
            .collect();
        let label = format!(
            "fit a + 4Dt{}: D = {} ± {} (t ≥ {})",
            if data.d.is_some() { "" } else { " so far" },
            sig(d),
            sig(err),
            sig(t_fit)
        );
        msd = msd.series(Series::line(&label, line));
    }
    emit(save(&msd, &out.join("msd")).context("the MSD figure")?);

    if data.q.iter().any(|q| q.is_finite()) {
        let q = Chart::new(
            &format!("Shape index{when}"),
            Axis::linear("t"),
            Axis::linear("q = ⟨P/√A⟩"),
        )
        .series(Series::line("q", Point::xy(&data.t, &data.q)))
        .legend(None);
        emit(save(&q, &out.join("q")).context("the q(t) figure")?);
    } else {
        plots
            .skipped
            .push("q(t): not recorded (no mechanics: K_A = K_P = 0)".into());
    }

    let side = sc.box_side();
    let bx = PeriodicBox::new(side, side).with_context(|| format!("the box of side {side}"))?;
    // An active gas can crowd into part of the box, where no periodic mesh
    // exists: its tissue pictures are left out, not the other figures.
    let polygons = match voronoi_polygons(&bx, &data.x, &data.y) {
        Ok(p) => p,
        Err(e) => {
            plots.skipped.push(format!(
                "the tissue pictures: the final positions have no Voronoi tessellation: {e:#}"
            ));
            Vec::new()
        }
    };
    let tessellated = !polygons.is_empty();
    if tessellated {
        let scale = ColorScale::fit("p₀", &data.p0, false)?;
        let tissue = TissueView::colored(
            &format!("Preferred shape index p₀{when}"),
            &bx,
            polygons.clone(),
            &data.p0,
            scale,
        );
        emit(save(&tissue, &out.join("tissue_p0")).context("the tissue by p0")?);
    }

    match &data.observed {
        Some(obs) => {
            let mut chart = Chart::new(
                "Rigidity over time",
                Axis::linear("t"),
                Axis::linear("fraction").range(0.0, 1.0),
            )
            .legend(Some(Corner::UpperRight));
            for (k, (name, v)) in obs.columns.iter().enumerate() {
                chart = chart.series(Series::line(name, Point::xy(&obs.t, v)).color(k));
            }
            emit(save(&chart, &out.join("rigidity")).context("the rigidity figure")?);
            let p0_star = sc.observe.threshold;
            let pictures = if tessellated {
                vec![
                    (&obs.labels_pref, "pref", format!("p₀ < {p0_star}")),
                    (&obs.labels_shape, "shape", format!("P/√A < {p0_star}")),
                ]
            } else {
                Vec::new()
            };
            for (labels, name, rule) in pictures {
                let rigid: Vec<bool> = labels.iter().map(|&l| l >= 0).collect();
                let view = TissueView::rigidity(
                    &format!(
                        "Rigid by {}: {rule}",
                        if name == "pref" {
                            "preference"
                        } else {
                            "shape"
                        }
                    ),
                    &bx,
                    polygons.clone(),
                    &rigid,
                );
                emit(
                    save(&view, &out.join(format!("tissue_rigid_{name}")))
                        .with_context(|| format!("the tissue rigid by {name}"))?,
                );
            }
        }
        None if data.unfinished_at.is_some() => plots
            .skipped
            .push("rigidity: the observers' labels are written when the run finishes".into()),
        None if sc.observe.rigidity => plots
            .skipped
            .push("rigidity: observe.rigidity is on but observables.csv is missing".into()),
        None => plots
            .skipped
            .push("rigidity: the observers were off (observe.rigidity = false)".into()),
    }
    Ok(plots)
}

/// Three significant digits, as a person writes them.
fn sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let e = v.abs().log10().floor() as i32;
    if (-3..4).contains(&e) {
        format!("{v:.*}", (2 - e).max(0) as usize)
    } else {
        format!("{v:.2e}")
    }
}

fn read_run(dir: &Path) -> Result<RunData> {
    match std::fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            bail!("{} does not exist", dir.display())
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", dir.display())),
        Ok(m) if !m.is_dir() => bail!("{} is not a folder (give a run's folder)", dir.display()),
        Ok(_) => {}
    }
    match inspect(dir)? {
        Folder::Finished => read_finished(dir),
        Folder::Empty => bail!("{} is empty: not a run folder", dir.display()),
        Folder::Foreign(names) => bail!(
            "{} is not a run folder of confluent run (it holds {}{})",
            dir.display(),
            names.iter().take(8).cloned().collect::<Vec<_>>().join(", "),
            if names.iter().any(|n| n == crate::run::SCENE) {
                ""
            } else {
                "; no scene.toml"
            }
        ),
        Folder::Unfinished(Saved::At(_))
        | Folder::Failed {
            checkpoint: Saved::At(_),
            ..
        } => read_checkpoint(dir),
        Folder::Unfinished(Saved::Unreadable(why)) => Err(crate::run::unreadable_checkpoint(
            dir,
            &why,
            "nothing to plot",
        )),
        Folder::Failed {
            error,
            checkpoint: Saved::Unreadable(why),
        } => Err(crate::run::unreadable_checkpoint(
            dir,
            &why,
            &format!("it failed ({error}); nothing to plot"),
        )),
        Folder::Unfinished(Saved::Nothing) => bail!(
            "the run in {} is unfinished and has no checkpoint yet: nothing to plot (it has no summary.json and no checkpoint.json)",
            dir.display()
        ),
        Folder::Failed { error, .. } => bail!(
            "the run in {} failed before its first checkpoint ({error}): nothing to plot",
            dir.display()
        ),
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

fn read_finished(dir: &Path) -> Result<RunData> {
    let scene_path = dir.join(crate::run::SCENE);
    let scene = Scene::from_toml(&read_text(&scene_path)?)
        .with_context(|| format!("in {}", scene_path.display()))?;
    let summary_path = dir.join("summary.json");
    let summary: serde_json::Value = serde_json::from_str(&read_text(&summary_path)?)
        .with_context(|| format!("parsing {}", summary_path.display()))?;
    let number = |key: &str| {
        summary[key]
            .as_f64()
            .with_context(|| format!("{}: no number `{key}`", summary_path.display()))
    };
    let d = Some((number("D")?, number("D_stderr")?));
    let msd_path = dir.join("msd.csv");
    let table = read_csv(&msd_path, &["t", "msd", "q"])?;
    let [t, msd, q] = <[Vec<f64>; 3]>::try_from(table).expect("three columns asked");
    let (_, positions) = read_npy_f64(&dir.join("positions.npy"))?;
    let n = scene.tissue.cells;
    if positions.len() != 2 * n {
        bail!(
            "{}: {} values, but {n} cells need {}",
            dir.join("positions.npy").display(),
            positions.len(),
            2 * n
        );
    }
    let (x, y) = positions.chunks(2).map(|p| (p[0], p[1])).unzip();
    let (_, p0) = read_npy_f64(&dir.join("p0.npy"))?;
    check_len(&dir.join("p0.npy"), p0.len(), n)?;
    let observed = if dir.join("observables.csv").exists() {
        const SHOWN: [(&str, &str); 4] = [
            ("f_r_pref", "f_r by preference"),
            ("phi_pref", "φ by preference"),
            ("f_r_shape", "f_r by shape"),
            ("phi_shape", "φ by shape"),
        ];
        let mut columns = vec!["t"];
        columns.extend(SHOWN.iter().map(|c| c.0));
        let mut cols = read_csv(&dir.join("observables.csv"), &columns)?;
        let t = cols.remove(0);
        let labels = |file: &str| -> Result<Vec<i32>> {
            let path = dir.join(file);
            let (_, v) = read_npy_i32(&path)?;
            check_len(&path, v.len(), n)?;
            Ok(v)
        };
        Some(Observed {
            t,
            columns: SHOWN.iter().map(|c| c.1).zip(cols).collect(),
            labels_pref: labels("cluster_pref.npy")?,
            labels_shape: labels("cluster_shape.npy")?,
        })
    } else {
        None
    };
    Ok(RunData {
        scene,
        unfinished_at: None,
        t,
        msd,
        q,
        d,
        x,
        y,
        p0,
        observed,
    })
}

fn read_checkpoint(dir: &Path) -> Result<RunData> {
    #[derive(serde::Deserialize)]
    struct Checkpoint {
        state: State,
    }
    #[derive(serde::Deserialize)]
    struct State {
        scene: Scene,
        step: u64,
        x: Vec<f64>,
        y: Vec<f64>,
        p0: Vec<f64>,
        samples: Vec<Sample>,
    }
    let path = dir.join("checkpoint.json");
    let c: Checkpoint = serde_json::from_str(&read_text(&path)?)
        .with_context(|| format!("parsing {}", path.display()))?;
    let s = c.state;
    Ok(RunData {
        t: s.samples.iter().map(|p| p.t).collect(),
        msd: s.samples.iter().map(|p| p.msd).collect(),
        q: s.samples.iter().map(|p| p.q).collect(),
        scene: s.scene,
        unfinished_at: Some(s.step),
        d: None,
        x: s.x,
        y: s.y,
        p0: s.p0,
        observed: None,
    })
}

fn check_len(path: &Path, found: usize, cells: usize) -> Result<()> {
    if found != cells {
        bail!("{}: {found} values for {cells} cells", path.display());
    }
    Ok(())
}

/// The named columns of a CSV file with a header; an empty field is NaN.
fn read_csv(path: &Path, columns: &[&str]) -> Result<Vec<Vec<f64>>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header = reader
        .headers()
        .with_context(|| format!("reading {}", path.display()))?
        .clone();
    let index: Vec<usize> = columns
        .iter()
        .map(|c| {
            header
                .iter()
                .position(|h| h == *c)
                .with_context(|| format!("{}: no column `{c}`", path.display()))
        })
        .collect::<Result<_>>()?;
    let mut out = vec![Vec::new(); columns.len()];
    for (row, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("reading {}", path.display()))?;
        for (k, &i) in index.iter().enumerate() {
            let field = record.get(i).unwrap_or("");
            let v = if field.is_empty() {
                f64::NAN
            } else {
                field.parse().with_context(|| {
                    format!(
                        "{} line {}: `{field}` in column `{}` is not a number",
                        path.display(),
                        row + 2,
                        columns[k]
                    )
                })?
            };
            out[k].push(v);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_as_written() {
        assert_eq!(sig(9.072e-4), "9.07e-4");
        assert_eq!(sig(0.0123), "0.0123");
        assert_eq!(sig(2.5), "2.50");
        assert_eq!(sig(10.0), "10.0");
    }
}
