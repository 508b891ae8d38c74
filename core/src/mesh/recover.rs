//! Local recovery after a move inverted triangles: each inverted triangle's
//! neighbourhood is triangulated afresh, instead of the whole mesh.
//!
//! The patch around an inverted triangle is the union of the stars of its cells.
//! Its boundary is a cycle of edges (whose outer triangles may be inverted too,
//! until their own patches are mended), and its
//! interior cells are the patch's vertices off that cycle. The patch is
//! triangulated again at the new positions: the boundary polygon by ear clipping,
//! then each interior cell inserted into the triangle holding it. The new triangles
//! are as many as the old (a disk with `b` boundary and `i` interior vertices has
//! `b + 2 i - 2`), so they take the patch's storage slots and nothing else changes.
//!
//! The result is accepted only if every new triangle passes the mesh's own exact
//! orientation check ([`Mesh::check_triangles`]' test, in its frames). That check is
//! the whole proof of validity: a closed triangulation of the torus whose triangles
//! are all positively oriented covers it `k` times, where `k` is its total area over
//! the box's, and replacing a patch by another triangulation of the same boundary
//! keeps the total area. So the mesh covers the box once, as before, even when ear
//! clipping worked on a polygon that is not simple. A patch that cannot be
//! triangulated (its boundary pinches, it has holes, an interior cell lies outside
//! it) grows by one ring of cells and tries again; past a few rings, or beyond the
//! fixed capacities below, recovery gives up and the caller rebuilds.
//!
//! The mesh is then a valid triangulation, not a Delaunay one: the Lawson flips
//! that follow every move make it Delaunay.

use heapless::Vec;

use super::delaunay::{rel, triangle_orient};
use super::edit::he;
use super::{Buffer, Mesh};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;
use crate::predicates::{Point, orient};

/// Most interior cells in one patch (three, then one ring more at each growth).
const MAX_INTERIOR: usize = 64;
/// Most boundary cells in one patch.
const MAX_BOUNDARY: usize = 64;
/// Most triangles in one patch: `b + 2 i - 2`.
const MAX_TRIANGLES: usize = MAX_BOUNDARY + 2 * MAX_INTERIOR;
/// Rings added around an inverted triangle before giving up.
const MAX_GROWTH: usize = 3;

/// Why one attempt at a patch failed.
enum Attempt {
    /// The patch is not a disk, or an interior cell lies outside it: a larger patch
    /// may do.
    Grow,
    /// Capacity exceeded, or the patch wraps around the box: rebuild.
    GiveUp,
}

/// One patch: its cells (boundary cycle first, counter-clockwise, then interior),
/// their coordinates relative to the first interior cell, its storage slots, and the
/// outer half-edge beyond each boundary edge (`outer[k]` lies across the edge from
/// cell `k` to cell `k + 1` of the cycle).
struct Patch {
    cells: Vec<u32, { MAX_BOUNDARY + MAX_INTERIOR }>,
    points: Vec<Point, { MAX_BOUNDARY + MAX_INTERIOR }>,
    boundary: usize,
    slots: Vec<u32, MAX_TRIANGLES>,
    outer: Vec<u32, MAX_BOUNDARY>,
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// Makes the mesh a valid triangulation again after a move inverted triangles,
    /// by triangulating a small patch around each inverted one afresh; returns the
    /// number of patches. The mesh is then valid but not Delaunay:
    /// [`Mesh::repair`] or [`crate::update::update`] flips it Delaunay. Only
    /// triangles `suspect` picks are checked (a triangle it leaves out must be
    /// certainly positively oriented); `|_| true` checks all.
    ///
    /// The cost grows with the number of inverted triangles, not with the number of
    /// cells (apart from the scan `suspect` filters). Returns
    /// [`MeshError::Inverted`] when a patch cannot be recovered (a patch wider than
    /// a few rings of cells, or one that wraps around a small box): the caller must
    /// then rebuild, since the mesh may hold triangles still inverted (and, where
    /// one of those bordered a mended patch, a cell with a fan of two).
    ///
    /// ```
    /// use confluent_core::mesh::{BuildWorkspace, Mesh, MeshLayout, PlanarPoint};
    /// use confluent_core::PeriodicBox;
    ///
    /// // A 10 x 10 square lattice, perturbed a little; then one cell jumps across
    /// // its neighbour.
    /// let n = 100;
    /// let bx = PeriodicBox::new(10.0, 10.0).unwrap();
    /// let x: Vec<f64> = (0..n).map(|k| (k % 10) as f64 + 0.5 + 0.013 * (k % 7) as f64).collect();
    /// let mut y: Vec<f64> = (0..n).map(|k| (k / 10) as f64 + 0.5 + 0.011 * (k % 5) as f64).collect();
    /// let l = MeshLayout::for_cells(n);
    /// let mut mesh =
    ///     Mesh::new(n, vec![[0; 3]; l.triangles], vec![[0; 3]; l.triangles], vec![0; n]).unwrap();
    /// let s = BuildWorkspace::sizes(n, 9 * n);
    /// let (mut p, mut t, mut a) =
    ///     (vec![PlanarPoint::default(); s.points], vec![[0; 3]; s.triangles], vec![[0; 3]; s.triangles]);
    /// let (mut st, mut e) = (vec![0; s.stack], vec![(0, 0); s.edges]);
    /// mesh.build(&bx, &x, &y, &mut BuildWorkspace::new(&mut p, &mut t, &mut a, &mut st, &mut e))
    ///     .unwrap();
    /// y[55] += 1.3;
    /// assert!(mesh.repair(&bx, &x, &y, &mut vec![0; 3 * n]).is_err());
    /// assert_eq!(mesh.recover(&bx, &x, &y, |_| true), Ok(1));
    /// mesh.repair(&bx, &x, &y, &mut vec![0; 3 * n]).unwrap();
    /// mesh.validate(&bx, &x, &y).unwrap();
    /// ```
    pub fn recover(
        &mut self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        mut suspect: impl FnMut(usize) -> bool,
    ) -> Result<u32, MeshError> {
        self.check_built()?;
        self.check_positions(bx, x, y)?;
        // Past this many patches a rebuild is the cheaper repair.
        let limit = self.cells / 8 + 4;
        let mut patches = 0;
        for t in 0..self.tri.as_ref().len() {
            if !suspect(t) {
                continue;
            }
            // A slot an earlier patch rewrote holds a checked triangle.
            let (o, ok) = triangle_orient(bx, x, y, self.tri.as_ref()[t]);
            if ok && o > 0.0 {
                continue;
            }
            patches += 1;
            self.edited();
            if patches > limit || !self.recover_around(bx, x, y, t as u32) {
                return Err(MeshError::Inverted { triangle: t as u32 });
            }
        }
        Ok(patches as u32)
    }

    /// Retriangulates the patch around triangle `t`, growing it ring by ring.
    fn recover_around(&mut self, bx: &PeriodicBox, x: &[f64], y: &[f64], t: u32) -> bool {
        let mut seeds: Vec<u32, MAX_INTERIOR> = Vec::new();
        for &v in &self.tri.as_ref()[t as usize] {
            let _ = seeds.push(v);
        }
        for _ in 0..=MAX_GROWTH {
            let attempt = self
                .patch(bx, x, y, &seeds)
                .and_then(|patch| self.retriangulate(bx, x, y, &patch));
            match attempt {
                Ok(()) => return true,
                Err(Attempt::GiveUp) => return false,
                Err(Attempt::Grow) => match self.ring(&seeds) {
                    Some(ring) => seeds = ring,
                    None => return false,
                },
            }
        }
        false
    }

    /// The seeds and every cell sharing a triangle with one.
    fn ring(&self, seeds: &[u32]) -> Option<Vec<u32, MAX_INTERIOR>> {
        let mut ring = Vec::new();
        for &c in seeds {
            for (s, _) in self.fan(c) {
                for &v in &self.tri.as_ref()[s as usize] {
                    if !ring.contains(&v) {
                        ring.push(v).ok()?;
                    }
                }
            }
        }
        Some(ring)
    }

    /// The patch made of the stars of `seeds`.
    fn patch(
        &self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        seeds: &[u32],
    ) -> Result<Patch, Attempt> {
        let (tri, adj) = (self.tri.as_ref(), self.adj.as_ref());
        let mut slots: Vec<u32, MAX_TRIANGLES> = Vec::new();
        for &c in seeds {
            for (s, _) in self.fan(c) {
                if !slots.contains(&s) {
                    slots.push(s).map_err(|_| Attempt::GiveUp)?;
                }
            }
        }
        slots.sort_unstable();
        let inside = |h: u32| slots.binary_search(&(h / 3)).is_ok();
        // Boundary edges as (from, to, outer half-edge), in any order.
        let mut edges: Vec<(u32, u32, u32), MAX_BOUNDARY> = Vec::new();
        for &s in &slots {
            for m in 0..3 {
                let h = adj[s as usize][m];
                if !inside(h) {
                    let v = tri[s as usize];
                    edges
                        .push((v[m], v[(m + 1) % 3], h))
                        .map_err(|_| Attempt::GiveUp)?;
                }
            }
        }
        if edges.len() < 3 {
            return Err(Attempt::GiveUp);
        }
        // Chain them into one cycle; a cell with two outgoing edges is a pinch, a
        // cycle that closes early means the patch has a hole.
        let mut patch = Patch {
            cells: Vec::new(),
            points: Vec::new(),
            boundary: edges.len(),
            slots,
            outer: Vec::new(),
        };
        let mut k = 0;
        for _ in 0..edges.len() {
            let (from, to, h) = edges[k];
            if patch.cells.contains(&from) {
                return Err(Attempt::Grow);
            }
            let _ = patch.cells.push(from);
            let _ = patch.outer.push(h);
            let mut next = edges.iter().enumerate().filter(|(_, e)| e.0 == to);
            k = match (next.next(), next.next()) {
                (Some((j, _)), None) => j,
                _ => return Err(Attempt::Grow),
            };
        }
        if k != 0 {
            return Err(Attempt::Grow);
        }
        for &s in &patch.slots {
            for &v in &tri[s as usize] {
                if !patch.cells.contains(&v) {
                    patch.cells.push(v).map_err(|_| Attempt::GiveUp)?;
                }
            }
        }
        let interior = patch.cells.len() - patch.boundary;
        if interior == 0 || patch.slots.len() != patch.boundary + 2 * interior - 2 {
            return Err(Attempt::Grow);
        }
        // Coordinates relative to one interior cell. Per-edge minimum images must
        // agree with these, or the patch wraps around the box.
        let base = patch.cells[patch.boundary];
        for &v in &patch.cells {
            let _ = patch.points.push(rel(bx, x, y, base, v));
        }
        let at = |v: u32| patch.points[patch.cells.iter().position(|&c| c == v).unwrap_or(0)];
        for &s in &patch.slots {
            let v = tri[s as usize];
            for m in 0..3 {
                let (a, b) = (v[m], v[(m + 1) % 3]);
                let d = rel(bx, x, y, a, b) - (at(b) - at(a));
                if d.x.abs() > 0.25 * bx.lx() || d.y.abs() > 0.25 * bx.ly() {
                    return Err(Attempt::GiveUp);
                }
            }
        }
        Ok(patch)
    }

    /// Triangulates `patch` afresh and writes it into its slots, or leaves the mesh
    /// unchanged.
    fn retriangulate(
        &mut self,
        bx: &PeriodicBox,
        x: &[f64],
        y: &[f64],
        patch: &Patch,
    ) -> Result<(), Attempt> {
        let p = &patch.points;
        let strictly_inside = |a: usize, b: usize, c: usize, q: usize| {
            orient(p[a], p[b], p[c]) > 0.0
                && orient(p[a], p[b], p[q]) > 0.0
                && orient(p[b], p[c], p[q]) > 0.0
                && orient(p[c], p[a], p[q]) > 0.0
        };
        let covers = |a: usize, b: usize, c: usize, q: usize| {
            orient(p[a], p[b], p[q]) >= 0.0
                && orient(p[b], p[c], p[q]) >= 0.0
                && orient(p[c], p[a], p[q]) >= 0.0
        };
        // Ear clipping: an ear is a convex corner whose triangle holds no other
        // boundary cell.
        let mut polygon: Vec<u8, MAX_BOUNDARY> = (0..patch.boundary as u8).collect();
        let mut out: Vec<[u8; 3], MAX_TRIANGLES> = Vec::new();
        while polygon.len() > 3 {
            let k = polygon.len();
            let corner = |i: usize| {
                let a = polygon[(i + k - 1) % k] as usize;
                let c = polygon[(i + 1) % k] as usize;
                (a, polygon[i] as usize, c)
            };
            let ear = (0..k).find(|&i| {
                let (a, b, c) = corner(i);
                orient(p[a], p[b], p[c]) > 0.0
                    && polygon.iter().all(|&q| {
                        let q = q as usize;
                        q == a || q == b || q == c || !covers(a, b, c, q)
                    })
            });
            let Some(i) = ear else {
                return Err(Attempt::Grow);
            };
            let (a, b, c) = corner(i);
            let _ = out.push([a as u8, b as u8, c as u8]);
            polygon.remove(i);
        }
        let _ = out.push([polygon[0], polygon[1], polygon[2]]);
        // Each interior cell splits the triangle strictly holding it into three.
        for q in patch.boundary..patch.cells.len() {
            let Some(j) = out
                .iter()
                .position(|t| strictly_inside(t[0] as usize, t[1] as usize, t[2] as usize, q))
            else {
                return Err(Attempt::Grow);
            };
            let [a, b, c] = out[j];
            let q = q as u8;
            out[j] = [a, b, q];
            out.push([b, c, q]).map_err(|_| Attempt::GiveUp)?;
            out.push([c, a, q]).map_err(|_| Attempt::GiveUp)?;
        }
        if out.len() != patch.slots.len() {
            return Err(Attempt::GiveUp);
        }
        // The mesh's own check, in its own frames, decides.
        let global = |t: [u8; 3]| t.map(|v| patch.cells[v as usize]);
        for &t in &out {
            let (o, ok) = triangle_orient(bx, x, y, global(t));
            if !ok || o <= 0.0 {
                return Err(Attempt::Grow);
            }
        }
        // Adjacency: across an inner edge the other new triangle, across a boundary
        // edge the outer half-edge.
        let mut twins: Vec<[u32; 3], MAX_TRIANGLES> = Vec::new();
        for t in &out {
            let mut tw = [0u32; 3];
            for (m, w) in tw.iter_mut().enumerate() {
                let (a, b) = (t[m], t[(m + 1) % 3]);
                let k = patch.boundary as u8;
                *w = if a < k && b == (a + 1) % k {
                    patch.outer[a as usize]
                } else {
                    let found = out.iter().enumerate().find_map(|(j, u)| {
                        (0..3)
                            .find(|&n| u[n] == b && u[(n + 1) % 3] == a)
                            .map(|n| he(patch.slots[j], n))
                    });
                    found.ok_or(Attempt::GiveUp)?
                };
            }
            let _ = twins.push(tw);
        }
        let (tri, adj, cell_tri) = self.parts_mut();
        for (j, (t, tw)) in out.iter().zip(&twins).enumerate() {
            let s = patch.slots[j];
            tri[s as usize] = global(*t);
            adj[s as usize] = *tw;
            for (m, &h) in tw.iter().enumerate() {
                if patch.slots.binary_search(&(h / 3)).is_err() {
                    adj[(h / 3) as usize][(h % 3) as usize] = he(s, m);
                }
            }
            for v in global(*t) {
                cell_tri[v as usize] = s;
            }
        }
        Ok(())
    }
}
