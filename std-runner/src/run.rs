//! `confluent run`: relax, produce, record.

use crate::config::Scene;
use crate::output::{npy_f64, write_atomic};
use crate::simulation::{Simulation, State, fit_diffusion};
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `summary.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Diffusion coefficient: least-squares slope of the MSD over t >= fit time, / 4.
    #[serde(rename = "D")]
    pub d: f64,
    /// Standard error of `D` from the fit.
    #[serde(rename = "D_stderr")]
    pub d_stderr: f64,
    /// Time average over production samples of `<P_i / sqrt(A_i)>`.
    pub q_mean: Option<f64>,
    /// Time average over production samples of the energy per cell.
    pub energy_per_cell: Option<f64>,
    /// Production steps.
    pub steps: u64,
    /// Relaxation steps.
    pub relax_steps: u64,
    /// Cells.
    pub cells: usize,
    /// Wall-clock seconds over every process that worked on the run.
    pub wall_seconds: f64,
    /// (relaxation + production steps) x cells / wall seconds.
    pub cell_steps_per_second: f64,
    /// Production samples (rows of msd.csv).
    pub samples: usize,
    /// Edge flips, rebuilds and exact predicate calls of the mesh.
    pub mesh: crate::simulation::MeshCounters,
    /// What makes the numbers suspect ([`Simulation::warnings`]); absent when empty.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Mean and standard deviation of the substrate values the cells sit on, and the
    /// tiles in the averaging disk (substrate scenes).
    pub substrate: Option<SubstrateSummary>,
    /// The scene, resolved.
    pub scene: Scene,
    /// What produced the numbers: bits are reproducible for the same scene, version
    /// and build (the vector kernels use FMA where the build enables it).
    pub build: Build,
}

/// Provenance of a run's numbers.
#[derive(Clone, Debug, Serialize)]
pub struct Build {
    /// confluent's version.
    pub version: &'static str,
    /// Target architecture.
    pub arch: &'static str,
    /// Whether fused multiply-add and AVX2 were enabled at compile time.
    pub fma: bool,
    /// See `fma`.
    pub avx2: bool,
}

impl Build {
    /// This binary's build.
    pub fn current() -> Self {
        Self {
            version: env!("CARGO_PKG_VERSION"),
            arch: std::env::consts::ARCH,
            fma: cfg!(target_feature = "fma"),
            avx2: cfg!(target_feature = "avx2"),
        }
    }
}

/// Substrate statistics in the summary.
#[derive(Clone, Debug, Serialize)]
pub struct SubstrateSummary {
    /// Mean tile value.
    pub mean: f64,
    /// Standard deviation of tile values.
    pub sd: f64,
    /// Tiles per side.
    pub tiles_per_side: usize,
    /// Tiles averaged into each (1: no averaging).
    pub disk_tiles: usize,
}

/// Where a run writes, and how it reports progress.
pub struct RunOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoint.
    pub resume: bool,
    /// Print progress to stderr.
    pub progress: bool,
}

#[derive(Serialize, serde::Deserialize)]
struct Checkpoint {
    state: State,
    wall_seconds: f64,
}

const CHECKPOINT: &str = "checkpoint.json";

/// Runs (or resumes) a scene and writes its outputs; returns the summary.
pub fn run(scene: Scene, opts: &RunOptions) -> Result<Summary> {
    let out = &opts.out;
    let (mut sim, mut wall) = if opts.resume {
        let path = out.join(CHECKPOINT);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let cp: Checkpoint =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        (Simulation::from_state(cp.state)?, cp.wall_seconds)
    } else {
        if out.join("summary.json").exists() || out.join(CHECKPOINT).exists() {
            bail!(
                "{} already holds a run: choose another --out, or --resume it",
                out.display()
            );
        }
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        write_atomic(&out.join("scene.toml"), scene.to_toml().as_bytes())?;
        (Simulation::new(scene)?, 0.0)
    };
    let total = sim.total_steps() + 1;
    let every = match sim.scene.run.checkpoint_every {
        0 => u64::MAX,
        k => k,
    };
    let mut progress = Progress::new(opts.progress, total, sim.step);
    let start = Instant::now();
    let started_at = sim.step;
    let mut hook = |_: &mut confluent_core::Cells<Vec<f64>>| {};
    while !sim.is_done() {
        let chunk = (total / 200).clamp(1, 10_000);
        let next_cp = (sim.step / every + 1).saturating_mul(every);
        let target = (sim.step + chunk).min(next_cp).min(total);
        sim.run_until(target, &mut hook)?;
        progress.update(sim.step);
        if sim.step == next_cp && !sim.is_done() {
            checkpoint(out, &sim, wall + start.elapsed().as_secs_f64())?;
        }
    }
    progress.finish();
    wall += start.elapsed().as_secs_f64();
    let summary = summarize(&sim, wall, sim.step - started_at);
    write_outputs(out, &sim, &summary)?;
    checkpoint(out, &sim, wall)?;
    Ok(summary)
}

/// Writes `out/checkpoint.json` for `sim` (what `--resume` reads).
pub fn checkpoint(out: &Path, sim: &Simulation, wall_seconds: f64) -> Result<()> {
    let cp = Checkpoint {
        state: sim.state(),
        wall_seconds,
    };
    write_atomic(
        &out.join(CHECKPOINT),
        serde_json::to_string(&cp)?.as_bytes(),
    )
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0 && s.is_finite()).then(|| s / n as f64)
}

fn summarize(sim: &Simulation, wall: f64, steps_here: u64) -> Summary {
    let r = &sim.scene.run;
    let (d, d_stderr) = fit_diffusion(&sim.samples, r.fit_from_step as f64 * r.dt);
    let n = sim.scene.tissue.cells;
    Summary {
        d,
        d_stderr,
        q_mean: mean(sim.samples.iter().map(|s| s.q)),
        energy_per_cell: mean(sim.samples.iter().map(|s| s.energy)),
        steps: r.steps,
        relax_steps: r.relax_steps,
        cells: n,
        wall_seconds: wall,
        cell_steps_per_second: if wall > 0.0 {
            (steps_here as f64 * n as f64) / wall
        } else {
            0.0
        },
        samples: sim.samples.len(),
        mesh: sim.counters,
        warnings: sim.warnings(),
        substrate: sim.substrate.as_ref().map(|f| {
            let (mean, sd) = f.stats();
            SubstrateSummary {
                mean,
                sd,
                tiles_per_side: f.n,
                disk_tiles: sim.substrate_disk,
            }
        }),
        scene: sim.scene.clone(),
        build: Build::current(),
    }
}

fn write_outputs(out: &Path, sim: &Simulation, summary: &Summary) -> Result<()> {
    let mut csv = String::from("t,msd,q,energy_per_cell\n");
    for s in &sim.samples {
        csv.push_str(&format!("{},{},{},{}\n", s.t, s.msd, s.q, s.energy));
    }
    write_atomic(&out.join("msd.csv"), csv.as_bytes())?;
    let c = &sim.tissue.cells;
    let n = c.x.len();
    let positions: Vec<f64> = c.x.iter().zip(&c.y).flat_map(|(&x, &y)| [x, y]).collect();
    write_atomic(&out.join("positions.npy"), &npy_f64(&[n, 2], &positions))?;
    write_atomic(&out.join("p0.npy"), &npy_f64(&[n], &c.p0))?;
    let mechanics = sim.scene.has_mechanics();
    let or_nan = |v: &Vec<f64>| {
        if mechanics {
            v.clone()
        } else {
            vec![f64::NAN; n]
        }
    };
    write_atomic(&out.join("area.npy"), &npy_f64(&[n], &or_nan(&c.area)))?;
    write_atomic(
        &out.join("perimeter.npy"),
        &npy_f64(&[n], &or_nan(&c.perimeter)),
    )?;
    write_atomic(&out.join("theta.npy"), &npy_f64(&[n], &sim.motion.theta))?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(summary)?.as_bytes(),
    )
}

/// A progress bar on a terminal, a line per 10% otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    on: bool,
    total: u64,
    last_decile: u64,
}

impl Progress {
    fn new(on: bool, total: u64, at: u64) -> Self {
        let bar = (on && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} steps  {per_sec}  ETA {eta}",
                )
                .expect("valid template"),
            );
            b.set_position(at);
            b
        });
        Self {
            bar,
            on,
            total,
            last_decile: at * 10 / total.max(1),
        }
    }

    fn update(&mut self, at: u64) {
        if let Some(b) = &self.bar {
            b.set_position(at);
        } else if self.on {
            let decile = at * 10 / self.total.max(1);
            if decile > self.last_decile {
                self.last_decile = decile;
                eprintln!("confluent: {}% ({at} of {} steps)", decile * 10, self.total);
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
