//! One simulation: a scene's tissue, its disorder and its dynamics, stepped.

use crate::config::{DisorderKind, Scene};
use crate::substrate::Field;
use crate::tissue::Tissue;
use anyhow::{Context, Result, bail};
use confluent_core::dynamics::{
    Active, Activity, Ballistic, Fixed, Motion, MoveError, Passive, ShapeIndex, Substrate,
};
use confluent_core::mesh::hilbert_key;
use confluent_core::rng::{Purpose, Stream};
use confluent_core::step::{Dynamics, StepError, Stepper};
use confluent_core::{CellsMut, CellsRef, MeshError, Moduli, PeriodicBox};
use serde::{Deserialize, Serialize};

/// One production sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time since the start of production.
    pub t: f64,
    /// Mean squared (unwrapped) displacement since the start of production.
    pub msd: f64,
    /// Mean observed shape index `<P_i / sqrt(A_i)>` (NaN without mechanics: no
    /// tessellation is kept; JSON writes it as null).
    #[serde(deserialize_with = "nan_if_null")]
    pub q: f64,
    /// Energy per cell (zero without mechanics).
    pub energy: f64,
}

/// Reads JSON's null (how serde_json writes NaN) back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Mesh maintenance counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshCounters {
    /// Edge flips.
    pub flips: u64,
    /// Full rebuilds after a move inverted a triangle.
    pub rebuilds: u64,
    /// Of `rebuilds`, those during production (after the relaxation). A step that
    /// rebuilds reports no flips: the rebuild absorbs the topology changes.
    #[serde(default)]
    pub production_rebuilds: u64,
    /// Edges and triangles sent to the exact predicates by the filter.
    pub exact_tests: u64,
    /// Production steps whose longest move exceeded half a cell spacing: steps too
    /// coarse for the forces there (the run warns).
    #[serde(default)]
    pub coarse_steps: u64,
    /// The longest of those moves.
    #[serde(default)]
    pub longest_move: f64,
}

/// More production steps than one in this many rebuilding the mesh draws a warning.
const REBUILD_WARNING_RATIO: u64 = 5;

/// A running simulation.
pub struct Simulation {
    /// The scene (validated).
    pub scene: Scene,
    /// Cells, mesh and buffers.
    pub tissue: Tissue,
    /// Polarities and unwrapped displacements.
    pub motion: Motion<Vec<f64>>,
    /// The substrate the cells sit on (substrate scenes), already averaged.
    pub substrate: Option<Field>,
    /// Tiles in the substrate's averaging disk.
    pub substrate_disk: usize,
    /// The noise stream.
    pub noise: Stream,
    /// Steps done, relaxation included.
    pub step: u64,
    /// Production samples so far.
    pub samples: Vec<Sample>,
    /// Mesh maintenance counters.
    pub counters: MeshCounters,
}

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
}

// 2: p0 is the shape index (P0 = p0 sqrt(A0)), substrate lengths are in units of
// sqrt(A0), and relaxation moves are capped; a version-1 checkpoint would resume
// into different physics.
const STATE_VERSION: u32 = 2;

fn moduli(scene: &Scene) -> Moduli {
    Moduli {
        area: scene.tissue.area_modulus,
        perimeter: scene.tissue.perimeter_modulus,
        preferred_area: scene.tissue.preferred_area,
    }
}

/// What a long preparation reports: `(what, done, total)`.
pub type Report<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

fn substrate_of(scene: &Scene, report: Report<'_>) -> (Option<Field>, usize) {
    if scene.disorder.kind != DisorderKind::Substrate {
        return (None, 0);
    }
    let d = &scene.disorder;
    let mut rng = Stream::new(scene.run.seed, scene.run.index, Purpose::Disorder);
    let raw = Field::gaussian(
        scene.tiles_per_side(),
        d.tile,
        scene.tissue.shape_index,
        d.sigma,
        &mut rng,
    );
    let rows = raw.n;
    let (field, n) =
        raw.disk_average_reporting(d.xi, &|k| report("averaging the substrate", k, rows));
    (Some(field), n)
}

impl Simulation {
    /// A fresh run of `scene`: random positions and polarities, disorder drawn, mesh
    /// built. Everything is drawn from the run's streams, so it is reproducible.
    pub fn new(scene: Scene) -> Result<Self> {
        Self::new_reporting(scene, &|_, _, _| {})
    }

    /// [`Simulation::new`], reporting the progress of long preparations (the
    /// substrate's averaging).
    pub fn new_reporting(scene: Scene, report: Report<'_>) -> Result<Self> {
        scene.validate()?;
        let n = scene.tissue.cells;
        let l = scene.box_side();
        let bx = PeriodicBox::new(l, l)?;
        let mut init = Stream::new(scene.run.seed, scene.run.index, Purpose::Initial);
        let (substrate, substrate_disk) = substrate_of(&scene, report);
        let p0 = match scene.disorder.kind {
            DisorderKind::Cell => {
                let mut rng = Stream::new(scene.run.seed, scene.run.index, Purpose::Disorder);
                (0..n)
                    .map(|_| scene.tissue.shape_index + scene.disorder.sigma * rng.normal())
                    .collect()
            }
            _ => vec![scene.tissue.shape_index; n],
        };
        let theta: Vec<f64> = (0..n)
            .map(|_| std::f64::consts::TAU * init.uniform())
            .collect();
        // Uniform random centres now and then leave a hole too large for a small box;
        // redraw (deterministically, from the same stream) rather than fail.
        let mut tries = 0;
        let tissue = loop {
            let x: Vec<f64> = (0..n).map(|_| bx.wrap(l * init.uniform(), 0.0).0).collect();
            let y: Vec<f64> = (0..n).map(|_| bx.wrap(0.0, l * init.uniform()).1).collect();
            // Cells are numbered along a Hilbert curve through their initial positions
            // (cells are statistically identical before their disorder is assigned), so
            // neighbours sit close in memory.
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by_key(|&i| (hilbert_key(&bx, x[i], y[i]), i));
            let x: Vec<f64> = order.iter().map(|&i| x[i]).collect();
            let y: Vec<f64> = order.iter().map(|&i| y[i]).collect();
            match Tissue::new(bx, x, y, p0.clone(), moduli(&scene)) {
                Ok(t) => break t,
                Err(MeshError::EdgeTooLong { .. }) if tries < 100 => tries += 1,
                Err(e) => return Err(e).context("building the initial mesh"),
            }
        };
        let mut sim = Self {
            tissue,
            motion: Motion {
                theta,
                dx: vec![0.0; n],
                dy: vec![0.0; n],
            },
            substrate,
            substrate_disk,
            noise: Stream::new(scene.run.seed, scene.run.index, Purpose::Noise),
            step: 0,
            samples: Vec::new(),
            counters: MeshCounters::default(),
            scene,
        };
        sim.refresh_shape();
        Ok(sim)
    }

    /// Resumes from a checkpointed state.
    pub fn from_state(state: State) -> Result<Self> {
        Self::from_state_reporting(state, &|_, _, _| {})
    }

    /// [`Simulation::from_state`], reporting the progress of long preparations.
    pub fn from_state_reporting(state: State, report: Report<'_>) -> Result<Self> {
        if state.version != STATE_VERSION {
            bail!(
                "checkpoint format {} is not the supported {}",
                state.version,
                STATE_VERSION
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
        let end = scene.run.relax_steps + scene.run.steps + 1;
        if state.step > end {
            bail!(
                "checkpoint step {} is past the end of its run ({end} steps)",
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
        let (substrate, substrate_disk) = substrate_of(&scene, report);
        if scene.has_mechanics() && state.step > scene.run.relax_steps + scene.run.steps {
            // A finished run's areas and perimeters, which its outputs are written
            // from: measured without repair (the last step measured these positions,
            // so the mesh is theirs), in the same summation order as the update.
            tissue
                .energy()
                .context("measuring the checkpoint's tissue")?;
        }
        Ok(Self {
            tissue,
            motion: Motion {
                theta: state.theta,
                dx: state.dx,
                dy: state.dy,
            },
            substrate,
            substrate_disk,
            noise: Stream::from_generator(state.noise),
            step: state.step,
            samples: state.samples,
            counters: state.counters,
            scene,
        })
    }

    /// The state a checkpoint needs.
    pub fn state(&self) -> State {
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
        }
    }

    /// What makes this run's numbers suspect, in words (empty for a sound run).
    ///
    /// Continuous motion never inverts a Delaunay triangle (a flip always comes
    /// first), so a rebuild means a step moved a cell across a neighbour's edge: a
    /// discretisation event. At large shape indices (p0 above about 5) the tissue
    /// fills with thin, nearly flat Delaunay triangles whose Voronoi vertices, and so
    /// the forces, are very sensitive to the cells' positions; a time step too large
    /// for them inverts triangles in most steps, keeps the tissue far from its
    /// relaxed states (q well below p0) and pays a full rebuild every step.
    pub fn warnings(&self) -> Vec<String> {
        let relax = self.scene.run.relax_steps;
        let production = self.step.saturating_sub(relax + 1);
        let rebuilt = self.counters.production_rebuilds;
        let mut w = Vec::new();
        let coarse = self.counters.coarse_steps;
        if coarse > 0 {
            w.push(format!(
                "{coarse} of {production} production steps moved a cell by more than half a cell spacing (longest {:.3}): \
                 run.dt = {} is too coarse for the forces there (cells pressed together, or stiff thin cells), \
                 so those steps are approximate; a smaller run.dt avoids it",
                self.counters.longest_move, self.scene.run.dt
            ));
        }
        if rebuilt >= 10 && REBUILD_WARNING_RATIO * rebuilt > production {
            w.push(format!(
                "the mesh was rebuilt after {rebuilt} of {production} production steps: \
                 moves inverted Delaunay triangles (cells crossed a neighbour's edge within \
                 one step), so run.dt = {} is too large for these forces and q, D and the \
                 energy are distorted; reduce run.dt (at shape index 5.5, 0.001 keeps \
                 rebuilds rare)",
                self.scene.run.dt
            ));
        }
        w
    }

    /// Total steps of the run: relaxation plus production.
    pub fn total_steps(&self) -> u64 {
        self.scene.run.relax_steps + self.scene.run.steps
    }

    /// Whether the run has taken all its steps and its last sample.
    pub fn is_done(&self) -> bool {
        self.step > self.total_steps()
    }

    fn refresh_shape(&mut self) {
        if let Some(f) = &self.substrate {
            let bx = self.tissue.bx;
            let c = &mut self.tissue.cells;
            Substrate::new(&bx, &f.values, f.n, f.n)
                .expect("field sized by the scene")
                .refresh(&c.x, &c.y, &mut c.p0);
        }
    }

    /// Steps until `target` steps are done (capped at the end of the run, where it
    /// takes the final sample). `hook` may add forces (or change shape indices)
    /// between the force evaluation and the move of every step: the embedding point
    /// for a host simulator.
    pub fn run_until(&mut self, target: u64, hook: Hook<'_>) -> Result<()> {
        // The scene's effects pick the step's types in two levels: the shape-index
        // source here, the activity in `with_shape`.
        let field = self.substrate.take();
        let result = match &field {
            None => self.with_shape(Fixed, target, hook),
            Some(f) => match Substrate::new(&self.tissue.bx, &f.values, f.n, f.n) {
                Ok(s) => self.with_shape(s, target, hook),
                Err(e) => Err(e.into()),
            },
        };
        self.substrate = field;
        result
    }

    fn with_shape<S: ShapeIndex + Clone>(
        &mut self,
        shape: S,
        target: u64,
        hook: Hook<'_>,
    ) -> Result<()> {
        let m = &self.scene.motility;
        let (v0, dr) = (m.v0, m.rotational_diffusion);
        if v0 == 0.0 {
            self.advance(self.stepper(shape, Passive), target, hook)
        } else if dr == 0.0 {
            self.advance(self.stepper(shape, Ballistic { v0 }), target, hook)
        } else {
            let active = Active {
                v0,
                rotational_diffusion: dr,
            };
            self.advance(self.stepper(shape, active), target, hook)
        }
    }

    /// The production step of the scene (relaxation caps its moves).
    fn stepper<S: ShapeIndex, A: Activity>(&self, shape: S, activity: A) -> Stepper<S, A> {
        let dynamics = Dynamics {
            dt: self.scene.run.dt,
            mobility: self.scene.motility.mobility,
            max_move: f64::INFINITY,
        };
        Stepper::new(
            self.tissue.bx,
            self.tissue.moduli,
            dynamics,
            shape,
            activity,
        )
    }

    /// The step loop: core's step, with a sample between its forces and its move.
    fn advance<S: ShapeIndex + Clone, A: Activity + Clone>(
        &mut self,
        production: Stepper<S, A>,
        target: u64,
        hook: Hook<'_>,
    ) -> Result<()> {
        let (relax, total) = (self.scene.run.relax_steps, self.total_steps());
        let every = self.scene.run.msd_every;
        let unit = self.scene.tissue.preferred_area.sqrt();
        let relaxation = production.with_max_move(self.scene.run.relax_max_move * unit);
        // A production move this long already crosses neighbours: counted, and the
        // run warns (beyond four times this the integrator stops the run).
        let coarse = 0.5 * unit;
        let target = target.min(total + 1);
        while self.step < target {
            let s = self.step;
            if s == relax {
                self.motion.reset_displacement();
            }
            let due = s >= relax && (s - relax).is_multiple_of(every);
            let report = if s == total {
                // The final state: measured and sampled, not moved.
                let report = self
                    .tissue
                    .evaluate_with(&production)
                    .map_err(|e| self.blew_up(e.into(), s))?;
                self.samples.push(self.sample(s - relax));
                report
            } else {
                let stepper = if s < relax { &relaxation } else { &production };
                let (scene, samples, moduli) = (&self.scene, &mut self.samples, self.tissue.moduli);
                let mut motion = self.motion.view_mut();
                let result = self
                    .tissue
                    .step(stepper, &mut motion, &mut self.noise, |c, m| {
                        if due {
                            samples.push(sample(scene, &moduli, &c.view(), m, s - relax));
                        }
                        hook(c);
                    });
                result.map_err(|e| self.blew_up(e, s))?
            };
            self.step += 1;
            let c = &mut self.counters;
            c.flips += u64::from(report.flips);
            c.exact_tests += u64::from(report.exact_tests);
            c.rebuilds += u64::from(report.rebuilt);
            if s > relax {
                c.production_rebuilds += u64::from(report.rebuilt);
            }
            // Production moves (from step `relax` on; relaxation moves are capped).
            if s >= relax && report.longest_move > coarse {
                c.coarse_steps += 1;
                c.longest_move = c.longest_move.max(report.longest_move);
            }
        }
        Ok(())
    }

    /// Explains a failure of step `s`: what happened, to which cell, and the likely
    /// cause in terms of the scene's keys.
    fn blew_up(&self, e: StepError, s: u64) -> anyhow::Error {
        let sc = &self.scene;
        let (t, m, r) = (&sc.tissue, &sc.motility, &sc.run);
        let phase = if s < r.relax_steps {
            format!("relaxation step {s}")
        } else {
            format!("production step {}", s - r.relax_steps)
        };
        let StepError::Move(MoveError::LargeMove { cell, distance, .. }) = e else {
            return anyhow::Error::new(e).context(format!("{phase} (step {s} of the run)"));
        };
        let c = &self.tissue.cells;
        let i = cell as usize;
        let (fx, fy) = (c.fx[i], c.fy[i]);
        let what = if fx.is_finite() && fy.is_finite() {
            format!(
                "cell {cell} moved by {distance:.3e} in one step (more than two cell spacings; force {:.3e}, perimeter {:.3e}, area {:.3e})",
                fx.hypot(fy),
                c.perimeter[i],
                c.area[i]
            )
        } else {
            format!(
                "the force on cell {cell} is not finite (perimeter {:.3e}, area {:.3e})",
                c.perimeter[i], c.area[i]
            )
        };
        let stiffness =
            r.dt * m.mobility * (t.area_modulus * t.preferred_area.max(1.0) + t.perimeter_modulus);
        let cause = if r.relax_steps == 0 && s < 1000 {
            "production started from random positions (run.relax_steps = 0), where cells almost on top of each other feel huge forces: relax first".to_string()
        } else if stiffness > 0.1 {
            format!(
                "the Euler step is unstable for these moduli (run.dt x motility.mobility x (K_A max(A0, 1) + K_P) = {stiffness:.2e}): reduce run.dt"
            )
        } else if t.shape_index > 4.4 {
            format!(
                "above a shape index of about 4.5 (tissue.shape_index = {}) the tissue is full of thin triangles whose forces are far stiffer than the moduli: reduce run.dt (0.001 suits p0 = 5.5)",
                t.shape_index
            )
        } else {
            format!(
                "the time step is too large for these forces and speeds (motility.v0 x run.dt = {:.2e}): reduce run.dt",
                m.v0 * r.dt
            )
        };
        anyhow::anyhow!("{phase}: the dynamics blew up: {what}. Likely cause: {cause}")
    }

    /// The sample of the final state (after its evaluation).
    fn sample(&self, k: u64) -> Sample {
        let t = &self.tissue;
        sample(&self.scene, &t.moduli, &t.cells.view(), &self.motion, k)
    }
}

/// What a host may do between the forces and the move of every step.
pub type Hook<'a> = &'a mut dyn FnMut(&mut CellsMut<'_>);

/// The sample `k` production steps in, from the measured geometry and the motion.
fn sample<M: AsRef<[f64]>>(
    scene: &Scene,
    moduli: &Moduli,
    cells: &CellsRef<'_>,
    motion: &Motion<M>,
    k: u64,
) -> Sample {
    let n = cells.x.len() as f64;
    let (q, energy) = if scene.has_mechanics() {
        let q = cells
            .perimeter
            .iter()
            .zip(cells.area)
            .map(|(p, a)| p / a.sqrt())
            .sum::<f64>()
            / n;
        (q, confluent_core::forces::energy(cells, moduli) / n)
    } else {
        // No tessellation is kept: q is undefined; the energy is zero exactly.
        (f64::NAN, 0.0)
    };
    Sample {
        t: k as f64 * scene.run.dt,
        msd: motion.msd(),
        q,
        energy,
    }
}

/// Least-squares fit of `msd = a + 4 D t` over the samples with `t >= t_min`:
/// returns `(D, standard error of D)`.
pub fn fit_diffusion(samples: &[Sample], t_min: f64) -> (f64, f64) {
    let pts: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t >= t_min)
        .map(|s| (s.t, s.msd))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 3 {
        return (f64::NAN, f64::NAN);
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    let a = my - slope * mx;
    let ssr: f64 = pts.iter().map(|p| (p.1 - a - slope * p.0).powi(2)).sum();
    let se = (ssr / (n - 2.0) / sxx).sqrt();
    (slope / 4.0, se / 4.0)
}
