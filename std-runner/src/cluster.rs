//! Cost estimates and cluster scripts for sweeps: a short calibration per kind of
//! scene, and the SLURM job array that runs a sweep's shards, then merges them.

use crate::config::Scene;
use crate::output::write_atomic;
use crate::simulation::Simulation;
use crate::sweep::Sweep;
use anyhow::{Context, Result, bail};
use std::path::Path;
use std::time::Instant;

/// Steps timed per calibration.
const CALIBRATION_STEPS: u64 = 300;

/// Steps before the timed ones: a random start costs several times a relaxed
/// tissue's step (flips and rebuilds) for its first few hundred steps.
const WARM_UP_STEPS: u64 = 1500;

/// Seconds per cell-step of `scene`, timed on a short run of the same kind (its
/// disorder, moduli and activity) at up to 4096 cells, after a warm-up from its
/// random start.
fn calibrate(scene: &Scene) -> Result<f64> {
    let mut s = scene.clone();
    s.tissue.cells = s.tissue.cells.min(4096);
    s.run.relax_steps = WARM_UP_STEPS;
    s.run.steps = CALIBRATION_STEPS;
    // Sampled and observed as often as the scene asks, within the short run.
    s.run.msd_every = s.run.msd_every.min(CALIBRATION_STEPS / 10);
    s.observe.every = s.observe.every.min(CALIBRATION_STEPS);
    s.run.fit_from_step = 0;
    s.run.checkpoint_every = 0;
    let mut sim = Simulation::new(s.clone()).context("calibrating the time estimate")?;
    let mut hook = |_: &mut confluent_core::CellsMut<'_>| {};
    sim.run_until(WARM_UP_STEPS, &mut hook)?;
    let start = Instant::now();
    sim.run_until(WARM_UP_STEPS + CALIBRATION_STEPS, &mut hook)?;
    Ok(start.elapsed().as_secs_f64() / (CALIBRATION_STEPS as f64 * s.tissue.cells as f64))
}

/// Seconds per cell-step of every run of `sweep`, from one calibration per kind
/// of scene (its disorder, mechanics and activity).
fn rates(sweep: &Sweep) -> Result<Vec<f64>> {
    let mut kinds: Vec<(String, f64)> = Vec::new();
    let mut rates = Vec::with_capacity(sweep.runs.len());
    for run in &sweep.runs {
        let scene = &run.scene;
        let kind = format!(
            "{:?} {} {} {}",
            scene.disorder.kind,
            scene.has_mechanics(),
            scene.motility.v0 == 0.0,
            scene.motility.rotational_diffusion == 0.0
        );
        let rate = match kinds.iter().find(|(k, _)| *k == kind) {
            Some(&(_, r)) => r,
            None => {
                let r = calibrate(scene)?;
                kinds.push((kind, r));
                r
            }
        };
        rates.push(rate);
    }
    Ok(rates)
}

/// Estimated seconds on one core for the runs `which` of `sweep`: each run's
/// cell-steps at the calibrated rate of its kind.
pub fn estimate_seconds(sweep: &Sweep, which: &[usize]) -> Result<f64> {
    let rates = rates(sweep)?;
    Ok(which
        .iter()
        .map(|&i| rates[i] * sweep.runs[i].cost() as f64)
        .sum())
}

/// Seconds as `1h 23m`, `4m 05s` or `12.3 s`.
pub fn duration(seconds: f64) -> String {
    let s = seconds.max(0.0);
    if s < 60.0 {
        format!("{s:.1} s")
    } else if s < 3600.0 {
        format!("{}m {:02}s", (s / 60.0) as u64, (s % 60.0) as u64)
    } else {
        format!(
            "{}h {:02}m",
            (s / 3600.0) as u64,
            ((s % 3600.0) / 60.0) as u64
        )
    }
}

/// A SLURM time limit, `D-HH:MM:SS`, with headroom: twice the estimate plus ten
/// minutes (cluster cores are often slower than the calibrating one, and a shard
/// stopped at its limit, by SIGTERM, checkpoints its runs and resumes on
/// resubmission anyway).
fn time_limit(seconds: f64) -> String {
    let s = (2.0 * seconds + 600.0).ceil() as u64;
    format!(
        "{}-{:02}:{:02}:{:02}",
        s / 86400,
        s % 86400 / 3600,
        s % 3600 / 60,
        s % 60
    )
}

/// Quotes `s` for a POSIX shell.
fn sh(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// Writes `out/sweep.sbatch` (a job array: task k runs shard k of `shards`),
/// `out/merge.sbatch` (the merge, run after every task), `out/submit.sh` (submits
/// both, the merge depending on the array) and `out/sweep.toml` (the sweep file the
/// scripts run, copied so that later edits of the original cannot change a
/// half-done sweep). Submits nothing; returns what it wrote, in words.
pub fn write_slurm(
    sweep: &Sweep,
    text: &str,
    sets: &[String],
    out: &Path,
    shards: Option<usize>,
    time_per_shard: Option<&str>,
) -> Result<String> {
    // Calibrated once: a sweep of 10^4 runs has about 10^3 shards to size.
    let mut rates_once: Option<Vec<f64>> = None;
    let mut rates = || -> Result<Vec<f64>> {
        if rates_once.is_none() {
            rates_once = Some(rates(sweep)?);
        }
        Ok(rates_once.clone().expect("just set"))
    };
    let seconds = |rates: &[f64], which: &[usize]| -> f64 {
        which
            .iter()
            .map(|&i| rates[i] * sweep.runs[i].cost() as f64)
            .sum()
    };
    let shards = match shards {
        Some(0) => bail!("--shards 0: give at least 1"),
        Some(m) => m,
        None => {
            // About an hour of one core per shard.
            let all: Vec<usize> = (0..sweep.runs.len()).collect();
            let total = seconds(&rates()?, &all);
            ((total / 3600.0).ceil() as usize).clamp(1, sweep.runs.len().max(1))
        }
    };
    let limit = match time_per_shard {
        Some(t) => {
            if t.is_empty()
                || !t
                    .chars()
                    .all(|c| c.is_ascii_digit() || c == ':' || c == '-')
            {
                bail!(
                    "--time-per-shard `{t}`: give a SLURM time such as 90, 2:00:00 or 1-00:00:00"
                );
            }
            t.to_string()
        }
        None => {
            let rates = rates()?;
            let longest = sweep
                .shards(shards)
                .iter()
                .map(|which| seconds(&rates, which))
                .fold(0.0, f64::max);
            time_limit(longest)
        }
    };
    crate::sweep::prepare_folder(out, sweep)?;
    let out = std::fs::canonicalize(out).with_context(|| format!("resolving {}", out.display()))?;
    let shown = out.to_string_lossy();
    if shown.contains(['"', '\n']) {
        bail!(
            "--out {}: a SLURM #SBATCH line cannot hold a path with a double quote or a newline",
            out.display()
        );
    }
    // sbatch reads `%` in --output as a pattern: `%%` is a literal one.
    let log_dir = shown.replace('%', "%%");
    write_atomic(&out.join("sweep.toml"), text.as_bytes())?;
    let exe = std::env::current_exe().context("finding the confluent binary")?;
    let exe = sh(&exe.to_string_lossy());
    let dir = sh(&out.to_string_lossy());
    let set: String = sets.iter().map(|s| format!(" --set {}", sh(s))).collect();
    let array = format!(
        "#!/bin/bash\n\
         # confluent sweep {id}: {runs} runs in {shards} shards. Task k runs shard k;\n\
         # finished runs are skipped and unfinished ones resumed, so resubmitting the\n\
         # array (or some of its tasks, --array=3,7) finishes what is left. A task\n\
         # stopped at its time limit (SIGTERM) checkpoints its run's current step.\n\
         #SBATCH --job-name=confluent-sweep\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --time={limit}\n\
         #SBATCH --output=\"{log_dir}/slurm-%A_%a.out\"\n\
         exec {exe} sweep {dir}/sweep.toml{set} --out {dir} --shard \"$SLURM_ARRAY_TASK_ID/{shards}\" --jobs 1 --quiet\n",
        id = sweep.id,
        runs = sweep.runs.len(),
        last = shards - 1,
    );
    let merge = format!(
        "#!/bin/bash\n\
         # Merges the shards of confluent sweep {id} into table.csv.\n\
         #SBATCH --job-name=confluent-merge\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --time=0-00:30:00\n\
         #SBATCH --output=\"{log_dir}/slurm-merge-%j.out\"\n\
         exec {exe} merge {dir} --out {dir}/table.csv\n",
        id = sweep.id,
    );
    let submit = format!(
        "#!/bin/bash\n\
         # Submits the sweep's job array, and the merge to run after all its tasks.\n\
         # Arguments go to both sbatch calls: submit.sh --partition=P --account=A.\n\
         set -euo pipefail\n\
         array=$(sbatch --parsable \"$@\" {dir}/sweep.sbatch)\n\
         merge=$(sbatch --parsable \"$@\" --dependency=afterany:\"${{array%%;*}}\" {dir}/merge.sbatch)\n\
         echo \"submitted array $array and merge $merge\"\n"
    );
    write_atomic(&out.join("sweep.sbatch"), array.as_bytes())?;
    write_atomic(&out.join("merge.sbatch"), merge.as_bytes())?;
    write_atomic(&out.join("submit.sh"), submit.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let p = out.join("submit.sh");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755))
            .with_context(|| format!("making {} executable", p.display()))?;
    }
    Ok(format!(
        "wrote {0}/sweep.sbatch ({1} shards, {limit} each), {0}/merge.sbatch and {0}/submit.sh: run {0}/submit.sh to submit",
        out.display(),
        shards
    ))
}
