//! `confluent sweep` and `confluent merge` as a user runs them: the expansion is
//! stable, shards merge to the unsharded table, a killed sweep finishes with
//! nothing lost or done twice, and bad sweep files are refused before any run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(o: Output) -> String {
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Eight short runs: two shape indices x two disorder kinds x two samples.
const SMALL: &str = r#"
[tissue]
cells = 64
[run]
relax_steps = 100
steps = 300
checkpoint_every = 50
[sweep]
samples = 2
"tissue.shape_index" = { start = 3.8, stop = 3.85, step = 0.05 }
"disorder.kind" = ["cell", "substrate"]
"#;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A CSV line's fields, quotes undone.
fn csv_fields(line: &str) -> Vec<String> {
    let (mut fields, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    fields.push(cur);
    fields
}

/// The table without the columns that time the runs.
fn table(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<String>> = text.lines().map(csv_fields).collect();
    let timing: Vec<usize> = rows[0]
        .iter()
        .enumerate()
        .filter(|(_, h)| *h == "wall_seconds" || *h == "cell_steps_per_second")
        .map(|(i, _)| i)
        .collect();
    rows.into_iter()
        .map(|r| {
            r.into_iter()
                .enumerate()
                .filter(|(i, _)| !timing.contains(i))
                .map(|(_, v)| v)
                .collect()
        })
        .collect()
}

/// The expansion order, folder names, parameters and seeds of a small sweep file
/// never change (a golden listing): folders already on disk stay valid.
#[test]
fn expansion_is_stable() {
    let d = tmp("golden");
    let f = write(&d, "s.toml", SMALL);
    let text = ok(bin()
        .args(["sweep", f.to_str().unwrap(), "--out"])
        .arg(d.join("out"))
        .arg("--dry-run")
        .output()
        .unwrap());
    let listing: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(
        listing,
        [
            "shape_index=3.8/kind=cell/index=000\ttissue.shape_index=3.8 disorder.kind=cell run.index=0",
            "shape_index=3.8/kind=cell/index=001\ttissue.shape_index=3.8 disorder.kind=cell run.index=1",
            "shape_index=3.8/kind=substrate/index=000\ttissue.shape_index=3.8 disorder.kind=substrate run.index=0",
            "shape_index=3.8/kind=substrate/index=001\ttissue.shape_index=3.8 disorder.kind=substrate run.index=1",
            "shape_index=3.85/kind=cell/index=000\ttissue.shape_index=3.85 disorder.kind=cell run.index=0",
            "shape_index=3.85/kind=cell/index=001\ttissue.shape_index=3.85 disorder.kind=cell run.index=1",
            "shape_index=3.85/kind=substrate/index=000\ttissue.shape_index=3.85 disorder.kind=substrate run.index=0",
            "shape_index=3.85/kind=substrate/index=001\ttissue.shape_index=3.85 disorder.kind=substrate run.index=1",
        ]
    );
    assert!(text.contains("# 8 runs, 2.048e5 cell-steps"), "{text}");
    assert!(!d.join("out").exists(), "a dry run writes nothing");
    // Explicit run indices name their folders by value.
    let g = write(
        &d,
        "idx.toml",
        "[tissue]\ncells = 64\n[sweep]\n\"run.index\" = [5, 1070]\n",
    );
    let text = ok(bin()
        .args(["sweep", g.to_str().unwrap(), "--out"])
        .arg(d.join("idx"))
        .arg("--dry-run")
        .output()
        .unwrap());
    assert!(
        text.starts_with("index=0005\trun.index=5\nindex=1070\t"),
        "{text}"
    );
    // Seeds come from run.seed and run.index only.
    let out = d.join("run");
    ok(bin()
        .args([
            "sweep",
            f.to_str().unwrap(),
            "--quiet",
            "--set",
            "run.seed=9",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap());
    let rows = table(&out.join("table.csv"));
    let col = |name: &str| rows[0].iter().position(|h| h == name).unwrap();
    for r in &rows[1..] {
        assert_eq!(r[col("run.seed")], "9");
        assert_eq!(r[col("status")], "finished");
    }
    let scene =
        std::fs::read_to_string(out.join("shape_index=3.85/kind=cell/index=001/scene.toml"))
            .unwrap();
    assert!(
        scene.contains("index = 1") && scene.contains("seed = 9"),
        "{scene}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Shards (several K/M, one folder per shard) merged give the unsharded table,
/// value for value; M above the number of runs leaves some shards empty.
#[test]
fn shards_merge_to_the_unsharded_table() {
    let d = tmp("shards");
    let f = write(&d, "s.toml", SMALL);
    let whole = d.join("whole");
    ok(bin()
        .args([
            "sweep",
            f.to_str().unwrap(),
            "--quiet",
            "--jobs",
            "2",
            "--out",
        ])
        .arg(&whole)
        .output()
        .unwrap());
    let want = table(&whole.join("table.csv"));
    assert_eq!(want.len(), 9);
    for m in [3usize, 11] {
        let dirs: Vec<PathBuf> = (0..m).map(|k| d.join(format!("m{m}-{k}"))).collect();
        for (k, dir) in dirs.iter().enumerate() {
            ok(bin()
                .args(["sweep", f.to_str().unwrap(), "--quiet", "--jobs", "1"])
                .arg("--shard")
                .arg(format!("{k}/{m}"))
                .arg("--out")
                .arg(dir)
                .output()
                .unwrap());
            assert!(!dir.join("table.csv").exists(), "a shard writes no table");
        }
        let merged = d.join(format!("merged-{m}.csv"));
        let o = bin()
            .arg("merge")
            .args(&dirs)
            .arg("--out")
            .arg(&merged)
            .output()
            .unwrap();
        ok(o);
        assert_eq!(table(&merged), want, "M = {m}");
    }
    // A missing shard is named, and its rows say so.
    let o = bin()
        .arg("merge")
        .arg(d.join("m3-0"))
        .arg(d.join("m3-1"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("missing: "), "{stderr}");
    assert!(String::from_utf8_lossy(&o.stdout).contains(",missing,"));
    // Folders of different sweeps are refused.
    let other = d.join("other");
    ok(bin()
        .args([
            "sweep",
            f.to_str().unwrap(),
            "--quiet",
            "--set",
            "run.seed=2",
            "--out",
        ])
        .arg(&other)
        .output()
        .unwrap());
    let o = bin().arg("merge").arg(&whole).arg(&other).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds another sweep"));
    let _ = std::fs::remove_dir_all(&d);
}

/// A sweep killed with SIGKILL at several moments and run again ends with the
/// uninterrupted sweep's table; every run finishes exactly once (sweep.log) and no
/// file is partial (every table row is finished, every run's outputs are whole).
#[test]
fn a_killed_sweep_finishes_with_nothing_lost_or_done_twice() {
    let d = tmp("kill");
    // Long enough that the first two launches cannot finish on a fast machine
    // (at 3000 steps the whole sweep took 0.3 s, under the first two waits).
    let f = write(&d, "s.toml", &SMALL.replace("steps = 300", "steps = 30000"));
    let whole = d.join("whole");
    ok(bin()
        .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
        .arg(&whole)
        .output()
        .unwrap());
    let out = d.join("killed");
    let mut kills = 0;
    for wait_ms in [150u64, 400, 300, 700, 500, 900] {
        let mut child = bin()
            .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(wait_ms));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
    }
    assert!(
        kills >= 2,
        "the sweep finished before it could be killed twice"
    );
    ok(bin()
        .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    assert_eq!(
        table(&out.join("table.csv")),
        table(&whole.join("table.csv"))
    );
    let log = std::fs::read_to_string(out.join("sweep.log")).unwrap();
    let finished: Vec<&str> = log.lines().filter(|l| l.starts_with("finish ")).collect();
    let mut unique = finished.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), finished.len(), "a run finished twice:\n{log}");
    // A kill between a run's summary.json and the log's line (a busy machine
    // can pause the sweep there) loses that line only: the run is then skipped
    // as finished, and the tables above are equal.
    assert!(
        finished.len() <= 8 && finished.len() + kills >= 8,
        "{kills} kills:\n{log}"
    );
    assert!(
        log.lines().any(|l| l.starts_with("resume ")),
        "nothing was resumed:\n{log}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Every bad sweep file is refused before any run, with a non-zero exit, an error
/// naming the problem, and no folder created.
#[test]
fn bad_sweep_files_are_refused_before_any_run() {
    let d = tmp("bad");
    let cases: &[(&str, &str)] = &[
        (
            "[sweep]\n\"tissue.shape_idx\" = [3.8]\n",
            "`tissue.shape_idx`: not a scene key",
        ),
        (
            "[sweep]\nshape_index = [3.8]\n",
            "`shape_index`: not a scene key",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = []\n",
            "the list is empty",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = { start = 3.8, stop = 3.9, step = 0 }\n",
            "range step is 0",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = { start = 3.8, stop = 3.9, step = -0.01 }\n",
            "flip its sign",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = { start = 3.8, stop = 3.9 }\n",
            "the range needs `step`",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = { start = 3.8, stop = 3.9, step = 0.1, by = 2 }\n",
            "unknown range field `by`",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = { start = 1, stop = 20, step = 0.0001 }\n",
            "more than 100000: check the ranges, or pass --yes",
        ),
        (
            "[sweep]\n\"disorder.kind\" = [\"cell\", \"tiles\"]\n",
            "disorder.kind",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = [3.8, 300]\n",
            "tissue.shape_index = 300",
        ),
        ("[sweep]\nsamples = 0\n", "samples = 0"),
        (
            "[sweep]\n\"tissue.shape_index\" = [3.8, 3.80]\n",
            "has the value 3.8 twice",
        ),
        (
            "[sweep]\n\"tissue.cells\" = [64, 64.5]\n",
            "[sweep] `tissue.cells` value `64.5`",
        ),
        (
            "[sweep]\n\"tissue.shape_index\" = [3.8, 300]\n",
            "(from [sweep])",
        ),
        ("[sweep]\n", "has no axes"),
        (
            "[tisue]\ncells = 64\n[sweep]\nsamples = 2\n",
            "unknown key `tisue`",
        ),
        ("[tissue]\ncells = 64\n", "no [sweep] table"),
        // The samples number run.index: one the scene sets would be replaced.
        (
            "[run]\nindex = 5\n[sweep]\nsamples = 2\n",
            "run.index = 5: [sweep] samples = 2 numbers the samples' run.index 0 to 1",
        ),
    ];
    for (i, (text, want)) in cases.iter().enumerate() {
        let f = write(&d, &format!("bad{i}.toml"), text);
        let out = d.join(format!("out{i}"));
        let o = bin()
            .args(["sweep", f.to_str().unwrap(), "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{text}: accepted");
        assert!(e.contains(want), "{text}: error {e:?} lacks {want:?}");
        assert!(!out.exists(), "{text}: created the folder");
    }
    // A swept key given to --set as well.
    let f = write(&d, "s.toml", SMALL);
    let o = bin()
        .args([
            "sweep",
            f.to_str().unwrap(),
            "--set",
            "disorder.kind=none",
            "--out",
        ])
        .arg(d.join("set"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("names a swept key"));
    // `run` refuses a sweep file, saying what to use.
    let o = bin()
        .args(["run", f.to_str().unwrap(), "--out"])
        .arg(d.join("run"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("use `confluent sweep`")
            || String::from_utf8_lossy(&o.stderr).contains("with `confluent sweep`")
    );
    assert!(!d.join("run").exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// Every shipped sweep file expands and validates (the cost column of its README
/// is what these counts give).
#[test]
fn shipped_sweep_files_expand() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/sweeps");
    let mut seen = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let text = std::fs::read_to_string(&p).unwrap();
            let s = confluent::sweep::Sweep::parse(&text, &[], false)
                .unwrap_or_else(|e| panic!("{}: {e:#}", p.display()));
            assert!(!s.runs.is_empty());
            seen += 1;
        }
    }
    assert!(seen >= 10, "{seen} sweep files");
}

/// A run that fails (here a blow-up) records its error in its folder and in the
/// table; the sweep finishes the other runs and exits non-zero naming it. Run
/// again, the failure is reported, not repeated.
#[test]
fn a_failed_run_is_recorded_and_the_sweep_goes_on() {
    let d = tmp("failed");
    let f = write(
        &d,
        "s.toml",
        r#"
[tissue]
cells = 256
[disorder]
kind = "substrate"
[motility]
v0 = 1.0
[run]
relax_steps = 300
steps = 1500
[sweep]
"run.dt" = [0.005, 0.1]
"#,
    );
    let out = d.join("out");
    let o = bin()
        .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("failed: dt=0.1") && e.contains("1 of 2 runs failed"),
        "{e}"
    );
    assert!(out.join("dt=0.1/failed.json").exists());
    let rows = table(&out.join("table.csv"));
    let col = |name: &str| rows[0].iter().position(|h| h == name).unwrap();
    assert_eq!(rows[1][col("status")], "finished");
    assert_eq!(rows[2][col("status")], "failed");
    assert!(rows[2][col("error")].contains("blew up"), "{:?}", rows[2]);
    let again = bin()
        .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(!again.status.success());
    assert!(
        text.contains("0 ran, 0 resumed, 1 already finished, 1 failed"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// `confluent analyze` on a merged table: one row per point, D's mean over the
/// samples with its standard error, the observers' chi; and the errors a table
/// without a column or with a single sample per point gets.
#[test]
fn analyze_reduces_a_table_per_point() {
    let d = tmp("analyze");
    let f = write(
        &d,
        "s.toml",
        &SMALL.replace("[sweep]", "[observe]\nrigidity = true\n[sweep]"),
    );
    let out = d.join("out");
    ok(bin()
        .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    let text = ok(bin()
        .arg("analyze")
        .arg(out.join("table.csv"))
        .arg("--out")
        .arg(d.join("a"))
        .output()
        .unwrap());
    assert!(text.contains("4 points"), "{text}");
    let points = table(&d.join("a/points.csv"));
    let rows = table(&out.join("table.csv"));
    let pc = |name: &str| points[0].iter().position(|h| h == name).unwrap();
    let rc = |name: &str| rows[0].iter().position(|h| h == name).unwrap();
    assert_eq!(points.len(), 5);
    for h in [
        "samples",
        "D",
        "D_se",
        "chi_pref",
        "chi_pref_se",
        "phi_shape",
        "tau_var_se",
    ] {
        pc(h);
    }
    // The first point's D: the mean of its two samples, and the error of that mean.
    let ds: Vec<f64> = rows[1..3]
        .iter()
        .map(|r| r[rc("D")].parse().unwrap())
        .collect();
    let mean = (ds[0] + ds[1]) / 2.0;
    let se = (ds[0] - ds[1]).abs() / 2.0;
    let got: f64 = points[1][pc("D")].parse().unwrap();
    let got_se: f64 = points[1][pc("D_se")].parse().unwrap();
    assert!((got - mean).abs() < 1e-15 && (got_se - se).abs() < 1e-15);
    assert_eq!(points[1][pc("samples")], "2");
    // A table without D, and a point with one sample.
    let bad = write(
        &d,
        "bad.csv",
        "tissue.shape_index,run.index,status,q_mean\n3.8,0,finished,3.9\n",
    );
    let o = bin()
        .arg("analyze")
        .arg(&bad)
        .arg("--out")
        .arg(d.join("b"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("no `D` column"));
    let single = d.join("single.csv");
    let mut lines: Vec<String> = std::fs::read_to_string(out.join("table.csv"))
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    lines.remove(2);
    std::fs::write(&single, lines.join("\n")).unwrap();
    let o = bin()
        .arg("analyze")
        .arg(&single)
        .arg("--out")
        .arg(d.join("c"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && e.contains("has 1 finished runs: an error over samples needs at least 2"),
        "{e}"
    );
    // The derived results: every file, and the scene's values in each point.
    for f in [
        "collapse.csv",
        "percolation.csv",
        "onset.csv",
        "analysis.json",
    ] {
        assert!(d.join("a").join(f).is_file(), "{f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("a/analysis.json")).unwrap()).unwrap();
    assert_eq!(json["points"], 4);
    assert!(json["notes"].as_array().unwrap().iter().any(|n| {
        n.as_str()
            .unwrap()
            .contains("no homogeneous point at p0 = 3.8")
    }));
    assert_eq!(points[1][pc("kind")], rows[1][rc("scene.disorder.kind")]);
    for (flag, value, says) in [
        (
            "--fr-star",
            "1.5",
            "--fr-star 1.5: a rigid fraction between 0 and 1",
        ),
        (
            "--p0-range",
            "3.9,3.7",
            "--p0-range 3.9,3.7: give two numbers, the first below",
        ),
    ] {
        let o = bin()
            .arg("analyze")
            .arg(out.join("table.csv"))
            .args(["--out", d.join("e").to_str().unwrap(), flag, value])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(says), "{e}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// A run whose checkpoint cannot be read (an edit or damage: ours are written
/// atomically) is reported, naming its file, and left as it is; the sweep's other
/// runs go on, and once the folder is removed the sweep runs it again.
#[test]
fn an_unreadable_checkpoint_is_reported_not_replaced() {
    let d = tmp("unreadable");
    let f = write(&d, "s.toml", SMALL);
    let out = d.join("out");
    let sweep = || {
        bin()
            .args(["sweep", f.to_str().unwrap(), "--quiet", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    ok(sweep());
    let whole = table(&out.join("table.csv"));
    // Make one run unfinished, with a damaged checkpoint.
    let run = out.join("shape_index=3.8/kind=cell/index=001");
    assert!(run.join("checkpoint.json").exists(), "{}", run.display());
    for e in std::fs::read_dir(&run).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_str().unwrap().to_string();
        if name != "scene.toml" && name != "checkpoint.json" {
            std::fs::remove_file(p).unwrap();
        }
    }
    let damaged = "{\"state\": {\"step\": 12, \"x\": [0.5, NaN";
    std::fs::write(run.join("checkpoint.json"), damaged).unwrap();
    let o = sweep();
    let err = String::from_utf8_lossy(&o.stderr).to_string() + &String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("checkpoint cannot be read") && err.contains("checkpoint.json"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(run.join("checkpoint.json")).unwrap(),
        damaged
    );
    // Logged and tabled as the failure it is, and no failed.json promised.
    let log = std::fs::read_to_string(out.join("sweep.log")).unwrap();
    assert!(
        log.lines()
            .any(|l| l == "fail shape_index=3.8/kind=cell/index=001"),
        "{log}"
    );
    assert!(!err.contains("failed.json"), "{err}");
    let rows = std::fs::read_to_string(out.join("table.csv")).unwrap();
    assert!(rows.contains("its checkpoint cannot be read"), "{rows}");
    std::fs::remove_dir_all(&run).unwrap();
    ok(sweep());
    assert_eq!(table(&out.join("table.csv")), whole);
    let _ = std::fs::remove_dir_all(&d);
}
