//! Delaunay on the torus: the frames every predicate is evaluated in (per-edge
//! minimum image from one base cell, see the module notes of `mesh`), and the one
//! Lawson flip driver, shared by [`Mesh::repair`] and [`crate::update::update`].

use super::edit::{flip, he};
use super::{Buffer, EDGE_LIMIT, Mesh};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;
use crate::predicates::{self, Point, orient};

/// Minimum-image coordinates of cells `v` relative to cell `base`: the right image
/// when `v` and `base` share a Delaunay edge (it spans less than half the box).
#[inline]
pub(super) fn rel(bx: &PeriodicBox, x: &[f64], y: &[f64], base: u32, v: u32) -> Point {
    let (b, v) = (base as usize, v as usize);
    bx.min_image(x[v] - x[b], y[v] - y[b]).into()
}

/// Whether a relative displacement satisfies the edge condition.
#[inline]
pub(super) fn short(bx: &PeriodicBox, d: Point) -> bool {
    d.x.abs() < EDGE_LIMIT * bx.lx() && d.y.abs() < EDGE_LIMIT * bx.ly()
}

/// [`Mesh::check_triangles`]' test of one triangle: false if it is inverted or flat,
/// or has an edge whose minimum images do not close.
#[inline]
pub(crate) fn oriented(bx: &PeriodicBox, x: &[f64], y: &[f64], v: [u32; 3]) -> bool {
    let (o, ok) = triangle_orient(bx, x, y, v);
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    let inverted = o <= 0.0;
    ok && !inverted
}

/// Exact orientation of triangle `[a, b, c]` in its canonical frame (lowest index as
/// base). Returns the orientation and whether all three edges are short.
///
/// The third edge is checked as the difference of the frame coordinates: that is
/// the edge the predicates see. If it spans half the box or more, the three minimum
/// images do not close around the triangle (its own minimum image would be another
/// copy), so the triangle has no consistent geometry.
#[inline]
pub(super) fn triangle_orient(bx: &PeriodicBox, x: &[f64], y: &[f64], t: [u32; 3]) -> (f64, bool) {
    let base = t[0].min(t[1]).min(t[2]);
    let p = [
        rel(bx, x, y, base, t[0]),
        rel(bx, x, y, base, t[1]),
        rel(bx, x, y, base, t[2]),
    ];
    let ok = short(bx, p[1] - p[0]) && short(bx, p[2] - p[1]) && short(bx, p[0] - p[2]);
    (orient(p[0], p[1], p[2]), ok)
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
fn far(bx: &PeriodicBox, x: &[f64], y: &[f64], base: u32, via: u32, v: u32, p_via: Point) -> Point {
    let estimate = p_via + rel(bx, x, y, via, v);
    let (b, v) = (base as usize, v as usize);
    let nearest = |raw: f64, estimate: f64, l: f64| {
        if estimate - raw > 0.5 * l {
            raw + l
        } else if raw - estimate > 0.5 * l {
            raw - l
        } else {
            raw
        }
    };
    Point::new(
        nearest(x[v] - x[b], estimate.x, bx.lx()),
        nearest(y[v] - y[b], estimate.y, bx.ly()),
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
fn quad_frame(bx: &PeriodicBox, x: &[f64], y: &[f64], q: [u32; 4]) -> [Point; 4] {
    let base = q[0].min(q[1]).min(q[2]).min(q[3]);
    let p0 = rel(bx, x, y, base, q[0]);
    let p1 = rel(bx, x, y, base, q[1]);
    // Through the lower end of the edge, so both sides of it compute the same bits.
    let (via, p_via) = if q[0] < q[1] { (q[0], p0) } else { (q[1], p1) };
    let (p2, p3) = if base == q[2] {
        (Point::ZERO, far(bx, x, y, base, via, q[3], p_via))
    } else if base == q[3] {
        (far(bx, x, y, base, via, q[2], p_via), Point::ZERO)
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
fn in_circle(p: [Point; 4], q: [u32; 4]) -> bool {
    predicates::in_circle(p, [q[0] as u64, q[1] as u64, q[2] as u64, q[3] as u64])
}

/// Lawson's flip algorithm on a built mesh, with exact predicates: the one driver
/// behind [`Mesh::repair`] (every edge) and [`crate::update::update`] (the edges its
/// filter could not certify). Made by [`Mesh::lawson`].
pub(crate) struct Lawson<'a> {
    bx: &'a PeriodicBox,
    x: &'a [f64],
    y: &'a [f64],
    tri: &'a mut [[u32; 3]],
    adj: &'a mut [[u32; 3]],
    cell_tri: &'a mut [u32],
    ready: &'a mut bool,
    edits: &'a mut u32,
    stack: &'a mut [u32],
    flips: u32,
    /// In-circle tests made.
    tests: u32,
    limit: u32,
    overflow: bool,
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// A Lawson driver over this mesh for positions `(x, y)`, with `stack` as its
    /// scratch (any length; a short one only loses suspects, see
    /// [`Lawson::overflowed`]).
    ///
    /// The mesh must be built, and every triangle checked for these positions
    /// ([`Mesh::check_triangles`]): a quadrilateral's far apex is placed through
    /// minimum images that must close around each triangle.
    pub(crate) fn lawson<'a>(
        &'a mut self,
        bx: &'a PeriodicBox,
        x: &'a [f64],
        y: &'a [f64],
        stack: &'a mut [u32],
    ) -> Lawson<'a> {
        Lawson {
            bx,
            x,
            y,
            tri: self.tri.as_mut(),
            adj: self.adj.as_mut(),
            cell_tri: self.cell_tri.as_mut(),
            ready: &mut self.ready,
            edits: &mut self.edits,
            stack,
            flips: 0,
            tests: 0,
            limit: 8 * self.cells as u32 + 64,
            overflow: false,
        }
    }

    /// Exact orientation and edge-length check of the triangles `select` picks;
    /// returns how many were tested. Either failure asks for a rebuild
    /// ([`MeshError::Inverted`]): an edge of the old mesh that now spans half the box
    /// may well be flipped away, and only the planar build can tell.
    pub(crate) fn check_triangles(
        &self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        mut select: impl FnMut(usize) -> bool,
    ) -> Result<u32, MeshError> {
        let tri = self.triangles();
        let mut tested = 0;
        // Borrowed in the loop head, not copied: a copy was loaded and spilled for
        // every triangle before the test (some 4 instructions per cell-step), and
        // the update selects only a few of the 2N.
        for (t, v) in tri.iter().enumerate() {
            if !select(t) {
                continue;
            }
            tested += 1;
            if !oriented(bx, x, y, *v) {
                return Err(MeshError::Inverted { triangle: t as u32 });
            }
        }
        Ok(tested)
    }
}

impl Lawson<'_> {
    /// Edges flipped so far.
    pub fn flips(&self) -> u32 {
        self.flips
    }

    /// In-circle tests made so far.
    pub fn tests(&self) -> u32 {
        self.tests
    }

    /// Whether the stack was too short to hold every edge a flip made suspect: then
    /// only a [`Lawson::sweep`] over all edges makes the mesh certainly Delaunay.
    pub fn overflowed(&self) -> bool {
        self.overflow
    }

    /// The twin of half-edge `h`, as the flips so far left it.
    #[inline]
    pub fn twin(&self, h: u32) -> u32 {
        self.adj[(h / 3) as usize][(h % 3) as usize]
    }

    /// Sweeps over every edge until one completes without a stack overflow; returns
    /// the number of sweeps.
    pub fn sweep(&mut self) -> Result<u32, MeshError> {
        let mut passes = 0;
        loop {
            passes += 1;
            self.overflow = false;
            for t in 0..self.tri.len() as u32 {
                for m in 0..3 {
                    if he(t, m) < self.adj[t as usize][m] {
                        self.legalize(he(t, m), |_, _| {})?;
                    }
                }
            }
            if !self.overflow {
                return Ok(passes);
            }
        }
    }

    /// Tests half-edge `h` and, after each flip, the four edges around it.
    /// `on_flip(t, u)` is told of every pair of triangles rewritten. On error the
    /// mesh is left unbuilt: flips may have begun, so the triangulation is valid but
    /// not Delaunay.
    pub fn legalize(&mut self, h: u32, on_flip: impl FnMut(u32, u32)) -> Result<(), MeshError> {
        let result = self.cascade(h, on_flip);
        if result.is_err() {
            *self.ready = false;
        }
        result
    }

    fn cascade(&mut self, h: u32, mut on_flip: impl FnMut(u32, u32)) -> Result<(), MeshError> {
        let mut depth = 0usize;
        let mut next = Some(h);
        while let Some(h) = next {
            let (t, m) = (h / 3, (h % 3) as usize);
            if let Some(u) = self.try_flip(t, m)? {
                on_flip(t, u);
                self.flips += 1;
                if self.flips > self.limit {
                    return Err(MeshError::FlipLimit { flips: self.flips });
                }
                for h in [he(t, 0), he(t, 2), he(u, 0), he(u, 1)] {
                    if depth < self.stack.len() {
                        self.stack[depth] = h;
                        depth += 1;
                    } else {
                        self.overflow = true;
                    }
                }
            }
            next = if depth > 0 {
                depth -= 1;
                Some(self.stack[depth])
            } else {
                None
            };
        }
        Ok(())
    }

    /// Flips edge `m` of `t` if it is not locally Delaunay; returns the other triangle.
    ///
    /// The new diagonal's vector is known only in the quadrilateral's frame; stored as
    /// a cell pair it becomes its minimum image, which is that vector only if it spans
    /// less than half the box. A longer one is refused with [`MeshError::Inverted`],
    /// so the caller rebuilds and the planar build decides.
    #[inline]
    fn try_flip(&mut self, t: u32, m: usize) -> Result<Option<u32>, MeshError> {
        let v = self.tri[t as usize];
        let h = self.adj[t as usize][m];
        let (u, j) = ((h / 3) as usize, (h % 3) as usize);
        let d = self.tri[u][(j + 2) % 3];
        let q = [v[m], v[(m + 1) % 3], v[(m + 2) % 3], d];
        let p = quad_frame(self.bx, self.x, self.y, q);
        self.tests += 1;
        if !in_circle(p, q) {
            return Ok(None);
        }
        if !short(self.bx, p[3] - p[2]) {
            return Err(MeshError::Inverted { triangle: t });
        }
        let u = flip(self.tri, self.adj, t, m);
        *self.edits = self.edits.wrapping_add(1);
        // t = (a, d, c), u = (d, b, c)
        self.cell_tri[q[0] as usize] = t;
        self.cell_tri[q[1] as usize] = u;
        self.cell_tri[q[2] as usize] = t;
        self.cell_tri[q[3] as usize] = u;
        Ok(Some(u))
    }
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
                        (p[k].x - want.0).abs() < 1e-12 && (p[k].y - want.1).abs() < 1e-12,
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
