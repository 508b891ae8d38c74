//! What lost locality costs: the wall time of steps with the cells in the Hilbert
//! order of their positions (a fresh tissue, or one just renumbered by
//! `run.resort_every`) against the same tissue in another numbering, each with its
//! own fresh mesh build:
//!
//!     cargo build --release --example locality
//!     target/release/examples/locality 262144 20 [KEY=VALUE ...]
//!
//! After 200 relaxation steps it alternates blocks of the given steps in each
//! numbering (five blocks each) and prints ns per cell-step for each, the median
//! and range, and what a renumbering itself costs per cell. The other numbering is
//! random (the limit of a long fluid run), or with `DECAY=K` the run's own after K
//! more steps without renumbering (what a run of that length has come to).

use confluent::config::Scene;
use confluent::simulation::Simulation;
use confluent_core::rng::{Purpose, Stream};
use std::time::Instant;

/// Puts the cell the scene numbers `wanted[i]` at index `i`, every per-cell column
/// with it, and builds the mesh for the new numbering.
fn number_as(sim: &mut Simulation, wanted: &[u32]) -> anyhow::Result<()> {
    let n = wanted.len();
    let mut index_of = vec![0u32; n];
    for i in 0..n {
        index_of[sim.ids.get(i).map_or(i, |&id| id as usize)] = i as u32;
    }
    let order: Vec<u32> = wanted.iter().map(|&id| index_of[id as usize]).collect();
    sim.reorder(&order)?;
    Ok(())
}

/// The median, fastest and slowest of `t`.
fn spread(t: &mut [f64]) -> (f64, f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0], t[t.len() - 1])
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args.first().map_or(Ok(65536), |a| a.parse())?;
    let steps: u64 = args.get(1).map_or(Ok(20), |a| a.parse())?;
    let decay: Option<u64> = std::env::var("DECAY").ok().map(|k| k.parse()).transpose()?;
    let mut sets = vec![
        format!("tissue.cells={n}"),
        "run.relax_steps=200".to_string(),
        "run.steps=100000000".to_string(),
        "run.msd_every=1000".to_string(),
        "run.fit_from_step=0".to_string(),
    ];
    sets.extend(args.iter().skip(2).cloned());
    let mut sim = Simulation::new(Scene::with_overrides("", &sets)?)?;
    sim.run_until(200 + decay.unwrap_or(0), &mut |_| {})?;
    let other: Vec<u32> = match decay {
        // The run's own numbering: the scene's, never renumbered.
        Some(_) => (0..n as u32).collect(),
        None => {
            let mut shuffle = Stream::new(7, 0, Purpose::Initial);
            let mut order: Vec<u32> = (0..n as u32).collect();
            for i in (1..n).rev() {
                let j = (shuffle.uniform() * (i + 1) as f64) as usize;
                order.swap(i, j.min(i));
            }
            order
        }
    };
    let mut times = [Vec::new(), Vec::new()];
    let mut renumbering = Vec::new();
    for block in 0..10 {
        let hilbert = block % 2 == 1;
        if hilbert {
            let t0 = Instant::now();
            sim.renumber()?;
            renumbering.push(t0.elapsed().as_secs_f64() * 1e9 / n as f64);
        } else {
            number_as(&mut sim, &other)?;
        }
        // One step untimed: it refills the caches in the new numbering.
        sim.run_until(sim.step + 1, &mut |_| {})?;
        let t0 = Instant::now();
        sim.run_until(sim.step + steps, &mut |_| {})?;
        let ns = t0.elapsed().as_secs_f64() * 1e9 / (steps as f64 * n as f64);
        times[usize::from(hilbert)].push(ns);
    }
    let name = match decay {
        Some(k) => format!("after {k} steps"),
        None => "random".to_string(),
    };
    for (name, t) in [name.as_str(), "hilbert"].iter().zip(&mut times) {
        let (median, low, high) = spread(t);
        println!("{name:16} {median:7.1} ns per cell-step [{low:.1}-{high:.1}]");
    }
    let (median, low, high) = spread(&mut renumbering);
    println!("renumbering {median:.0} ns per cell [{low:.0}-{high:.0}]");
    Ok(())
}
