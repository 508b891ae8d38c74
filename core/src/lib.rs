//! # confluent-core
//!
//! The embeddable heart of confluent: a periodic Delaunay mesh of cell centres and
//! the Self-Propelled Voronoi (SPV) energy and forces on it.
//!
//! - `#![no_std]`, no `alloc`: every buffer is lent by the caller, sized by functions
//!   such as [`mesh::MeshLayout::for_cells`].
//! - Errors, not panics, for bad input ([`MeshError`]).
//! - Per-cell data is structure-of-arrays (`x`, `y`, `p0`, `area`, ... as separate
//!   slices); per-triangle kernels come as a scalar reference ([`geometry::reference`],
//!   [`forces::reference`]) and as SIMD versions that give the same bits.
//!
//! The pipeline for one evaluation is
//! [`Mesh::repair`](mesh::Mesh::repair) (or [`Mesh::build`](mesh::Mesh::build)) →
//! [`geometry::measure`] → [`forces::forces`].
#![no_std]
#![warn(missing_docs)]

pub mod cells;
pub mod dynamics;
pub mod error;
pub mod forces;
pub mod geometry;
mod lanes;
mod limits;
pub mod mesh;
pub mod periodic;
pub mod predicates;
pub mod rng;
pub mod update;

pub use cells::Cells;
pub use error::MeshError;
pub use forces::Moduli;
pub use periodic::PeriodicBox;
