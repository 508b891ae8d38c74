//! Sweeps: a scene file with a `[sweep]` table of axes, expanded into runs, each in
//! its own folder, run on every core or sharded over a cluster, and merged into one
//! table.
//!
//! Expansion is the Cartesian product of the axes in file order (the first axis
//! varies slowest), times `samples` (`run.index = 0..samples`, fastest). A run's
//! random streams come from its scene's `run.seed` and `run.index` alone, so its
//! result does not depend on its place in the list, its shard or its thread. Points
//! that differ only in swept parameters share their streams (common random numbers):
//! sample `k` of every point starts from the same random positions and polarities,
//! feels the same noise and, for the disorder, draws the same normal deviates (scaled
//! by each point's `sigma` around its `p0bar`). Differences between points are then
//! far less noisy than each point alone, which is what the study's curves compare;
//! the samples of one point remain independent of each other.

use crate::config::Scene;
use crate::interrupt::Interrupted;
use crate::output::{is_temporary_of, write_new};
use crate::run::{Folder, Outcome, RunOptions, Saved, inspect};
use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// More runs than this need `--yes` (a typo in a range can ask for millions).
pub const MAX_RUNS_UNASKED: usize = 100_000;

/// The file a sweep folder keeps its expansion in.
pub const SWEEP_FILE: &str = "sweep.json";

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Folder under the sweep's output, from its parameters.
    pub folder: PathBuf,
    /// The swept keys and this run's values, in axis order (`run.index` last).
    pub params: Vec<(String, String)>,
    /// The run's scene, resolved and validated.
    pub scene: Scene,
}

impl RunSpec {
    /// Cells x steps: what the run costs.
    pub fn cost(&self) -> u64 {
        let r = &self.scene.run;
        self.scene.tissue.cells as u64 * (r.relax_steps + r.steps)
    }
}

/// An expanded sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The swept keys in axis order, `run.index` last when `samples` is given.
    pub keys: Vec<String>,
    /// Every run, in expansion order.
    pub runs: Vec<RunSpec>,
    /// A hash of the expansion (every run's folder and resolved scene): two folders
    /// merge only if they hold the same sweep.
    pub id: String,
}

/// One axis: a key and its values as TOML text.
struct Axis {
    key: String,
    values: Vec<String>,
    /// Folder names show the value unquoted.
    shown: Vec<String>,
}

/// What the sweep folder records of the expansion (`sweep.json`).
#[derive(Serialize, Deserialize)]
struct Record {
    id: String,
    keys: Vec<String>,
    runs: Vec<RecordRun>,
}

#[derive(Serialize, Deserialize)]
struct RecordRun {
    folder: String,
    params: Vec<(String, String)>,
    seed: u64,
    index: u64,
}

impl Sweep {
    /// Expands a sweep file's text with the command line's `--set` overrides (which
    /// apply to every run and may not name a swept key). Every run's scene is
    /// validated here, before any runs.
    pub fn parse(text: &str, sets: &[String], yes: bool) -> Result<Self> {
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| anyhow!("sweep file: {e}"))?;
        let Some(sweep) = table.remove("sweep") else {
            bail!(
                "the file has no [sweep] table: it is a scene file; run it with `confluent run` (a sweep file adds [sweep] with its axes)"
            );
        };
        let toml::Value::Table(sweep) = sweep else {
            bail!("sweep file: `sweep` must be a table ([sweep])");
        };
        let base = toml::to_string(&table)?;
        // The base scene alone, so an error in it is reported as such.
        Scene::with_overrides(&base, sets).context("in the scene of the sweep file")?;
        let known = toml::Table::try_from(Scene::default())?;
        let mut axes = Vec::new();
        let mut samples = None;
        for (key, value) in &sweep {
            if key == "samples" {
                let n = value.as_integer().filter(|&n| n >= 1).ok_or_else(|| {
                    anyhow!("[sweep] samples = {value}: expected a whole number of at least 1")
                })?;
                samples = Some(n as u64);
                continue;
            }
            let parts: Vec<&str> = key.split('.').collect();
            let default = (parts.len() == 2)
                .then(|| known.get(parts[0]).and_then(|s| s.get(parts[1])))
                .flatten()
                .ok_or_else(|| {
                    anyhow!(
                        "[sweep] `{key}`: not a scene key (axes are scene keys such as \"tissue.shape_index\", quoted, or `samples`; `confluent run --print-scene` lists the keys)"
                    )
                })?;
            if let Some(k) = sets
                .iter()
                .filter_map(|s| s.split_once('='))
                .find(|(k, _)| k.trim() == key)
            {
                bail!(
                    "--set `{}` names a swept key: change the axis [sweep] `{key}` instead",
                    k.0.trim()
                );
            }
            let a = axis(key, value, default)?;
            let mut seen = std::collections::HashSet::new();
            if let Some(v) = a.values.iter().find(|v| !seen.insert(*v)) {
                bail!(
                    "[sweep] `{key}` has the value {v} twice: each point once (repeat runs with `samples`)"
                );
            }
            axes.push(a);
        }
        if axes.is_empty() && samples.is_none() {
            bail!(
                "[sweep] has no axes: give at least one scene key with a list or a range, or `samples`"
            );
        }
        if let Some(n) = samples {
            if axes.iter().any(|a| a.key == "run.index") {
                bail!("[sweep] gives both `samples` and a \"run.index\" axis: give one of them");
            }
            // The samples number run.index from 0: one the scene sets would be
            // silently replaced.
            let in_file = table
                .get("run")
                .and_then(|r| r.get("index"))
                .map(|v| format!("the sweep file's run.index = {v}"));
            let in_sets = sets
                .iter()
                .filter_map(|s| s.split_once('='))
                .find(|(k, _)| k.trim() == "run.index")
                .map(|(_, v)| format!("--set run.index={}", v.trim()));
            if let Some(given) = in_sets.or(in_file) {
                bail!(
                    "{given}: [sweep] samples = {n} numbers the samples' run.index 0 to {}, which would replace it; \
                     remove run.index, or give the indices as an axis (\"run.index\" = [...]) in place of samples",
                    n - 1
                );
            }
            let values: Vec<String> = (0..n).map(|i| i.to_string()).collect();
            axes.push(Axis {
                key: "run.index".into(),
                shown: values.clone(),
                values,
            });
        }
        let total = axes
            .iter()
            .try_fold(1usize, |acc, a| acc.checked_mul(a.values.len()));
        let total =
            total.ok_or_else(|| anyhow!("[sweep] expands to more runs than can be counted"))?;
        if total > MAX_RUNS_UNASKED && !yes {
            bail!(
                "[sweep] expands to {total} runs, more than {MAX_RUNS_UNASKED}: check the ranges, or pass --yes if you mean it"
            );
        }
        let names = folder_names(&axes);
        let width = axes
            .iter()
            .find(|a| a.key == "run.index")
            .and_then(|a| a.values.iter().filter_map(|v| v.parse::<u64>().ok()).max())
            .map_or(3, |m| m.to_string().len().max(3));
        let mut runs = Vec::with_capacity(total);
        let mut pick = vec![0usize; axes.len()];
        for _ in 0..total {
            let mut overrides = Vec::new();
            let mut params = Vec::new();
            let mut folder = PathBuf::new();
            for (a, (&k, name)) in axes.iter().zip(pick.iter().zip(&names)) {
                overrides.push(format!("{}={}", a.key, a.values[k]));
                params.push((a.key.clone(), a.shown[k].clone()));
                let shown = if a.key == "run.index" {
                    match a.values[k].parse::<u64>() {
                        Ok(i) => format!("{i:0width$}"),
                        Err(_) => sanitize(&a.shown[k]),
                    }
                } else {
                    sanitize(&a.shown[k])
                };
                folder.push(format!("{name}={shown}"));
            }
            let point = params
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ");
            let scene =
                Scene::with_overrides_from(&base, &[("--set", sets), ("[sweep]", &overrides)])
                    .with_context(|| format!("in the sweep's run at {point}"))?;
            runs.push(RunSpec {
                folder,
                params,
                scene,
            });
            // The last axis varies fastest.
            for i in (0..axes.len()).rev() {
                pick[i] += 1;
                if pick[i] < axes[i].values.len() {
                    break;
                }
                pick[i] = 0;
            }
        }
        let id = expansion_id(&runs, &[]);
        Ok(Self {
            keys: axes.into_iter().map(|a| a.key).collect(),
            runs,
            id,
        })
    }

    /// Total cost in cell-steps.
    pub fn cost(&self) -> u64 {
        self.runs.iter().map(RunSpec::cost).sum()
    }

    /// The runs of shard `k` of `m`, in expansion order. Shards are balanced by cost:
    /// runs go, costliest first (ties in expansion order), to the shard with the least
    /// cost so far (ties to the lowest shard). Every run is in exactly one shard; with
    /// more shards than runs some are empty.
    pub fn shard(&self, k: usize, m: usize) -> Vec<usize> {
        self.shards(m).swap_remove(k)
    }

    /// Every shard of `m`, as [`Sweep::shard`] gives each, in one pass.
    pub fn shards(&self, m: usize) -> Vec<Vec<usize>> {
        let mut order: Vec<usize> = (0..self.runs.len()).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(self.runs[i].cost()), i));
        // The least loaded shard, lowest first on ties: a min-heap of (load, shard).
        let mut load: std::collections::BinaryHeap<std::cmp::Reverse<(u64, usize)>> =
            (0..m).map(|s| std::cmp::Reverse((0, s))).collect();
        let mut shards = vec![Vec::new(); m];
        for i in order {
            let std::cmp::Reverse((l, s)) = load.pop().expect("at least one shard");
            shards[s].push(i);
            load.push(std::cmp::Reverse((l + self.runs[i].cost(), s)));
        }
        for s in &mut shards {
            s.sort_unstable();
        }
        shards
    }

    fn record(&self) -> Record {
        Record {
            id: self.id.clone(),
            keys: self.keys.clone(),
            runs: self
                .runs
                .iter()
                .map(|r| RecordRun {
                    folder: r.folder.to_string_lossy().into_owned(),
                    params: r.params.clone(),
                    seed: r.scene.run.seed,
                    index: r.scene.run.index,
                })
                .collect(),
        }
    }
}

/// Parses one axis: a non-empty list of values, or `{ start, stop, step }`.
fn axis(key: &str, value: &toml::Value, default: &toml::Value) -> Result<Axis> {
    let (values, shown): (Vec<String>, Vec<String>) = match value {
        toml::Value::Array(list) => {
            if list.is_empty() {
                bail!("[sweep] `{key}` = []: the list is empty; give at least one value");
            }
            list.iter()
                .map(|v| {
                    if matches!(v, toml::Value::Array(_) | toml::Value::Table(_)) {
                        bail!("[sweep] `{key}`: {v} is not a single value");
                    }
                    let shown = match v {
                        toml::Value::String(s) => s.clone(),
                        other => other.to_string(),
                    };
                    Ok((v.to_string(), shown))
                })
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .unzip()
        }
        toml::Value::Table(t) => {
            for k in t.keys() {
                if !["start", "stop", "step"].contains(&k.as_str()) {
                    bail!(
                        "[sweep] `{key}`: unknown range field `{k}` (a range is {{ start, stop, step }})"
                    );
                }
            }
            let field = |f: &str| -> Result<(f64, u32)> {
                let v = t.get(f).ok_or_else(|| {
                    anyhow!("[sweep] `{key}`: the range needs `{f}` ({{ start, stop, step }})")
                })?;
                let x = v
                    .as_float()
                    .or_else(|| v.as_integer().map(|i| i as f64))
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        anyhow!("[sweep] `{key}`: range `{f}` = {v} is not a finite number")
                    })?;
                Ok((x, decimals(x)))
            };
            let ((start, ds), (stop, _), (step, dstep)) =
                (field("start")?, field("stop")?, field("step")?);
            if matches!(default, toml::Value::String(_) | toml::Value::Boolean(_)) {
                bail!("[sweep] `{key}` is not a number: give its values as a list");
            }
            if step == 0.0 {
                bail!("[sweep] `{key}`: range step is 0");
            }
            if (stop - start) * step < 0.0 {
                bail!(
                    "[sweep] `{key}`: range step {step} goes away from stop {stop} (from start {start}): flip its sign"
                );
            }
            let d = ds.max(dstep);
            // Values are start + k step rounded to the decimals given, so 3.75 +
            // 10 x 0.01 is 3.85 exactly as written, not 3.8499999999999996; stop is
            // included when within rounding.
            let count = ((stop - start) / step + 1e-9).floor() as u64 + 1;
            if count > 10_000_000 {
                bail!("[sweep] `{key}`: the range has {count} values");
            }
            (0..count)
                .map(|k| {
                    let v = format!("{:.*}", d as usize, start + k as f64 * step);
                    let v: f64 = v.parse().expect("a formatted number parses");
                    let text = if default.is_integer() && v.fract() == 0.0 {
                        format!("{}", v as i64)
                    } else {
                        format!("{v:?}")
                    };
                    (text.clone(), text)
                })
                .unzip()
        }
        other => bail!(
            "[sweep] `{key}` = {other}: give a list of values or a range {{ start, stop, step }}"
        ),
    };
    Ok(Axis {
        key: key.to_string(),
        values,
        shown,
    })
}

/// Decimal places of `x` as Rust prints it shortest (0.01 -> 2, 1e-5 -> 5, 3 -> 0).
fn decimals(x: f64) -> u32 {
    let s = format!("{x}");
    s.split_once('.').map_or(0, |(_, f)| f.len() as u32)
}

/// The folder name of each axis: the key's last part, or the whole key where two
/// axes share a last part.
fn folder_names(axes: &[Axis]) -> Vec<String> {
    let last = |k: &str| k.rsplit('.').next().unwrap_or(k).to_string();
    axes.iter()
        .map(|a| {
            let short = last(&a.key);
            let clash = axes.iter().filter(|b| last(&b.key) == short).count() > 1;
            if clash { a.key.clone() } else { short }
        })
        .collect()
}

/// A value as a path component: no separators or leading dots.
fn sanitize(v: &str) -> String {
    let s: String = v
        .chars()
        .map(|c| {
            if c == '/' || c == '\\' || c.is_control() {
                '_'
            } else {
                c
            }
        })
        .collect();
    if s.starts_with('.') {
        format!("_{s}")
    } else {
        s
    }
}

/// 64-bit FNV-1a: a stable hash (std's `DefaultHasher` may change between Rust
/// versions, and a sweep id must not).
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
        // A separator, so that ("ab", "c") and ("a", "bc") differ.
        self.0 = (self.0 ^ 0xff).wrapping_mul(0x0100_0000_01b3);
    }
}

/// How to execute a sweep.
pub struct SweepOptions {
    /// The sweep's folder.
    pub out: PathBuf,
    /// Runs at once.
    pub jobs: usize,
    /// `(k, m)`: run shard `k` of `m`.
    pub shard: (usize, usize),
    /// Progress on stderr.
    pub progress: bool,
}

/// What a sweep (or a shard of one) did.
#[derive(Debug, Default)]
pub struct SweepReport {
    /// Runs of this shard.
    pub runs: usize,
    /// Finished before this call: skipped.
    pub skipped: usize,
    /// Started from scratch.
    pub started: usize,
    /// Resumed from a checkpoint.
    pub resumed: usize,
    /// Failed (now or before), with their folders and errors.
    pub failed: Vec<(PathBuf, String)>,
    /// The signal that stopped the sweep ([`crate::interrupt`]), if one did: the
    /// runs it stopped have their checkpoints, and no more were started.
    pub interrupted: Option<Interrupted>,
    /// The runs the signal stopped, with the steps their checkpoints hold.
    pub stopped: Vec<(PathBuf, u64)>,
}

/// Runs shard `opts.shard` of the sweep into `opts.out`, `opts.jobs` runs at a time,
/// each single-threaded. Finished runs are skipped, unfinished ones resumed, failed
/// ones reported (a failure repeats bit for bit: it needs a changed scene). A killed
/// sweep, run again, finishes with nothing lost and nothing done twice. Errors only
/// when the sweep folder itself cannot be used; failed runs are in the report. A
/// signal ([`crate::interrupt`]) stops the runs under way at a checkpoint and
/// starts no more: the report says so.
pub fn execute(sweep: &Sweep, opts: &SweepOptions) -> Result<SweepReport> {
    let out = &opts.out;
    prepare_folder(out, sweep)?;
    let (k, m) = opts.shard;
    let mine = sweep.shard(k, m);
    let report = Mutex::new(SweepReport {
        runs: mine.len(),
        ..SweepReport::default()
    });
    let progress = SweepProgress::new(opts.progress, sweep, &mine, out);
    let next = AtomicUsize::new(0);
    let log = Log::open(out)?;
    let work = || {
        loop {
            if crate::interrupt::requested().is_some() {
                break;
            }
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(&r) = mine.get(i) else { break };
            let spec = &sweep.runs[r];
            let folder = out.join(&spec.folder);
            let result = run_one(spec, &folder, &|what| log.write(what, &spec.folder));
            // Every failure, the folder's own (a checkpoint that cannot be read,
            // another scene's) as well as the run's; a run stopped while it
            // prepared is no failure, and is left for the same command.
            let stopped = result.as_ref().err().and_then(crate::interrupt::of);
            match (&result, stopped) {
                (Err(_), Some(_)) => log.write("interrupt", &spec.folder),
                (Err(_), None) => log.write("fail", &spec.folder),
                _ => {}
            }
            let mut rep = report.lock().expect("no thread panics holding it");
            let line = match &result {
                Ok(Step::Skipped) => {
                    rep.skipped += 1;
                    None
                }
                Ok(Step::Done { resumed, seconds }) => {
                    if *resumed {
                        rep.resumed += 1;
                    } else {
                        rep.started += 1;
                    }
                    // A run's own speed; a resumed run's work is partly an
                    // earlier process's.
                    let rate = spec.cost() as f64 / seconds.max(1e-9);
                    Some(if *resumed {
                        format!(
                            "resumed and finished {} ({seconds:.1} s)",
                            spec.folder.display()
                        )
                    } else {
                        format!(
                            "finished {} ({seconds:.1} s, {rate:.2e} cell-steps/s)",
                            spec.folder.display()
                        )
                    })
                }
                Ok(Step::Interrupted { at }) => {
                    rep.stopped.push((spec.folder.clone(), *at));
                    None
                }
                Err(_) if stopped.is_some() => None,
                Err(e) => {
                    rep.failed.push((spec.folder.clone(), format!("{e:#}")));
                    Some(format!("FAILED {}: {e:#}", spec.folder.display()))
                }
            };
            drop(rep);
            progress.done(spec.cost(), line.as_deref());
        }
    };
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.max(1) {
            s.spawn(work);
        }
    });
    progress.finish();
    let mut report = report.into_inner().expect("no thread panicked holding it");
    report.failed.sort();
    report.stopped.sort();
    report.interrupted = crate::interrupt::requested();
    Ok(report)
}

/// The id of an expansion: a hash of every run's folder and resolved scene, with
/// the scene keys `without` left out (keys a later confluent added, which the
/// recorded id did not see).
fn expansion_id(runs: &[RunSpec], without: &[String]) -> String {
    let mut hash = Fnv::new();
    for r in runs {
        hash.write(r.folder.to_string_lossy().as_bytes());
        let text = r.scene.to_toml();
        if without.is_empty() {
            hash.write(text.as_bytes());
        } else {
            let mut t: toml::Table = text.parse().expect("a scene's TOML parses");
            for key in without {
                if let Some((table, k)) = key.split_once('.')
                    && let Some(toml::Value::Table(inner)) = t.get_mut(table)
                {
                    inner.remove(k);
                    if inner.is_empty() {
                        t.remove(table);
                    }
                }
            }
            hash.write(toml::to_string(&t).expect("a table serialises").as_bytes());
        }
    }
    format!("{:016x}", hash.0)
}

/// Keys of this confluent's scenes that the runs in `out` do not have (their
/// `scene.toml` predates them), when each is at its default, so that leaving them
/// out reproduces what the older confluent ran; empty otherwise.
fn added_default_keys(out: &Path, sweep: &Sweep) -> Vec<String> {
    let Some((run, old)) = sweep.runs.iter().find_map(|r| {
        let text = std::fs::read_to_string(out.join(&r.folder).join(crate::run::SCENE)).ok()?;
        Some((r, text.parse::<toml::Table>().ok()?))
    }) else {
        return Vec::new();
    };
    let mut was = Vec::new();
    crate::config::toml_pairs("", &old, &mut was);
    let mut is = Vec::new();
    let new: toml::Table = run.scene.to_toml().parse().expect("a scene's TOML parses");
    crate::config::toml_pairs("", &new, &mut is);
    let mut defaults = Vec::new();
    let base: toml::Table = Scene::default()
        .to_toml()
        .parse()
        .expect("a scene's TOML parses");
    crate::config::toml_pairs("", &base, &mut defaults);
    let mut added = Vec::new();
    for (k, v) in &is {
        if !was.iter().any(|(w, _)| w == k) {
            if !defaults.iter().any(|(d, dv)| d == k && dv == v) {
                return Vec::new();
            }
            added.push(k.clone());
        }
    }
    added
}

/// Makes `out` the folder of `sweep`: refuses one that holds another sweep or
/// anything but a sweep, and records the expansion (`sweep.json`) in a new or empty
/// one. Shards started at once on a new folder agree: one writes `sweep.json`, the
/// others find it.
pub fn prepare_folder(out: &Path, sweep: &Sweep) -> Result<()> {
    let record = serde_json::to_string_pretty(&sweep.record())?;
    loop {
        if check_folder(out, sweep)? {
            return Ok(());
        }
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        if write_new(&out.join(SWEEP_FILE), record.as_bytes())? {
            return Ok(());
        }
        // Another shard wrote it first: check it is of this sweep.
    }
}

/// Whether `out` holds this sweep (`false`: it is new or empty). Refuses a folder
/// that holds another sweep, or anything that is not a sweep.
pub fn check_folder(out: &Path, sweep: &Sweep) -> Result<bool> {
    if out.exists() && !out.is_dir() {
        bail!(
            "{} is a file, not a folder: choose another --out",
            out.display()
        );
    }
    let path = out.join(SWEEP_FILE);
    loop {
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let rec: Record = serde_json::from_str(&text)
                    .with_context(|| format!("parsing {}", path.display()))?;
                // A folder of an older confluent whose runs lack only keys added
                // since, at their defaults (which keep the older behaviour), holds
                // this sweep: it resumes.
                if rec.id != sweep.id
                    && expansion_id(&sweep.runs, &added_default_keys(out, sweep)) != rec.id
                {
                    bail!(
                        "{} holds another sweep (id {}, this one is {}): {}; a changed sweep needs a new --out",
                        out.display(),
                        rec.id,
                        sweep.id,
                        difference(out, &rec, sweep)
                    );
                }
                return Ok(true);
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let entries = match std::fs::read_dir(out) {
                    Ok(e) => e,
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
                    Err(e) => return Err(e).with_context(|| format!("reading {}", out.display())),
                };
                let mut foreign = false;
                for entry in entries {
                    let name = entry
                        .with_context(|| format!("reading {}", out.display()))?
                        .file_name();
                    // Another shard's sweep.json on its way in does not count.
                    foreign |= !is_temporary_of(&name.to_string_lossy(), SWEEP_FILE);
                }
                if !foreign {
                    return Ok(false);
                }
                // Another shard starting at once may have written it since.
                if path.exists() {
                    continue;
                }
                bail!(
                    "{} is not empty and holds no sweep ({SWEEP_FILE} is missing): choose a new or empty --out",
                    out.display()
                );
            }
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        }
    }
}

/// What differs between the sweep recorded in `out` and `sweep`, as a user can act
/// on it: the runs, or the first run's scene key by key (a key the folder's
/// `scene.toml` lacks was added by a later confluent).
fn difference(out: &Path, rec: &Record, sweep: &Sweep) -> String {
    let folders = |f: &mut dyn Iterator<Item = String>| f.collect::<Vec<_>>();
    let recorded = folders(&mut rec.runs.iter().map(|r| r.folder.clone()));
    let now = folders(
        &mut sweep
            .runs
            .iter()
            .map(|r| r.folder.to_string_lossy().into_owned()),
    );
    if recorded != now {
        return format!(
            "its runs differ ({} recorded, {} now; the sweep's axes or samples changed)",
            recorded.len(),
            now.len()
        );
    }
    let started = sweep.runs.iter().find_map(|r| {
        let text = std::fs::read_to_string(out.join(&r.folder).join(crate::run::SCENE)).ok()?;
        Some((r, text.parse::<toml::Table>().ok()?))
    });
    let Some((run, old)) = started else {
        return "the sweep file or its --set options differ from those it was started with".into();
    };
    let new: toml::Table = run.scene.to_toml().parse().expect("a scene's TOML parses");
    let changes = crate::config::key_changes(&old, &new);
    if changes.is_empty() {
        return "the sweep file or its --set options differ from those it was started with".into();
    }
    let (changes, followed) = crate::config::without_followers(changes);
    let added = changes
        .iter()
        .any(|c| matches!(c, crate::config::KeyChange::Added { .. }));
    format!(
        "the scene of {} differs: {}{}",
        run.folder.display(),
        crate::config::first_changes(&changes),
        if added {
            " (a new key: an older confluent started these runs)"
        } else if followed {
            " (and the defaults that follow it)"
        } else {
            ""
        }
    )
}

/// What [`run_one`] did with a run.
enum Step {
    Skipped,
    Done {
        resumed: bool,
        seconds: f64,
    },
    /// Stopped by a signal, its checkpoint written.
    Interrupted {
        at: u64,
    },
}

/// `sweep.log`: a line per run started, resumed, finished or failed, from every
/// process working on the sweep (each line is one append, so shards sharing the
/// folder do not interleave within a line). Best effort: a full disk must not stop
/// runs whose own outputs are safe.
struct Log(Mutex<std::fs::File>);

impl Log {
    fn open(out: &Path) -> Result<Self> {
        let path = out.join("sweep.log");
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(Self(Mutex::new(f)))
    }

    fn write(&self, what: &str, folder: &Path) {
        let line = format!("{what} {}\n", folder.display());
        if let Ok(mut f) = self.0.lock() {
            let _ = f.write_all(line.as_bytes());
        }
    }
}

/// Runs, resumes or skips one run, by what its folder holds; `log` is told what
/// happens.
fn run_one(spec: &RunSpec, folder: &Path, log: &dyn Fn(&str)) -> Result<Step> {
    let state = inspect(folder)?;
    let (resume, force) = match state {
        Folder::Finished => return Ok(Step::Skipped),
        Folder::Failed { error, .. } => bail!("{error}"),
        Folder::Foreign(names) => bail!(
            "{} holds files no run writes ({}): remove them",
            folder.display(),
            names.join(", ")
        ),
        Folder::Unfinished(Saved::At(_)) => (true, false),
        // Killed before its first checkpoint: nothing to keep.
        Folder::Unfinished(Saved::Nothing) => (false, true),
        // But a checkpoint that cannot be read is not ours to replace silently.
        Folder::Unfinished(Saved::Unreadable(why)) => {
            let advice = "remove the folder to run it again";
            return Err(crate::run::unreadable_checkpoint(folder, &why, advice));
        }
        Folder::Empty => (false, false),
    };
    if resume {
        // A resumed run continues the scene of its checkpoint, which must be this
        // run's (the sweep id already matched, so only a hand edit could differ).
        let cp = crate::run::checkpoint_scene(folder)?;
        if cp != spec.scene {
            bail!(
                "the checkpoint in {} is of another scene: remove the folder to run it again",
                folder.display()
            );
        }
    }
    let opts = RunOptions {
        out: folder.to_path_buf(),
        resume,
        force,
        progress: false,
        // Sweeps fill the cores with runs, one thread each.
        threads: Some(1),
    };
    let start = Instant::now();
    log(if resume { "resume" } else { "start" });
    let outcome = crate::run::run(spec.scene.clone(), &opts)?;
    match outcome {
        Outcome::AlreadyFinished(_) => Ok(Step::Skipped),
        Outcome::Ran(_) => {
            log("finish");
            Ok(Step::Done {
                resumed: resume,
                seconds: start.elapsed().as_secs_f64(),
            })
        }
        Outcome::Interrupted { at, .. } => {
            log("interrupt");
            Ok(Step::Interrupted { at })
        }
    }
}

/// One bar for the sweep on a terminal, a line per finished run; lines alone
/// otherwise. Never fails.
struct SweepProgress {
    bar: Option<indicatif::ProgressBar>,
    on: bool,
    total: u64,
    done: Mutex<(u64, usize)>,
    runs: usize,
}

impl SweepProgress {
    fn new(on: bool, sweep: &Sweep, mine: &[usize], out: &Path) -> Self {
        let total: u64 = mine.iter().map(|&i| sweep.runs[i].cost()).sum();
        // Runs already finished count as done from the start.
        let pre: Vec<usize> = mine
            .iter()
            .copied()
            .filter(|&i| {
                matches!(
                    inspect(&out.join(&sweep.runs[i].folder)),
                    Ok(Folder::Finished)
                )
            })
            .collect();
        let pre_cost: u64 = pre.iter().map(|&i| sweep.runs[i].cost()).sum();
        let bar = (on && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {msg}  {per_sec} cell-steps  ETA {eta}",
                )
                .expect("valid template"),
            );
            b.set_position(pre_cost);
            b.set_message(format!("{} of {} runs", pre.len(), mine.len()));
            b
        });
        Self {
            bar,
            on,
            total,
            done: Mutex::new((pre_cost, 0)),
            runs: mine.len(),
        }
    }

    fn done(&self, cost: u64, line: Option<&str>) {
        let mut d = self.done.lock().expect("never poisoned");
        d.0 += cost;
        d.1 += 1;
        if let Some(b) = &self.bar {
            b.set_position(d.0.min(self.total));
            b.set_message(format!("{} of {} runs", d.1, self.runs));
            if let Some(l) = line {
                b.println(format!("confluent: {l}"));
            }
        } else if self.on
            && let Some(l) = line
        {
            let text = format!("confluent: [{} of {} runs] {l}\n", d.1, self.runs);
            let _ = std::io::stderr().write_all(text.as_bytes());
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// A merged table: the CSV text, and the runs that are missing or failed.
pub struct Merged {
    /// One row per run, in expansion order.
    pub csv: String,
    /// Runs without a finished summary: `(folder, status)`.
    pub problems: Vec<(String, String)>,
}

/// A summary's scalars as `(column, value)`.
type Scalars = Vec<(String, String)>;

/// The first columns of a merged table, after the swept keys.
const FIXED: [&str; 6] = [
    "D",
    "D_stderr",
    "q_mean",
    "energy_per_cell",
    "wall_seconds",
    "cell_steps_per_second",
];

/// Scene keys every merged table carries as `scene.KEY`, swept or not, so that a
/// table says what each run simulated (the analysis needs p0bar, sigma, xi and N
/// whether or not the sweep varied them).
pub const SCENE_COLUMNS: [&str; 7] = [
    "tissue.cells",
    "tissue.shape_index",
    "disorder.kind",
    "disorder.sigma",
    "disorder.xi",
    "disorder.normalize",
    "observe.threshold",
];

/// Merges the runs of one sweep, kept in one or several folders (one per shard,
/// say), into one table: every swept key, `run.index`, `run.seed`, the status, the
/// folder, a failed run's error, the [`SCENE_COLUMNS`] as `scene.KEY`, then every
/// scalar of the runs' summaries (nested ones as `mesh.flips`).
/// A run finished in several folders is taken from the first.
pub fn merge(dirs: &[PathBuf]) -> Result<Merged> {
    if dirs.is_empty() {
        bail!("merge needs at least one sweep folder");
    }
    let mut record: Option<Record> = None;
    for d in dirs {
        let path = d.join(SWEEP_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {} (is {} a sweep folder?)",
                path.display(),
                d.display()
            )
        })?;
        let r: Record =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        if let Some(first) = &record
            && first.id != r.id
        {
            bail!(
                "{} holds another sweep (id {}) than {} (id {}): merge the folders of one sweep",
                d.display(),
                r.id,
                dirs[0].display(),
                first.id
            );
        }
        record.get_or_insert(r);
    }
    let record = record.expect("at least one folder");
    let mut rows: Vec<(Vec<String>, Scalars)> = Vec::new();
    let mut extra: Vec<String> = Vec::new();
    let mut problems = Vec::new();
    for run in &record.runs {
        let mut status = "missing".to_string();
        let mut error = String::new();
        let mut scalars = Vec::new();
        let mut scene: Option<Scene> = None;
        for d in dirs {
            let folder = d.join(&run.folder);
            let scene_file = folder.join(crate::run::SCENE);
            if scene.is_none() && scene_file.is_file() {
                let text = std::fs::read_to_string(&scene_file)
                    .with_context(|| format!("reading {}", scene_file.display()))?;
                scene = Some(
                    Scene::from_toml(&text)
                        .with_context(|| format!("parsing {}", scene_file.display()))?,
                );
            }
            match inspect(&folder)? {
                Folder::Finished => {
                    let path = folder.join("summary.json");
                    let text = std::fs::read_to_string(&path)
                        .with_context(|| format!("reading {}", path.display()))?;
                    let v: serde_json::Value = serde_json::from_str(&text)
                        .with_context(|| format!("parsing {}", path.display()))?;
                    flatten("", &v, &mut scalars);
                    status = "finished".into();
                    break;
                }
                Folder::Failed { error: e, .. } => {
                    status = "failed".into();
                    error = e;
                }
                Folder::Unfinished(saved) if status != "failed" => {
                    status = "unfinished".into();
                    if let Saved::Unreadable(why) = saved {
                        error = format!("its checkpoint cannot be read: {why}");
                    }
                }
                _ => {}
            }
        }
        if status != "finished" {
            problems.push((run.folder.clone(), status.clone()));
        }
        for (k, _) in &scalars {
            if !FIXED.contains(&k.as_str()) && !extra.contains(k) {
                extra.push(k.clone());
            }
        }
        let mut head: Vec<String> = run.params.iter().map(|(_, v)| csv_field(v)).collect();
        if !record.keys.iter().any(|k| k == "run.index") {
            head.push(run.index.to_string());
        }
        head.push(run.seed.to_string());
        head.push(status);
        head.push(csv_field(&run.folder));
        head.push(csv_field(&error));
        let scene = scene.map(toml::Table::try_from).transpose()?;
        for key in SCENE_COLUMNS {
            let value = scene.as_ref().and_then(|t| {
                let (table, name) = key.split_once('.').expect("a dotted key");
                t.get(table)?.get(name).cloned()
            });
            head.push(match value {
                Some(toml::Value::String(s)) => csv_field(&s),
                Some(v) => v.to_string(),
                None => String::new(),
            });
        }
        rows.push((head, scalars));
    }
    let mut header: Vec<String> = record.keys.clone();
    if !header.iter().any(|k| k == "run.index") {
        header.push("run.index".into());
    }
    header.push("run.seed".into());
    header.push("status".into());
    header.push("folder".into());
    header.push("error".into());
    header.extend(SCENE_COLUMNS.iter().map(|k| format!("scene.{k}")));
    let columns: Vec<String> = FIXED.iter().map(|s| s.to_string()).chain(extra).collect();
    header.extend(columns.iter().cloned());
    let mut csv = header
        .iter()
        .map(|h| csv_field(h))
        .collect::<Vec<_>>()
        .join(",");
    csv.push('\n');
    for (head, scalars) in rows {
        let mut fields = head;
        for c in &columns {
            fields.push(
                scalars
                    .iter()
                    .find(|(k, _)| k == c)
                    .map_or(String::new(), |(_, v)| csv_field(v)),
            );
        }
        csv.push_str(&fields.join(","));
        csv.push('\n');
    }
    Ok(Merged { csv, problems })
}

/// The scalars of a summary as `(column, value)`; the scene and build are left out
/// (the swept keys carry what varies), arrays too.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Scalars) {
    use serde_json::Value;
    match v {
        Value::Object(map) => {
            for (k, v) in map {
                if prefix.is_empty() && (k == "scene" || k == "build") {
                    continue;
                }
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, v, out);
            }
        }
        // A null is NaN (an empty field, as pandas reads it) or an absent table; the
        // fixed columns are written whether or not a run has them.
        Value::Array(_) | Value::Null => {}
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

/// A CSV field, quoted when it must be.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_exact_decimals_and_include_stop() {
        let s = Sweep::parse(
            "[run]\nsteps = 100\nrelax_steps = 10\n[sweep]\n\"tissue.shape_index\" = { start = 3.75, stop = 3.95, step = 0.01 }\n",
            &[],
            false,
        )
        .unwrap();
        let v: Vec<&str> = s.runs.iter().map(|r| r.params[0].1.as_str()).collect();
        assert_eq!(v.len(), 21);
        assert_eq!(v[10], "3.85");
        assert_eq!(v[20], "3.95");
        assert_eq!(s.runs[10].scene.tissue.shape_index, 3.85);
    }

    #[test]
    fn shards_starting_at_once_on_a_new_folder_agree() {
        let s = Sweep::parse(
            "[run]\nsteps = 100\nrelax_steps = 0\n[sweep]\nsamples = 2\n",
            &[],
            false,
        )
        .unwrap();
        let base = std::env::temp_dir().join(format!("confluent-prepare-{}", std::process::id()));
        for round in 0..20 {
            let out = base.join(round.to_string());
            let results: Vec<Result<()>> = std::thread::scope(|scope| {
                let handles: Vec<_> = (0..8)
                    .map(|k| {
                        let (out, s) = (&out, &s);
                        scope.spawn(move || {
                            prepare_folder(out, s)?;
                            // A shard's first run folder, as `execute` makes it.
                            std::fs::create_dir_all(out.join(format!("run{k}")))?;
                            Ok(())
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            for r in results {
                r.unwrap();
            }
        }
        let other = Sweep::parse("[sweep]\nsamples = 3\n", &[], false).unwrap();
        let e = prepare_folder(&base.join("0"), &other).unwrap_err();
        assert!(e.to_string().contains("holds another sweep"), "{e}");
        assert!(e.to_string().contains("its runs differ"), "{e}");
        std::fs::remove_dir_all(&base).unwrap();
    }

    /// A folder an older confluent started (its runs' scenes lack keys added since,
    /// its id was computed without them) resumes when the new keys are at their
    /// defaults, and is refused when one is not.
    #[test]
    fn a_folder_of_an_older_confluent_resumes() {
        let text = "[run]\nsteps = 100\nrelax_steps = 0\n[sweep]\nsamples = 2\n";
        let s = Sweep::parse(text, &[], false).unwrap();
        let out = std::env::temp_dir().join(format!("confluent-older-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let added = [
            "run.integrator".to_string(),
            "output.trajectory_every".to_string(),
        ];
        let mut rec = s.record();
        rec.id = expansion_id(&s.runs, &added);
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join(SWEEP_FILE), serde_json::to_string(&rec).unwrap()).unwrap();
        let run = out.join(&s.runs[0].folder);
        std::fs::create_dir_all(&run).unwrap();
        let mut old: toml::Table = s.runs[0].scene.to_toml().parse().unwrap();
        old["run"].as_table_mut().unwrap().remove("integrator");
        old["output"]
            .as_table_mut()
            .unwrap()
            .remove("trajectory_every");
        std::fs::write(run.join("scene.toml"), toml::to_string(&old).unwrap()).unwrap();
        assert!(
            check_folder(&out, &s).unwrap(),
            "the older folder is this sweep"
        );
        // The same folder asked for Heun: the runs did not run it.
        let heun = Sweep::parse(text, &["run.integrator=heun".into()], false).unwrap();
        let e = check_folder(&out, &heun).unwrap_err().to_string();
        assert!(e.contains("`run.integrator` = \"heun\" is new"), "{e}");
        std::fs::remove_dir_all(&out).unwrap();
    }

    /// A folder whose runs were started with another scene is refused naming the
    /// keys that differ, and a key its runs lack as new (an older confluent).
    #[test]
    fn another_scene_is_refused_by_key() {
        let text = "[run]\nsteps = 100\nrelax_steps = 0\n[sweep]\nsamples = 2\n";
        let s = Sweep::parse(text, &[], false).unwrap();
        let out = std::env::temp_dir().join(format!("confluent-scene-diff-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        prepare_folder(&out, &s).unwrap();
        let run = out.join(&s.runs[0].folder);
        std::fs::create_dir_all(&run).unwrap();
        let mut old: toml::Table = s.runs[0].scene.to_toml().parse().unwrap();
        old["run"].as_table_mut().unwrap().remove("integrator");
        std::fs::write(run.join("scene.toml"), toml::to_string(&old).unwrap()).unwrap();
        let other = Sweep::parse(text, &["run.dt=0.005".into()], false).unwrap();
        let e = prepare_folder(&out, &other).unwrap_err().to_string();
        assert!(e.contains("`run.dt` = 0.005, was 0.01"), "{e}");
        assert!(e.contains("`run.integrator` = \"euler\" is new"), "{e}");
        assert!(e.contains("an older confluent"), "{e}");
        // More cells: the tile and the sampling that follow them are not named.
        std::fs::write(run.join("scene.toml"), s.runs[0].scene.to_toml()).unwrap();
        let sets = ["tissue.cells=1000".into(), "run.steps=400".into()];
        let other = Sweep::parse(text, &sets, false).unwrap();
        let e = prepare_folder(&out, &other).unwrap_err().to_string();
        assert!(e.contains("`tissue.cells` = 1000, was"), "{e}");
        assert!(e.contains("`run.steps` = 400, was 100"), "{e}");
        assert!(
            !e.contains("disorder.tile") && !e.contains("msd_every"),
            "{e}"
        );
        assert!(e.contains("the defaults that follow it"), "{e}");
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn shards_cover_every_run_once_and_balance_cost() {
        let s = Sweep::parse(
            "[run]\nsteps = 100\nrelax_steps = 0\n[sweep]\nsamples = 5\n\"tissue.cells\" = [64, 256, 1024]\n",
            &[],
            false,
        )
        .unwrap();
        for m in [1, 2, 3, 4, 7, 15, 40] {
            let mut all: Vec<usize> = (0..m).flat_map(|k| s.shard(k, m)).collect();
            all.sort_unstable();
            assert_eq!(all, (0..15).collect::<Vec<_>>(), "m = {m}");
            if m <= 5 {
                let loads: Vec<u64> = (0..m)
                    .map(|k| s.shard(k, m).iter().map(|&i| s.runs[i].cost()).sum())
                    .collect();
                let (lo, hi) = (loads.iter().min().unwrap(), loads.iter().max().unwrap());
                // No shard exceeds another by more than the costliest run.
                assert!(hi - lo <= 1024 * 100, "m = {m}: {loads:?}");
            }
        }
    }
}
