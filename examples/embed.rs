//! Embedding confluent-core in a host simulator.
//!
//! The host owns every buffer (here `Vec`s; a `no_std` host can lend static arrays)
//! and drives the SPV step itself, adding its own per-cell force between the SPV
//! force evaluation and the move. Here the host is a toy "optical trap" pulling the
//! first cell towards the box centre; its neighbours follow, squeezed.
//!
//!     cargo run --release --example embed

use confluent_core::dynamics::{Active, Fixed, Motion, ShapeIndex, integrate};
use confluent_core::mesh::{BuildWorkspace, Mesh, MeshLayout, PlanarPoint};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::{Cells, MeshError, Moduli, PeriodicBox, forces, update};

fn main() -> Result<(), MeshError> {
    let n = 400;
    let l = (n as f64).sqrt();
    let bx = PeriodicBox::new(l, l)?;
    let mut rng = Stream::new(7, 0, Purpose::Initial);

    // Buffers, sized by core.
    let layout = MeshLayout::for_cells(n);
    let mut mesh = Mesh::new(
        n,
        vec![[0u32; 3]; layout.triangles],
        vec![[0u32; 3]; layout.triangles],
        vec![0u32; layout.cells],
    )?;
    let col = |v: f64| vec![v; n];
    let mut cells = Cells {
        x: (0..n).map(|_| l * rng.uniform()).collect(),
        y: (0..n).map(|_| l * rng.uniform()).collect(),
        p0: col(3.7),
        area: col(0.0),
        perimeter: col(0.0),
        fx: col(0.0),
        fy: col(0.0),
    };
    let mut motion = Motion {
        theta: (0..n)
            .map(|_| std::f64::consts::TAU * rng.uniform())
            .collect(),
        dx: col(0.0),
        dy: col(0.0),
    };
    let mut sigma = vec![[0.0f64; 4]; layout.triangles];
    let mut stack = vec![0u32; 3 * n];
    // Room for a full 3 x 3 replication: enough for any configuration the build
    // accepts with a band up to one box (typical tissues need about n + 10 sqrt(n)).
    let sizes = BuildWorkspace::sizes(n, 9 * n);
    let mut ws_points = vec![PlanarPoint::default(); sizes.points];
    let mut ws_tri = vec![[0u32; 3]; sizes.triangles];
    let mut ws_adj = vec![[0u32; 3]; sizes.triangles];
    let mut ws_stack = vec![0u32; sizes.stack];
    let mut ws_edges = vec![(0u64, 0u32); sizes.edges];
    let mut build = |mesh: &mut Mesh<_, _>, cells: &Cells<Vec<f64>>| {
        let mut ws = BuildWorkspace::new(
            &mut ws_points,
            &mut ws_tri,
            &mut ws_adj,
            &mut ws_stack,
            &mut ws_edges,
        );
        mesh.build(&bx, &cells.x, &cells.y, &mut ws).map(|_| ())
    };
    build(&mut mesh, &cells)?;

    let moduli = Moduli::default();
    let activity = Active {
        v0: 0.05,
        rotational_diffusion: 1.0,
    };
    let mut noise = Stream::new(7, 0, Purpose::Noise);
    let (dt, mobility) = (0.01, 1.0);
    let trap = (0.5 * l, 0.5 * l);
    for step in 0..=5000 {
        // 1. The scene's shape-index source (fixed here: nothing to do).
        Fixed.refresh(&cells.x, &cells.y, &mut cells.p0);
        // 2. Repair the mesh and measure; rebuild if a move inverted a triangle.
        match update::update(&mut mesh, &bx, &mut cells, &mut sigma, &mut stack) {
            Err(MeshError::Inverted { .. }) => {
                build(&mut mesh, &cells)?;
                update::update(&mut mesh, &bx, &mut cells, &mut sigma, &mut stack)?;
            }
            other => {
                other?;
            }
        }
        // 3. SPV forces.
        forces::forces(&mesh, &bx, &moduli, &mut cells, &sigma)?;
        let energy = forces::energy(&cells, &moduli);
        // 4. The host's own force: a harmonic trap on cell 0.
        let (dx, dy) = bx.min_image(trap.0 - cells.x[0], trap.1 - cells.y[0]);
        cells.fx[0] += 0.5 * dx;
        cells.fy[0] += 0.5 * dy;
        if step % 1000 == 0 {
            println!(
                "step {step:5}  energy/cell {:.5}  cell 0 at ({:.3}, {:.3}), {:.3} from the trap",
                energy / n as f64,
                cells.x[0],
                cells.y[0],
                dx.hypot(dy)
            );
        }
        // 5. Move.
        integrate(
            &bx,
            &mut cells,
            &mut motion,
            &activity,
            dt,
            mobility,
            &mut noise,
        )?;
    }
    Ok(())
}
