//! Runs a scene for a given number of steps after 500 relaxation steps; used to
//! count instructions per cell-step under valgrind, a measure that, unlike wall
//! time on a shared machine, repeats exactly:
//!
//!     cargo build --release --example step_cost
//!     valgrind --tool=callgrind --callgrind-out-file=/dev/null \
//!         target/release/examples/step_cost 1024 100 disorder.kind=cell
//!
//! The difference between two step counts, divided by the extra steps and N, is the
//! instructions per cell-step (see docs/benchmarks.md). `THREADS=T` splits the step
//! over T threads (valgrind runs them one at a time, and counts each function's
//! instructions: what stays serial shows in the functions outside the parts).

use confluent::config::Scene;
use confluent::simulation::Simulation;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args.first().map_or(Ok(1024), |a| a.parse())?;
    let steps: u64 = args.get(1).map_or(Ok(100), |a| a.parse())?;
    let mut sets = vec![
        format!("tissue.cells={n}"),
        "run.relax_steps=500".to_string(),
        "run.steps=1000000".to_string(),
        "run.msd_every=1000".to_string(),
        "run.fit_from_step=0".to_string(),
    ];
    // Keys given on the command line replace these.
    let given: Vec<&str> = args
        .iter()
        .skip(2)
        .filter_map(|a| a.split('=').next())
        .collect();
    sets.retain(|s| !given.contains(&s.split('=').next().unwrap_or("")));
    sets.extend(args.iter().skip(2).cloned());
    let mut sim = Simulation::new(Scene::with_overrides("", &sets)?)?;
    if let Ok(t) = std::env::var("THREADS") {
        sim.tissue.set_threads(t.parse()?)?;
    }
    let mut hook = |_: &mut confluent_core::CellsMut<'_>| {};
    sim.run_until(500 + steps, &mut hook)?;
    println!(
        "{} steps, {} flips, {} rebuilds",
        sim.step, sim.counters.flips, sim.counters.rebuilds
    );
    Ok(())
}
