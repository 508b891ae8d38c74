//! Restoring the Delaunay property after the cells move.

use super::{Buffer, Mesh};
use crate::error::MeshError;
use crate::periodic::PeriodicBox;

/// What a repair did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RepairReport {
    /// Edges flipped.
    pub flips: u32,
    /// Sweeps over all edges (more than one only when the flip stack overflowed).
    pub passes: u32,
    /// Edges and triangles the exact predicates tested: in
    /// [`crate::update::update`], those the floating-point filter could not
    /// certify; in [`Mesh::repair`], every one.
    pub exact_tests: u32,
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
        self.check_built()?;
        self.check_positions(bx, x, y)?;
        let triangles = self.check_triangles(bx, x, y, |_| true)?;
        let mut lawson = self.lawson(bx, x, y, stack);
        let passes = lawson.sweep()?;
        Ok(RepairReport {
            flips: lawson.flips(),
            passes,
            exact_tests: triangles.saturating_add(lawson.tests()),
        })
    }
}
