//! `trajectory.gsd` through real kills: a run killed with SIGKILL at several moments
//! leaves a file that opens with whole frames only, and resumed to its end holds
//! every frame of the uninterrupted run exactly once, bit for bit.

use confluent::gsd::Reader;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-traj-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SETS: [&str; 9] = [
    "tissue.cells=1024",
    "disorder.kind=cell",
    "run.relax_steps=500",
    "run.steps=8000",
    "run.checkpoint_every=2000",
    "observe.rigidity=true",
    "observe.every=100",
    "output.trajectory_every=200",
    "output.trajectory_fields=p0,area,perimeter,theta,cluster_pref,cluster_shape",
];

fn run(out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_confluent"));
    c.arg("run").arg("--quiet").arg("--out").arg(out);
    c.args(extra);
    // A resumed run continues the scene of its checkpoint: it takes no --set.
    if !extra.contains(&"--resume") {
        for s in SETS {
            c.args(["--set", s]);
        }
    }
    c
}

/// Every frame is whole, and frame k is of production step 200 k.
fn frames_in_order(path: &Path) -> u64 {
    let mut r = Reader::open(path).unwrap();
    for k in 0..r.frames() {
        let f = r.frame(k).unwrap();
        assert_eq!(f.step, 200 * k, "frame {k}");
        assert_eq!(f.position.len(), 1024);
        assert_eq!(f.log.len(), 6, "frame {k} is whole");
    }
    r.frames()
}

#[test]
fn a_killed_run_leaves_whole_frames_and_resumes_each_frame_once() {
    let whole = tmp("whole");
    assert!(run(&whole, &[]).output().unwrap().status.success());
    let file = |d: &Path| d.join("trajectory.gsd");
    assert_eq!(frames_in_order(&file(&whole)), 41);
    let cut = tmp("cut");
    let mut kills = 0;
    let stamp = |d: &Path| {
        std::fs::metadata(d.join("checkpoint.json"))
            .and_then(|m| m.modified())
            .ok()
    };
    for _ in 0..3 {
        // Killed a moment after a new checkpoint: between checkpoints, amid frames.
        let before = stamp(&cut);
        let flag: &[&str] = if before.is_some() { &["--resume"] } else { &[] };
        let mut child = run(&cut, flag)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        while child.try_wait().unwrap().is_none() && stamp(&cut) == before {
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(100));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
        frames_in_order(&file(&cut));
        if cut.join("summary.json").exists() {
            break;
        }
    }
    assert!(kills >= 2, "the run finished before it was killed twice");
    if !cut.join("summary.json").exists() {
        let o = run(&cut, &["--resume"]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(frames_in_order(&file(&cut)), 41);
    let (mut a, mut b) = (
        Reader::open(&file(&whole)).unwrap(),
        Reader::open(&file(&cut)).unwrap(),
    );
    for k in 0..41 {
        assert_eq!(a.frame(k).unwrap(), b.frame(k).unwrap(), "frame {k}");
    }
    for f in ["positions.npy", "msd.csv", "observables.csv"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(cut.join(f)).unwrap(),
            "{f}"
        );
    }
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&cut);
}
