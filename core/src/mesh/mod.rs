//! The periodic Delaunay triangulation of the cell centres.
//!
//! Storage is two arrays over triangles and one over cells, all provided by the
//! caller (a `Vec`, a slice or an array: anything that is `AsRef`/`AsMut` of the
//! element slice). On the torus a triangulation of `N` points has exactly `2N`
//! triangles and `3N` edges (Euler characteristic zero), so the sizes are exact.
//!
//! - `triangles[t] = [a, b, c]`: cell indices, counter-clockwise.
//! - `adjacency[t][m]`: the half-edge `3 t' + m'` across edge `m` of `t`, where edge
//!   `m` runs from vertex `m` to vertex `m + 1 (mod 3)`. The twin of a half-edge is
//!   therefore one load away, with its position inside the neighbour.
//! - `cell_triangle[i]`: one triangle incident on cell `i`, the start of walks around
//!   it.
//!
//! Geometry is minimum-image: every predicate and kernel measures its points from
//! one base point at most two Delaunay edges away (a triangle from its lowest vertex,
//! an in-circle test from the lowest of the quadrilateral's four), so with every edge
//! spanning less than [`EDGE_LIMIT`] = a quarter of the box in x and in y, each
//! displacement is under half a box and its minimum image is the right one.
//! `build`, `repair` and `validate` check the limit.

mod build;
mod check;
mod flip;
mod repair;
pub(crate) use flip::he;
pub(crate) use repair::{Flipper, check_triangles};

pub use build::{BuildReport, BuildWorkspace, PlanarPoint, hilbert_key};
pub use repair::RepairReport;

use crate::error::MeshError;
use crate::periodic::PeriodicBox;

/// Smallest number of cells accepted. Far fewer cells than this cannot satisfy the
/// edge condition anyway; the geometric check is the real criterion.
pub const MIN_CELLS: usize = 16;

/// Marks a missing neighbour (only inside the planar build).
pub(crate) const NONE: u32 = u32::MAX;

/// Storage bound for element buffers of type `T`: owned (`Vec<T>`, `[T; K]`) or
/// borrowed (`&mut [T]`).
pub trait Buffer<T>: AsRef<[T]> + AsMut<[T]> {}
impl<T, B: AsRef<[T]> + AsMut<[T]> + ?Sized> Buffer<T> for B {}

/// Exact buffer lengths for a mesh of `cells` cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MeshLayout {
    /// Length of the triangle and adjacency buffers: `2 * cells`.
    pub triangles: usize,
    /// Length of the per-cell buffer: `cells`.
    pub cells: usize,
}

impl MeshLayout {
    /// Layout for `cells` cells.
    pub const fn for_cells(cells: usize) -> Self {
        Self {
            triangles: 2 * cells,
            cells,
        }
    }
}

/// Periodic Delaunay triangulation over caller-provided storage.
///
/// ```
/// use confluent_core::mesh::{BuildWorkspace, Mesh, MeshLayout, PlanarPoint};
/// use confluent_core::PeriodicBox;
///
/// // A 6 x 6 triangular lattice, perturbed a little.
/// let (nx, ny) = (6usize, 6usize);
/// let n = nx * ny;
/// let lx = nx as f64;
/// let ly = ny as f64 * 3f64.sqrt() / 2.0;
/// let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
/// for j in 0..ny {
///     for i in 0..nx {
///         let k = j * nx + i;
///         x[k] = i as f64 + 0.5 * (j % 2) as f64 + 0.01 * ((k * 7 % 5) as f64);
///         y[k] = j as f64 * 3f64.sqrt() / 2.0 + 0.01 * ((k * 3 % 4) as f64);
///     }
/// }
/// let bx = PeriodicBox::new(lx, ly).unwrap();
/// let layout = MeshLayout::for_cells(n);
/// let mut mesh = Mesh::new(
///     n,
///     vec![[0u32; 3]; layout.triangles],
///     vec![[0u32; 3]; layout.triangles],
///     vec![0u32; layout.cells],
/// )
/// .unwrap();
/// let sizes = BuildWorkspace::sizes(n, 9 * n);
/// let (mut pts, mut tri, mut adj, mut stack, mut edges) = (
///     vec![PlanarPoint::default(); sizes.points],
///     vec![[0u32; 3]; sizes.triangles],
///     vec![[0u32; 3]; sizes.triangles],
///     vec![0u32; sizes.stack],
///     vec![(0u64, 0u32); sizes.edges],
/// );
/// let mut ws = BuildWorkspace::new(&mut pts, &mut tri, &mut adj, &mut stack, &mut edges);
/// mesh.build(&bx, &x, &y, &mut ws).unwrap();
/// mesh.validate(&bx, &x, &y).unwrap();
/// assert_eq!(mesh.triangles().len(), 2 * n);
/// ```
pub struct Mesh<T, C> {
    tri: T,
    adj: T,
    cell_tri: C,
    cells: usize,
    ready: bool,
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// Wraps storage for `cells` cells; lengths must match [`MeshLayout::for_cells`].
    /// The mesh is empty until [`Mesh::build`] succeeds.
    pub fn new(
        cells: usize,
        triangles: T,
        adjacency: T,
        cell_triangle: C,
    ) -> Result<Self, MeshError> {
        if cells < MIN_CELLS {
            return Err(MeshError::TooFewCells { cells });
        }
        if cells > (u32::MAX / 8) as usize {
            return Err(MeshError::BufferLength {
                buffer: "cells",
                expected: (u32::MAX / 8) as usize,
                found: cells,
            });
        }
        let layout = MeshLayout::for_cells(cells);
        check_len("triangles", layout.triangles, triangles.as_ref().len())?;
        check_len("adjacency", layout.triangles, adjacency.as_ref().len())?;
        check_len("cell_triangle", layout.cells, cell_triangle.as_ref().len())?;
        Ok(Self {
            tri: triangles,
            adj: adjacency,
            cell_tri: cell_triangle,
            cells,
            ready: false,
        })
    }

    /// Number of cells (vertices).
    #[inline]
    pub fn cells(&self) -> usize {
        self.cells
    }

    /// Whether a triangulation has been built.
    #[inline]
    pub fn is_ready(&self) -> bool {
        self.ready
    }

    /// Triangles as counter-clockwise cell triples.
    #[inline]
    pub fn triangles(&self) -> &[[u32; 3]] {
        self.tri.as_ref()
    }

    /// Half-edge adjacency: `adjacency()[t][m] = 3 t' + m'`.
    #[inline]
    pub fn adjacency(&self) -> &[[u32; 3]] {
        self.adj.as_ref()
    }

    /// One triangle incident on each cell.
    #[inline]
    pub fn cell_triangles(&self) -> &[u32] {
        self.cell_tri.as_ref()
    }

    /// The Delaunay (Voronoi) neighbours of `cell` in counter-clockwise order.
    /// Empty if the mesh is not built or `cell` is out of range.
    pub fn neighbors(&self, cell: u32) -> Neighbors<'_> {
        let ok = self.ready && (cell as usize) < self.cells;
        let start = if ok {
            self.cell_tri.as_ref()[cell as usize]
        } else {
            NONE
        };
        Neighbors {
            tri: self.tri.as_ref(),
            adj: self.adj.as_ref(),
            cell,
            start,
            current: start,
            steps: 0,
        }
    }

    /// Every Delaunay edge once, as `(a, b)` cell pairs.
    pub fn edges(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        let tri = self.tri.as_ref();
        let adj = self.adj.as_ref();
        let n = if self.ready { tri.len() } else { 0 };
        (0..n).flat_map(move |t| {
            (0..3).filter_map(move |m| {
                let h = 3 * t as u32 + m as u32;
                (h < adj[t][m]).then(|| (tri[t][m], tri[t][(m + 1) % 3]))
            })
        })
    }

    /// The storage, to fill from a saved triangulation before [`Mesh::restore`].
    /// Writing through it marks the mesh unbuilt until `restore` or `build` succeeds.
    pub fn storage_mut(&mut self) -> (&mut [[u32; 3]], &mut [[u32; 3]], &mut [u32]) {
        self.ready = false;
        self.parts_mut()
    }

    pub(crate) fn parts_mut(&mut self) -> (&mut [[u32; 3]], &mut [[u32; 3]], &mut [u32]) {
        (self.tri.as_mut(), self.adj.as_mut(), self.cell_tri.as_mut())
    }

    pub(crate) fn set_ready(&mut self, ready: bool) {
        self.ready = ready;
    }

    /// Checks the positions handed to any mesh operation: right length, finite, wrapped.
    pub(crate) fn check_positions(
        &self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
    ) -> Result<(), MeshError> {
        check_len("x", self.cells, x.len())?;
        check_len("y", self.cells, y.len())?;
        check_positions(bx, x, y)
    }
}

/// Checks that every position is finite and inside the box.
pub fn check_positions(bx: &PeriodicBox, x: &[f64], y: &[f64]) -> Result<(), MeshError> {
    for (i, (&xi, &yi)) in x.iter().zip(y).enumerate() {
        if !(xi.is_finite() && yi.is_finite()) {
            return Err(MeshError::NonFinite { cell: i as u32 });
        }
        if !bx.contains(xi, yi) {
            return Err(MeshError::OutsideBox { cell: i as u32 });
        }
    }
    Ok(())
}

fn check_len(buffer: &'static str, expected: usize, found: usize) -> Result<(), MeshError> {
    if expected == found {
        Ok(())
    } else {
        Err(MeshError::BufferLength {
            buffer,
            expected,
            found,
        })
    }
}

/// Iterator over a cell's neighbours, counter-clockwise. See [`Mesh::neighbors`].
pub struct Neighbors<'a> {
    tri: &'a [[u32; 3]],
    adj: &'a [[u32; 3]],
    cell: u32,
    start: u32,
    current: u32,
    steps: usize,
}

impl Iterator for Neighbors<'_> {
    type Item = u32;
    fn next(&mut self) -> Option<u32> {
        if self.current == NONE || self.steps > self.tri.len() {
            return None;
        }
        let t = self.current as usize;
        let k = self.tri[t].iter().position(|&v| v == self.cell)?;
        let out = self.tri[t][(k + 1) % 3];
        // The next triangle counter-clockwise shares edge (v[k+2], v[k]).
        let next = self.adj[t][(k + 2) % 3] / 3;
        self.current = if next == self.start { NONE } else { next };
        self.steps += 1;
        Some(out)
    }
}

/// Minimum-image coordinates of cells `v` relative to cell `base`.
#[inline]
pub(crate) fn rel(bx: &PeriodicBox, x: &[f64], y: &[f64], base: u32, v: u32) -> (f64, f64) {
    let (b, v) = (base as usize, v as usize);
    bx.min_image(x[v] - x[b], y[v] - y[b])
}

/// Largest span of a Delaunay edge, in x and in y, as a fraction of the box side.
/// Two edges then span less than half the box: the in-circle frame, based at the
/// lowest of a quadrilateral's four cells, reaches the opposite corner unambiguously.
pub const EDGE_LIMIT: f64 = 0.25;

/// Whether a relative displacement satisfies the edge condition.
#[inline]
pub(crate) fn short(bx: &PeriodicBox, d: (f64, f64)) -> bool {
    d.0.abs() < EDGE_LIMIT * bx.lx() && d.1.abs() < EDGE_LIMIT * bx.ly()
}

/// Exact orientation of triangle `[a, b, c]` in its canonical frame (lowest index as
/// base). Returns the orientation and whether all three edges are short.
#[inline]
pub(crate) fn triangle_orient(bx: &PeriodicBox, x: &[f64], y: &[f64], t: [u32; 3]) -> (f64, bool) {
    let base = t[0].min(t[1]).min(t[2]);
    let p = [
        rel(bx, x, y, base, t[0]),
        rel(bx, x, y, base, t[1]),
        rel(bx, x, y, base, t[2]),
    ];
    // The third edge is checked on its own minimum image: it is not a displacement
    // from the base.
    let (i, j) = match base {
        b if b == t[0] => (t[1], t[2]),
        b if b == t[1] => (t[2], t[0]),
        _ => (t[0], t[1]),
    };
    let ok = p.iter().all(|&d| short(bx, d)) && short(bx, rel(bx, x, y, i, j));
    (crate::predicates::orient(p[0], p[1], p[2]), ok)
}

/// Whether the edge `(a, b)` with `c` on its left and `d` on its right should be
/// flipped: `d` strictly inside the circle through `(a, b, c)`, ties by cell index.
///
/// The frame's base is the lowest-indexed of the four cells: a function of the
/// quadrilateral, not of the diagonal asked about. Both triangles beside an edge,
/// and the two diagonals of a quadrilateral, then evaluate one determinant from the
/// same bits, so exactly one diagonal is Delaunay even within rounding of
/// co-circular (a frame per diagonal let both claim to flip, and repair oscillate).
#[inline]
pub(crate) fn edge_flips(bx: &PeriodicBox, x: &[f64], y: &[f64], q: [u32; 4]) -> bool {
    let base = q[0].min(q[1]).min(q[2]).min(q[3]);
    let p = [
        rel(bx, x, y, base, q[0]),
        rel(bx, x, y, base, q[1]),
        rel(bx, x, y, base, q[2]),
        rel(bx, x, y, base, q[3]),
    ];
    crate::predicates::in_circle(p, [q[0] as u64, q[1] as u64, q[2] as u64, q[3] as u64])
}
