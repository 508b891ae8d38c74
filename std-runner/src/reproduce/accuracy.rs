//! The accuracy-versus-time study (`confluent reproduce accuracy-vs-time`): what
//! each knob that trades accuracy for time costs, and what it changes, on one
//! protocol.
//!
//! The knobs: the time step `run.dt`, the integrator `run.integrator` (Euler or
//! Heun), the mesh filter `run.mesh_filter` (certified or exact), the kernels'
//! precision `run.precision` (f64 or f32) and the renumbering of the cells along
//! the Hilbert curve `run.resort_every` (never, or every 1000 steps).
//! Each variant
//! runs the same two scenes near their transitions (H at p0 = 3.82, S at the
//! default substrate) for the same physical time, with the same seeds, and is
//! compared with the reference, Euler at dt = 0.0025: D, q and the steady-state
//! energy, each with its standard error over samples, so that a difference below
//! the noise reads as such; the energy's drift over production; the error of the
//! variant's forces against the f64 kernels' on its own final states; and the cost of a
//! step from [`crate::bench::measure`] (a benchmark, not a timed run), per
//! cell-step and per cell and unit of simulated time (what a study pays).

use super::{ReproduceOptions, Reproduced, Scale, run_sweep};
use crate::analyze::stats::{least_squares, mean_se};
use crate::bench::{self, BenchOptions, Stage};
use crate::config::{Integrator, MeshFilter, Precision, Scene};
use crate::io::fmt_f64;
use crate::output::{read_npy_f64, write_atomic};
use crate::plot::{Axis, Chart, Corner, Point, Series, save};
use crate::sweep::Sweep;
use anyhow::{Context, Result, bail};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The study's name on `confluent reproduce`'s list.
pub const STUDY: &str = "accuracy-vs-time";

/// The time steps compared; the first is the reference's.
pub const TIME_STEPS: [f64; 5] = [0.0025, 0.005, 0.01, 0.02, 0.04];

/// The time step at which the mesh filters, the precisions and the renumbering
/// are compared (both integrators).
const FILTER_DT: f64 = 0.01;

/// The renumbering's period in the study: the one docs/benchmarks.md measures
/// (a renumbering costs 15-20 steps, so 2% at this period).
const RESORT_EVERY: u64 = 1000;

/// A scene of the study: its name and the keys that make it.
struct Case {
    name: &'static str,
    what: &'static str,
    sets: &'static [&'static str],
}

const CASES: [Case; 2] = [
    Case {
        name: "H",
        what: "homogeneous, p0 = 3.82 (just above its transition at about 3.81)",
        sets: &[
            "disorder.kind=none",
            "disorder.sigma=0",
            "tissue.shape_index=3.82",
        ],
    },
    Case {
        name: "S",
        what: "random substrate, p0bar = 3.85, sigma = 0.184 (the default scene)",
        sets: &["disorder.kind=substrate"],
    },
];

/// How long and how often, per scale. Times are physical (model units), the same
/// for every time step.
#[derive(Clone, Copy, Debug)]
struct Protocol {
    cells: usize,
    relax_time: f64,
    production_time: f64,
    sample_time: f64,
    samples: u64,
    bench_steps: Option<u64>,
}

impl Protocol {
    fn of(scale: Scale) -> Self {
        match scale {
            Scale::Smoke => Self {
                cells: 64,
                relax_time: 2.0,
                production_time: 20.0,
                sample_time: 0.2,
                samples: 2,
                bench_steps: Some(100),
            },
            Scale::Quick => Self {
                cells: 1024,
                relax_time: 50.0,
                production_time: 400.0,
                sample_time: 2.0,
                samples: 4,
                bench_steps: None,
            },
            Scale::Full => Self {
                cells: 1024,
                relax_time: 100.0,
                production_time: 2000.0,
                sample_time: 2.0,
                samples: 16,
                bench_steps: None,
            },
        }
    }

    /// `time / dt` steps (the time steps divide the protocol's times).
    fn steps(time: f64, dt: f64) -> u64 {
        (time / dt).round() as u64
    }

    /// The keys of a run at `dt`, for `Scene::with_overrides` or a sweep's `--set`.
    fn sets(&self, case: &Case, dt: f64) -> Vec<String> {
        let steps = Self::steps(self.production_time, dt);
        let mut sets: Vec<String> = case.sets.iter().map(|s| s.to_string()).collect();
        sets.extend([
            format!("tissue.cells={}", self.cells),
            format!("run.dt={dt}"),
            format!("run.relax_steps={}", Self::steps(self.relax_time, dt)),
            format!("run.steps={steps}"),
            format!("run.msd_every={}", Self::steps(self.sample_time, dt)),
            format!("run.fit_from_step={}", steps / 4),
        ]);
        sets
    }
}

/// One variant: the knobs' values.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Variant {
    dt: f64,
    integrator: Integrator,
    filter: MeshFilter,
    precision: Precision,
    resort_every: u64,
}

impl Variant {
    fn of(scene: &Scene) -> Self {
        Self {
            dt: scene.run.dt,
            integrator: scene.run.integrator,
            filter: scene.run.mesh_filter,
            precision: scene.run.precision,
            resort_every: scene.run.resort_every,
        }
    }

    /// At `dt`, the certified filter and f64, never renumbered.
    fn plain(dt: f64, integrator: Integrator) -> Self {
        Self {
            dt,
            integrator,
            filter: MeshFilter::Certified,
            precision: Precision::F64,
            resort_every: 0,
        }
    }

    fn is_reference(&self) -> bool {
        *self == Self::plain(TIME_STEPS[0], Integrator::Euler)
    }

    /// The integrator's, the filter's and the precision's names as a scene writes
    /// them.
    fn names(&self) -> (String, String, String) {
        let name = |v: toml::Value| v.as_str().unwrap_or("?").to_string();
        (
            name(toml::Value::try_from(self.integrator).expect("an enum serialises")),
            name(toml::Value::try_from(self.filter).expect("an enum serialises")),
            name(toml::Value::try_from(self.precision).expect("an enum serialises")),
        )
    }
}

/// A quantity's mean and standard error over samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Estimate {
    mean: f64,
    se: f64,
}

impl Estimate {
    fn of(v: &[f64]) -> Self {
        let (mean, se) = mean_se(v);
        Self { mean, se }
    }

    /// Within two standard errors of zero.
    fn consistent_with_zero(self) -> bool {
        self.mean.abs() <= 2.0 * self.se
    }

    /// Below `bound` in size at two standard errors.
    fn within(self, bound: f64) -> bool {
        self.mean.abs() + 2.0 * self.se < bound
    }
}

/// One run's measurements.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sample {
    index: u64,
    d: f64,
    q: f64,
    energy: f64,
    drift: f64,
    /// The rms of the difference between the run's kernels' forces and the f64
    /// kernels', over the rms f64 force, at the run's final state.
    force_error: f64,
}

/// The errors of `runs` against `reference`, paired by `run.index`: a variant's run
/// and the reference's with the same index share the initial state, the substrate
/// and the noise stream, so their difference has far less scatter than two
/// independent means (D relative, q and energy absolute).
fn paired(runs: &[Sample], reference: &[Sample]) -> Option<[Estimate; 3]> {
    let pairs: Vec<(&Sample, &Sample)> = runs
        .iter()
        .filter_map(|r| {
            reference
                .iter()
                .find(|f| f.index == r.index)
                .map(|f| (r, f))
        })
        .collect();
    if pairs.len() < 2 || pairs.iter().any(|(_, f)| f.d <= 0.0) {
        return None;
    }
    let of = |f: &dyn Fn(&Sample, &Sample) -> f64| {
        Estimate::of(&pairs.iter().map(|(r, f0)| f(r, f0)).collect::<Vec<f64>>())
    };
    Some([
        of(&|r, f| r.d / f.d - 1.0),
        of(&|r, f| r.q - f.q),
        of(&|r, f| r.energy - f.energy),
    ])
}

/// What one variant of one scene measured.
#[derive(Clone, Debug)]
struct Row {
    case: &'static str,
    variant: Variant,
    /// Whole steps, ns per cell-step: median and range over the benchmark's blocks.
    ns: (f64, f64, f64),
    d: Estimate,
    q: Estimate,
    energy: Estimate,
    drift: Estimate,
    force_error: Estimate,
    /// The finished runs, by index.
    samples: Vec<Sample>,
}

impl Row {
    /// ns per cell and unit of simulated time.
    fn cost(&self) -> f64 {
        self.ns.0 / self.variant.dt
    }
}

/// The sweeps of the study: per scene and time step, the integrators (and at
/// [`FILTER_DT`] the filters and precisions) times the samples; and at
/// [`FILTER_DT`] the integrators renumbered every [`RESORT_EVERY`] steps.
fn sweeps(p: &Protocol) -> Result<Vec<(String, &'static Case, f64, Sweep)>> {
    let mut out = Vec::new();
    let integrators = "\"run.integrator\" = [\"euler\", \"heun\"]\n";
    for case in &CASES {
        let mut add = |name: String, dt: f64, knobs: &str| -> Result<()> {
            let text = format!("[sweep]\nsamples = {}\n{integrators}{knobs}", p.samples);
            let sw = Sweep::parse(&text, &p.sets(case, dt), true)
                .with_context(|| format!("the study's sweep {name}"))?;
            out.push((name, case, dt, sw));
            Ok(())
        };
        for dt in TIME_STEPS {
            let filters = if dt == FILTER_DT {
                "\"run.mesh_filter\" = [\"certified\", \"exact\"]\n\"run.precision\" = [\"f64\", \"f32\"]\n"
            } else {
                ""
            };
            add(format!("accuracy_{}_dt{dt}", case.name), dt, filters)?;
        }
        let resort = format!("\"run.resort_every\" = [{RESORT_EVERY}]\n");
        let name = format!("accuracy_{}_dt{FILTER_DT}_resort{RESORT_EVERY}", case.name);
        add(name, FILTER_DT, &resort)?;
    }
    Ok(out)
}

/// The mean energy per cell over production samples at `t >= from`, and its slope
/// in `t` there (per unit time), from a run's `msd.csv`.
fn energy_of(run: &Path, from: f64) -> Result<(f64, f64)> {
    let path = run.join("msd.csv");
    let mut r =
        csv::Reader::from_path(&path).with_context(|| format!("reading {}", path.display()))?;
    let header = r
        .headers()
        .with_context(|| format!("reading {}", path.display()))?
        .clone();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{} has no `{name}` column", path.display()))
    };
    let (tc, ec) = (col("t")?, col("energy_per_cell")?);
    let (mut t, mut e) = (Vec::new(), Vec::new());
    // Sample times are multiples of the time step: a relative slack keeps the one
    // at `from` however it rounded.
    let from = from * (1.0 - 1e-9);
    for rec in r.records() {
        let rec = rec.with_context(|| format!("reading {}", path.display()))?;
        let time: f64 = rec.get(tc).unwrap_or("").parse().unwrap_or(f64::NAN);
        let energy: f64 = rec.get(ec).unwrap_or("").parse().unwrap_or(f64::NAN);
        if time >= from && energy.is_finite() {
            t.push(time);
            e.push(energy);
        }
    }
    if t.len() < 3 {
        bail!(
            "{}: fewer than 3 energy samples after t = {from}",
            path.display()
        );
    }
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    let w = vec![1.0; t.len()];
    let (c, _) = least_squares(&t, &e, &w, |x| [1.0, x])
        .with_context(|| format!("{}: no energy slope", path.display()))?;
    Ok((mean, c[1]))
}

/// How far the forces of the kernels in `precision` are from the f64 kernels' at
/// a finished run's final state: the rms of the difference over the rms force.
fn force_error_of(run: &Path, scene: &Scene, precision: Precision) -> Result<f64> {
    let side = scene.box_side();
    let bx = confluent_core::PeriodicBox::new(side, side).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (_, pos) = read_npy_f64(&run.join("positions.npy"))?;
    let (_, p0) = read_npy_f64(&run.join("p0.npy"))?;
    let x = pos.iter().step_by(2).copied().collect();
    let y = pos.iter().skip(1).step_by(2).copied().collect();
    let moduli = crate::simulation::moduli(scene);
    let mut t = crate::tissue::Tissue::new(bx, x, y, p0, moduli)
        .map_err(|e| anyhow::anyhow!("{}: {e}", run.display()))?;
    let kernels = match precision {
        Precision::F64 => confluent_core::Precision::F64,
        Precision::F32 => confluent_core::Precision::F32,
    };
    let at = |t: &mut crate::tissue::Tissue, p| -> Result<(Vec<f64>, Vec<f64>)> {
        t.update_with(confluent_core::MeshFilter::Certified, p)?;
        t.forces_with(p)?;
        Ok((t.cells.fx.clone(), t.cells.fy.clone()))
    };
    let (fx, fy) = at(&mut t, confluent_core::Precision::F64)?;
    let (gx, gy) = at(&mut t, kernels)?;
    let (mut diff, mut norm) = (0.0, 0.0);
    for i in 0..fx.len() {
        diff += (gx[i] - fx[i]).powi(2) + (gy[i] - fy[i]).powi(2);
        norm += fx[i] * fx[i] + fy[i] * fy[i];
    }
    Ok(if norm > 0.0 {
        (diff / norm).sqrt()
    } else {
        0.0
    })
}

/// A run's D and q from its `summary.json`.
fn summary_of(run: &Path) -> Result<(f64, f64)> {
    let path = run.join("summary.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let get = |k: &str| {
        v[k].as_f64()
            .with_context(|| format!("{}: no `{k}`", path.display()))
    };
    Ok((get("D")?, get("q_mean")?))
}

/// Runs (or resumes) the study, measures, and writes `accuracy.csv`,
/// `accuracy.md` and the Pareto plots into `OUT/accuracy-vs-time/SCALE/`. At full
/// scale without `--yes` it only prints its cost; it has no cluster jobs, since
/// its benchmarks time the variants on the machine that runs it.
pub fn reproduce(opts: &ReproduceOptions, say: &dyn Fn(&str)) -> Result<Option<Reproduced>> {
    let p = Protocol::of(opts.scale);
    let sweeps = sweeps(&p)?;
    if opts.slurm {
        bail!(
            "accuracy-vs-time has no cluster jobs: its benchmarks time each variant on the machine that runs it (run it with --scale full --yes)"
        );
    }
    if opts.scale == Scale::Full && !opts.yes {
        let cost: u64 = sweeps.iter().map(|s| s.3.cost()).sum();
        let runs: usize = sweeps.iter().map(|s| s.3.runs.len()).sum();
        say(&format!(
            "accuracy-vs-time at full scale: {runs} runs, {:.2e} cell-steps, plus a benchmark per variant; pass --yes to run it here",
            cost as f64
        ));
        return Ok(None);
    }
    let folder = opts.out.join("accuracy-vs-time").join(opts.scale.name());
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    let mut notes = Vec::new();
    // All runs first, then all benchmarks: the timings come in one stretch, which
    // a user can keep the machine quiet for.
    let mut measured = Vec::new();
    for (name, case, dt, sw) in &sweeps {
        let dir = run_sweep(opts, STUDY, name, sw, say, &mut failed)?;
        // Group the runs by variant (every key but run.index).
        let mut groups: Vec<(Variant, Vec<(u64, PathBuf)>)> = Vec::new();
        for r in &sw.runs {
            let v = Variant::of(&r.scene);
            let run = (r.scene.run.index, dir.join(&r.folder));
            match groups.iter_mut().find(|g| g.0 == v) {
                Some(g) => g.1.push(run),
                None => groups.push((v, vec![run])),
            }
        }
        let from = Protocol::steps(p.production_time, *dt) / 4;
        for (variant, runs) in groups {
            let (integrator, filter, precision) = variant.names();
            let mut sets = p.sets(case, *dt);
            sets.extend([
                format!("run.integrator={integrator}"),
                format!("run.mesh_filter={filter}"),
                format!("run.precision={precision}"),
                format!("run.resort_every={}", variant.resort_every),
            ]);
            let scene = Scene::with_overrides("", &sets)?;
            let mut samples = Vec::new();
            for (index, run) in &runs {
                if !run.join("summary.json").exists() {
                    continue;
                }
                let (d, q) = summary_of(run)?;
                let (energy, drift) = energy_of(run, from as f64 * dt)?;
                samples.push(Sample {
                    index: *index,
                    d,
                    q,
                    energy,
                    drift,
                    force_error: force_error_of(run, &scene, variant.precision)?,
                });
            }
            if samples.len() < 2 {
                notes.push(format!(
                    "{} dt = {dt} {integrator} {filter} {precision} resort_every {}: {} of {} runs finished (see {}/failed.json in the failed runs); left out",
                    case.name,
                    variant.resort_every,
                    samples.len(),
                    runs.len(),
                    dir.display()
                ));
                continue;
            }
            let col = |f: fn(&Sample) -> f64| samples.iter().map(f).collect::<Vec<f64>>();
            measured.push((scene, case.name));
            rows.push(Row {
                case: case.name,
                variant,
                ns: (f64::NAN, f64::NAN, f64::NAN),
                d: Estimate::of(&col(|s| s.d)),
                q: Estimate::of(&col(|s| s.q)),
                energy: Estimate::of(&col(|s| s.energy)),
                drift: Estimate::of(&col(|s| s.drift)),
                force_error: Estimate::of(&col(|s| s.force_error)),
                samples,
            });
        }
    }
    for (row, (scene, case)) in rows.iter_mut().zip(&measured) {
        let (integrator, filter, precision) = row.variant.names();
        say(&format!(
            "accuracy-vs-time: timing {case} dt = {} {integrator} {filter} {precision} resort_every {}",
            row.variant.dt, row.variant.resort_every
        ));
        let opts = BenchOptions {
            steps: p.bench_steps,
            warmup: None,
            threads: 1,
        };
        let bench = bench::measure(scene, &opts)?;
        let step = bench
            .stage(Stage::Step)
            .context("the benchmark timed no step")?;
        row.ns = (step.median, step.low, step.high);
    }
    let csv = table_csv(&rows)?;
    write_atomic(&folder.join("accuracy.csv"), csv.as_bytes())?;
    let md = table_md(&rows, &p, opts.scale, &notes)?;
    write_atomic(&folder.join("accuracy.md"), md.as_bytes())?;
    let mut images = Vec::new();
    for (what, label) in [
        ("D", "D / D_ref - 1"),
        ("q", "q - q_ref"),
        ("energy", "e - e_ref (energy per cell)"),
    ] {
        let chart = pareto(&rows, what, label)?;
        images.extend(save(&chart, &folder.join(format!("pareto_{what}")))?);
    }
    write_atomic(
        &folder.join("caption.md"),
        caption(&p, opts.scale).as_bytes(),
    )?;
    Ok(Some(Reproduced {
        folder,
        images,
        failed,
        notes,
    }))
}

/// The reference row of `case`.
fn reference<'a>(rows: &'a [Row], case: &str) -> Result<&'a Row> {
    rows.iter()
        .find(|r| r.case == case && r.variant.is_reference())
        .with_context(|| format!("no reference run of {case}"))
}

/// Each row against its scene's reference, paired by run ([`paired`]).
fn errors(rows: &[Row], r: &Row) -> Result<[Estimate; 3]> {
    let reference = reference(rows, r.case)?;
    paired(&r.samples, &reference.samples).with_context(|| {
        format!(
            "{}: fewer than two runs pair with the reference's (or its D is not positive)",
            r.case
        )
    })
}

fn table_csv(rows: &[Row]) -> Result<String> {
    let mut s = String::from(
        "scene,dt,integrator,mesh_filter,precision,resort_every,ns_per_cell_step,ns_low,ns_high,ns_per_cell_per_time,D,D_se,D_rel_error,D_rel_error_se,q,q_se,q_error,q_error_se,energy,energy_se,energy_error,energy_error_se,energy_drift,energy_drift_se,force_rel_error,force_rel_error_se,samples\n",
    );
    for r in rows {
        let [d, q, e] = errors(rows, r)?;
        let v = &r.variant;
        let nums = [
            r.ns.0,
            r.ns.1,
            r.ns.2,
            r.cost(),
            r.d.mean,
            r.d.se,
            d.mean,
            d.se,
            r.q.mean,
            r.q.se,
            q.mean,
            q.se,
            r.energy.mean,
            r.energy.se,
            e.mean,
            e.se,
            r.drift.mean,
            r.drift.se,
            r.force_error.mean,
            r.force_error.se,
        ];
        let nums: Vec<String> = nums.iter().map(|x| fmt_f64(*x)).collect();
        let (integrator, filter, precision) = v.names();
        writeln!(
            s,
            "{},{},{integrator},{filter},{precision},{},{},{}",
            r.case,
            v.dt,
            v.resort_every,
            nums.join(","),
            r.samples.len()
        )?;
    }
    Ok(s)
}

/// `mean ± se`, with the mean's precision set by the error.
fn pm(e: Estimate, scale: f64) -> String {
    format!("{:+.2} ± {:.2}", e.mean * scale, e.se * scale)
}

fn table_md(rows: &[Row], p: &Protocol, scale: Scale, notes: &[String]) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "Scale {}: N = {}, relaxation {} and production {} time units (the same for every dt), {} samples per variant, the same seeds; the reference is Euler at dt = {} with the certified filter. Errors are against it, paired by run (a variant's run k and the reference's share the initial state, the substrate and the noise stream), ± one standard error of the mean of the pairs' differences: a difference within two of them is noise.\n",
        scale.name(),
        p.cells,
        p.relax_time,
        p.production_time,
        p.samples,
        TIME_STEPS[0]
    )?;
    writeln!(
        s,
        "| scene | dt | integrator | mesh filter | precision | renumbered every | ns / cell-step | ns / cell / time unit | D (1e-4) | D / D_ref - 1 (%) | q - q_ref (1e-3) | e - e_ref (1e-5) | energy drift (1e-7 / time unit) | force error (rms, relative) |"
    )?;
    writeln!(
        s,
        "| --- | --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    )?;
    for r in rows {
        let [d, q, e] = errors(rows, r)?;
        let v = &r.variant;
        let (integrator, filter, precision) = v.names();
        let flag = |x: Estimate| if x.consistent_with_zero() { "" } else { " *" };
        let force = if r.force_error.mean == 0.0 {
            "0".to_string()
        } else {
            format!("{:.1e} ± {:.1e}", r.force_error.mean, r.force_error.se)
        };
        writeln!(
            s,
            "| {} | {} | {integrator} | {filter} | {precision} | {} | {:.0} ({:.0}-{:.0}) | {:.0} | {:.3} ± {:.3} | {}{} | {}{} | {}{} | {} | {force} |",
            r.case,
            v.dt,
            if v.resort_every == 0 {
                "never".to_string()
            } else {
                v.resort_every.to_string()
            },
            r.ns.0,
            r.ns.1,
            r.ns.2,
            r.cost(),
            r.d.mean * 1e4,
            r.d.se * 1e4,
            pm(d, 100.0),
            flag(d),
            pm(q, 1e3),
            flag(q),
            pm(e, 1e5),
            flag(e),
            pm(r.drift, 1e7),
        )?;
    }
    writeln!(
        s,
        "\n`*`: more than two standard errors from the reference.\n"
    )?;
    // The mesh filters: the same bits, at a price; and what f32 kernels change.
    for case in CASES.iter().map(|c| c.name) {
        for integrator in [Integrator::Euler, Integrator::Heun] {
            let pick = |filter, precision| {
                let v = Variant {
                    filter,
                    precision,
                    ..Variant::plain(FILTER_DT, integrator)
                };
                rows.iter().find(|r| r.case == case && r.variant == v)
            };
            let name = Variant::plain(FILTER_DT, integrator).names().0;
            for precision in [Precision::F64, Precision::F32] {
                let (c, x) = (
                    pick(MeshFilter::Certified, precision),
                    pick(MeshFilter::Exact, precision),
                );
                if let (Some(c), Some(x)) = (c, x) {
                    writeln!(
                        s,
                        "- {case}, {name}, {}, dt = {FILTER_DT}: the exact filter's runs are {} the certified ones' (D, q and energy of every sample), at {:.2} times the time per step.",
                        c.variant.names().2,
                        if c.samples == x.samples {
                            "bit for bit"
                        } else {
                            "NOT bit for bit"
                        },
                        x.ns.0 / c.ns.0
                    )?;
                }
            }
            let (f64_row, f32_row) = (
                pick(MeshFilter::Certified, Precision::F64),
                pick(MeshFilter::Certified, Precision::F32),
            );
            if let (Some(a), Some(b)) = (f64_row, f32_row) {
                writeln!(
                    s,
                    "- {case}, {name}, dt = {FILTER_DT}: the f32 kernels take {:.2} times the f64 kernels' time per step, with forces off by {:.1e} (rms, relative) on their own final states.",
                    b.ns.0 / a.ns.0,
                    b.force_error.mean
                )?;
            }
            let renumbered = Variant {
                resort_every: RESORT_EVERY,
                ..Variant::plain(FILTER_DT, integrator)
            };
            let renumbered = rows
                .iter()
                .find(|r| r.case == case && r.variant == renumbered);
            if let (Some(a), Some(b)) = (f64_row, renumbered) {
                let [d, q, e] = errors(rows, b)?;
                let [d0, q0, e0] = errors(rows, a)?;
                writeln!(
                    s,
                    "- {case}, {name}, dt = {FILTER_DT}: renumbered every {RESORT_EVERY} steps, a step takes {:.2} times the time of one never renumbered at this N (locality only pays at large N: docs/benchmarks.md); D {}% (never: {}%), q {} (never: {}) x 1e-3, energy {} (never: {}) x 1e-5 from the reference. After the first renumbering the noise reaches the cells in another order: another trajectory of the same dynamics.",
                    b.ns.0 / a.ns.0,
                    pm(d, 100.0),
                    pm(d0, 100.0),
                    pm(q, 1e3),
                    pm(q0, 1e3),
                    pm(e, 1e5),
                    pm(e0, 1e5),
                )?;
            }
        }
    }
    writeln!(s, "\n{}", recommendations(rows)?)?;
    for n in notes {
        writeln!(s, "\nLeft out: {n}")?;
    }
    Ok(s)
}

/// The cheapest variant (per unit of simulated time, summed over the scenes) whose
/// every scene meets a bound at two standard errors, for each use.
fn recommendations(rows: &[Row]) -> Result<String> {
    // The reference meets every bound trivially: it is what the others are
    // measured against.
    let mut variants: Vec<Variant> = Vec::new();
    for r in rows {
        let v = r.variant;
        // f32 and the renumbering are left out: their costs are the plain step's
        // within the timings' noise at this N (docs/benchmarks.md), which would pick
        // them by chance; the table reports them.
        let plain = v.filter == MeshFilter::Certified
            && v.precision == Precision::F64
            && v.resort_every == 0;
        if plain && !v.is_reference() && !variants.contains(&v) {
            variants.push(v);
        }
    }
    let pick = |ok: &dyn Fn([Estimate; 3]) -> bool| -> Result<Option<Variant>> {
        let mut best: Option<(Variant, f64)> = None;
        for v in &variants {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.variant == *v).collect();
            let mut all = mine.len() == CASES.len();
            for r in &mine {
                all &= ok(errors(rows, r)?);
            }
            let cost: f64 = mine.iter().map(|r| r.cost()).sum();
            if all && best.is_none_or(|b| cost < b.1) {
                best = Some((*v, cost));
            }
        }
        Ok(best.map(|b| b.0))
    };
    let show = |b: Option<Variant>| match b {
        Some(v) => format!("dt = {}, {}", v.dt, v.names().0),
        None => "none of the variants at this scale's noise".to_string(),
    };
    let quick = pick(&|[d, q, _]| d.within(0.2) && q.within(0.01))?;
    let study = pick(&|[d, q, _]| d.within(0.1) && q.within(0.002))?;
    let energy = pick(&|[_, q, e]| q.within(0.001) && e.within(5e-4))?;
    // Heun at the reference's step: how far the reference is from converged, as
    // far as this protocol can tell.
    let mut heun = Vec::new();
    for case in CASES.iter().map(|c| c.name) {
        let v = Variant::plain(TIME_STEPS[0], Integrator::Heun);
        if let Some(r) = rows.iter().find(|r| r.case == case && r.variant == v) {
            let [d, q, e] = errors(rows, r)?;
            heun.push(format!(
                "{case}: D {}%, q {} x 1e-3, energy {} x 1e-5",
                pm(d, 100.0),
                pm(q, 1e3),
                pm(e, 1e5)
            ));
        }
    }
    Ok(format!(
        "Recommendations (the cheapest per unit of simulated time over both scenes, bounds at two standard errors):\n\
         - a quick exploration (D within 20%, q within 0.01 of the reference): {};\n\
         - the study's protocol (D within 10%, q within 0.002): {};\n\
         - energy and tension (q within 0.001, the energy per cell within 5e-4): {};\n\
         - a reference run: dt = {}, Euler (the reference); Heun at the same dt differs from it by {} (a difference beyond two standard errors is the reference's own first-order error, which Heun's second order removes).",
        show(quick),
        show(study),
        show(energy),
        TIME_STEPS[0],
        if heun.is_empty() {
            "(not measured)".to_string()
        } else {
            heun.join("; ")
        }
    ))
}

/// Error against cost: one series per scene and integrator, in dt order.
fn pareto(rows: &[Row], what: &str, label: &str) -> Result<Chart> {
    let mut chart = Chart::new(
        &format!("{what}: error against cost (certified filter)"),
        Axis::log("cost (ns per cell per unit of simulated time)"),
        Axis::linear(label),
    )
    .legend(Some(Corner::UpperRight));
    let point = |r: &Row| -> Result<Point> {
        let [d, q, e] = errors(rows, r)?;
        let y = match what {
            "D" => d,
            "q" => q,
            _ => e,
        };
        Ok(Point::new(r.cost(), y.mean).y_err(y.se))
    };
    let certified = |r: &&Row| r.variant.filter == MeshFilter::Certified;
    let renumbered = |r: &&Row| r.variant.resort_every > 0;
    for (k, case) in CASES.iter().map(|c| c.name).enumerate() {
        for (j, integ) in [Integrator::Euler, Integrator::Heun]
            .into_iter()
            .enumerate()
        {
            let name = Variant::plain(0.0, integ).names().0;
            let points = rows
                .iter()
                .filter(certified)
                .filter(|r| r.case == case && r.variant.precision == Precision::F64)
                .filter(|r| r.variant.resort_every == 0)
                .filter(|r| r.variant.integrator == integ)
                .map(point)
                .collect::<Result<Vec<Point>>>()?;
            if !points.is_empty() {
                let label = format!("{case}, {name}");
                chart = chart.series(Series::line_markers(&label, points).color(2 * k + j));
            }
        }
    }
    // The f32 kernels, at one dt: a series per integrator, a point per scene
    // beside f64's lines.
    for (j, integ) in [Integrator::Euler, Integrator::Heun]
        .into_iter()
        .enumerate()
    {
        let points = rows
            .iter()
            .filter(certified)
            .filter(|r| r.variant.precision == Precision::F32 && r.variant.integrator == integ)
            .map(point)
            .collect::<Result<Vec<Point>>>()?;
        if !points.is_empty() {
            let name = Variant::plain(0.0, integ).names().0;
            let label = format!("f32, {name} (dt = {FILTER_DT}, H and S)");
            chart = chart.series(Series::markers(&label, points).color(4 + j));
        }
    }
    // The renumbered runs: one series (scenes and integrators), beside the
    // never renumbered ones at the same dt.
    let points = rows
        .iter()
        .filter(renumbered)
        .map(point)
        .collect::<Result<Vec<Point>>>()?;
    if !points.is_empty() {
        let label = format!(
            "renumbered every {RESORT_EVERY} (dt = {FILTER_DT}, H and S, both integrators)"
        );
        chart = chart.series(Series::markers(&label, points).color(6));
    }
    Ok(chart)
}

fn caption(p: &Protocol, scale: Scale) -> String {
    let mut s = format!(
        "# accuracy-vs-time: what accuracy costs in time\n\nScale: {}. N = {}, {} samples a variant, relaxation {} and production {} time units for every dt; D fitted from production time {}.\n\nScenes:\n",
        scale.name(),
        p.cells,
        p.samples,
        p.relax_time,
        p.production_time,
        p.production_time / 4.0
    );
    for c in &CASES {
        let _ = writeln!(s, "- {}: {} (`{}`)", c.name, c.what, c.sets.join("`, `"));
    }
    let _ = writeln!(
        s,
        "\nVariants: dt in {:?} with Euler and Heun; at dt = {FILTER_DT} also the exact mesh filter and the f32 kernels (each with either filter), and the cells renumbered along the Hilbert curve every {RESORT_EVERY} steps. Force errors: the f32 kernels against the f64 kernels at each run's final state. Times: `confluent bench`'s whole-step median over {} blocks at N = {} (a benchmark on this machine, one thread). accuracy.csv and accuracy.md hold the numbers; pareto_D, pareto_q and pareto_energy plot error against cost.",
        TIME_STEPS,
        bench::BLOCKS,
        p.cells
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every scale's sweeps expand, with time steps that divide the protocol's times.
    #[test]
    fn the_study_expands_at_every_scale() {
        for scale in [Scale::Smoke, Scale::Quick, Scale::Full] {
            let p = Protocol::of(scale);
            let sw = sweeps(&p).unwrap();
            assert_eq!(sw.len(), 2 * (TIME_STEPS.len() + 1));
            for (_, _, dt, s) in &sw {
                for t in [p.relax_time, p.production_time, p.sample_time] {
                    let steps = Protocol::steps(t, *dt);
                    assert!((steps as f64 * dt - t).abs() < 1e-9, "{t} / {dt}");
                }
                // Integrators, times filters and precisions at FILTER_DT (and
                // the renumbered integrators in a sweep of their own).
                let resort = s.runs.iter().any(|r| r.scene.run.resort_every > 0);
                let per = if *dt == FILTER_DT && !resort { 8 } else { 2 };
                assert_eq!(s.runs.len() as u64, per * p.samples);
            }
        }
    }

    /// Paired errors: a shared offset between samples cancels, only the pairs'
    /// differences scatter; unpaired or non-positive references give nothing.
    #[test]
    fn errors_pair_runs_by_index() {
        let run = |index, d, q| Sample {
            index,
            d,
            q,
            energy: q,
            drift: 0.0,
            force_error: 0.0,
        };
        // Samples scatter by +-50% about 1; the variant is 10% above, +-1%.
        let reference = [run(0, 0.5, 3.8), run(1, 1.5, 3.9), run(2, 1.0, 3.85)];
        let variant = [run(2, 1.11, 3.86), run(0, 0.545, 3.81), run(1, 1.665, 3.91)];
        let [d, q, e] = paired(&variant, &reference).unwrap();
        assert!((d.mean - 0.1).abs() < 0.005 && d.se < 0.01, "{d:?}");
        assert!((q.mean - 0.01).abs() < 1e-12 && q.se < 1e-12, "{q:?}");
        assert_eq!(q, e);
        assert!(!d.consistent_with_zero() && d.within(0.15) && !d.within(0.1));
        assert!(paired(&variant[..1], &reference).is_none());
        let zero = [run(0, 0.0, 3.8), run(1, 1.0, 3.8)];
        assert!(paired(&variant, &zero).is_none());
        let noise = Estimate {
            mean: 0.19,
            se: 0.1,
        };
        assert!(noise.consistent_with_zero() && !noise.within(0.3));
    }
}
