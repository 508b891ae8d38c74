//! The planar Delaunay triangulation of the cells and their periodic images, inside
//! a far-away super triangle: incremental insertion in Hilbert order, walking point
//! location, Lawson flips around each new point.
//!
//! All predicates on real points are evaluated in the same frames as on the torus
//! (see [`crate::predicates`]): coordinates relative to the lowest-keyed point, the
//! shift by whole boxes applied as one rounded addition. Every periodic copy of a
//! configuration is therefore decided identically, ties included, and the folded
//! triangulation is exactly the one `repair` maintains.

use super::NONE;
use super::edit::{flip, he, link};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;
use crate::predicates::{Point, in_circle, in_circle_det, orient};

/// One point of the planar build: a cell shifted by whole boxes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlanarPoint {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) cell: u32,
    pub(super) kx: i8,
    pub(super) ky: i8,
    hilbert: u32,
}

const SHIFTS: core::ops::RangeInclusive<i8> = -2..=2;

fn in_band(v: f64, l: f64, margin: f64) -> bool {
    v >= -margin && v < l + margin
}

pub(super) fn count_images(bx: &PeriodicBox, x: &[f64], y: &[f64], margin: f64) -> usize {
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
pub(super) fn fill_points(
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
pub(super) struct Planar<'w> {
    pub pts: &'w [PlanarPoint],
    pub tri: &'w mut [[u32; 3]],
    pub adj: &'w mut [[u32; 3]],
    pub ntri: usize,
    pub lx: f64,
    pub ly: f64,
}

impl Planar<'_> {
    fn key(&self, i: usize) -> u64 {
        let p = &self.pts[i];
        ((p.cell as u64) << 16) | (((p.kx as i16 + 128) as u64) << 8) | (p.ky as i16 + 128) as u64
    }

    pub fn lowest(&self, v: &[u32; 3]) -> usize {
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
    pub fn frame(&self, base: usize, v: usize) -> Point {
        let (b, p) = (&self.pts[base], &self.pts[v]);
        let dkx = (p.kx - b.kx) as f64;
        let dky = (p.ky - b.ky) as f64;
        let dx = p.x - b.x;
        let dy = p.y - b.y;
        Point::new(
            if dkx == 0.0 { dx } else { dx + dkx * self.lx },
            if dky == 0.0 { dy } else { dy + dky * self.ly },
        )
    }

    fn absolute(&self, i: usize) -> Point {
        let p = &self.pts[i];
        if i < 3 {
            Point::new(p.x, p.y)
        } else {
            Point::new(p.x + p.kx as f64 * self.lx, p.y + p.ky as f64 * self.ly)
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
            return in_circle_det([
                self.absolute(a),
                self.absolute(b),
                self.absolute(c),
                self.absolute(d),
            ]) > 0.0;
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

    pub fn triangulate(&mut self, stack: &mut [u32]) -> Result<(), MeshError> {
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

    fn locate(&self, p: usize, start: u32) -> Result<Location, MeshError> {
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
        Err(MeshError::Degenerate {
            reason: "point location failed",
        })
    }

    fn classify(&self, t: u32, p: usize) -> Result<Location, MeshError> {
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
                Err(MeshError::Duplicate {
                    a: self.pts[v[m] as usize].cell,
                    b: self.pts[p].cell,
                })
            }
        }
    }

    fn new_triangle(&mut self) -> u32 {
        self.ntri += 1;
        (self.ntri - 1) as u32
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
        link(self.adj, o0, he(t, 0));
        link(self.adj, o1, he(t1, 0));
        link(self.adj, o2, he(t2, 0));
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
    ) -> Result<usize, MeshError> {
        let ti = t as usize;
        let (a, b, c) = (
            self.tri[ti][m],
            self.tri[ti][(m + 1) % 3],
            self.tri[ti][(m + 2) % 3],
        );
        let h = self.adj[ti][m];
        if h == NONE {
            return Err(MeshError::Degenerate {
                reason: "point on the outer boundary",
            });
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
        link(self.adj, t_ca, he(t, 0));
        link(self.adj, t_bc, he(tb, 0));
        link(self.adj, u_ad, he(u, 0));
        link(self.adj, u_db, he(td, 0));
        stack[..4].copy_from_slice(&[t, tb, u, td]);
        Ok(4)
    }

    /// Lawson flips around the point just inserted. The stack holds triangles whose
    /// last vertex is that point and whose edge 0 is to be tested.
    ///
    /// Not the torus's driver (`delaunay::Lawson`), whose cascade suits a mesh where
    /// any edge may have gone bad: that one re-tests all four edges of each flipped
    /// quadrilateral, keeps `cell_triangle` and a flip budget, and survives a full
    /// stack by sweeping again. Here only the link of the new point can be illegal
    /// (the edges at it are Delaunay by construction), so two edges per flip suffice;
    /// there is an outer boundary (`NONE`); the super triangle's predicates use
    /// absolute coordinates; and no sweep could recover a skipped test, so a full
    /// stack is an error. Testing the two extra edges would cost time and, under
    /// frame rounding, could change which flips are made.
    fn legalize(&mut self, stack: &mut [u32], mut depth: usize) -> Result<(), MeshError> {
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
                    return Err(MeshError::Degenerate {
                        reason: "flip stack overflow",
                    });
                }
                stack[depth] = t;
                stack[depth + 1] = u;
                depth += 2;
            }
        }
        Ok(())
    }
}
