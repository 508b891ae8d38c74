//! A tissue with its own buffers: the std owner of every slice core borrows.

use confluent_core::geometry;
use confluent_core::mesh::{
    BuildReport, BuildWorkspace, Mesh, MeshLayout, PlanarPoint, RepairReport,
};
use confluent_core::{Cells, MeshError, Moduli, PeriodicBox, forces, update};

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
        let s = BuildWorkspace::sizes(cells, planar_points);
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

/// Cells, their periodic Delaunay mesh, and the buffers to evaluate them.
pub struct Tissue {
    /// The periodic box.
    pub bx: PeriodicBox,
    /// Per-cell columns.
    pub cells: Cells<Vec<f64>>,
    /// The triangulation.
    pub mesh: Mesh<Vec<[u32; 3]>, Vec<u32>>,
    /// Per-triangle half Voronoi edges (see `confluent_core::geometry`).
    pub sigma: Vec<[f64; 4]>,
    /// Elastic moduli.
    pub moduli: Moduli,
    build: BuildBuffers,
    stack: Vec<u32>,
    /// Full rebuilds performed after the first build.
    pub rebuilds: u64,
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
        let layout = MeshLayout::for_cells(n);
        let mesh = Mesh::new(
            n,
            vec![[0; 3]; layout.triangles],
            vec![[0; 3]; layout.triangles],
            vec![0; layout.cells],
        )?;
        let cells = Cells {
            x,
            y,
            p0,
            area: vec![0.0; n],
            perimeter: vec![0.0; n],
            fx: vec![0.0; n],
            fy: vec![0.0; n],
        };
        cells.len()?;
        let mut t = Self {
            bx,
            cells,
            mesh,
            sigma: vec![[0.0; 4]; layout.triangles],
            moduli,
            build: BuildBuffers::default(),
            stack: vec![0; 3 * n],
            rebuilds: 0,
        };
        let band = n + 16 * (n as f64).sqrt() as usize + 64;
        t.build.reserve(n, band);
        t.build()?;
        Ok(t)
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.mesh.cells()
    }

    /// Whether there are no cells (never true: a mesh needs cells).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Builds the mesh from scratch, growing the workspace if the images need it.
    pub fn build(&mut self) -> Result<BuildReport, MeshError> {
        loop {
            let n = self.len();
            let result = self.mesh.build(
                &self.bx,
                &self.cells.x,
                &self.cells.y,
                &mut self.build.workspace(),
            );
            match result {
                Err(MeshError::WorkspaceTooSmall { needed_points, .. }) => {
                    self.build.reserve(n, needed_points + needed_points / 4);
                }
                other => return other,
            }
        }
    }

    /// Restores the Delaunay property after a move; rebuilds when a triangle inverted.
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
    /// in one filtered pass ([`confluent_core::update`]); rebuilds the mesh when a
    /// triangle inverted.
    pub fn update(&mut self) -> Result<RepairReport, MeshError> {
        let run = |t: &mut Self| {
            update::update(&mut t.mesh, &t.bx, &mut t.cells, &mut t.sigma, &mut t.stack)
        };
        match run(self) {
            Err(MeshError::Inverted { .. }) => {
                self.rebuilds += 1;
                self.build()?;
                run(self)
            }
            other => other,
        }
    }

    /// Forces for the geometry last measured by [`Tissue::update`].
    pub fn forces(&mut self) -> Result<(), MeshError> {
        forces::forces(
            &self.mesh,
            &self.bx,
            &self.moduli,
            &mut self.cells,
            &self.sigma,
        )
    }

    /// Repairs the mesh, measures areas and perimeters and computes forces (SIMD
    /// kernels); returns the total energy.
    pub fn evaluate(&mut self) -> Result<f64, MeshError> {
        self.update()?;
        self.forces()?;
        Ok(forces::energy(&self.cells, &self.moduli))
    }

    /// Measures and computes forces with the scalar reference kernels, on the mesh as
    /// it is (no repair); returns the total energy.
    pub fn evaluate_reference(&mut self) -> Result<f64, MeshError> {
        geometry::reference::measure(&self.mesh, &self.bx, &mut self.cells, &mut self.sigma)?;
        forces::reference::forces(
            &self.mesh,
            &self.bx,
            &self.moduli,
            &mut self.cells,
            &self.sigma,
        )?;
        Ok(forces::energy(&self.cells, &self.moduli))
    }

    /// Total energy at the current positions with the current mesh (measures only).
    pub fn energy(&mut self) -> Result<f64, MeshError> {
        geometry::measure(&self.mesh, &self.bx, &mut self.cells, &mut self.sigma)?;
        Ok(forces::energy(&self.cells, &self.moduli))
    }

    /// Checks every mesh invariant.
    pub fn validate(&self) -> Result<(), MeshError> {
        self.mesh.validate(&self.bx, &self.cells.x, &self.cells.y)
    }
}
