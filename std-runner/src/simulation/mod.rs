//! One simulation: a scene's tissue, its disorder and its dynamics, stepped.
//!
//! This module holds the run and its step loop; `init` draws a fresh run, `state`
//! checkpoints and resumes one, `sample` measures what production records, `fit`
//! fits D to it, `diagnosis` puts what went wrong in the scene's terms, and `host`
//! is what an embedding host does between steps.

mod diagnosis;
mod fit;
mod host;
mod init;
mod observe;
mod sample;
mod state;

pub use observe::{Averages, Histogram, Observed, Observers, Row, scene_labels};

pub use fit::fit_diffusion;
pub use sample::{Sample, Snapshot};
pub use state::State;

use crate::config::{DisorderKind, Scene};
use crate::substrate::{Field, SubstrateField};
use crate::tissue::{Tissue, hilbert_order, permuted};
use anyhow::Result;
use confluent_core::dynamics::{
    Active, Activity, Ballistic, Fixed, GaussianTiles, Motion, Passive, RememberedTiles,
    ShapeIndex, Substrate,
};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::step::{Dynamics, Integrator, MeshFilter, Stage, Stepper};
use confluent_core::{CellsMut, Moduli, PeriodicBox};
use sample::{sample, snapshot};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// Mesh maintenance counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshCounters {
    /// Edge flips.
    pub flips: u64,
    /// Full rebuilds: after a move inverted triangles that local recovery could not
    /// mend (and the first build after a start or a resume).
    pub rebuilds: u64,
    /// Of `rebuilds`, those during production (after the relaxation). A step that
    /// rebuilds reports no flips: the rebuild absorbs the topology changes.
    #[serde(default)]
    pub production_rebuilds: u64,
    /// Patches of triangles a move inverted, mended locally.
    #[serde(default)]
    pub recoveries: u64,
    /// Production steps whose move inverted triangles (mended or rebuilt): each
    /// means a cell crossed a neighbour's edge within one step (the run warns).
    #[serde(default)]
    pub production_inversions: u64,
    /// Edges and triangles sent to the exact predicates by the filter.
    pub exact_tests: u64,
    /// Split kernels that ran serially instead, their part's deferred list full
    /// (`--threads` above 1 only; the same bits, more time).
    #[serde(default)]
    pub serial_fallbacks: u64,
    /// Renumberings of the cells along the Hilbert curve (`run.resort_every`),
    /// each with a mesh build (not counted in `rebuilds`).
    #[serde(default)]
    pub renumberings: u64,
    /// Production steps whose longest move exceeded half a cell spacing: steps too
    /// coarse for the forces there (the run warns).
    #[serde(default)]
    pub coarse_steps: u64,
    /// The longest of those moves.
    #[serde(default)]
    pub longest_move: f64,
}

/// A running simulation.
pub struct Simulation {
    /// The scene (validated).
    pub scene: Scene,
    /// Cells, mesh and buffers.
    pub tissue: Tissue,
    /// Polarities and unwrapped displacements.
    pub motion: Motion<Vec<f64>>,
    /// The substrate the cells sit on (substrate scenes), already averaged.
    pub substrate: Option<SubstrateField>,
    /// Tiles in the substrate's averaging disk.
    pub substrate_disk: usize,
    /// Each cell's last substrate tile and its value (unaveraged substrates, whose
    /// tiles are computed: [`RememberedTiles`]); not checkpointed, a resumed run
    /// starts it forgotten.
    pub last_tiles: Vec<[u64; 2]>,
    /// The noise stream.
    pub noise: Stream,
    /// Steps done, relaxation included.
    pub step: u64,
    /// Production samples so far.
    pub samples: Vec<Sample>,
    /// Mesh maintenance counters.
    pub counters: MeshCounters,
    /// The rigidity observers' buffers (none unless `observe.rigidity`).
    pub observers: Option<Observers>,
    /// What they observed so far.
    pub observed: Observed,
    /// Trajectory frames taken and not yet written (`output.trajectory_every`); the
    /// host drains them after each [`Simulation::run_until`].
    pub frames: Vec<Snapshot>,
    /// The scene's number of the cell each index holds, once `run.resort_every`
    /// renumbered them (empty before: every index is its own number). Every
    /// per-cell column here is in the simulation's numbering; outputs are in the
    /// scene's ([`Simulation::in_scene_order`]).
    pub ids: Vec<u32>,
}

/// `col`, one value per cell in the numbering of `ids` ([`Simulation::ids`]), in
/// the scene's.
fn scene_order<'a, T: Copy>(ids: &[u32], col: &'a [T]) -> Cow<'a, [T]> {
    if ids.is_empty() {
        return Cow::Borrowed(col);
    }
    let mut out = col.to_vec();
    for (&id, &v) in ids.iter().zip(col) {
        out[id as usize] = v;
    }
    Cow::Owned(out)
}

/// The scene's elastic moduli.
pub fn moduli(scene: &Scene) -> Moduli {
    Moduli {
        area: scene.tissue.area_modulus,
        perimeter: scene.tissue.perimeter_modulus,
        preferred_area: scene.tissue.preferred_area,
    }
}

/// What a long preparation reports: `(what, done, total)`.
pub type Report<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// What a host may do between the forces and the move of every step (the cells in
/// the simulation's numbering, [`Simulation::ids`], which a renumbering changes
/// after a step: a hook that acts on particular cells of a renumbered scene steps
/// one step per [`Simulation::run_until`] and reads `ids` between): with
/// `run.integrator = "heun"` at both of a step's force evaluations, and again when
/// a step is retried after its build workspace grew, so a hook adds forces (or sets
/// `p0`) as a function of the state it is shown, not by counting its calls.
pub type Hook<'a> = &'a mut dyn FnMut(&mut CellsMut<'_>);

/// Work done with a scene's production step, compiled for the scene's effects
/// ([`Simulation::with_stepper`]). `shape` is the step's own shape-index source,
/// for a caller that times the step's stages one by one.
pub(crate) trait StepperTask {
    /// What the work returns.
    type Output;
    /// Does the work on `sim` with its `production` step.
    fn run<S: ShapeIndex + Clone, A: Activity + Clone>(
        self,
        sim: &mut Simulation,
        shape: &S,
        production: Stepper<S, A>,
    ) -> Result<Self::Output>;
}

/// [`Simulation::run_until`]'s work: the step loop up to `target`.
struct RunUntil<'a> {
    target: u64,
    hook: Hook<'a>,
}

impl StepperTask for RunUntil<'_> {
    type Output = ();
    fn run<S: ShapeIndex + Clone, A: Activity + Clone>(
        self,
        sim: &mut Simulation,
        _: &S,
        production: Stepper<S, A>,
    ) -> Result<()> {
        sim.advance(production, self.target, self.hook)
    }
}

/// The scene's substrate, averaged, and the tiles in its averaging disk (none for
/// other scenes). Its tiles are computed from a key drawn from the scene's own
/// stream, so a resumed run recomputes the substrate instead of saving it (and a
/// figure recomputes it from the run's scene); only an averaged field is stored.
pub fn substrate_of(
    scene: &Scene,
    report: Report<'_>,
) -> Result<(Option<SubstrateField>, usize), crate::interrupt::Interrupted> {
    if scene.disorder.kind != DisorderKind::Substrate {
        return Ok((None, 0));
    }
    let d = &scene.disorder;
    let key = Stream::new(scene.run.seed, scene.run.index, Purpose::Disorder).bits();
    let n = scene.tiles_per_side();
    let l = scene.box_side();
    let bx = PeriodicBox::new(l, l).expect("a validated scene's box");
    let tiles = GaussianTiles::new(&bx, key, n, n, scene.tissue.shape_index, d.sigma);
    if !d.averaged() {
        let tile = d.tile;
        return Ok((Some(SubstrateField::Tiles { tiles, tile }), 1));
    }
    let (mut field, count) = Field::averaged(&tiles, d.tile, d.xi, &|k| {
        report("averaging the substrate", k, n)
    })?;
    // The second reading of the averaged substrate: a correlated field of sd sigma.
    if d.normalize {
        field.rescale(d.sigma);
    }
    Ok((Some(SubstrateField::Averaged(field)), count))
}

impl Simulation {
    /// Total steps of the run: relaxation plus production.
    pub fn total_steps(&self) -> u64 {
        self.scene.run.relax_steps + self.scene.run.steps
    }

    /// The step (counted as [`Simulation::step`]) whose state the next trajectory
    /// frame holds, if any is left: `run_until(s + 1)` takes it.
    pub fn next_frame_step(&self) -> Option<u64> {
        let every = self.scene.output.trajectory_every;
        let relax = self.scene.run.relax_steps;
        if every == 0 {
            return None;
        }
        let done = self.step.saturating_sub(relax);
        let s = relax + done.div_ceil(every) * every;
        (s <= self.total_steps()).then_some(s)
    }

    /// Whether the run has taken all its steps and its last sample.
    pub fn is_done(&self) -> bool {
        self.step > self.total_steps()
    }

    /// Steps until `target` steps are done (capped at the end of the run, where it
    /// takes the final sample). `hook` may add forces (or change shape indices)
    /// between the force evaluation and the move of every step: the embedding point
    /// for a host simulator. Once a signal asked the process to stop
    /// ([`crate::interrupt`]), it returns [`crate::interrupt::Interrupted`] before
    /// the next step, the state whole.
    pub fn run_until(&mut self, target: u64, hook: Hook<'_>) -> Result<()> {
        self.with_stepper(RunUntil { target, hook })
    }

    /// Runs `task` with the scene's production step. The scene's effects pick the
    /// step's types in two levels: the shape-index source here, the activity in
    /// `with_shape`; so every caller (the run, the bench) steps with the code a run
    /// of the scene compiles to.
    pub(crate) fn with_stepper<T: StepperTask>(&mut self, task: T) -> Result<T::Output> {
        let field = self.substrate.take();
        let mut last = std::mem::take(&mut self.last_tiles);
        let result = match &field {
            None => self.with_shape(Fixed, task),
            Some(SubstrateField::Tiles { tiles, .. }) => {
                last.resize(self.tissue.cells.x.len(), RememberedTiles::FORGOTTEN);
                self.with_shape(RememberedTiles::new(*tiles, &mut last), task)
            }
            Some(SubstrateField::Averaged(f)) => {
                match Substrate::new(&self.tissue.bx, &f.values, f.n, f.n) {
                    Ok(s) => self.with_shape(s, task),
                    Err(e) => Err(e.into()),
                }
            }
        };
        self.substrate = field;
        self.last_tiles = last;
        result
    }

    fn with_shape<S: ShapeIndex + Clone, T: StepperTask>(
        &mut self,
        shape: S,
        task: T,
    ) -> Result<T::Output> {
        let m = &self.scene.motility;
        let (v0, dr) = (m.v0, m.rotational_diffusion);
        if v0 == 0.0 {
            let production = self.stepper(shape.clone(), Passive);
            task.run(self, &shape, production)
        } else if dr == 0.0 {
            let production = self.stepper(shape.clone(), Ballistic { v0 });
            task.run(self, &shape, production)
        } else {
            let active = Active {
                v0,
                rotational_diffusion: dr,
            };
            let production = self.stepper(shape.clone(), active);
            task.run(self, &shape, production)
        }
    }

    /// The production step of the scene (relaxation caps its moves).
    fn stepper<S: ShapeIndex, A: Activity>(&self, shape: S, activity: A) -> Stepper<S, A> {
        let run = &self.scene.run;
        let dynamics = Dynamics {
            dt: run.dt,
            mobility: self.scene.motility.mobility,
            max_move: f64::INFINITY,
            integrator: match run.integrator {
                crate::config::Integrator::Euler => Integrator::Euler,
                crate::config::Integrator::Heun => Integrator::Heun,
            },
        };
        let filter = match run.mesh_filter {
            crate::config::MeshFilter::Certified => MeshFilter::Certified,
            crate::config::MeshFilter::Exact => MeshFilter::Exact,
        };
        let precision = match run.precision {
            crate::config::Precision::F64 => confluent_core::Precision::F64,
            crate::config::Precision::F32 => confluent_core::Precision::F32,
        };
        Stepper::new(
            self.tissue.bx,
            self.tissue.moduli,
            dynamics,
            shape,
            activity,
        )
        .with_mesh_filter(filter)
        .with_precision(precision)
    }

    /// Renumbers the cells if `run.resort_every` says so before the next step,
    /// [`Simulation::step`] (not before the final measurement, which moves nothing,
    /// and never in an active gas, whose step reads no neighbours and keeps no
    /// mesh). Called when the step before is done.
    pub(crate) fn renumber_if_due(&mut self) -> Result<()> {
        let (s, every) = (self.step, self.scene.run.resort_every);
        let due = every > 0 && s > 0 && s < self.total_steps() && s.is_multiple_of(every);
        if due && self.scene.has_mechanics() {
            self.renumber().map_err(|e| self.blew_up(e.into(), s))?;
        }
        Ok(())
    }

    /// Renumbers the cells along the Hilbert curve of their positions
    /// ([`hilbert_order`], [`Simulation::reorder`]).
    pub fn renumber(&mut self) -> Result<(), confluent_core::MeshError> {
        let c = &self.tissue.cells;
        let order = hilbert_order(&self.tissue.bx, &c.x, &c.y);
        self.reorder(&order)?;
        self.counters.renumberings += 1;
        Ok(())
    }

    /// Renumbers the cells in `order` (`order[i]`: the old number of the new cell
    /// `i`), every per-cell column with them ([`Tissue::reorder`]), and records the
    /// scene's numbers in [`Simulation::ids`].
    pub fn reorder(&mut self, order: &[u32]) -> Result<(), confluent_core::MeshError> {
        self.tissue.reorder(order)?;
        let m = &mut self.motion;
        for col in [&mut m.theta, &mut m.dx, &mut m.dy] {
            let moved = permuted(col, order);
            col.copy_from_slice(&moved);
        }
        // The remembered substrate tiles are not moved: the step holds them while
        // it runs, and each slot is checked against its cell's tile, so after a
        // renumbering every cell recomputes its tile once.
        if let Some(obs) = self.observers.as_mut() {
            for labels in &mut obs.labels {
                *labels = permuted(labels, order);
            }
        }
        self.ids = if self.ids.is_empty() {
            order.to_vec()
        } else {
            permuted(&self.ids, order)
        };
        Ok(())
    }

    /// `col`, one value per cell in the simulation's numbering, in the scene's:
    /// how every output is written.
    pub fn in_scene_order<'a, T: Copy>(&self, col: &'a [T]) -> Cow<'a, [T]> {
        scene_order(&self.ids, col)
    }

    /// `col`, one value per cell in the scene's numbering (from a host), in the
    /// simulation's.
    pub fn in_simulation_order<'a, T: Copy>(&self, col: &'a [T]) -> Cow<'a, [T]> {
        if self.ids.is_empty() {
            return Cow::Borrowed(col);
        }
        Cow::Owned(permuted(col, &self.ids))
    }

    /// The step loop: core's step, with a sample between its forces and its move.
    fn advance<S: ShapeIndex + Clone, A: Activity + Clone>(
        &mut self,
        production: Stepper<S, A>,
        target: u64,
        hook: Hook<'_>,
    ) -> Result<()> {
        let (relax, total) = (self.scene.run.relax_steps, self.total_steps());
        let (every, observe_every) = (self.scene.run.msd_every, self.scene.observe.every);
        let frame_every = self.scene.output.trajectory_every;
        let frame_labels = self
            .scene
            .output
            .trajectory_fields
            .iter()
            .any(|f| f.starts_with("cluster_"));
        let unit = self.scene.tissue.preferred_area.sqrt();
        let dt = self.scene.run.dt;
        let relaxation = production.with_max_move(self.scene.run.relax_max_move * unit);
        // A production move this long already crosses neighbours: counted, and the
        // run warns (beyond four times this the integrator stops the run).
        let coarse = 0.5 * unit;
        let target = target.min(total + 1);
        while self.step < target {
            // At a step boundary, where a checkpoint holds the whole state.
            if let Some(i) = crate::interrupt::requested() {
                return Err(i.into());
            }
            let s = self.step;
            if s == relax {
                self.motion.reset_displacement();
            }
            let due = s >= relax && (s - relax).is_multiple_of(every);
            // Observations every observe.every production steps, and of the final
            // state (the state the outputs hold).
            let observe = self.observers.is_some()
                && s >= relax
                && ((s - relax).is_multiple_of(observe_every) || s == total);
            let frame = frame_every > 0 && s >= relax && (s - relax).is_multiple_of(frame_every);
            // A frame's labels are observed with it (validation puts every frame
            // on an observation).
            let labels = frame && frame_labels;
            let t = (s.saturating_sub(relax)) as f64 * dt;
            let report = if s == total {
                // The final state: measured and sampled, not moved.
                let report = self
                    .tissue
                    .evaluate_with(&production)
                    .map_err(|e| self.blew_up(e.into(), s))?;
                let tissue = &self.tissue;
                let k = s - relax;
                self.samples.push(sample(
                    &self.scene,
                    &tissue.moduli,
                    &tissue.cells.view(),
                    &self.motion,
                    k,
                ));
                if let (true, Some(obs)) = (observe, self.observers.as_mut()) {
                    let (c, bx) = (tissue.cells.view(), tissue.bx);
                    obs.observe(true, t, &tissue.mesh, &bx, &c, unit, &mut self.observed)?;
                }
                if frame {
                    let labels = self.observers.as_ref().map(|o| &o.labels);
                    let c = tissue.cells.view();
                    let f = snapshot(&self.scene, &self.ids, &c, &self.motion, labels, k);
                    self.frames.push(f);
                }
                report
            } else {
                let stepper = if s < relax { &relaxation } else { &production };
                let (scene, samples, moduli) = (&self.scene, &mut self.samples, self.tissue.moduli);
                let (observers, observed) = (&mut self.observers, &mut self.observed);
                let (frames, ids) = (&mut self.frames, &self.ids);
                let bx = self.tissue.bx;
                let mut failed = None;
                let mut motion = self.motion.view_mut();
                // A step retried after its workspace grew shows the hook its start
                // again: the state is sampled once.
                let mut started = false;
                let result = self.tissue.step(
                    stepper,
                    &mut motion,
                    &mut self.noise,
                    |c, m, mesh, stage| {
                        if stage != Stage::Start || started {
                            hook(c);
                            return;
                        }
                        started = true;
                        if due {
                            samples.push(sample(scene, &moduli, &c.view(), m, s - relax));
                        }
                        if let (true, Some(obs)) = (observe, observers.as_mut()) {
                            failed = obs
                                .observe(labels, t, mesh, &bx, &c.view(), unit, observed)
                                .err();
                        }
                        if frame {
                            let labels = observers.as_ref().map(|o| &o.labels);
                            frames.push(snapshot(scene, ids, &c.view(), m, labels, s - relax));
                        }
                        hook(c);
                    },
                );
                let report = result.map_err(|e| self.blew_up(e, s))?;
                if let Some(e) = failed {
                    return Err(e.context(format!("observing the tissue at step {s}")));
                }
                report
            };
            self.step += 1;
            // Renumbered as soon as the step before is done, so that between calls
            // (a host's forces, a checkpoint) the numbering is the next step's.
            self.renumber_if_due()?;
            let c = &mut self.counters;
            c.flips += u64::from(report.flips);
            c.exact_tests += u64::from(report.exact_tests);
            c.rebuilds += u64::from(report.rebuilt);
            c.recoveries += u64::from(report.recovered);
            c.serial_fallbacks += u64::from(report.serial_fallbacks);
            if s > relax {
                c.production_rebuilds += u64::from(report.rebuilt);
                c.production_inversions += u64::from(report.rebuilt || report.recovered > 0);
            }
            // Production moves (from step `relax` on; relaxation moves are capped).
            if s >= relax && report.longest_move > coarse {
                c.coarse_steps += 1;
                c.longest_move = c.longest_move.max(report.longest_move);
            }
        }
        Ok(())
    }
}
