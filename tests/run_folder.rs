//! `confluent run`'s output folder: nothing written is lost, nothing foreign is
//! touched, and a finished run is never changed.

use confluent::config::Scene;
use confluent::run::{Folder, Outcome, RunOptions, Saved, checkpoint, inspect, run};
use confluent::simulation::Simulation;
use std::path::{Path, PathBuf};

fn scene(sets: &[&str]) -> Scene {
    let defaults = [
        "tissue.cells=256",
        "disorder.kind=cell",
        "run.relax_steps=100",
        "run.steps=400",
    ];
    confluent_suite::scene_with(&defaults, sets)
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-folder-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(out: &Path, resume: bool, force: bool) -> RunOptions {
    RunOptions {
        out: out.to_path_buf(),
        resume,
        force,
        progress: false,
        threads: None,
    }
}

/// Every file of the folder with its bytes.
fn snapshot(d: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    v.sort();
    v
}

/// [`snapshot`] but for the folder's lock, which a refused resume takes first.
fn unlocked(d: &Path) -> Vec<(String, Vec<u8>)> {
    snapshot(d).into_iter().filter(|f| f.0 != ".lock").collect()
}

fn summary(d: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
}

/// Writes into `d` what a run of `sc` killed after `steps` steps leaves: its
/// scene file and a checkpoint of that step, `wall` seconds in.
fn unfinished(d: &Path, sc: &Scene, steps: u64, wall: f64) {
    let mut part = Simulation::new(sc.clone()).unwrap();
    part.run_until(steps, &mut |_| {}).unwrap();
    std::fs::create_dir_all(d).unwrap();
    std::fs::write(d.join("scene.toml"), sc.to_toml()).unwrap();
    checkpoint(d, &part, wall).unwrap();
}

#[test]
fn resuming_a_finished_run_changes_nothing() {
    let d = dir("finished");
    let Outcome::Ran(_) = run(scene(&[]), &opts(&d, false, false)).unwrap() else {
        panic!("a fresh run runs")
    };
    assert_eq!(inspect(&d).unwrap(), Folder::Finished);
    let before = snapshot(&d);
    let Outcome::AlreadyFinished(s) = run(Scene::default(), &opts(&d, true, false)).unwrap() else {
        panic!("a finished run is not run again")
    };
    assert_eq!(s, summary(&d));
    assert_eq!(
        snapshot(&d),
        before,
        "resume of a finished run wrote something"
    );
    // Neither a fresh run nor --force touches it.
    for force in [false, true] {
        let e = run(scene(&[]), &opts(&d, false, force)).err().unwrap();
        assert!(format!("{e}").contains("finished run"), "{e}");
    }
    assert_eq!(snapshot(&d), before);
    std::fs::remove_dir_all(&d).unwrap();
}

/// A run killed after its last checkpoint but before its summary (the outputs may
/// be there, half the set) resumes to the same outputs as an uninterrupted run.
#[test]
fn a_run_killed_at_the_end_resumes_to_the_same_outputs() {
    let (whole, cut) = (dir("whole"), dir("cut"));
    // With the rigidity observers, whose final labels are observed again.
    let sc = scene(&["observe.rigidity=true", "disorder.kind=cell"]);
    run(sc.clone(), &opts(&whole, false, false)).unwrap();
    std::fs::create_dir_all(&cut).unwrap();
    for f in ["scene.toml", "checkpoint.json", "positions.npy"] {
        std::fs::copy(whole.join(f), cut.join(f)).unwrap();
    }
    assert!(matches!(
        inspect(&cut).unwrap(),
        Folder::Unfinished(Saved::At(501))
    ));
    run(Scene::default(), &opts(&cut, true, false)).unwrap();
    for f in [
        "msd.csv",
        "positions.npy",
        "p0.npy",
        "area.npy",
        "perimeter.npy",
        "theta.npy",
        "observables.csv",
        "cluster_pref.npy",
        "cluster_shape.npy",
    ] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(cut.join(f)).unwrap(),
            "{f}"
        );
    }
    let area: Vec<u8> = std::fs::read(cut.join("area.npy")).unwrap();
    assert!(
        area[128..].iter().any(|&b| b != 0),
        "areas are measured, not zeros"
    );
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&cut).unwrap();
}

/// The speed in the summary is every step over every process's wall time.
#[test]
fn speed_after_a_resume_counts_every_step() {
    let d = dir("speed");
    let sc = scene(&["run.checkpoint_every=200"]);
    unfinished(&d, &sc, 300, 7.5);
    let Outcome::Ran(s) = run(sc, &opts(&d, true, false)).unwrap() else {
        panic!()
    };
    assert!(s.wall_seconds > 7.5);
    let all = (s.relax_steps + s.steps) as f64 * s.cells as f64;
    assert!(
        (s.cell_steps_per_second - all / s.wall_seconds).abs() < 1e-9 * s.cell_steps_per_second
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_folder_that_is_not_a_run_is_never_written() {
    let sc = scene(&[]);
    // The user's own files, even with names a run writes.
    for files in [&["notes.txt"][..], &["msd.csv"], &["scene.toml", "data.h5"]] {
        let d = dir("foreign");
        std::fs::create_dir_all(&d).unwrap();
        for f in files {
            std::fs::write(d.join(f), b"mine").unwrap();
        }
        let before = snapshot(&d);
        for (resume, force) in [(false, false), (false, true), (true, false)] {
            let e = format!(
                "{:#}",
                run(sc.clone(), &opts(&d, resume, force)).err().unwrap()
            );
            let why = if files == ["msd.csv"] {
                "it has msd.csv but no scene.toml"
            } else {
                "it has files no run writes"
            };
            let refused = ["is not a confluent run's folder", "cannot be resumed"];
            assert!(refused.iter().any(|r| e.contains(r)), "{files:?}: {e}");
            assert!(e.contains(why), "{files:?}: {e}");
        }
        assert_eq!(snapshot(&d), before);
        std::fs::remove_dir_all(&d).unwrap();
    }
    // A file where the folder should be.
    let f = dir("a-file");
    std::fs::write(&f, b"mine").unwrap();
    // Refused when reading it as a folder, naming it (the system's words follow).
    let e = format!("{:#}", run(sc, &opts(&f, false, false)).err().unwrap());
    assert!(e.contains(&format!("reading {}", f.display())), "{e}");
    assert_eq!(std::fs::read(&f).unwrap(), b"mine");
    std::fs::remove_file(&f).unwrap();
}

/// A failed run says so in its folder; it is not overwritten by accident, resuming
/// it (which would fail again, bit for bit) is refused, and --force replaces it.
#[test]
fn a_failed_run_is_marked_and_can_be_replaced() {
    let d = dir("failed");
    let bad = scene(&["motility.v0=1", "run.dt=0.1", "run.checkpoint_every=100"]);
    let e = format!(
        "{:#}",
        run(bad.clone(), &opts(&d, false, false)).err().unwrap()
    );
    assert!(e.contains("blew up"), "{e}");
    let Folder::Failed { error, checkpoint } = inspect(&d).unwrap() else {
        panic!("not marked failed")
    };
    // Where it blows up depends on the noise; the checkpoint kept is the last
    // one before, at a multiple of 100.
    let kept: u64 = e
        .split_once("last checkpoint, at step ")
        .and_then(|(_, rest)| rest.split_once(", is kept"))
        .and_then(|(step, _)| step.parse().ok())
        .unwrap_or_else(|| panic!("{e}"));
    assert!(
        e.ends_with(&error) && kept > 0 && kept.is_multiple_of(100),
        "{e}"
    );
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("failed.json")).unwrap()).unwrap();
    let failed = record["failed_at_step"].as_u64().unwrap();
    // `failed_at_step` counts the steps completed; a checkpoint at that count is
    // written before the step that failed.
    assert_eq!(
        kept,
        failed / 100 * 100,
        "the last checkpoint, {failed} steps done"
    );
    assert_eq!(
        checkpoint,
        Saved::At(kept),
        "the last good checkpoint is kept"
    );
    let again = format!(
        "{:#}",
        run(bad.clone(), &opts(&d, false, false)).err().unwrap()
    );
    assert!(
        again.contains("failed") && again.contains("--force"),
        "{again}"
    );
    let resumed = format!("{:#}", run(bad, &opts(&d, true, false)).err().unwrap());
    assert!(resumed.contains("repeat the failure"), "{resumed}");
    let good = scene(&["motility.v0=1", "run.dt=0.01"]);
    let Outcome::Ran(_) = run(good.clone(), &opts(&d, false, true)).unwrap() else {
        panic!()
    };
    assert_eq!(inspect(&d).unwrap(), Folder::Finished);
    assert!(!d.join("failed.json").exists());
    assert_eq!(
        Scene::from_toml(&std::fs::read_to_string(d.join("scene.toml")).unwrap()).unwrap(),
        good
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// An unfinished run is not restarted by accident: --resume continues it, --force
/// restarts it.
#[test]
fn an_unfinished_run_needs_resume_or_force() {
    let d = dir("unfinished");
    let sc = scene(&[]);
    unfinished(&d, &sc, 150, 1.0);
    let e = format!(
        "{:#}",
        run(sc.clone(), &opts(&d, false, false)).err().unwrap()
    );
    assert!(
        e.contains("unfinished run (last checkpoint at step 150)") && e.contains("--resume"),
        "{e}"
    );
    run(sc.clone(), &opts(&d, false, true)).unwrap();
    assert_eq!(inspect(&d).unwrap(), Folder::Finished);
    // Stopped before its first checkpoint.
    let d2 = dir("no-checkpoint");
    std::fs::create_dir_all(&d2).unwrap();
    std::fs::write(d2.join("scene.toml"), sc.to_toml()).unwrap();
    let e = format!(
        "{:#}",
        run(sc.clone(), &opts(&d2, true, false)).err().unwrap()
    );
    assert!(e.contains("no checkpoint"), "{e}");
    // A checkpoint that cannot be read is named with the reason, for --resume and
    // for a fresh run alike, never taken for a missing one.
    std::fs::write(d2.join("checkpoint.json"), "{\"state\": {\"step\": NaN").unwrap();
    let Folder::Unfinished(Saved::Unreadable(why)) = inspect(&d2).unwrap() else {
        panic!("a damaged checkpoint read as {:?}", inspect(&d2).unwrap())
    };
    assert!(
        why.starts_with("parsing ") && why.contains("checkpoint.json"),
        "{why}"
    );
    for resume in [true, false] {
        let e = format!(
            "{:#}",
            run(sc.clone(), &opts(&d2, resume, false)).err().unwrap()
        );
        assert!(
            e.contains("checkpoint.json") && e.contains("parsing") && e.contains("--force"),
            "{e}"
        );
        assert!(!e.contains("no checkpoint") && !e.contains("before"), "{e}");
    }
    run(sc, &opts(&d2, false, true)).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
    std::fs::remove_dir_all(&d2).unwrap();
}

/// A run whose scene.toml was edited after it started is not resumed: the
/// checkpoint's scene would run, and the file would describe other results.
/// Restored, the file lets it resume.
#[test]
fn a_run_whose_scene_file_was_edited_is_not_resumed() {
    let d = dir("edited");
    let sc = scene(&[]);
    unfinished(&d, &sc, 150, 1.0);
    let file = d.join("scene.toml");
    let original = std::fs::read_to_string(&file).unwrap();
    let edited = original.replace("shape_index = 3.85", "shape_index = 3.95");
    assert_ne!(edited, original, "the scene names its shape index");
    for (text, says) in [
        (edited, "`tissue.shape_index` = 3.95, was 3.85"),
        (
            format!("{original}\nextra = 1\n"),
            "`output.extra` = 1 is new",
        ),
        ("[tissue\n".to_string(), "no longer a valid scene file"),
    ] {
        std::fs::write(&file, &text).unwrap();
        // The folder's lock (taken before the checkpoint is read) aside.
        let files = || unlocked(&d);
        let before = files();
        let e = format!(
            "{:#}",
            run(sc.clone(), &opts(&d, true, false)).err().unwrap()
        );
        assert!(e.contains(says) && e.contains("scene.toml"), "{e}");
        assert_eq!(files(), before, "a refused resume wrote something");
    }
    std::fs::write(&file, &original).unwrap();
    run(sc, &opts(&d, true, false)).unwrap();
    assert_eq!(inspect(&d).unwrap(), Folder::Finished);
    std::fs::remove_dir_all(&d).unwrap();
}

/// An active gas (K_A = K_P = 0) keeps no tessellation: its outputs hold what is
/// defined (positions, zero energy) and leave out what is not (q, areas,
/// perimeters); it resumes like any run.
#[test]
fn an_active_gas_writes_what_is_defined() {
    let (whole, cut) = (dir("gas"), dir("gas-cut"));
    let sc = scene(&[
        "tissue.area_modulus=0",
        "tissue.perimeter_modulus=0",
        "run.checkpoint_every=200",
    ]);
    run(sc.clone(), &opts(&whole, false, false)).unwrap();
    assert!(!whole.join("area.npy").exists() && !whole.join("perimeter.npy").exists());
    let csv = std::fs::read_to_string(whole.join("msd.csv")).unwrap();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        // "0.0", not "0": pandas reads the column as floats.
        assert_eq!((f[2], f[3]), ("", "0.0"), "{line}");
    }
    let s = summary(&whole);
    assert!(s["q_mean"].is_null() && s["energy_per_cell"] == 0.0, "{s}");
    let mut part = Simulation::new(sc.clone()).unwrap();
    part.run_until(300, &mut |_| {}).unwrap();
    std::fs::create_dir_all(&cut).unwrap();
    std::fs::write(cut.join("scene.toml"), sc.to_toml()).unwrap();
    checkpoint(&cut, &part, 1.0).unwrap();
    run(sc, &opts(&cut, true, false)).unwrap();
    for f in ["msd.csv", "positions.npy", "theta.npy"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(cut.join(f)).unwrap(),
            "{f}"
        );
    }
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&cut).unwrap();
}

/// Two processes never run in one folder: the second is refused while the first
/// holds the folder's lock, and runs once it is released.
#[test]
fn a_folder_in_use_is_refused() {
    let d = dir("locked");
    std::fs::create_dir_all(&d).unwrap();
    let held = std::fs::File::create(d.join(".lock")).unwrap();
    held.lock().unwrap();
    for force in [false, true] {
        let e = format!(
            "{:#}",
            run(scene(&[]), &opts(&d, false, force)).err().unwrap()
        );
        assert!(e.contains("another confluent process"), "{e}");
    }
    assert_eq!(
        inspect(&d).unwrap(),
        Folder::Empty,
        "the lock alone is not a run"
    );
    // Over an unfinished run too: the live process is named first, not the
    // state the folder is in so far (which --resume or --force would not fix).
    let sc = scene(&[]);
    unfinished(&d, &sc, 150, 1.0);
    for (resume, force) in [(false, false), (true, false), (false, true)] {
        let e = format!(
            "{:#}",
            run(sc.clone(), &opts(&d, resume, force)).err().unwrap()
        );
        assert!(
            e.contains("another confluent process"),
            "{resume} {force}: {e}"
        );
    }
    held.unlock().unwrap();
    run(sc, &opts(&d, true, false)).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

/// A run killed after writing frames past its last checkpoint (and half a frame
/// more) resumes with its trajectory cut back to the frames the checkpoint follows:
/// it ends with every frame of the uninterrupted run once, bit for bit.
#[test]
fn a_resumed_run_continues_its_trajectory_without_repeating_a_frame() {
    use confluent::gsd::Reader;
    let (whole, cut) = (dir("traj-whole"), dir("traj-cut"));
    let sc = scene(&[
        "observe.rigidity=true",
        "observe.every=20",
        "output.trajectory_every=20",
        "output.trajectory_fields=theta,p0,area,perimeter,cluster_pref,cluster_shape",
    ]);
    run(sc.clone(), &opts(&whole, false, false)).unwrap();
    let file = |d: &Path| d.join("trajectory.gsd");
    // Checkpointed after 250 steps (150 of production: frames 0 to 7 are before it).
    let mut part = Simulation::new(sc.clone()).unwrap();
    part.run_until(250, &mut |_| {}).unwrap();
    assert_eq!(part.frames.len(), 8);
    part.frames.clear();
    std::fs::create_dir_all(&cut).unwrap();
    std::fs::write(cut.join("scene.toml"), sc.to_toml()).unwrap();
    checkpoint(&cut, &part, 0.0).unwrap();
    // Missing, the file cannot be continued.
    let e = format!(
        "{:#}",
        run(sc.clone(), &opts(&cut, true, false)).err().unwrap()
    );
    assert!(
        e.contains("trajectory.gsd is missing") && e.contains("8 frames"),
        "{e}"
    );
    // The killed run had written every frame, and the data of one more.
    let mut bytes = std::fs::read(file(&whole)).unwrap();
    bytes.extend([0x5a; 1000]);
    std::fs::write(file(&cut), &bytes).unwrap();
    assert_eq!(Reader::open(&file(&cut)).unwrap().frames(), 21);
    run(sc.clone(), &opts(&cut, true, false)).unwrap();
    let (mut a, mut b) = (
        Reader::open(&file(&whole)).unwrap(),
        Reader::open(&file(&cut)).unwrap(),
    );
    assert_eq!((a.frames(), b.frames()), (21, 21));
    for k in 0..21 {
        let f = a.frame(k).unwrap();
        assert_eq!(f.step, 20 * k);
        assert_eq!(f, b.frame(k).unwrap(), "frame {k}");
    }
    let f = b.frame(20).unwrap();
    let logged: Vec<&str> = f.log.keys().map(String::as_str).collect();
    assert_eq!(
        logged,
        [
            "particles/area",
            "particles/cluster_pref",
            "particles/cluster_shape",
            "particles/p0",
            "particles/perimeter",
            "particles/theta"
        ]
    );
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&cut).unwrap();
}

/// Without `output.trajectory_every` nothing of the trajectory runs: no file, and
/// the other outputs are those of a run with one.
#[test]
fn a_trajectory_changes_no_other_output() {
    let (plain, with) = (dir("traj-off"), dir("traj-on"));
    run(scene(&[]), &opts(&plain, false, false)).unwrap();
    run(
        scene(&["output.trajectory_every=50", "output.trajectory_fields=p0"]),
        &opts(&with, false, false),
    )
    .unwrap();
    assert!(!plain.join("trajectory.gsd").exists());
    for f in ["msd.csv", "positions.npy", "theta.npy", "area.npy"] {
        assert_eq!(
            std::fs::read(plain.join(f)).unwrap(),
            std::fs::read(with.join(f)).unwrap(),
            "{f}"
        );
    }
    std::fs::remove_dir_all(&plain).unwrap();
    std::fs::remove_dir_all(&with).unwrap();
}

/// A checkpoint edited after it was written is refused, naming the checkpoint
/// and leaving the folder as it was: a changed digit by its CRC-32 (zlib's, of
/// the state's text, as Python's `zlib.crc32` checks it), a cut sample list
/// whose CRC-32 was made to match by the count its step takes. Without a
/// CRC-32 (an older confluent's checkpoint) it resumes.
#[test]
fn an_edited_checkpoint_is_refused() {
    let d = dir("edited-checkpoint");
    let sc = scene(&[]);
    unfinished(&d, &sc, 300, 1.0);
    let file = d.join("checkpoint.json");
    let good = std::fs::read_to_string(&file).unwrap();
    let head = "{\"state\":";
    let state = &good[head.len()..good.rfind(",\"wall_seconds\"").unwrap()];
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    let crc = |s: &str| crc32fast::hash(s.as_bytes());
    assert_eq!(v["crc32"].as_u64(), Some(u64::from(crc(state))));
    let written = |state: &str, crc: Option<u32>| match crc {
        Some(c) => format!("{head}{state},\"wall_seconds\":1.0,\"crc32\":{c}}}"),
        None => format!("{head}{state},\"wall_seconds\":1.0}}"),
    };
    // One digit of the first position changed, and the CRC-32 left.
    let at = state.find("\"x\":[").unwrap() + 5;
    let k = at
        + state[at..]
            .find(|c: char| c.is_ascii_digit() && c != '0')
            .unwrap();
    let mut digit = state.to_string();
    digit.replace_range(k..k + 1, "0");
    // Every sample but the first dropped, and the CRC-32 made to match.
    let mut cut: serde_json::Value = serde_json::from_str(state).unwrap();
    cut["samples"].as_array_mut().unwrap().truncate(1);
    let cut = serde_json::to_string(&cut).unwrap();
    for (text, says) in [
        (
            written(&digit, Some(crc(state))),
            "does not match its CRC-32",
        ),
        (
            written(&cut, Some(crc(&cut))),
            "holds a sample count of 1 where its step 300",
        ),
    ] {
        std::fs::write(&file, &text).unwrap();
        let before = unlocked(&d);
        let e = format!(
            "{:#}",
            run(sc.clone(), &opts(&d, true, false)).err().unwrap()
        );
        assert!(e.contains(says), "{e}");
        assert!(
            e.contains("checkpoint") && e.contains("--force restarts"),
            "{e}"
        );
        assert_eq!(unlocked(&d), before, "a refused resume wrote something");
    }
    std::fs::write(&file, written(state, None)).unwrap();
    let Outcome::Ran(_) = run(sc.clone(), &opts(&d, true, false)).unwrap() else {
        panic!("a checkpoint without a CRC-32 resumes")
    };
    let _ = std::fs::remove_dir_all(&d);
}
