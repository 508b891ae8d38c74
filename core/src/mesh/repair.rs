//! Restoring the Delaunay property after the cells move.

use super::flip::{flip, he};
use super::{Buffer, Mesh, in_circle, quad_frame, short, triangle_orient};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;

/// What a repair did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RepairReport {
    /// Edges flipped.
    pub flips: u32,
    /// Sweeps over all edges (more than one only when the flip stack overflowed).
    pub passes: u32,
    /// Edges and triangles the floating-point filter could not certify, which went to
    /// the exact predicates ([`crate::update::update`] only).
    pub exact_tests: u32,
}

/// Lawson's flip algorithm over borrowed mesh parts, with exact predicates.
pub(crate) struct Flipper<'a> {
    pub bx: &'a PeriodicBox,
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub tri: &'a mut [[u32; 3]],
    pub adj: &'a mut [[u32; 3]],
    pub cell_tri: &'a mut [u32],
    pub stack: &'a mut [u32],
    pub flips: u32,
    pub limit: u32,
    /// Set when the stack was too short to hold every edge a flip made suspect.
    pub overflow: bool,
}

impl<'a> Flipper<'a> {
    /// A flipper over the mesh parts with the flip budget of `cells` cells.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        bx: &'a PeriodicBox,
        x: &'a [f64],
        y: &'a [f64],
        tri: &'a mut [[u32; 3]],
        adj: &'a mut [[u32; 3]],
        cell_tri: &'a mut [u32],
        stack: &'a mut [u32],
        cells: usize,
    ) -> Self {
        Self {
            bx,
            x,
            y,
            tri,
            adj,
            cell_tri,
            stack,
            flips: 0,
            limit: 8 * cells as u32 + 64,
            overflow: false,
        }
    }

    /// Tests half-edge `h` and, after each flip, the four edges around it.
    /// `on_flip(t, u)` is told of every pair of triangles rewritten.
    pub fn legalize(&mut self, h: u32, mut on_flip: impl FnMut(u32, u32)) -> Result<(), MeshError> {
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
        if !in_circle(p, q) {
            return Ok(None);
        }
        if !short(self.bx, (p[3].0 - p[2].0, p[3].1 - p[2].1)) {
            return Err(MeshError::Inverted { triangle: t });
        }
        let u = flip(self.tri, self.adj, t, m);
        // t = (a, d, c), u = (d, b, c)
        self.cell_tri[q[0] as usize] = t;
        self.cell_tri[q[1] as usize] = u;
        self.cell_tri[q[2] as usize] = t;
        self.cell_tri[q[3] as usize] = u;
        Ok(Some(u))
    }
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// Makes the mesh Delaunay again for the new positions by Lawson edge flips,
    /// testing every triangle and edge with the exact predicates.
    ///
    /// First every triangle is checked: if one is flat or inverted, or spans
    /// [`EDGE_LIMIT`](super::EDGE_LIMIT) (half the box) or more, the move was too large
    /// for flips to repair, and [`MeshError::Inverted`] is returned with the mesh
    /// unchanged, so the caller can rebuild (or split the move). A flip whose new edge
    /// would span half the box also returns `Inverted`, and the mesh is left unbuilt
    /// (as after [`MeshError::FlipLimit`]): the caller rebuilds, and whether the cells
    /// can be triangulated at all is the planar build's decision. `stack` is scratch
    /// of any length (`3 * cells` never overflows in practice; a short one costs
    /// extra sweeps).
    ///
    /// [`crate::update::update`] does the same job several times faster inside a
    /// simulation step, by filtering with the geometry it measures anyway.
    pub fn repair(
        &mut self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        stack: &mut [u32],
    ) -> Result<RepairReport, MeshError> {
        if !self.is_ready() {
            return Err(MeshError::Invalid {
                what: "mesh not built",
                index: 0,
            });
        }
        self.check_positions(bx, x, y)?;
        let n = self.cells();
        let (tri, adj, cell_tri) = self.parts_mut();
        check_triangles(bx, x, y, tri, |_| true)?;
        let mut f = Flipper::new(bx, x, y, tri, adj, cell_tri, stack, n);
        let result = sweep(&mut f);
        if result.is_err() {
            // Flips have begun: the triangulation is valid but not Delaunay.
            self.set_ready(false);
        }
        result
    }
}

/// Lawson sweeps over every edge until one completes without a stack overflow.
fn sweep(f: &mut Flipper<'_>) -> Result<RepairReport, MeshError> {
    let mut report = RepairReport::default();
    loop {
        report.passes += 1;
        f.overflow = false;
        for t in 0..f.tri.len() as u32 {
            for m in 0..3 {
                if he(t, m) < f.adj[t as usize][m] {
                    f.legalize(he(t, m), |_, _| {})?;
                }
            }
        }
        if !f.overflow {
            report.flips = f.flips;
            return Ok(report);
        }
    }
}

/// Exact orientation and edge-length check of the triangles `select` picks. Either
/// failure asks for a rebuild: an edge of the old mesh that now spans half the box
/// may well be flipped away, and only the planar build can tell.
pub(crate) fn check_triangles(
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    tri: &[[u32; 3]],
    mut select: impl FnMut(usize) -> bool,
) -> Result<u32, MeshError> {
    let mut tested = 0;
    for (t, &v) in tri.iter().enumerate() {
        if !select(t) {
            continue;
        }
        tested += 1;
        let (o, ok) = triangle_orient(bx, x, y, v);
        if !ok || o <= 0.0 {
            return Err(MeshError::Inverted { triangle: t as u32 });
        }
    }
    Ok(tested)
}
