//! `confluent bench`: what one step costs on this machine, whole and stage by stage.
//!
//! A step's cost depends on N (the caches), on the scene (a substrate lookup, the
//! flips that disorder brings) and on how far the tissue is from its random start,
//! whose relaxation rebuilds the mesh again and again. So each N is measured in
//! steady state: the scene's relaxation and a warm-up of production steps run first,
//! untimed; then whole steps alternate with steps timed stage by stage on one
//! trajectory, so that both see the same states and the stages can be checked
//! against the whole. Both go through the scene's own production [`Stepper`]
//! (`Simulation::with_stepper`): what is timed is the code a run executes.
//!
//! Wall time on a shared machine wanders, so the timed steps are split into
//! [`BLOCKS`] blocks and each stage reports the median block with the range.

use crate::config::{DisorderKind, Integrator, Scene};
use crate::io::fmt_f64;
use crate::run::Build;
use crate::simulation::{Simulation, StepperTask};
use anyhow::{Result, bail};
use confluent_core::dynamics::{Activity, ShapeIndex};
use confluent_core::step::{StepError, StepReport, Stepper};
use std::fmt::Write;
use std::time::{Duration, Instant};

/// Blocks the timed steps are split into: the median of five ignores up to two
/// blocks a busy machine slowed down, and the range shows that it did.
pub const BLOCKS: usize = 5;

/// Cell-steps timed per N by default: one to two seconds on a current core.
const DEFAULT_CELL_STEPS: u64 = 20_000_000;

/// The parts of a step, in the order a step runs them, and the step itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The whole `Stepper::step`, as a run takes it.
    Step,
    /// The shape-index source refreshing `p0` (substrate scenes only: otherwise it
    /// compiles to nothing).
    Shape,
    /// The filtered mesh update with the geometry (`update_mesh`), rebuilds included.
    Mesh,
    /// The SPV forces (`forces::forces`).
    Forces,
    /// The integrator: propulsion, rotational noise, the move (`Stepper::advance`).
    Move,
}

impl Stage {
    /// Every stage, in table order.
    pub const ALL: [Stage; 5] = [
        Stage::Step,
        Stage::Shape,
        Stage::Mesh,
        Stage::Forces,
        Stage::Move,
    ];

    /// The stage's name in the table and the CSV.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Step => "step",
            Stage::Shape => "shape",
            Stage::Mesh => "mesh",
            Stage::Forces => "forces",
            Stage::Move => "move",
        }
    }

    /// The stages a step of `scene` has: a stage the scene compiles away is not
    /// reported, rather than reported as a misleading zero. A Heun step evaluates
    /// twice around a predictor and a corrector, so it is timed whole only.
    pub fn of(scene: &Scene) -> Vec<Stage> {
        let shape = scene.disorder.kind == DisorderKind::Substrate;
        let mechanics = scene.has_mechanics();
        let heun = scene.run.integrator == Integrator::Heun;
        Stage::ALL
            .into_iter()
            .filter(|s| match s {
                _ if heun => *s == Stage::Step,
                Stage::Shape => shape,
                Stage::Mesh | Stage::Forces => mechanics,
                Stage::Step | Stage::Move => true,
            })
            .collect()
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// How long to measure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BenchOptions {
    /// Timed steps, at least 1, rounded up to a multiple of `2 BLOCKS` (each block
    /// alternates whole steps and steps by stage); `None`: [`default_steps`].
    pub steps: Option<u64>,
    /// Untimed production steps between the relaxation and the timed steps; `None`:
    /// a tenth of the timed steps, at least 10.
    pub warmup: Option<u64>,
    /// Threads each step is split over (1: serial; the same trajectory either way).
    pub threads: usize,
}

impl BenchOptions {
    /// Refuses what cannot be measured, before any tissue is built.
    pub fn check(&self) -> Result<()> {
        if !(1..=64).contains(&self.threads) {
            bail!("{} threads: give 1 to 64", self.threads);
        }
        if self.steps == Some(0) {
            bail!(
                "0 timed steps: give at least 1 (rounded up to a multiple of {}: {BLOCKS} blocks, each alternating whole steps and steps timed by stage)",
                2 * BLOCKS
            );
        }
        Ok(())
    }

    /// The timed steps for `cells` cells: the requested (or default) count rounded up
    /// to whole blocks of pairs.
    pub fn timed_steps(&self, cells: usize) -> u64 {
        let per = 2 * BLOCKS as u64;
        self.steps
            .unwrap_or_else(|| default_steps(cells))
            .max(1)
            .div_ceil(per)
            * per
    }

    /// The warm-up for `cells` cells.
    pub fn warmup_steps(&self, cells: usize) -> u64 {
        self.warmup
            .unwrap_or_else(|| (self.timed_steps(cells) / 10).max(10))
    }
}

/// Default timed steps for `cells` cells: about 2e7 cell-steps, and never fewer than
/// 20 steps, so a large tissue still gets several steps per block.
pub fn default_steps(cells: usize) -> u64 {
    (DEFAULT_CELL_STEPS / cells.max(1) as u64).max(20)
}

/// One stage's cost: nanoseconds per cell-step over the blocks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageTime {
    /// The stage.
    pub stage: Stage,
    /// The median block.
    pub median: f64,
    /// The fastest block.
    pub low: f64,
    /// The slowest block.
    pub high: f64,
}

/// What one N costs.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchRow {
    /// N.
    pub cells: usize,
    /// Threads each step was split over.
    pub threads: usize,
    /// Steps timed: half of them whole, half stage by stage.
    pub steps: u64,
    /// Relaxation steps before the warm-up (the scene's `run.relax_steps`).
    pub relax_steps: u64,
    /// Production steps between the relaxation and the timed steps.
    pub warmup_steps: u64,
    /// The stages the scene has ([`Stage::of`]), `step` first.
    pub stages: Vec<StageTime>,
    /// Edge flips per timed step: the mesh stage's work grows with them.
    pub flips_per_step: f64,
    /// Full mesh rebuilds during the timed steps: one costs about as much as a dozen
    /// steps, so a few of them dominate the mesh stage.
    pub rebuilds: u64,
    /// Patches of inverted triangles mended locally during the timed steps.
    pub recoveries: u64,
    /// Split passes that ran serially instead during the timed steps (a part's
    /// deferred list overflowed; 0 for one thread).
    pub serial_fallbacks: u64,
    /// Wall time of the untimed start-up: building the tissue, relaxing and warming
    /// up.
    pub setup_seconds: f64,
}

impl BenchRow {
    /// The time of `stage`, if the scene has it.
    pub fn stage(&self, stage: Stage) -> Option<&StageTime> {
        self.stages.iter().find(|s| s.stage == stage)
    }
}

/// Measures a step of `scene` (its `tissue.cells` is N) in steady state: builds and
/// relaxes it as a run does, warms up, then times [`BenchOptions::timed_steps`]
/// steps, one thread. For a study that weighs accuracy against time: the scene is
/// any scene a run accepts.
pub fn measure(scene: &Scene, opts: &BenchOptions) -> Result<BenchRow> {
    opts.check()?;
    let n = scene.tissue.cells;
    let (steps, warmup) = (opts.timed_steps(n), opts.warmup_steps(n));
    let relax = scene.run.relax_steps;
    let start = Instant::now();
    let mut sim = Simulation::new(scene.clone())?;
    sim.tissue.set_threads(opts.threads)?;
    let mut hook = |_: &mut confluent_core::CellsMut<'_>| {};
    sim.run_until(relax + warmup, &mut hook)?;
    let setup_seconds = start.elapsed().as_secs_f64();
    let task = Timed {
        pairs: steps / (2 * BLOCKS as u64),
        mechanics: scene.has_mechanics(),
        by_stage: scene.run.integrator == Integrator::Euler,
    };
    let window = sim.with_stepper(task)?;
    let per_cell_step = |d: Duration, steps: u64| d.as_nanos() as f64 / (steps as f64 * n as f64);
    let stages = Stage::of(scene)
        .into_iter()
        .map(|stage| {
            let mut ns: Vec<f64> = window
                .blocks
                .iter()
                .map(|b| {
                    // Without the steps by stage, every timed step is a whole one.
                    let whole = stage == Stage::Step && !task.by_stage;
                    per_cell_step(b[stage.index()], task.pairs * if whole { 2 } else { 1 })
                })
                .collect();
            ns.sort_by(f64::total_cmp);
            StageTime {
                stage,
                median: median(&ns),
                low: ns[0],
                high: ns[ns.len() - 1],
            }
        })
        .collect();
    Ok(BenchRow {
        cells: n,
        threads: opts.threads,
        steps,
        relax_steps: relax,
        warmup_steps: warmup,
        stages,
        flips_per_step: window.flips as f64 / steps as f64,
        rebuilds: window.rebuilds,
        recoveries: window.recoveries,
        serial_fallbacks: window.serial_fallbacks,
        setup_seconds,
    })
}

/// The median of sorted values.
fn median(sorted: &[f64]) -> f64 {
    let k = sorted.len() / 2;
    if sorted.len() % 2 == 1 {
        sorted[k]
    } else {
        0.5 * (sorted[k - 1] + sorted[k])
    }
}

/// The timed steps: per block, `pairs` whole steps alternated with `pairs` steps
/// timed stage by stage.
#[derive(Clone, Copy)]
struct Timed {
    pairs: u64,
    mechanics: bool,
    /// Whether the second step of each pair is timed by stage (Euler) or whole.
    by_stage: bool,
}

/// Per block, the time of each stage (indexed by [`Stage::index`]); the mesh's work.
struct Window {
    blocks: Vec<[Duration; 5]>,
    flips: u64,
    rebuilds: u64,
    recoveries: u64,
    serial_fallbacks: u64,
}

impl Window {
    fn count(&mut self, r: &StepReport) {
        self.flips += u64::from(r.flips);
        self.rebuilds += u64::from(r.rebuilt);
        self.recoveries += u64::from(r.recovered);
        self.serial_fallbacks += u64::from(r.serial_fallbacks);
    }
}

impl StepperTask for Timed {
    type Output = Window;

    /// The step by stages is `Stepper::step`'s sequence (`evaluate`'s refresh, mesh
    /// update and forces, then `advance`) through the tissue's own stages, so it
    /// computes the same step; a failure is explained as a run explains it.
    fn run<S: ShapeIndex + Clone, A: Activity + Clone>(
        self,
        sim: &mut Simulation,
        shape: &S,
        production: Stepper<S, A>,
    ) -> Result<Window> {
        let mut w = Window {
            blocks: Vec::with_capacity(BLOCKS),
            flips: 0,
            rebuilds: 0,
            recoveries: 0,
            serial_fallbacks: 0,
        };
        for _ in 0..BLOCKS {
            let mut t = [Duration::ZERO; 5];
            for _ in 0..self.pairs {
                let s = sim.step;
                let t0 = Instant::now();
                let report = sim
                    .tissue
                    .step(
                        &production,
                        &mut sim.motion.view_mut(),
                        &mut sim.noise,
                        |_, _, _, _| {},
                    )
                    .map_err(|e| sim.blew_up(e, s))?;
                sim.step += 1;
                // A renumbering (`run.resort_every`) follows the step before it.
                sim.renumber_if_due()?;
                t[Stage::Step.index()] += t0.elapsed();
                w.count(&report);
                if !self.by_stage {
                    let s = sim.step;
                    let t0 = Instant::now();
                    let m = &mut sim.motion.view_mut();
                    let report = sim
                        .tissue
                        .step(&production, m, &mut sim.noise, |_, _, _, _| {})
                        .map_err(|e| sim.blew_up(e, s))?;
                    sim.step += 1;
                    sim.renumber_if_due()?;
                    t[Stage::Step.index()] += t0.elapsed();
                    w.count(&report);
                    continue;
                }

                let s = sim.step;
                let t0 = Instant::now();
                sim.tissue.refresh(shape);
                let t1 = Instant::now();
                let mut t2 = t1;
                if self.mechanics {
                    let report = sim
                        .tissue
                        .update_with(production.mesh_filter(), production.precision())
                        .map_err(|e| sim.blew_up(StepError::Mesh(e), s))?;
                    t2 = Instant::now();
                    w.count(&report);
                    sim.tissue
                        .forces_with(production.precision())
                        .map_err(|e| sim.blew_up(StepError::Mesh(e), s))?;
                }
                let t3 = Instant::now();
                sim.tissue
                    .advance(&production, &mut sim.motion.view_mut(), &mut sim.noise)
                    .map_err(|e| sim.blew_up(StepError::Move(e), s))?;
                let t4 = Instant::now();
                sim.step += 1;
                // A renumbering builds a mesh: the mesh stage's.
                sim.renumber_if_due()?;
                let renumbering = t4.elapsed();
                t[Stage::Shape.index()] += t1 - t0;
                t[Stage::Mesh.index()] += t2 - t1 + renumbering;
                t[Stage::Forces.index()] += t3 - t2;
                t[Stage::Move.index()] += t4 - t3;
            }
            w.blocks.push(t);
        }
        Ok(w)
    }
}

/// The build and the machine a benchmark ran on: its numbers mean little without
/// them.
#[derive(Clone, Debug)]
pub struct Host {
    /// Version, architecture, and the FMA and AVX2 of the build (as a run's summary
    /// records them).
    pub build: Build,
    /// Whether the build may use AVX-512 (it does not unless compiled for it).
    pub avx512f: bool,
    /// The git commit the binary was built from, `-dirty` if its sources differed;
    /// `None` outside a git checkout.
    pub commit: Option<&'static str>,
    /// The CPU model, from /proc/cpuinfo.
    pub cpu: Option<String>,
    /// Cores the process may use (the bench uses one).
    pub cores: usize,
    /// The one-minute load average when the bench started, from /proc/loadavg: a
    /// loaded machine's steps are slower.
    pub load_average: Option<f64>,
}

impl Host {
    /// This binary and this machine, now.
    pub fn current() -> Self {
        Self {
            build: Build::current(),
            avx512f: cfg!(target_feature = "avx512f"),
            commit: option_env!("CONFLUENT_GIT_COMMIT"),
            cpu: std::fs::read_to_string("/proc/cpuinfo")
                .ok()
                .and_then(|t| cpu_model(&t)),
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            load_average: std::fs::read_to_string("/proc/loadavg")
                .ok()
                .and_then(|t| t.split_whitespace().next()?.parse().ok()),
        }
    }

    /// The header lines of the table.
    pub fn header(&self, threads: usize) -> String {
        let b = &self.build;
        let commit = self
            .commit
            .map_or(String::new(), |c| format!(", commit {c}"));
        let features = [("avx2", b.avx2), ("fma", b.fma), ("avx512f", self.avx512f)];
        let with: Vec<&str> = features.iter().filter(|f| f.1).map(|f| f.0).collect();
        let without: Vec<&str> = features.iter().filter(|f| !f.1).map(|f| f.0).collect();
        let mut compiled = format!("compiled for {}", list(&with));
        if !without.is_empty() {
            compiled.push_str(&format!(", not {}", without.join(" ")));
        }
        let load = self
            .load_average
            .map_or(String::new(), |l| format!(", load average {l:.2}"));
        format!(
            "confluent {}{commit}, {}, {compiled}; {}\nCPU: {} ({} cores{load})\n",
            b.version,
            b.arch,
            if threads == 1 {
                "1 thread".to_string()
            } else {
                format!("{threads} threads")
            },
            self.cpu.as_deref().unwrap_or("unknown"),
            self.cores
        )
    }
}

fn list(v: &[&str]) -> String {
    if v.is_empty() {
        "no avx2, fma or avx512f".into()
    } else {
        v.join(" ")
    }
}

/// The CPU model in /proc/cpuinfo's text (x86's `model name`; ARM's `Model` or
/// `Hardware`).
fn cpu_model(cpuinfo: &str) -> Option<String> {
    ["model name", "Model", "Hardware", "cpu model"]
        .iter()
        .find_map(|key| {
            cpuinfo.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == *key && !v.trim().is_empty()).then(|| v.trim().to_string())
            })
        })
}

/// The keys that set a step's cost, as `key=value`.
fn describe(scene: &Scene) -> String {
    let mut keys = vec!["disorder.kind", "tissue.shape_index"];
    if scene.disorder.kind != DisorderKind::None {
        keys.push("disorder.sigma");
    }
    if scene.disorder.kind == DisorderKind::Substrate {
        keys.extend(["disorder.xi", "disorder.normalize"]);
    }
    if !scene.has_mechanics() {
        keys.extend(["tissue.area_modulus", "tissue.perimeter_modulus"]);
    }
    keys.extend(["motility.v0", "motility.rotational_diffusion", "run.dt"]);
    keys.iter()
        .map(|k| format!("{k}={}", scene.value_of(k)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The human table: `host`'s header, `scene`'s cost-setting keys, then stage by N in
/// ns per cell-step (median block [fastest-slowest]), then each N's timed steps,
/// flips, rebuilds and start-up.
pub fn table(host: &Host, scene: &Scene, rows: &[BenchRow]) -> String {
    let mut o = host.header(rows.first().map_or(1, |r| r.threads));
    let _ = writeln!(o, "scene: {}", describe(scene));
    let _ = writeln!(
        o,
        "ns per cell-step, steady state (start-up excluded): median of {BLOCKS} blocks [fastest-slowest]\n"
    );
    let width = 20;
    let mut line = format!("{:<12}", "");
    for r in rows {
        line.push_str(&format!("{:>width$}", format!("N = {}", r.cells)));
    }
    let _ = writeln!(o, "{}", line.trim_end());
    let stages: Vec<Stage> = Stage::ALL
        .into_iter()
        .filter(|&s| rows.iter().any(|r| r.stage(s).is_some()))
        .collect();
    let mut row = |label: &str, cell: &dyn Fn(&BenchRow) -> String| {
        let mut line = format!("{label:<12}");
        for r in rows {
            line.push_str(&format!("{:>width$}", cell(r)));
        }
        let _ = writeln!(o, "{}", line.trim_end());
    };
    for s in stages {
        row(s.name(), &|r| {
            r.stage(s).map_or("-".into(), |t| {
                format!("{} [{}-{}]", ns(t.median), ns(t.low), ns(t.high))
            })
        });
    }
    row("", &|_| String::new());
    row("timed steps", &|r| r.steps.to_string());
    row("flips/step", &|r| format!("{:.2}", r.flips_per_step));
    row("rebuilds", &|r| r.rebuilds.to_string());
    row("recoveries", &|r| r.recoveries.to_string());
    if rows.iter().any(|r| r.threads > 1) {
        row("serial fallbacks", &|r| r.serial_fallbacks.to_string());
    }
    row("start-up s", &|r| format!("{:.1}", r.setup_seconds));
    let relax: Vec<String> = rows.iter().map(|r| r.relax_steps.to_string()).collect();
    let warm: Vec<String> = rows.iter().map(|r| r.warmup_steps.to_string()).collect();
    let _ = writeln!(
        o,
        "\nstart-up: building the tissue, run.relax_steps = {} relaxation steps and {} warm-up production steps (by N), untimed",
        dedup(&relax),
        dedup(&warm)
    );
    o
}

/// Nanoseconds to three significant figures or so: the spread is wider than that.
fn ns(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// One value if all are equal, else all of them.
fn dedup(v: &[String]) -> String {
    if v.windows(2).all(|w| w[0] == w[1]) {
        v.first().cloned().unwrap_or_default()
    } else {
        v.join(", ")
    }
}

/// The CSV columns, in order.
pub const CSV_COLUMNS: [&str; 10] = [
    "cells",
    "stage",
    "ns_per_cell_step",
    "low",
    "high",
    "steps",
    "flips_per_step",
    "rebuilds",
    "recoveries",
    "serial_fallbacks",
];

/// The rows as CSV, one line per N and stage (`low` and `high`: the fastest and the
/// slowest block; `steps`, `flips_per_step`, `rebuilds`, `recoveries`,
/// `serial_fallbacks`: the N's, on each of its lines), for pandas.
pub fn csv(rows: &[BenchRow]) -> String {
    let mut o = CSV_COLUMNS.join(",");
    o.push('\n');
    for r in rows {
        for t in &r.stages {
            let _ = writeln!(
                o,
                "{},{},{},{},{},{},{},{},{},{}",
                r.cells,
                t.stage.name(),
                fmt_f64(t.median),
                fmt_f64(t.low),
                fmt_f64(t.high),
                r.steps,
                fmt_f64(r.flips_per_step),
                r.rebuilds,
                r.recoveries,
                r.serial_fallbacks
            );
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_model_reads_x86_and_arm() {
        let x86 = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel\t\t: 85\nmodel name\t: Intel(R) Xeon(R) Processor\n";
        assert_eq!(
            cpu_model(x86).as_deref(),
            Some("Intel(R) Xeon(R) Processor")
        );
        let arm = "processor\t: 0\nBogoMIPS\t: 48.00\n\nHardware\t: BCM2835\nModel\t\t: Raspberry Pi 4 Model B\n";
        assert_eq!(cpu_model(arm).as_deref(), Some("Raspberry Pi 4 Model B"));
        assert_eq!(cpu_model("processor : 0\n"), None);
    }

    #[test]
    fn timed_steps_are_whole_blocks_of_pairs() {
        let o = |s| BenchOptions {
            steps: Some(s),
            warmup: None,
            threads: 1,
        };
        assert_eq!(o(1).timed_steps(64), 10);
        assert_eq!(o(10).timed_steps(64), 10);
        assert_eq!(o(11).timed_steps(64), 20);
        assert_eq!(BenchOptions::default().timed_steps(65536), 310);
        assert_eq!(BenchOptions::default().timed_steps(1 << 26), 20);
        assert!(o(0).check().is_err());
    }
}
