//! What makes a run's numbers suspect, and why a step failed, in words that name the
//! scene's keys.

use super::Simulation;
use confluent_core::dynamics::MoveError;
use confluent_core::step::StepError;

/// Fewer relaxation steps than this leave a random start unrelaxed.
const SHORT_RELAXATION: u64 = 100;

/// Centres closer than this (in units of sqrt(A0)) are named as a blow-up's cause.
const CLOSE_CENTRES: f64 = 0.05;

/// Time units of relaxation below which a run's inversions may be its random
/// start's, not its time step's: at p0 = 5.5 and run.dt = 0.001, 4 time units
/// left them rare, 0.2 did not (`tests/dynamics.rs`).
const SETTLED_TIME: f64 = 5.0;

/// More production steps than one in this many inverting triangles draws a warning.
const INVERSION_WARNING_RATIO: u64 = 5;

impl Simulation {
    /// What makes this run's numbers suspect, in words (empty for a sound run).
    ///
    /// Continuous motion never inverts a Delaunay triangle (a flip always comes
    /// first), so an inverted triangle means a step moved a cell across a neighbour's
    /// edge: a discretisation event, whether the mesh mended it locally or rebuilt. At large shape indices (p0 above about 5) the tissue
    /// fills with thin, nearly flat Delaunay triangles whose Voronoi vertices, and so
    /// the forces, are very sensitive to the cells' positions; a time step too large
    /// for them inverts triangles in most steps, keeps the tissue far from its
    /// relaxed states (q well below p0) and pays a mesh recovery every step.
    pub fn warnings(&self) -> Vec<String> {
        let relax = self.scene.run.relax_steps;
        let production = self.step.saturating_sub(relax + 1);
        let inverted = self.counters.production_inversions;
        let mut w = Vec::new();
        let coarse = self.counters.coarse_steps;
        if coarse > 0 {
            w.push(format!(
                "{coarse} of {production} production steps moved a cell by more than half a cell spacing (longest {:.3}): \
                 run.dt = {} is too coarse for the forces there (cells pressed together, or stiff thin cells), \
                 so those steps are approximate; a smaller run.dt avoids it",
                self.counters.longest_move, self.scene.run.dt
            ));
        }
        if inverted >= 10 && INVERSION_WARNING_RATIO * inverted > production {
            let relaxed = relax as f64 * self.scene.run.dt;
            // A tissue still relaxing from its random start inverts triangles
            // at any run.dt.
            let longer = if relaxed < SETTLED_TIME {
                format!(
                    ", or relax longer: production started after only {relaxed} time units \
                     of relaxation (run.relax_steps x run.dt)"
                )
            } else {
                String::new()
            };
            w.push(format!(
                "moves inverted Delaunay triangles in {inverted} of {production} production \
                 steps (cells crossed a neighbour's edge within one step), so run.dt = {} \
                 is too large for these forces and q, D and the energy are distorted; \
                 reduce run.dt (at shape index 5.5, 0.001 keeps inversions rare){longer}",
                self.scene.run.dt
            ));
        }
        w
    }

    /// Explains a failure of step `s`: what happened, to which cell, and the likely
    /// cause in terms of the scene's keys.
    pub(crate) fn blew_up(&self, e: StepError, s: u64) -> anyhow::Error {
        let sc = &self.scene;
        let (t, m, r) = (&sc.tissue, &sc.motility, &sc.run);
        let phase = if s < r.relax_steps {
            format!("relaxation step {s}")
        } else {
            format!("production step {}", s - r.relax_steps)
        };
        let StepError::Move(MoveError::LargeMove { cell, distance, .. }) = e else {
            return anyhow::Error::new(e).context(format!("{phase} (step {s} of the run)"));
        };
        let c = &self.tissue.cells;
        let i = cell as usize;
        // Cells are named by the scene's numbers (run.resort_every renumbers).
        let id = |k: usize| self.ids.get(k).map_or(k, |&id| id as usize);
        let cell = id(i);
        let (fx, fy) = (c.fx[i], c.fy[i]);
        let what = if fx.is_finite() && fy.is_finite() {
            format!(
                "cell {cell} moved by {distance:.3e} in one step (more than two cell spacings; force {:.3e}, perimeter {:.3e}, area {:.3e})",
                fx.hypot(fy),
                c.perimeter[i],
                c.area[i]
            )
        } else {
            format!(
                "the force on cell {cell} is not finite (perimeter {:.3e}, area {:.3e})",
                c.perimeter[i], c.area[i]
            )
        };
        let stiffness =
            r.dt * m.mobility * (t.area_modulus * t.preferred_area.max(1.0) + t.perimeter_modulus);
        // Two centres almost on top of each other split the region around them, and
        // the Voronoi vertices between them move by about 1 / distance per unit of
        // their separation: forces of that order, far stiffer than the moduli.
        // Measured where the step started: a refused Euler move has moved the cells
        // (by dt (mobility f + v0 n), the polarities not yet rotated). A refused
        // Heun prediction has restored them; after a refused correction they are at
        // the predicted positions, where the distance is then measured.
        let unit = t.preferred_area.sqrt();
        let bx = &self.tissue.bx;
        let euler = s < r.relax_steps || r.integrator == crate::config::Integrator::Euler;
        let theta = &self.motion.theta;
        let start = |k: usize| {
            if !euler {
                return (c.x[k], c.y[k]);
            }
            let (sin, cos) = theta[k].sin_cos();
            let v = |f: f64, n: f64| r.dt * (m.mobility * f + m.v0 * n);
            (c.x[k] - v(c.fx[k], cos), c.y[k] - v(c.fy[k], sin))
        };
        let nearest = self
            .tissue
            .mesh
            .triangles()
            .iter()
            .filter(|tri| tri.contains(&(i as u32)))
            .flatten()
            .filter(|&&j| j as usize != i)
            .map(|&j| {
                let j = j as usize;
                let ((xi, yi), (xj, yj)) = (start(i), start(j));
                let (dx, dy) = bx.min_image(xj - xi, yj - yi);
                (dx.hypot(dy) / unit, id(j))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        // A random start needs some tens of capped steps before cells stop sitting
        // almost on top of each other (N = 10^6 blew up after 2, ran after 20).
        let cause = if r.relax_steps < SHORT_RELAXATION && s < r.relax_steps + 1000 {
            format!(
                "production started after only run.relax_steps = {} relaxation steps from random positions, where cells almost on top of each other still feel huge forces: relax longer (at least {SHORT_RELAXATION} steps)",
                r.relax_steps
            )
        } else if let Some((d, j)) = nearest.filter(|n| n.0 < CLOSE_CENTRES) {
            format!(
                "cell {cell} sat {d:.1e} sqrt(A0) from its neighbour {j}: two centres that close push apart with forces of order 1 / distance, which run.dt = {} cannot follow (self-propulsion, motility.v0 = {}, drives cells into each other; the closer they come, the smaller the step must be): reduce run.dt",
                r.dt, m.v0
            )
        } else if stiffness > 0.1 {
            format!(
                "the Euler step is unstable for these moduli (run.dt x motility.mobility x (K_A max(A0, 1) + K_P) = {stiffness:.2e}): reduce run.dt"
            )
        } else if t.shape_index > 4.4 {
            format!(
                "above a shape index of about 4.5 (tissue.shape_index = {}) the tissue is full of thin triangles whose forces are far stiffer than the moduli: reduce run.dt (0.001 suits p0 = 5.5)",
                t.shape_index
            )
        } else {
            format!(
                "the time step is too large for these forces and speeds (motility.v0 x run.dt = {:.2e}): reduce run.dt",
                m.v0 * r.dt
            )
        };
        anyhow::anyhow!("{phase}: the dynamics blew up: {what}. Likely cause: {cause}")
    }
}
