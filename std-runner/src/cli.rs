//! Argument parsing and the only code that prints.

use crate::config::Scene;
use crate::io::{fmt_f64, parse_point_file};
use crate::run::{Outcome, RunOptions};
use crate::tissue::Tissue;
use anyhow::{Context, Result, bail};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use confluent_core::{MeshError, Moduli};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Self-Propelled Voronoi tissue simulator: runs one scene (`run`), or computes the
/// areas, perimeters and forces of a configuration (`forces`).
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
    /// checkpoint.json to --out (failed.json if the run fails).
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
        /// Continue the run in --out from its checkpoint (a finished run: nothing to do).
        #[arg(long)]
        resume: bool,
        /// Replace a failed or unfinished run in --out (never a finished one).
        #[arg(long, conflicts_with = "resume")]
        force: bool,
        /// No progress output.
        #[arg(short, long)]
        quiet: bool,
        /// Print the resolved scene (with --resume: the checkpoint's) as TOML and exit.
        #[arg(long)]
        print_scene: bool,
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
        Err(e) => {
            say(&format!("confluent: error: {e:#}"));
            std::process::ExitCode::FAILURE
        }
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

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Forces { file, ka, kp, a0 } => forces(&file, ka, kp, a0),
        Command::Run {
            scene,
            set,
            out,
            resume,
            force,
            quiet,
            print_scene,
        } => {
            if resume && (scene.is_some() || !set.is_empty()) {
                bail!(
                    "--resume continues the scene stored in the checkpoint: give no SCENE and no --set (to change the scene, start again with --force)"
                );
            }
            let scene = if resume {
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
                let text = match &scene {
                    Some(p) => read_input(p)?,
                    None => String::new(),
                };
                Some(
                    Scene::with_overrides(&text, &set).with_context(|| match &scene {
                        Some(p) if p.as_os_str() == "-" => {
                            "in the scene from standard input".into()
                        }
                        Some(p) => format!("in {}", p.display()),
                        None => "in the scene".to_string(),
                    })?,
                )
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
            }
            let opts = RunOptions {
                out: out.clone(),
                resume,
                force,
                progress: !quiet,
            };
            let line = match crate::run::run(scene.unwrap_or_default(), &opts)? {
                Outcome::Ran(s) => {
                    for w in &s.warnings {
                        say(&format!("confluent: warning: {w}"));
                    }
                    format!(
                        "D = {:.6e} ± {:.2e}   q = {}   steps/s x cells = {:.3e}   ({:.1} s)   -> {}",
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
            };
            // The run is written; a closed stdout loses nothing.
            let _ = writeln!(std::io::stdout(), "{line}");
            Ok(())
        }
    }
}

fn modulus(name: &str, v: f64) -> Result<f64> {
    if !(v.is_finite() && v >= 0.0) {
        bail!("--{name} must be finite and non-negative, got {v}");
    }
    Ok(v)
}

fn forces(file: &Path, ka: f64, kp: f64, a0: f64) -> Result<()> {
    let moduli = Moduli {
        area: modulus("ka", ka)?,
        perimeter: modulus("kp", kp)?,
        preferred_area: modulus("a0", a0)?,
    };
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
    let lines = input.lines.clone();
    let line_of = |c: u32| lines.get(c as usize).copied().unwrap_or(0);
    let mut tissue = Tissue::new(input.bx, input.x, input.y, input.p0, moduli).map_err(|e| match e {
        MeshError::Duplicate { a, b } => anyhow::anyhow!(
            "in {name}: the cells on lines {} and {} coincide (possibly through the periodic boundary)",
            line_of(a),
            line_of(b)
        ),
        MeshError::TooFewCells { cells } => anyhow::anyhow!(
            "in {name}: {cells} cells are too few for a periodic tissue (at least {} needed)",
            confluent_core::mesh::MIN_CELLS
        ),
        MeshError::EdgeTooLong { a, b } => anyhow::anyhow!(
            "in {name}: the cells on lines {} and {} are Delaunay neighbours across half the box or more in x or y, where the periodic images are ambiguous: the cells leave a gap that wide (crowded into part of the box)",
            line_of(a),
            line_of(b)
        ),
        other => anyhow::anyhow!("in {name}: {other}"),
    })?;
    let energy = tissue.evaluate()?;
    // Finite inputs can still overflow (K_A = 1e308, p0 = 1e300): never print that.
    let c = &tissue.cells;
    let bad = (0..tissue.len()).find(|&i| {
        ![c.area[i], c.perimeter[i], c.fx[i], c.fy[i]]
            .iter()
            .all(|v| v.is_finite())
    });
    if let Some(i) = bad.or((!energy.is_finite()).then_some(0)) {
        bail!(
            "in {name}: the energy or the forces overflow double precision (first at the cell on line {}): the moduli (--ka, --kp, --a0) or the p0 column are too large",
            line_of(i as u32)
        );
    }
    let c = &tissue.cells;
    let mut out = String::with_capacity(80 * tissue.len());
    for i in 0..tissue.len() {
        out.push_str(&format!(
            "{} {} {} {}\n",
            fmt_f64(c.area[i]),
            fmt_f64(c.perimeter[i]),
            fmt_f64(c.fx[i]),
            fmt_f64(c.fy[i])
        ));
    }
    out.push_str(&format!("# E {}\n", fmt_f64(energy)));
    Ok(out)
}
