//! Argument parsing and the only code that prints.

use crate::config::Scene;
use crate::io::{fmt_f64, parse_point_file};
use crate::run::RunOptions;
use crate::tissue::Tissue;
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use confluent_core::{MeshError, Moduli};
use std::io::{Read, Write};
use std::path::PathBuf;

/// Self-Propelled Voronoi tissue simulator.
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
    /// checkpoint.json to --out.
    Run {
        /// Scene file (TOML); keys not given take their defaults.
        scene: Option<PathBuf>,
        /// Override a scene key, e.g. `--set tissue.cells=256` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output directory.
        #[arg(long, default_value = "confluent-run")]
        out: PathBuf,
        /// Continue the run in --out from its checkpoint.
        #[arg(long)]
        resume: bool,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
        /// Print the resolved scene as TOML and exit.
        #[arg(long)]
        print_scene: bool,
    },
    /// Voronoi areas, perimeters and SPV forces of the cells in FILE.
    ///
    /// FILE (or `-` for stdin): `#` comment lines; a header `N Lx [Ly]`; then N lines
    /// `x y p0`. Prints N lines `area perimeter fx fy` (full precision), then
    /// `# E <total energy>`.
    Forces {
        /// Input file, or `-` for standard input.
        file: PathBuf,
        /// Area modulus K_A.
        #[arg(long, default_value_t = 1.0)]
        ka: f64,
        /// Perimeter modulus K_P.
        #[arg(long, default_value_t = 1.0)]
        kp: f64,
        /// Preferred area A_0.
        #[arg(long, default_value_t = 1.0)]
        a0: f64,
    },
}

/// Runs the command line; returns the process exit code.
pub fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("confluent: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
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
            quiet,
            print_scene,
        } => {
            if resume && (scene.is_some() || !set.is_empty()) {
                bail!(
                    "--resume continues the scene stored in the checkpoint: give no SCENE and no --set"
                );
            }
            let text = match &scene {
                Some(p) => std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?,
                None => String::new(),
            };
            let scene = Scene::with_overrides(&text, &set).with_context(|| match &scene {
                Some(p) => format!("in {}", p.display()),
                None => "in the default scene".to_string(),
            })?;
            if print_scene {
                print!("{}", scene.to_toml());
                return Ok(());
            }
            let opts = RunOptions {
                out: out.clone(),
                resume,
                progress: !quiet,
            };
            let s = crate::run::run(scene, &opts)?;
            println!(
                "D = {:.6e} ± {:.2e}   q = {}   steps/s x cells = {:.3e}   ({:.1} s)   -> {}",
                s.d,
                s.d_stderr,
                s.q_mean.map_or("n/a".to_string(), |q| format!("{q:.4}")),
                s.cell_steps_per_second,
                s.wall_seconds,
                out.display()
            );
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

fn forces(file: &PathBuf, ka: f64, kp: f64, a0: f64) -> Result<()> {
    let moduli = Moduli {
        area: modulus("ka", ka)?,
        perimeter: modulus("kp", kp)?,
        preferred_area: modulus("a0", a0)?,
    };
    let text = if file.as_os_str() == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .context("reading standard input")?;
        s
    } else {
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?
    };
    let report = forces_report(&text, &file.display().to_string(), moduli)?;
    let mut out = std::io::stdout().lock();
    out.write_all(report.as_bytes())?;
    out.flush()?;
    Ok(())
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
