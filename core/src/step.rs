//! One time step of a tissue, the way a host simulator calls it: once per step,
//! over buffers it allocated once from [`StepSizes`].
//!
//! A step is: the scene's shape-index source refreshes `p0` → the filtered mesh
//! update (rebuilding the mesh when a move inverted a triangle) measures areas and
//! perimeters → the SPV forces → the host's hook (add its own forces, change `p0`)
//! → the integrator moves the cells. [`Stepper`] is generic over the scene's
//! effects ([`ShapeIndex`], [`Activity`]), so a step is compiled for exactly the
//! effects a scene has: a fixed shape index costs nothing, a scene without noise
//! draws no random numbers.
//!
//! A step that fails before the move ([`StepError::Mesh`]) has not moved any cell,
//! and the next call starts by building the mesh if it is unbuilt: a host that
//! grows its build workspace after [`MeshError::WorkspaceTooSmall`] and steps again
//! continues exactly as if the workspace had been large enough.

use crate::cells::{CellsMut, CellsRef};
use crate::dynamics::{
    Activity, MotionMut, MoveError, Predictor, ShapeIndex, heun_correct_on, heun_predict_on,
    heun_restore, integrate, integrate_capped, integrate_on, refresh_on,
};
use crate::error::MeshError;
use crate::forces::{self, Moduli};
use crate::geometry::{self, Precision};
use crate::mesh::{Buffer, BuildSizes, BuildWorkspace, Mesh, MeshLayout};
use crate::parallel::{Parallel, Serial, Split};
use crate::periodic::PeriodicBox;
use crate::rng::Stream;
use crate::update::update_on;
use core::fmt;

/// Buffer lengths for a step of `cells` cells: the mesh, the step's scratch and the
/// build workspace. `const`, so a `no_std` host can size static arrays by it.
///
/// ```
/// use confluent_core::step::StepSizes;
/// const SIZES: StepSizes = StepSizes::for_cells(1024);
/// let sigma = [[0.0f64; 3]; SIZES.triangles];
/// assert_eq!(sigma.len(), 2048);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepSizes {
    /// Per-cell columns and the mesh's per-cell buffer.
    pub cells: usize,
    /// The mesh's triangle and adjacency buffers, `sigma` and `slack`.
    pub triangles: usize,
    /// The flip stack.
    pub stack: usize,
    /// The shape cache ([`Workspace::shapes`]): [`geometry::shape_rows`] up to
    /// [`SHAPE_CACHE_CELLS`] cells, none above.
    pub shapes: usize,
    /// Heun's scratch ([`Workspace::predictor`]): five columns of the cells' length.
    /// An Euler step takes an empty one.
    pub predictor: usize,
    /// The build workspace ([`BuildWorkspace::sizes`]).
    pub build: BuildSizes,
}

impl StepSizes {
    /// Sizes with a build workspace for a tissue: its cells plus a band of periodic
    /// images up to five cell spacings wide (`24 sqrt(N) + 128` images). A
    /// configuration with a wider gap needs more; its build then reports
    /// [`MeshError::WorkspaceTooSmall`] with the number, and the step can be retried
    /// after growing ([`StepSizes::with_build_points`]).
    pub const fn for_cells(cells: usize) -> Self {
        Self::with_build_points(cells, cells + 24 * cells.isqrt() + 128)
    }

    /// Sizes whose build workspace holds a full 3 x 3 replication of the cells: every
    /// configuration the build accepts fits, so a host that cannot grow buffers never
    /// sees [`MeshError::WorkspaceTooSmall`]. Nine times the memory of
    /// [`StepSizes::for_cells`] for the build.
    pub const fn worst_case(cells: usize) -> Self {
        Self::with_build_points(cells, 9 * cells)
    }

    /// Sizes with room for `planar_points` points (cells and images) in the build.
    pub const fn with_build_points(cells: usize, planar_points: usize) -> Self {
        let layout = MeshLayout::for_cells(cells);
        Self {
            cells: layout.cells,
            triangles: layout.triangles,
            stack: 3 * cells,
            shapes: if cells <= SHAPE_CACHE_CELLS {
                geometry::shape_rows(layout.triangles)
            } else {
                0
            },
            predictor: 5 * cells,
            build: BuildWorkspace::sizes(cells, planar_points),
        }
    }
}

/// The most cells [`StepSizes`] gives a shape cache for: above, its rows (88
/// bytes per triangle, and 32 per cell for the cells' `α`, `β` and positions)
/// no longer stay in the caches between the geometry and the forces, and
/// writing and reading them cost more than they save (docs/benchmarks.md).
pub const SHAPE_CACHE_CELLS: usize = 1 << 16;

/// The scratch a step works in, lent by the host for the duration of the step.
pub struct Workspace<'a> {
    /// Per-triangle Voronoi records ([`crate::geometry`]), `StepSizes::triangles` long:
    /// each triangle's `σ` by edge, so that flattened they are indexed by half-edge.
    /// After a step they describe the geometry the forces were computed from.
    pub sigma: &'a mut [[f64; 3]],
    /// The bound on the error of each triangle's `σ` ([`crate::geometry`]),
    /// `StepSizes::triangles` long; after a step, that of the geometry the forces
    /// were computed from.
    pub slack: &'a mut [f64],
    /// The flip stack, `StepSizes::stack` long (any length works; a short one costs
    /// extra passes, and the scan of every record when its back half cannot hold
    /// the triangles the geometry kernel lists for the update, about a third; in
    /// a split step, of a part's records when its share cannot hold its list).
    pub stack: &'a mut [u32],
    /// The shape cache ([`crate::geometry`]), `StepSizes::shapes` long: the
    /// geometry keeps each triangle's shape there for the forces, which then do
    /// not measure it again; after it, two scratch columns of pairs (the cells'
    /// sums, positions, `α` and `β`). Any length works (the same bits): without
    /// room for the pairs the kernels use the cells' columns, and too short for
    /// the shapes too, or `&mut []`, the forces measure every shape afresh.
    pub shapes: &'a mut [geometry::ShapeRow],
    /// Heun's scratch, `StepSizes::predictor` long ([`Integrator::Heun`]); an Euler
    /// step ignores it (pass `&mut []`).
    pub predictor: &'a mut [f64],
    /// Scratch for rebuilding the mesh.
    pub build: BuildWorkspace<'a>,
    /// Scratch for a step split over threads ([`Stepper::step_on`],
    /// [`crate::parallel::SplitSizes`]); [`Split::none`] for one thread.
    pub split: Split<'a>,
}

/// The time-stepping parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dynamics {
    /// Time step `dt`.
    pub dt: f64,
    /// Mobility `μ`.
    pub mobility: f64,
    /// Longest move allowed in one step, or infinity. Finite, moves are shortened
    /// to it ([`integrate_capped`]: a relaxation from random positions); infinite,
    /// a move of more than two cell spacings is an error ([`integrate`]). A capped
    /// step is Euler's whatever the integrator: it relaxes, it does not integrate.
    pub max_move: f64,
    /// How a step integrates the equations of motion.
    pub integrator: Integrator,
}

/// The integration scheme of a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Integrator {
    /// Euler-Maruyama ([`integrate`]): one force evaluation per step, error first
    /// order in `dt`.
    #[default]
    Euler,
    /// Stochastic Heun ([`heun_predict_on`], then the forces at the predicted
    /// positions, then [`heun_correct_on`]): the velocity is the mean of the two
    /// ends of the step, second order in `dt` for the deterministic part, at two mesh
    /// updates and force evaluations per step. The noise is Euler's, draw for draw.
    Heun,
}

/// How the mesh update decides which edges to test.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MeshFilter {
    /// The certified filter ([`crate::update::update`]): exact predicates only where the measured
    /// geometry cannot decide.
    #[default]
    Certified,
    /// Exact predicates on every triangle and edge ([`Mesh::repair`]), then the
    /// geometry: the reference the filter is tested against, with the same mesh
    /// and the same bits, several times slower.
    Exact,
}

/// Which force evaluation of a step a hook sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The positions the step starts from (every integrator): the state a host
    /// samples.
    Start,
    /// Heun's predicted positions, where the step evaluates the forces a second
    /// time. A host adding forces adds them here too; a host sampling skips it.
    /// The motion the hook sees is still the start's (`theta` is `θ`, not the
    /// `θ'` the corrector uses).
    Predicted,
}

/// What one step did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Edges flipped by the mesh update.
    pub flips: u32,
    /// Edges and triangles the filter sent to the exact predicates.
    pub exact_tests: u32,
    /// Patches of triangles a move inverted that were triangulated afresh
    /// ([`Mesh::recover`]), each a few cells wide; their flips count in `flips`.
    /// 0 when the step rebuilt instead (the patches were then discarded).
    pub recovered: u32,
    /// Whether the mesh was built from scratch: it was unbuilt, or a move inverted
    /// triangles that local recovery could not mend. The build absorbs the step's
    /// topology changes, so `flips` is then 0.
    pub rebuilt: bool,
    /// The longest move of any cell (0 if the step did not move).
    pub longest_move: f64,
    /// Split passes that ran serially instead ([`crate::parallel::Split::fallbacks`]):
    /// 0 for one thread.
    pub serial_fallbacks: u32,
}

/// Why a step failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepError {
    /// The mesh could not be updated or built, or a buffer has the wrong length. No
    /// cell has moved.
    Mesh(MeshError),
    /// The integrator refused the move (the cells have moved; see [`MoveError`]).
    Move(MoveError),
}

impl From<MeshError> for StepError {
    fn from(e: MeshError) -> Self {
        StepError::Mesh(e)
    }
}

impl From<MoveError> for StepError {
    fn from(e: MoveError) -> Self {
        StepError::Move(e)
    }
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepError::Mesh(e) => e.fmt(f),
            StepError::Move(e) => e.fmt(f),
        }
    }
}

impl core::error::Error for StepError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            StepError::Mesh(e) => Some(e),
            StepError::Move(e) => Some(e),
        }
    }
}

/// The step of one scene: the box, the moduli, the time stepping and the scene's
/// effects. It holds no per-cell state; the host lends that to every call.
///
/// ```
/// use confluent_core::dynamics::{Active, Fixed, Motion};
/// use confluent_core::mesh::{Mesh, PlanarPoint};
/// use confluent_core::rng::{Purpose, Stream};
/// use confluent_core::parallel::Split;
/// use confluent_core::step::{Dynamics, Integrator, StepSizes, Stepper, Workspace};
/// use confluent_core::mesh::BuildWorkspace;
/// use confluent_core::geometry::ShapeRow;
/// use confluent_core::{Cells, Moduli, PeriodicBox};
///
/// let n = 64;
/// let bx = PeriodicBox::new(8.0, 8.0).unwrap();
/// let s = StepSizes::for_cells(n);
/// // Cells on a slightly perturbed square lattice.
/// let mut cells = Cells {
///     x: (0..n).map(|i| (i % 8) as f64 + 0.5 + 0.01 * (i % 3) as f64).collect::<Vec<_>>(),
///     y: (0..n).map(|i| (i / 8) as f64 + 0.5 + 0.01 * (i % 5) as f64).collect(),
///     p0: vec![3.8; n],
///     area: vec![0.0; n],
///     perimeter: vec![0.0; n],
///     fx: vec![0.0; n],
///     fy: vec![0.0; n],
/// };
/// let mut motion = Motion { theta: vec![0.0; n], dx: vec![0.0; n], dy: vec![0.0; n] };
/// let mut mesh =
///     Mesh::new(n, vec![[0; 3]; s.triangles], vec![[0; 3]; s.triangles], vec![0; s.cells])
///         .unwrap();
/// let (mut sigma, mut slack) = (vec![[0.0; 3]; s.triangles], vec![0.0; s.triangles]);
/// let mut stack = vec![0; s.stack];
/// let mut shapes = vec![ShapeRow::default(); s.shapes];
/// let mut points = vec![PlanarPoint::default(); s.build.points];
/// let (mut tri, mut adj) = (vec![[0; 3]; s.build.triangles], vec![[0; 3]; s.build.triangles]);
/// let (mut bstack, mut edges) = (vec![0; s.build.stack], vec![(0, 0); s.build.edges]);
/// let mut ws = Workspace {
///     sigma: &mut sigma,
///     slack: &mut slack,
///     stack: &mut stack,
///     shapes: &mut shapes,
///     predictor: &mut [],
///     build: BuildWorkspace::new(&mut points, &mut tri, &mut adj, &mut bstack, &mut edges),
///     split: Split::none(),
/// };
/// let dynamics =
///     Dynamics { dt: 0.01, mobility: 1.0, max_move: f64::INFINITY, integrator: Integrator::Euler };
/// let activity = Active { v0: 0.1, rotational_diffusion: 1.0 };
/// let stepper = Stepper::new(bx, Moduli::default(), dynamics, Fixed, activity);
/// let mut noise = Stream::new(1, 0, Purpose::Noise);
/// for _ in 0..10 {
///     let (mut c, mut m) = (cells.view_mut(), motion.view_mut());
///     // The host's own force on cell 0, added to the SPV forces before the move.
///     stepper
///         .step(&mut mesh, &mut c, &mut m, &mut ws, &mut noise, |c, _, _, _| c.fx[0] += 5.0)
///         .unwrap();
/// }
/// // Pushed by 5 for 10 steps of 0.01, against the other cells.
/// assert!(motion.dx[0] > 0.2, "{}", motion.dx[0]);
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Stepper<S, A> {
    bx: PeriodicBox,
    moduli: Moduli,
    dynamics: Dynamics,
    shape: S,
    activity: A,
    mechanics: bool,
    filter: MeshFilter,
    precision: Precision,
}

impl<S: ShapeIndex, A: Activity> Stepper<S, A> {
    /// The step of a scene. With both moduli zero the cells feel no forces, and the
    /// step neither updates the mesh nor computes forces (an active gas).
    pub fn new(bx: PeriodicBox, moduli: Moduli, dynamics: Dynamics, shape: S, activity: A) -> Self {
        Self {
            bx,
            moduli,
            dynamics,
            shape,
            activity,
            mechanics: moduli.area != 0.0 || moduli.perimeter != 0.0,
            filter: MeshFilter::Certified,
            precision: Precision::F64,
        }
    }

    /// The same step with another mesh filter.
    pub fn with_mesh_filter(self, filter: MeshFilter) -> Self {
        Self { filter, ..self }
    }

    /// The same step with the geometry and force kernels in another precision.
    pub fn with_precision(self, precision: Precision) -> Self {
        Self { precision, ..self }
    }

    /// The same step with another longest move (see [`Dynamics::max_move`]).
    pub fn with_max_move(&self, max_move: f64) -> Self
    where
        S: Clone,
        A: Clone,
    {
        Self {
            dynamics: Dynamics {
                max_move,
                ..self.dynamics
            },
            ..self.clone()
        }
    }

    /// The box.
    pub fn periodic_box(&self) -> &PeriodicBox {
        &self.bx
    }

    /// The moduli.
    pub fn moduli(&self) -> &Moduli {
        &self.moduli
    }

    /// The time stepping.
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// The mesh filter.
    pub fn mesh_filter(&self) -> MeshFilter {
        self.filter
    }

    /// The kernels' precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The energy of the geometry last measured (by [`Stepper::evaluate`] or a step).
    pub fn energy(&self, cells: &CellsRef<'_>) -> f64 {
        forces::energy(cells, &self.moduli)
    }

    /// The first half of a step: refreshes `p0`, updates the mesh and measures the
    /// geometry (rebuilding the mesh if a move inverted a triangle or it is unbuilt),
    /// and computes the forces. Moves nothing. Without mechanics, refreshes `p0`
    /// and sets the forces to zero.
    pub fn evaluate<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &self,
        mesh: &mut Mesh<T, C>,
        cells: &mut CellsMut<'_>,
        ws: &mut Workspace<'_>,
    ) -> Result<StepReport, MeshError> {
        self.evaluate_on(&Serial, mesh, cells, ws)
    }

    /// [`Stepper::evaluate`] with its per-triangle kernels split over `par`: the
    /// same bits for any number of parts ([`crate::parallel`]).
    pub fn evaluate_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &self,
        par: &P,
        mesh: &mut Mesh<T, C>,
        cells: &mut CellsMut<'_>,
        ws: &mut Workspace<'_>,
    ) -> Result<StepReport, MeshError> {
        refresh_on(par, &self.shape, cells.x, cells.y, cells.p0);
        if !self.mechanics {
            // No forces; cleared so that a host's hook never adds to last step's.
            cells.fx.fill(0.0);
            cells.fy.fill(0.0);
            return Ok(StepReport::default());
        }
        let bx = &self.bx;
        let precision = self.precision;
        let mut report = update_mesh_on(par, mesh, bx, cells, ws, self.filter, precision)?;
        let (split, moduli) = (&mut ws.split, &self.moduli);
        let before = split.fallbacks();
        let shapes = &mut *ws.shapes;
        forces::forces_on(par, split, precision, mesh, bx, moduli, cells, shapes)?;
        report.serial_fallbacks += ws.split.fallbacks() - before;
        Ok(report)
    }

    /// The second half of a step: moves the cells by the forces they hold and their
    /// self-propulsion, then rotates their polarities. Returns the longest move.
    /// Always an Euler move (capped when [`Dynamics::max_move`] is finite): a Heun
    /// step needs its second evaluation, so only [`Stepper::step`] takes one.
    pub fn advance(
        &self,
        cells: &mut CellsMut<'_>,
        motion: &mut MotionMut<'_>,
        rng: &mut Stream,
    ) -> Result<f64, MoveError> {
        self.advance_on(&Serial, cells, motion, rng)
    }

    /// [`Stepper::advance`] with the move and the noise split over `par`: the
    /// same bits for any number of parts.
    pub fn advance_on<P: Parallel>(
        &self,
        par: &P,
        cells: &mut CellsMut<'_>,
        motion: &mut MotionMut<'_>,
        rng: &mut Stream,
    ) -> Result<f64, MoveError> {
        let Dynamics {
            dt,
            mobility,
            max_move,
            ..
        } = self.dynamics;
        let (bx, act) = (&self.bx, &self.activity);
        if P::SERIAL {
            // The serial kernels, kept out of line apart: they count fewer
            // instructions than the split one with one part.
            if max_move.is_finite() {
                integrate_capped(bx, cells, motion, act, dt, mobility, max_move, rng)
            } else {
                integrate(bx, cells, motion, act, dt, mobility, rng)
            }
        } else {
            integrate_on(par, bx, cells, motion, act, dt, mobility, max_move, rng)
        }
    }

    /// One whole step: [`Stepper::evaluate`], then `hook` (which may add forces to
    /// `fx`, `fy` or change `p0`; it sees the measured geometry, the motion and the
    /// mesh the geometry was measured on), then [`Stepper::advance`]. With
    /// [`Integrator::Heun`] (and no cap on moves) the forces are evaluated again at
    /// the predicted positions, and `hook` runs there too, with [`Stage::Predicted`].
    ///
    /// A step that fails with [`StepError::Mesh`] has moved no cell and drawn no
    /// noise: after growing a workspace the host calls it again. For Euler the
    /// retry is the step a large enough workspace would have taken, bit for bit.
    /// For Heun, when the second evaluation's rebuild is what failed, the mesh is
    /// left unbuilt and the retry rebuilds it at the start positions: the same
    /// Delaunay mesh in other storage slots, so later sums can differ in the last
    /// bits from a run whose workspace was large enough (a run is still
    /// reproducible: the same scene and seed fail and retry the same way).
    ///
    /// After a Heun step, `area`, `perimeter`, the forces and [`Stepper::energy`]
    /// describe the predicted positions, not the final ones; the next step (or
    /// [`Stepper::evaluate`]) measures the final ones.
    pub fn step<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &self,
        mesh: &mut Mesh<T, C>,
        cells: &mut CellsMut<'_>,
        motion: &mut MotionMut<'_>,
        ws: &mut Workspace<'_>,
        rng: &mut Stream,
        hook: impl FnMut(&mut CellsMut<'_>, &MotionMut<'_>, &Mesh<T, C>, Stage),
    ) -> Result<StepReport, StepError> {
        self.step_on(&Serial, mesh, cells, motion, ws, rng, hook)
    }

    /// [`Stepper::step`] split over the host's threads: the geometry and force
    /// kernels over ranges of triangles, the move over ranges of cells, each
    /// cell's sums in the serial order, so the result is the same bit for bit for
    /// any `par` ([`crate::parallel`]). The certification of the uncertain
    /// edges, the flips and the refresh around them stay serial. `ws.split` must
    /// be sized by [`crate::parallel::SplitSizes`] when `par` has more than one
    /// part.
    #[allow(clippy::too_many_arguments)]
    pub fn step_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &self,
        par: &P,
        mesh: &mut Mesh<T, C>,
        cells: &mut CellsMut<'_>,
        motion: &mut MotionMut<'_>,
        ws: &mut Workspace<'_>,
        rng: &mut Stream,
        mut hook: impl FnMut(&mut CellsMut<'_>, &MotionMut<'_>, &Mesh<T, C>, Stage),
    ) -> Result<StepReport, StepError> {
        let mut report = self.evaluate_on(par, mesh, cells, ws)?;
        hook(cells, motion, mesh, Stage::Start);
        let heun =
            self.dynamics.integrator == Integrator::Heun && !self.dynamics.max_move.is_finite();
        if !heun {
            report.longest_move = self.advance_on(par, cells, motion, rng)?;
            return Ok(report);
        }
        // The scratch is taken out of the workspace for the step, so that the mesh
        // stage can borrow the rest.
        let buffer = core::mem::take(&mut ws.predictor);
        let result = self.heun(par, mesh, cells, motion, ws, &mut *buffer, rng, &mut hook);
        ws.predictor = buffer;
        let predicted = result?;
        report.longest_move = predicted.longest_move;
        report.flips += predicted.flips;
        report.exact_tests += predicted.exact_tests;
        report.recovered += predicted.recovered;
        report.rebuilt |= predicted.rebuilt;
        report.serial_fallbacks += predicted.serial_fallbacks;
        Ok(report)
    }

    /// Heun's prediction, second evaluation and correction (see [`Stepper::step`]).
    #[allow(clippy::too_many_arguments)]
    fn heun<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &self,
        par: &P,
        mesh: &mut Mesh<T, C>,
        cells: &mut CellsMut<'_>,
        motion: &mut MotionMut<'_>,
        ws: &mut Workspace<'_>,
        buffer: &mut [f64],
        rng: &mut Stream,
        hook: &mut impl FnMut(&mut CellsMut<'_>, &MotionMut<'_>, &Mesh<T, C>, Stage),
    ) -> Result<StepReport, StepError> {
        let Dynamics { dt, mobility, .. } = self.dynamics;
        let n = cells.len().map_err(MoveError::from)?;
        let mut saved = Predictor::split(buffer, n).map_err(MoveError::from)?;
        let before = rng.clone();
        let (bx, act) = (&self.bx, &self.activity);
        heun_predict_on(
            par,
            bx,
            cells,
            motion.theta,
            &mut saved,
            act,
            dt,
            mobility,
            rng,
        )?;
        let mut predicted = match self.evaluate_on(par, mesh, cells, ws) {
            Ok(r) => r,
            Err(e) => {
                // Undone, so that the host can grow its workspace and call again.
                heun_restore(cells, &saved);
                self.shape.refresh(cells.x, cells.y, cells.p0);
                *rng = before;
                return Err(e.into());
            }
        };
        hook(cells, motion, mesh, Stage::Predicted);
        predicted.longest_move =
            heun_correct_on(par, bx, cells, motion, &saved, act, dt, mobility)?;
        Ok(predicted)
    }
}

/// Makes the mesh Delaunay for the cells' positions and measures `area`, `perimeter`
/// and `ws.sigma`: the filtered [`crate::update::update`]. When a move inverted triangles, the
/// patches around them are triangulated afresh ([`Mesh::recover`]) and the update
/// runs again; a fresh build is the last resort (a mesh unbuilt, a patch too large
/// or wrapping around a small box), after which the update only measures.
/// The step's mesh stage, for hosts that evaluate the geometry without a step.
pub fn update_mesh<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &mut Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    ws: &mut Workspace<'_>,
    filter: MeshFilter,
) -> Result<StepReport, MeshError> {
    update_mesh_on(&Serial, mesh, bx, cells, ws, filter, Precision::F64)
}

/// [`update_mesh`] with its measures split over `par` (the same mesh and bits),
/// in the kernels' `precision` (the same mesh).
pub fn update_mesh_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    mesh: &mut Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    ws: &mut Workspace<'_>,
    filter: MeshFilter,
    precision: Precision,
) -> Result<StepReport, MeshError> {
    let mut report = StepReport::default();
    let before = ws.split.fallbacks();
    if !mesh.is_ready() {
        mesh.build(bx, cells.x, cells.y, &mut ws.build)?;
        report.rebuilt = true;
    }
    let repair =
        |mesh: &mut Mesh<T, C>, cells: &mut CellsMut<'_>, ws: &mut Workspace<'_>| match filter {
            MeshFilter::Certified => {
                let split = &mut ws.split;
                let (sigma, slack) = (&mut *ws.sigma, &mut *ws.slack);
                let shapes = &mut *ws.shapes;
                update_on(
                    par, split, precision, mesh, bx, cells, sigma, slack, shapes, ws.stack,
                )
            }
            MeshFilter::Exact => {
                let r = mesh.repair(bx, cells.x, cells.y, ws.stack)?;
                let split = &mut ws.split;
                let (sigma, slack) = (&mut *ws.sigma, &mut *ws.slack);
                let shapes = &mut *ws.shapes;
                geometry::measure_on(par, split, precision, mesh, bx, cells, sigma, slack, shapes)?;
                Ok(r)
            }
        };
    let mut repaired = repair(mesh, cells, ws);
    if matches!(repaired, Err(MeshError::Inverted { .. })) && mesh.is_ready() {
        // The certified update measured every triangle before it found the inverted
        // one: a triangle with a finite slack is certainly positively oriented. The
        // exact repair checks before it measures, so there every triangle is suspect.
        let slack = &*ws.slack;
        let suspect = |t: usize| filter == MeshFilter::Exact || !slack[t].is_finite();
        if let Ok(patches) = mesh.recover(bx, cells.x, cells.y, suspect) {
            // Any failure of the mended mesh goes to the rebuild. So does one whose
            // cells' areas do not sum to the box's: a valid mesh covers it once,
            // and the degree argument of `Mesh::recover` assumes the mesh after
            // the move did; the sum costs one pass, on steps that recovered only.
            repaired = match repair(mesh, cells, ws) {
                Ok(r) if covers_box_once(bx, cells.area) => {
                    report.recovered = patches;
                    Ok(r)
                }
                _ => Err(MeshError::Inverted { triangle: 0 }),
            };
        }
    }
    let repaired = match repaired {
        Err(MeshError::Inverted { .. }) => {
            mesh.build(bx, cells.x, cells.y, &mut ws.build)?;
            report.rebuilt = true;
            repair(mesh, cells, ws)?
        }
        other => other?,
    };
    report.flips = repaired.flips;
    report.exact_tests = repaired.exact_tests;
    report.serial_fallbacks = ws.split.fallbacks() - before;
    Ok(report)
}

/// Whether the cells' areas sum to the box's (to a millionth): a mesh that covers
/// the box twice, or not at all, sums to another multiple.
fn covers_box_once(bx: &PeriodicBox, area: &[f64]) -> bool {
    let total: f64 = area.iter().sum();
    (total - bx.area()).abs() <= 1e-6 * bx.area()
}
