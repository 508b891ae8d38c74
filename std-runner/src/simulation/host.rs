//! What a host simulator (the Python and C bindings) does to a running simulation
//! between steps: step by a count, push the cells, change their shape indices.

use super::Simulation;
use crate::config::DisorderKind;
use anyhow::{Result, bail};

impl Simulation {
    /// Time since the start of production (negative during relaxation).
    pub fn time(&self) -> f64 {
        (self.step.min(self.total_steps()) as f64 - self.scene.run.relax_steps as f64)
            * self.scene.run.dt
    }

    /// Checks a per-cell column from a host: one finite value per cell (`what`
    /// names it in the error).
    pub fn check_column(&self, what: &str, v: &[f64]) -> Result<()> {
        let n = self.scene.tissue.cells;
        if v.len() != n {
            bail!("{what} has {} values for {n} cells", v.len());
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            bail!("{what}[{i}] = {} is not finite", v[i]);
        }
        Ok(())
    }

    /// Takes `n` more steps, stopping at the end of the run; the step that reaches
    /// it also takes the final measurement and sample, as `confluent run` does, so
    /// stepping a scene to its end in any chunks gives the bits of `confluent run`.
    /// `force` (per-cell `fx`, `fy` in the scene's numbering, checked by
    /// [`Simulation::check_column`]) is
    /// added to the computed forces of the first of these steps only (`n` = 0
    /// does nothing and drops it).
    pub fn step_by(&mut self, n: u64, force: Option<(&[f64], &[f64])>) -> Result<()> {
        if n == 0 {
            return Ok(());
        }
        if self.is_done() {
            bail!(
                "the run is finished (all {} steps taken): raise run.steps in the scene for a longer one",
                self.total_steps()
            );
        }
        if let Some((fx, fy)) = force {
            self.check_column("fx", fx)?;
            self.check_column("fy", fy)?;
        }
        let total = self.total_steps();
        let mut target = self.step.saturating_add(n);
        if target >= total {
            target = total + 1;
        }
        let force =
            force.map(|(fx, fy)| (self.in_simulation_order(fx), self.in_simulation_order(fy)));
        let mut pending = force.as_ref();
        let mut hook = |c: &mut confluent_core::CellsMut<'_>| {
            if let Some((fx, fy)) = pending.take() {
                for (f, a) in c.fx.iter_mut().zip(fx.iter()) {
                    *f += a;
                }
                for (f, a) in c.fy.iter_mut().zip(fy.iter()) {
                    *f += a;
                }
            }
        };
        self.run_until(target, &mut hook)
    }

    /// Sets every cell's shape index `p0` (in the scene's numbering: a host's choice, kept until it sets
    /// another). Refused in substrate scenes, whose every step reads p0 from the
    /// substrate under each cell, and for negative values (a preferred perimeter
    /// below zero).
    pub fn set_p0(&mut self, p0: &[f64]) -> Result<()> {
        if self.scene.disorder.kind == DisorderKind::Substrate {
            bail!(
                "disorder.kind = \"substrate\": every step sets p0 from the substrate under each cell, so a p0 set here would be overwritten; use disorder.kind = \"cell\" or \"none\" to set p0 from the host"
            );
        }
        self.check_column("p0", p0)?;
        if let Some(i) = p0.iter().position(|&v| v < 0.0) {
            bail!(
                "p0[{i}] = {} is negative (a preferred perimeter below zero)",
                p0[i]
            );
        }
        let p0 = self.in_simulation_order(p0);
        self.tissue.cells.p0.copy_from_slice(&p0);
        Ok(())
    }
}
