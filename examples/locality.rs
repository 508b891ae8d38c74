//! What lost locality costs: the wall time of steps with the cells in the Hilbert
//! order of their positions (a fresh tissue, or one just renumbered), against the
//! same tissue with its cells numbered at random (the limit of a long fluid run
//! without `run.resort_every`), each numbering with its own fresh mesh build:
//!
//!     cargo build --release --example locality
//!     target/release/examples/locality 262144 20 [KEY=VALUE ...]
//!
//! prints ns per cell-step for each numbering, alternating blocks of the given
//! steps (five blocks each, the median and range), after 200 relaxation steps,
//! and what a renumbering itself costs per cell (`Simulation::renumber`).

use confluent::config::Scene;
use confluent::simulation::Simulation;
use confluent::tissue::permuted;
use confluent_core::rng::{Purpose, Stream};
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args.first().map_or(Ok(65536), |a| a.parse())?;
    let steps: u64 = args.get(1).map_or(Ok(20), |a| a.parse())?;
    let mut sets = vec![
        format!("tissue.cells={n}"),
        "run.relax_steps=200".to_string(),
        "run.steps=1000000".to_string(),
        "run.msd_every=1000".to_string(),
        "run.fit_from_step=0".to_string(),
    ];
    sets.extend(args.iter().skip(2).cloned());
    let mut sim = Simulation::new(Scene::with_overrides("", &sets)?)?;
    sim.run_until(200, &mut |_| {})?;
    let mut shuffle = Stream::new(7, 0, Purpose::Initial);
    let mut times = [Vec::new(), Vec::new()];
    let mut renumbering = Vec::new();
    for block in 0..10 {
        let random = block % 2 == 1;
        if random {
            let mut order: Vec<u32> = (0..n as u32).collect();
            for i in (1..n).rev() {
                let j = (shuffle.uniform() * (i + 1) as f64) as usize;
                order.swap(i, j.min(i));
            }
            let c = &mut sim.tissue.cells;
            for col in [&mut c.x, &mut c.y, &mut c.p0] {
                let moved = permuted(col, &order);
                col.copy_from_slice(&moved);
            }
            let m = &mut sim.motion;
            for col in [&mut m.theta, &mut m.dx, &mut m.dy] {
                let moved = permuted(col, &order);
                col.copy_from_slice(&moved);
            }
            sim.last_tiles.clear();
            sim.tissue.build()?;
        } else {
            let t0 = Instant::now();
            sim.renumber()?;
            renumbering.push(t0.elapsed().as_secs_f64() * 1e9 / n as f64);
        }
        // One step untimed: it refills the caches of the new numbering.
        sim.run_until(sim.step + 1, &mut |_| {})?;
        let t0 = Instant::now();
        sim.run_until(sim.step + steps, &mut |_| {})?;
        let ns = t0.elapsed().as_secs_f64() * 1e9 / (steps as f64 * n as f64);
        times[usize::from(random)].push(ns);
    }
    for (name, t) in ["hilbert", "random"].iter().zip(&mut times) {
        t.sort_by(f64::total_cmp);
        println!(
            "{name:8} {:7.1} ns per cell-step [{:.1}-{:.1}]",
            t[t.len() / 2],
            t[0],
            t[t.len() - 1]
        );
    }
    renumbering.sort_by(f64::total_cmp);
    println!(
        "renumbering {:.0} ns per cell [{:.0}-{:.0}]",
        renumbering[renumbering.len() / 2],
        renumbering[0],
        renumbering[renumbering.len() - 1]
    );
    Ok(())
}
