//! The invariant checker, for tests, debug builds and users who want certainty.

use super::delaunay::{edge_flips, rel, triangle_orient};
use super::{Buffer, Mesh, NONE};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;

fn invalid(what: &'static str, index: usize) -> MeshError {
    MeshError::Invalid {
        what,
        index: index as u32,
    }
}

impl<T: Buffer<[u32; 3]>, C: Buffer<u32>> Mesh<T, C> {
    /// Adopts a triangulation written through [`Mesh::storage_mut`] (from a
    /// checkpoint) after checking its topology ([`Mesh::validate_topology`]); the
    /// next repair or update makes it Delaunay for the current positions. Restoring
    /// the saved storage, rather than rebuilding, keeps the triangle order and so
    /// every later sum bit for bit.
    pub fn restore(&mut self) -> Result<(), MeshError> {
        self.ready = true;
        self.edited();
        let result = self.validate_topology();
        if result.is_err() {
            self.ready = false;
        }
        result
    }

    /// Checks the combinatorial invariants alone (no positions needed): vertex
    /// indices in range and distinct per triangle; adjacency symmetric with matching
    /// edge ends; each cell's triangles forming one closed fan, so the triangles number
    /// `2N`, the edges `3N`, and Euler's characteristic is zero.
    pub fn validate_topology(&self) -> Result<(), MeshError> {
        self.check_built()?;
        let n = self.cells();
        let tri = self.triangles();
        let adj = self.adjacency();
        let cell_tri = self.cell_triangles();
        for (t, v) in tri.iter().enumerate() {
            if v.iter().any(|&c| c as usize >= n) {
                return Err(invalid("vertex index out of range", t));
            }
            if v[0] == v[1] || v[1] == v[2] || v[2] == v[0] {
                return Err(invalid("triangle repeats a vertex", t));
            }
            for m in 0..3 {
                let h = adj[t][m];
                let (u, j) = ((h / 3) as usize, (h % 3) as usize);
                if h == NONE || u >= tri.len() {
                    return Err(invalid("adjacency out of range", t));
                }
                if adj[u][j] != 3 * t as u32 + m as u32 {
                    return Err(invalid("adjacency not symmetric", t));
                }
                if tri[u][j] != v[(m + 1) % 3] || tri[u][(j + 1) % 3] != v[m] {
                    return Err(invalid("adjacent triangles disagree on their edge", t));
                }
            }
        }
        let mut corners = 0usize;
        for (c, &start) in cell_tri.iter().enumerate() {
            let start = start as usize;
            if start >= tri.len() || !tri[start].contains(&(c as u32)) {
                return Err(invalid("cell_triangle does not touch its cell", c));
            }
            let count = self.neighbors(c as u32).count();
            if count < 3 || count > tri.len() {
                return Err(invalid("fan around a cell does not close", c));
            }
            corners += count;
        }
        if corners != 3 * tri.len() {
            return Err(invalid(
                "some triangle corners are not in their cell's fan",
                0,
            ));
        }
        Ok(())
    }

    /// Checks every invariant of a periodic Delaunay triangulation of `(x, y)`:
    /// vertex indices in range and distinct per triangle; adjacency symmetric with
    /// matching edge ends; each cell's triangles forming one closed fan (so the
    /// triangles number `2N`, the edges `3N`, and Euler's characteristic is zero);
    /// every triangle counter-clockwise with edges (measured in its frame) spanning
    /// less than [`super::EDGE_LIMIT`], half the box; the
    /// triangle areas summing to the box area (the torus is covered once); every edge
    /// locally Delaunay under the tie rule. On a once-covered torus, locally Delaunay
    /// everywhere means every circumcircle is empty. Costs O(N).
    pub fn validate(&self, bx: &PeriodicBox, x: &[f64], y: &[f64]) -> Result<(), MeshError> {
        self.validate_topology()?;
        self.check_positions(bx, x, y)?;
        let tri = self.triangles();
        let adj = self.adjacency();
        let mut area = 0.0;
        for (t, &v) in tri.iter().enumerate() {
            let (o, ok) = triangle_orient(bx, x, y, v);
            if !ok {
                return Err(MeshError::EdgeTooLong { a: v[0], b: v[1] });
            }
            if o <= 0.0 {
                return Err(MeshError::Inverted { triangle: t as u32 });
            }
            let a = rel(bx, x, y, v[0], v[1]);
            let b = rel(bx, x, y, v[0], v[2]);
            area += 0.5 * a.perp_dot(b);
            for m in 0..3 {
                let h = adj[t][m];
                let (u, j) = ((h / 3) as usize, (h % 3) as usize);
                let q = [v[m], v[(m + 1) % 3], v[(m + 2) % 3], tri[u][(j + 2) % 3]];
                if edge_flips(bx, x, y, q) {
                    return Err(invalid("edge is not locally Delaunay", t));
                }
            }
        }
        if (area - bx.area()).abs() > 1e-9 * bx.area() {
            return Err(invalid("triangles do not cover the box exactly once", 0));
        }
        Ok(())
    }
}
