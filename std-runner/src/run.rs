//! `confluent run`: relax, produce, record.

use crate::config::{KeyChange, Scene, first_changes, key_changes};
use crate::interrupt::Interrupted;
use crate::output::{is_temporary_of, npy_f64, npy_i32, write_atomic};
use crate::simulation::{Simulation, State, fit_diffusion};
use crate::trajectory::Trajectory;
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::io::{IsTerminal, Write};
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
    /// (relaxation + production steps) x cells / wall seconds, both over every
    /// process that worked on the run (work lost to a kill counts in neither).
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
    /// The rigidity observers' time averages and tension histogram
    /// (`observe.rigidity` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observables: Option<crate::simulation::Averages>,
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
    /// Replace a failed or unfinished run in `out` (never a finished one).
    pub force: bool,
    /// Print progress to stderr.
    pub progress: bool,
    /// Threads to split each step over (`None`: every core from
    /// [`crate::threads::AUTO_THREADS_FROM`] cells, else one). Any number gives the
    /// same results bit for bit; it is not part of the scene.
    pub threads: Option<usize>,
}

/// A checkpoint read back.
struct Checkpoint {
    state: State,
    wall_seconds: f64,
}

/// `checkpoint.json` as written: the state, the wall seconds so far and the
/// CRC-32 (zlib's) of the state's text exactly as it stands in the file, so
/// that an edit or damage that still parses is refused, not resumed into
/// another run. (Older checkpoints have none, and are read unchecked.)
#[derive(serde::Deserialize)]
struct Written<'a> {
    #[serde(borrow)]
    state: &'a serde_json::value::RawValue,
    wall_seconds: f64,
    #[serde(default)]
    crc32: Option<u32>,
}

const CHECKPOINT: &str = "checkpoint.json";
const SUMMARY: &str = "summary.json";
/// The scene a run folder holds, as the run read it (with its defaults filled in).
pub const SCENE: &str = "scene.toml";
const FAILED: &str = "failed.json";
/// Held (an advisory lock) by the process running in a folder; never removed.
const LOCK: &str = ".lock";
/// The folder `confluent plot` writes a run's figures to; part of the run.
pub const PLOTS: &str = "plots";

/// Every file a run writes; a folder holding anything else is not a run of ours.
const RUN_FILES: [&str; 14] = [
    SCENE,
    SUMMARY,
    CHECKPOINT,
    FAILED,
    "msd.csv",
    "positions.npy",
    "p0.npy",
    "area.npy",
    "perimeter.npy",
    "theta.npy",
    "observables.csv",
    "cluster_pref.npy",
    "cluster_shape.npy",
    crate::trajectory::FILE,
];

/// What an output folder holds.
#[derive(Clone, Debug, PartialEq)]
pub enum Folder {
    /// Missing or empty: a run may start there.
    Empty,
    /// A finished run (its summary is written).
    Finished,
    /// A run that stopped with an error; `failed.json` says why.
    Failed {
        /// The error.
        error: String,
        /// Its last checkpoint.
        checkpoint: Saved,
    },
    /// A run under way or killed, and its last checkpoint.
    Unfinished(Saved),
    /// Files that no run of ours writes: never touched.
    Foreign(Vec<String>),
}

/// The checkpoint a run that did not finish left.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Saved {
    /// None: the run stopped before writing its first.
    Nothing,
    /// One at this step, where `--resume` continues.
    At(u64),
    /// A `checkpoint.json` that cannot be read, and why (naming the file). Ours
    /// are written atomically, so this is an edit or damage, never a kill. Only
    /// the file's syntax and its step are read here: the rest is checked where
    /// a run resumes from it.
    Unreadable(String),
}

impl Saved {
    /// The step of a readable checkpoint.
    pub fn step(&self) -> Option<u64> {
        match self {
            Saved::At(k) => Some(*k),
            _ => None,
        }
    }
}

#[derive(Serialize, serde::Deserialize)]
struct Failure {
    error: String,
    failed_at_step: u64,
    checkpoint_step: Option<u64>,
}

/// What `out`'s checkpoint holds: its step, read from the file's head (the rest
/// is checked where a run resumes from it).
fn saved(out: &Path) -> Saved {
    #[derive(serde::Deserialize)]
    struct Head {
        state: StepOnly,
    }
    #[derive(serde::Deserialize)]
    struct StepOnly {
        step: u64,
    }
    let path = out.join(CHECKPOINT);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Saved::Nothing,
        Err(e) => return Saved::Unreadable(format!("reading {}: {e}", path.display())),
    };
    match serde_json::from_str::<Head>(&text) {
        Ok(h) => Saved::At(h.state.step),
        Err(e) => Saved::Unreadable(format!("parsing {}: {e}", path.display())),
    }
}

/// Looks at what `out` holds.
pub fn inspect(out: &Path) -> Result<Folder> {
    let entries = match std::fs::read_dir(out) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Folder::Empty),
        Err(e) => return Err(e).with_context(|| format!("reading {}", out.display())),
    };
    let mut names = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("reading {}", out.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        // Temporary files of an interrupted atomic write, the lock, the figures.
        let ours_tmp =
            name == LOCK || is_our_temporary(&name) || (name == PLOTS && e.path().is_dir());
        if !ours_tmp {
            names.push(name);
        }
    }
    if names.is_empty() {
        return Ok(Folder::Empty);
    }
    let has = |f: &str| names.iter().any(|n| n == f);
    // A finished run is never written again, so files of the user's beside it
    // (notes, a movie) change nothing: it stays finished, its results read.
    if has(SUMMARY) && has(SCENE) {
        return Ok(Folder::Finished);
    }
    let foreign: Vec<String> = names
        .iter()
        .filter(|n| !RUN_FILES.contains(&n.as_str()))
        .cloned()
        .collect();
    if !foreign.is_empty() || !names.iter().any(|n| n == SCENE) {
        let mut shown = if foreign.is_empty() { names } else { foreign };
        shown.sort();
        return Ok(Folder::Foreign(shown));
    }
    if has(FAILED) {
        let text = std::fs::read_to_string(out.join(FAILED)).unwrap_or_default();
        let error = serde_json::from_str::<Failure>(&text)
            .map(|f| f.error)
            .unwrap_or_else(|_| "unknown (failed.json is unreadable)".into());
        return Ok(Folder::Failed {
            error,
            checkpoint: saved(out),
        });
    }
    Ok(Folder::Unfinished(saved(out)))
}

/// Why a folder of these `names` ([`Folder::Foreign`]) is not a run's folder.
fn not_ours(names: &[String]) -> String {
    if names.iter().all(|n| RUN_FILES.contains(&n.as_str())) {
        format!("it has {} but no scene.toml", names.join(", "))
    } else {
        format!("it has files no run writes: {}", names.join(", "))
    }
}

/// Removes the files of a failed or unfinished run (only files a run writes, and
/// the figures of them).
fn clear_run(out: &Path) -> Result<()> {
    let plots = out.join(PLOTS);
    match std::fs::remove_dir_all(&plots) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("removing {}", plots.display())),
    }
    remove_temporaries(out)?;
    // scene.toml last: a folder cleared halfway still reads as a run of ours.
    for f in RUN_FILES.iter().skip(1).chain(&RUN_FILES[..1]) {
        let p = out.join(f);
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing {}", p.display())),
        }
    }
    Ok(())
}

/// Whether `name` is the temporary file of an atomic write of a run's file.
fn is_our_temporary(name: &str) -> bool {
    RUN_FILES.iter().any(|f| is_temporary_of(name, f))
}

/// Removes what atomic writes that were cut short (by a second signal, a kill)
/// left in `out`: only ever called under the folder's lock, so none is being
/// written.
fn remove_temporaries(out: &Path) -> Result<()> {
    let entries = std::fs::read_dir(out).with_context(|| format!("reading {}", out.display()))?;
    for e in entries {
        let e = e.with_context(|| format!("reading {}", out.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if is_our_temporary(&name) {
            let p = e.path();
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    Ok(())
}

/// The scene of the run in `out`, from its checkpoint (what `--resume` continues).
pub fn checkpoint_scene(out: &Path) -> Result<Scene> {
    Ok(read_checkpoint(out)?.state.scene)
}

/// The error for the run in `out` whose checkpoint cannot be read (`why`, from
/// [`Saved::Unreadable`]), with `advice` on what to do.
pub(crate) fn unreadable_checkpoint(out: &Path, why: &str, advice: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{} holds a run whose checkpoint cannot be read ({why}): {advice}",
        out.display()
    )
}

fn read_checkpoint(out: &Path) -> Result<Checkpoint> {
    let path = out.join(CHECKPOINT);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let (state, wall_seconds) =
        parse_checkpoint(&text).with_context(|| format!("reading {}", path.display()))?;
    Ok(Checkpoint {
        state,
        wall_seconds,
    })
}

/// What became of a call to [`run`].
pub enum Outcome {
    /// The run went to its end; its summary.
    Ran(Box<Summary>),
    /// `--resume` found the run already finished and changed nothing; its summary
    /// as written.
    AlreadyFinished(serde_json::Value),
    /// A signal stopped the run ([`crate::interrupt`]); its checkpoint at step
    /// `at` is written, and `--resume` continues it.
    Interrupted {
        /// The step the checkpoint holds.
        at: u64,
        /// Where that is in the scene's terms, as the progress counts steps
        /// ("production step 26747 of 100000").
        phase: String,
        /// The signal.
        by: Interrupted,
    },
}

/// Step `at` of a run of `scene` as its progress counts it: relaxation steps,
/// then production steps, each from 0.
fn phase(scene: &Scene, at: u64) -> String {
    let (relax, steps) = (scene.run.relax_steps, scene.run.steps);
    if at < relax {
        format!("relaxation step {at} of {relax}")
    } else {
        format!("production step {} of {steps}", (at - relax).min(steps))
    }
}

/// Whether a fresh run may write to `out` (an error says why not), and whether a
/// failed or unfinished run must be cleared first (only with `force`). Writes nothing.
fn fresh_needs_clearing(out: &Path, force: bool) -> Result<bool> {
    let d = out.display();
    match inspect(out)? {
        Folder::Empty => Ok(false),
        Folder::Finished => {
            bail!("{d} holds a finished run, which is never overwritten: choose another --out")
        }
        Folder::Foreign(names) => bail!(
            "{d} is not empty and is not a confluent run's folder ({}): choose a new or empty --out",
            not_ours(&names)
        ),
        Folder::Failed { .. } | Folder::Unfinished(_) if force => Ok(true),
        Folder::Failed { error, .. } => {
            bail!("{d} holds a run that failed ({error}): --force replaces it")
        }
        Folder::Unfinished(Saved::At(k)) => bail!(
            "{d} holds an unfinished run (last checkpoint at step {k}): --resume continues it, --force replaces it"
        ),
        Folder::Unfinished(Saved::Unreadable(why)) => {
            Err(unreadable_checkpoint(out, &why, "--force restarts it"))
        }
        Folder::Unfinished(Saved::Nothing) => {
            bail!("{d} holds a run stopped before its first checkpoint: --force restarts it")
        }
    }
}

/// Runs (or resumes) a scene and writes its outputs.
///
/// A fresh run refuses a folder that holds anything but a failed or unfinished run
/// of ours (and those only with `force`); `resume` continues from the checkpoint and
/// leaves a finished run untouched. A failure writes `failed.json` and keeps the last
/// checkpoint; a signal ([`crate::interrupt`]) writes a checkpoint of the step it
/// stopped at.
pub fn run(scene: Scene, opts: &RunOptions) -> Result<Outcome> {
    let out = &opts.out;
    // A folder another process is working in is named as such first, whatever
    // it holds so far.
    if let Some(pid) = live_lock(out) {
        bail!(
            "another confluent process (pid {pid}) is running in {}: wait for it, or choose another --out",
            out.display()
        );
    }
    // Decided before anything is written (a foreign or finished folder is never
    // touched), and again under the lock.
    if !opts.resume {
        fresh_needs_clearing(out, opts.force)?;
    }
    // Held until the run returns.
    let lock;
    let (mut sim, mut wall) = if opts.resume {
        if let Some(done) = resumable(out)? {
            return Ok(done);
        }
        lock = lock_folder(out)?;
        // Decided again under the lock: another process may have just finished.
        if let Some(done) = resumable(out)? {
            return Ok(done);
        }
        remove_temporaries(out)?;
        let cp = read_checkpoint(out).map_err(|e| {
            unreadable_checkpoint(out, &format!("{e:#}"), "--force restarts the run")
        })?;
        check_scene_file(out, &cp.state.scene)?;
        let report = preparing(opts.progress);
        // A checkpoint that parses but does not hold together is named as one.
        let restored = Simulation::from_state_reporting(cp.state, &report).map_err(|e| {
            if crate::interrupt::of(&e).is_some() {
                return e.context(format!(
                    "the run in {} was stopped while it prepared to resume: its checkpoint is kept, and --resume continues it",
                    out.display()
                ));
            }
            unreadable_checkpoint(out, &format!("{e:#}"), "--force restarts the run")
        })?;
        (restored, cp.wall_seconds)
    } else {
        lock = lock_folder(out)?;
        // Decided under the lock: another process may have just finished here.
        if fresh_needs_clearing(out, opts.force)? {
            clear_run(out)?;
        }
        write_atomic(&out.join(SCENE), scene.to_toml().as_bytes())?;
        let report = preparing(opts.progress);
        let sim = match Simulation::new_reporting(scene, &report) {
            Ok(sim) => sim,
            // Stopped while it prepared (averaging a substrate can take minutes):
            // nothing to keep, and the folder left as the same command wants it.
            Err(e) if crate::interrupt::of(&e).is_some() => {
                clear_run(out)?;
                return Err(e.context(format!(
                    "the run in {} was stopped while it prepared: nothing was kept, and the same command starts it again",
                    out.display()
                )));
            }
            Err(e) => {
                let _ = record_failure(out, 0, &e);
                return Err(e);
            }
        };
        (sim, 0.0)
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = opts
        .threads
        .unwrap_or_else(|| crate::threads::auto_threads(sim.scene.tissue.cells, cores));
    sim.tissue.set_threads(threads)?;
    // Opened once the run's state is known: a resumed run's file is cut back to the
    // frames its checkpoint follows.
    let mut trajectory = if opts.resume {
        Trajectory::resume(out, &sim.scene, sim.step)?
    } else {
        Trajectory::create(out, &sim.scene)?
    };
    let total = sim.total_steps() + 1;
    let every = match sim.scene.run.checkpoint_every {
        0 => u64::MAX,
        k => k,
    };
    let mut progress = Progress::new(opts.progress, &sim);
    let start = Instant::now();
    let mut hook = |_: &mut confluent_core::CellsMut<'_>| {};
    while !sim.is_done() {
        let chunk = (total / 200).clamp(1, 10_000);
        let next_cp = (sim.step / every + 1).saturating_mul(every);
        // At most one frame is held in memory: the run stops right after taking it.
        let next_frame = sim.next_frame_step().map_or(u64::MAX, |s| s + 1);
        let target = (sim.step + chunk).min(next_cp).min(total).min(next_frame);
        let ran = sim.run_until(target, &mut hook);
        // The frames taken before a failure are kept too.
        let written = write_frames(&mut sim, trajectory.as_mut());
        let interruption = ran.as_ref().err().and_then(crate::interrupt::of);
        if let (Some(by), Ok(())) = (interruption, &written) {
            progress.finish();
            if let Some(t) = &trajectory {
                t.sync()?;
            }
            // Written whatever run.checkpoint_every says: the steps are taken.
            checkpoint(out, &sim, wall + start.elapsed().as_secs_f64()).with_context(|| {
                format!(
                    "the run in {} was {by} at step {}, and its checkpoint could not be written",
                    out.display(),
                    sim.step
                )
            })?;
            let phase = phase(&sim.scene, sim.step);
            return Ok(Outcome::Interrupted {
                at: sim.step,
                phase,
                by,
            });
        }
        if let Err(e) = ran.and(written) {
            progress.finish();
            let recorded = match record_failure(out, sim.step, &e) {
                Ok(()) => "failed.json records the error".to_string(),
                Err(why) => format!("failed.json could not be written either: {why:#}"),
            };
            let kept = match saved(out) {
                Saved::At(k) => format!("its last checkpoint, at step {k}, is kept"),
                Saved::Unreadable(why) => format!("its checkpoint cannot be read: {why}"),
                Saved::Nothing if sim.scene.run.checkpoint_every == 0 => {
                    "no checkpoint was written (run.checkpoint_every = 0)".into()
                }
                Saved::Nothing => "it failed before its first checkpoint".into(),
            };
            return Err(e.context(format!(
                "the run in {} failed ({kept}; {recorded})",
                out.display()
            )));
        }
        progress.update(sim.step);
        if sim.step == next_cp && !sim.is_done() {
            if let Some(t) = &trajectory {
                t.sync()?;
            }
            checkpoint(out, &sim, wall + start.elapsed().as_secs_f64())?;
        }
    }
    progress.finish();
    wall += start.elapsed().as_secs_f64();
    let summary = summarize(&sim, wall);
    // The final checkpoint before the outputs: a run stopped while it writes
    // them (a second signal) resumes from it and only writes them again.
    if let Some(t) = trajectory.take() {
        t.sync()?;
    }
    checkpoint(out, &sim, wall)?;
    write_outputs(out, &sim)?;
    // The summary is written last: its presence marks the run finished.
    write_atomic(
        &out.join(SUMMARY),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    match std::fs::remove_file(out.join(FAILED)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(e).context("removing failed.json of the earlier attempt");
        }
        _ => {}
    }
    drop(lock);
    Ok(Outcome::Ran(Box::new(summary)))
}

/// Appends the frames the simulation took to the trajectory.
fn write_frames(sim: &mut Simulation, trajectory: Option<&mut Trajectory>) -> Result<()> {
    if let Some(t) = trajectory {
        for f in sim.frames.drain(..) {
            t.write(&f)?;
        }
    }
    Ok(())
}

/// The process id in `out`'s lock if a live process holds it. Creates nothing.
fn live_lock(out: &Path) -> Option<String> {
    let mut f = std::fs::File::open(out.join(LOCK)).ok()?;
    match f.try_lock_shared() {
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut pid = String::new();
            let _ = std::io::Read::read_to_string(&mut f, &mut pid);
            Some(pid.trim().to_string())
        }
        _ => None,
    }
}

/// Takes the folder's lock for the life of the returned file, so that two
/// processes never run in one folder (the second is refused; a killed process's
/// lock is released by the system).
fn lock_folder(out: &Path) -> Result<std::fs::File> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join(LOCK);
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| match e.kind() {
            // The first file a run writes: a folder it cannot write is said so.
            std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::ReadOnlyFilesystem => {
                anyhow::anyhow!(
                    "{} is not writable ({e}): choose another --out",
                    out.display()
                )
            }
            _ => anyhow::Error::new(e).context(format!("opening {}", path.display())),
        })?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut pid = String::new();
            let _ = std::io::Read::read_to_string(&mut f, &mut pid);
            bail!(
                "another confluent process (pid {}) is running in {}: wait for it, or choose another --out",
                pid.trim(),
                out.display()
            );
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("locking {}", path.display()));
        }
    }
    f.set_len(0)
        .and_then(|()| f.write_all(std::process::id().to_string().as_bytes()))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(f)
}

/// A reporter for long preparations: a line at every tenth done.
fn preparing(on: bool) -> impl Fn(&str, usize, usize) + Sync {
    let last = std::sync::atomic::AtomicUsize::new(0);
    move |what: &str, done: usize, total: usize| {
        let decile = done * 10 / total.max(1);
        if on && decile > last.fetch_max(decile, std::sync::atomic::Ordering::Relaxed) {
            let line = format!("confluent: {what}: {}% of {total} rows\n", decile * 10);
            let _ = std::io::stderr().write_all(line.as_bytes());
        }
    }
}

/// Whether the run in `out` can be resumed: `Some` outcome when it is finished
/// already, `None` when it can, an error saying why when it cannot.
fn resumable(out: &Path) -> Result<Option<Outcome>> {
    match inspect(out)? {
        Folder::Finished => {
            let path = out.join(SUMMARY);
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            let value = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()))?;
            return Ok(Some(Outcome::AlreadyFinished(value)));
        }
        Folder::Empty if !out.exists() => {
            bail!(
                "{} does not exist: there is no run to resume",
                out.display()
            )
        }
        Folder::Empty => bail!("{} holds no run to resume", out.display()),
        Folder::Foreign(names) => {
            bail!("{} cannot be resumed: {}", out.display(), not_ours(&names))
        }
        Folder::Failed { error, .. } => bail!(
            "the run in {} failed ({error}); resuming would repeat the failure bit for bit: --force replaces it (for example with a smaller run.dt)",
            out.display()
        ),
        Folder::Unfinished(Saved::Unreadable(why)) => {
            return Err(unreadable_checkpoint(out, &why, "--force restarts it"));
        }
        Folder::Unfinished(Saved::Nothing) => bail!(
            "{} has no checkpoint to resume from (the run stopped before writing one): --force restarts it",
            out.display()
        ),
        Folder::Unfinished(Saved::At(_)) => {}
    }
    Ok(None)
}

/// Refuses to resume the run in `out` if its `scene.toml` was edited since the
/// run started: a resumed run continues its checkpoint's scene, and the folder's
/// scene.toml would then describe results the run did not produce. Keys only
/// the checkpoint has (a later confluent's, at their defaults) are not changes.
fn check_scene_file(out: &Path, scene: &Scene) -> Result<()> {
    let path = out.join(SCENE);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let file: toml::Table = text.parse().map_err(|e| {
        anyhow::anyhow!(
            "{} is no longer a valid scene file ({e}); it must match the run's checkpoint to resume",
            path.display()
        )
    })?;
    let run: toml::Table = scene.to_toml().parse().expect("a scene's TOML parses");
    // A key the file lacks is one an older confluent did not write; the
    // checkpoint's scene holds its default, as the file read now would.
    let changes: Vec<KeyChange> = key_changes(&run, &file)
        .into_iter()
        .filter(|c| !matches!(c, KeyChange::Removed { .. }))
        .collect();
    if changes.is_empty() {
        return Ok(());
    }
    bail!(
        "{} does not match the run's checkpoint ({}; the file's value, then the checkpoint's): the file was edited after the run started, or the checkpoint is another run's. --resume continues the checkpoint's scene: restore the file, or run the edited scene in a new folder (confluent run {} --out NEW)",
        path.display(),
        first_changes(&changes),
        path.display()
    )
}

/// Writes `failed.json`, best effort: the error itself is what the caller
/// reports, saying whether this was written (why not, if not: on a full disk
/// it is not).
fn record_failure(out: &Path, step: u64, e: &anyhow::Error) -> Result<()> {
    let f = Failure {
        error: format!("{e:#}"),
        failed_at_step: step,
        checkpoint_step: saved(out).step(),
    };
    let text = serde_json::to_string_pretty(&f)?;
    write_atomic(&out.join(FAILED), text.as_bytes())
}

/// Writes `out/checkpoint.json` for `sim` (what `--resume` reads).
pub fn checkpoint(out: &Path, sim: &Simulation, wall_seconds: f64) -> Result<()> {
    write_atomic(
        &out.join(CHECKPOINT),
        checkpoint_json(sim, wall_seconds)?.as_bytes(),
    )
}

/// The text of `checkpoint.json` for `sim` after `wall_seconds` of work (what a
/// binding's checkpoint returns, so that a run and a host read each other's).
pub fn checkpoint_json(sim: &Simulation, wall_seconds: f64) -> Result<String> {
    let state = serde_json::to_string(&sim.state())?;
    let crc = crc32fast::hash(state.as_bytes());
    let wall = serde_json::to_string(&wall_seconds)?;
    // The state first: `saved` reads its step from the file's head.
    Ok(format!(
        "{{\"state\":{state},\"wall_seconds\":{wall},\"crc32\":{crc}}}"
    ))
}

/// The state and the wall seconds so far in the text of a `checkpoint.json`.
pub fn parse_checkpoint(text: &str) -> Result<(State, f64)> {
    let cp: Written<'_> = serde_json::from_str(text).context("parsing it")?;
    let state = cp.state.get();
    if let Some(crc) = cp.crc32
        && crc32fast::hash(state.as_bytes()) != crc
    {
        bail!(
            "its state does not match its CRC-32 ({crc}): the file was edited or damaged after it was written"
        );
    }
    let state = serde_json::from_str(state).context("parsing its state")?;
    Ok((state, cp.wall_seconds))
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0 && s.is_finite()).then(|| s / n as f64)
}

/// The summary of `sim` as it stands after `wall` seconds of work: what
/// `summary.json` holds at the end of a run (a binding's summary at any step).
pub fn summarize(sim: &Simulation, wall: f64) -> Summary {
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
            (sim.total_steps() as f64 * n as f64) / wall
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
                tiles_per_side: f.tiles_per_side(),
                disk_tiles: sim.substrate_disk,
            }
        }),
        observables: sim.observers.is_some().then(|| sim.observed.averages()),
        scene: sim.scene.clone(),
        build: Build::current(),
    }
}

fn write_outputs(out: &Path, sim: &Simulation) -> Result<()> {
    // Without mechanics (an active gas) no tessellation is kept: q, areas and
    // perimeters are undefined and left out (an empty CSV field, no .npy file); the
    // energy is defined, and zero.
    let mechanics = sim.scene.has_mechanics();
    let mut csv = String::from("t,msd,q,energy_per_cell\n");
    for s in &sim.samples {
        // `{:?}`: the shortest text that reads back to the same f64, with a
        // decimal point, so that a column of zeros still reads as floats.
        let q = if mechanics {
            format!("{:?}", s.q)
        } else {
            String::new()
        };
        csv.push_str(&format!("{:?},{:?},{q},{:?}\n", s.t, s.msd, s.energy));
    }
    write_atomic(&out.join("msd.csv"), csv.as_bytes())?;
    // Per-cell outputs in the scene's numbering (run.resort_every renumbers).
    let c = &sim.tissue.cells;
    let n = c.x.len();
    let column = |col: &[f64]| npy_f64(&[n], &sim.in_scene_order(col));
    let (x, y) = (sim.in_scene_order(&c.x), sim.in_scene_order(&c.y));
    let positions: Vec<f64> = x.iter().zip(y.iter()).flat_map(|(&x, &y)| [x, y]).collect();
    write_atomic(&out.join("positions.npy"), &npy_f64(&[n, 2], &positions)?)?;
    write_atomic(&out.join("p0.npy"), &column(&c.p0)?)?;
    if mechanics {
        write_atomic(&out.join("area.npy"), &column(&c.area)?)?;
        write_atomic(&out.join("perimeter.npy"), &column(&c.perimeter)?)?;
    }
    write_atomic(&out.join("theta.npy"), &column(&sim.motion.theta)?)?;
    if let Some(obs) = &sim.observers {
        let mut csv = String::from(crate::simulation::Row::HEADER);
        csv.push('\n');
        for r in &sim.observed.rows {
            csv.push_str(&r.csv());
            csv.push('\n');
        }
        write_atomic(&out.join("observables.csv"), csv.as_bytes())?;
        let labels = |k: usize| npy_i32(&crate::simulation::scene_labels(&sim.ids, &obs.labels[k]));
        write_atomic(&out.join("cluster_pref.npy"), &labels(0)?)?;
        write_atomic(&out.join("cluster_shape.npy"), &labels(1)?)?;
    }
    Ok(())
}

/// A progress bar on a terminal, a line per 10% otherwise; counts steps as the
/// scene states them (relaxation, then production). Never fails: a closed stderr
/// must not stop a run.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    on: bool,
    relax: u64,
    steps: u64,
    last_decile: u64,
}

impl Progress {
    fn new(on: bool, sim: &Simulation) -> Self {
        let (relax, steps) = (sim.scene.run.relax_steps, sim.scene.run.steps);
        let total = relax + steps;
        let bar = (on && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {msg}  {per_sec}  ETA {eta}")
                    .expect("valid template"),
            );
            b
        });
        let p = Self {
            bar,
            on,
            relax,
            steps,
            last_decile: sim.step.min(total) * 10 / total.max(1),
        };
        if let Some(b) = &p.bar {
            b.set_position(sim.step.min(total));
            b.set_message(p.phase(sim.step));
        }
        p
    }

    fn phase(&self, at: u64) -> String {
        if at < self.relax {
            format!("relaxation step {at} of {}", self.relax)
        } else {
            format!(
                "production step {} of {}",
                (at - self.relax).min(self.steps),
                self.steps
            )
        }
    }

    fn update(&mut self, at: u64) {
        let total = self.relax + self.steps;
        if let Some(b) = &self.bar {
            b.set_position(at.min(total));
            b.set_message(self.phase(at));
        } else if self.on {
            let decile = at.min(total) * 10 / total.max(1);
            if decile > self.last_decile {
                self.last_decile = decile;
                // Of the whole run, relaxation included: the phase says where.
                let line = format!(
                    "confluent: {}% of the run: {}\n",
                    decile * 10,
                    self.phase(at)
                );
                let _ = std::io::stderr().write_all(line.as_bytes());
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
