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
//! All predicates on real points are evaluated in the same frames as on the torus
//! (see [`crate::predicates`]): coordinates relative to the lowest-keyed point, the
//! shift by whole boxes applied as one rounded addition. Every periodic copy of a
//! configuration is therefore decided identically, ties included, and the folded
//! triangulation is exactly the one `repair` maintains.

use super::flip::{flip, he};
use super::{Buffer, Mesh, NONE, short};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;
use crate::predicates::{in_circle, orient};

/// One point of the planar build: a cell shifted by whole boxes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlanarPoint {
    x: f64,
    y: f64,
    cell: u32,
    kx: i8,
    ky: i8,
    hilbert: u32,
}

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
        self.set_ready(false);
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
        let mut margin = (2.5 * spacing).min(max_margin);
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
                            self.set_ready(false);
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
            let (cx, cy, r) = circumcircle(q);
            let (ox, oy) = (pts[base].x, pts[base].y);
            let inside = ox + cx - r > -margin + tol
                && ox + cx + r < bx.lx() + margin - tol
                && oy + cy - r > -margin + tol
                && oy + cy + r < bx.ly() + margin - tol;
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
                if long_edge.is_none() && !short(bx, (r.0 - p.0, r.1 - p.1)) {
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
        self.set_ready(true);
        Ok(())
    }
}

/// Circumcentre relative to `q[0]`, and radius.
fn circumcircle(q: [(f64, f64); 3]) -> (f64, f64, f64) {
    let a = (q[1].0 - q[0].0, q[1].1 - q[0].1);
    let b = (q[2].0 - q[0].0, q[2].1 - q[0].1);
    let d = 2.0 * (a.0 * b.1 - a.1 * b.0);
    let aa = a.0 * a.0 + a.1 * a.1;
    let bb = b.0 * b.0 + b.1 * b.1;
    let cx = (b.1 * aa - a.1 * bb) / d;
    let cy = (a.0 * bb - b.0 * aa) / d;
    (q[0].0 + cx, q[0].1 + cy, libm::sqrt(cx * cx + cy * cy))
}

const SHIFTS: core::ops::RangeInclusive<i8> = -2..=2;

fn in_band(v: f64, l: f64, margin: f64) -> bool {
    v >= -margin && v < l + margin
}

fn count_images(bx: &PeriodicBox, x: &[f64], y: &[f64], margin: f64) -> usize {
    let count1 = |v: f64, l: f64| {
        SHIFTS
            .filter(|&k| in_band(v + k as f64 * l, l, margin))
            .count()
    };
    x.iter()
        .zip(y)
        .map(|(&xi, &yi)| count1(xi, bx.lx()) * count1(yi, bx.ly()))
        .sum::<usize>()
        + 3
}

/// Writes the super triangle (indices 0..3) and every image in the band, sorted
/// along a Hilbert curve; returns the number of points.
fn fill_points(
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    margin: f64,
    out: &mut [PlanarPoint],
) -> usize {
    let (lx, ly) = (bx.lx(), bx.ly());
    let w = lx.max(ly) + 2.0 * margin;
    let (cx, cy) = (0.5 * lx, 0.5 * ly);
    let r = 64.0 * w;
    let corners = [
        (cx - 2.0 * r, cy - r),
        (cx + 2.0 * r, cy - r),
        (cx, cy + 2.0 * r),
    ];
    for (o, &(px, py)) in out.iter_mut().zip(&corners) {
        *o = PlanarPoint {
            x: px,
            y: py,
            cell: NONE,
            ..PlanarPoint::default()
        };
    }
    let scale_x = 65535.0 / (lx + 2.0 * margin);
    let scale_y = 65535.0 / (ly + 2.0 * margin);
    let mut k = 3;
    for (i, (&xi, &yi)) in x.iter().zip(y).enumerate() {
        for kx in SHIFTS {
            let ax = xi + kx as f64 * lx;
            if !in_band(ax, lx, margin) {
                continue;
            }
            for ky in SHIFTS {
                let ay = yi + ky as f64 * ly;
                if !in_band(ay, ly, margin) {
                    continue;
                }
                let hx = ((ax + margin) * scale_x) as u32;
                let hy = ((ay + margin) * scale_y) as u32;
                out[k] = PlanarPoint {
                    x: xi,
                    y: yi,
                    cell: i as u32,
                    kx,
                    ky,
                    hilbert: hilbert(hx.min(65535), hy.min(65535)),
                };
                k += 1;
            }
        }
    }
    out[3..k].sort_unstable_by_key(|p| (p.hilbert, p.cell, p.kx, p.ky));
    k
}

/// Position of the point `(x, y)` (wrapped into the box) along a Hilbert curve
/// through a 2^16 x 2^16 grid over the box. Sorting cells by it before building
/// keeps neighbours close in memory, which the kernels' gathers reward at large N.
pub fn hilbert_key(bx: &PeriodicBox, x: f64, y: f64) -> u32 {
    let hx = ((x / bx.lx() * 65536.0) as u32).min(65535);
    let hy = ((y / bx.ly() * 65536.0) as u32).min(65535);
    hilbert(hx, hy)
}

/// Index of `(x, y)` along a Hilbert curve on a 2^16 x 2^16 grid.
fn hilbert(mut x: u32, mut y: u32) -> u32 {
    const N: u32 = 1 << 16;
    let mut d: u64 = 0;
    let mut s = N / 2;
    while s > 0 {
        let rx = u32::from(x & s != 0);
        let ry = u32::from(y & s != 0);
        d += u64::from(s) * u64::from(s) * u64::from((3 * rx) ^ ry);
        if ry == 0 {
            if rx == 1 {
                x = N - 1 - x;
                y = N - 1 - y;
            }
            core::mem::swap(&mut x, &mut y);
        }
        s /= 2;
    }
    d as u32
}

enum Location {
    Inside(u32),
    OnEdge(u32, usize),
}

/// The planar triangulation under construction.
struct Planar<'w> {
    pts: &'w [PlanarPoint],
    tri: &'w mut [[u32; 3]],
    adj: &'w mut [[u32; 3]],
    ntri: usize,
    lx: f64,
    ly: f64,
}

impl Planar<'_> {
    fn key(&self, i: usize) -> u64 {
        let p = &self.pts[i];
        ((p.cell as u64) << 16) | (((p.kx as i16 + 128) as u64) << 8) | (p.ky as i16 + 128) as u64
    }

    fn lowest(&self, v: &[u32; 3]) -> usize {
        let mut best = v[0] as usize;
        for &i in &v[1..] {
            if self.key(i as usize) < self.key(best) {
                best = i as usize;
            }
        }
        best
    }

    /// Coordinates of point `v` relative to point `base`, computed from the wrapped
    /// positions exactly as the torus computes a minimum image.
    fn frame(&self, base: usize, v: usize) -> (f64, f64) {
        let (b, p) = (&self.pts[base], &self.pts[v]);
        let dkx = (p.kx - b.kx) as f64;
        let dky = (p.ky - b.ky) as f64;
        let dx = p.x - b.x;
        let dy = p.y - b.y;
        (
            if dkx == 0.0 { dx } else { dx + dkx * self.lx },
            if dky == 0.0 { dy } else { dy + dky * self.ly },
        )
    }

    fn absolute(&self, i: usize) -> (f64, f64) {
        let p = &self.pts[i];
        if i < 3 {
            (p.x, p.y)
        } else {
            (p.x + p.kx as f64 * self.lx, p.y + p.ky as f64 * self.ly)
        }
    }

    fn orient(&self, a: usize, b: usize, c: usize) -> f64 {
        if a < 3 || b < 3 || c < 3 {
            return orient(self.absolute(a), self.absolute(b), self.absolute(c));
        }
        let base = self.lowest(&[a as u32, b as u32, c as u32]);
        orient(
            self.frame(base, a),
            self.frame(base, b),
            self.frame(base, c),
        )
    }

    /// Whether edge `a -> b` (apex `c` on its left, `d` on its right) should flip.
    fn flips(&self, a: usize, b: usize, c: usize, d: usize) -> bool {
        if a < 3 || b < 3 || c < 3 || d < 3 {
            let det = robust::incircle(
                coord(self.absolute(a)),
                coord(self.absolute(b)),
                coord(self.absolute(c)),
                coord(self.absolute(d)),
            );
            return det > 0.0;
        }
        // The quadrilateral's frame, as on the torus (`edge_flips`).
        let base = [b, c, d]
            .into_iter()
            .fold(a, |m, i| if self.key(i) < self.key(m) { i } else { m });
        in_circle(
            [
                self.frame(base, a),
                self.frame(base, b),
                self.frame(base, c),
                self.frame(base, d),
            ],
            [self.key(a), self.key(b), self.key(c), self.key(d)],
        )
    }

    fn triangulate(&mut self, stack: &mut [u32]) -> Result<(), Attempt> {
        self.tri[0] = [0, 1, 2];
        self.adj[0] = [NONE; 3];
        self.ntri = 1;
        let mut last = 0u32;
        for p in 3..self.pts.len() {
            let loc = self.locate(p, last)?;
            let depth = match loc {
                Location::Inside(t) => self.split_triangle(t, p as u32, stack),
                Location::OnEdge(t, m) => self.split_edge(t, m, p as u32, stack)?,
            };
            last = stack[0];
            self.legalize(stack, depth)?;
        }
        Ok(())
    }

    fn locate(&self, p: usize, start: u32) -> Result<Location, Attempt> {
        let limit = 4 * self.ntri + 16;
        let mut t = start;
        let mut steps = 0usize;
        'walk: while steps < limit {
            steps += 1;
            let v = self.tri[t as usize];
            for r in 0..3 {
                // Rotating the first edge tested keeps degenerate walks from cycling.
                let m = (r + steps) % 3;
                if self.orient(v[m] as usize, v[(m + 1) % 3] as usize, p) < 0.0 {
                    let h = self.adj[t as usize][m];
                    if h == NONE {
                        break 'walk;
                    }
                    t = h / 3;
                    continue 'walk;
                }
            }
            return self.classify(t, p);
        }
        // The walk failed (inconsistent rounding in a near-degenerate set): scan.
        for t in 0..self.ntri as u32 {
            let v = self.tri[t as usize];
            if (0..3).all(|m| self.orient(v[m] as usize, v[(m + 1) % 3] as usize, p) >= 0.0) {
                return self.classify(t, p);
            }
        }
        Err(Attempt::Fail(MeshError::Degenerate {
            reason: "point location failed",
        }))
    }

    fn classify(&self, t: u32, p: usize) -> Result<Location, Attempt> {
        let v = self.tri[t as usize];
        let zero: [bool; 3] =
            core::array::from_fn(|m| self.orient(v[m] as usize, v[(m + 1) % 3] as usize, p) == 0.0);
        match zero.iter().filter(|&&z| z).count() {
            0 => Ok(Location::Inside(t)),
            1 => Ok(Location::OnEdge(
                t,
                zero.iter().position(|&z| z).unwrap_or(0),
            )),
            _ => {
                // On two edge lines: p coincides with their common vertex.
                let m = if zero[0] && zero[1] {
                    1
                } else if zero[1] && zero[2] {
                    2
                } else {
                    0
                };
                Err(Attempt::Fail(MeshError::Duplicate {
                    a: self.pts[v[m] as usize].cell,
                    b: self.pts[p].cell,
                }))
            }
        }
    }

    fn new_triangle(&mut self) -> u32 {
        self.ntri += 1;
        (self.ntri - 1) as u32
    }

    fn link(&mut self, h: u32, target: u32) {
        if h != NONE {
            self.adj[(h / 3) as usize][(h % 3) as usize] = target;
        }
    }

    /// Splits triangle `t` at `p` into three triangles, each `(edge, p)`; pushes them
    /// and returns the stack depth.
    fn split_triangle(&mut self, t: u32, p: u32, stack: &mut [u32]) -> usize {
        let [v0, v1, v2] = self.tri[t as usize];
        let [o0, o1, o2] = self.adj[t as usize];
        let t1 = self.new_triangle();
        let t2 = self.new_triangle();
        self.tri[t as usize] = [v0, v1, p];
        self.tri[t1 as usize] = [v1, v2, p];
        self.tri[t2 as usize] = [v2, v0, p];
        self.adj[t as usize] = [o0, he(t1, 2), he(t2, 1)];
        self.adj[t1 as usize] = [o1, he(t2, 2), he(t, 1)];
        self.adj[t2 as usize] = [o2, he(t, 2), he(t1, 1)];
        self.link(o0, he(t, 0));
        self.link(o1, he(t1, 0));
        self.link(o2, he(t2, 0));
        stack[..3].copy_from_slice(&[t, t1, t2]);
        3
    }

    /// Splits edge `m` of `t` (and the triangle across it) at `p`, on that edge;
    /// pushes the four triangles and returns the stack depth.
    fn split_edge(
        &mut self,
        t: u32,
        m: usize,
        p: u32,
        stack: &mut [u32],
    ) -> Result<usize, Attempt> {
        let ti = t as usize;
        let (a, b, c) = (
            self.tri[ti][m],
            self.tri[ti][(m + 1) % 3],
            self.tri[ti][(m + 2) % 3],
        );
        let h = self.adj[ti][m];
        if h == NONE {
            return Err(Attempt::Fail(MeshError::Degenerate {
                reason: "point on the outer boundary",
            }));
        }
        let (u, j) = (h / 3, (h % 3) as usize);
        let ui = u as usize;
        let d = self.tri[ui][(j + 2) % 3];
        let (t_bc, t_ca) = (self.adj[ti][(m + 1) % 3], self.adj[ti][(m + 2) % 3]);
        let (u_ad, u_db) = (self.adj[ui][(j + 1) % 3], self.adj[ui][(j + 2) % 3]);
        let tb = self.new_triangle();
        let td = self.new_triangle();
        // t: (c, a, p), tb: (b, c, p), u: (a, d, p), td: (d, b, p).
        self.tri[ti] = [c, a, p];
        self.tri[tb as usize] = [b, c, p];
        self.tri[ui] = [a, d, p];
        self.tri[td as usize] = [d, b, p];
        self.adj[ti] = [t_ca, he(u, 2), he(tb, 1)];
        self.adj[tb as usize] = [t_bc, he(t, 2), he(td, 1)];
        self.adj[ui] = [u_ad, he(td, 2), he(t, 1)];
        self.adj[td as usize] = [u_db, he(tb, 2), he(u, 1)];
        self.link(t_ca, he(t, 0));
        self.link(t_bc, he(tb, 0));
        self.link(u_ad, he(u, 0));
        self.link(u_db, he(td, 0));
        stack[..4].copy_from_slice(&[t, tb, u, td]);
        Ok(4)
    }

    /// Lawson flips around the point just inserted. The stack holds triangles whose
    /// last vertex is that point and whose edge 0 is to be tested.
    fn legalize(&mut self, stack: &mut [u32], mut depth: usize) -> Result<(), Attempt> {
        let cap = stack.len();
        while depth > 0 {
            depth -= 1;
            let t = stack[depth];
            let [a, b, p] = self.tri[t as usize];
            let h = self.adj[t as usize][0];
            if h == NONE {
                continue;
            }
            let (u, j) = ((h / 3) as usize, (h % 3) as usize);
            let d = self.tri[u][(j + 2) % 3];
            if self.flips(a as usize, b as usize, p as usize, d as usize) {
                let u = flip(self.tri, self.adj, t, 0);
                if depth + 2 > cap {
                    return Err(Attempt::Fail(MeshError::Degenerate {
                        reason: "flip stack overflow",
                    }));
                }
                stack[depth] = t;
                stack[depth + 1] = u;
                depth += 2;
            }
        }
        Ok(())
    }
}

fn coord(p: (f64, f64)) -> robust::Coord<f64> {
    robust::Coord { x: p.0, y: p.1 }
}
