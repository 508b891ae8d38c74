//! `confluent reproduce FIGURE`: one command per figure of the study, from its
//! sweeps to its images.
//!
//! A figure's sweeps are the paper-scale files of `examples/sweeps/` (compiled in,
//! so the binary alone reproduces). The smaller scales derive from them by fixed
//! rules ([`Scale::cut`]), and each figure's caption lists what they cut. A figure
//! runs (or resumes) its sweeps into `OUT/sweeps/SCALE/NAME/` (shared between
//! figures), merges each to its `table.csv`, analyses them together into
//! `OUT/FIGURE/SCALE/analysis/` and draws `OUT/FIGURE/SCALE/figures/`.

pub mod accuracy;

use crate::analyze::{self, Options, Topic};
use crate::cluster;
use crate::figures::Inputs;
use crate::sweep::{self, Sweep, SweepOptions};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// How much of the paper's protocol to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Scale {
    /// Tiny (N = 64, 2000 steps, coarse grids): under a minute a figure, to prove the
    /// pipeline end to end.
    Smoke,
    /// About half an hour a figure on 2 cores: N up to 4096, 5 x 10^4 steps, 2
    /// samples (4 for the collapse), every third grid point where grids are long.
    Quick,
    /// The paper's protocol: cluster jobs.
    Full,
}

/// A sweep of a figure: its name (its folder) and its paper-scale file.
pub struct SweepFile {
    /// The folder name under `sweeps/`.
    pub name: &'static str,
    /// The text of `examples/sweeps/NAME.toml`.
    pub text: &'static str,
}

macro_rules! sweep_file {
    ($name:literal) => {
        SweepFile {
            name: $name,
            text: include_str!(concat!("../../../examples/sweeps/", $name, ".toml")),
        }
    };
}

/// A figure of the study.
pub struct Figure {
    /// Its name on the command line.
    pub name: &'static str,
    /// What it shows (model.md section 5).
    pub title: &'static str,
    /// Its sweeps (none for the substrate's statistics, which need no runs).
    pub sweeps: Vec<SweepFile>,
    /// What of the analysis it draws: its caption gives the notes on these only.
    pub draws: &'static [Topic],
}

/// The figures, in the study's order.
pub fn figures() -> Vec<Figure> {
    vec![
        Figure {
            name: "phase-diagram",
            title: "D/D* over (p0bar, sigma) for S, with the onset lines of S, C and S(xi = 2)",
            sweeps: vec![
                sweep_file!("fig1_phase_diagram"),
                sweep_file!("fig1_onset_cell"),
                sweep_file!("fig1_onset_xi2"),
                sweep_file!("reference_dstar"),
            ],
            draws: &[
                Topic::DStar,
                Topic::Collapse,
                Topic::Percolation,
                Topic::Onset,
            ],
        },
        Figure {
            name: "collapse",
            title: "D/sigma against f_r, inset D against p0bar per sigma; snapshots of rigid cells",
            sweeps: vec![sweep_file!("fig2_collapse")],
            draws: &[Topic::Collapse],
        },
        Figure {
            name: "percolation",
            title: "phi against f_r - f_r* and f_r, chi against f_r, the peak's shift with N",
            sweeps: vec![sweep_file!("fig3_percolation")],
            draws: &[Topic::Percolation],
        },
        Figure {
            name: "disorder-types",
            title: "D against p0bar for H, C, S and S(xi = 2)",
            sweeps: vec![
                sweep_file!("fig4_types_H"),
                sweep_file!("fig4_types_C"),
                sweep_file!("fig4_types_S"),
                sweep_file!("fig4_types_S_xi2"),
            ],
            draws: &[],
        },
        Figure {
            name: "xi",
            title: "D against xi at p0bar = 3.85 for three sigma, both substrate readings",
            sweeps: vec![sweep_file!("fig4_xi")],
            draws: &[],
        },
        Figure {
            name: "collapse-xi",
            title: "D/sigma against f_r for four xi, both substrate readings",
            sweeps: vec![sweep_file!("fig4_collapse_xi")],
            draws: &[Topic::Collapse],
        },
        Figure {
            name: "substrate-pictures",
            title: "the averaged substrate and the tissue on it, xi = 0.125, 0.5 and 2",
            sweeps: vec![sweep_file!("fig5_tension")],
            draws: &[],
        },
        Figure {
            name: "tension",
            title: "tension distributions for xi < 1 and xi > 1",
            sweeps: vec![sweep_file!("fig5_tension")],
            draws: &[],
        },
        Figure {
            name: accuracy::STUDY,
            title: "what accuracy costs in time: dt, the integrator, the mesh filter and f32 kernels against a reference",
            sweeps: vec![],
            draws: &[],
        },
        Figure {
            name: "substrate-stats",
            title: "the averaged substrate's sd against xi next to sigma/sqrt(n), and its correlation length",
            sweeps: vec![],
            draws: &[],
        },
    ]
}

/// The figure named `name`, or an error listing the names.
pub fn figure(name: &str) -> Result<Figure> {
    let all = figures();
    let names: Vec<&str> = all.iter().map(|f| f.name).collect();
    all.into_iter().find(|f| f.name == name).with_context(|| {
        format!(
            "no figure `{name}`: the figures are {} (`confluent reproduce --list`)",
            names.join(", ")
        )
    })
}

impl Scale {
    /// The folder name.
    pub fn name(self) -> &'static str {
        match self {
            Scale::Smoke => "smoke",
            Scale::Quick => "quick",
            Scale::Full => "full",
        }
    }

    /// A paper-scale sweep file cut to this scale, and what was cut (one line per
    /// change). The rules: the run's steps and N set, samples cut, and long grids
    /// thinned (every k-th value of a range, the first values of a list).
    pub fn cut(self, text: &str) -> Result<(String, Vec<String>)> {
        let mut t: toml::Table = toml::from_str(text).context("a sweep file of the figure")?;
        let mut cuts = Vec::new();
        let (relax, steps, fit, every, checkpoint, cells_max, samples, range_max, list_max) =
            match self {
                Scale::Full => return Ok((text.to_string(), cuts)),
                Scale::Quick => (5000, 50_000, 12_500, 250, 25_000, 4096, None, 8, usize::MAX),
                Scale::Smoke => (200, 2000, 500, 50, 1000, 64, Some(2), 4, 3),
            };
        let run = table(&mut t, "run");
        let old = (
            int(run, "relax_steps"),
            int(run, "steps"),
            int(run, "fit_from_step"),
        );
        for (k, v) in [
            ("relax_steps", relax),
            ("steps", steps),
            ("fit_from_step", fit),
            ("msd_every", every),
            ("checkpoint_every", checkpoint),
        ] {
            run.insert(k.into(), toml::Value::Integer(v));
        }
        cuts.push(format!(
            "steps: {} relaxation + {} production, D fitted from step {} (the paper: {} + {}, from {})",
            relax, steps, fit, old.0, old.1, old.2
        ));
        let tissue = table(&mut t, "tissue");
        if let Some(n) = tissue.get("cells").and_then(toml::Value::as_integer)
            && n > cells_max
        {
            tissue.insert("cells".into(), toml::Value::Integer(cells_max));
            cuts.push(format!("N = {cells_max} (the paper: {n})"));
        }
        let sweep = table(&mut t, "sweep");
        if let Some(n) = sweep.get("samples").and_then(toml::Value::as_integer) {
            let m = samples.unwrap_or((n / 25).max(2)).min(n);
            if m < n {
                sweep.insert("samples".into(), toml::Value::Integer(m));
                cuts.push(format!("{m} samples a point (the paper: {n})"));
            }
        }
        for (key, value) in sweep.iter_mut() {
            match value {
                toml::Value::Array(list) if key == "tissue.cells" => {
                    let kept: Vec<toml::Value> = if self == Scale::Smoke {
                        vec![toml::Value::Integer(36), toml::Value::Integer(64)]
                    } else {
                        list.iter()
                            .filter(|v| v.as_integer().is_some_and(|n| n <= cells_max))
                            .cloned()
                            .collect()
                    };
                    cuts.push(format!("N in {} (the paper: {})", show(&kept), show(list)));
                    *list = kept;
                }
                toml::Value::Array(list) if list.len() > list_max => {
                    let before = show(list);
                    list.truncate(list_max);
                    cuts.push(format!("{key} in {} (the paper: {before})", show(list)));
                }
                toml::Value::Table(range) => {
                    let get = |k: &str| {
                        range
                            .get(k)
                            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                    };
                    let (Some(a), Some(b), Some(s)) = (get("start"), get("stop"), get("step"))
                    else {
                        continue;
                    };
                    let n = ((b - a) / s).round() as usize + 1;
                    if n > range_max {
                        let k = n.div_ceil(range_max);
                        // Round the thinned step to the grid's decimals.
                        let step = ((s * k as f64) * 1e9).round() / 1e9;
                        range.insert("step".into(), toml::Value::Float(step));
                        let m = ((b - a) / step + 1e-9).floor() as usize + 1;
                        cuts.push(format!(
                            "{key} from {a} by {step}: {m} values (the paper: {n}, by {s})"
                        ));
                    }
                }
                _ => {}
            }
        }
        Ok((toml::to_string(&t)?, cuts))
    }
}

fn table<'t>(t: &'t mut toml::Table, name: &str) -> &'t mut toml::Table {
    t.entry(name)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .expect("the sweep files' sections are tables")
}

fn int(t: &toml::Table, k: &str) -> i64 {
    t.get(k).and_then(toml::Value::as_integer).unwrap_or(0)
}

fn show(list: &[toml::Value]) -> String {
    let v: Vec<String> = list.iter().map(|v| v.to_string()).collect();
    format!("[{}]", v.join(", "))
}

/// How to reproduce.
pub struct ReproduceOptions {
    /// The scale.
    pub scale: Scale,
    /// The folder under which `FIGURE/SCALE/` goes.
    pub out: PathBuf,
    /// Run a full-scale figure here (it would take a cluster).
    pub yes: bool,
    /// Write the SLURM jobs of a full-scale figure's sweeps instead of running.
    pub slurm: bool,
    /// Runs at once.
    pub jobs: usize,
    /// Progress on stderr.
    pub progress: bool,
}

/// What a reproduction wrote.
pub struct Reproduced {
    /// The figure's folder (`OUT/FIGURE/SCALE`).
    pub folder: PathBuf,
    /// The images written.
    pub images: Vec<PathBuf>,
    /// Failed runs, by sweep.
    pub failed: Vec<String>,
    /// What the analysis could not give.
    pub notes: Vec<String>,
}

/// A sweep's folder, `OUT/sweeps/SCALE/NAME`: shared by the figures that use the
/// same sweep (tension and substrate-pictures), so it runs once.
fn sweep_dir(opts: &ReproduceOptions, name: &str) -> PathBuf {
    opts.out.join("sweeps").join(opts.scale.name()).join(name)
}

/// Runs or resumes the sweep `name` of `figure` in `OUT/sweeps/SCALE/NAME`; its
/// failed runs go to `failed`. Returns the sweep's folder.
pub(crate) fn run_sweep(
    opts: &ReproduceOptions,
    figure: &str,
    name: &str,
    sweep: &Sweep,
    say: &dyn Fn(&str),
    failed: &mut Vec<String>,
) -> Result<PathBuf> {
    let dir = sweep_dir(opts, name);
    say(&format!(
        "{figure}: sweep {name} ({} runs) -> {}",
        sweep.runs.len(),
        dir.display()
    ));
    let report = sweep::execute(
        sweep,
        &SweepOptions {
            out: dir.clone(),
            jobs: opts.jobs,
            shard: (0, 1),
            progress: opts.progress,
        },
    )?;
    for (f, e) in &report.failed {
        failed.push(format!("{name}/{}: {e}", f.display()));
    }
    if let Some(by) = report.interrupted {
        return Err(anyhow::Error::new(by).context(format!(
            "{figure}: the sweep {name} in {} was {by}, {} of its runs at a checkpoint; the same command resumes it",
            dir.display(),
            report.stopped.len()
        )));
    }
    Ok(dir)
}

/// Runs or resumes a figure's sweeps, then merges, analyses and plots. A full
/// scale figure only prints its cost (or writes SLURM jobs) unless `yes`.
pub fn reproduce(
    fig: &Figure,
    opts: &ReproduceOptions,
    say: &dyn Fn(&str),
) -> Result<Option<Reproduced>> {
    if fig.name == accuracy::STUDY {
        return accuracy::reproduce(opts, say);
    }
    let folder = opts.out.join(fig.name).join(opts.scale.name());
    let mut sweeps = Vec::new();
    let mut caption = vec![format!("# {}: {}", fig.name, fig.title), String::new()];
    caption.push(format!("Scale: {}.", opts.scale.name()));
    for s in &fig.sweeps {
        let (text, cuts) = opts.scale.cut(s.text)?;
        let expanded = Sweep::parse(&text, &[], true)
            .with_context(|| format!("the sweep `{}` at {} scale", s.name, opts.scale.name()))?;
        if !cuts.is_empty() {
            caption.push(format!("\n{} ({} runs):", s.name, expanded.runs.len()));
            caption.extend(cuts.iter().map(|c| format!("- {c}")));
        }
        sweeps.push((s, text, expanded));
    }
    if opts.scale == Scale::Full && !opts.yes {
        let (mut cost, mut seconds) = (0u64, 0.0);
        for (s, text, expanded) in &sweeps {
            cost += expanded.cost();
            let all: Vec<usize> = (0..expanded.runs.len()).collect();
            seconds += cluster::estimate_seconds(expanded, &all)?;
            if opts.slurm {
                let dir = sweep_dir(opts, s.name);
                let line = cluster::write_slurm(expanded, text, &[], &dir, None, None)?;
                say(&line);
            }
        }
        say(&format!(
            "{} at full scale: {} runs, {:.2e} cell-steps, about {:.0} core-hours on this machine (calibrated on short runs of each kind); {}",
            fig.name,
            sweeps.iter().map(|s| s.2.runs.len()).sum::<usize>(),
            cost as f64,
            seconds / 3600.0,
            if opts.slurm {
                "the SLURM jobs are written (submit.sh in each sweep folder)"
            } else {
                "pass --slurm to write cluster jobs, or --yes to run it here"
            }
        ));
        return Ok(None);
    }
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    let mut tables = Vec::new();
    let mut failed = Vec::new();
    for (s, _, expanded) in &sweeps {
        let dir = run_sweep(opts, fig.name, s.name, expanded, say, &mut failed)?;
        let merged = sweep::merge(std::slice::from_ref(&dir))?;
        let table = dir.join("table.csv");
        crate::output::write_atomic(&table, merged.csv.as_bytes())?;
        tables.push((s.name, table, dir));
    }
    let analysis = folder.join("analysis");
    let report = if tables.is_empty() {
        None
    } else {
        let paths: Vec<&Path> = tables.iter().map(|t| t.1.as_path()).collect();
        let r = analyze::analyze(&paths, &Options::default())?;
        r.write(&analysis)?;
        Some(r)
    };
    let figures_dir = folder.join("figures");
    std::fs::create_dir_all(&figures_dir)
        .with_context(|| format!("creating {}", figures_dir.display()))?;
    let ctx = Inputs {
        substrate_cells: if opts.scale == Scale::Smoke { 64 } else { 1024 },
        report: report.as_ref(),
        sweeps: tables.iter().map(|t| (t.0, t.2.clone())).collect(),
        out: figures_dir,
    };
    let images = crate::figures::draw(fig.name, &ctx)?;
    let notes: Vec<String> = report
        .iter()
        .flat_map(|r| &r.notes)
        .filter(|n| fig.draws.contains(&n.about))
        .map(|n| n.text.clone())
        .collect();
    if !notes.is_empty() {
        caption.push("\nWhat the analysis could not give:".into());
        caption.extend(notes.iter().map(|n| format!("- {n}")));
    }
    caption.push(String::new());
    crate::output::write_atomic(&folder.join("caption.md"), caption.join("\n").as_bytes())?;
    Ok(Some(Reproduced {
        folder,
        images,
        failed,
        notes,
    }))
}

/// Refuses what cannot be reproduced at all (used before any work).
pub fn check(opts: &ReproduceOptions) -> Result<()> {
    if opts.jobs == 0 {
        bail!("--jobs 0: give at least 1");
    }
    if opts.slurm && opts.scale != Scale::Full {
        bail!(
            "--slurm writes the cluster jobs of a full-scale figure: add --scale full (smaller scales run here)"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every figure's sweeps expand at every scale, and the smaller scales say what
    /// they cut and stay within their budgets.
    #[test]
    fn every_figure_expands_at_every_scale() {
        for f in figures() {
            for scale in [Scale::Smoke, Scale::Quick, Scale::Full] {
                let mut cost = 0;
                for s in &f.sweeps {
                    let (text, cuts) = scale.cut(s.text).unwrap();
                    let sw = Sweep::parse(&text, &[], true)
                        .unwrap_or_else(|e| panic!("{} {}: {e:#}", f.name, s.name));
                    assert_eq!(cuts.is_empty(), scale == Scale::Full, "{}", s.name);
                    cost += sw.cost();
                }
                // Cell-steps: smoke about a second of work, quick about half an hour
                // on two cores at 0.1 us a cell-step.
                match scale {
                    Scale::Smoke => assert!(cost < 5e7 as u64, "{} {cost}", f.name),
                    Scale::Quick => assert!(cost < 4e10 as u64, "{} {cost}", f.name),
                    Scale::Full => {}
                }
            }
        }
        let e = figure("nope").err().expect("no such figure").to_string();
        assert!(e.contains("phase-diagram, collapse"), "{e}");
    }
}
