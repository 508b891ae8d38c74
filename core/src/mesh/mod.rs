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
//! Geometry is per-edge minimum image: every Delaunay edge spans less than
//! [`EDGE_LIMIT`] (half the box, less a rounding margin) in x and in y, so the
//! minimum image of its two ends is its own vector. Every predicate and kernel
//! measures its points from one base point: a triangle from its lowest vertex, an
//! in-circle test from the lowest of the quadrilateral's four. Cells sharing an edge
//! with the base take their minimum image; the one apex two edges from it (when the
//! base is the other apex) takes the periodic copy nearest the sum of the two edges.
//! `build` and `validate` refuse configurations beyond the limit; `repair` and
//! [`crate::update::update`] report [`MeshError::Inverted`] when a move inverted a
//! triangle or a flip would cross the limit. An inverted triangle is mended locally
//! ([`Mesh::recover`]); what cannot be is rebuilt, and the build decides from
//! explicit images.
//!
//! The module is split by responsibility:
//!
//! - this file: the storage, its queries, and the one walk around a cell (`Fan`);
//! - `edit`: topology edits (the edge flip), shared by the planar build and the torus;
//! - `delaunay`: frames and predicates on the torus, and the Lawson flip driver that
//!   [`Mesh::repair`] and [`crate::update::update`] share;
//! - `repair`: [`Mesh::repair`], exact Lawson sweeps after a move;
//! - `recover`: [`Mesh::recover`], local retriangulation around triangles a move
//!   inverted;
//! - `planar`: the planar Delaunay triangulation of the cells and their images;
//! - `build`: [`Mesh::build`], the planar triangulation folded onto the torus;
//! - `check`: [`Mesh::validate`] and the checked [`Mesh::restore`].

mod build;
mod check;
mod delaunay;
mod edit;
mod planar;
mod recover;
mod repair;

pub use build::{BuildReport, BuildSizes, BuildWorkspace};
#[cfg(test)]
pub(crate) use delaunay::edge_flips;
pub(crate) use delaunay::oriented;
pub use planar::{PlanarPoint, hilbert_key};
pub use repair::RepairReport;

use crate::error::MeshError;
pub use crate::limits::{
    EDGE_LIMIT, F32_AREA_RANGE, F32_MODULUS_RANGE, F32_SIDE_MAX, F32_SPACING_MAX, F32_SPACING_MIN,
    MIN_CELLS, SPACING_MAX, SPACING_MIN,
};
use crate::periodic::PeriodicBox;

/// Marks a missing neighbour inside the planar build, and the end of a walk.
const NONE: u32 = u32::MAX;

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
    edits: u32,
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
            edits: 0,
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

    /// A count of the changes to the triangulation (builds, restores, flips,
    /// recoveries, writes through [`Mesh::storage_mut`]), wrapping: equal counts
    /// mean the same triangles in the same slots. What a host caches about the
    /// topology ([`crate::parallel::Split`] does) is current while it is unchanged.
    #[inline]
    pub fn edits(&self) -> u32 {
        self.edits
    }

    /// Counts a change to the triangulation.
    #[inline]
    pub(crate) fn edited(&mut self) {
        self.edits = self.edits.wrapping_add(1);
    }

    /// An error unless a triangulation has been built.
    pub(crate) fn check_built(&self) -> Result<(), MeshError> {
        if self.ready {
            Ok(())
        } else {
            Err(MeshError::Invalid {
                what: "mesh not built",
                index: 0,
            })
        }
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
        Neighbors(self.fan(cell))
    }

    /// The triangles around `cell` with its corner in each, counter-clockwise: the
    /// one walk around a cell that every caller uses. Empty as [`Mesh::neighbors`].
    #[inline]
    pub(crate) fn fan(&self, cell: u32) -> Fan<'_> {
        let ok = self.ready && (cell as usize) < self.cells;
        let start = if ok {
            self.cell_tri.as_ref()[cell as usize]
        } else {
            NONE
        };
        Fan {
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
        self.edited();
        self.parts_mut()
    }

    fn parts_mut(&mut self) -> (&mut [[u32; 3]], &mut [[u32; 3]], &mut [u32]) {
        (self.tri.as_mut(), self.adj.as_mut(), self.cell_tri.as_mut())
    }

    /// Checks the box and positions handed to any mesh operation: a box the exact
    /// predicates can handle, positions of the right length, finite and wrapped.
    pub(crate) fn check_positions(
        &self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
    ) -> Result<(), MeshError> {
        self.check_sizes(bx, x, y)?;
        check_positions(bx, x, y)
    }

    /// [`Mesh::check_positions`] but the scan of every position: the box and the
    /// columns' lengths.
    pub(crate) fn check_sizes(
        &self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
    ) -> Result<(), MeshError> {
        check_scale(bx, self.cells)?;
        check_len("x", self.cells, x.len())?;
        check_len("y", self.cells, y.len())
    }
}

/// Checks that every position is finite and inside the box: the error of the
/// lowest bad cell ([`MeshError::NonFinite`] before [`MeshError::OutsideBox`]
/// for one cell).
pub fn check_positions(bx: &PeriodicBox, x: &[f64], y: &[f64]) -> Result<(), MeshError> {
    // Blocks of cells tested without a branch per cell, which vectorises (a NaN
    // or an infinity fails the box test too); a block that fails is scanned
    // again, cell by cell, to name its first bad cell.
    const BLOCK: usize = 64;
    let (lx, ly) = (bx.lx(), bx.ly());
    let n = x.len().min(y.len());
    for start in (0..n).step_by(BLOCK) {
        let end = (start + BLOCK).min(n);
        let inside = x[start..end]
            .iter()
            .zip(&y[start..end])
            .fold(true, |ok, (&x, &y)| {
                ok & (x >= 0.0) & (x < lx) & (y >= 0.0) & (y < ly)
            });
        if !inside {
            return first_bad_position(bx, x, y, start..end);
        }
    }
    Ok(())
}

/// The definition of [`check_positions`], one cell at a time over `cells`.
fn first_bad_position(
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    cells: core::ops::Range<usize>,
) -> Result<(), MeshError> {
    for i in cells {
        let (xi, yi) = (x[i], y[i]);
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

/// Largest ratio of a box side to the mean spacing, or of the spacing to a side:
/// `2^32`, so that every length the predicates meet lies within `2^±132`.
const ASPECT_MAX: f64 = (1u64 << 32) as f64;

/// Refuses boxes whose lengths the exact predicates cannot handle.
///
/// Shewchuk's predicates are exact only without under- or overflow. The in-circle
/// determinant is of degree four in the coordinates, and the exact stages carry
/// error terms some `ε³` below it; with lengths within `2^±132` (the planar build's
/// super triangle adds a factor `2^9`) every term stays normal: `(2^141)^4 = 2^564`
/// and `ε³ (2^-132)^4 = 2^-684`. So does the geometry kernel's orientation
/// threshold. Outside the range, uniformly scaled configurations failed with
/// unrelated errors (a flip stack overflow at `1e-149`, empty circles wider than
/// the box at `1e151`); now they are refused up front, naming the range.
fn check_scale(bx: &PeriodicBox, cells: usize) -> Result<(), MeshError> {
    // Two roots, so that the spacing itself does not under- or overflow.
    let spacing = libm::sqrt(bx.lx() / cells as f64) * libm::sqrt(bx.ly());
    let side = |l: f64| l <= ASPECT_MAX * spacing && spacing <= ASPECT_MAX * l;
    if (SPACING_MIN..=SPACING_MAX).contains(&spacing) && side(bx.lx()) && side(bx.ly()) {
        Ok(())
    } else {
        Err(MeshError::ScaleOutOfRange { spacing })
    }
}

/// The triangles around one cell, counter-clockwise from its `cell_triangle`, each
/// with the cell's corner in it. See [`Mesh::fan`].
pub(crate) struct Fan<'a> {
    tri: &'a [[u32; 3]],
    adj: &'a [[u32; 3]],
    cell: u32,
    start: u32,
    current: u32,
    steps: usize,
}

impl Iterator for Fan<'_> {
    type Item = (u32, usize);
    #[inline(always)]
    fn next(&mut self) -> Option<(u32, usize)> {
        let t = self.current;
        if t == NONE {
            return None;
        }
        // A triangle without the cell (storage `validate_topology` is judging) reads
        // as corner 0; the step bound still ends the walk.
        let k = self.tri[t as usize]
            .iter()
            .position(|&v| v == self.cell)
            .unwrap_or(0);
        // The next triangle counter-clockwise shares edge (v[k+2], v[k]).
        let next = self.adj[t as usize][(k + 2) % 3] / 3;
        self.steps += 1;
        self.current = if next == self.start || self.steps > self.tri.len() {
            NONE
        } else {
            next
        };
        Some((t, k))
    }
}

/// Iterator over a cell's neighbours, counter-clockwise. See [`Mesh::neighbors`].
pub struct Neighbors<'a>(Fan<'a>);

impl Iterator for Neighbors<'_> {
    type Item = u32;
    #[inline]
    fn next(&mut self) -> Option<u32> {
        let (t, k) = self.0.next()?;
        Some(self.0.tri[t as usize][(k + 1) % 3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::tests::Lcg;

    /// The blocked scan names the same cell, with the same error, as the
    /// cell-by-cell definition, for bad values of every kind at random cells of
    /// columns of lengths around the block's.
    #[test]
    fn blocked_position_scan_names_the_first_bad_cell() {
        let (lx, ly) = (8.0, 5.0);
        let bx = PeriodicBox::new(lx, ly).unwrap();
        let bad = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -1e-300,
            -0.0,
            0.0,
            lx,
            ly,
            f64::from_bits(ly.to_bits() - 1),
            f64::from_bits(lx.to_bits() - 1),
            f64::MIN_POSITIVE / 4.0,
            9.0,
            -3.0,
        ];
        let mut rng = Lcg(3);
        let mut pick = |n: usize| ((rng.uniform() * n as f64) as usize).min(n - 1);
        let (mut errors, mut fine) = (0, 0);
        for trial in 0..4000 {
            let n = [1, 5, 63, 64, 65, 130, 200][trial % 7];
            let mut x: [f64; 200] = core::array::from_fn(|i| (i % 8) as f64 + 0.5);
            let mut y: [f64; 200] = core::array::from_fn(|i| (i % 5) as f64 + 0.25);
            for _ in 0..pick(4) {
                let (cell, value) = (pick(n), bad[pick(bad.len())]);
                if pick(2) == 0 {
                    x[cell] = value;
                } else {
                    y[cell] = value;
                }
            }
            let (x, y) = (&x[..n], &y[..n]);
            let found = check_positions(&bx, x, y);
            assert_eq!(found, first_bad_position(&bx, x, y, 0..n), "{x:?} {y:?}");
            if found.is_err() {
                errors += 1;
            } else {
                fine += 1;
            }
        }
        // Both outcomes were exercised.
        assert!(errors > 1000 && fine > 1000, "{errors} {fine}");
    }
}
