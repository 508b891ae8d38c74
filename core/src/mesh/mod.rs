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
//! [`crate::update::update`] ask for a rebuild ([`MeshError::Inverted`]) when a move
//! or a flip would cross it, and the build decides from explicit images.

mod build;
mod check;
mod flip;
mod repair;
pub(crate) use flip::he;
pub(crate) use repair::{Flipper, check_triangles};

pub use build::{BuildReport, BuildSizes, BuildWorkspace, PlanarPoint, hilbert_key};
pub use repair::RepairReport;

use crate::error::MeshError;
pub use crate::limits::{EDGE_LIMIT, MIN_CELLS, SPACING_MAX, SPACING_MIN};
use crate::periodic::PeriodicBox;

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

    /// Checks the box and positions handed to any mesh operation: a box the exact
    /// predicates can handle, positions of the right length, finite and wrapped.
    pub(crate) fn check_positions(
        &self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
    ) -> Result<(), MeshError> {
        check_scale(bx, self.cells)?;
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

/// Minimum-image coordinates of cells `v` relative to cell `base`: the right image
/// when `v` and `base` share a Delaunay edge (it spans less than half the box).
#[inline]
pub(crate) fn rel(bx: &PeriodicBox, x: &[f64], y: &[f64], base: u32, v: u32) -> (f64, f64) {
    let (b, v) = (base as usize, v as usize);
    bx.min_image(x[v] - x[b], y[v] - y[b])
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
pub(crate) fn check_scale(bx: &PeriodicBox, cells: usize) -> Result<(), MeshError> {
    // Two roots, so that the spacing itself does not under- or overflow.
    let spacing = libm::sqrt(bx.lx() / cells as f64) * libm::sqrt(bx.ly());
    let side = |l: f64| l <= ASPECT_MAX * spacing && spacing <= ASPECT_MAX * l;
    if (SPACING_MIN..=SPACING_MAX).contains(&spacing) && side(bx.lx()) && side(bx.ly()) {
        Ok(())
    } else {
        Err(MeshError::ScaleOutOfRange { spacing })
    }
}

/// Whether a relative displacement satisfies the edge condition.
#[inline]
pub(crate) fn short(bx: &PeriodicBox, d: (f64, f64)) -> bool {
    d.0.abs() < EDGE_LIMIT * bx.lx() && d.1.abs() < EDGE_LIMIT * bx.ly()
}

#[inline]
fn diff(p: (f64, f64), q: (f64, f64)) -> (f64, f64) {
    (q.0 - p.0, q.1 - p.1)
}

/// Exact orientation of triangle `[a, b, c]` in its canonical frame (lowest index as
/// base). Returns the orientation and whether all three edges are short.
///
/// The third edge is checked as the difference of the frame coordinates: that is
/// the edge the predicates see. If it spans half the box or more, the three minimum
/// images do not close around the triangle (its own minimum image would be another
/// copy), so the triangle has no consistent geometry.
#[inline]
pub(crate) fn triangle_orient(bx: &PeriodicBox, x: &[f64], y: &[f64], t: [u32; 3]) -> (f64, bool) {
    let base = t[0].min(t[1]).min(t[2]);
    let p = [
        rel(bx, x, y, base, t[0]),
        rel(bx, x, y, base, t[1]),
        rel(bx, x, y, base, t[2]),
    ];
    let ok =
        short(bx, diff(p[0], p[1])) && short(bx, diff(p[1], p[2])) && short(bx, diff(p[2], p[0]));
    (crate::predicates::orient(p[0], p[1], p[2]), ok)
}

/// Coordinates of the opposite apex `v` relative to `base`, two edges away through
/// `via` (an end of the edge between them), whose coordinates are `p_via`.
///
/// `v - base` can span up to a whole box, so its minimum image may be the wrong copy.
/// The right one is `raw + k L` with `k` in `{-1, 0, 1}` (`raw` the plain difference,
/// within a box), the copy nearest the estimate `p_via + (v - via)` built from two
/// edges, each spanning less than half the box. Copies are `L` apart and the estimate
/// is within rounding of the right one, so the choice is unambiguous; the value is
/// `raw ± L` as one rounded addition, the same bits [`PeriodicBox::min_image`] gives
/// whenever that is the right copy, and the bits the planar build computes.
#[inline]
fn far(
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    base: u32,
    via: u32,
    v: u32,
    p_via: (f64, f64),
) -> (f64, f64) {
    let (b, w, v) = (base as usize, via as usize, v as usize);
    let step = bx.min_image(x[v] - x[w], y[v] - y[w]);
    let nearest = |raw: f64, estimate: f64, l: f64| {
        if estimate - raw > 0.5 * l {
            raw + l
        } else if raw - estimate > 0.5 * l {
            raw - l
        } else {
            raw
        }
    };
    (
        nearest(x[v] - x[b], p_via.0 + step.0, bx.lx()),
        nearest(y[v] - y[b], p_via.1 + step.1, bx.ly()),
    )
}

/// The in-circle frame of the quadrilateral `q = [a, b, c, d]` (edge `a -> b`, apex
/// `c` on its left, `d` on its right): every cell relative to the lowest-indexed.
///
/// The base is a function of the quadrilateral, not of the diagonal asked about.
/// Both triangles beside an edge, and the two diagonals of a quadrilateral, then
/// evaluate one determinant from the same bits, so exactly one diagonal is Delaunay
/// even within rounding of co-circular (a frame per diagonal let both claim to flip,
/// and repair oscillate). When the base is an apex the other apex is two edges away
/// and is placed by [`far`]; every other cell shares an edge with the base.
#[inline]
pub(crate) fn quad_frame(bx: &PeriodicBox, x: &[f64], y: &[f64], q: [u32; 4]) -> [(f64, f64); 4] {
    let base = q[0].min(q[1]).min(q[2]).min(q[3]);
    let p0 = rel(bx, x, y, base, q[0]);
    let p1 = rel(bx, x, y, base, q[1]);
    // Through the lower end of the edge, so both sides of it compute the same bits.
    let (via, p_via) = if q[0] < q[1] { (q[0], p0) } else { (q[1], p1) };
    let (p2, p3) = if base == q[2] {
        ((0.0, 0.0), far(bx, x, y, base, via, q[3], p_via))
    } else if base == q[3] {
        (far(bx, x, y, base, via, q[2], p_via), (0.0, 0.0))
    } else {
        (rel(bx, x, y, base, q[2]), rel(bx, x, y, base, q[3]))
    };
    [p0, p1, p2, p3]
}

/// Whether the edge `(a, b)` with `c` on its left and `d` on its right should be
/// flipped: `d` strictly inside the circle through `(a, b, c)`, ties by cell index,
/// in the frame [`quad_frame`].
#[inline]
pub(crate) fn edge_flips(bx: &PeriodicBox, x: &[f64], y: &[f64], q: [u32; 4]) -> bool {
    in_circle(quad_frame(bx, x, y, q), q)
}

#[inline]
pub(crate) fn in_circle(p: [(f64, f64); 4], q: [u32; 4]) -> bool {
    crate::predicates::in_circle(p, [q[0] as u64, q[1] as u64, q[2] as u64, q[3] as u64])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cells at the true (unwrapped) positions `pts`, translated by `offset` and
    /// wrapped into the box.
    fn wrapped(bx: &PeriodicBox, pts: &[(f64, f64)], offset: (f64, f64)) -> ([f64; 4], [f64; 4]) {
        let (mut x, mut y) = ([0.0; 4], [0.0; 4]);
        for (k, &(px, py)) in pts.iter().enumerate() {
            x[k] = (px + offset.0).rem_euclid(bx.lx());
            y[k] = (py + offset.1).rem_euclid(bx.ly());
        }
        (x, y)
    }

    fn offsets() -> impl Iterator<Item = (f64, f64)> {
        (0..64).map(|k| (0.37 + 1.31 * (k % 8) as f64, 0.53 + 1.73 * (k / 8) as f64))
    }

    /// The quadrilateral's frame places the far apex on its true copy, more than
    /// half a box from the base, wherever the box's boundary cuts the quadrilateral,
    /// and the in-circle test gives the answer of the unwrapped points. Cells 0..4 are
    /// `c` (the base), `a`, `b`, `d`; every edge spans less than half the box.
    #[test]
    fn far_apex_takes_its_true_copy() {
        let bx = PeriodicBox::new(10.0, 14.0).unwrap();
        // d outside the circle through a, b, c, 8.9 from c; its minimum image is inside.
        let outside = [(-2.0, 0.0), (2.5, -1.0), (2.5, 1.0), (6.9, 0.0)];
        // d inside, 5.1 from c; its minimum image is outside.
        let inside = [(-2.4, 0.0), (2.5, -3.0), (2.5, 3.0), (2.7, 0.0)];
        for (pts, flips) in [(outside, false), (inside, true)] {
            for o in offsets() {
                let (x, y) = wrapped(&bx, &pts, o);
                let q = [1, 2, 0, 3];
                let p = quad_frame(&bx, &x, &y, q);
                for (k, &c) in q.iter().enumerate() {
                    let want = (pts[c as usize].0 - pts[0].0, pts[c as usize].1 - pts[0].1);
                    assert!(
                        (p[k].0 - want.0).abs() < 1e-12 && (p[k].1 - want.1).abs() < 1e-12,
                        "offset {o:?}: cell {c} at {:?}, want {want:?}",
                        p[k]
                    );
                }
                assert_eq!(edge_flips(&bx, &x, &y, q), flips, "offset {o:?}");
                // The same edge asked from the other side, with base d's opposite apex.
                assert_eq!(edge_flips(&bx, &x, &y, [2, 1, 3, 0]), flips, "offset {o:?}");
            }
        }
    }

    /// A triangle whose minimum images do not close: the edge between the two cells
    /// other than the base spans more than half the box in the base's frame, while its
    /// own minimum image is short. It must be reported, whatever its orientation.
    #[test]
    fn triangle_checks_its_third_edge_in_its_frame() {
        let bx = PeriodicBox::new(10.0, 10.0).unwrap();
        for o in offsets() {
            let before = [(0.0, 0.0), (2.5, 0.0), (-2.4, 1.0), (0.0, 0.0)];
            let (x, y) = wrapped(&bx, &before, o);
            let (orient, ok) = triangle_orient(&bx, &x, &y, [0, 1, 2]);
            assert!(ok && orient > 0.0, "offset {o:?}");
            let after = [(0.0, 0.0), (2.5, 0.0), (-2.6, 1.0), (0.0, 0.0)];
            let (x, y) = wrapped(&bx, &after, o);
            let (orient, ok) = triangle_orient(&bx, &x, &y, [0, 1, 2]);
            assert!(!ok && orient > 0.0, "offset {o:?}");
        }
    }
}
