//! Per-cell data, structure-of-arrays.

use crate::error::LengthError;
use crate::mesh::Buffer;

/// The columns of per-cell data the geometry and force kernels read and write.
///
/// Each column is its own buffer, so a kernel streams only the columns it uses. A
/// host owns them in whatever storage suits it (`Cells<Vec<f64>>`, `Cells<[f64; N]>`)
/// and lends them to the kernels as a [`CellsMut`] view ([`Cells::view_mut`]), so that
/// every kernel is compiled once, for slices. Inputs: `x`, `y` (wrapped into the
/// box), `p0` (shape index of each cell: its preferred perimeter is `p0 sqrt(A_0)`).
/// Outputs: `area`, `perimeter` (written by [`crate::geometry::measure`]) and `fx`,
/// `fy` (written by [`crate::forces::forces`]).
///
/// ```
/// use confluent_core::Cells;
/// let mut cells: Cells<[f64; 16]> = Cells::filled(3.8);
/// cells.x[3] = 0.5;
/// let view = cells.view_mut();
/// assert_eq!(view.len(), Ok(16));
/// assert_eq!(view.x[3], 0.5);
/// ```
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

/// The cell columns as the kernels read them.
pub type CellsRef<'a> = Cells<&'a [f64]>;

/// The cell columns as the kernels write them.
pub type CellsMut<'a> = Cells<&'a mut [f64]>;

impl<const N: usize> Cells<[f64; N]> {
    /// `N` cells at the origin with shape index `p0` (a `no_std` host's static storage).
    pub const fn filled(p0: f64) -> Self {
        Self {
            x: [0.0; N],
            y: [0.0; N],
            p0: [p0; N],
            area: [0.0; N],
            perimeter: [0.0; N],
            fx: [0.0; N],
            fy: [0.0; N],
        }
    }
}

impl<B: AsRef<[f64]>> Cells<B> {
    /// Number of cells, after checking that every column has the same length.
    pub fn len(&self) -> Result<usize, LengthError> {
        let n = self.x.as_ref().len();
        for (buffer, found) in [
            ("y", self.y.as_ref().len()),
            ("p0", self.p0.as_ref().len()),
            ("area", self.area.as_ref().len()),
            ("perimeter", self.perimeter.as_ref().len()),
            ("fx", self.fx.as_ref().len()),
            ("fy", self.fy.as_ref().len()),
        ] {
            LengthError::check(buffer, n, found)?;
        }
        Ok(n)
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.x.as_ref().is_empty()
    }

    /// The columns, borrowed for reading.
    pub fn view(&self) -> CellsRef<'_> {
        Cells {
            x: self.x.as_ref(),
            y: self.y.as_ref(),
            p0: self.p0.as_ref(),
            area: self.area.as_ref(),
            perimeter: self.perimeter.as_ref(),
            fx: self.fx.as_ref(),
            fy: self.fy.as_ref(),
        }
    }
}

impl<B: Buffer<f64>> Cells<B> {
    /// The columns, borrowed for the kernels to write.
    pub fn view_mut(&mut self) -> CellsMut<'_> {
        Cells {
            x: self.x.as_mut(),
            y: self.y.as_mut(),
            p0: self.p0.as_mut(),
            area: self.area.as_mut(),
            perimeter: self.perimeter.as_mut(),
            fx: self.fx.as_mut(),
            fy: self.fy.as_mut(),
        }
    }
}
