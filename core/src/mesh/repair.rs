//! Restoring the Delaunay property after the cells move.

use super::flip::{flip, he};
use super::{Buffer, Mesh, edge_flips, triangle_orient};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;

/// What a repair did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RepairReport {
    /// Edges flipped.
    pub flips: u32,
    /// Sweeps over all edges (more than one only when the flip stack overflowed).
    pub passes: u32,
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// Makes the mesh Delaunay again for the new positions by Lawson edge flips.
    ///
    /// First every triangle is checked: if one is flat or inverted the move was too
    /// large for flips to repair, and [`MeshError::Inverted`] is returned with the mesh
    /// unchanged, so the caller can rebuild (or split the move). An edge spanning a
    /// fraction [`EDGE_LIMIT`](super::EDGE_LIMIT) of the box gives [`MeshError::EdgeTooLong`]. `stack` is scratch of any
    /// length (`3 * cells` never overflows in practice; a short one costs extra sweeps).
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
        for (t, &v) in tri.iter().enumerate() {
            let (o, ok) = triangle_orient(bx, x, y, v);
            if !ok {
                return Err(MeshError::EdgeTooLong { a: v[0], b: v[1] });
            }
            if o <= 0.0 {
                return Err(MeshError::Inverted { triangle: t as u32 });
            }
        }
        let limit = 8 * n as u32 + 64;
        let mut report = RepairReport::default();
        loop {
            report.passes += 1;
            let mut overflow = false;
            for t in 0..tri.len() as u32 {
                for m in 0..3 {
                    if he(t, m) > adj[t as usize][m] {
                        continue;
                    }
                    let mut depth = 0usize;
                    let mut next = Some(he(t, m));
                    while let Some(h) = next {
                        let (t, m) = (h / 3, (h % 3) as usize);
                        if try_flip(bx, x, y, tri, adj, cell_tri, t, m) {
                            report.flips += 1;
                            if report.flips > limit {
                                return Err(MeshError::FlipLimit {
                                    flips: report.flips,
                                });
                            }
                            let u = adj[t as usize][1] / 3;
                            for h in [he(t, 0), he(t, 2), he(u, 0), he(u, 1)] {
                                if depth < stack.len() {
                                    stack[depth] = h;
                                    depth += 1;
                                } else {
                                    overflow = true;
                                }
                            }
                        }
                        next = if depth > 0 {
                            depth -= 1;
                            Some(stack[depth])
                        } else {
                            None
                        };
                    }
                }
            }
            if !overflow {
                return Ok(report);
            }
        }
    }
}

/// Flips edge `m` of `t` if it is not locally Delaunay; returns whether it did.
#[allow(clippy::too_many_arguments)]
#[inline]
fn try_flip(
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    tri: &mut [[u32; 3]],
    adj: &mut [[u32; 3]],
    cell_tri: &mut [u32],
    t: u32,
    m: usize,
) -> bool {
    let v = tri[t as usize];
    let h = adj[t as usize][m];
    let (u, j) = ((h / 3) as usize, (h % 3) as usize);
    let d = tri[u][(j + 2) % 3];
    let q = [v[m], v[(m + 1) % 3], v[(m + 2) % 3], d];
    if !edge_flips(bx, x, y, q) {
        return false;
    }
    let u = flip(tri, adj, t, m);
    // t = (a, d, c), u = (d, b, c)
    cell_tri[q[0] as usize] = t;
    cell_tri[q[1] as usize] = u;
    cell_tri[q[2] as usize] = t;
    cell_tri[q[3] as usize] = u;
    true
}
