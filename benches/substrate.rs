//! Substrate generation and periodic disk averaging at the study's largest size:
//! 4096 x 4096 tiles (N = 16384 cells, tile 1/32) with xi = 2 (3209 tiles per disk).
//!
//!     cargo bench --bench substrate

use confluent::substrate::Field;
use confluent_core::PeriodicBox;
use confluent_core::dynamics::GaussianTiles;
use criterion::{Criterion, criterion_group, criterion_main};

fn substrate(c: &mut Criterion) {
    let mut g = c.benchmark_group("substrate_4096");
    g.sample_size(10);
    let bx = PeriodicBox::new(128.0, 128.0).unwrap();
    let tiles = GaussianTiles::new(&bx, 1, 4096, 4096, 3.85, 0.184);
    g.bench_function("generate", |b| {
        b.iter(|| Field::from_tiles(&tiles, 0.03125))
    });
    for xi in [0.5, 2.0] {
        g.bench_function(format!("average_xi{xi}"), |b| {
            b.iter(|| Field::averaged(&tiles, 0.03125, xi, &|_| {}))
        });
    }
    g.finish();
}

criterion_group!(benches, substrate);
criterion_main!(benches);
