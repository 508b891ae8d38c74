//! Per-cell data, structure-of-arrays.

use crate::error::MeshError;
use crate::mesh::Buffer;

/// The columns of per-cell data the geometry and force kernels read and write.
///
/// Each column is its own buffer (a `Vec<f64>`, `&mut [f64]` or `[f64; N]`), so a
/// kernel streams only the columns it uses. Inputs: `x`, `y` (wrapped into the box),
/// `p0` (shape index of each cell: its preferred perimeter is `p0 sqrt(A_0)`). Outputs: `area`, `perimeter` (written by
/// [`crate::geometry::measure`]) and `fx`, `fy` (written by [`crate::forces::forces`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Cells<B> {
    /// Centre x.
    pub x: B,
    /// Centre y.
    pub y: B,
    /// Shape index `p0_i`, dimensionless: the preferred perimeter is
    /// `P0_i = p0_i sqrt(A_0)` ([`crate::Moduli::preferred_area`]).
    pub p0: B,
    /// Voronoi area `A_i`.
    pub area: B,
    /// Voronoi perimeter `P_i`.
    pub perimeter: B,
    /// Force x, `-dE/dx_i`.
    pub fx: B,
    /// Force y, `-dE/dy_i`.
    pub fy: B,
}

impl<B: Buffer<f64>> Cells<B> {
    /// Number of cells, after checking that every column has the same length.
    pub fn len(&self) -> Result<usize, MeshError> {
        let n = self.x.as_ref().len();
        let cols: [(&'static str, usize); 6] = [
            ("y", self.y.as_ref().len()),
            ("p0", self.p0.as_ref().len()),
            ("area", self.area.as_ref().len()),
            ("perimeter", self.perimeter.as_ref().len()),
            ("fx", self.fx.as_ref().len()),
            ("fy", self.fy.as_ref().len()),
        ];
        for (buffer, found) in cols {
            if found != n {
                return Err(MeshError::BufferLength {
                    buffer,
                    expected: n,
                    found,
                });
            }
        }
        Ok(n)
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.x.as_ref().is_empty()
    }
}
