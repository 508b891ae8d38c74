//! Full dynamics step per cell for each scene: shape-index source, mesh repair,
//! geometry, forces, self-propulsion, noise, move. Record results in
//! docs/benchmarks.md:
//!
//!     cargo bench --bench step
//!
//! Each scene is relaxed for 2000 steps first; a benchmark iteration is one step.
//! The element count is N, so criterion's throughput is cell-steps per second.

use confluent::config::Scene;
use confluent::simulation::Simulation;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

fn scene(n: usize, sets: &[&str]) -> Scene {
    let mut all: Vec<String> = vec![
        format!("tissue.cells={n}"),
        "run.relax_steps=2000".into(),
        "run.steps=1000000000".into(),
        "run.msd_every=1000".into(),
        "run.fit_from_step=0".into(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    Scene::with_overrides("", &all).unwrap()
}

fn steps(c: &mut Criterion) {
    let scenes: [(&str, &[&str]); 6] = [
        ("H", &["disorder.kind=none", "disorder.sigma=0"]),
        ("C", &["disorder.kind=cell", "disorder.sigma=0.184"]),
        ("S", &["disorder.kind=substrate", "disorder.sigma=0.184"]),
        ("S_sigma0", &["disorder.kind=substrate", "disorder.sigma=0"]),
        (
            "H_noise_off",
            &[
                "disorder.kind=none",
                "disorder.sigma=0",
                "motility.rotational_diffusion=0",
            ],
        ),
        (
            "H_passive",
            &["disorder.kind=none", "disorder.sigma=0", "motility.v0=0"],
        ),
    ];
    for n in [1024usize, 16384] {
        let mut g = c.benchmark_group(format!("step_n{n}"));
        g.throughput(Throughput::Elements(n as u64));
        for (name, sets) in scenes {
            let mut sim = Simulation::new(scene(n, sets)).unwrap();
            let mut hook = |_: &mut confluent_core::CellsMut<'_>| {};
            sim.run_until(2000, &mut hook).unwrap();
            g.bench_function(BenchmarkId::new(name, n), |b| {
                b.iter(|| {
                    let next = sim.step + 1;
                    sim.run_until(next, &mut hook).unwrap()
                })
            });
        }
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = steps
}
criterion_main!(benches);
