//! Argument parsing and the only code that prints.

use crate::config::Scene;
use crate::io::{fmt_f64, parse_point_file};
use crate::output::write_atomic;
use crate::reproduce::{ReproduceOptions, Scale};
use crate::run::{Outcome, RunOptions};
use crate::sweep::{Sweep, SweepOptions};
use anyhow::{Context, Result, bail};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use confluent_core::Moduli;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Self-Propelled Voronoi tissue simulator: runs one scene (`run`) or a sweep of
/// them (`sweep`, `merge`), computes the areas, perimeters and forces of a
/// configuration (`forces`), or measures what a step costs here (`bench`).
#[derive(Parser, Debug)]
#[command(name = "confluent", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Runs one simulation: relaxation, then production with MSD sampling.
    ///
    /// With no SCENE it runs the built-in default scene (substrate disorder,
    /// N = 1024, about half a minute). Writes scene.toml, summary.json, msd.csv,
    /// positions.npy, p0.npy, area.npy, perimeter.npy, theta.npy and
    /// checkpoint.json to --out (with observe.rigidity also observables.csv,
    /// cluster_pref.npy and cluster_shape.npy; failed.json if the run fails).
    Run {
        /// Scene file (TOML), or `-` for standard input; keys not given take their
        /// defaults.
        scene: Option<PathBuf>,
        /// Override a scene key, e.g. `--set tissue.cells=256` (repeatable, each key
        /// once).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output directory (new or empty, or a run of ours to --resume or --force).
        #[arg(long, default_value = "confluent-run")]
        out: PathBuf,
        /// Continue the run in --out from its checkpoint (a finished run: nothing to
        /// do). With SCENE or --set, start that scene's run if --out holds none:
        /// the same command starts the run and resumes it. (--set without SCENE
        /// applies to the scene --out holds, if any.)
        #[arg(long)]
        resume: bool,
        /// Replace a failed or unfinished run in --out (never a finished one). With
        /// no SCENE, its own scene starts again, with any --set on top.
        #[arg(long, conflicts_with = "resume")]
        force: bool,
        /// No progress output.
        #[arg(short, long)]
        quiet: bool,
        /// Print the resolved scene (with --resume: the checkpoint's) as TOML and exit.
        #[arg(long)]
        print_scene: bool,
        /// Threads to split each step over: the same results bit for bit with any
        /// number. Default: every core from 16384 cells, one below.
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..=64))]
        threads: Option<u16>,
    },
    /// Runs a sweep: a scene file with a [sweep] table of axes, one run per point
    /// and sample, each in its own folder under --out.
    ///
    /// The runs are the Cartesian product of the axes in file order (the last varies
    /// fastest) times `samples` (run.index = 0..samples). Finished runs are skipped and
    /// unfinished ones resumed, so a killed or resubmitted sweep finishes with nothing
    /// lost and nothing done twice. Without --shard, the table of all runs is written
    /// to --out/table.csv at the end (`confluent merge` makes it from shards).
    Sweep {
        /// Sweep file (TOML): scene tables plus [sweep].
        sweep: PathBuf,
        /// Override a scene key for every run (not a swept key).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// The sweep's folder.
        #[arg(long)]
        out: PathBuf,
        /// Runs at once (default: the number of cores); each run is single-threaded.
        #[arg(long)]
        jobs: Option<usize>,
        /// Run shard K of M (0 <= K < M), shards balanced by cost.
        #[arg(long, value_name = "K/M")]
        shard: Option<String>,
        /// List the runs and their cost, with a time estimate; write nothing.
        #[arg(long)]
        dry_run: bool,
        /// Allow more than 100000 runs.
        #[arg(long)]
        yes: bool,
        /// Write --out/sweep.sbatch (a SLURM job array, one task per shard) and
        /// --out/merge.sbatch, with --out/submit.sh to submit both; submit nothing.
        #[arg(long, conflicts_with_all = ["shard", "dry_run"])]
        slurm: bool,
        /// Shards of the SLURM job array (default: from the estimated cost, about an
        /// hour each).
        #[arg(long, requires = "slurm")]
        shards: Option<usize>,
        /// Time limit of each shard, as SLURM writes it (default: from the estimate).
        #[arg(long, requires = "slurm", value_name = "T")]
        time_per_shard: Option<String>,
        /// No progress output.
        #[arg(short, long)]
        quiet: bool,
    },
    /// Merges sweep folders (one sweep, possibly in several folders, one per shard)
    /// into one CSV table, one row per run.
    Merge {
        /// Sweep folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Analyses merged sweep tables: per parameter point D with its standard error
    /// over samples, D/D*, q, f_r predicted and measured, phi and chi (bootstrap
    /// error), tension; per family the collapse's p0*, the chi peak f_r* and its
    /// extrapolation in N, beta and the onset line. Writes DIR/points.csv,
    /// collapse.csv, percolation.csv, onset.csv and analysis.json.
    Analyze {
        /// Tables written by `confluent merge` (or a sweep's table.csv).
        #[arg(required = true)]
        tables: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// The range of the collapse's p0* search: LOW,HIGH.
        #[arg(long, value_delimiter = ',', default_values_t = [3.70, 3.90], allow_negative_numbers = true)]
        p0_range: Vec<f64>,
        /// The percolation threshold f_r* for the onset lines (default: the peak of
        /// chi in the tables, which needs `observe.rigidity`).
        #[arg(long)]
        fr_star: Option<f64>,
    },
    /// Regenerates a figure of the study: runs or resumes its sweeps (into
    /// OUT/sweeps/SCALE/), merges, analyses and draws (into OUT/FIGURE/SCALE/:
    /// analysis/, figures/, caption.md saying what the scale cut).
    Reproduce {
        /// The figure (`--list` names them).
        #[arg(required_unless_present = "list")]
        figure: Option<String>,
        /// List the figures, one name per line.
        #[arg(long, conflicts_with = "figure")]
        list: bool,
        /// smoke: under a minute, tiny; quick: about half an hour on 2 cores; full:
        /// the paper's protocol (prints its cost; --slurm writes the cluster jobs,
        /// --yes runs it here).
        #[arg(long, value_enum, default_value_t = Scale::Quick)]
        scale: Scale,
        /// The folder under which FIGURE/SCALE/ goes.
        #[arg(long, default_value = "reproduce")]
        out: PathBuf,
        /// Run a full-scale figure on this machine.
        #[arg(long)]
        yes: bool,
        /// Write the SLURM jobs of a full-scale figure's sweeps.
        #[arg(long, conflicts_with = "yes")]
        slurm: bool,
        /// Runs at once (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// No progress output.
        #[arg(short, long)]
        quiet: bool,
    },
    /// Draws the Voronoi cells of every frame of RUN_DIR/trajectory.gsd (a run with
    /// output.trajectory_every), coloured as asked and with the time, as an animated GIF.
    Movie {
        /// The run's folder.
        run: PathBuf,
        /// What colours the cells: p0 and rigidity need those trajectory fields
        /// (output.trajectory_fields: p0; cluster_shape or cluster_pref).
        #[arg(long, value_enum, default_value_t = crate::movie::Color::P0)]
        color: crate::movie::Color,
        /// The GIF to write.
        #[arg(long, default_value = "movie.gif")]
        out: PathBuf,
    },
    /// Draws the figures of a run folder (PNG and SVG): the MSD with its fit,
    /// q(t), the final tissue coloured by p0 and, with the observers on, by
    /// rigidity. An unfinished run is drawn from its checkpoint.
    Plot {
        /// The run's folder (written by `confluent run`).
        run_dir: PathBuf,
        /// Output folder (default: RUN_DIR/plots).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Draw only frame K of RUN_DIR/trajectory.gsd (a run with
        /// output.trajectory_every), as frame_K.png and .svg.
        #[arg(long, value_name = "K")]
        frame: Option<u64>,
        /// What colours the frame's cells (with --frame).
        #[arg(long, value_enum, default_value_t = crate::movie::Color::P0, requires = "frame")]
        color: crate::movie::Color,
    },
    /// Measures what a step costs on this machine: ns per cell-step of the whole
    /// step and of each of its stages, for each N, on one thread unless --threads.
    ///
    /// For each N the scene (with tissue.cells = N) is built and relaxed as a run
    /// relaxes it (run.relax_steps; this start-up takes most of the command's time,
    /// and --set run.relax_steps=2000 shortens it), then warmed up for a tenth of the
    /// timed steps; none of this is timed. Then the timed steps, in 5 blocks, alternate
    /// whole steps (`step`) with steps timed stage by stage on the same trajectory:
    /// `shape` (p0 from the substrate; substrate scenes only), `mesh` (the filtered
    /// mesh update and the geometry, rebuilds included), `forces` and `move`
    /// (propulsion, noise, the move). Each cell of the table is the median block
    /// [fastest-slowest]; the parts add up to about `step`. Below: the timed steps,
    /// the flips per step and the rebuilds while timing (a rebuild costs about a dozen
    /// steps), and the start-up's seconds. The header names the build (version,
    /// commit, the CPU features it was compiled for) and the machine (CPU model,
    /// load average: a busy machine is slower).
    Bench {
        /// Scene file (TOML), or `-` for standard input (default: the built-in default
        /// scene, as `confluent run` without SCENE).
        scene: Option<PathBuf>,
        /// Override a scene key, as in `confluent run` (not tissue.cells: --cells
        /// gives N).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// The tissue sizes N, comma-separated.
        #[arg(long, value_name = "N,...", value_delimiter = ',', default_values_t = [1024, 4096, 16384, 65536])]
        cells: Vec<usize>,
        /// Timed steps per N, rounded up to a multiple of 10 (default: about 2e7
        /// cell-steps, at least 20: a second or two per N).
        #[arg(long)]
        steps: Option<u64>,
        /// Also write the table's rows to FILE as CSV: cells, stage,
        /// ns_per_cell_step (the median), low, high, steps, flips_per_step, rebuilds,
        /// recoveries, serial_fallbacks. Checked before the first N is timed.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// No progress output.
        #[arg(short, long)]
        quiet: bool,
        /// Threads each step is split over (the same trajectory with any number).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
        threads: u16,
    },
    /// Voronoi areas, perimeters and SPV forces of the cells in FILE.
    ///
    /// FILE (or `-` for stdin): `#` comment lines; a header `N Lx [Ly]`; then N lines
    /// `x y p0`, p0 the shape index (preferred perimeter p0 sqrt(a0)). Prints N lines
    /// `area perimeter fx fy` (shortest round-trip decimals), then `# E <total energy>`.
    Forces {
        /// Input file, or `-` for standard input.
        file: PathBuf,
        /// Area modulus K_A.
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        ka: f64,
        /// Perimeter modulus K_P.
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        kp: f64,
        /// Preferred area A_0.
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        a0: f64,
    },
}

/// The scene keys and their defaults, for `run --help`.
fn keys_help() -> String {
    let mut s = String::from(
        "Scene keys (for a SCENE file's tables and --set), with their defaults; some defaults\n\
         follow from other keys (see the README), and --print-scene shows the resolved scene:\n\n",
    );
    s.push_str(&Scene::default().to_toml());
    s
}

/// Writes to stderr, ignoring failure: a closed stderr must not stop a run.
pub fn say(line: &str) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// Runs the command line; returns the process exit code.
pub fn main() -> std::process::ExitCode {
    let command = Cli::command().mut_subcommand("run", |c| c.after_long_help(keys_help()));
    let cli = match Cli::from_arg_matches(&command.get_matches()) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // Not an error: the work is kept, and the status is the signal's.
        Err(e) => match crate::interrupt::of(&e) {
            Some(by) => {
                // The outermost context says what stopped, and where its work is.
                let what = e.to_string();
                if what.contains(&by.to_string()) {
                    say(&format!("confluent: {what}"));
                } else {
                    say(&format!("confluent: {what}: {by}"));
                }
                std::process::ExitCode::from(by.exit_code())
            }
            None => {
                say(&format!("confluent: error: {e:#}"));
                std::process::ExitCode::FAILURE
            }
        },
    }
}

fn read_input(path: &Path) -> Result<String> {
    if path.as_os_str() == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .context("reading standard input")?;
        Ok(s)
    } else {
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
    }
}

/// The text of a scene file (none: the built-in default scene, empty text).
fn scene_text(path: Option<&Path>) -> Result<String> {
    path.map_or(Ok(String::new()), read_input)
}

/// The scene a run folder `out` holds, as a base for `--set` ([`crate::config::as_base`]),
/// or `None` if it holds none.
fn own_scene(out: &Path) -> Result<Option<(PathBuf, String)>> {
    let path = out.join(crate::run::SCENE);
    if !path.is_file() {
        return Ok(None);
    }
    let text = read_input(&path)?;
    // Text that is not a scene is reported, with its path, where it is loaded.
    let base = crate::config::as_base(&text).unwrap_or(text);
    Ok(Some((path, base)))
}

/// The scene of `text` (read from `path`) with `groups` of overrides; an error says
/// where the scene came from.
fn load_scene(
    path: Option<&Path>,
    text: &str,
    groups: &[(&'static str, &[String])],
) -> Result<Scene> {
    Scene::with_overrides_from(text, groups).with_context(|| match path {
        Some(p) if p.as_os_str() == "-" => "in the scene from standard input".into(),
        Some(p) => format!("in {}", p.display()),
        None => "in the scene".to_string(),
    })
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Bench {
            scene,
            set,
            cells,
            steps,
            csv,
            quiet,
            threads,
        } => bench(
            scene.as_deref(),
            &set,
            &cells,
            steps,
            csv.as_deref(),
            quiet,
            threads.into(),
        ),
        Command::Forces { file, ka, kp, a0 } => forces(&file, ka, kp, a0),
        Command::Movie { run, color, out } => {
            let frames = crate::movie::movie(&run, color, &out)?;
            let _ = writeln!(std::io::stdout(), "{frames} frames -> {}", out.display());
            Ok(())
        }
        Command::Plot {
            run_dir,
            out,
            frame: Some(k),
            color,
        } => {
            let dir = out.unwrap_or_else(|| run_dir.join(crate::run::PLOTS));
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let written = crate::movie::still(&run_dir, k, color, &dir.join(format!("frame_{k}")))?;
            let lines: String = written
                .iter()
                .map(|p| format!("{}\n", p.display()))
                .collect();
            let _ = std::io::stdout().lock().write_all(lines.as_bytes());
            Ok(())
        }
        Command::Plot {
            run_dir,
            out,
            frame: None,
            ..
        } => {
            let plots = crate::plot::run::plot_run(&run_dir, out.as_deref())?;
            for s in &plots.skipped {
                say(&format!("confluent: not drawn: {s}"));
            }
            let lines: String = plots
                .written
                .iter()
                .map(|p| format!("{}\n", p.display()))
                .collect();
            // The figures are written; a closed stdout loses nothing.
            let _ = std::io::stdout().lock().write_all(lines.as_bytes());
            Ok(())
        }
        Command::Sweep {
            sweep,
            set,
            out,
            jobs,
            shard,
            dry_run,
            yes,
            slurm,
            shards,
            time_per_shard,
            quiet,
        } => {
            let text = read_input(&sweep)?;
            let expanded = Sweep::parse(&text, &set, yes)
                .with_context(|| format!("in {}", sweep.display()))?;
            let jobs = match jobs {
                Some(0) => bail!("--jobs 0: give at least 1"),
                Some(j) => j,
                None => std::thread::available_parallelism().map_or(1, |n| n.get()),
            };
            let shard = match shard {
                Some(s) => parse_shard(&s)?,
                None => (0, 1),
            };
            if dry_run {
                // Read only: the folder a real run would refuse is refused here too.
                crate::sweep::check_folder(&out, &expanded)?;
                return dry_run_report(&expanded, jobs, shard);
            }
            if slurm {
                let line = crate::cluster::write_slurm(
                    &expanded,
                    &text,
                    &set,
                    &out,
                    shards,
                    time_per_shard.as_deref(),
                )?;
                let _ = writeln!(std::io::stdout(), "{line}");
                return Ok(());
            }
            let opts = SweepOptions {
                out: out.clone(),
                jobs,
                shard,
                progress: !quiet,
            };
            crate::interrupt::install()?;
            let report = crate::sweep::execute(&expanded, &opts)?;
            let mut line = format!(
                "{} runs: {} ran, {} resumed, {} already finished, {} failed -> {}",
                report.runs,
                report.started,
                report.resumed,
                report.skipped,
                report.failed.len(),
                out.display()
            );
            if let Some(by) = report.interrupted {
                let _ = writeln!(std::io::stdout(), "{line} (interrupted by {})", by.name());
                for (f, e) in &report.failed {
                    say(&format!("confluent: failed: {}: {e}", f.display()));
                }
                for (f, at) in &report.stopped {
                    say(&format!("confluent: stopped at step {at}: {}", f.display()));
                }
                let left = report.runs
                    - report.started
                    - report.resumed
                    - report.skipped
                    - report.failed.len();
                return Err(anyhow::Error::new(by).context(format!(
                    "the sweep in {} was {by}: {} stopped at a checkpoint, {left} of {} runs are left; the same command resumes the sweep",
                    out.display(),
                    match report.stopped.len() {
                        1 => "1 run".to_string(),
                        k => format!("{k} runs"),
                    },
                    report.runs
                )));
            }
            if shard.1 == 1 {
                let merged = crate::sweep::merge(std::slice::from_ref(&out))?;
                write_atomic(&out.join("table.csv"), merged.csv.as_bytes())?;
                line.push_str(&format!(" (table: {})", out.join("table.csv").display()));
            }
            let _ = writeln!(std::io::stdout(), "{line}");
            if !report.failed.is_empty() {
                for (f, e) in &report.failed {
                    say(&format!("confluent: failed: {}: {e}", f.display()));
                }
                bail!(
                    "{} of {} runs failed (each named above, with why)",
                    report.failed.len(),
                    report.runs
                );
            }
            Ok(())
        }
        Command::Analyze {
            tables,
            out,
            p0_range,
            fr_star,
        } => {
            let paths: Vec<&Path> = tables.iter().map(PathBuf::as_path).collect();
            let [lo, hi] = p0_range[..] else {
                bail!(
                    "--p0-range: give two numbers LOW,HIGH (got {})",
                    p0_range.len()
                );
            };
            let opts = crate::analyze::Options {
                p0_range: (lo, hi),
                fr_star,
                ..Default::default()
            };
            let a = crate::analyze::analyze(&paths, &opts)?;
            a.write(&out)?;
            for n in &a.notes {
                say(&format!("confluent: {n}"));
            }
            let _ = writeln!(
                std::io::stdout(),
                "{} points -> {}",
                a.points.len(),
                out.display()
            );
            Ok(())
        }
        Command::Reproduce {
            figure,
            list,
            scale,
            out,
            yes,
            slurm,
            jobs,
            quiet,
        } => {
            if list {
                let mut o = std::io::stdout().lock();
                for f in crate::reproduce::figures() {
                    let _ = writeln!(o, "{}", f.name);
                }
                return Ok(());
            }
            let fig = crate::reproduce::figure(figure.as_deref().expect("clap requires it"))?;
            let opts = ReproduceOptions {
                scale,
                out,
                yes,
                slurm,
                jobs: jobs
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
                progress: !quiet,
            };
            crate::reproduce::check(&opts)?;
            crate::interrupt::install()?;
            let Some(done) = crate::reproduce::reproduce(&fig, &opts, &say)? else {
                return Ok(());
            };
            for f in &done.failed {
                say(&format!("confluent: a run failed: {f}"));
            }
            for n in &done.notes {
                say(&format!("confluent: {n}"));
            }
            let mut o = std::io::stdout().lock();
            for i in &done.images {
                let _ = writeln!(o, "{}", i.display());
            }
            let _ = writeln!(o, "{} -> {}", fig.name, done.folder.display());
            if !done.failed.is_empty() {
                bail!(
                    "{} runs failed (listed above); the figure is drawn from the others",
                    done.failed.len()
                );
            }
            Ok(())
        }
        Command::Merge { dirs, out } => {
            let merged = crate::sweep::merge(&dirs)?;
            for (folder, status) in &merged.problems {
                say(&format!("confluent: {status}: {folder}"));
            }
            match out {
                Some(path) => write_atomic(&path, merged.csv.as_bytes())?,
                None => {
                    let mut o = std::io::stdout().lock();
                    o.write_all(merged.csv.as_bytes())
                        .and_then(|()| o.flush())
                        .context("writing standard output")?;
                }
            }
            if !merged.problems.is_empty() {
                let n = merged.problems.len();
                say(&format!(
                    "confluent: {n} {} not finished (their rows have no results)",
                    if n == 1 { "run is" } else { "runs are" }
                ));
            }
            Ok(())
        }
        Command::Run {
            scene,
            set,
            out,
            resume,
            force,
            quiet,
            print_scene,
            threads,
        } => {
            // --resume with a scene: the same command starts the run or
            // continues it (a job SLURM requeues), as a sweep's does; a run
            // already in the folder must be of that scene.
            let (mut resume, mut force) = (resume, force);
            // Without SCENE, --force and --resume take --set on top of the
            // folder's own scene, not the defaults: the keys given are then the
            // only ones that change.
            let own = if scene.is_none() && (force || (resume && !set.is_empty())) {
                own_scene(&out)?
            } else {
                None
            };
            let (path, text) = match &own {
                Some((path, text)) => (Some(path.as_path()), text.clone()),
                None => (scene.as_deref(), scene_text(scene.as_deref())?),
            };
            let given = if resume && (scene.is_some() || !set.is_empty()) {
                let given = load_scene(path, &text, &[("--set", &set)])?;
                match crate::run::inspect(&out)? {
                    crate::run::Folder::Empty => resume = false,
                    // Killed before its first checkpoint: nothing to continue
                    // and nothing to lose, so this scene's run starts again.
                    crate::run::Folder::Unfinished(crate::run::Saved::Nothing) => {
                        let path = out.join(crate::run::SCENE);
                        let text = read_input(&path)?;
                        let theirs = load_scene(Some(&path), &text, &[])?;
                        same_scene(&out, &theirs, &given)?;
                        (resume, force) = (false, true);
                    }
                    // A folder that holds no readable run is explained by run().
                    _ => {
                        if let Ok(theirs) = crate::run::checkpoint_scene(&out) {
                            same_scene(&out, &theirs, &given)?;
                        }
                    }
                }
                Some(given)
            } else {
                None
            };
            let scene = if let Some(given) = given {
                Some(given)
            } else if resume {
                // run() explains a folder it cannot resume; only printing needs
                // the checkpoint's scene here.
                print_scene
                    .then(|| crate::run::checkpoint_scene(&out))
                    .transpose()
                    .with_context(|| {
                        format!(
                            "{} holds no checkpoint to print the scene of",
                            out.display()
                        )
                    })?
            } else {
                if force
                    && !quiet
                    && !print_scene
                    && let Some((path, _)) = &own
                {
                    say(&format!(
                        "confluent: --force with no SCENE starts again the scene in {}{}",
                        path.display(),
                        if set.is_empty() {
                            ""
                        } else {
                            ", with the --set keys"
                        }
                    ));
                }
                Some(load_scene(path, &text, &[("--set", &set)])?)
            };
            if print_scene {
                let text = scene.map(|s| s.to_toml()).unwrap_or_default();
                let mut o = std::io::stdout().lock();
                o.write_all(text.as_bytes())
                    .and_then(|()| o.flush())
                    .context("writing standard output")?;
                return Ok(());
            }
            if !resume && let Some(sc) = &scene {
                for w in sc.warnings() {
                    say(&format!("confluent: warning: {w}"));
                }
                let need = sc.memory_estimate();
                if let Some(w) = available_memory().and_then(|a| memory_warning(need, a)) {
                    say(&format!(
                        "confluent: warning: tissue.cells = {}: {w}",
                        sc.tissue.cells
                    ));
                }
            }
            if let Some(w) = threads.and_then(|t| too_many_threads(t.into())) {
                say(&w);
            }
            let opts = RunOptions {
                out: out.clone(),
                resume,
                force,
                progress: !quiet,
                threads: threads.map(usize::from),
            };
            crate::interrupt::install()?;
            let line = match crate::run::run(scene.unwrap_or_default(), &opts)? {
                Outcome::Ran(s) => {
                    for w in &s.warnings {
                        say(&format!("confluent: warning: {w}"));
                    }
                    format!(
                        "D = {:.6e} ± {:.2e} (fit; a lower bound)   q = {}   steps/s x cells = {:.3e}   ({:.1} s)   -> {}",
                        s.d,
                        s.d_stderr,
                        s.q_mean.map_or("n/a".to_string(), |q| format!("{q:.4}")),
                        s.cell_steps_per_second,
                        s.wall_seconds,
                        out.display()
                    )
                }
                Outcome::AlreadyFinished(s) => format!(
                    "the run in {} is finished (D = {}): nothing to do",
                    out.display(),
                    s.get("D").map_or("?".into(), |d| d.to_string())
                ),
                Outcome::Interrupted { at, phase, by } => {
                    return Err(anyhow::Error::new(by).context(format!(
                        "the run in {0} was {by} at step {at} ({phase}): its checkpoint holds that step, and `confluent run --out {0} --resume` continues it",
                        out.display()
                    )));
                }
            };
            // The run is written; a closed stdout loses nothing.
            let _ = writeln!(std::io::stdout(), "{line}");
            Ok(())
        }
    }
}

/// Refuses `--resume` with a scene `given` for the run in `out` of another
/// scene (`theirs`, its checkpoint's), naming the keys that differ.
fn same_scene(out: &Path, theirs: &Scene, given: &Scene) -> Result<()> {
    let table = |s: &Scene| -> toml::Table { s.to_toml().parse().expect("a scene's TOML parses") };
    // A key only the given scene has is one an older confluent did not write.
    let changes: Vec<crate::config::KeyChange> =
        crate::config::key_changes(&table(theirs), &table(given))
            .into_iter()
            .filter(|c| !matches!(c, crate::config::KeyChange::Added { .. }))
            .collect();
    if changes.is_empty() {
        return Ok(());
    }
    let (changes, followed) = crate::config::without_followers(changes);
    bail!(
        "{} holds a run of another scene ({}; the given value, then the run's{}): --resume with a scene continues only that scene's run; give no SCENE and no --set to continue it as it is, or choose another --out",
        out.display(),
        crate::config::first_changes(&changes),
        if followed {
            "; and the defaults that follow it"
        } else {
            ""
        }
    )
}

/// A warning when `--threads` asks for more threads than cores: the step's
/// workers spin between calls, and spinning on a shared core slows it down (3
/// threads on 2 cores took twice one thread's time).
fn too_many_threads(threads: usize) -> Option<String> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (threads > cores).then(|| {
        format!(
            "confluent: warning: --threads {threads} is more than this machine's {cores} cores: the threads will wait on each other; give at most {cores}"
        )
    })
}

/// `confluent bench`: every N's scene is built and checked before the first is
/// measured, so a bad value fails at once rather than after minutes of measuring.
fn bench(
    path: Option<&Path>,
    set: &[String],
    cells: &[usize],
    steps: Option<u64>,
    csv: Option<&Path>,
    quiet: bool,
    threads: usize,
) -> Result<()> {
    if let Some(s) = set
        .iter()
        .find(|s| s.split('=').next().map(str::trim) == Some("tissue.cells"))
    {
        bail!("--set `{s}`: the bench takes N from --cells (e.g. --cells 256,1024)");
    }
    if let Some(w) = too_many_threads(threads) {
        say(&w);
    }
    let opts = crate::bench::BenchOptions {
        steps,
        warmup: None,
        threads,
    };
    opts.check().context("--steps")?;
    let text = scene_text(path)?;
    let scenes = cells
        .iter()
        .map(|n| {
            let n = [format!("tissue.cells={n}")];
            load_scene(path, &text, &[("--set", set), ("--cells", &n)])
        })
        .collect::<Result<Vec<_>>>()?;
    let Some(first) = scenes.first() else {
        bail!("--cells: give at least one N");
    };
    for w in first.warnings() {
        say(&format!("confluent: warning: {w}"));
    }
    // A CSV that could not be written would lose the whole bench: its folder is
    // tried before the first N is timed.
    if let Some(path) = csv {
        crate::output::check_writable(path).context("--csv")?;
    }
    // The machine as it was before the bench loaded it.
    let host = crate::bench::Host::current();
    let mut rows = Vec::with_capacity(scenes.len());
    for sc in &scenes {
        let n = sc.tissue.cells;
        if !quiet {
            say(&format!(
                "confluent: N = {n}: relaxing {} steps, warming up {}, timing {}",
                sc.run.relax_steps,
                opts.warmup_steps(n),
                opts.timed_steps(n)
            ));
        }
        rows.push(crate::bench::measure(sc, &opts).with_context(|| format!("N = {n}"))?);
    }
    // The table first: it is on the screen even if the CSV fails after all.
    let table = crate::bench::table(&host, first, &rows);
    let mut o = std::io::stdout().lock();
    o.write_all(table.as_bytes())
        .and_then(|()| o.flush())
        .context("writing standard output")?;
    if let Some(path) = csv {
        write_atomic(path, crate::bench::csv(&rows).as_bytes())?;
    }
    Ok(())
}

/// The memory this machine has available now, in bytes (Linux's
/// `MemAvailable`), if it says.
fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// A warning if a run needing about `need` bytes will not fit in `available`.
fn memory_warning(need: f64, available: f64) -> Option<String> {
    (need > available).then(|| {
        format!(
            "the run needs about {:.1} GB of memory and this machine has {:.1} GB available: it will likely fail for want of memory",
            need / 1e9,
            available / 1e9
        )
    })
}

fn forces(file: &Path, ka: f64, kp: f64, a0: f64) -> Result<()> {
    let names = crate::forces::Names::File {
        name: &file.display().to_string(),
        lines: &[],
    };
    let moduli = crate::forces::moduli(ka, kp, a0, names)?;
    let text = read_input(file)?;
    let report = forces_report(&text, &file.display().to_string(), moduli)?;
    let mut out = std::io::stdout().lock();
    out.write_all(report.as_bytes())
        .and_then(|()| out.flush())
        .context("writing standard output")
}

/// The `forces` output for input `text` (named `name` in error messages).
pub fn forces_report(text: &str, name: &str, moduli: Moduli) -> Result<String> {
    let input = parse_point_file(text).with_context(|| format!("in {name}"))?;
    let names = crate::forces::Names::File {
        name,
        lines: &input.lines,
    };
    let f = crate::forces::compute(input.bx, input.x, input.y, input.p0, moduli, names)?;
    let mut out = String::with_capacity(80 * f.area.len());
    for i in 0..f.area.len() {
        out.push_str(&format!(
            "{} {} {} {}\n",
            fmt_f64(f.area[i]),
            fmt_f64(f.perimeter[i]),
            fmt_f64(f.fx[i]),
            fmt_f64(f.fy[i])
        ));
    }
    out.push_str(&format!("# E {}\n", fmt_f64(f.energy)));
    Ok(out)
}

/// `K/M` with `0 <= K < M`.
fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let parsed = s
        .split_once('/')
        .and_then(|(k, m)| Some((k.trim().parse().ok()?, m.trim().parse().ok()?)));
    match parsed {
        Some((k, m)) if k < m => Ok((k, m)),
        _ => bail!("--shard `{s}`: expected K/M with 0 <= K < M, e.g. 0/4"),
    }
}

/// The runs, their cost, and a time estimate from a short calibration of each kind
/// of scene in the sweep.
fn dry_run_report(sweep: &Sweep, jobs: usize, (k, m): (usize, usize)) -> Result<()> {
    let mine = sweep.shard(k, m);
    let mut o = String::new();
    for &i in &mine {
        let r = &sweep.runs[i];
        let params: Vec<String> = r.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
        o.push_str(&format!("{}\t{}\n", r.folder.display(), params.join(" ")));
    }
    let cost: u64 = mine.iter().map(|&i| sweep.runs[i].cost()).sum();
    let seconds = crate::cluster::estimate_seconds(sweep, &mine)?;
    // Runs at once: no more than the runs, nor than this machine's cores.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let parallel = jobs.min(mine.len().max(1)).min(cores);
    let part = if m > 1 {
        format!(" (shard {k} of {m})")
    } else {
        String::new()
    };
    o.push_str(&format!(
        "# {} runs{part}, {:.3e} cell-steps: about {} on one core, {} with --jobs {jobs}\n",
        mine.len(),
        cost as f64,
        crate::cluster::duration(seconds),
        crate::cluster::duration(seconds / parallel as f64),
    ));
    let mut out = std::io::stdout().lock();
    out.write_all(o.as_bytes())
        .and_then(|()| out.flush())
        .context("writing standard output")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run that will not fit is warned of before it starts, with both sizes;
    /// one that fits is not.
    #[test]
    fn a_run_too_large_for_the_memory_is_warned_of() {
        let at = |cells: usize| {
            let sets = [format!("tissue.cells={cells}")];
            crate::config::Scene::with_overrides("", &sets)
                .unwrap()
                .memory_estimate()
        };
        // The measured peak at 10^6 cells was 751 MB.
        assert!((at(1_000_000) - 7.5e8).abs() < 1e7, "{}", at(1_000_000));
        let w = memory_warning(at(1 << 26), 24e9).expect("50 GB in 24 does not fit");
        assert!(
            w.contains("50.3 GB") && w.contains("24.0 GB available"),
            "{w}"
        );
        assert!(memory_warning(at(1 << 20), 24e9).is_none());
        assert!(available_memory().is_none_or(|a| a > 0.0));
    }
}
