//! A host without std: builds the mesh of a perturbed hexagonal tissue in static
//! buffers, measures it and computes its forces.
#![no_std]

use confluent_core::mesh::{BuildWorkspace, Mesh, MeshLayout, PlanarPoint};
use confluent_core::{Cells, Moduli, PeriodicBox, forces, geometry};

const NX: usize = 8;
const N: usize = NX * NX;
const TRI: usize = MeshLayout::for_cells(N).triangles;
const WS_POINTS: usize = BuildWorkspace::sizes(N, 9 * N).points;
const WS_TRIANGLES: usize = BuildWorkspace::sizes(N, 9 * N).triangles;
const WS_STACK: usize = BuildWorkspace::sizes(N, 9 * N).stack;
const WS_EDGES: usize = BuildWorkspace::sizes(N, 9 * N).edges;

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Total SPV energy of the tissue (negative: an error).
#[unsafe(no_mangle)]
pub extern "C" fn confluent_nostd_energy() -> f64 {
    let ly = NX as f64 * 0.866_025_403_784_438_6;
    let Ok(bx) = PeriodicBox::new(NX as f64, ly) else {
        return -1.0;
    };
    let mut cells = Cells {
        x: [0.0; N],
        y: [0.0; N],
        p0: [3.8; N],
        area: [0.0; N],
        perimeter: [0.0; N],
        fx: [0.0; N],
        fy: [0.0; N],
    };
    for k in 0..N {
        let (i, j) = (k % NX, k / NX);
        cells.x[k] = i as f64 + 0.5 * (j % 2) as f64 + 0.01 * ((k * 7 % 5) as f64);
        cells.y[k] = j as f64 * 0.866_025_403_784_438_6 + 0.01 * ((k * 3 % 4) as f64);
    }
    let Ok(mut mesh) = Mesh::new(N, [[0u32; 3]; TRI], [[0u32; 3]; TRI], [0u32; N]) else {
        return -2.0;
    };
    let mut pts = [PlanarPoint::default(); WS_POINTS];
    let mut tri = [[0u32; 3]; WS_TRIANGLES];
    let mut adj = [[0u32; 3]; WS_TRIANGLES];
    let mut stack = [0u32; WS_STACK];
    let mut edges = [(0u64, 0u32); WS_EDGES];
    let mut ws = BuildWorkspace::new(&mut pts, &mut tri, &mut adj, &mut stack, &mut edges);
    if mesh.build(&bx, &cells.x, &cells.y, &mut ws).is_err() {
        return -3.0;
    }
    let mut sigma = [[0.0f64; 4]; TRI];
    let moduli = Moduli::default();
    if geometry::measure(&mesh, &bx, &mut cells, &mut sigma).is_err()
        || forces::forces(&mesh, &bx, &moduli, &mut cells, &sigma).is_err()
    {
        return -4.0;
    }
    forces::energy(&cells, &moduli)
}
