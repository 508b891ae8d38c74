//! `confluent reproduce` as a user runs it: every figure end to end at smoke scale,
//! with images that decode and are not blank; a second call resumes and changes
//! nothing; full scale prints its cost and runs nothing; wrong requests are refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_confluent"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("confluent-repro-{}-{name}", std::process::id()));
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

/// A PNG that decodes, is of a reasonable size, and has more than a few colours
/// (a blank or nearly blank image fails).
fn check_png(path: &Path) {
    let file = std::fs::File::open(path).unwrap();
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(
        info.width >= 400 && info.height >= 300,
        "{}: {info:?}",
        path.display()
    );
    let px = info.line_size * info.height as usize / info.width as usize / info.height as usize;
    let mut colours = std::collections::HashSet::new();
    for p in buf[..info.buffer_size()].chunks(px.max(1)) {
        colours.insert(p.to_vec());
        if colours.len() > 20 {
            break;
        }
    }
    assert!(
        colours.len() > 20,
        "{}: {} colours",
        path.display(),
        colours.len()
    );
}

#[test]
fn every_figure_reproduces_at_smoke_scale() {
    let d = tmp("smoke");
    let names = ok(bin().args(["reproduce", "--list"]).output().unwrap());
    let names: Vec<&str> = names.lines().collect();
    assert_eq!(names.len(), 10, "{names:?}");
    for name in &names {
        let out = ok(bin()
            .args(["reproduce", name, "--scale", "smoke", "--quiet", "--out"])
            .arg(&d)
            .output()
            .unwrap());
        let images: Vec<&str> = out
            .lines()
            .filter(|l| l.ends_with(".png") || l.ends_with(".svg"))
            .collect();
        assert!(images.len() >= 2, "{name}: {out}");
        for i in images {
            let p = Path::new(i);
            if i.ends_with(".png") {
                check_png(p);
            } else {
                let svg = std::fs::read_to_string(p).unwrap();
                assert!(svg.contains("<svg") && svg.len() > 2000, "{i}");
            }
        }
        let folder = d.join(name).join("smoke");
        let caption = std::fs::read_to_string(folder.join("caption.md")).unwrap();
        assert!(caption.contains("Scale: smoke"), "{caption}");
        if *name == "accuracy-vs-time" {
            let md = std::fs::read_to_string(folder.join("accuracy.md")).unwrap();
            // Every variant has its row (at dt = 0.01 both filters at both
            // precisions, and renumbered), the filters agree bit for bit at either
            // precision, the f32 rows have a force error, and the recommendations
            // name variants.
            assert_eq!(md.matches("\n| H |").count(), 18, "{md}");
            assert_eq!(md.matches("\n| S |").count(), 18, "{md}");
            assert_eq!(md.matches("bit for bit the certified").count(), 8, "{md}");
            assert_eq!(md.matches("the f32 kernels take").count(), 4, "{md}");
            assert_eq!(
                md.matches("renumbered every 1000 steps, a step").count(),
                4,
                "{md}"
            );
            assert!(md.contains("- the study's protocol"), "{md}");
            let csv = std::fs::read_to_string(folder.join("accuracy.csv")).unwrap();
            assert_eq!(csv.lines().count(), 37);
            let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
            let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
            let (ns_col, precision_col) = (col("ns_per_cell_step"), col("precision"));
            let force_col = col("force_rel_error");
            for line in csv.lines().skip(1) {
                let fields: Vec<&str> = line.split(',').collect();
                let force: f64 = fields[force_col].parse().unwrap();
                if fields[precision_col] == "f32" {
                    assert!(force > 1e-9 && force < 1e-3, "{line}");
                } else {
                    assert_eq!(force, 0.0, "{line}");
                }
                let ns: f64 = fields[ns_col].parse().unwrap();
                assert!(ns > 0.0 && ns.is_finite(), "{line}");
            }
        } else if *name != "substrate-stats" {
            assert!(caption.contains("(the paper:"), "{name}: {caption}");
            assert!(folder.join("analysis/points.csv").is_file());
        }
        // A caption gives the notes on what its figure draws, each once: the
        // figure of D against xi draws no onset line and divides by no D*.
        let notes: Vec<&str> = caption
            .lines()
            .skip_while(|l| !l.starts_with("What the analysis could not give"))
            .filter(|l| l.starts_with("- "))
            .collect();
        for (i, n) in notes.iter().enumerate() {
            assert!(!notes[..i].contains(n), "{name}: {n} twice");
        }
        if ["xi", "disorder-types"].contains(name) {
            assert!(!caption.contains("onset line"), "{name}: {caption}");
            assert!(!caption.contains("D/D*"), "{name}: {caption}");
        }
    }
    // Again: every run is found finished, and the analysis is the same bytes.
    let before = std::fs::read(d.join("collapse/smoke/analysis/analysis.json")).unwrap();
    let o = bin()
        .args(["reproduce", "collapse", "--scale", "smoke", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("already finished") || !err.contains(" finished run"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(d.join("collapse/smoke/analysis/analysis.json")).unwrap(),
        before
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn full_scale_prints_its_cost_and_runs_nothing() {
    let d = tmp("full");
    let o = bin()
        .args(["reproduce", "tension", "--scale", "full", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("tension at full scale: 80 runs") && err.contains("core-hours"),
        "{err}"
    );
    assert!(err.contains("--slurm") && err.contains("--yes"), "{err}");
    assert!(!d.join("tension").exists());
    // The accuracy study times its variants where it runs: no cluster jobs.
    let o = bin()
        .args(["reproduce", "accuracy-vs-time", "--scale", "full", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("pass --yes"), "{err}");
    let o = bin()
        .args([
            "reproduce",
            "accuracy-vs-time",
            "--scale",
            "full",
            "--slurm",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("no cluster jobs"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn wrong_requests_are_refused_by_name() {
    for (args, says) in [
        (
            vec!["reproduce", "phase"],
            "no figure `phase`: the figures are phase-diagram,",
        ),
        (
            vec!["reproduce", "xi", "--slurm"],
            "--slurm writes the cluster jobs of a full-scale figure",
        ),
        (vec!["reproduce", "xi", "--jobs", "0"], "--jobs 0"),
        (
            vec!["reproduce", "xi", "--scale", "big"],
            "invalid value 'big'",
        ),
        (vec!["reproduce"], "<FIGURE>"),
    ] {
        let o = bin().args(&args).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(says), "{args:?}: {e}");
    }
}
