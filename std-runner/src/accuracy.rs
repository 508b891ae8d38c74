//! The accuracy-versus-time study (`confluent reproduce accuracy-vs-time`): what
//! each knob that trades accuracy for time costs, and what it changes, on one
//! protocol.
//!
//! The knobs: the time step `run.dt`, the integrator `run.integrator` (Euler or
//! Heun) and the mesh filter `run.mesh_filter` (certified or exact). Each variant
//! runs the same two scenes near their transitions (H at p0 = 3.82, S at the
//! default substrate) for the same physical time, with the same seeds, and is
//! compared with the reference, Euler at dt = 0.0025: D, q and the steady-state
//! energy, each with its standard error over samples, so that a difference below
//! the noise reads as such; the energy's drift over production; and the cost of a
//! step from [`crate::bench::measure`] (a benchmark, not a timed run), per
//! cell-step and per cell and unit of simulated time (what a study pays).

use crate::analyze::stats::{least_squares, mean_se};
use crate::bench::{self, BenchOptions, Stage};
use crate::config::Scene;
use crate::io::fmt_f64;
use crate::output::write_atomic;
use crate::plot::{Axis, Chart, Corner, Point, Series, save};
use crate::reproduce::{ReproduceOptions, Reproduced, Scale};
use crate::sweep::{self, Sweep, SweepOptions};
use anyhow::{Context, Result, bail};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The study's name on `confluent reproduce`'s list.
pub const STUDY: &str = "accuracy-vs-time";

/// The time steps compared; the first is the reference's.
pub const TIME_STEPS: [f64; 5] = [0.0025, 0.005, 0.01, 0.02, 0.04];

/// The time step at which the mesh filters are compared (both integrators).
const FILTER_DT: f64 = 0.01;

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
#[derive(Clone, Debug, PartialEq)]
struct Variant {
    dt: f64,
    integrator: String,
    filter: String,
}

impl Variant {
    fn sets(&self) -> [String; 2] {
        [
            format!("run.integrator={}", self.integrator),
            format!("run.mesh_filter={}", self.filter),
        ]
    }

    fn is_reference(&self) -> bool {
        self.dt == TIME_STEPS[0] && self.integrator == "euler" && self.filter == "certified"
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

    /// `self - other`, errors combined as independent.
    fn minus(self, other: Self) -> Self {
        Self {
            mean: self.mean - other.mean,
            se: self.se.hypot(other.se),
        }
    }

    /// `self / other - 1`, to first order.
    fn relative_to(self, other: Self) -> Self {
        let r = self.mean / other.mean;
        Self {
            mean: r - 1.0,
            se: r * (self.se / self.mean).hypot(other.se / other.mean),
        }
    }

    /// Within two standard errors of zero.
    fn consistent_with_zero(self) -> bool {
        self.mean.abs() <= 2.0 * self.se
    }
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
    /// The runs' D, q and energy, to check that the filters give the same bits.
    values: Vec<[f64; 3]>,
}

impl Row {
    /// ns per cell and unit of simulated time.
    fn cost(&self) -> f64 {
        self.ns.0 / self.variant.dt
    }
}

/// The sweeps of the study: per scene and time step, the integrators (and at
/// [`FILTER_DT`] the filters) times the samples.
fn sweeps(p: &Protocol) -> Result<Vec<(String, &'static Case, f64, Sweep)>> {
    let mut out = Vec::new();
    for case in &CASES {
        for dt in TIME_STEPS {
            let filters = if dt == FILTER_DT {
                "\"run.mesh_filter\" = [\"certified\", \"exact\"]\n"
            } else {
                ""
            };
            let text = format!(
                "[sweep]\nsamples = {}\n\"run.integrator\" = [\"euler\", \"heun\"]\n{filters}",
                p.samples
            );
            let sets = p.sets(case, dt);
            let sw = Sweep::parse(&text, &sets, true)
                .with_context(|| format!("the study's sweep of {} at dt = {dt}", case.name))?;
            out.push((format!("accuracy_{}_dt{dt}", case.name), case, dt, sw));
        }
    }
    Ok(out)
}

/// The mean energy per cell over production samples at `t >= from`, and its slope
/// in `t` there (per unit time), from a run's `msd.csv`.
fn energy_of(run: &Path, from: f64) -> Result<(f64, f64)> {
    let path = run.join("msd.csv");
    let mut r =
        csv::Reader::from_path(&path).with_context(|| format!("reading {}", path.display()))?;
    let (mut t, mut e) = (Vec::new(), Vec::new());
    for rec in r.records() {
        let rec = rec.with_context(|| format!("reading {}", path.display()))?;
        let time: f64 = rec.get(0).unwrap_or("").parse().unwrap_or(f64::NAN);
        let energy: f64 = rec.get(3).unwrap_or("").parse().unwrap_or(f64::NAN);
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
    // All runs first, then all benchmarks: the timings come in one stretch, which
    // a user can keep the machine quiet for.
    let mut measured = Vec::new();
    for (name, case, dt, sw) in &sweeps {
        let dir = opts.out.join("sweeps").join(opts.scale.name()).join(name);
        say(&format!(
            "accuracy-vs-time: sweep {name} ({} runs) -> {}",
            sw.runs.len(),
            dir.display()
        ));
        let report = sweep::execute(
            sw,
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
        // Group the runs by variant (every key but run.index).
        let mut groups: Vec<(Variant, Vec<PathBuf>)> = Vec::new();
        for r in &sw.runs {
            let v = Variant {
                dt: *dt,
                integrator: format!("{:?}", r.scene.run.integrator).to_lowercase(),
                filter: format!("{:?}", r.scene.run.mesh_filter).to_lowercase(),
            };
            match groups.iter_mut().find(|g| g.0 == v) {
                Some(g) => g.1.push(dir.join(&r.folder)),
                None => groups.push((v, vec![dir.join(&r.folder)])),
            }
        }
        for (variant, runs) in groups {
            let from = p.production_time / 4.0;
            let mut values = Vec::new();
            let (mut e, mut slope) = (Vec::new(), Vec::new());
            for run in &runs {
                if !run.join("summary.json").exists() {
                    continue;
                }
                let (d, q) = summary_of(run)?;
                let (energy, drift) = energy_of(run, from)?;
                values.push([d, q, energy]);
                e.push(energy);
                slope.push(drift);
            }
            if values.len() < 2 {
                bail!(
                    "{name}: {} of {} runs of {variant:?} finished; the study needs two or more",
                    values.len(),
                    runs.len()
                );
            }
            let col = |k: usize| values.iter().map(|v| v[k]).collect::<Vec<f64>>();
            let mut sets = p.sets(case, *dt);
            sets.extend(variant.sets());
            measured.push((Scene::with_overrides("", &sets)?, case.name));
            rows.push(Row {
                case: case.name,
                variant,
                ns: (f64::NAN, f64::NAN, f64::NAN),
                d: Estimate::of(&col(0)),
                q: Estimate::of(&col(1)),
                energy: Estimate::of(&e),
                drift: Estimate::of(&slope),
                values,
            });
        }
    }
    for (row, (scene, case)) in rows.iter_mut().zip(&measured) {
        let v = &row.variant;
        say(&format!(
            "accuracy-vs-time: timing {case} dt = {} {} {}",
            v.dt, v.integrator, v.filter
        ));
        let opts = BenchOptions {
            steps: p.bench_steps,
            warmup: None,
        };
        let bench = bench::measure(scene, &opts)?;
        let step = bench
            .stage(Stage::Step)
            .context("the benchmark timed no step")?;
        row.ns = (step.median, step.low, step.high);
    }
    let csv = table_csv(&rows)?;
    write_atomic(&folder.join("accuracy.csv"), csv.as_bytes())?;
    let md = table_md(&rows, &p, opts.scale)?;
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
        notes: Vec::new(),
    }))
}

/// The reference row of `case`.
fn reference<'a>(rows: &'a [Row], case: &str) -> Result<&'a Row> {
    rows.iter()
        .find(|r| r.case == case && r.variant.is_reference())
        .with_context(|| format!("no reference run of {case}"))
}

/// Each row against its scene's reference: D relative, q and energy absolute.
fn errors(rows: &[Row], r: &Row) -> Result<[Estimate; 3]> {
    let reference = reference(rows, r.case)?;
    Ok([
        r.d.relative_to(reference.d),
        r.q.minus(reference.q),
        r.energy.minus(reference.energy),
    ])
}

fn table_csv(rows: &[Row]) -> Result<String> {
    let mut s = String::from(
        "scene,dt,integrator,mesh_filter,ns_per_cell_step,ns_low,ns_high,ns_per_cell_per_time,D,D_se,D_rel_error,D_rel_error_se,q,q_se,q_error,q_error_se,energy,energy_se,energy_error,energy_error_se,energy_drift,energy_drift_se,samples\n",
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
        ];
        let nums: Vec<String> = nums.iter().map(|x| fmt_f64(*x)).collect();
        writeln!(
            s,
            "{},{},{},{},{},{}",
            r.case,
            v.dt,
            v.integrator,
            v.filter,
            nums.join(","),
            r.values.len()
        )?;
    }
    Ok(s)
}

/// `mean ± se`, with the mean's precision set by the error.
fn pm(e: Estimate, scale: f64) -> String {
    format!("{:+.2} ± {:.2}", e.mean * scale, e.se * scale)
}

fn table_md(rows: &[Row], p: &Protocol, scale: Scale) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "Scale {}: N = {}, relaxation {} and production {} time units (the same for every dt), {} samples per variant, the same seeds; the reference is Euler at dt = {} with the certified filter. Errors are against it, ± one standard error over samples (both sides' combined): a difference within two of them is noise.\n",
        scale.name(),
        p.cells,
        p.relax_time,
        p.production_time,
        p.samples,
        TIME_STEPS[0]
    )?;
    writeln!(
        s,
        "| scene | dt | integrator | mesh filter | ns / cell-step | ns / cell / time unit | D (1e-4) | D / D_ref - 1 (%) | q - q_ref (1e-3) | e - e_ref (1e-5) | energy drift (1e-7 / time unit) |"
    )?;
    writeln!(
        s,
        "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    )?;
    for r in rows {
        let [d, q, e] = errors(rows, r)?;
        let v = &r.variant;
        let flag = |x: Estimate| if x.consistent_with_zero() { "" } else { " *" };
        writeln!(
            s,
            "| {} | {} | {} | {} | {:.0} ({:.0}-{:.0}) | {:.0} | {:.3} ± {:.3} | {}{} | {}{} | {}{} | {} |",
            r.case,
            v.dt,
            v.integrator,
            v.filter,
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
    // The mesh filters: the same bits, at a price.
    for case in CASES.iter().map(|c| c.name) {
        for integ in ["euler", "heun"] {
            let pick = |f: &str| {
                rows.iter().find(|r| {
                    r.case == case
                        && r.variant.dt == FILTER_DT
                        && r.variant.integrator == integ
                        && r.variant.filter == f
                })
            };
            if let (Some(c), Some(x)) = (pick("certified"), pick("exact")) {
                writeln!(
                    s,
                    "- {case}, {integ}, dt = {FILTER_DT}: the exact filter's runs are {} the certified ones' (D, q and energy of every sample), at {:.2} times the time per step.",
                    if c.values == x.values {
                        "bit for bit"
                    } else {
                        "NOT bit for bit"
                    },
                    x.ns.0 / c.ns.0
                )?;
            }
        }
    }
    writeln!(s, "\n{}", recommendations(rows)?)?;
    Ok(s)
}

/// The cheapest variant (per unit of simulated time, summed over the scenes) whose
/// every scene meets `ok`, for each use.
fn recommendations(rows: &[Row]) -> Result<String> {
    let mut variants: Vec<&Variant> = Vec::new();
    for r in rows {
        if r.variant.filter == "certified" && !variants.contains(&&r.variant) {
            variants.push(&r.variant);
        }
    }
    let pick = |ok: &dyn Fn(&Row, [Estimate; 3]) -> bool| -> Result<Option<(&Variant, f64)>> {
        let mut best: Option<(&Variant, f64)> = None;
        for v in &variants {
            let mine: Vec<&Row> = rows.iter().filter(|r| &r.variant == *v).collect();
            let mut all = !mine.is_empty();
            for r in &mine {
                all &= ok(r, errors(rows, r)?);
            }
            let cost: f64 = mine.iter().map(|r| r.cost()).sum();
            if all && best.is_none_or(|b| cost < b.1) {
                best = Some((v, cost));
            }
        }
        Ok(best)
    };
    let show = |b: Option<(&Variant, f64)>| match b {
        Some((v, _)) => format!("dt = {}, {}", v.dt, v.integrator),
        None => "none of the variants".to_string(),
    };
    let quick = pick(&|_, [d, q, _]| d.mean.abs() < 0.2 && q.mean.abs() < 0.01)?;
    let study = pick(&|_, [d, q, e]| {
        d.consistent_with_zero() && q.consistent_with_zero() && e.consistent_with_zero()
    })?;
    Ok(format!(
        "Recommendations (the cheapest per unit of simulated time over both scenes):\n\
         - a quick exploration (D within 20%, q within 0.01 of the reference): {};\n\
         - the study's protocol (D, q and energy within two standard errors of the reference): {};\n\
         - a reference run: dt = {} (the reference itself; where the study's variants are all within the noise, a smaller step buys nothing measurable at this protocol's length).",
        show(quick),
        show(study),
        TIME_STEPS[0]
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
    let mut color = 0;
    for case in CASES.iter().map(|c| c.name) {
        for integ in ["euler", "heun"] {
            let mut points = Vec::new();
            for r in rows.iter().filter(|r| {
                r.case == case && r.variant.integrator == integ && r.variant.filter == "certified"
            }) {
                let [d, q, e] = errors(rows, r)?;
                let y = match what {
                    "D" => d,
                    "q" => q,
                    _ => e,
                };
                points.push(Point::new(r.cost(), y.mean).y_err(y.se));
            }
            if !points.is_empty() {
                chart = chart
                    .series(Series::line_markers(&format!("{case}, {integ}"), points).color(color));
            }
            color += 1;
        }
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
        "\nVariants: dt in {:?} with Euler and Heun; at dt = {FILTER_DT} also the exact mesh filter. Times: `confluent bench`'s whole-step median over {} blocks at N = {} (a benchmark on this machine, one thread). accuracy.csv and accuracy.md hold the numbers; pareto_D, pareto_q and pareto_energy plot error against cost.",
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
            assert_eq!(sw.len(), 2 * TIME_STEPS.len());
            for (_, _, dt, s) in &sw {
                for t in [p.relax_time, p.production_time, p.sample_time] {
                    let steps = Protocol::steps(t, *dt);
                    assert!((steps as f64 * dt - t).abs() < 1e-9, "{t} / {dt}");
                }
                let per = if *dt == FILTER_DT { 4 } else { 2 };
                assert_eq!(s.runs.len() as u64, per * p.samples);
            }
        }
    }

    #[test]
    fn estimates_combine_errors() {
        let a = Estimate { mean: 2.0, se: 0.1 };
        let b = Estimate { mean: 1.0, se: 0.1 };
        let d = a.minus(b);
        assert!((d.mean - 1.0).abs() < 1e-15 && (d.se - 0.1 * 2f64.sqrt()).abs() < 1e-15);
        let r = a.relative_to(b);
        assert!((r.mean - 1.0).abs() < 1e-15);
        assert!((r.se - 2.0 * (0.05f64).hypot(0.1)).abs() < 1e-12);
        assert!(
            Estimate {
                mean: 0.19,
                se: 0.1
            }
            .consistent_with_zero()
        );
        assert!(
            !Estimate {
                mean: 0.21,
                se: 0.1
            }
            .consistent_with_zero()
        );
    }
}
