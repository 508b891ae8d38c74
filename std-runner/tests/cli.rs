//! The `confluent` binary as a user drives it: flags, pipes, stdin.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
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
    for present in ["run", "forces", "sweep", "merge"] {
        assert!(text.contains(present), "help lacks {present}: {text}");
    }
    for absent in ["analy", "reproduce"] {
        assert!(!text.contains(absent), "help mentions {absent}: {text}");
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
