//! A tissue with its own buffers: the std owner of every slice core borrows.

use confluent_core::dynamics::{Activity, MotionMut, MoveError, ShapeIndex, refresh_on};
use confluent_core::geometry::{self, ShapeRow};
use confluent_core::mesh::{
    BuildReport, BuildWorkspace, Mesh, PlanarPoint, RepairReport, hilbert_key,
};
use confluent_core::parallel::{Deferred, Serial, Split, SplitSizes};
use confluent_core::rng::Stream;
use confluent_core::step::{
    self, Integrator, MeshFilter, Stage, StepError, StepReport, StepSizes, Stepper, Workspace,
};
use confluent_core::{Cells, CellsMut, MeshError, Moduli, PeriodicBox, Precision, forces};

use crate::pages;
use crate::threads::Pool;

/// Growable scratch for mesh builds.
#[derive(Default)]
struct BuildBuffers {
    points: Vec<PlanarPoint>,
    tri: Vec<[u32; 3]>,
    adj: Vec<[u32; 3]>,
    stack: Vec<u32>,
    edges: Vec<(u64, u32)>,
}

impl BuildBuffers {
    fn reserve(&mut self, cells: usize, planar_points: usize) {
        let s = StepSizes::with_build_points(cells, planar_points).build;
        self.points.resize(s.points, PlanarPoint::default());
        self.tri.resize(s.triangles, [0; 3]);
        self.adj.resize(s.triangles, [0; 3]);
        self.stack.resize(s.stack, 0);
        self.edges.resize(s.edges, (0, 0));
    }

    fn workspace(&mut self) -> BuildWorkspace<'_> {
        BuildWorkspace::new(
            &mut self.points,
            &mut self.tri,
            &mut self.adj,
            &mut self.stack,
            &mut self.edges,
        )
    }
}

/// A mesh over its own storage.
pub type OwnedMesh = Mesh<Vec<[u32; 3]>, Vec<u32>>;

/// Cells, their periodic Delaunay mesh, and the buffers to evaluate them.
pub struct Tissue {
    /// The periodic box.
    pub bx: PeriodicBox,
    /// Per-cell columns.
    pub cells: Cells<Vec<f64>>,
    /// The triangulation.
    pub mesh: OwnedMesh,
    /// Per-triangle half Voronoi edges (see `confluent_core::geometry`).
    pub sigma: Vec<[f64; 3]>,
    /// The error bound of each triangle's σ ([`confluent_core::geometry`]).
    pub slack: Vec<f64>,
    /// Elastic moduli.
    pub moduli: Moduli,
    build: BuildBuffers,
    stack: Vec<u32>,
    /// The shape cache the geometry fills for the forces ([`Workspace::shapes`]).
    shapes: Vec<ShapeRow>,
    /// Heun's scratch, allocated by the first Heun step.
    predictor: Vec<f64>,
    /// Full rebuilds performed after the first build.
    pub rebuilds: u64,
    /// Patches of inverted triangles mended locally ([`Mesh::recover`]).
    pub recoveries: u64,
    /// The pool a step is split over, if more than one thread.
    pool: Option<Pool>,
    /// The split step's scratch ([`Split`]), allocated with the pool.
    first: Vec<u32>,
    deferred: Vec<Deferred>,
}

impl Tissue {
    /// Cells at `(x, y)` (wrapped into the box) with shape indices `p0` (preferred perimeters `p0 sqrt(A_0)`);
    /// builds the mesh.
    pub fn new(
        bx: PeriodicBox,
        x: Vec<f64>,
        y: Vec<f64>,
        p0: Vec<f64>,
        moduli: Moduli,
    ) -> Result<Self, MeshError> {
        let n = x.len();
        let sizes = StepSizes::for_cells(n);
        let mesh = Mesh::new(
            n,
            pages::filled(sizes.triangles, [0; 3]),
            pages::filled(sizes.triangles, [0; 3]),
            pages::filled(sizes.cells, 0),
        )?;
        let cells = Cells {
            x: pages::copied(&x),
            y: pages::copied(&y),
            p0: pages::copied(&p0),
            area: pages::filled(n, 0.0),
            perimeter: pages::filled(n, 0.0),
            fx: pages::filled(n, 0.0),
            fy: pages::filled(n, 0.0),
        };
        cells.len()?;
        let mut t = Self {
            bx,
            cells,
            mesh,
            sigma: pages::filled(sizes.triangles, [0.0; 3]),
            slack: pages::filled(sizes.triangles, 0.0),
            moduli,
            build: BuildBuffers::default(),
            stack: pages::filled(sizes.stack, 0),
            shapes: pages::filled(sizes.shapes, ShapeRow::default()),
            predictor: Vec::new(),
            rebuilds: 0,
            recoveries: 0,
            pool: None,
            first: Vec::new(),
            deferred: Vec::new(),
        };
        t.build.reserve(n, sizes.build.points - 3);
        t.build()?;
        Ok(t)
    }

    /// Splits every later step over `threads` threads (1: serial), with the same
    /// bits ([`Stepper::step_on`]).
    pub fn set_threads(&mut self, threads: usize) -> anyhow::Result<()> {
        if threads <= 1 {
            self.pool = None;
            (self.first, self.deferred) = (Vec::new(), Vec::new());
            return Ok(());
        }
        let sizes = SplitSizes::for_cells(self.len());
        self.first = pages::filled(sizes.first, u32::MAX);
        self.deferred = pages::filled(sizes.deferred, Deferred::default());
        self.pool = Some(Pool::new(threads)?);
        Ok(())
    }

    /// Threads a step is split over.
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, Pool::threads)
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.mesh.cells()
    }

    /// Whether there are no cells (never true: a mesh needs cells).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The mesh, the cells and the step's workspace, borrowed together.
    fn parts(&mut self) -> (&mut OwnedMesh, CellsMut<'_>, Workspace<'_>) {
        let ws = Workspace {
            sigma: &mut self.sigma,
            slack: &mut self.slack,
            stack: &mut self.stack,
            shapes: &mut self.shapes,
            predictor: &mut self.predictor,
            build: self.build.workspace(),
            split: Split::new(&mut self.first, &mut self.deferred),
        };
        (&mut self.mesh, self.cells.view_mut(), ws)
    }

    /// Runs a mesh stage `f`, growing the build workspace and running it again while
    /// the build needs more room. Core's stages fail before changing any cell, and
    /// build an unbuilt mesh first, so the retry continues exactly.
    fn with_room<R>(
        &mut self,
        mut f: impl FnMut(&mut OwnedMesh, &mut CellsMut<'_>, &mut Workspace<'_>) -> Result<R, StepError>,
    ) -> Result<R, StepError> {
        loop {
            let result = {
                let (mesh, mut cells, mut ws) = self.parts();
                f(mesh, &mut cells, &mut ws)
            };
            match result {
                Err(StepError::Mesh(MeshError::WorkspaceTooSmall { needed_points, .. })) => {
                    let n = self.len();
                    self.build.reserve(n, needed_points + needed_points / 4);
                }
                other => return other,
            }
        }
    }

    /// Builds the mesh from scratch, growing the workspace if the images need it.
    pub fn build(&mut self) -> Result<BuildReport, MeshError> {
        let bx = self.bx;
        self.with_room(|mesh, cells, ws| Ok(mesh.build(&bx, cells.x, cells.y, &mut ws.build)?))
            .map_err(mesh_error)
    }

    /// Restores the Delaunay property after a move with the exact predicates alone
    /// ([`Mesh::repair`], the reference for [`Tissue::update`]); rebuilds when a
    /// triangle inverted.
    pub fn repair(&mut self) -> Result<RepairReport, MeshError> {
        match self
            .mesh
            .repair(&self.bx, &self.cells.x, &self.cells.y, &mut self.stack)
        {
            Err(MeshError::Inverted { .. }) => {
                self.rebuilds += 1;
                self.build()?;
                Ok(RepairReport::default())
            }
            other => other,
        }
    }

    /// Repairs the mesh for the current positions and measures areas and perimeters
    /// in one filtered pass (core's [`step::update_mesh`]), mending triangles a move
    /// inverted locally, or rebuilding the mesh when that fails.
    pub fn update(&mut self) -> Result<StepReport, MeshError> {
        self.update_with(MeshFilter::Certified, Precision::F64)
    }

    /// [`Tissue::update`] with either mesh filter (the same mesh and bits) and the
    /// geometry kernels in `precision`.
    pub fn update_with(
        &mut self,
        filter: MeshFilter,
        precision: Precision,
    ) -> Result<StepReport, MeshError> {
        let bx = self.bx;
        let pool = self.pool.clone();
        let report = self
            .with_room(|mesh, cells, ws| {
                Ok(match &pool {
                    Some(p) => step::update_mesh_on(p, mesh, &bx, cells, ws, filter, precision)?,
                    None => step::update_mesh_on(&Serial, mesh, &bx, cells, ws, filter, precision)?,
                })
            })
            .map_err(mesh_error)?;
        self.rebuilds += u64::from(report.rebuilt);
        self.recoveries += u64::from(report.recovered);
        Ok(report)
    }

    /// Forces for the geometry last measured by [`Tissue::update`].
    pub fn forces(&mut self) -> Result<(), MeshError> {
        self.forces_with(Precision::F64)
    }

    /// [`Tissue::forces`] with the kernel in `precision`.
    pub fn forces_with(&mut self, precision: Precision) -> Result<(), MeshError> {
        let cells = &mut self.cells.view_mut();
        let (mesh, bx, moduli) = (&self.mesh, &self.bx, &self.moduli);
        let shapes = &mut self.shapes;
        match &self.pool {
            Some(p) => {
                let split = &mut Split::new(&mut self.first, &mut self.deferred);
                forces::forces_on(p, split, precision, mesh, bx, moduli, cells, shapes)
            }
            None => {
                let (split, serial) = (&mut Split::none(), &Serial);
                forces::forces_on(serial, split, precision, mesh, bx, moduli, cells, shapes)
            }
        }
    }

    /// The shape indices of `shape` for the current positions (the first stage of
    /// a step).
    pub fn refresh<S: ShapeIndex>(&mut self, shape: &S) {
        let c = &mut self.cells;
        match &self.pool {
            Some(p) => refresh_on(p, shape, &c.x, &c.y, &mut c.p0),
            None => shape.refresh(&c.x, &c.y, &mut c.p0),
        }
    }

    /// The move of `stepper`'s step ([`Stepper::advance`]) by the forces the cells hold.
    pub fn advance<S: ShapeIndex, A: Activity>(
        &mut self,
        stepper: &Stepper<S, A>,
        motion: &mut MotionMut<'_>,
        rng: &mut Stream,
    ) -> Result<f64, MoveError> {
        let cells = &mut self.cells.view_mut();
        match &self.pool {
            Some(p) => stepper.advance_on(p, cells, motion, rng),
            None => stepper.advance(cells, motion, rng),
        }
    }

    /// The first half of `stepper`'s step ([`Stepper::evaluate`]): shape indices,
    /// mesh, geometry and forces; moves nothing.
    pub fn evaluate_with<S: ShapeIndex, A: Activity>(
        &mut self,
        stepper: &Stepper<S, A>,
    ) -> Result<StepReport, MeshError> {
        let pool = self.pool.clone();
        let report = self
            .with_room(|mesh, cells, ws| {
                Ok(match &pool {
                    Some(p) => stepper.evaluate_on(p, mesh, cells, ws)?,
                    None => stepper.evaluate(mesh, cells, ws)?,
                })
            })
            .map_err(mesh_error)?;
        self.rebuilds += u64::from(report.rebuilt);
        self.recoveries += u64::from(report.recovered);
        Ok(report)
    }

    /// One whole step of `stepper` ([`Stepper::step`]); `hook` runs between the
    /// forces and the move (for Heun, at both evaluations). After a failed build
    /// the workspace grows and the step runs again, so `hook` may see
    /// [`Stage::Start`] twice for one step.
    pub fn step<S: ShapeIndex, A: Activity>(
        &mut self,
        stepper: &Stepper<S, A>,
        motion: &mut MotionMut<'_>,
        rng: &mut Stream,
        mut hook: impl FnMut(&mut CellsMut<'_>, &MotionMut<'_>, &OwnedMesh, Stage),
    ) -> Result<StepReport, StepError> {
        let n = self.len();
        if stepper.dynamics().integrator == Integrator::Heun && self.predictor.len() != 5 * n {
            self.predictor = pages::filled(StepSizes::for_cells(n).predictor, 0.0);
        }
        let pool = self.pool.clone();
        let report = self.with_room(|mesh, cells, ws| match &pool {
            Some(p) => stepper.step_on(p, mesh, cells, motion, ws, rng, &mut hook),
            None => stepper.step(mesh, cells, motion, ws, rng, &mut hook),
        })?;
        self.rebuilds += u64::from(report.rebuilt);
        self.recoveries += u64::from(report.recovered);
        Ok(report)
    }

    /// Repairs the mesh, measures areas and perimeters and computes forces (SIMD
    /// kernels); returns the total energy.
    pub fn evaluate(&mut self) -> Result<f64, MeshError> {
        self.update()?;
        self.forces()?;
        Ok(forces::energy(&self.cells.view(), &self.moduli))
    }

    /// Measures and computes forces with the scalar reference kernels, on the mesh as
    /// it is (no repair); returns the total energy.
    pub fn evaluate_reference(&mut self) -> Result<f64, MeshError> {
        let cells = &mut self.cells.view_mut();
        let (sigma, slack) = (&mut self.sigma, &mut self.slack);
        // The records no longer match the shape cache's: its stamp cleared.
        if let Some(stamp) = self.shapes.first_mut() {
            *stamp = ShapeRow::default();
        }
        geometry::reference::measure(&self.mesh, &self.bx, cells, sigma, slack)?;
        forces::reference::forces(&self.mesh, &self.bx, &self.moduli, cells)?;
        Ok(forces::energy(&self.cells.view(), &self.moduli))
    }

    /// Measures areas, perimeters and the records (SIMD kernel) on the mesh as it
    /// is (no repair).
    pub fn measure(&mut self) -> Result<(), MeshError> {
        let cells = &mut self.cells.view_mut();
        let (sigma, slack, shapes) = (&mut self.sigma, &mut self.slack, &mut self.shapes);
        let (split, f64) = (&mut Split::none(), Precision::F64);
        let (mesh, bx) = (&self.mesh, &self.bx);
        geometry::measure_on(&Serial, split, f64, mesh, bx, cells, sigma, slack, shapes)
    }

    /// Total energy at the current positions with the current mesh (measures only).
    pub fn energy(&mut self) -> Result<f64, MeshError> {
        self.measure()?;
        Ok(forces::energy(&self.cells.view(), &self.moduli))
    }

    /// Renumbers the cells in `order` (`order[i]`: the old number of the new cell
    /// `i`; [`hilbert_order`] for the locality of a fresh tissue) and builds the
    /// mesh for the new numbers, whose build stores the triangles in the order of
    /// their lowest cell. Every column of `cells` moves with its cell; the mesh is
    /// the Delaunay mesh of the same positions, so the dynamics continue, with sums
    /// taken in another order.
    pub fn reorder(&mut self, order: &[u32]) -> Result<(), MeshError> {
        let c = &mut self.cells;
        for col in [
            &mut c.x,
            &mut c.y,
            &mut c.p0,
            &mut c.area,
            &mut c.perimeter,
            &mut c.fx,
            &mut c.fy,
        ] {
            // In place: a host may hold views of the columns (the Python bindings).
            let moved = permuted(col, order);
            col.copy_from_slice(&moved);
        }
        self.build()?;
        Ok(())
    }

    /// Checks every mesh invariant.
    pub fn validate(&self) -> Result<(), MeshError> {
        self.mesh.validate(&self.bx, &self.cells.x, &self.cells.y)
    }
}

/// The order of the points `(x, y)` along a Hilbert curve through the box
/// ([`hilbert_key`]): `order[i]` is the index of the `i`-th point along it. Numbered
/// in this order, neighbours sit close in memory: how a fresh tissue numbers its
/// cells, and how `run.resort_every` numbers them again ([`Tissue::reorder`]). The index breaks ties, so
/// the order does not depend on the sort.
pub fn hilbert_order(bx: &PeriodicBox, x: &[f64], y: &[f64]) -> Vec<u32> {
    // Keyed once: a sort by a computed key recomputes it at every comparison, which
    // was a quarter of a random start's set-up at N = 65536 (callgrind).
    let mut keyed: Vec<(u32, u32)> = (0..x.len())
        .map(|i| (hilbert_key(bx, x[i], y[i]), i as u32))
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// `v` in `order`: element `i` of the result is `v[order[i]]`.
pub fn permuted<T: Copy>(v: &[T], order: &[u32]) -> Vec<T> {
    order.iter().map(|&i| v[i as usize]).collect()
}

/// The mesh error of a stage that never moves cells.
fn mesh_error(e: StepError) -> MeshError {
    match e {
        StepError::Mesh(e) => e,
        StepError::Move(_) => unreachable!("mesh stages do not move cells"),
    }
}
