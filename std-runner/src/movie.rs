//! `confluent movie RUN_DIR`: the Voronoi cells of every frame of a run's
//! `trajectory.gsd`, coloured by shape index, rigidity or speed, with the time, as
//! an animated GIF (plotters' GIF backend, drawing the plot module's
//! [`TissueView`]).
//!
//! Every frame is read first (the colour scale spans the whole movie, so that a
//! colour means one value throughout): about 24 bytes per cell per frame, plus the
//! colouring field.

use crate::config::Scene;
use crate::gsd::{Data, Frame, Reader};
use crate::plot::{ColorScale, Figure, TissueView, voronoi_polygons};
use crate::trajectory::FILE;
use anyhow::{Context, Result, anyhow, bail, ensure};
use confluent_core::PeriodicBox;
use plotters::prelude::*;
use std::path::Path;

/// What colours the cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Color {
    /// The shape index p0_i (the `p0` field), on one viridis scale.
    P0,
    /// Rigid cells black, fluid cells grey: by shape (`cluster_shape`) when the
    /// trajectory has it, else by preference (`cluster_pref`).
    Rigidity,
    /// Each cell's speed between frames (unwrapped displacement over the time between
    /// them, in sqrt(A0) per unit time; the first frame takes the second's), on one
    /// viridis scale.
    Speed,
}

/// Milliseconds each frame shows.
const FRAME_MS: u32 = 100;

/// A run's trajectory opened: its scene and reader.
fn open(run: &Path) -> Result<(Scene, Reader, std::path::PathBuf)> {
    let path = run.join(FILE);
    ensure!(
        path.exists(),
        "{} has no {FILE}: run the scene with output.trajectory_every (and output.trajectory_fields for the colours)",
        run.display()
    );
    let scene_path = run.join(crate::run::SCENE);
    let text = std::fs::read_to_string(&scene_path)
        .with_context(|| format!("reading {}", scene_path.display()))?;
    let scene =
        Scene::from_toml(&text).with_context(|| format!("reading {}", scene_path.display()))?;
    let reader = Reader::open(&path)?;
    ensure!(reader.frames() > 0, "{} holds no frame yet", path.display());
    Ok((scene, reader, path))
}

/// The cells of a frame, positions moved back into `[0, L)`.
fn frame_polygons(f: &Frame, bx: &PeriodicBox, k: usize) -> Result<Vec<crate::plot::Polygon>> {
    let l = bx.lx();
    let (x, y): (Vec<f64>, Vec<f64>) = f
        .position
        .iter()
        .map(|p| (f64::from(p[0]) + 0.5 * l, f64::from(p[1]) + 0.5 * l))
        .unzip();
    voronoi_polygons(bx, &x, &y)
        .with_context(|| format!("the cells of frame {k} (step {})", f.step))
}

/// Draws frame `k` of the run's trajectory as `STEM.png` and `STEM.svg`, coloured
/// as asked (on the scale of that frame; speed from the frame before it, or after
/// the first).
pub fn still(run: &Path, k: u64, color: Color, stem: &Path) -> Result<[std::path::PathBuf; 2]> {
    let (scene, mut reader, path) = open(run)?;
    let count = reader.frames();
    ensure!(
        k < count,
        "--frame {k}: {} holds frames 0 to {}",
        path.display(),
        count - 1
    );
    let pair = if k > 0 {
        [k - 1, k]
    } else {
        [0, 1.min(count - 1)]
    };
    let frames = if color == Color::Speed {
        vec![reader.frame(pair[0])?, reader.frame(pair[1])?]
    } else {
        vec![reader.frame(k)?]
    };
    let at = if color == Color::Speed && k > 0 { 1 } else { 0 };
    let l = scene.box_side();
    let bx = PeriodicBox::new(l, l)?;
    let dt = scene.run.dt;
    let colouring = Colouring::new(color, &frames, l, dt, &path)?;
    let f = &frames[at];
    let polygons = frame_polygons(f, &bx, k as usize)?;
    let view = colouring.view(at, f.step as f64 * dt, &bx, polygons);
    crate::plot::save(&view, stem)
}

/// Draws the movie of the run in `run` to `out` (written whole or not at all);
/// returns the number of frames.
pub fn movie(run: &Path, color: Color, out: &Path) -> Result<u64> {
    let (scene, mut reader, path) = open(run)?;
    let count = reader.frames();
    let frames = (0..count)
        .map(|k| reader.frame(k))
        .collect::<Result<Vec<Frame>>>()?;
    let l = scene.box_side();
    let bx = PeriodicBox::new(l, l)?;
    let dt = scene.run.dt;
    let colouring = Colouring::new(color, &frames, l, dt, &path)?;
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut builder = tempfile::Builder::new();
    // For others to read, as every output (not the temporary file's private 0600).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    let tmp = builder
        .prefix(".movie.")
        .suffix(".gif.tmp")
        .tempfile_in(dir)
        .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
    let mut area = None;
    for (k, f) in frames.iter().enumerate() {
        let polygons = frame_polygons(f, &bx, k)?;
        let view = colouring.view(k, f.step as f64 * dt, &bx, polygons);
        let area = match &mut area {
            Some(a) => a,
            None => {
                let backend = BitMapBackend::gif(tmp.path(), view.size(), FRAME_MS)
                    .map_err(|e| anyhow!("opening the GIF {}: {e}", tmp.path().display()))?;
                area.insert(backend.into_drawing_area())
            }
        };
        view.draw(area)?;
        area.present()
            .map_err(|e| anyhow!("writing frame {k} of the GIF: {e}"))?;
    }
    // The encoder finishes the file when it is dropped.
    drop(area);
    tmp.as_file()
        .sync_all()
        .with_context(|| format!("writing {}", tmp.path().display()))?;
    tmp.persist(out)
        .map_err(|e| e.error)
        .with_context(|| format!("renaming into {}", out.display()))?;
    Ok(count)
}

/// The colours of every frame, on one scale.
enum Colouring {
    Scaled(ColorScale, Vec<Vec<f64>>),
    Rigid(&'static str, Vec<Vec<bool>>),
}

impl Colouring {
    fn new(color: Color, frames: &[Frame], l: f64, dt: f64, path: &Path) -> Result<Self> {
        let d = path.display();
        let field = |name: &str| -> Option<Vec<&Data>> {
            frames
                .iter()
                .map(|f| f.log.get(&format!("particles/{name}")))
                .collect()
        };
        Ok(match color {
            Color::P0 => {
                let Some(p0) = field("p0") else {
                    bail!(
                        "{d} has no p0 field: --color p0 needs output.trajectory_fields to include p0"
                    );
                };
                let values = p0
                    .iter()
                    .map(|v| match v {
                        Data::F64(v) => Ok(v.clone()),
                        _ => Err(anyhow!("{d}: log/particles/p0 is not float64")),
                    })
                    .collect::<Result<Vec<_>>>()?;
                let all: Vec<f64> = values.iter().flatten().copied().collect();
                Colouring::Scaled(ColorScale::fit("p₀", &all, false)?, values)
            }
            Color::Rigidity => {
                let (labels, by) = match (field("cluster_shape"), field("cluster_pref")) {
                    (Some(l), _) => (l, "by shape"),
                    (None, Some(l)) => (l, "by preference"),
                    _ => bail!(
                        "{d} has no cluster labels: --color rigidity needs output.trajectory_fields to include cluster_shape or cluster_pref (with observe.rigidity)"
                    ),
                };
                let rigid = labels
                    .iter()
                    .map(|v| match v {
                        Data::I32(v) => Ok(v.iter().map(|&c| c >= 0).collect()),
                        _ => Err(anyhow!("{d}: the cluster labels are not int32")),
                    })
                    .collect::<Result<Vec<_>>>()?;
                Colouring::Rigid(by, rigid)
            }
            Color::Speed => {
                ensure!(
                    frames.len() >= 2,
                    "{d} has one frame: --color speed needs two to measure a speed"
                );
                let unwrapped: Vec<Vec<[f64; 2]>> = frames
                    .iter()
                    .map(|f| {
                        f.position
                            .iter()
                            .zip(&f.image)
                            .map(|(p, i)| {
                                let u = |k: usize| f64::from(p[k]) + f64::from(i[k]) * l;
                                [u(0), u(1)]
                            })
                            .collect()
                    })
                    .collect();
                let speed = |a: usize, b: usize| -> Vec<f64> {
                    let t = (frames[b].step - frames[a].step) as f64 * dt;
                    unwrapped[a]
                        .iter()
                        .zip(&unwrapped[b])
                        .map(|(p, q)| (q[0] - p[0]).hypot(q[1] - p[1]) / t)
                        .collect()
                };
                let values: Vec<Vec<f64>> = (0..frames.len())
                    .map(|k| if k == 0 { speed(0, 1) } else { speed(k - 1, k) })
                    .collect();
                let all: Vec<f64> = values.iter().flatten().copied().collect();
                let scale = ColorScale::fit("speed", &all, false)?;
                Colouring::Scaled(scale, values)
            }
        })
    }

    fn view(
        &self,
        k: usize,
        t: f64,
        bx: &PeriodicBox,
        polygons: Vec<crate::plot::Polygon>,
    ) -> TissueView {
        match self {
            Colouring::Scaled(scale, values) => TissueView::colored(
                &format!("t = {t:.2}"),
                bx,
                polygons,
                &values[k],
                scale.clone(),
            ),
            Colouring::Rigid(by, rigid) => {
                TissueView::rigidity(&format!("t = {t:.2}, rigid {by}"), bx, polygons, &rigid[k])
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::{RunOptions, run};

    #[test]
    fn a_movie_has_a_frame_per_trajectory_frame() {
        let base = std::env::temp_dir().join(format!("confluent-movie-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let sets: Vec<String> = [
            "tissue.cells=64",
            "disorder.kind=cell",
            "run.relax_steps=50",
            "run.steps=40",
            "observe.rigidity=true",
            "observe.every=10",
            "output.trajectory_every=20",
            "output.trajectory_fields=p0,cluster_shape",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let scene = Scene::with_overrides("", &sets).unwrap();
        let opts = RunOptions {
            out: base.join("run"),
            resume: false,
            force: false,
            progress: false,
            threads: None,
        };
        run(scene, &opts).unwrap();
        for (color, name) in [
            (Color::P0, "p0.gif"),
            (Color::Rigidity, "rigid.gif"),
            (Color::Speed, "speed.gif"),
        ] {
            let out = base.join(name);
            assert_eq!(movie(&opts.out, color, &out).unwrap(), 3);
            let bytes = std::fs::read(&out).unwrap();
            assert_eq!(&bytes[..6], b"GIF89a", "{name}");
            // A graphic control extension (the delay) per frame.
            let frames = bytes
                .windows(3)
                .filter(|w| w == &[0x21, 0xF9, 0x04])
                .count();
            assert_eq!(frames, 3, "{name}");
        }
        // Without the field a colour needs, a clear refusal.
        let run2 = base.join("plain");
        let sets: Vec<String> = sets[..7].to_vec();
        let opts2 = RunOptions {
            out: run2.clone(),
            ..opts
        };
        run(Scene::with_overrides("", &sets).unwrap(), &opts2).unwrap();
        let e = movie(&run2, Color::P0, &base.join("x.gif"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--color p0 needs output.trajectory_fields to include p0"),
            "{e}"
        );
        let e = movie(&base, Color::P0, &base.join("x.gif"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("has no trajectory.gsd"), "{e}");
        assert!(!base.join("x.gif").exists());
        std::fs::remove_dir_all(&base).unwrap();
    }
}
