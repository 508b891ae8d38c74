//! Soak run: one scene for STEPS production steps after its relaxation, the mesh
//! validated and every position, area, perimeter and force checked finite every
//! 10^4 production steps; prints one summary line and exits non-zero on a failure.
//!
//!     cargo run --release --example soak -- 1000000 disorder.kind=cell
//!
//! Defaults: tissue.cells=256, run.relax_steps=10000, run.steps=STEPS; keys given
//! replace them. Results and commands: docs/robustness.md.

use confluent_suite::soak::soak;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(Ok(steps)) = args.first().map(|a| a.parse::<u64>()) else {
        eprintln!("usage: soak STEPS [KEY=VALUE]...");
        std::process::exit(2);
    };
    let given = &args[1..];
    let mut sets: Vec<String> = [
        "tissue.cells=256".to_string(),
        "run.relax_steps=10000".to_string(),
        format!("run.steps={steps}"),
    ]
    .into_iter()
    .filter(|d| {
        !given
            .iter()
            .any(|g| g.split('=').next() == d.split('=').next())
    })
    .collect();
    sets.extend(given.iter().cloned());
    match soak(&sets, 10_000) {
        Ok(s) => println!("{}: {s}", given.join(" ")),
        Err(e) => {
            println!("{}: FAILED: {e}", given.join(" "));
            std::process::exit(1);
        }
    }
}
