//! Soak runs: a scene run for many production steps and checked as it goes, shared
//! by `examples/soak.rs` (the long runs) and `tests/soak.rs` (the CI version).

use confluent::config::Scene;
use confluent::simulation::{MeshCounters, Simulation};
use std::time::Instant;

/// What a soak run measured.
#[derive(Clone, Debug)]
pub struct Soak {
    /// Production steps.
    pub steps: u64,
    /// Mesh validations passed (one at the start of production, then every `every`
    /// production steps and at the end).
    pub validations: u64,
    /// Smallest and largest energy per cell at the validations.
    pub energy: (f64, f64),
    /// Non-finite positions, areas, perimeters and forces seen at the validations.
    pub non_finite: u64,
    /// Mesh counters of the relaxation.
    pub relaxation: MeshCounters,
    /// Mesh counters of production alone.
    pub production: MeshCounters,
    /// Wall time, relaxation included.
    pub wall_seconds: f64,
}

impl std::fmt::Display for Soak {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (p, r) = (&self.production, &self.relaxation);
        write!(
            f,
            "{} steps, {} validations ok, energy/cell {:.6}..{:.6}, flips {}, recoveries {}, rebuilds {}, exact tests {}, coarse steps {} (longest move {:.3}) (relaxation: flips {}, recoveries {}, rebuilds {}), non-finite {}, wall {:.1} s",
            self.steps,
            self.validations,
            self.energy.0,
            self.energy.1,
            p.flips,
            p.recoveries,
            p.rebuilds,
            p.exact_tests,
            p.coarse_steps,
            p.longest_move,
            r.flips,
            r.recoveries,
            r.rebuilds,
            self.non_finite,
            self.wall_seconds
        )
    }
}

fn minus(a: MeshCounters, b: MeshCounters) -> MeshCounters {
    MeshCounters {
        flips: a.flips - b.flips,
        rebuilds: a.rebuilds - b.rebuilds,
        production_rebuilds: a.production_rebuilds - b.production_rebuilds,
        recoveries: a.recoveries - b.recoveries,
        production_inversions: a.production_inversions - b.production_inversions,
        exact_tests: a.exact_tests - b.exact_tests,
        serial_fallbacks: a.serial_fallbacks - b.serial_fallbacks,
        renumberings: a.renumberings - b.renumberings,
        coarse_steps: a.coarse_steps - b.coarse_steps,
        longest_move: a.longest_move,
    }
}

/// Runs the scene given by `sets` (`KEY=VALUE`, over the defaults) through its
/// relaxation and `run.steps` production steps, validating the mesh and checking
/// that every position, area, perimeter and force is finite every `every` production
/// steps. Errors on the first failure: the dynamics stopping, an invalid mesh or a
/// non-finite value.
///
/// A step measures the positions, then moves the cells: between steps the mesh is
/// the Delaunay triangulation of the positions before the last move. So each check
/// takes the positions after `k` moves, runs the step that repairs the mesh for them
/// (and moves on), and validates the mesh against those positions. The trajectory
/// is the one of an unchecked run.
pub fn soak(sets: &[String], every: u64) -> Result<Soak, String> {
    let start = Instant::now();
    let scene = Scene::with_overrides("", sets).map_err(|e| format!("{e:#}"))?;
    let mut sim = Simulation::new(scene).map_err(|e| format!("{e:#}"))?;
    checked(&mut sim, every, start).map_err(|e| {
        let (c, r) = (&sim.counters, sim.scene.run.relax_steps);
        format!(
            "{e} (at step {} of the run, relaxation {r}; flips {}, rebuilds {} so far)",
            sim.step, c.flips, c.rebuilds
        )
    })
}

fn checked(sim: &mut Simulation, every: u64, start: Instant) -> Result<Soak, String> {
    let (relax, steps) = (sim.scene.run.relax_steps, sim.scene.run.steps);
    let n = sim.tissue.len() as f64;
    let mut hook = |_: &mut confluent_core::CellsMut<'_>| {};
    let mut run = |sim: &mut Simulation, target: u64| {
        sim.run_until(target, &mut hook)
            .map_err(|e| format!("{e:#}"))
    };
    run(sim, relax)?;
    let relaxation = sim.counters;
    let mut out = Soak {
        steps,
        validations: 0,
        energy: (f64::INFINITY, f64::NEG_INFINITY),
        non_finite: 0,
        relaxation,
        production: MeshCounters::default(),
        wall_seconds: 0.0,
    };
    let mut k = 0;
    loop {
        run(sim, relax + k)?;
        let (x, y) = (sim.tissue.cells.x.clone(), sim.tissue.cells.y.clone());
        run(sim, relax + k + 1)?;
        let t = &sim.tissue;
        t.mesh
            .validate(&t.bx, &x, &y)
            .map_err(|e| format!("production step {k}: invalid mesh: {e}"))?;
        let c = &t.cells;
        let columns = [&x, &y, &c.area, &c.perimeter, &c.fx, &c.fy];
        let bad = columns
            .iter()
            .flat_map(|v| v.iter())
            .filter(|v| !v.is_finite());
        out.non_finite += bad.count() as u64;
        if out.non_finite > 0 {
            return Err(format!(
                "production step {k}: {} non-finite values",
                out.non_finite
            ));
        }
        let e = confluent_core::forces::energy(&c.view(), &t.moduli) / n;
        out.energy = (out.energy.0.min(e), out.energy.1.max(e));
        out.validations += 1;
        if k == steps {
            break;
        }
        k = (k + every).min(steps);
    }
    out.production = minus(sim.counters, relaxation);
    out.wall_seconds = start.elapsed().as_secs_f64();
    Ok(out)
}
