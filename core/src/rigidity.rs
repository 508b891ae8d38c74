//! Rigidity observers: which cells are rigid, the clusters they form across Voronoi
//! edges (Delaunay edges of the mesh, periodic), whether the largest cluster wraps
//! around the torus, and the statistics of the tension and the shape index.
//!
//! A cell is rigid below a threshold `p0*` (3.80 in the study), by one of two
//! [`Definition`]s: its preferred shape index `p0_i`, or its measured shape
//! `p_i = P_i / sqrt(A_i)`.
//!
//! Clusters come from a union-find over the Delaunay edges that joins rigid cells,
//! carrying each cell's periodic image offset relative to its root: joining two
//! cells already in one cluster closes a cycle, and the cycle winds around the torus
//! when the offsets of its two ends disagree. The winding vectors of a cluster span a
//! lattice of rank 0, 1 or 2: the number of independent directions it wraps in.
//! Caller-provided buffers ([`ClusterNode`], one per cell), no allocation, O(N α(N)).
//!
//! ```
//! use confluent_core::mesh::{BuildWorkspace, Mesh, PlanarPoint};
//! use confluent_core::rigidity::{ClusterNode, Definition, clusters};
//! use confluent_core::{PeriodicBox, StepSizes};
//!
//! // A 4 x 4 square lattice (slightly shaken): the rigid cells are column 0, which
//! // wraps around the box in y.
//! let n = 16;
//! let bx = PeriodicBox::new(4.0, 4.0).unwrap();
//! let x: Vec<f64> = (0..n).map(|i| (i % 4) as f64 + 0.5 + 0.01 * (i % 3) as f64).collect();
//! let y: Vec<f64> = (0..n).map(|i| (i / 4) as f64 + 0.5 + 0.02 * (i % 5) as f64).collect();
//! let s = StepSizes::worst_case(n);
//! let mut mesh = Mesh::new(n, vec![[0; 3]; s.triangles], vec![[0; 3]; s.triangles], vec![0; n])
//!     .unwrap();
//! let (mut p, mut t, mut a) = (
//!     vec![PlanarPoint::default(); s.build.points],
//!     vec![[0; 3]; s.build.triangles],
//!     vec![[0; 3]; s.build.triangles],
//! );
//! let (mut st, mut e) = (vec![0; s.build.stack], vec![(0, 0); s.build.edges]);
//! let mut ws = BuildWorkspace::new(&mut p, &mut t, &mut a, &mut st, &mut e);
//! mesh.build(&bx, &x, &y, &mut ws).unwrap();
//!
//! let p0: Vec<f64> = (0..n).map(|i| if i % 4 == 0 { 3.7 } else { 3.9 }).collect();
//! let mut nodes = vec![ClusterNode::default(); n];
//! let mut labels = vec![0i32; n];
//! let c = clusters(&mesh, &bx, &x, &y, |i| p0[i] < 3.8, &mut nodes, Some(&mut labels))
//!     .unwrap();
//! assert_eq!((c.rigid, c.largest, c.wraps), (4, 4, 1));
//! assert_eq!(labels[0], 0); // the largest cluster
//! assert_eq!(labels[1], -1); // not rigid
//! # let _ = Definition::Preference;
//! ```

use crate::cells::CellsRef;
use crate::error::{LengthError, MeshError};
use crate::mesh::{Buffer, Mesh};
use crate::periodic::PeriodicBox;

/// What makes a cell rigid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Definition {
    /// Its preferred shape index: `p0_i < p0*`.
    Preference,
    /// Its measured shape: `P_i / sqrt(A_i) < p0*`.
    Shape,
}

/// Union-find state of one cell (the observers' workspace: one per cell).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClusterNode {
    parent: u32,
    /// Cells in the cluster (valid at a root).
    size: u32,
    /// Image offset (in boxes) of this cell relative to its parent.
    offset: [i32; 2],
    /// A winding vector of the cluster (valid at a root with `rank >= 1`).
    winding: [i32; 2],
    /// Independent winding directions found (valid at a root).
    rank: u8,
}

/// The clusters of the rigid cells.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Clusters {
    /// Rigid cells.
    pub rigid: usize,
    /// Cells in the largest cluster (among equals, the one with the lowest cell).
    pub largest: usize,
    /// Independent directions (0, 1 or 2) in which the largest cluster wraps around
    /// the torus.
    pub wraps: u8,
    /// Clusters.
    pub count: usize,
}

impl Clusters {
    /// `f_r`: the fraction of the `cells` that are rigid.
    pub fn fraction(&self, cells: usize) -> f64 {
        self.rigid as f64 / cells.max(1) as f64
    }

    /// `phi`: the fraction of the rigid cells in the largest cluster (0 without rigid
    /// cells).
    pub fn phi(&self) -> f64 {
        if self.rigid == 0 {
            0.0
        } else {
            self.largest as f64 / self.rigid as f64
        }
    }
}

/// Follows `i` to its root, compressing the path; returns the root and `i`'s image
/// offset relative to it.
fn find(nodes: &mut [ClusterNode], i: u32) -> (u32, [i32; 2]) {
    let (mut root, mut total) = (i, [0, 0]);
    while nodes[root as usize].parent != root {
        let n = &nodes[root as usize];
        total = [total[0] + n.offset[0], total[1] + n.offset[1]];
        root = n.parent;
    }
    // Second pass: point every cell on the path at the root, with its offset to it.
    let (mut cur, mut acc) = (i, total);
    while cur != root {
        let n = nodes[cur as usize];
        nodes[cur as usize].parent = root;
        nodes[cur as usize].offset = acc;
        acc = [acc[0] - n.offset[0], acc[1] - n.offset[1]];
        cur = n.parent;
    }
    (root, total)
}

/// Adds winding vector `w` to a root's lattice of windings.
fn wind(node: &mut ClusterNode, w: [i32; 2]) {
    if w == [0, 0] || node.rank == 2 {
        return;
    }
    if node.rank == 0 {
        node.winding = w;
        node.rank = 1;
    } else {
        let v = node.winding;
        // Independent of the first direction: both directions wrap.
        if i64::from(v[0]) * i64::from(w[1]) != i64::from(v[1]) * i64::from(w[0]) {
            node.rank = 2;
        }
    }
}

/// Clusters of the cells `rigid(i)` picks, joined across the mesh's Delaunay edges,
/// with the periodic winding of each cluster.
///
/// `nodes` is the workspace (one [`ClusterNode`] per cell). If `labels` is given, it
/// receives each cell's cluster: `-1` for a cell that is not rigid, `0` for the
/// largest cluster, `1, 2, ...` for the others in the order of their lowest cell.
/// Errors if the mesh is not built or a buffer has the wrong length.
pub fn clusters<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    rigid: impl Fn(usize) -> bool,
    nodes: &mut [ClusterNode],
    labels: Option<&mut [i32]>,
) -> Result<Clusters, MeshError> {
    let n = mesh.cells();
    mesh.check_built()?;
    LengthError::check("x", n, x.len())?;
    LengthError::check("y", n, y.len())?;
    LengthError::check("cluster nodes", n, nodes.len())?;
    for (i, node) in nodes.iter_mut().enumerate() {
        *node = ClusterNode {
            parent: i as u32,
            size: 1,
            ..ClusterNode::default()
        };
    }
    let (lx, ly) = (bx.lx(), bx.ly());
    for (a, b) in mesh.edges() {
        let (ai, bi) = (a as usize, b as usize);
        if !(rigid(ai) && rigid(bi)) {
            continue;
        }
        // The copy of b across the edge from a is b shifted by `shift` boxes (every
        // Delaunay edge is its minimum image).
        let (dx, dy) = bx.min_image(x[bi] - x[ai], y[bi] - y[ai]);
        let shift = [
            libm::round((x[ai] + dx - x[bi]) / lx) as i32,
            libm::round((y[ai] + dy - y[bi]) / ly) as i32,
        ];
        let (ra, oa) = find(nodes, a);
        let (rb, ob) = find(nodes, b);
        // b's copy next to a, in a's root frame, against b in its own root frame.
        let seen = [oa[0] + shift[0], oa[1] + shift[1]];
        if ra == rb {
            wind(&mut nodes[ra as usize], [seen[0] - ob[0], seen[1] - ob[1]]);
            continue;
        }
        // Union by size; the smaller root goes under the larger, with the offset
        // that maps its frame into the larger one's.
        let (big, small, off) = if nodes[ra as usize].size >= nodes[rb as usize].size {
            (ra, rb, [seen[0] - ob[0], seen[1] - ob[1]])
        } else {
            (rb, ra, [ob[0] - seen[0], ob[1] - seen[1]])
        };
        let s = nodes[small as usize];
        let g = &mut nodes[big as usize];
        g.size += s.size;
        if s.rank >= 1 {
            wind(g, s.winding);
        }
        if s.rank == 2 {
            g.rank = 2;
        }
        let s = &mut nodes[small as usize];
        s.parent = big;
        s.offset = off;
    }
    // The largest cluster is, among equals, the one with the lowest cell: cells
    // are visited in index order and only a strictly larger cluster replaces it.
    let mut out = Clusters::default();
    let mut largest_root = u32::MAX;
    for i in 0..n {
        if !rigid(i) {
            continue;
        }
        out.rigid += 1;
        let (r, _) = find(nodes, i as u32);
        if r == i as u32 {
            out.count += 1;
        }
        let root = nodes[r as usize];
        if root.size as usize > out.largest {
            out.largest = root.size as usize;
            out.wraps = root.rank;
            largest_root = r;
        }
    }
    if let Some(labels) = labels {
        LengthError::check("labels", n, labels.len())?;
        // A root's own slot holds its cluster's label once assigned (i32::MIN: not
        // yet); cells are labelled in index order, so the order is that of each
        // cluster's lowest cell.
        labels.fill(i32::MIN);
        let mut next = 1;
        for i in 0..n {
            if !rigid(i) {
                labels[i] = -1;
                continue;
            }
            let (r, _) = find(nodes, i as u32);
            let r = r as usize;
            if labels[r] == i32::MIN {
                labels[r] = if r as u32 == largest_root {
                    0
                } else {
                    next += 1;
                    next - 1
                };
            }
            labels[i] = labels[r];
        }
    }
    Ok(out)
}

/// Mean, variance and skewness of a sample, in one pass of sums (Welford's update,
/// for the variance's accuracy when the mean is large).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    n: f64,
    mean: f64,
    m2: f64,
    m3: f64,
}

impl Moments {
    /// Adds one value.
    pub fn push(&mut self, v: f64) {
        let n1 = self.n;
        self.n += 1.0;
        let d = v - self.mean;
        let dn = d / self.n;
        let t = d * dn * n1;
        self.mean += dn;
        self.m3 += t * dn * (self.n - 2.0) - 3.0 * dn * self.m2;
        self.m2 += t;
    }

    /// The mean (NaN when empty).
    pub fn mean(&self) -> f64 {
        if self.n == 0.0 { f64::NAN } else { self.mean }
    }

    /// The population variance (NaN when empty).
    pub fn variance(&self) -> f64 {
        if self.n == 0.0 {
            f64::NAN
        } else {
            self.m2 / self.n
        }
    }

    /// The standard deviation (NaN when empty).
    pub fn sd(&self) -> f64 {
        libm::sqrt(self.variance())
    }

    /// The skewness `m3 / m2^(3/2)` (NaN when empty or without spread).
    pub fn skewness(&self) -> f64 {
        if self.n == 0.0 || self.m2 == 0.0 {
            f64::NAN
        } else {
            libm::sqrt(self.n) * self.m3 / libm::pow(self.m2, 1.5)
        }
    }
}

/// What one observation measures, for both definitions of a rigid cell (index 0:
/// [`Definition::Preference`], 1: [`Definition::Shape`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// `f_r`, the fraction of rigid cells.
    pub f_r: [f64; 2],
    /// `phi`, the fraction of the rigid cells in the largest cluster.
    pub phi: [f64; 2],
    /// Directions the largest cluster wraps in.
    pub wraps: [u8; 2],
    /// Tension `tau_i = P_i / sqrt(A_0) - p0_i` (in units of `sqrt(A_0)`).
    pub tau: Moments,
    /// The measured shape `p_i = P_i / sqrt(A_i)`.
    pub p: Moments,
    /// The preferred shape index `p0_i`.
    pub p0: Moments,
}

/// Every observer at once: the rigid cells and their clusters by both definitions
/// below `threshold`, and the moments of `tau`, `p` and `p0`. Needs the geometry
/// (`area`, `perimeter`) measured for the current positions and mesh. `labels`, if
/// given, receive the cluster labels of each definition (see [`clusters`]).
pub fn observe<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &CellsRef<'_>,
    perimeter_unit: f64,
    threshold: f64,
    nodes: &mut [ClusterNode],
    labels: [Option<&mut [i32]>; 2],
) -> Result<Observation, MeshError> {
    let n = cells.len()?;
    let (p0, area, perimeter) = (cells.p0, cells.area, cells.perimeter);
    let shape = |i: usize| perimeter[i] / libm::sqrt(area[i]);
    let mut o = Observation::default();
    let [pref_labels, shape_labels] = labels;
    let pref = clusters(
        mesh,
        bx,
        cells.x,
        cells.y,
        |i| p0[i] < threshold,
        nodes,
        pref_labels,
    )?;
    let by_shape = clusters(
        mesh,
        bx,
        cells.x,
        cells.y,
        |i| shape(i) < threshold,
        nodes,
        shape_labels,
    )?;
    for (k, c) in [pref, by_shape].into_iter().enumerate() {
        o.f_r[k] = c.fraction(n);
        o.phi[k] = c.phi();
        o.wraps[k] = c.wraps;
    }
    for i in 0..n {
        o.tau.push(perimeter[i] / perimeter_unit - p0[i]);
        o.p.push(shape(i));
        o.p0.push(p0[i]);
    }
    Ok(o)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn moments_match_two_pass_formulas() {
        let v = [1.0, 2.5, -0.3, 7.0, 3.3, 3.3, 1e-3];
        let mut m = Moments::default();
        v.iter().for_each(|&x| m.push(x));
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        let m3 = v.iter().map(|x| (x - mean).powi(3)).sum::<f64>() / n;
        assert!((m.mean() - mean).abs() < 1e-14);
        assert!((m.variance() - var).abs() < 1e-13);
        assert!((m.skewness() - m3 / var.powf(1.5)).abs() < 1e-12);
    }
}
