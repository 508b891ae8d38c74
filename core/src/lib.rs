//! # confluent-core
//!
//! The embeddable heart of confluent: the Self-Propelled Voronoi (SPV) model of a
//! confluent tissue on a periodic Delaunay mesh of the cell centres. `#![no_std]`,
//! no `alloc`: the host owns every buffer and lends it; core says how large each
//! must be.
//!
//! ## The API on one page
//!
//! **A step** ([`step`]): [`Stepper::new`]`(box, moduli, dynamics, shape, activity)`
//! is one scene's step; [`Stepper::step`] runs it once over the host's buffers:
//! shape indices → mesh update (rebuilt when a move inverted a triangle) → forces →
//! the host's hook (add forces, change `p0`) → move. [`Stepper::evaluate`] and
//! [`Stepper::advance`] are its two halves, for a host that measures between them.
//! [`Dynamics::integrator`] picks Euler-Maruyama or stochastic Heun ([`Integrator`]:
//! Heun evaluates the forces a second time, at the predicted positions, and the
//! hook sees which evaluation it is in, [`Stage`]); [`Stepper::with_mesh_filter`]
//! the certified or the all-exact mesh update ([`MeshFilter`]: the same bits), and
//! [`Stepper::with_precision`] the kernels' arithmetic ([`Precision`]: f64 or f32).
//! [`StepSizes`] gives every buffer's length (`const`, for static arrays);
//! [`Workspace`] holds the step's scratch. The effects are types, so a step is
//! compiled for exactly the effects a scene has:
//! - shape indices ([`dynamics::ShapeIndex`]): [`dynamics::Fixed`] (homogeneous or
//!   per-cell disorder: nothing per step) or a [`dynamics::Substrate`] field;
//! - activity ([`dynamics::Activity`]): [`dynamics::Passive`],
//!   [`dynamics::Ballistic`] (self-propulsion) or [`dynamics::Active`] (with
//!   rotational noise drawn from a [`rng::Stream`]).
//!
//! **State**, structure-of-arrays over any storage (`Vec`, arrays, slices):
//! [`Cells`] (`x`, `y`, `p0`, `area`, `perimeter`, `fx`, `fy`), viewed by the kernels
//! as [`CellsMut`] / [`CellsRef`]; [`dynamics::Motion`] (`theta` and the unwrapped
//! displacements); the [`mesh::Mesh`] (triangles, twins, one triangle per cell),
//! with [`mesh::Mesh::build`], [`mesh::Mesh::repair`], [`mesh::Mesh::validate`],
//! [`mesh::Mesh::neighbors`] and [`mesh::Mesh::edges`].
//!
//! **Kernels**, for hosts that assemble their own pipeline:
//! [`update::update`] (filtered mesh repair + measure), [`geometry::measure`],
//! [`forces::forces`], [`forces::energy`], [`dynamics::integrate`]; each with a
//! scalar reference ([`geometry::reference`], [`forces::reference`]) giving the
//! same bits.
//!
//! **Errors**, one type per concern, all `Copy` with a `Display` sentence:
//! [`BoxError`] (box sides), [`LengthError`] (a buffer's length), [`MeshError`]
//! (what the mesh cannot triangulate or repair), [`dynamics::MoveError`] (a blown-up
//! move), [`StepError`] (either, from a step).
//!
//! ```
//! use confluent_core::dynamics::{Fixed, Motion, Passive};
//! use confluent_core::geometry::ShapeRow;
//! use confluent_core::mesh::{BuildWorkspace, Mesh, PlanarPoint};
//! use confluent_core::rng::{Purpose, Stream};
//! use confluent_core::parallel::Split;
//! use confluent_core::{
//!     Cells, Dynamics, Integrator, Moduli, PeriodicBox, StepSizes, Stepper, Workspace,
//! };
//!
//! // 64 cells on a perturbed square lattice, in fixed-size storage.
//! const N: usize = 64;
//! const S: StepSizes = StepSizes::worst_case(N);
//! let bx = PeriodicBox::new(8.0, 8.0)?;
//! let mut cells: Cells<[f64; N]> = Cells::filled(3.9);
//! for i in 0..N {
//!     cells.x[i] = (i % 8) as f64 + 0.5 + 0.03 * (i % 3) as f64;
//!     cells.y[i] = (i / 8) as f64 + 0.5 + 0.02 * (i % 5) as f64;
//! }
//! let mut motion = Motion { theta: [0.0; N], dx: [0.0; N], dy: [0.0; N] };
//! let mut mesh = Mesh::new(N, [[0; 3]; S.triangles], [[0; 3]; S.triangles], [0; N])?;
//! let (mut sigma, mut slack) = ([[0.0; 3]; S.triangles], [0.0; S.triangles]);
//! let mut stack = [0; S.stack];
//! let mut shapes = [ShapeRow::default(); S.shapes];
//! let mut points = vec![PlanarPoint::default(); S.build.points];
//! let (mut tri, mut adj) = (vec![[0; 3]; S.build.triangles], vec![[0; 3]; S.build.triangles]);
//! let (mut bstack, mut edges) = (vec![0; S.build.stack], vec![(0, 0); S.build.edges]);
//! let mut ws = Workspace {
//!     sigma: &mut sigma,
//!     slack: &mut slack,
//!     stack: &mut stack,
//!     shapes: &mut shapes,
//!     predictor: &mut [],
//!     build: BuildWorkspace::new(&mut points, &mut tri, &mut adj, &mut bstack, &mut edges),
//!     split: Split::none(),
//! };
//!
//! let dynamics =
//!     Dynamics { dt: 0.01, mobility: 1.0, max_move: f64::INFINITY, integrator: Integrator::Euler };
//! let stepper = Stepper::new(bx, Moduli::default(), dynamics, Fixed, Passive);
//! let mut rng = Stream::new(1, 0, Purpose::Noise);
//! let mut energy = Vec::new();
//! for _ in 0..100 {
//!     let (mut c, mut m) = (cells.view_mut(), motion.view_mut());
//!     stepper.step(&mut mesh, &mut c, &mut m, &mut ws, &mut rng, |_, _, _, _| {})?;
//!     energy.push(stepper.energy(&cells.view()));
//! }
//! // Overdamped relaxation without activity: the energy never rises.
//! assert!(energy.windows(2).all(|w| w[1] <= w[0]));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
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
pub mod parallel;
pub mod periodic;
pub mod predicates;
pub mod rigidity;
pub mod rng;
pub mod step;
pub mod update;

pub use cells::{Cells, CellsMut, CellsRef};
pub use error::{LengthError, MeshError};
pub use forces::Moduli;
pub use geometry::Precision;
pub use periodic::{BoxError, PeriodicBox};
pub use step::{
    Dynamics, Integrator, MeshFilter, Stage, StepError, StepReport, StepSizes, Stepper, Workspace,
};
