//! `confluent plot RUN_DIR` on tiny runs: the figures it writes, and what it says
//! about folders it cannot plot.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-plot-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(out: &Path, observe: bool) {
    let mut c = bin();
    c.arg("run").arg("-q").arg("--out").arg(out);
    for kv in [
        "tissue.cells=64",
        "run.relax_steps=100",
        "run.steps=400",
        "run.fit_from_step=100",
    ] {
        c.args(["--set", kv]);
    }
    if observe {
        c.args(["--set", "observe.rigidity=true"]);
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn plot(args: &[&Path]) -> Output {
    let mut c = bin();
    c.arg("plot");
    for a in args {
        c.arg(a);
    }
    c.output().unwrap()
}

/// The PNG decodes and is not blank; the SVG has shapes.
fn check_figure(stem: &Path) {
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    let mut reader = png::Decoder::new(&png[..]).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(info.width >= 400 && info.height >= 400);
    let px = &buf[..info.buffer_size()];
    let inked = px.chunks(3).filter(|p| p != &[255, 255, 255]).count();
    assert!(inked > px.len() / 3 / 100, "{}: blank", stem.display());
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("<text"),
        "{}",
        stem.display()
    );
    assert!(
        svg.matches("<polygon").count()
            + svg.matches("<polyline").count()
            + svg.matches("<path").count()
            > 5
    );
}

#[test]
fn a_finished_run_gets_every_figure_and_stays_a_run_folder() {
    let d = dir("observed");
    run(&d, true);
    let o = plot(&[&d]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let listed: Vec<String> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    let names = [
        "msd",
        "q",
        "tissue_p0",
        "rigidity",
        "tissue_rigid_pref",
        "tissue_rigid_shape",
    ];
    assert_eq!(listed.len(), 2 * names.len(), "{listed:?}");
    for n in names {
        check_figure(&d.join("plots").join(n));
    }
    // The plots folder belongs to the run: plotting again, and `run` on the
    // folder, still see a finished run.
    assert!(plot(&[&d]).status.success());
    let again = bin()
        .arg("run")
        .arg("--out")
        .arg(&d)
        .arg("--resume")
        .output()
        .unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(String::from_utf8_lossy(&again.stdout).contains("is finished"));
    // --out elsewhere.
    let elsewhere = dir("elsewhere");
    let o = plot(&[&d, Path::new("--out"), &elsewhere]);
    assert!(o.status.success());
    check_figure(&elsewhere.join("tissue_rigid_shape"));
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&elsewhere);
}

#[test]
fn without_observers_or_finish_it_plots_what_exists_and_says_what_is_not() {
    let d = dir("plain");
    run(&d, false);
    let o = plot(&[&d]);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("not drawn: rigidity: the observers were off"),
        "{err}"
    );
    assert!(!d.join("plots/rigidity.png").exists());
    check_figure(&d.join("plots/msd"));

    // Unfinished: only the checkpoint (as a killed run leaves it).
    for f in ["summary.json", "msd.csv", "positions.npy", "p0.npy"] {
        std::fs::remove_file(d.join(f)).unwrap();
    }
    let o = plot(&[&d]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("written when the run finishes"), "{err}");
    check_figure(&d.join("plots/tissue_p0"));
    let svg = std::fs::read_to_string(d.join("plots/msd.svg")).unwrap();
    assert!(
        svg.contains("(unfinished: checkpoint at step "),
        "the title says so"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn folders_that_are_not_runs_are_refused_by_name() {
    let stderr = |o: Output| {
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let missing = dir("missing");
    assert!(stderr(plot(&[&missing])).contains("does not exist"));
    let foreign = dir("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "x").unwrap();
    let e = stderr(plot(&[&foreign]));
    assert!(
        e.contains("is not a run folder") && e.contains("notes.txt") && e.contains("no scene.toml"),
        "{e}"
    );
    std::fs::remove_file(foreign.join("notes.txt")).unwrap();
    assert!(stderr(plot(&[&foreign])).contains("is empty: not a run folder"));
    std::fs::write(foreign.join("scene.toml"), "").unwrap();
    assert!(stderr(plot(&[&foreign])).contains("has no checkpoint yet: nothing to plot"));
    // A damaged checkpoint is named as such, for an unfinished run and for a
    // failed one, not taken for a missing one.
    std::fs::write(foreign.join("checkpoint.json"), "{\"state\": ").unwrap();
    for failed in [false, true] {
        if failed {
            let record = r#"{"error": "blew up", "failed_at_step": 7, "checkpoint_step": null}"#;
            std::fs::write(foreign.join("failed.json"), record).unwrap();
        }
        let e = stderr(plot(&[&foreign]));
        assert!(
            e.contains("checkpoint cannot be read (parsing")
                && e.contains("checkpoint.json")
                && e.contains("nothing to plot")
                && e.contains("blew up") == failed
                && !e.contains("before its first checkpoint"),
            "failed {failed}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(&foreign);
}

#[test]
fn positions_without_a_tessellation_leave_out_only_the_tissue_pictures() {
    let d = dir("crowded");
    run(&d, true);
    // Every cell crowded into one corner: no periodic mesh.
    let xy: Vec<f64> = (0..128)
        .map(|k| 0.01 * (k as f64) + 0.001 * (k % 7) as f64)
        .collect();
    let npy = confluent::output::npy_f64(&[64, 2], &xy).unwrap();
    std::fs::write(d.join("positions.npy"), npy).unwrap();
    let o = plot(&[&d]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "not drawn: the tissue pictures: the final positions have no Voronoi tessellation"
        ),
        "{err}"
    );
    assert!(d.join("plots/rigidity.png").exists() && d.join("plots/msd.png").exists());
    assert!(
        !d.join("plots/tissue_p0.png").exists() && !d.join("plots/tissue_rigid_pref.png").exists()
    );
    // A positions file of the wrong size is an error naming it.
    std::fs::write(
        d.join("positions.npy"),
        confluent::output::npy_f64(&[3], &[1.0; 3]).unwrap(),
    )
    .unwrap();
    let o = plot(&[&d]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("positions.npy: 3 values, but 64 cells need 128"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// `--frame K` draws one frame of the trajectory, coloured as asked; a frame past
/// the end and a run without a trajectory are refused by name.
#[test]
fn one_frame_of_the_trajectory_is_drawn() {
    let d = dir("frame");
    let r = d.join("run");
    let o = bin()
        .args(["run", "-q", "--out"])
        .arg(&r)
        .args(["--set", "tissue.cells=64", "--set", "run.relax_steps=100"])
        .args(["--set", "run.steps=400", "--set", "run.fit_from_step=100"])
        .args([
            "--set",
            "output.trajectory_every=100",
            "--set",
            "output.trajectory_fields=p0",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (k, color) in [("2", "p0"), ("0", "speed"), ("4", "speed")] {
        let o = bin()
            .args(["plot", r.to_str().unwrap(), "--frame", k, "--color", color])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        check_figure(&r.join("plots").join(format!("frame_{k}")));
    }
    let o = bin()
        .args(["plot", r.to_str().unwrap(), "--frame", "5"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("holds frames 0 to 4"),
        "{e}"
    );
    let plain = d.join("plain");
    run(&plain, false);
    let o = bin()
        .args(["plot", plain.to_str().unwrap(), "--frame", "0"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("has no trajectory.gsd"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
