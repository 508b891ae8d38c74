//! Building the periodic triangulation from scratch.
//!
//! The cells and their periodic images in a band of width `margin` around the box
//! are triangulated in the plane (incremental insertion in Hilbert order, walking
//! point location, Lawson flips), inside a far-away super triangle. The planar
//! triangles whose lowest-keyed vertex is an original (unshifted) cell are the torus
//! triangles. Each kept triangle's circumcircle must lie inside the band, where the
//! planar point set equals the periodic one, so its emptiness there proves it is a
//! Delaunay triangle of the torus; if one does not fit, or fewer than `2N` are found,
//! the band is doubled and the build repeated.
//!

use super::delaunay::short;
use super::edit::he;
use super::planar::{Planar, PlanarPoint, count_images, fill_points};
use super::{Buffer, Mesh, NONE};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;
use crate::predicates::Point;

/// Buffer lengths for a [`BuildWorkspace`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BuildSizes {
    /// `PlanarPoint` buffer.
    pub points: usize,
    /// Planar triangle and adjacency buffers (each).
    pub triangles: usize,
    /// Flip stack.
    pub stack: usize,
    /// Half-edge matching buffer.
    pub edges: usize,
}

/// Scratch memory for [`Mesh::build`], lent by the caller.
pub struct BuildWorkspace<'a> {
    points: &'a mut [PlanarPoint],
    tri: &'a mut [[u32; 3]],
    adj: &'a mut [[u32; 3]],
    stack: &'a mut [u32],
    edges: &'a mut [(u64, u32)],
}

impl<'a> BuildWorkspace<'a> {
    /// Sizes for `cells` cells with room for `planar_points` points including
    /// periodic images. A band of two cell spacings needs about
    /// `cells + 8 sqrt(cells)` points for evenly spread cells; `9 * cells` covers a
    /// full 3 x 3 replication. [`Mesh::build`] reports the number it needs when the
    /// workspace is too small.
    pub const fn sizes(cells: usize, planar_points: usize) -> BuildSizes {
        let points = planar_points + 3;
        BuildSizes {
            points,
            triangles: 2 * points,
            stack: points + 8,
            edges: 6 * cells,
        }
    }

    /// Wraps the buffers; their lengths set the capacity (see [`BuildWorkspace::sizes`]).
    pub fn new(
        points: &'a mut [PlanarPoint],
        triangles: &'a mut [[u32; 3]],
        adjacency: &'a mut [[u32; 3]],
        stack: &'a mut [u32],
        edges: &'a mut [(u64, u32)],
    ) -> Self {
        Self {
            points,
            tri: triangles,
            adj: adjacency,
            stack,
            edges,
        }
    }

    fn point_capacity(&self) -> usize {
        let by_tri = self.tri.len().min(self.adj.len()) / 2;
        self.points
            .len()
            .min(by_tri)
            .min(self.stack.len().saturating_sub(8))
    }
}

/// What a build did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BuildReport {
    /// Width of the band of periodic images that sufficed.
    pub margin: f64,
    /// Planar points triangulated, images included.
    pub planar_points: usize,
    /// Builds attempted (the band doubles after each failed one).
    pub attempts: u32,
    /// Flips the torus repair needed after folding (zero unless predicates disagree).
    pub flips_after_fold: u32,
}

enum Attempt {
    WidenMargin,
    Fail(MeshError),
}

impl From<MeshError> for Attempt {
    fn from(e: MeshError) -> Self {
        Attempt::Fail(e)
    }
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// Builds the periodic Delaunay triangulation of the cells at `(x, y)`.
    ///
    /// Positions must be finite and wrapped into the box, and the box of a size the
    /// exact predicates handle ([`MeshError::ScaleOutOfRange`]). Errors name the
    /// problem: coincident cells, a Delaunay edge spanning half the box or more
    /// ([`MeshError::EdgeTooLong`], see [`super::EDGE_LIMIT`]), or a workspace too
    /// small for the images the build needs. On error the mesh is left unbuilt.
    pub fn build(
        &mut self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        ws: &mut BuildWorkspace<'_>,
    ) -> Result<BuildReport, MeshError> {
        self.ready = false;
        self.edited();
        self.check_positions(bx, x, y)?;
        let n = self.cells();
        if ws.edges.len() < 6 * n {
            return Err(MeshError::BufferLength {
                buffer: "build edges",
                expected: 6 * n,
                found: ws.edges.len(),
            });
        }
        let spacing = libm::sqrt(bx.area() / n as f64);
        let max_margin = 2.0 * bx.lx().max(bx.ly());
        // 2.5 spacings hold every circumcircle of a relaxed tissue. A random start's
        // largest empty circles (about 2 sqrt(ln N / pi) spacings across, 4.2 at
        // N = 10^6) stick out of it, and the build then runs twice. Where a band of
        // up to 5 spacings costs at most a tenth of N in images, and the workspace
        // holds them, the first attempt takes it.
        let narrow = (2.5 * spacing).min(max_margin);
        let wide = ((0.025 * libm::sqrt(n as f64)).clamp(2.5, 5.0) * spacing).min(max_margin);
        let fits = |m: f64| count_images(bx, x, y, m) <= ws.point_capacity();
        let mut margin = if wide > narrow && fits(wide) {
            wide
        } else {
            narrow
        };
        let mut attempts = 0;
        loop {
            attempts += 1;
            let needed = count_images(bx, x, y, margin);
            if needed > ws.point_capacity() {
                return Err(MeshError::WorkspaceTooSmall {
                    needed_points: needed,
                    capacity_points: ws.point_capacity(),
                });
            }
            match self.try_build(bx, x, y, ws, margin) {
                Ok(planar_points) => {
                    // The fold checked every triangle, so a complaint here means the
                    // planar and torus predicates disagree.
                    let flips = match self.repair(bx, x, y, ws.stack) {
                        Ok(r) => r.flips,
                        Err(e) => {
                            self.ready = false;
                            return Err(match e {
                                MeshError::Inverted { .. } => MeshError::Degenerate {
                                    reason: "the folded triangulation is inconsistent on the torus",
                                },
                                e => e,
                            });
                        }
                    };
                    return Ok(BuildReport {
                        margin,
                        planar_points,
                        attempts,
                        flips_after_fold: flips,
                    });
                }
                Err(Attempt::WidenMargin) if margin < max_margin => {
                    margin = (2.0 * margin).min(max_margin);
                }
                Err(Attempt::WidenMargin) => {
                    // An empty circle of a periodic set is narrower than the box's
                    // diagonal, so images two boxes wide hold every one: only
                    // inconsistent rounding ends here.
                    return Err(MeshError::Degenerate {
                        reason: "no periodic triangulation found with images two boxes wide",
                    });
                }
                Err(Attempt::Fail(e)) => return Err(e),
            }
        }
    }

    fn try_build(
        &mut self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        ws: &mut BuildWorkspace<'_>,
        margin: f64,
    ) -> Result<usize, Attempt> {
        let count = fill_points(bx, x, y, margin, ws.points);
        let pts = &ws.points[..count];
        let mut planar = Planar {
            pts,
            tri: ws.tri,
            adj: ws.adj,
            ntri: 0,
            lx: bx.lx(),
            ly: bx.ly(),
        };
        planar.triangulate(ws.stack)?;
        let planar_points = count - 3;
        self.fold(bx, &planar, ws.edges, margin)?;
        Ok(planar_points)
    }

    fn fold(
        &mut self,
        bx: &PeriodicBox,
        planar: &Planar<'_>,
        edges: &mut [(u64, u32)],
        margin: f64,
    ) -> Result<(), Attempt> {
        let n = self.cells();
        let (tri, adj, cell_tri) = self.parts_mut();
        let pts = planar.pts;
        let tol = 1e-9 * (bx.lx() + bx.ly());
        let mut kept = 0usize;
        let mut long_edge = None;
        for v in &planar.tri[..planar.ntri] {
            if v.iter().any(|&i| i < 3) {
                continue;
            }
            let base = planar.lowest(v);
            if pts[base].kx != 0 || pts[base].ky != 0 {
                continue;
            }
            let q = [
                planar.frame(base, v[0] as usize),
                planar.frame(base, v[1] as usize),
                planar.frame(base, v[2] as usize),
            ];
            let (c, r) = circumcircle(q);
            let centre = Point::new(pts[base].x, pts[base].y) + c;
            let inside = centre.x - r > -margin + tol
                && centre.x + r < bx.lx() + margin - tol
                && centre.y - r > -margin + tol
                && centre.y + r < bx.ly() + margin - tol;
            if !inside {
                return Err(Attempt::WidenMargin);
            }
            if kept == 2 * n {
                return Err(Attempt::Fail(MeshError::Degenerate {
                    reason: "folded triangulation has more than 2N triangles",
                }));
            }
            let cells = [
                pts[v[0] as usize].cell,
                pts[v[1] as usize].cell,
                pts[v[2] as usize].cell,
            ];
            for m in 0..3 {
                let (p, r) = (q[m], q[(m + 1) % 3]);
                if long_edge.is_none() && !short(bx, r - p) {
                    long_edge = Some((cells[m], cells[(m + 1) % 3]));
                }
            }
            tri[kept] = cells;
            kept += 1;
        }
        if kept < 2 * n {
            return Err(Attempt::WidenMargin);
        }
        if let Some((a, b)) = long_edge {
            return Err(Attempt::Fail(MeshError::EdgeTooLong { a, b }));
        }
        // Slots in the order of each triangle's lowest cell: the planar build's
        // flips leave its slots scattered over the box, and a kernel over
        // triangles in slot order then gathers its cells from everywhere. With
        // cells numbered along a curve, ordered slots touch the cells in order,
        // and contiguous ranges of slots are compact patches of the tissue (what
        // a step split over threads needs, `crate::parallel`). Sorted through the
        // edge scratch, 6N long: keys in its first 2N, the triangles' copies next.
        let (keys, copies) = edges[..4 * n].split_at_mut(2 * n);
        for (t, v) in tri.iter().enumerate() {
            let low = v[0].min(v[1]).min(v[2]);
            keys[t] = (u64::from(low) << 32 | t as u64, t as u32);
        }
        keys.sort_unstable_by_key(|e| e.0);
        for (k, c) in keys.iter().zip(copies.iter_mut()) {
            let v = tri[k.1 as usize];
            *c = (u64::from(v[0]) | u64::from(v[1]) << 32, v[2]);
        }
        for (v, c) in tri.iter_mut().zip(copies.iter()) {
            *v = [c.0 as u32, (c.0 >> 32) as u32, c.1];
        }
        // Twins: sort directed edges by (from, to), then look up (to, from).
        let edges = &mut edges[..6 * n];
        for (t, v) in tri.iter().enumerate() {
            for m in 0..3 {
                let key = ((v[m] as u64) << 32) | v[(m + 1) % 3] as u64;
                edges[3 * t + m] = (key, he(t as u32, m));
            }
        }
        edges.sort_unstable_by_key(|e| e.0);
        if edges.windows(2).any(|w| w[0].0 == w[1].0) {
            return Err(Attempt::Fail(MeshError::Degenerate {
                reason: "folded triangulation repeats an edge",
            }));
        }
        for &(key, h) in edges.iter() {
            let twin_key = key.rotate_right(32);
            let Ok(i) = edges.binary_search_by_key(&twin_key, |e| e.0) else {
                return Err(Attempt::Fail(MeshError::Degenerate {
                    reason: "folded triangulation has an unmatched edge",
                }));
            };
            adj[(h / 3) as usize][(h % 3) as usize] = edges[i].1;
        }
        cell_tri.fill(NONE);
        for (t, v) in tri.iter().enumerate() {
            for &c in v {
                cell_tri[c as usize] = t as u32;
            }
        }
        if cell_tri.contains(&NONE) {
            return Err(Attempt::Fail(MeshError::Degenerate {
                reason: "a cell is missing from the folded triangulation",
            }));
        }
        self.ready = true;
        Ok(())
    }
}

/// Circumcentre (in the frame of `q`) and radius.
fn circumcircle(q: [Point; 3]) -> (Point, f64) {
    let (a, b) = (q[1] - q[0], q[2] - q[0]);
    // glam's `perp_dot` and `length_squared` are the terms written out before, in the
    // same order (`a.x b.y - a.y b.x`, `x x + y y`), so the build keeps its bits.
    let d = 2.0 * a.perp_dot(b);
    let (aa, bb) = (a.length_squared(), b.length_squared());
    let c = Point::new(b.y * aa - a.y * bb, a.x * bb - b.x * aa) / d;
    (q[0] + c, c.length())
}
