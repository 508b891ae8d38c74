//! `confluent bench` as a user runs it, and `bench::measure` as a study calls it:
//! every stage for every N, sane numbers, a CSV pandas reads, bad values refused.
//! Nothing here asserts a speed (a loaded machine would fail it): the bench's own
//! numbers are the speed claims.

use confluent::bench::{BenchOptions, CSV_COLUMNS, Stage, measure};
use confluent::config::Scene;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
}

fn file(name: &str) -> PathBuf {
    let f = std::env::temp_dir().join(format!("confluent-bench-{}-{name}", std::process::id()));
    let _ = std::fs::remove_file(&f);
    f
}

/// Held while a test times steps: the tests' benches one at a time, so that they
/// do not slow each other down on a machine with few cores.
static TIMING: Mutex<()> = Mutex::new(());

fn timing() -> MutexGuard<'static, ()> {
    TIMING.lock().unwrap_or_else(|e| e.into_inner())
}

/// A quick bench of `steps` timed steps after a short relaxation.
fn bench_steps(steps: &str, args: &[&str]) -> Output {
    let _one_at_a_time = timing();
    let mut c = bin();
    c.args(["bench", "--quiet", "--steps", steps]);
    c.args(["--set", "run.relax_steps=100"]);
    c.args(args).output().unwrap()
}

fn bench(args: &[&str]) -> Output {
    bench_steps("200", args)
}

fn stdout(o: &Output) -> String {
    assert!(
        o.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// A line of the CSV, read by column name.
#[derive(Debug, serde::Deserialize)]
struct CsvRow {
    cells: usize,
    stage: String,
    ns_per_cell_step: f64,
    low: f64,
    high: f64,
    steps: u64,
    flips_per_step: f64,
    rebuilds: u64,
}

/// The CSV's rows, checking its header.
fn read_csv(path: &PathBuf) -> Vec<CsvRow> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, CSV_COLUMNS);
    r.deserialize().map(|rec| rec.unwrap()).collect()
}

#[test]
fn the_table_and_the_csv_have_every_stage_for_every_n() {
    let csv = file("substrate.csv");
    let out = stdout(&bench(&[
        "--cells",
        "64,256",
        "--csv",
        csv.to_str().unwrap(),
    ]));
    // The header names the build and the machine.
    assert!(out.starts_with("confluent "), "{out}");
    for word in [
        "avx2",
        "fma",
        "avx512f",
        "1 thread",
        "CPU:",
        "disorder.kind=\"substrate\"",
    ] {
        assert!(out.contains(word), "no {word} in\n{out}");
    }
    let columns = out
        .lines()
        .find(|l| l.trim_start().starts_with("N = "))
        .unwrap();
    assert!(
        columns.contains("N = 64") && columns.contains("N = 256"),
        "{out}"
    );
    // Every stage row has a median [fastest-slowest] per N.
    for stage in ["step", "shape", "mesh", "forces", "move"] {
        let row = out
            .lines()
            .find(|l| l.split_whitespace().next() == Some(stage))
            .unwrap_or_else(|| panic!("no {stage} row in\n{out}"));
        assert_eq!(row.matches('[').count(), 2, "{row}");
    }
    for label in ["timed steps", "flips/step", "rebuilds", "start-up s"] {
        assert!(
            out.lines().any(|l| l.starts_with(label)),
            "no {label} in\n{out}"
        );
    }

    let rows = read_csv(&csv);
    assert_eq!(rows.len(), 2 * 5, "{rows:?}");
    for n in [64, 256] {
        let of = |stage: &str| {
            rows.iter()
                .find(|r| r.cells == n && r.stage == stage)
                .unwrap_or_else(|| panic!("no {stage} at N = {n}: {rows:?}"))
        };
        for stage in ["step", "shape", "mesh", "forces", "move"] {
            let r = of(stage);
            let ns = r.ns_per_cell_step;
            assert!(ns.is_finite() && ns > 0.0, "{r:?}");
            assert!(r.low > 0.0 && r.low <= ns && ns <= r.high, "{r:?}");
            assert!(r.high.is_finite(), "{r:?}");
            assert_eq!(r.steps, 200, "{r:?}");
            assert!(
                r.flips_per_step.is_finite() && r.flips_per_step >= 0.0,
                "{r:?}"
            );
            assert_eq!(r.rebuilds, of("step").rebuilds, "{r:?}");
        }
    }
    let _ = std::fs::remove_file(&csv);
}

#[test]
fn the_parts_add_up_to_the_step() {
    // The parts are timed on the same trajectory as the whole, so they add up to
    // it. Compared by the fastest blocks, the ones a busy machine's scheduling
    // disturbed least (it only ever slows a block down), within a generous factor:
    // a check that the stages time the step, not of their speed. Short blocks (of
    // 10 steps, a millisecond or so) let some escape preemption; on an
    // oversubscribed machine even the fastest of 5 may not, so a failed comparison
    // is measured again, up to 3 times in all.
    let csv = file("parts.csv");
    let mut failed = Vec::new();
    for _ in 0..3 {
        let o = bench_steps(
            "100",
            &["--cells", "64,256", "--csv", csv.to_str().unwrap()],
        );
        stdout(&o);
        let rows = read_csv(&csv);
        failed.clear();
        for n in [64, 256] {
            let low = |stage: &str| {
                rows.iter()
                    .find(|r| r.cells == n && r.stage == stage)
                    .unwrap_or_else(|| panic!("no {stage} at N = {n}: {rows:?}"))
                    .low
            };
            let step = low("step");
            let parts: f64 = ["shape", "mesh", "forces", "move"].map(low).iter().sum();
            if !(parts > step / 3.0 && parts < 3.0 * step) {
                failed.push(format!(
                    "N = {n}: parts {parts} against step {step}: {rows:?}"
                ));
            }
        }
        if failed.is_empty() {
            break;
        }
    }
    let _ = std::fs::remove_file(&csv);
    assert!(failed.is_empty(), "{failed:?}");
}

#[test]
fn a_scene_without_a_substrate_has_no_shape_stage() {
    let out = stdout(&bench(&["--cells", "64", "--set", "disorder.kind=cell"]));
    assert!(out.contains("disorder.kind=\"cell\""), "{out}");
    let first = |l: &str| l.split_whitespace().next().map(String::from);
    let stages: Vec<String> = out.lines().filter_map(first).collect();
    assert!(!stages.iter().any(|s| s == "shape"), "{out}");
    for stage in ["step", "mesh", "forces", "move"] {
        assert!(stages.iter().any(|s| s == stage), "no {stage} in\n{out}");
    }
}

#[test]
fn a_scene_file_is_read_as_run_reads_it() {
    let scene = file("scene.toml");
    std::fs::write(&scene, "[disorder]\nkind = \"none\"\nsigma = 0\n").unwrap();
    let out = stdout(&bench(&["--cells", "64", scene.to_str().unwrap()]));
    assert!(out.contains("disorder.kind=\"none\""), "{out}");
    let _ = std::fs::remove_file(&scene);
}

#[test]
fn measure_reports_the_stages_a_scene_has() {
    let _one_at_a_time = timing();
    let opts = BenchOptions {
        steps: Some(40),
        warmup: Some(5),
        threads: 1,
    };
    let scene = |sets: &[&str]| {
        let mut all = vec!["tissue.cells=64".to_string(), "run.relax_steps=50".into()];
        all.extend(sets.iter().map(|s| s.to_string()));
        Scene::with_overrides("", &all).unwrap()
    };
    let row = measure(&scene(&[]), &opts).unwrap();
    assert_eq!((row.cells, row.steps, row.warmup_steps), (64, 40, 5));
    let stages: Vec<Stage> = row.stages.iter().map(|s| s.stage).collect();
    assert_eq!(stages, Stage::ALL);
    for s in &row.stages {
        assert!(
            s.low > 0.0 && s.low <= s.median && s.median <= s.high,
            "{s:?}"
        );
        assert!(s.high.is_finite(), "{s:?}");
    }
    // An active gas keeps no mesh: no mesh or force stage to report.
    let gas = scene(&[
        "disorder.kind=none",
        "disorder.sigma=0",
        "tissue.area_modulus=0",
        "tissue.perimeter_modulus=0",
    ]);
    let row = measure(&gas, &opts).unwrap();
    let stages: Vec<Stage> = row.stages.iter().map(|s| s.stage).collect();
    assert_eq!(stages, [Stage::Step, Stage::Move]);
    assert_eq!((row.flips_per_step, row.rebuilds), (0.0, 0));
}

/// Fails with a message containing every one of `words`, before measuring anything.
fn refused(args: &[&str], words: &[&str]) {
    let o = bin().arg("bench").args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} was accepted");
    assert!(o.stdout.is_empty(), "{args:?} measured before failing");
    assert!(
        !err.contains("relaxing"),
        "{args:?} started before failing: {err}"
    );
    for w in words {
        assert!(err.contains(w), "{args:?}: no `{w}` in: {err}");
    }
}

#[test]
fn bad_values_are_refused_naming_them() {
    refused(&["--cells", "0"], &["tissue.cells", "= 0", "--cells", "32"]);
    refused(&["--cells", "3"], &["tissue.cells", "= 3", "--cells", "32"]);
    // Every N is checked before the first is measured.
    refused(&["--cells", "64,3"], &["= 3", "--cells"]);
    refused(&["--cells", "abc"], &["abc", "--cells"]);
    refused(
        &["--cells", "64", "--steps", "0"],
        &["--steps", "0 timed steps"],
    );
    refused(&["--steps", "-5"], &["-5"]);
    refused(
        &["--set", "tissue.cells=64"],
        &["tissue.cells=64", "--cells"],
    );
    refused(&["--set", "run.dt=7"], &["run.dt", "7"]);
    refused(&["no-such-scene.toml"], &["no-such-scene.toml"]);
    // A CSV that could not be written would lose the whole bench.
    let missing = "/no-such-confluent-folder/x.csv";
    refused(
        &["--cells", "64", "--csv", missing],
        &["--csv", missing, "no folder"],
    );
    let folder = std::env::temp_dir();
    let folder = folder.to_str().unwrap();
    refused(
        &["--cells", "64", "--csv", folder],
        &["--csv", "is a folder"],
    );
}
