//! The `confluent` binary as a user drives it: flags, pipes, stdin.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
}

/// What a command printed, its errors first.
fn said(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string() + &String::from_utf8_lossy(&o.stdout)
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const HEX64: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/data/hex64.txt");
const SMALL: [&str; 10] = [
    "--set",
    "tissue.cells=256",
    "--set",
    "disorder.kind=cell",
    "--set",
    "run.relax_steps=50",
    "--set",
    "run.steps=200",
    "--set",
    "run.checkpoint_every=100",
];

/// Runs `cmd` with both output pipes closed at once by the reader: whatever it
/// writes meets a broken pipe. Returns the exit status.
fn with_closed_pipes(mut cmd: Command) -> std::process::ExitStatus {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    child.wait().unwrap()
}

#[test]
fn a_closed_stdout_or_stderr_never_panics_or_loses_a_run() {
    // Output well beyond a pipe's buffer, so writing it must meet the closed pipe.
    let big = dir("big.txt");
    let mut text = String::from("4096 64\n");
    for k in 0..4096u64 {
        let j = (k * 2654435761 % 1000) as f64 / 4000.0;
        text.push_str(&format!(
            "{} {} 3.8\n",
            (k % 64) as f64 + j,
            (k / 64) as f64 + 0.5 * j
        ));
    }
    std::fs::write(&big, text).unwrap();
    let mut forces = bin();
    forces.arg("forces").arg(&big);
    let status = with_closed_pipes(forces);
    // An error exit (the output could not be written), never a panic (101).
    assert_eq!(status.code(), Some(1));
    std::fs::remove_file(&big).unwrap();
    let out = dir("closed");
    let mut run = bin();
    run.arg("run").args(SMALL).arg("--out").arg(&out);
    let status = with_closed_pipes(run);
    assert!(status.success(), "{status:?}");
    assert!(out.join("summary.json").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn negative_moduli_get_the_modulus_error() {
    for arg in [["--ka", "-1"], ["--kp", "-2.5"]] {
        let o = bin().args(["forces", HEX64]).args(arg).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains(&format!("{} must be finite and non-negative", arg[0])),
            "{e}"
        );
    }
}

#[test]
fn resume_print_scene_prints_the_checkpoints_scene() {
    let out = dir("print");
    let o = bin()
        .args(["run", "-q"])
        .args(SMALL)
        .args(["--set", "run.seed=77", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args(["run", "--resume", "--print-scene", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.contains("seed = 77") && text.contains("cells = 256"),
        "{text}"
    );
    // And resuming the finished run says so, changing nothing.
    let before = std::fs::read(out.join("summary.json")).unwrap();
    let o = bin()
        .args(["run", "--resume", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("is finished"));
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), before);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_scene_reads_from_stdin() {
    let mut child = bin()
        .args(["run", "-", "--print-scene", "--set", "run.dt=.005"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"[tissue]\ncells = 400\n")
        .unwrap();
    let o = child.wait_with_output().unwrap();
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.contains("cells = 400") && text.contains("dt = 0.005"),
        "{text}"
    );
}

#[test]
fn help_says_what_exists() {
    let o = bin().arg("--help").output().unwrap();
    let text = String::from_utf8(o.stdout).unwrap().to_lowercase();
    for present in [
        "run",
        "forces",
        "sweep",
        "merge",
        "analyze",
        "reproduce",
        "movie",
    ] {
        assert!(text.contains(present), "help lacks {present}: {text}");
    }
    let o = bin().args(["run", "--help"]).output().unwrap();
    let text = String::from_utf8(o.stdout).unwrap();
    for key in [
        "shape_index",
        "rotational_diffusion",
        "fit_from_step",
        "relax_max_move",
        "-q, --quiet",
    ] {
        assert!(text.contains(key), "run --help lacks {key}");
    }
}

#[test]
fn errors_blame_what_the_user_wrote() {
    let o = bin()
        .args([
            "run",
            "--print-scene",
            "--set",
            "run.steps=1000",
            "--set",
            "tissue.cells=1000",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args(["run", "--print-scene", "--set", "run.steps=0"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("`run.steps` = 0 (from --set)") && !e.contains("default scene"),
        "{e}"
    );
}

#[test]
#[cfg(unix)]
fn slurm_scripts_from_stdin_quote_the_folder_and_pass_submit_args_on() {
    // A space and a `%` in the folder: the scripts must quote the one and escape
    // the other (sbatch reads `%` in --output as a pattern).
    let base = dir("slurm");
    let out = base.join("my sweep %x");
    let sweep = "[tissue]\ncells = 64\n[run]\nrelax_steps = 10\nsteps = 100\nfit_from_step = 0\nmsd_every = 10\ncheckpoint_every = 50\n[sweep]\nsamples = 3\n";
    let mut child = bin()
        .args(["sweep", "-", "--out"])
        .arg(&out)
        .args(["--slurm", "--shards", "2", "--time-per-shard", "0-00:05:00"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(sweep.as_bytes())
        .unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = out.canonicalize().unwrap();
    assert_eq!(
        std::fs::read_to_string(out.join("sweep.toml")).unwrap(),
        sweep
    );
    let array = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    let shown = out.display().to_string();
    for line in [
        "#SBATCH --array=0-1\n".to_string(),
        "#SBATCH --time=0-00:05:00\n".to_string(),
        format!(
            "#SBATCH --output=\"{}/slurm-%A_%a.out\"\n",
            shown.replace('%', "%%")
        ),
        format!("--out '{shown}' --shard \"$SLURM_ARRAY_TASK_ID/2\" --jobs 1"),
    ] {
        assert!(array.contains(&line), "sweep.sbatch lacks {line}:\n{array}");
    }
    // submit.sh against a stand-in sbatch that logs its arguments, one per line.
    let fake = base.join("bin");
    std::fs::create_dir_all(&fake).unwrap();
    let log = base.join("sbatch.log");
    std::fs::write(
        fake.join("sbatch"),
        format!(
            "#!/bin/bash\nprintf '%s\\n' \"$@\" -- >> '{}'\necho \"$((RANDOM % 100 + 100));cluster\"\n",
            log.display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(fake.join("sbatch"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap());
    let o = Command::new(out.join("submit.sh"))
        .args(["--partition=short", "--account=lab x"])
        .env("PATH", path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8(o.stdout).unwrap();
    let calls = std::fs::read_to_string(&log).unwrap();
    let calls: Vec<Vec<&str>> = calls
        .split("--\n")
        .filter(|c| !c.is_empty())
        .map(|c| c.lines().collect())
        .collect();
    assert_eq!(calls.len(), 2, "{calls:?}");
    let sbatch = |name: &str| out.join(name).display().to_string();
    assert_eq!(
        calls[0],
        [
            "--parsable",
            "--partition=short",
            "--account=lab x",
            &sbatch("sweep.sbatch")
        ]
    );
    let id = said
        .strip_prefix("submitted array ")
        .and_then(|s| s.split(';').next())
        .unwrap();
    let dep = format!("--dependency=afterany:{id}");
    assert_eq!(
        calls[1],
        [
            "--parsable",
            "--partition=short",
            "--account=lab x",
            &dep,
            &sbatch("merge.sbatch")
        ]
    );
    std::fs::remove_dir_all(&base).unwrap();
}

/// `--resume` with a scene starts the run in a folder that holds none and
/// continues it in one that does: one command for a job that may be requeued.
/// A run of another scene is refused by the keys that differ, and left as it is.
#[test]
fn resume_with_a_scene_starts_or_continues_that_scene_only() {
    let out = dir("start-or-resume");
    let run = |extra: &[&str]| {
        bin()
            .args(["run", "-q", "--resume"])
            .args(SMALL)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    // No folder yet: the run starts.
    let o = run(&[]);
    assert!(o.status.success(), "{}", said(&o));
    assert!(said(&o).contains("D = "), "{}", said(&o));
    let msd = std::fs::read(out.join("msd.csv")).unwrap();
    // Killed after its final checkpoint: the same command finishes it.
    std::fs::remove_file(out.join("summary.json")).unwrap();
    std::fs::remove_file(out.join("msd.csv")).unwrap();
    let o = run(&[]);
    assert!(o.status.success(), "{}", said(&o));
    assert_eq!(std::fs::read(out.join("msd.csv")).unwrap(), msd);
    // Finished: nothing to do.
    let o = run(&[]);
    assert!(
        o.status.success() && said(&o).contains("is finished"),
        "{}",
        said(&o)
    );
    // Another scene's run is refused, naming the key, and not touched.
    let before = std::fs::read(out.join("summary.json")).unwrap();
    let o = run(&["--set", "tissue.shape_index=3.9"]);
    assert!(!o.status.success());
    let e = said(&o);
    assert!(e.contains("holds a run of another scene"), "{e}");
    assert!(e.contains("`tissue.shape_index` = 3.9, was 3.85"), "{e}");
    assert!(!e.contains("follow"), "{e}");
    // A key other defaults follow is named alone, and said to carry them.
    let longer = SMALL.map(|a| {
        if a == "run.steps=200" {
            "run.steps=400"
        } else {
            a
        }
    });
    let o = bin()
        .args(["run", "-q", "--resume"])
        .args(longer)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = said(&o);
    assert!(e.contains("`run.steps` = 400, was "), "{e}");
    assert!(!e.contains("run.fit_from_step"), "{e}");
    assert!(e.contains("and the defaults that follow it"), "{e}");
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), before);
    // Killed before its first checkpoint, the folder holds only its scene.toml:
    // another scene is refused, and the same command starts the run again.
    for e in std::fs::read_dir(&out).unwrap() {
        let p = e.unwrap().path();
        if p.file_name().unwrap() != "scene.toml" {
            let _ = std::fs::remove_file(&p).or_else(|_| std::fs::remove_dir_all(&p));
        }
    }
    let o = run(&["--set", "tissue.shape_index=3.9"]);
    assert!(!o.status.success());
    assert!(
        said(&o).contains("holds a run of another scene"),
        "{}",
        said(&o)
    );
    let o = run(&[]);
    assert!(o.status.success(), "{}", said(&o));
    assert_eq!(std::fs::read(out.join("msd.csv")).unwrap(), msd);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn force_and_resume_without_a_scene_take_set_on_the_folders_scene() {
    let out = dir("own-scene");
    let o = bin()
        .args(["run", "-q"])
        .args(SMALL)
        .args(["--set", "tissue.shape_index=3.9", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", said(&o));
    // Unfinished, as after a kill past the last checkpoint.
    std::fs::remove_file(out.join("summary.json")).unwrap();
    // Only the key given differs from the run's scene, and it is the one named.
    let o = bin()
        .args(["run", "--resume", "--set", "run.steps=400", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = said(&o);
    assert!(e.contains("(`run.steps` = 400, was 200;"), "{e}");
    assert!(!e.contains("tissue.cells") && !e.contains("more"), "{e}");
    // --force with no SCENE starts the folder's own scene again, --set on top,
    // and the followers of a changed key follow it.
    let o = bin()
        .args([
            "run",
            "--force",
            "--set",
            "run.dt=0.005",
            "--set",
            "run.steps=400",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", said(&o));
    assert!(
        said(&o).contains("starts again the scene in"),
        "{}",
        said(&o)
    );
    let scene = std::fs::read_to_string(out.join("scene.toml")).unwrap();
    for line in [
        "cells = 256",
        "kind = \"cell\"",
        "shape_index = 3.9",
        "dt = 0.005",
        "steps = 400",
        "fit_from_step = 100",
    ] {
        assert!(scene.lines().any(|l| l == line), "{line} in\n{scene}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_finished_run_with_the_users_files_beside_it_stays_finished() {
    let out = dir("finished-plus");
    let run = |extra: &[&str]| {
        bin()
            .args(["run", "-q"])
            .args(SMALL)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    assert!(run(&[]).status.success());
    let summary = std::fs::read(out.join("summary.json")).unwrap();
    std::fs::write(out.join("notes.txt"), "the user's\n").unwrap();
    let o = run(&["--resume"]);
    let said = said(&o);
    assert!(o.status.success() && said.contains("is finished"), "{said}");
    assert!(!run(&["--force"]).status.success());
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), summary);
    assert!(out.join("notes.txt").exists());
    std::fs::remove_dir_all(&out).unwrap();
}
