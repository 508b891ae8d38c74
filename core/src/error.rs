//! The errors shared by several modules: a buffer of the wrong length, and what the
//! mesh cannot work with. Each concern has its own type ([`crate::periodic::BoxError`]
//! for the box, [`crate::dynamics::MoveError`] for the integrator,
//! [`crate::step::StepError`] for a whole step). All are small `Copy` values so that
//! `no_std` callers can match on them without formatting machinery; `Display` renders
//! a sentence naming the problem.

use core::fmt;

/// A buffer handed to core has the wrong length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LengthError {
    /// Which buffer.
    pub buffer: &'static str,
    /// Length required.
    pub expected: usize,
    /// Length provided.
    pub found: usize,
}

impl LengthError {
    /// `Ok` if `found == expected`, else the error naming `buffer`.
    pub fn check(buffer: &'static str, expected: usize, found: usize) -> Result<(), Self> {
        if found == expected {
            Ok(())
        } else {
            Err(Self {
                buffer,
                expected,
                found,
            })
        }
    }
}

impl fmt::Display for LengthError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Self {
            buffer,
            expected,
            found,
        } = *self;
        write!(
            f,
            "buffer `{buffer}` has length {found}, expected {expected}"
        )
    }
}

impl core::error::Error for LengthError {}

impl From<LengthError> for MeshError {
    fn from(e: LengthError) -> Self {
        MeshError::BufferLength {
            buffer: e.buffer,
            expected: e.expected,
            found: e.found,
        }
    }
}

/// Something the mesh or the geometry cannot work with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MeshError {
    /// A buffer handed to core has the wrong length.
    BufferLength {
        /// Which buffer.
        buffer: &'static str,
        /// Length required for the cell count.
        expected: usize,
        /// Length provided.
        found: usize,
    },
    /// A build workspace cannot hold the periodic images the build needs.
    WorkspaceTooSmall {
        /// Planar points the build needs room for.
        needed_points: usize,
        /// Planar points the workspace holds.
        capacity_points: usize,
    },
    /// Fewer cells than a periodic triangulation can have.
    TooFewCells {
        /// Cells given.
        cells: usize,
    },
    /// A coordinate is NaN or infinite.
    NonFinite {
        /// Cell index.
        cell: u32,
    },
    /// A coordinate lies outside `[0, L)`; core expects wrapped positions.
    OutsideBox {
        /// Cell index.
        cell: u32,
    },
    /// Two cells sit at the same point (possibly through a periodic image), or closer
    /// than the rounding of their images' coordinates (about `ε L`), which the build
    /// cannot tell apart.
    Duplicate {
        /// First cell.
        a: u32,
        /// Second cell.
        b: u32,
    },
    /// A Delaunay edge spans half the box or more in x or y
    /// ([`crate::mesh::EDGE_LIMIT`]), so its minimum image is another copy of it and
    /// the periodic geometry is ambiguous: the cells leave a gap that wide (crowded
    /// into part of the box, or too sparse for it).
    EdgeTooLong {
        /// One end of the edge.
        a: u32,
        /// Other end.
        b: u32,
    },
    /// Edge flips cannot repair the mesh after a move: a triangle is flat or
    /// inverted, or a triangle (or the new edge of a flip) would span half the box or
    /// more, where minimum images are ambiguous. Rebuild the mesh: the planar build
    /// decides, from explicit periodic images, whether the cells can be triangulated.
    Inverted {
        /// Triangle index.
        triangle: u32,
    },
    /// The box is too small or too large for exact predicates in double precision:
    /// the mean cell spacing `sqrt(Lx Ly / N)` must lie in
    /// [[`crate::mesh::SPACING_MIN`], [`crate::mesh::SPACING_MAX`]] (`2^±100`), and
    /// each box side within `2^32` spacings of it.
    ScaleOutOfRange {
        /// The mean cell spacing.
        spacing: f64,
    },
    /// A length or modulus outside the range the f32 kernels
    /// ([`crate::Precision::F32`]) keep accurate in (see
    /// [`crate::mesh::F32_SPACING_MIN`]): use [`crate::Precision::F64`], or rescale.
    F32Range {
        /// What is out of range ("mean cell spacing", "box side", "K_A", "K_P", "A_0").
        what: &'static str,
        /// Its value.
        value: f64,
        /// The range accepted.
        range: (f64, f64),
    },
    /// The empty-circumcircle search did not converge within its flip budget (the
    /// mesh is left unbuilt).
    FlipLimit {
        /// Flips performed before giving up.
        flips: u32,
    },
    /// The point set is too degenerate for the planar construction (a walk or a flip
    /// met inconsistent predicates), or the folded triangulation is not a torus.
    Degenerate {
        /// What failed.
        reason: &'static str,
    },
    /// `validate` found a broken invariant.
    Invalid {
        /// Which invariant.
        what: &'static str,
        /// Triangle or cell concerned.
        index: u32,
    },
}

impl fmt::Display for MeshError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MeshError::BufferLength {
                buffer,
                expected,
                found,
            } => LengthError {
                buffer,
                expected,
                found,
            }
            .fmt(f),
            MeshError::WorkspaceTooSmall {
                needed_points,
                capacity_points,
            } => write!(
                f,
                "build workspace holds {capacity_points} planar points, the build needs {needed_points}"
            ),
            MeshError::TooFewCells { cells } => write!(
                f,
                "{cells} cells are too few for a periodic triangulation (need at least {})",
                crate::limits::MIN_CELLS
            ),
            MeshError::NonFinite { cell } => write!(f, "cell {cell} has a non-finite coordinate"),
            MeshError::OutsideBox { cell } => {
                write!(f, "cell {cell} lies outside the box [0, Lx) x [0, Ly)")
            }
            MeshError::Duplicate { a, b } => {
                write!(
                    f,
                    "cells {a} and {b} coincide (possibly through a periodic image)"
                )
            }
            MeshError::EdgeTooLong { a, b } => write!(
                f,
                "Delaunay edge {a}-{b} spans half the box or more in x or y, where periodic images are ambiguous: the cells leave a gap that wide (crowded into part of the box)"
            ),
            MeshError::Inverted { triangle } => write!(
                f,
                "edge flips cannot repair the mesh after the move at triangle {triangle} (flat, inverted, or spanning half the box): rebuild it"
            ),
            MeshError::ScaleOutOfRange { spacing } => {
                let (lo, hi) = (crate::limits::SPACING_MIN, crate::limits::SPACING_MAX);
                if (lo..=hi).contains(&spacing) {
                    write!(
                        f,
                        "a box side differs from the mean cell spacing {spacing:e} by a factor over 2^32, where exact predicates would under- or overflow"
                    )
                } else {
                    write!(
                        f,
                        "mean cell spacing {spacing:e} is outside [{lo:e}, {hi:e}], where exact predicates would under- or overflow: rescale the lengths"
                    )
                }
            }
            MeshError::F32Range { what, value, range } => write!(
                f,
                "{what} {value:e} is outside [{:e}, {:e}], where the f32 kernels would under- or overflow: use f64, or rescale",
                range.0, range.1
            ),
            MeshError::FlipLimit { flips } => {
                write!(f, "Delaunay repair did not converge after {flips} flips")
            }
            MeshError::Degenerate { reason } => write!(f, "degenerate point set: {reason}"),
            MeshError::Invalid { what, index } => {
                write!(f, "mesh invariant broken: {what} (at index {index})")
            }
        }
    }
}

impl core::error::Error for MeshError {}
