//! A host without std: a perturbed hexagonal tissue in static-size buffers, sized by
//! core's `StepSizes`, stepped by core's `Stepper` with a host force.
#![no_std]

use confluent_core::dynamics::{Ballistic, Fixed, Motion};
use confluent_core::geometry::ShapeRow;
use confluent_core::mesh::{BuildWorkspace, Mesh, PlanarPoint};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::parallel::Split;
use confluent_core::{
    Cells, Dynamics, Integrator, Moduli, PeriodicBox, StepSizes, Stepper, Workspace,
};

const NX: usize = 8;
const N: usize = NX * NX;
const S: StepSizes = StepSizes::worst_case(N);

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Total SPV energy of the tissue after ten steps (negative: an error).
#[unsafe(no_mangle)]
pub extern "C" fn confluent_nostd_energy() -> f64 {
    let ly = NX as f64 * 0.866_025_403_784_438_6;
    let Ok(bx) = PeriodicBox::new(NX as f64, ly) else {
        return -1.0;
    };
    let mut cells: Cells<[f64; N]> = Cells::filled(3.8);
    for k in 0..N {
        let (i, j) = (k % NX, k / NX);
        cells.x[k] = i as f64 + 0.5 * (j % 2) as f64 + 0.01 * ((k * 7 % 5) as f64);
        cells.y[k] = j as f64 * 0.866_025_403_784_438_6 + 0.01 * ((k * 3 % 4) as f64);
    }
    let mut motion = Motion {
        theta: [0.0; N],
        dx: [0.0; N],
        dy: [0.0; N],
    };
    let Ok(mut mesh) = Mesh::new(
        N,
        [[0u32; 3]; S.triangles],
        [[0u32; 3]; S.triangles],
        [0u32; N],
    ) else {
        return -2.0;
    };
    let mut sigma = [[0.0f64; 3]; S.triangles];
    let mut slack = [0.0f64; S.triangles];
    let mut stack = [0u32; S.stack];
    let mut shapes = [ShapeRow::default(); S.shapes];
    let mut pts = [PlanarPoint::default(); S.build.points];
    let mut tri = [[0u32; 3]; S.build.triangles];
    let mut adj = [[0u32; 3]; S.build.triangles];
    let mut bstack = [0u32; S.build.stack];
    let mut edges = [(0u64, 0u32); S.build.edges];
    let mut ws = Workspace {
        sigma: &mut sigma,
        slack: &mut slack,
        stack: &mut stack,
        shapes: &mut shapes,
        predictor: &mut [],
        build: BuildWorkspace::new(&mut pts, &mut tri, &mut adj, &mut bstack, &mut edges),
        split: Split::none(),
    };
    let dynamics = Dynamics {
        dt: 0.01,
        mobility: 1.0,
        max_move: f64::INFINITY,
        integrator: Integrator::Euler,
    };
    let moduli = Moduli::default();
    let stepper = Stepper::new(bx, moduli, dynamics, Fixed, Ballistic { v0: 0.1 });
    let mut noise = Stream::new(1, 0, Purpose::Noise);
    for _ in 0..10 {
        let (mut c, mut m) = (cells.view_mut(), motion.view_mut());
        if stepper
            .step(&mut mesh, &mut c, &mut m, &mut ws, &mut noise, |c, _, _, _| {
                c.fx[0] += 0.5
            })
            .is_err()
        {
            return -3.0;
        }
    }
    stepper.energy(&cells.view())
}
