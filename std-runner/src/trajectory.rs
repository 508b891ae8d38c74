//! `trajectory.gsd`: the run's frames in HOOMD's GSD schema, written as the run goes
//! (`output.trajectory_every`, `output.trajectory_fields`).
//!
//! Conventions (what a reader of the file needs to know):
//! - `configuration/step` counts production steps (relaxation excluded): the frame
//!   of step k is the state at time `k run.dt` of `msd.csv`, before that step's
//!   move. Frames are at k = 0, every, 2 every, ..., run.steps; the last is the final
//!   state that `positions.npy` and the other outputs hold.
//! - `configuration/box` is `[L, L, 1, 0, 0, 0]` (float32; Lz = 1 as HOOMD wants a
//!   2D box) and `configuration/dimensions` is 2.
//! - `particles/position` is float32 `(x - L/2, y - L/2, 0)`: the run's positions in
//!   `[0, L)` moved to HOOMD's box centred on the origin, `[-L/2, L/2)`.
//! - `particles/image` (int32, z = 0) counts box crossings since the start of
//!   production, so `position + image L` is the unwrapped position: its change from
//!   frame 0 is the displacement the MSD averages (to float32 rounding).
//! - each field of `output.trajectory_fields` is `log/particles/NAME`: p0, area,
//!   perimeter and theta in float64 (the values of `p0.npy` and the others, bit for
//!   bit, in the last frame), cluster_pref and cluster_shape int32 as in
//!   `cluster_pref.npy`.
//!
//! A resumed run keeps the frames its checkpoint follows and drops any written
//! after it, which the resumed run writes again, identically.

use crate::config::Scene;
use crate::gsd::{Data, Frame, HOOMD_SCHEMA, Reader, Writer, frame_names};
use crate::simulation::Snapshot;
use anyhow::{Result, ensure};
use std::collections::BTreeMap;
use std::path::Path;

/// The file's name in the run folder.
pub const FILE: &str = "trajectory.gsd";

/// A run's trajectory file, open for appending.
pub struct Trajectory {
    gsd: Writer,
    side: f64,
    /// Frame 0's centred positions as written (float32 values), the reference of the
    /// images.
    origin: Option<Vec<[f64; 2]>>,
}

fn names(scene: &Scene) -> Vec<String> {
    let logged: Vec<String> = scene
        .output
        .trajectory_fields
        .iter()
        .map(|f| format!("particles/{f}"))
        .collect();
    frame_names(&logged.iter().map(String::as_str).collect::<Vec<_>>())
}

/// Frames of `scene` taken before a checkpoint of `steps_done` steps (those of
/// production steps below `steps_done - relax_steps`).
pub fn frames_before(scene: &Scene, steps_done: u64) -> u64 {
    let every = scene.output.trajectory_every;
    if every == 0 {
        return 0;
    }
    let done = steps_done.saturating_sub(scene.run.relax_steps);
    done.div_ceil(every).min(scene.run.steps / every + 1)
}

impl Trajectory {
    /// Creates `out/trajectory.gsd` for a fresh run (none without
    /// `output.trajectory_every`).
    pub fn create(out: &Path, scene: &Scene) -> Result<Option<Self>> {
        if scene.output.trajectory_every == 0 {
            return Ok(None);
        }
        let names = names(scene);
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let app = format!("confluent {}", env!("CARGO_PKG_VERSION"));
        Ok(Some(Self {
            gsd: Writer::create(&out.join(FILE), &app, HOOMD_SCHEMA, &names)?,
            side: scene.box_side(),
            origin: None,
        }))
    }

    /// Reopens the trajectory of a run resumed from a checkpoint of `steps_done`
    /// steps: keeps the frames taken before it, drops the rest. A file that lacks
    /// some of those frames is refused; a missing file is created when the
    /// checkpoint follows no frame.
    pub fn resume(out: &Path, scene: &Scene, steps_done: u64) -> Result<Option<Self>> {
        if scene.output.trajectory_every == 0 {
            return Ok(None);
        }
        let keep = frames_before(scene, steps_done);
        let path = out.join(FILE);
        if keep == 0 && !path.exists() {
            return Self::create(out, scene);
        }
        ensure!(
            path.exists(),
            "{} is missing: the checkpoint follows {keep} frames of it (--force restarts the run)",
            path.display()
        );
        let names = names(scene);
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let gsd = Writer::reopen(&path, keep, &names)?;
        let origin = if keep > 0 {
            let mut r = Reader::open(&path)?;
            let every = scene.output.trajectory_every;
            let last = r.frame(keep - 1)?;
            ensure!(
                last.step == (keep - 1) * every,
                "{}: frame {} is of step {}, not {} as output.trajectory_every = {every} puts it",
                path.display(),
                keep - 1,
                last.step,
                (keep - 1) * every
            );
            Some(centred(&r.frame(0)?.position))
        } else {
            None
        };
        Ok(Some(Self {
            gsd,
            side: scene.box_side(),
            origin,
        }))
    }

    /// Appends the frame of `s`.
    pub fn write(&mut self, s: &Snapshot) -> Result<()> {
        let l = self.side;
        let half = (0.5 * l) as f32;
        let position: Vec<[f32; 3]> =
            s.x.iter()
                .zip(&s.y)
                .map(|(&x, &y)| {
                    // Rounding may land a cell just below L/2 on L/2 itself, outside
                    // HOOMD's half-open box: it is the same point as -L/2.
                    let c = |v: f64| match (v - 0.5 * l) as f32 {
                        p if p >= half => -half,
                        p => p,
                    };
                    [c(x), c(y), 0.0]
                })
                .collect();
        let origin = self.origin.get_or_insert_with(|| centred(&position));
        // Whole boxes between the unwrapped position (frame 0's written position plus
        // the displacement since) and the written one: near-integers, rounded.
        let image = position
            .iter()
            .zip(origin.iter())
            .zip(s.dx.iter().zip(&s.dy))
            .map(|((p, o), (&dx, &dy))| {
                let i = |p: f32, o: f64, d: f64| ((o + d - f64::from(p)) / l).round() as i32;
                [i(p[0], o[0], dx), i(p[1], o[1], dy), 0]
            })
            .collect();
        let log: BTreeMap<String, Data> = s
            .fields
            .iter()
            .map(|(name, data)| (format!("particles/{name}"), data.clone()))
            .collect();
        let side = l as f32;
        let frame = Frame {
            step: s.step,
            box_: [side, side, 1.0, 0.0, 0.0, 0.0],
            dimensions: 2,
            position,
            image,
            log,
        };
        self.gsd.write_frame(&frame.chunks())
    }

    /// Frames in the file.
    pub fn frames(&self) -> u64 {
        self.gsd.frames()
    }

    /// Flushes the frames to disk (before a checkpoint counts them).
    pub fn sync(&self) -> Result<()> {
        self.gsd.sync()
    }
}

fn centred(p: &[[f32; 3]]) -> Vec<[f64; 2]> {
    p.iter()
        .map(|q| [f64::from(q[0]), f64::from(q[1])])
        .collect()
}
