//! A run or a sweep stopped by SIGTERM or SIGINT (a SLURM time limit, Ctrl-C)
//! keeps every step it took: a checkpoint of the step it stopped at, no
//! `failed.json`, the signal's exit status, and a resume to the bits of a run
//! never stopped.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-interrupt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn shown(o: &Output) -> String {
    format!(
        "status {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `c` started with both output pipes kept.
fn spawned(mut c: Command) -> Child {
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits until `path` exists (the child is past its start-up).
fn wait_for(child: &mut Child, path: &Path) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !path.exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the process ended before writing {}",
            path.display()
        );
        assert!(
            Instant::now() < deadline,
            "no {} after 120 s",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends `signal` to `child`.
fn send(child: &Child, signal: &str) {
    let sent = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success(), "kill -{signal} failed");
}

/// Waits until `path` exists, then sends `signal`, and waits for the end.
fn signal_once_written(mut child: Child, path: &Path, signal: &str) -> Output {
    wait_for(&mut child, path);
    send(&child, signal);
    child.wait_with_output().unwrap()
}

fn checkpoint_step(dir: &Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("checkpoint.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["state"]["step"]
        .as_u64()
        .expect("a step in the checkpoint")
}

const OUTPUTS: [&str; 5] = [
    "positions.npy",
    "theta.npy",
    "area.npy",
    "perimeter.npy",
    "msd.csv",
];

#[test]
fn a_signalled_run_checkpoints_its_step_and_resumes_to_the_same_bits() {
    let root = tmp("run");
    // Long enough (some seconds) that the signal lands mid-run; checkpoints
    // every 2000 steps, the first of which says the run is stepping.
    let sets = [
        "tissue.cells=256",
        "run.relax_steps=500",
        "run.steps=40000",
        "run.checkpoint_every=2000",
    ];
    let args = |out: &Path| {
        let mut c = bin();
        c.args(["run", "-q", "--out"]).arg(out);
        for s in sets {
            c.args(["--set", s]);
        }
        c
    };
    let (stopped, whole) = (root.join("stopped"), root.join("whole"));
    let child = spawned(args(&stopped));
    let o = signal_once_written(child, &stopped.join("checkpoint.json"), "TERM");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{}", shown(&o));
    assert!(err.contains("interrupted by SIGTERM at step"), "{err}");
    assert!(err.contains("--resume"), "{err}");
    assert!(!err.contains("error"), "{err}");
    assert!(!stopped.join("failed.json").exists());
    assert!(!stopped.join("summary.json").exists());
    let at = checkpoint_step(&stopped);
    assert!(at > 0 && at < 40_500, "checkpoint at step {at}");
    assert!(
        err.contains(&format!("at step {at} (production step {}", at - 500)),
        "{err}"
    );

    let resumed = bin()
        .args(["run", "-q", "--resume", "--out"])
        .arg(&stopped)
        .output()
        .unwrap();
    assert!(resumed.status.success(), "{}", shown(&resumed));
    let o = args(&whole).output().unwrap();
    assert!(o.status.success(), "{}", shown(&o));
    for f in OUTPUTS {
        let (a, b) = (
            std::fs::read(stopped.join(f)).unwrap(),
            std::fs::read(whole.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs after a stop at step {at} and a resume");
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_signalled_sweep_stops_its_runs_at_checkpoints_and_starts_no_more() {
    let root = tmp("sweep");
    let file = root.join("sweep.toml");
    std::fs::write(
        &file,
        "[tissue]\ncells = 256\n[run]\nrelax_steps = 500\nsteps = 20000\ncheckpoint_every = 2000\n\
         [sweep]\n\"tissue.shape_index\" = [3.7, 3.8, 3.9]\n",
    )
    .unwrap();
    let out = root.join("out");
    let sweep = || {
        let mut c = bin();
        c.arg("sweep")
            .arg(&file)
            .args(["--jobs", "1", "-q", "--out"]);
        c.arg(&out);
        c
    };
    let child = spawned(sweep());
    let first = out.join("shape_index=3.7").join("checkpoint.json");
    let o = signal_once_written(child, &first, "INT");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{}", shown(&o));
    assert!(err.contains("interrupted by SIGINT"), "{err}");
    assert!(err.contains("the same command resumes"), "{err}");
    let log = std::fs::read_to_string(out.join("sweep.log")).unwrap();
    assert!(log.contains("interrupt "), "{log}");
    assert!(!log.contains("fail "), "{log}");
    // One run at a time: the stopped one is the only one started.
    assert_eq!(log.matches("start ").count(), 1, "{log}");
    assert!(!out.join("shape_index=3.8").exists(), "{log}");
    let run = first.parent().unwrap();
    assert!(!run.join("failed.json").exists());
    assert!(checkpoint_step(run) > 0);

    let o = sweep().output().unwrap();
    assert!(o.status.success(), "{}", shown(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("3 runs: 2 ran, 1 resumed, 0 already finished, 0 failed"),
        "{said}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A second signal, of another kind so that the two cannot merge, stops the
/// run at once: it says so and what is kept, with the second signal's status,
/// and the checkpoint written before it still resumes.
#[test]
fn a_second_signal_stops_at_once_and_says_so() {
    let root = tmp("second");
    let out = root.join("run");
    // Big enough that its checkpoint takes some milliseconds to write, with a
    // first checkpoint early.
    let sets = [
        "tissue.cells=4096",
        "run.relax_steps=100",
        "run.steps=100000",
        "run.checkpoint_every=50",
    ];
    let mut c = bin();
    c.args(["run", "-q", "--out"]).arg(&out);
    for s in sets {
        c.args(["--set", s]);
    }
    let mut child = spawned(c);
    wait_for(&mut child, &out.join("checkpoint.json"));
    let pid = child.id();
    let both = format!("kill -INT {pid}; kill -TERM {pid}");
    let _ = Command::new("sh").args(["-c", &both]).status().unwrap();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        [Some(130), Some(143)].contains(&o.status.code()),
        "{}",
        shown(&o)
    );
    assert!(err.contains("a second signal stopped it at once"), "{err}");
    assert!(
        err.contains("--resume continues from the last checkpoint"),
        "{err}"
    );
    let at = checkpoint_step(&out);
    assert!(at >= 50, "checkpoint at step {at}");
    // The folder resumes (and is cut short here: the point is that it starts).
    let mut c = bin();
    c.args(["run", "-q", "--resume", "--out"]).arg(&out);
    let child = spawned(c);
    std::thread::sleep(Duration::from_millis(300));
    let o = signal_once_written(child, &out.join("checkpoint.json"), "INT");
    assert_eq!(o.status.code(), Some(130), "{}", shown(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("interrupted by SIGINT"));
    let _ = std::fs::remove_dir_all(&root);
}

/// A signal while a run prepares (averaging a substrate, seconds to minutes)
/// stops it within a row of the average: no failed.json, no scene.toml left to
/// refuse the same command with, and the signal's status.
#[test]
fn a_signal_while_a_run_prepares_stops_it_and_keeps_nothing() {
    let root = tmp("prepare");
    let out = root.join("run");
    let mut c = bin();
    c.args(["run", "-q", "--out"]).arg(&out);
    // A disk of some 400 tile rows over 2048 x 2048 tiles: seconds to average.
    for s in [
        "tissue.cells=4096",
        "disorder.xi=12",
        "run.relax_steps=100",
        "run.steps=2000",
    ] {
        c.args(["--set", s]);
    }
    let child = spawned(c);
    std::thread::sleep(Duration::from_millis(300));
    send(&child, "INT");
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{}", shown(&o));
    assert!(err.contains("was stopped while it prepared"), "{err}");
    for f in ["scene.toml", "failed.json", "checkpoint.json"] {
        assert!(!out.join(f).exists(), "{f} left behind");
    }
    let _ = std::fs::remove_dir_all(&root);
}
