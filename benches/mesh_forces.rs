//! Time per cell for each stage of one force evaluation: mesh repair after a small
//! move, Voronoi geometry, SPV forces (SIMD and scalar reference), and the three
//! together. Record results in docs/benchmarks.md with the command that made them:
//!
//!     cargo bench --bench mesh_forces
//!
//! Each benchmark's element count is the number of cells, so criterion's throughput
//! line reads directly as cells per second.
//!
//! `CELLS=1024,1048576` picks the sizes (default 1024 and 16384; above 10^5 cells
//! the tissue relaxes 30 steps from its random start, not 200, to start quickly).

use confluent_core::{forces, geometry};
use confluent_suite::{Rng, relaxed_tissue};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;

fn stages(c: &mut Criterion) {
    let sizes = std::env::var("CELLS").map_or(vec![1024, 16384], |v| {
        v.split(',')
            .map(|n| {
                n.parse()
                    .expect("CELLS: a list of cell counts, like 1024,16384")
            })
            .collect()
    });
    for n in sizes {
        let mut t = relaxed_tissue(n, 3.8, if n > 100_000 { 30 } else { 200 }, 1);
        let mut g = c.benchmark_group(format!("n{n}"));
        g.throughput(Throughput::Elements(n as u64));
        // A move of the size one dynamics step makes (v0 dt = 1e-3, plus the
        // force term), alternated back and forth so the state stays put.
        let mut rng = Rng::new(2);
        let dx: Vec<f64> = (0..n).map(|_| 2e-3 * rng.normal()).collect();
        let dy: Vec<f64> = (0..n).map(|_| 2e-3 * rng.normal()).collect();
        let mut sign = 1.0;
        let mut shift = |t: &mut confluent::Tissue| {
            sign = -sign;
            for i in 0..n {
                let (x, y) =
                    t.bx.wrap(t.cells.x[i] + sign * dx[i], t.cells.y[i] + sign * dy[i]);
                t.cells.x[i] = x;
                t.cells.y[i] = y;
            }
        };
        g.bench_function(BenchmarkId::new("move", n), |b| {
            b.iter(|| shift(black_box(&mut t)))
        });
        g.bench_function(BenchmarkId::new("move+repair", n), |b| {
            b.iter(|| {
                shift(&mut t);
                black_box(t.repair().unwrap())
            })
        });
        g.bench_function(BenchmarkId::new("measure", n), |b| {
            b.iter(|| t.measure().unwrap())
        });
        g.bench_function(BenchmarkId::new("measure_reference", n), |b| {
            b.iter(|| {
                geometry::reference::measure(
                    &t.mesh,
                    &t.bx,
                    &mut t.cells.view_mut(),
                    &mut t.sigma,
                    &mut t.slack,
                )
                .unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("forces", n), |b| {
            b.iter(|| forces::forces(&t.mesh, &t.bx, &t.moduli, &mut t.cells.view_mut()).unwrap())
        });
        g.bench_function(BenchmarkId::new("forces_reference", n), |b| {
            b.iter(|| {
                forces::reference::forces(&t.mesh, &t.bx, &t.moduli, &mut t.cells.view_mut())
                    .unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("move+update", n), |b| {
            b.iter(|| {
                shift(&mut t);
                black_box(t.update().unwrap())
            })
        });
        // The full evaluation a dynamics step needs: filtered repair and geometry in
        // one pass, then forces.
        g.bench_function(BenchmarkId::new("move+update+forces", n), |b| {
            b.iter(|| {
                shift(&mut t);
                black_box(t.evaluate().unwrap())
            })
        });
        g.bench_function(BenchmarkId::new("build", n), |b| {
            b.iter(|| black_box(t.build().unwrap()))
        });
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = stages
}
criterion_main!(benches);
