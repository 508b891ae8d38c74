//! The numeric limits of the mesh, in a module of their own so that both the mesh
//! and the errors that quote them depend on it, and not on each other.

/// Smallest number of cells accepted: a floor, not the criterion. Whether cells can
/// be triangulated is the geometric check (every edge under half the box).
pub const MIN_CELLS: usize = 16;

/// Largest span of a Delaunay edge, in x and in y, as a fraction of the box side.
///
/// An edge spanning less than half the box has one image within half a box, so its
/// minimum image is right. The margin below one half covers rounding: frame
/// coordinates are within `ε L` of exact, so a span computed below this limit is
/// truly below `L/2` by far more than the few `ε L` at which rounding could make the
/// minimum image pick the wrong copy. Any margin over a few `ε` would do; `1e-6`
/// refuses nothing in practice.
pub const EDGE_LIMIT: f64 = 0.5 - 1e-6;

/// Smallest mean cell spacing `sqrt(Lx Ly / N)` accepted: `2^-100`, about `7.9e-31`.
pub const SPACING_MIN: f64 = 1.0 / (1u128 << 100) as f64;

/// Largest mean cell spacing accepted: `2^100`, about `1.3e30`.
pub const SPACING_MAX: f64 = (1u128 << 100) as f64;
