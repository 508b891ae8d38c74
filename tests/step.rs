//! Core's step against its own stages, and the step's guarantees to a host: a
//! retry after a too-small workspace continues exactly, and a host's force counts
//! once per step, and the shape cache changes no bit.

use confluent_core::dynamics::{Active, Fixed, Motion, Passive, integrate};
use confluent_core::geometry::ShapeRow;
use confluent_core::mesh::{BuildWorkspace, Mesh, PlanarPoint};
use confluent_core::parallel::Split;
use confluent_core::rng::{Purpose, Stream};
use confluent_core::step::StepError;
use confluent_core::{
    Cells, Dynamics, Integrator, MeshError, MeshFilter, Moduli, Precision, StepSizes, Stepper,
    Workspace, forces, geometry, update,
};
use confluent_suite::{Points, Rng};

/// Everything a host owns for a step, in `Vec`s sized by [`StepSizes`].
struct Host {
    cells: Cells<Vec<f64>>,
    motion: Motion<Vec<f64>>,
    mesh: Mesh<Vec<[u32; 3]>, Vec<u32>>,
    sigma: Vec<[f64; 3]>,
    slack: Vec<f64>,
    stack: Vec<u32>,
    shapes: Vec<ShapeRow>,
    predictor: Vec<f64>,
    points: Vec<PlanarPoint>,
    tri: Vec<[u32; 3]>,
    adj: Vec<[u32; 3]>,
    bstack: Vec<u32>,
    edges: Vec<(u64, u32)>,
}

impl Host {
    /// Cells at `p`, the mesh unbuilt, a build workspace for `planar_points`.
    fn new(p: &Points, planar_points: usize) -> Self {
        let n = p.len();
        let s = StepSizes::with_build_points(n, planar_points);
        let mut rng = Rng::new(3);
        Self {
            cells: Cells {
                x: p.x.clone(),
                y: p.y.clone(),
                p0: vec![3.85; n],
                area: vec![0.0; n],
                perimeter: vec![0.0; n],
                fx: vec![0.0; n],
                fy: vec![0.0; n],
            },
            motion: Motion {
                theta: (0..n).map(|_| 6.3 * rng.uniform()).collect(),
                dx: vec![0.0; n],
                dy: vec![0.0; n],
            },
            mesh: Mesh::new(
                n,
                vec![[0; 3]; s.triangles],
                vec![[0; 3]; s.triangles],
                vec![0; s.cells],
            )
            .unwrap(),
            sigma: vec![[0.0; 3]; s.triangles],
            slack: vec![0.0; s.triangles],
            stack: vec![0; s.stack],
            shapes: vec![ShapeRow::default(); s.shapes],
            predictor: vec![0.0; s.predictor],
            points: vec![PlanarPoint::default(); s.build.points],
            tri: vec![[0; 3]; s.build.triangles],
            adj: vec![[0; 3]; s.build.triangles],
            bstack: vec![0; s.build.stack],
            edges: vec![(0, 0); s.build.edges],
        }
    }

    fn step<A: confluent_core::dynamics::Activity>(
        &mut self,
        stepper: &Stepper<Fixed, A>,
        rng: &mut Stream,
        push: f64,
    ) -> Result<confluent_core::StepReport, StepError> {
        let mut ws = Workspace {
            sigma: &mut self.sigma,
            slack: &mut self.slack,
            stack: &mut self.stack,
            shapes: &mut self.shapes,
            predictor: &mut self.predictor,
            build: BuildWorkspace::new(
                &mut self.points,
                &mut self.tri,
                &mut self.adj,
                &mut self.bstack,
                &mut self.edges,
            ),
            split: Split::none(),
        };
        let (mut c, mut m) = (self.cells.view_mut(), self.motion.view_mut());
        stepper.step(
            &mut self.mesh,
            &mut c,
            &mut m,
            &mut ws,
            rng,
            |c, _, _, _| c.fx[0] += push,
        )
    }
}

fn points() -> Points {
    Points::hexagonal(16, 16).jitter(0.2, &mut Rng::new(5))
}

const DYNAMICS: Dynamics = Dynamics {
    dt: 0.01,
    mobility: 1.0,
    max_move: f64::INFINITY,
    integrator: Integrator::Euler,
};

const ACTIVE: Active = Active {
    v0: 0.3,
    rotational_diffusion: 1.0,
};

/// The step is its stages in order: the kernels called by hand, with the host's
/// force added between forces and the move, give the same bits over 200 steps.
#[test]
fn the_step_is_its_stages() {
    let p = points();
    let n = p.len();
    let stepper = Stepper::new(p.bx, Moduli::default(), DYNAMICS, Fixed, ACTIVE);
    let mut host = Host::new(&p, 9 * n);
    let mut by_hand = Host::new(&p, 9 * n);
    let (mut r1, mut r2) = (
        Stream::new(1, 0, Purpose::Noise),
        Stream::new(1, 0, Purpose::Noise),
    );
    let mut rebuilt = 0;
    for step in 0..200 {
        rebuilt += u32::from(host.step(&stepper, &mut r1, 0.7).unwrap().rebuilt);
        let h = &mut by_hand;
        if step == 0 {
            let mut ws = BuildWorkspace::new(
                &mut h.points,
                &mut h.tri,
                &mut h.adj,
                &mut h.bstack,
                &mut h.edges,
            );
            h.mesh
                .build(&p.bx, &h.cells.x, &h.cells.y, &mut ws)
                .unwrap();
        }
        let c = &mut h.cells.view_mut();
        let (sigma, slack) = (&mut h.sigma, &mut h.slack);
        update::update(&mut h.mesh, &p.bx, c, sigma, slack, &mut h.stack).unwrap();
        forces::forces(&h.mesh, &p.bx, &Moduli::default(), c).unwrap();
        c.fx[0] += 0.7;
        let m = &mut h.motion.view_mut();
        integrate(&p.bx, c, m, &ACTIVE, 0.01, 1.0, &mut r2).unwrap();
    }
    // The first step builds the unbuilt mesh; no move here inverts a triangle.
    assert_eq!(rebuilt, 1);
    assert_eq!(host.cells, by_hand.cells);
    assert_eq!(host.motion, by_hand.motion);
    assert_eq!(host.mesh.triangles(), by_hand.mesh.triangles());
    assert_eq!(host.mesh.adjacency(), by_hand.mesh.adjacency());
}

/// The shape cache the geometry keeps for the forces changes no bit: steps with
/// one and without, for either integrator, precision and mesh filter, give the
/// same cells and motion, through flips and the refresh of the triangles they
/// rewrite; and the forces did read it. An odd number of cells leaves triangles
/// past the last whole block (for f64 and f32 lanes), which are not cached.
#[test]
fn the_shape_cache_changes_no_bit() {
    let mut p = points();
    // 255 cells, 510 triangles: tails of 2 (f64) and 6 (f32).
    p.x.pop();
    p.y.pop();
    let n = p.len();
    let filters = [MeshFilter::Certified, MeshFilter::Exact];
    for (integrator, filter) in [Integrator::Euler, Integrator::Heun]
        .into_iter()
        .flat_map(|i| filters.map(|f| (i, f)))
    {
        for precision in [Precision::F64, Precision::F32] {
            let dynamics = Dynamics {
                integrator,
                ..DYNAMICS
            };
            let stepper = Stepper::new(p.bx, Moduli::default(), dynamics, Fixed, ACTIVE)
                .with_precision(precision)
                .with_mesh_filter(filter);
            let (mut cached, mut fresh) = (Host::new(&p, 9 * n), Host::new(&p, 9 * n));
            assert!(
                !cached.shapes.is_empty(),
                "StepSizes gives {n} cells a cache"
            );
            fresh.shapes.clear();
            let (mut r1, mut r2) = (
                Stream::new(1, 0, Purpose::Noise),
                Stream::new(1, 0, Purpose::Noise),
            );
            let mut flips = 0;
            for step in 0..150 {
                flips += cached.step(&stepper, &mut r1, 0.0).unwrap().flips;
                fresh.step(&stepper, &mut r2, 0.0).unwrap();
                let what = format!("{integrator:?}, {filter:?}, {precision:?}, step {step}");
                assert!(
                    geometry::holds_shapes(&cached.shapes, &cached.mesh, precision),
                    "{what}: the forces read no cache"
                );
                assert_eq!(cached.cells, fresh.cells, "{what}");
                assert_eq!(cached.motion, fresh.motion, "{what}");
            }
            assert!(flips > 20, "{flips} flips");
        }
    }
}

/// A build workspace too small for the images fails the step before any cell
/// moves; grown, the same step goes on exactly as with a large workspace.
#[test]
fn a_step_retried_after_a_small_workspace_continues_exactly() {
    let p = points();
    let n = p.len();
    let stepper = Stepper::new(p.bx, Moduli::default(), DYNAMICS, Fixed, ACTIVE);
    let mut small = Host::new(&p, n);
    let before = (small.cells.x.clone(), small.motion.clone());
    let mut rng = Stream::new(2, 0, Purpose::Noise);
    let e = small.step(&stepper, &mut rng, 0.0).unwrap_err();
    let StepError::Mesh(MeshError::WorkspaceTooSmall { needed_points, .. }) = e else {
        panic!("{e:?}");
    };
    assert!(needed_points > n, "{needed_points}");
    assert_eq!((small.cells.x.clone(), small.motion.clone()), before);
    assert!(!small.mesh.is_ready());
    // Grown to what the build asked for.
    let mut grown = Host::new(&p, needed_points);
    grown.cells = small.cells.clone();
    grown.motion = small.motion.clone();
    let mut large = Host::new(&p, 9 * n);
    let mut r_large = Stream::new(2, 0, Purpose::Noise);
    for _ in 0..50 {
        grown.step(&stepper, &mut rng, 0.0).unwrap();
        large.step(&stepper, &mut r_large, 0.0).unwrap();
    }
    assert_eq!(grown.cells, large.cells);
    assert_eq!(grown.motion, large.motion);
}

/// Without mechanics (an active gas) the step computes no forces, so a host's force
/// moves a cell by exactly `dt μ f` per step: it is not accumulated across steps.
#[test]
fn a_host_force_counts_once_per_step_without_mechanics() {
    let p = points();
    let gas = Moduli {
        area: 0.0,
        perimeter: 0.0,
        preferred_area: 1.0,
    };
    let stepper = Stepper::new(p.bx, gas, DYNAMICS, Fixed, Passive);
    let mut host = Host::new(&p, 9 * p.len());
    let mut rng = Stream::new(4, 0, Purpose::Noise);
    for _ in 0..10 {
        let r = host.step(&stepper, &mut rng, 2.0).unwrap();
        assert!(!r.rebuilt && r.flips == 0);
    }
    assert!((host.motion.dx[0] - 10.0 * 0.01 * 2.0).abs() < 1e-15);
    assert_eq!(host.motion.dx[1], 0.0);
    assert!(!host.mesh.is_ready(), "an active gas keeps no mesh");
}
