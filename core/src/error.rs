//! Error types. All are small `Copy` values so that `no_std` callers can match on
//! them without formatting machinery; `Display` renders a sentence naming the problem.

use core::fmt;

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
    /// The box side is not a finite positive number.
    BadBox {
        /// Side along x.
        lx: f64,
        /// Side along y.
        ly: f64,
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
    /// Two cells sit at the same point (possibly through a periodic image).
    Duplicate {
        /// First cell.
        a: u32,
        /// Second cell.
        b: u32,
    },
    /// A Delaunay edge spans [`crate::mesh::EDGE_LIMIT`] of the box or more in x or y,
    /// so minimum-image geometry would be ambiguous: too few cells for a box of this
    /// size, or cells crowded into part of it.
    EdgeTooLong {
        /// One end of the edge.
        a: u32,
        /// Other end.
        b: u32,
    },
    /// A triangle is flat or inverted after a move: edge flips cannot repair it.
    Inverted {
        /// Triangle index.
        triangle: u32,
    },
    /// A time step moved a cell by more than `limit` (half the mean cell spacing),
    /// or by a non-finite distance: the integration blew up.
    LargeMove {
        /// The cell that moved farthest (or first non-finitely).
        cell: u32,
        /// How far it moved in the step (NaN or infinite: a non-finite force).
        distance: f64,
        /// The largest move accepted.
        limit: f64,
    },
    /// The empty-circumcircle search did not converge within its flip budget.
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
            } => write!(
                f,
                "buffer `{buffer}` has length {found}, expected {expected}"
            ),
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
                crate::mesh::MIN_CELLS
            ),
            MeshError::BadBox { lx, ly } => {
                write!(f, "box sides must be finite and positive, got {lx} x {ly}")
            }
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
                "Delaunay edge {a}-{b} spans {}% of the box or more: too few cells for this box, or cells crowded into part of it",
                crate::mesh::EDGE_LIMIT * 100.0
            ),
            MeshError::Inverted { triangle } => {
                write!(f, "triangle {triangle} is flat or inverted after the move")
            }
            MeshError::LargeMove {
                cell,
                distance,
                limit,
            } => {
                if distance.is_finite() {
                    write!(
                        f,
                        "cell {cell} moved by {distance:.3e} in one step, more than half the mean cell spacing ({limit:.3e})"
                    )
                } else {
                    write!(f, "cell {cell} moved by a non-finite distance in one step")
                }
            }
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
