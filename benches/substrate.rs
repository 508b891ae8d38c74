//! Substrate generation and periodic disk averaging at the study's largest size:
//! 4096 x 4096 tiles (N = 16384 cells, tile 1/32) with xi = 2 (3209 tiles per disk).
//!
//!     cargo bench --bench substrate

use confluent::substrate::Field;
use confluent_core::rng::{Purpose, Stream};
use criterion::{Criterion, criterion_group, criterion_main};

fn substrate(c: &mut Criterion) {
    let mut g = c.benchmark_group("substrate_4096");
    g.sample_size(10);
    g.bench_function("generate", |b| {
        b.iter(|| {
            let mut rng = Stream::new(1, 0, Purpose::Disorder);
            Field::gaussian(4096, 0.03125, 3.85, 0.184, &mut rng)
        })
    });
    let mut rng = Stream::new(1, 0, Purpose::Disorder);
    let f = Field::gaussian(4096, 0.03125, 3.85, 0.184, &mut rng);
    for xi in [0.5, 2.0] {
        g.bench_function(format!("average_xi{xi}"), |b| b.iter(|| f.disk_average(xi)));
    }
    g.finish();
}

criterion_group!(benches, substrate);
criterion_main!(benches);
