//! Checkpoints: the state that determines a run's future, saved and resumed.

use super::sample::Sample;
use super::{MeshCounters, Observed, Observers, Report, Simulation, moduli, substrate_of};
use crate::config::Scene;
use crate::tissue::Tissue;
use anyhow::{Context, Result, bail};
use confluent_core::PeriodicBox;
use confluent_core::dynamics::Motion;
use confluent_core::rng::Stream;
use serde::{Deserialize, Serialize};

/// Everything that determines the future of a run (the rest is rebuilt from the
/// scene): what a checkpoint holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Format version.
    pub version: u32,
    /// The scene.
    pub scene: Scene,
    /// Steps done.
    pub step: u64,
    /// Positions.
    pub x: Vec<f64>,
    /// Positions.
    pub y: Vec<f64>,
    /// Shape indices.
    pub p0: Vec<f64>,
    /// Polarities.
    pub theta: Vec<f64>,
    /// Unwrapped displacements.
    pub dx: Vec<f64>,
    /// Unwrapped displacements.
    pub dy: Vec<f64>,
    /// Noise generator.
    pub noise: rand_xoshiro::Xoshiro256PlusPlus,
    /// Mesh storage (triangles, adjacency, one triangle per cell), restored as saved
    /// so that every later sum runs in the same order.
    pub mesh: (Vec<[u32; 3]>, Vec<[u32; 3]>, Vec<u32>),
    /// Samples so far.
    pub samples: Vec<Sample>,
    /// Counters so far.
    pub counters: MeshCounters,
    /// The rigidity observers' record so far (empty without them).
    #[serde(default)]
    pub observed: Observed,
    /// The scene's number of each cell (`run.resort_every`; empty: never
    /// renumbered). Every per-cell column above is in the simulation's numbering.
    #[serde(default)]
    pub ids: Vec<u32>,
}

// 2: p0 is the shape index (P0 = p0 sqrt(A0)), substrate lengths are in units of
// sqrt(A0), and relaxation moves are capped; a version-1 checkpoint would resume
// into different physics.
// 3: substrate tiles are computed from a counter-based hash (GaussianTiles), no
// longer drawn in sequence: a version-2 checkpoint of a substrate scene would
// resume on another substrate. Version 2 of any other scene resumes unchanged.
// 4: cells may be renumbered (`ids`, run.resort_every): an older confluent would
// write the outputs of such a checkpoint in the wrong order. Versions 2 and 3
// resume unchanged (their cells never are).
// 5: the polarities' noise is drawn per block of 4096 cells, each from its own
// stream keyed once a step (`rng::block_stream`), no longer in cell order from the
// noise stream itself: an older checkpoint of a scene with noise (v0 and D_r
// both non-zero) would resume into another trajectory than either build's run
// from the start. Older ones of any other scene resume unchanged.
const STATE_VERSION: u32 = 5;

impl Simulation {
    /// Resumes from a checkpointed state.
    pub fn from_state(state: State) -> Result<Self> {
        Self::from_state_reporting(state, &|_, _, _| {})
    }

    /// [`Simulation::from_state`], reporting the progress of long preparations.
    pub fn from_state_reporting(state: State, report: Report<'_>) -> Result<Self> {
        let substrate = state.scene.disorder.kind == crate::config::DisorderKind::Substrate;
        if state.version == 2 && substrate {
            bail!(
                "the checkpoint (format 2) was written by an older confluent, whose substrate \
                 tiles this one draws differently; rerun this substrate scene from the start"
            );
        }
        let m = &state.scene.motility;
        if (2..=4).contains(&state.version) && m.v0 != 0.0 && m.rotational_diffusion != 0.0 {
            bail!(
                "the checkpoint (format {}) was written by an older confluent, which drew the \
                 polarities' noise differently; rerun this scene from the start (or resume it \
                 with the confluent that wrote it)",
                state.version
            );
        }
        if !(2..=STATE_VERSION).contains(&state.version) {
            bail!(
                "checkpoint format {} is not one this confluent reads (2 to {STATE_VERSION})",
                state.version
            );
        }
        let scene = state.scene;
        scene.validate()?;
        let n = scene.tissue.cells;
        for (name, len) in [
            ("x", state.x.len()),
            ("y", state.y.len()),
            ("p0", state.p0.len()),
            ("theta", state.theta.len()),
            ("dx", state.dx.len()),
            ("dy", state.dy.len()),
        ] {
            if len != n {
                bail!("checkpoint column `{name}` has {len} entries for {n} cells");
            }
        }
        for (name, col) in [
            ("p0", &state.p0),
            ("theta", &state.theta),
            ("dx", &state.dx),
            ("dy", &state.dy),
        ] {
            if let Some(i) = col.iter().position(|v| !v.is_finite()) {
                bail!("checkpoint column `{name}` has a non-finite value at cell {i}");
            }
        }
        if !state.ids.is_empty() {
            let mut seen = vec![false; n];
            if state.ids.len() != n
                || !state
                    .ids
                    .iter()
                    .all(|&i| (i as usize) < n && !std::mem::replace(&mut seen[i as usize], true))
            {
                bail!("checkpoint `ids` is not a numbering of the {n} cells (each of 0..{n} once)");
            }
        }
        let (relax, total) = (
            scene.run.relax_steps,
            scene.run.relax_steps + scene.run.steps,
        );
        // A finished run's checkpoint is one past its final state, `total`.
        if state.step > total + 1 {
            bail!(
                "checkpoint step {} is past the end of its run ({relax} relaxation and {} production steps)",
                state.step,
                scene.run.steps
            );
        }
        // One sample every run.msd_every production steps from the first, and
        // one of the final state: a count that does not fit the step is a
        // checkpoint edited by hand, which would resume into a short msd.csv.
        let every = scene.run.msd_every;
        if every > 0 && state.step > relax {
            let taken =
                (state.step.min(total) - relax).div_ceil(every) + u64::from(state.step > total);
            if state.samples.len() as u64 != taken {
                bail!(
                    "checkpoint holds a sample count of {} where its step {} has taken {taken}",
                    state.samples.len(),
                    state.step
                );
            }
        } else if state.step <= relax && !state.samples.is_empty() {
            bail!(
                "checkpoint holds a sample count of {} at step {}, in its relaxation (none is taken there)",
                state.samples.len(),
                state.step
            );
        }
        let l = scene.box_side();
        let bx = PeriodicBox::new(l, l)?;
        let mut tissue = Tissue::new(bx, state.x, state.y, state.p0, moduli(&scene))
            .context("rebuilding the mesh from the checkpoint")?;
        let (tri, adj, cell_tri) = &state.mesh;
        {
            let (t, a, c) = tissue.mesh.storage_mut();
            if t.len() != tri.len() || a.len() != adj.len() || c.len() != cell_tri.len() {
                bail!("checkpoint mesh does not have the sizes of {n} cells");
            }
            t.copy_from_slice(tri);
            a.copy_from_slice(adj);
            c.copy_from_slice(cell_tri);
        }
        tissue.mesh.restore().context("checkpoint mesh")?;
        let (substrate, substrate_disk) = substrate_of(&scene, report)?;
        let mut observers = scene
            .observe
            .rigidity
            .then(|| Observers::new(&scene.observe, n));
        let observed = if scene.observe.rigidity && state.observed.tension.counts.is_empty() {
            Observers::empty(&scene.observe)
        } else {
            state.observed
        };
        if observed.tension.counts.len() != scene.observe.tension_bins as usize
            && scene.observe.rigidity
        {
            bail!("checkpoint tension histogram does not have observe.tension_bins bins");
        }
        if scene.has_mechanics() && state.step > scene.run.relax_steps + scene.run.steps {
            // A finished run's areas and perimeters, which its outputs are written
            // from: measured without repair (the last step measured these positions,
            // so the mesh is theirs), in the same summation order as the update.
            tissue
                .energy()
                .context("measuring the checkpoint's tissue")?;
            // And its cluster labels, observed again into a record thrown away.
            if let Some(obs) = observers.as_mut() {
                let unit = scene.tissue.preferred_area.sqrt();
                let mut scratch = Observers::empty(&scene.observe);
                let t = &tissue;
                obs.observe(
                    true,
                    0.0,
                    &t.mesh,
                    &t.bx,
                    &t.cells.view(),
                    unit,
                    &mut scratch,
                )?;
            }
        }
        Ok(Self {
            tissue,
            motion: Motion {
                theta: crate::pages::copied(&state.theta),
                dx: crate::pages::copied(&state.dx),
                dy: crate::pages::copied(&state.dy),
            },
            substrate,
            substrate_disk,
            last_tiles: Vec::new(),
            noise: Stream::from_generator(state.noise),
            step: state.step,
            samples: state.samples,
            counters: state.counters,
            observers,
            observed,
            frames: Vec::new(),
            ids: state.ids,
            scene,
        })
    }

    /// The state a checkpoint needs.
    pub fn state(&self) -> State {
        // A checkpoint counts the frames written before it.
        debug_assert!(self.frames.is_empty(), "trajectory frames left unwritten");
        let c = &self.tissue.cells;
        State {
            version: STATE_VERSION,
            scene: self.scene.clone(),
            step: self.step,
            x: c.x.clone(),
            y: c.y.clone(),
            p0: c.p0.clone(),
            theta: self.motion.theta.clone(),
            dx: self.motion.dx.clone(),
            dy: self.motion.dy.clone(),
            noise: self.noise.generator().clone(),
            mesh: (
                self.tissue.mesh.triangles().to_vec(),
                self.tissue.mesh.adjacency().to_vec(),
                self.tissue.mesh.cell_triangles().to_vec(),
            ),
            samples: self.samples.clone(),
            counters: self.counters,
            observed: self.observed.clone(),
            ids: self.ids.clone(),
        }
    }
}
