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

/// Smallest mean cell spacing the f32 kernels accept: `2^-10`. Their terms are
/// products of up to five lengths and a modulus; within these limits every one of
/// them stays in f32's normal range (above `2^-126`, with `2^24` to spare for
/// the roundings' relative error) and far below its overflow (`2^128`).
pub const F32_SPACING_MIN: f64 = 1.0 / 1024.0;

/// Largest mean cell spacing the f32 kernels accept: `2^10`.
pub const F32_SPACING_MAX: f64 = 1024.0;

/// Largest box side the f32 kernels accept: `2^20` (an edge under half of it).
pub const F32_SIDE_MAX: f64 = (1u64 << 20) as f64;

/// The range of the moduli `K_A` and `K_P` (or zero) the f32 force kernel
/// accepts: `[2^-16, 2^16]`.
pub const F32_MODULUS_RANGE: (f64, f64) = (1.0 / 65536.0, 65536.0);

/// The range of the preferred area `A_0` the f32 force kernel accepts:
/// `[2^-20, 2^20]`, the square of the spacings'.
pub const F32_AREA_RANGE: (f64, f64) = (1.0 / (1u64 << 20) as f64, (1u64 << 20) as f64);
