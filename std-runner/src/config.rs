//! Scene files: TOML, every key validated with an error that names it.

use anyhow::{Result, anyhow, bail};
use serde::{Deserialize, Serialize};

/// A whole scene: the tissue, its motility, its disorder, and how to run it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Cells and elasticity.
    pub tissue: TissueConfig,
    /// Self-propulsion and mobility.
    pub motility: Motility,
    /// Where shape indices come from.
    pub disorder: Disorder,
    /// Time stepping, sampling and seeds.
    pub run: RunConfig,
    /// What is measured beyond the MSD, q and the energy.
    pub observe: ObserveConfig,
    /// What the run writes beyond its final state.
    pub output: OutputConfig,
}

/// Per-cell fields a trajectory frame may hold beyond positions and images; the
/// cluster labels need the rigidity observers.
pub const TRAJECTORY_FIELDS: [&str; 6] = [
    "p0",
    "area",
    "perimeter",
    "theta",
    "cluster_pref",
    "cluster_shape",
];

/// `[output]`: the trajectory (off by default: nothing of it runs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Production steps between frames of `trajectory.gsd` (0: no trajectory).
    pub trajectory_every: u64,
    /// Per-cell fields in every frame beyond positions and images (of
    /// [`TRAJECTORY_FIELDS`]).
    pub trajectory_fields: Vec<String>,
}

/// `[observe]`: the rigidity observers (off by default: nothing of them runs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserveConfig {
    /// Turns the rigidity observers on.
    pub rigidity: bool,
    /// p0*: a cell is rigid below it, by preference (p0_i) or by shape (P_i / sqrt(A_i)).
    pub threshold: f64,
    /// Production steps between observations (default: run.msd_every).
    pub every: u64,
    /// Bins of the tension histogram, over [tension_min, tension_max).
    pub tension_bins: u64,
    /// Lower edge of the tension histogram (tau = P_i / sqrt(A_0) - p0_i).
    pub tension_min: f64,
    /// Upper edge of the tension histogram.
    pub tension_max: f64,
}

impl Default for ObserveConfig {
    fn default() -> Self {
        Self {
            rigidity: false,
            threshold: 3.8,
            every: 100,
            tension_bins: 100,
            tension_min: -1.0,
            tension_max: 1.0,
        }
    }
}

/// `[tissue]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TissueConfig {
    /// Number of cells N; the box is the square of area N A_0.
    pub cells: usize,
    /// Shape index p0 (homogeneous), or its mean p0bar (disordered scenes).
    pub shape_index: f64,
    /// K_A.
    pub area_modulus: f64,
    /// K_P.
    pub perimeter_modulus: f64,
    /// A_0.
    pub preferred_area: f64,
}

/// `[motility]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Motility {
    /// Self-propulsion speed v0.
    pub v0: f64,
    /// Rotational diffusion constant D_r.
    pub rotational_diffusion: f64,
    /// Mobility mu.
    pub mobility: f64,
}

/// Kinds of disorder in the shape index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DisorderKind {
    /// Homogeneous: p0 for every cell.
    None,
    /// Each cell draws p0 ~ N(p0bar, sigma) once.
    Cell,
    /// A cell's p0 is the substrate tile under it.
    Substrate,
}

/// `[disorder]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disorder {
    /// "none", "cell" or "substrate".
    pub kind: DisorderKind,
    /// Standard deviation of the drawn shape indices.
    pub sigma: f64,
    /// Substrate tile side delta, in units of sqrt(A_0).
    pub tile: f64,
    /// Averaging diameter xi of the substrate, in units of sqrt(A_0) (xi <= tile:
    /// no averaging).
    pub xi: f64,
    /// Rescale the averaged substrate about its mean to standard deviation sigma
    /// (a correlated Gaussian field of correlation length about xi) instead of
    /// keeping the average's sigma / sqrt(n). No effect without averaging.
    pub normalize: bool,
}

impl Disorder {
    /// Whether a substrate is averaged over disks of more than one tile: then its
    /// field is stored; otherwise its tiles are computed where cells read them.
    pub fn averaged(&self) -> bool {
        crate::substrate::disk_count(self.xi, self.tile) > 1
    }
}

/// `[run]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Time step.
    pub dt: f64,
    /// Steps before production (not recorded).
    pub relax_steps: u64,
    /// Production steps.
    pub steps: u64,
    /// Master seed.
    pub seed: u64,
    /// Run index: which of the seed's independent runs (samples) this is.
    pub index: u64,
    /// Steps between MSD (and shape, energy) samples.
    pub msd_every: u64,
    /// D is fitted to the MSD at production steps >= this.
    pub fit_from_step: u64,
    /// Steps between checkpoints (0: only at the end).
    pub checkpoint_every: u64,
    /// Largest move of a cell in one relaxation step, in units of sqrt(A_0): a
    /// random start puts some centres almost on top of each other, and their forces
    /// would throw them across the box. Production moves are never capped.
    pub relax_max_move: f64,
    /// How production steps integrate the equations of motion ("euler" or "heun";
    /// relaxation steps are capped Euler steps either way).
    pub integrator: Integrator,
    /// How the mesh update decides which edges to test exactly ("certified" or
    /// "exact": the same mesh and bits, the exact one several times slower).
    pub mesh_filter: MeshFilter,
    /// The arithmetic of the geometry and force kernels ("f64" or "f32": f32
    /// edge vectors, geometry and forces on f64 positions, the same Delaunay mesh).
    pub precision: Precision,
    /// Steps between renumberings of the cells along the Hilbert curve of their
    /// positions, with a fresh mesh build (0: never, the cells keep the numbers of
    /// the start). Neighbours then sit close in memory again after cells diffused;
    /// outputs keep the scene's numbering.
    pub resort_every: u64,
}

/// `run.precision`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f64 throughout.
    #[default]
    F64,
    /// f32 kernels: areas and perimeters off by about 1e-6, forces by 1e-6 to 1e-5
    /// of the rms force (docs/accuracy-vs-time.md).
    F32,
}

/// `run.integrator`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Euler-Maruyama: one force evaluation per step.
    #[default]
    Euler,
    /// Stochastic Heun (predictor-corrector): two force evaluations per step.
    Heun,
}

/// `run.mesh_filter`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MeshFilter {
    /// Exact predicates only where the measured geometry cannot decide.
    #[default]
    Certified,
    /// Exact predicates on every edge and triangle.
    Exact,
}

impl Default for TissueConfig {
    fn default() -> Self {
        Self {
            cells: 1024,
            shape_index: 3.85,
            area_modulus: 1.0,
            perimeter_modulus: 1.0,
            preferred_area: 1.0,
        }
    }
}

impl Default for Motility {
    fn default() -> Self {
        Self {
            v0: 0.1,
            rotational_diffusion: 1.0,
            mobility: 1.0,
        }
    }
}

impl Default for Disorder {
    fn default() -> Self {
        Self {
            kind: DisorderKind::Substrate,
            sigma: 0.184,
            tile: 0.03125,
            xi: 0.0,
            normalize: false,
        }
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            dt: 0.01,
            relax_steps: 10_000,
            steps: 200_000,
            seed: 1,
            index: 0,
            msd_every: 100,
            fit_from_step: 50_000,
            checkpoint_every: 50_000,
            relax_max_move: 0.05,
            integrator: Integrator::Euler,
            mesh_filter: MeshFilter::Certified,
            precision: Precision::F64,
            resort_every: 0,
        }
    }
}

/// The built-in default scene: random substrate disorder (p0bar = 3.85,
/// sigma = 0.184, tiles of 1/32), N = 1024, 10^4 relaxation and 2 x 10^5 production
/// steps, about half a minute on one core.
impl Default for Scene {
    fn default() -> Self {
        Self {
            tissue: TissueConfig::default(),
            motility: Motility::default(),
            disorder: Disorder::default(),
            run: RunConfig::default(),
            observe: ObserveConfig::default(),
            output: OutputConfig::default(),
        }
    }
}

/// Fewest cells a scene accepts: from 32 up, every random start and its dynamics
/// keep Delaunay edges under half the box (tested); at 16, 2 of 20 seeds do not.
pub const MIN_SCENE_CELLS: usize = 32;

/// Where a key's value came from, so that an error blames only what the user wrote.
#[derive(Clone, Debug, Default)]
pub struct Provenance {
    file: Vec<String>,
    /// Keys given as overrides, with where the user wrote them (`--set`, `[sweep]`).
    set: Vec<(String, &'static str)>,
}

impl Provenance {
    /// Every key counts as written by the user (a checkpoint's scene).
    fn all_written() -> Self {
        Self {
            file: vec!["*".into()],
            set: Vec::new(),
        }
    }

    fn written(&self, key: &str) -> bool {
        self.set.iter().any(|(k, _)| k == key) || self.file.iter().any(|k| k == key || k == "*")
    }

    /// How an error names the origin of `key`'s value: the place its override
    /// group is named after (`--set`, `[sweep]`, a binding's keyword arguments).
    fn origin(&self, key: &str) -> String {
        if let Some((_, from)) = self.set.iter().find(|(k, _)| k == key) {
            format!(" (from {from})")
        } else if self.written(key) {
            String::new()
        } else {
            " (a default)".into()
        }
    }
}

/// A float as an error shows it: shortest round trip, with an exponent when large or
/// small (`1e300`, not three hundred digits).
fn show(v: f64) -> String {
    format!("{v:?}")
}

fn finite(v: f64) -> bool {
    v.is_finite()
}

/// Tiles per side for a box of side `l`: the tiling nearest to tiles of 1/32 (the
/// study's).
fn default_tiles(l: f64) -> usize {
    ((l * 32.0).round() as usize).max(1)
}

/// Most tiles per side: computed tiles cost nothing, but an averaged field is
/// stored, 8 bytes a tile (8.6 GB at this many per side).
const MAX_AVERAGED_TILES: f64 = 32768.0;

/// Default steps between samples: 100, or about a hundredth of a short run.
fn default_msd_every(steps: u64) -> u64 {
    (steps / 100).clamp(1, 100)
}

struct Checker<'a> {
    prov: &'a Provenance,
}

impl Checker<'_> {
    /// Errors naming `key` (and its origin) unless `ok`.
    fn check(
        &self,
        ok: bool,
        key: &str,
        allowed: &str,
        value: impl std::fmt::Display,
    ) -> Result<()> {
        if ok {
            return Ok(());
        }
        bail!(
            "`{key}` = {value}{} is out of range: {allowed}",
            self.prov.origin(key)
        )
    }

    /// The first of `keys` the user wrote (the one to blame for a conflict), else the
    /// first.
    /// The first of `keys` the user overrode (`--set`, a sweep's value), else the
    /// first the scene file wrote, else the first: the value just typed is the
    /// likelier one to change (a shortened `run.steps` against a file's
    /// `run.fit_from_step`).
    fn blame<'k>(&self, keys: &[&'k str]) -> &'k str {
        let overridden = |k: &&str| self.prov.set.iter().any(|(s, _)| s == k);
        let found = keys.iter().copied().find(overridden);
        found
            .or_else(|| keys.iter().copied().find(|k| self.prov.written(k)))
            .unwrap_or(keys[0])
    }
}

impl Scene {
    /// Side of the square box, sqrt(N A_0): the mean cell area is A_0.
    pub fn box_side(&self) -> f64 {
        (self.tissue.cells as f64 * self.tissue.preferred_area).sqrt()
    }

    /// Side of the box in units of sqrt(A_0), the unit of the substrate's lengths
    /// (`disorder.tile`, `disorder.xi`): sqrt(N).
    pub fn side_in_cells(&self) -> f64 {
        (self.tissue.cells as f64).sqrt()
    }

    /// Substrate tiles per box side.
    pub fn tiles_per_side(&self) -> usize {
        (self.side_in_cells() / self.disorder.tile).round() as usize
    }

    /// Whether the elastic forces are on (both moduli zero: an active gas, no mesh).
    pub fn has_mechanics(&self) -> bool {
        self.tissue.area_modulus != 0.0 || self.tissue.perimeter_modulus != 0.0
    }

    /// Checks every key; the error names the key and its allowed range.
    pub fn validate(&self) -> Result<()> {
        self.validate_with(&Provenance::all_written())
    }

    fn validate_with(&self, prov: &Provenance) -> Result<()> {
        let c = Checker { prov };
        let t = &self.tissue;
        c.check(
            (MIN_SCENE_CELLS..=1 << 26).contains(&t.cells),
            "tissue.cells",
            &format!("an integer from {MIN_SCENE_CELLS} to 2^26"),
            t.cells,
        )?;
        c.check(
            finite(t.shape_index) && t.shape_index > 0.0 && t.shape_index <= 100.0,
            "tissue.shape_index",
            "finite, > 0 and <= 100 (it is dimensionless: P0 = p0 sqrt(A0))",
            show(t.shape_index),
        )?;
        c.check(
            finite(t.area_modulus) && t.area_modulus >= 0.0,
            "tissue.area_modulus",
            "finite and >= 0",
            show(t.area_modulus),
        )?;
        c.check(
            finite(t.perimeter_modulus) && t.perimeter_modulus >= 0.0,
            "tissue.perimeter_modulus",
            "finite and >= 0",
            show(t.perimeter_modulus),
        )?;
        c.check(
            finite(t.preferred_area) && t.preferred_area >= 1e-50 && t.preferred_area <= 1e50,
            "tissue.preferred_area",
            "from 1e-50 to 1e50 (the mesh's exact predicates need cell spacings within 2^±100)",
            show(t.preferred_area),
        )?;
        if self.run.precision == Precision::F32 {
            // The f32 kernels' own limits (core::mesh::F32_*), named by the key
            // that breaks them.
            use confluent_core::mesh::{F32_AREA_RANGE, F32_MODULUS_RANGE, F32_SIDE_MAX};
            let (lo, hi) = F32_MODULUS_RANGE;
            for (key, k) in [
                ("tissue.area_modulus", t.area_modulus),
                ("tissue.perimeter_modulus", t.perimeter_modulus),
            ] {
                c.check(
                    k == 0.0 || (lo..=hi).contains(&k),
                    key,
                    &format!(
                        "0 or from 2^-16 to 2^16 with run.precision = \"f32\" ({lo:e} to {hi:e})"
                    ),
                    show(k),
                )?;
            }
            let (lo, hi) = F32_AREA_RANGE;
            c.check(
                (lo..=hi).contains(&t.preferred_area),
                "tissue.preferred_area",
                &format!("from 2^-20 to 2^20 with run.precision = \"f32\" ({lo:e} to {hi:e})"),
                show(t.preferred_area),
            )?;
            let side = (t.cells as f64 * t.preferred_area).sqrt();
            c.check(
                side <= F32_SIDE_MAX,
                "tissue.cells",
                &format!(
                    "at most {F32_SIDE_MAX:e} / tissue.preferred_area with run.precision = \"f32\" (a box side of at most 2^20)"
                ),
                show(t.cells as f64),
            )?;
        }
        let m = &self.motility;
        c.check(
            finite(m.v0) && m.v0 >= 0.0,
            "motility.v0",
            "finite and >= 0",
            show(m.v0),
        )?;
        c.check(
            finite(m.rotational_diffusion)
                && m.rotational_diffusion >= 0.0
                && m.rotational_diffusion <= 1e6,
            "motility.rotational_diffusion",
            "from 0 to 1e6 (beyond, the polarity decorrelates within a step of any run.dt, and the accumulated angle outgrows the accuracy of its sine)",
            show(m.rotational_diffusion),
        )?;
        c.check(
            finite(m.mobility) && m.mobility > 0.0,
            "motility.mobility",
            "finite and > 0",
            show(m.mobility),
        )?;
        let d = &self.disorder;
        // The substrate's lengths are in units of sqrt(A0), like the shape index.
        let l = self.side_in_cells();
        c.check(
            finite(d.sigma) && d.sigma >= 0.0,
            "disorder.sigma",
            "finite and >= 0",
            show(d.sigma),
        )?;
        c.check(
            finite(d.tile) && d.tile > 0.0 && d.tile <= l,
            "disorder.tile",
            &format!("finite, > 0 and <= the box side {l}"),
            show(d.tile),
        )?;
        c.check(
            finite(d.xi) && d.xi >= 0.0 && d.xi < l,
            "disorder.xi",
            &format!("finite, >= 0 and < the box side {l}"),
            show(d.xi),
        )?;
        match d.kind {
            DisorderKind::None if d.sigma != 0.0 => bail!(
                "`disorder.sigma` = {}{} has no effect with disorder.kind = \"none\": set it to 0 or choose \"cell\" or \"substrate\"",
                d.sigma,
                prov.origin("disorder.sigma")
            ),
            DisorderKind::Cell | DisorderKind::Substrate
                if t.shape_index - 5.0 * d.sigma <= 0.0 =>
            {
                let key = c.blame(&["disorder.sigma", "tissue.shape_index"]);
                bail!(
                    "`{key}`{}: shape indices drawn from a Gaussian of mean tissue.shape_index = {} and sd disorder.sigma = {} would include negative ones (a preferred perimeter below zero); keep sigma below mean / 5 = {}",
                    prov.origin(key),
                    t.shape_index,
                    d.sigma,
                    t.shape_index / 5.0
                )
            }
            _ => {}
        }
        // As sigma without disorder: a substrate's averaging, asked for where
        // there is no substrate, is refused rather than recorded and ignored.
        let kind = match d.kind {
            DisorderKind::None => Some("none"),
            DisorderKind::Cell => Some("cell"),
            DisorderKind::Substrate => None,
        };
        if let Some(kind) = kind {
            for (key, set, value) in [
                ("disorder.xi", d.xi != 0.0, show(d.xi)),
                ("disorder.normalize", d.normalize, d.normalize.to_string()),
            ] {
                if set {
                    bail!(
                        "`{key}` = {value}{} has no effect with disorder.kind = \"{kind}\": it averages a substrate; leave it out or choose \"substrate\"",
                        prov.origin(key)
                    );
                }
            }
        }
        if d.kind == DisorderKind::Substrate {
            let n = l / d.tile;
            let key = c.blame(&["disorder.tile", "tissue.cells", "tissue.preferred_area"]);
            c.check(
                (n - n.round()).abs() < 1e-9 * n,
                key,
                &format!(
                    "the substrate's tiles must tile the box: box side {l} / disorder.tile {} must be an integer (it is {n})",
                    d.tile
                ),
                self.value_of(key),
            )?;
            c.check(
                n.round() <= (1u64 << 24) as f64,
                key,
                "at most 2^24 substrate tiles per side",
                self.value_of(key),
            )?;
            let averaged = d.averaged();
            let key = c.blame(&["disorder.xi", "disorder.tile", "tissue.cells"]);
            c.check(
                !averaged || n.round() <= MAX_AVERAGED_TILES,
                key,
                &format!(
                    "an averaged substrate (disorder.xi = {} over tiles of {}) is stored, 8 bytes a tile: at most {MAX_AVERAGED_TILES} tiles per side (8.6 GB), here {} ({:.1} GB)",
                    d.xi,
                    d.tile,
                    n.round(),
                    8.0 * n.round() * n.round() / 1e9
                ),
                self.value_of(key),
            )?;
            // The averaging disk must fit in the box: 2R + 1 rows of at most n.
            let rows = crate::substrate::disk_half_widths(d.xi, d.tile).len() - 1;
            let key = c.blame(&["disorder.xi", "disorder.tile", "tissue.cells"]);
            c.check(
                2 * rows < n.round() as usize,
                key,
                &format!(
                    "the averaging disk (diameter disorder.xi = {}) must be narrower than the box ({} tiles of {} per side)",
                    d.xi,
                    n.round(),
                    d.tile
                ),
                self.value_of(key),
            )?;
        }
        let r = &self.run;
        c.check(
            finite(r.dt) && r.dt >= 1e-9 && r.dt <= 0.1,
            "run.dt",
            "from 1e-9 to 0.1",
            show(r.dt),
        )?;
        // Overdamped Euler on a stiffness k is unstable once dt mu k exceeds 2; the
        // tissue's stiffnesses are of order K_A A0 and K_P.
        let stiffness = t.area_modulus * t.preferred_area.max(1.0) + t.perimeter_modulus;
        let s = r.dt * m.mobility * stiffness;
        if s > 0.5 {
            let key = c.blame(&[
                "run.dt",
                "motility.mobility",
                "tissue.area_modulus",
                "tissue.preferred_area",
                "tissue.perimeter_modulus",
            ]);
            bail!(
                "`{key}` = {}{}: the time step is unstable for these moduli: run.dt x motility.mobility x (K_A max(A0, 1) + K_P) = {s:.3e} must be at most 0.5 (reduce run.dt)",
                self.value_of(key),
                prov.origin(key)
            );
        }
        // Self-propulsion alone must not carry a cell half a cell per step.
        let key = c.blame(&["motility.v0", "run.dt", "tissue.preferred_area"]);
        c.check(
            m.v0 * r.dt <= 0.5 * t.preferred_area.sqrt(),
            key,
            &format!(
                "motility.v0 x run.dt = {} moves a cell by more than half a cell (0.5 sqrt(A0)) in every step",
                show(m.v0 * r.dt)
            ),
            self.value_of(key),
        )?;
        c.check(r.steps >= 1, "run.steps", ">= 1", r.steps)?;
        // Each index is a long jump of the generator (about a microsecond).
        c.check(
            r.index < 1 << 20,
            "run.index",
            "below 2^20 = 1048576",
            r.index,
        )?;
        c.check(
            finite(r.relax_max_move) && r.relax_max_move > 0.0,
            "run.relax_max_move",
            "finite and > 0",
            show(r.relax_max_move),
        )?;
        let key = c.blame(&["run.msd_every", "run.steps"]);
        c.check(
            r.msd_every >= 1 && r.msd_every <= r.steps,
            key,
            &format!(
                "run.msd_every = {} must be from 1 to run.steps = {}",
                r.msd_every, r.steps
            ),
            self.value_of(key),
        )?;
        let fit_points =
            (r.steps / r.msd_every).saturating_sub(r.fit_from_step.div_ceil(r.msd_every)) + 1;
        let key = c.blame(&["run.fit_from_step", "run.steps", "run.msd_every"]);
        c.check(
            r.fit_from_step < r.steps && fit_points >= 3,
            key,
            &format!(
                "D is fitted to the samples (every run.msd_every = {} steps) from run.fit_from_step = {} to run.steps = {}: at least 3 are needed",
                r.msd_every, r.fit_from_step, r.steps
            ),
            self.value_of(key),
        )?;
        let o = &self.observe;
        c.check(
            !o.rigidity || self.has_mechanics(),
            c.blame(&["observe.rigidity", "tissue.area_modulus", "tissue.perimeter_modulus"]),
            "the rigidity observers need the tessellation, which an active gas (tissue.area_modulus = tissue.perimeter_modulus = 0) does not keep",
            o.rigidity,
        )?;
        c.check(
            finite(o.threshold) && o.threshold > 0.0 && o.threshold <= 100.0,
            "observe.threshold",
            "finite, > 0 and <= 100 (a shape index)",
            show(o.threshold),
        )?;
        let key = c.blame(&["observe.every", "run.steps"]);
        c.check(
            o.every >= 1 && o.every <= r.steps,
            key,
            &format!(
                "observe.every = {} must be from 1 to run.steps = {}",
                o.every, r.steps
            ),
            self.value_of(key),
        )?;
        c.check(
            (1..=100_000).contains(&o.tension_bins),
            "observe.tension_bins",
            "an integer from 1 to 100000",
            o.tension_bins,
        )?;
        let key = c.blame(&["observe.tension_min", "observe.tension_max"]);
        c.check(
            finite(o.tension_min) && finite(o.tension_max) && o.tension_min < o.tension_max,
            key,
            &format!(
                "finite, with observe.tension_min = {} below observe.tension_max = {}",
                show(o.tension_min),
                show(o.tension_max)
            ),
            self.value_of(key),
        )?;
        self.validate_output(&c)
    }

    fn validate_output(&self, c: &Checker<'_>) -> Result<()> {
        let (o, r) = (&self.output, &self.run);
        let every = o.trajectory_every;
        let key = c.blame(&["output.trajectory_every", "run.steps"]);
        c.check(
            every <= r.steps && (every == 0 || r.steps.is_multiple_of(every)),
            key,
            &format!(
                "output.trajectory_every = {every} must be 0 (no trajectory) or divide run.steps = {}, so that frames are evenly spaced and the last is the final state",
                r.steps
            ),
            self.value_of(key),
        )?;
        let fields = &o.trajectory_fields;
        let shown = self.value_of("output.trajectory_fields");
        let key = "output.trajectory_fields";
        if let Some(f) = fields
            .iter()
            .find(|f| !TRAJECTORY_FIELDS.contains(&f.as_str()))
        {
            bail!(
                "`{key}` = {shown}{}: `{f}` is not a field; the fields are {}",
                c.prov.origin(key),
                TRAJECTORY_FIELDS.join(", ")
            );
        }
        if let Some(f) = fields
            .iter()
            .enumerate()
            .find_map(|(i, f)| fields[..i].contains(f).then_some(f))
        {
            bail!(
                "`{key}` = {shown}{}: `{f}` is given twice",
                c.prov.origin(key)
            );
        }
        c.check(
            fields.is_empty() || every > 0,
            c.blame(&[key, "output.trajectory_every"]),
            "the fields go into trajectory frames, and output.trajectory_every = 0 writes none: set output.trajectory_every",
            &shown,
        )?;
        let clusters = fields.iter().any(|f| f.starts_with("cluster_"));
        c.check(
            !clusters || self.observe.rigidity,
            c.blame(&[key, "observe.rigidity"]),
            "the cluster labels come from the rigidity observers: set observe.rigidity = true",
            &shown,
        )?;
        let key_every = c.blame(&["output.trajectory_every", "observe.every", key]);
        c.check(
            !clusters || every.is_multiple_of(self.observe.every),
            key_every,
            &format!(
                "the cluster labels exist at observations only: output.trajectory_every = {every} must be a multiple of observe.every = {}",
                self.observe.every
            ),
            self.value_of(key_every),
        )?;
        let geometry = fields.iter().any(|f| f == "area" || f == "perimeter");
        c.check(
            !geometry || self.has_mechanics(),
            c.blame(&[key, "tissue.area_modulus", "tissue.perimeter_modulus"]),
            "areas and perimeters are not measured in an active gas (tissue.area_modulus = tissue.perimeter_modulus = 0)",
            &shown,
        )?;
        Ok(())
    }

    /// About the memory a run of this scene peaks at, in bytes: 0.75 KB per cell
    /// (docs/benchmarks.md, "Memory per cell, by scene": 751 MB at N = 10^6)
    /// and an averaged substrate's field, 8 bytes a tile.
    pub fn memory_estimate(&self) -> f64 {
        750.0 * self.tissue.cells as f64 + self.substrate_bytes()
    }

    /// The bytes of the averaged substrate's field, 8 a tile; 0 for any other
    /// scene (unaveraged tiles are computed, not stored).
    fn substrate_bytes(&self) -> f64 {
        if self.disorder.kind == DisorderKind::Substrate && self.disorder.averaged() {
            let n = self.tiles_per_side() as f64;
            8.0 * n * n
        } else {
            0.0
        }
    }

    /// Settings that are valid but cost more than a user may expect: one line each,
    /// to print before the run starts.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let k = self.run.checkpoint_every;
        // Writing a checkpoint costs about 37 steps' time (measured: checkpoint_every
        // = 1 ran 38 times slower).
        if k > 0 && k < 370 {
            w.push(format!(
                "run.checkpoint_every = {k} writes the whole state every {k} steps: expect the run to take about {:.1} times as long as without",
                1.0 + 37.0 / k as f64
            ));
        }
        let k = self.run.resort_every;
        // A renumbering builds the mesh: about 16 steps' time (docs/benchmarks.md).
        if k > 0 && !self.has_mechanics() {
            w.push(format!(
                "run.resort_every = {k} does nothing in an active gas (tissue.area_modulus = tissue.perimeter_modulus = 0): its step reads no neighbours"
            ));
        } else if k > 0 && k < 160 {
            w.push(format!(
                "run.resort_every = {k} renumbers the cells, with a mesh build of about 16 steps' time, every {k} steps: expect the run to take about {:.1} times as long as without",
                1.0 + 16.0 / k as f64
            ));
        }
        let every = self.output.trajectory_every;
        if let Some(k) = self.run.steps.checked_div(every) {
            let frames = (k + 1) as f64;
            let per_cell: f64 = 24.0
                + self
                    .output
                    .trajectory_fields
                    .iter()
                    .map(|f| if f.starts_with("cluster_") { 4.0 } else { 8.0 })
                    .sum::<f64>();
            let bytes = frames * per_cell * self.tissue.cells as f64;
            if bytes > 1e9 {
                w.push(format!(
                    "output.trajectory_every = {every} writes {frames} frames: trajectory.gsd will be about {:.1} GB",
                    bytes / 1e9
                ));
            }
        }
        // A self-propelled cell moves ballistically for about its persistence
        // time 1/D_r: an MSD fitted over a few of them has not reached its slope.
        let (r, m) = (&self.run, &self.motility);
        if m.v0 > 0.0 && m.rotational_diffusion > 0.0 {
            let tau = 1.0 / m.rotational_diffusion;
            let (from, to) = (r.fit_from_step as f64 * r.dt, r.steps as f64 * r.dt);
            let (early, short) = (from < tau, to - from < 10.0 * tau);
            if early || short {
                // Each half of the advice only where it applies.
                let why = match (early, short) {
                    (true, true) => {
                        "it starts where the MSD is still ballistic and is too short to reach its slope"
                    }
                    (true, false) => "it starts where the MSD is still ballistic",
                    _ => "it is too short for the MSD to reach its slope",
                };
                let advice = match (early, short) {
                    (true, true) => "fit from one persistence time at least, over ten at least",
                    (true, false) => {
                        "fit from one persistence time at least (raise run.fit_from_step)"
                    }
                    _ => "fit over ten persistence times at least (raise run.steps)",
                };
                w.push(format!(
                    "D is fitted over production times {from} to {to} (run.fit_from_step, run.steps, run.dt): \
                     that starts at {:.2} and lasts {:.2} persistence times (1/motility.rotational_diffusion = {tau}): \
                     {why}, so D and D_stderr mean little; {advice}",
                    from / tau,
                    (to - from) / tau
                ));
            }
        }
        if self.disorder.kind == DisorderKind::Substrate {
            let n = self.tiles_per_side() as f64;
            let rows = 2.0 * (self.disorder.xi / (2.0 * self.disorder.tile)).floor() + 1.0;
            let bytes = self.substrate_bytes();
            if bytes > 1e9 {
                w.push(format!(
                    "the substrate ({n} x {n} tiles) needs about {:.1} GB of memory",
                    bytes / 1e9
                ));
            }
            // About 1e8 tile-row lookups per second (measured: 1024² tiles and 1021
            // rows took 13 s on this project's 2-core machine).
            let seconds = n * n * rows / 1e8;
            if rows > 1.0 && seconds > 2.0 {
                w.push(format!(
                    "averaging the substrate over disks of {rows} tile rows ({n} x {n} tiles) takes about {seconds:.0} s before the run starts"
                ));
            }
        }
        w
    }

    /// The value of a dotted key, as TOML text (for error messages and the bench's
    /// header).
    pub(crate) fn value_of(&self, key: &str) -> String {
        let table = toml::Table::try_from(self).unwrap_or_default();
        let mut parts = key.split('.');
        let (Some(s), Some(k)) = (parts.next(), parts.next()) else {
            return String::new();
        };
        table
            .get(s)
            .and_then(|t| t.get(k))
            .map(|v| v.to_string())
            .unwrap_or_default()
    }

    /// Parses a scene file (missing keys take the defaults) and validates it.
    pub fn from_toml(text: &str) -> Result<Self> {
        Self::with_overrides(text, &[])
    }

    /// Applies `KEY=VALUE` overrides (dotted keys, as in the file) to a scene file's
    /// text (empty: the defaults), fills the defaults that follow from what was given
    /// (see `resolve_defaults`), then parses and validates. Errors blame only
    /// keys the file or an override wrote, and say which.
    pub fn with_overrides(text: &str, overrides: &[String]) -> Result<Self> {
        Self::with_overrides_from(text, &[("--set", overrides)])
    }

    /// [`Scene::with_overrides`] with overrides from several places, each named as
    /// the user wrote them (`--set`, or `[sweep]` for a sweep's axis values), so that
    /// an error blames the place the value came from.
    pub fn with_overrides_from(text: &str, groups: &[(&'static str, &[String])]) -> Result<Self> {
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| anyhow!("scene file: {e}"))?;
        let known = toml::Table::try_from(Scene::default())?;
        let mut prov = Provenance::default();
        for (section, v) in &table {
            if section == "sweep" {
                bail!(
                    "the file has a [sweep] table: it is a sweep file; run it with `confluent sweep`"
                );
            }
            if !known.contains_key(section) {
                bail!(
                    "scene file: unknown key `{section}` (the sections are [tissue], [motility], [disorder], [run], [observe] and [output])"
                );
            }
            let Some(keys) = v.as_table() else {
                bail!("scene file: `{section}` must be a table ([{section}])");
            };
            for k in keys.keys() {
                prov.file.push(format!("{section}.{k}"));
            }
        }
        for (from, o) in groups
            .iter()
            .flat_map(|&(from, list)| list.iter().map(move |o| (from, o)))
        {
            let (key, raw) = o
                .split_once('=')
                .ok_or_else(|| anyhow!("{from} `{o}`: expected KEY=VALUE"))?;
            let key = key.trim();
            let parts: Vec<&str> = key.split('.').collect();
            let Some(default) = (parts.len() == 2)
                .then(|| known.get(parts[0]).and_then(|s| s.get(parts[1])))
                .flatten()
            else {
                let hint = nearest_key(&known, key)
                    .map(|k| format!("did you mean `{k}`? "))
                    .unwrap_or_default();
                bail!(
                    "{from} `{key}`: unknown key ({hint}keys are section.name, e.g. tissue.cells, disorder.kind; `confluent run --print-scene` lists them all)"
                );
            };
            if prov.set.iter().any(|(k, _)| k == key) {
                bail!("{from} `{key}` is given twice: give each key once");
            }
            let value = parse_value(raw.trim(), default).map_err(|e| match from {
                "[sweep]" => anyhow!("[sweep] `{key}` value `{}`: {e}", raw.trim()),
                _ => anyhow!("{from} `{key}={}`: {e}", raw.trim()),
            })?;
            let section = table
                .entry(parts[0])
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            let Some(section) = section.as_table_mut() else {
                bail!("scene file: `{}` must be a table", parts[0]);
            };
            section.insert(parts[1].to_string(), value);
            prov.set.push((key.to_string(), from));
        }
        coerce_integers(&mut table, &known);
        resolve_defaults(&mut table, &prov);
        let scene: Scene =
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                let inner: &toml::de::Error = e.inner();
                // In words, not Rust's types: what a key takes.
                let said = inner
                    .message()
                    .replace("expected usize", "expected a whole number, 0 or more")
                    .replace("expected u64", "expected a whole number, 0 or more")
                    .replace("expected u32", "expected a whole number, 0 or more")
                    .replace("expected a boolean", "expected true or false");
                let key = e.path().to_string();
                anyhow!("scene key `{key}`{}: {said}", prov.origin(&key))
            })?;
        scene.validate_with(&prov)?;
        Ok(scene)
    }

    /// The scene as TOML (every key, resolved).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scene always serialises")
    }
}

/// The scene key nearest to a misspelt `key` (`tisue.cells`), if one is within
/// a few letters' edits.
fn nearest_key(known: &toml::Table, key: &str) -> Option<String> {
    known
        .iter()
        .filter_map(|(section, keys)| Some((section, keys.as_table()?)))
        .flat_map(|(section, keys)| keys.keys().map(move |k| format!("{section}.{k}")))
        .map(|k| (strsim::levenshtein(&k, key), k))
        .min()
        .filter(|(d, _)| *d <= 3.min(key.len() / 3))
        .map(|(_, k)| k)
}

/// Reads a `--set` value as a user writes it: TOML (`0.01`, `"cell"`, `true`), or,
/// where TOML is stricter than people are, a number in any form Rust reads (`.01`,
/// `1e4`, `5.`), or a bare word for a string key.
fn parse_value(raw: &str, default: &toml::Value) -> Result<toml::Value> {
    let toml_value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"));
    let number = raw.replace('_', "").parse::<f64>().ok();
    Ok(match (default, toml_value, number) {
        (toml::Value::String(_), Some(v @ toml::Value::String(_)), _) => v,
        (toml::Value::String(_), _, _) => toml::Value::String(raw.to_string()),
        (toml::Value::Float(_), Some(toml::Value::Integer(i)), _) => toml::Value::Float(i as f64),
        (toml::Value::Float(_), Some(v @ toml::Value::Float(_)), _) => v,
        (toml::Value::Float(_), _, Some(x)) => toml::Value::Float(x),
        (toml::Value::Integer(_), Some(toml::Value::Integer(i)), _) if i < 0 => {
            bail!("expected a whole number, 0 or more, got {raw}")
        }
        (toml::Value::Integer(_), Some(v @ toml::Value::Integer(_)), _) => v,
        (toml::Value::Boolean(_), Some(v @ toml::Value::Boolean(_)), _) => v,
        (toml::Value::Boolean(_), _, _) => bail!("expected true or false, got {raw}"),
        (toml::Value::Integer(_), _, Some(x)) => integral(x)
            .map(toml::Value::Integer)
            .ok_or_else(|| anyhow!("expected a whole number, 0 or more, got {raw}"))?,
        // A list of words as people write them: `p0,area`.
        (toml::Value::Array(_), Some(v @ toml::Value::Array(_)), _) => v,
        (toml::Value::Array(_), _, _) => toml::Value::Array(
            raw.trim_matches('"')
                .split(',')
                .map(str::trim)
                .filter(|w| !w.is_empty())
                .map(|w| toml::Value::String(w.to_string()))
                .collect(),
        ),
        (_, Some(v), _) => v,
        (_, None, _) => bail!("`{raw}` is not a value (numbers as 0.01, words as cell)"),
    })
}

/// `x` as an integer if it is one (`1e4`, `200000.0`).
fn integral(x: f64) -> Option<i64> {
    (x.fract() == 0.0 && x.abs() < 9e15).then_some(x as i64)
}

/// Whole numbers written as floats (`steps = 1e5`) for integer keys.
fn coerce_integers(table: &mut toml::Table, known: &toml::Table) {
    for (section, keys) in table.iter_mut() {
        let Some(keys) = keys.as_table_mut() else {
            continue;
        };
        for (k, v) in keys.iter_mut() {
            let is_int = known
                .get(section)
                .and_then(|s| s.get(k))
                .is_some_and(|d| d.is_integer());
            if let (true, toml::Value::Float(x)) = (is_int, &*v)
                && let Some(i) = integral(*x)
            {
                *v = toml::Value::Integer(i);
            }
        }
    }
}

/// Fills the defaults that depend on other keys, when the user did not write them:
/// - `disorder.sigma` is 0 without disorder (it has no effect there);
/// - `run.msd_every` is 100, or `run.steps / 100` for runs shorter than 10^4 steps;
/// - `run.fit_from_step` is a quarter of `run.steps`;
/// - `observe.every` is `run.msd_every`;
/// - `disorder.tile` is the tiling of the box nearest to tiles of 1/32.
///
/// The resolved scene (`scene.toml`, `--print-scene`) shows the values chosen.
/// [`DEPENDENT_DEFAULTS`] lists these keys.
fn resolve_defaults(table: &mut toml::Table, prov: &Provenance) {
    let d = Scene::default();
    let get = |t: &toml::Table, s: &str, k: &str| t.get(s).and_then(|x| x.get(k)).cloned();
    let int = |t: &toml::Table, s: &str, k: &str, dflt: u64| {
        get(t, s, k)
            .and_then(|v| v.as_integer())
            .map_or(dflt, |v| v.max(0) as u64)
    };
    let set = |t: &mut toml::Table, s: &str, k: &str, v: toml::Value| {
        if !prov.written(&format!("{s}.{k}"))
            && let Some(sec) = t
                .entry(s)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
        {
            sec.insert(k.to_string(), v);
        }
    };
    let kind = get(table, "disorder", "kind").and_then(|v| v.as_str().map(String::from));
    if kind.as_deref() == Some("none") {
        set(table, "disorder", "sigma", toml::Value::Float(0.0));
    }
    let steps = int(table, "run", "steps", d.run.steps);
    let every = if prov.written("run.msd_every") {
        int(table, "run", "msd_every", d.run.msd_every)
    } else {
        default_msd_every(steps)
    };
    set(
        table,
        "run",
        "msd_every",
        toml::Value::Integer(every as i64),
    );
    set(
        table,
        "run",
        "fit_from_step",
        toml::Value::Integer((steps / 4) as i64),
    );
    set(
        table,
        "observe",
        "every",
        toml::Value::Integer(every as i64),
    );
    let cells = int(table, "tissue", "cells", d.tissue.cells as u64);
    let l = (cells as f64).sqrt();
    if l.is_finite() && l > 0.0 {
        set(
            table,
            "disorder",
            "tile",
            toml::Value::Float(l / default_tiles(l) as f64),
        );
    }
}

/// Every key of a scene table with its value, dotted (`tissue.cells`), in the
/// table's order.
pub(crate) fn toml_pairs(prefix: &str, t: &toml::Table, out: &mut Vec<(String, String)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(inner) => toml_pairs(&key, inner, out),
            other => out.push((key, other.to_string())),
        }
    }
}

/// One key's difference between two scene tables, as a user reads it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum KeyChange {
    /// `key = value` now, `was` before.
    Changed {
        key: String,
        value: String,
        was: String,
    },
    /// `key = value`, a key only the newer table has.
    Added { key: String, value: String },
    /// A key only the older table has.
    Removed { key: String, was: String },
}

/// `changes` between two resolved scenes without those of the keys whose
/// defaults follow other keys ([`DEPENDENT_DEFAULTS`]) when another key changed
/// too: the user wrote that key, and the defaults followed it (`disorder.tile`
/// after `tissue.cells`). Also whether any were left out.
pub(crate) fn without_followers(mut changes: Vec<KeyChange>) -> (Vec<KeyChange>, bool) {
    let dependent = |c: &KeyChange| DEPENDENT_DEFAULTS.contains(&c.key());
    let followed = changes.iter().any(|c| !dependent(c)) && changes.iter().any(dependent);
    if followed {
        changes.retain(|c| !dependent(c));
    }
    (changes, followed)
}

/// A resolved scene's TOML (a run folder's `scene.toml`) as a base for
/// overrides: without the followers ([`DEPENDENT_DEFAULTS`]) that hold the
/// default their leaders give, so that they follow an overridden leader again
/// (`--set run.steps` moves `run.fit_from_step` with it) while a value the
/// user chose stays.
pub(crate) fn as_base(resolved: &str) -> Result<String> {
    let table: toml::Table = toml::from_str(resolved)?;
    let value = |t: &toml::Table, key: &str| {
        let (section, k) = key.split_once('.').expect("dotted");
        t.get(section).and_then(|s| s.get(k)).cloned()
    };
    let mut base = table.clone();
    for key in DEPENDENT_DEFAULTS {
        let Some(held) = value(&table, key) else {
            continue;
        };
        let (section, k) = key.split_once('.').expect("dotted");
        let mut without = table.clone();
        if let Some(sec) = without.get_mut(section).and_then(|s| s.as_table_mut()) {
            sec.remove(k);
        }
        let followed = Scene::from_toml(&toml::to_string(&without)?)
            .ok()
            .and_then(|s| value(&toml::Table::try_from(s).ok()?, key));
        if followed.as_ref() == Some(&held)
            && let Some(sec) = base.get_mut(section).and_then(|s| s.as_table_mut())
        {
            sec.remove(k);
        }
    }
    Ok(toml::to_string(&base)?)
}

/// The keys whose defaults follow other keys ([`resolve_defaults`]).
const DEPENDENT_DEFAULTS: [&str; 5] = [
    "disorder.sigma",
    "run.msd_every",
    "run.fit_from_step",
    "observe.every",
    "disorder.tile",
];

impl KeyChange {
    /// The dotted key (`tissue.cells`).
    pub(crate) fn key(&self) -> &str {
        match self {
            Self::Changed { key, .. } | Self::Added { key, .. } | Self::Removed { key, .. } => key,
        }
    }
}

impl std::fmt::Display for KeyChange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Changed { key, value, was } => write!(f, "`{key}` = {value}, was {was}"),
            Self::Added { key, value } => write!(f, "`{key}` = {value} is new"),
            Self::Removed { key, was } => write!(f, "`{key}` is gone (was {was})"),
        }
    }
}

/// What changed from scene table `was` to `is`, key by key, in `is`'s order,
/// then the keys `is` lacks.
pub(crate) fn key_changes(was: &toml::Table, is: &toml::Table) -> Vec<KeyChange> {
    let (mut old, mut new) = (Vec::new(), Vec::new());
    toml_pairs("", was, &mut old);
    toml_pairs("", is, &mut new);
    let mut changes = Vec::new();
    for (key, value) in &new {
        match old.iter().find(|(w, _)| w == key) {
            None => changes.push(KeyChange::Added {
                key: key.clone(),
                value: value.clone(),
            }),
            Some((_, was)) if was != value => changes.push(KeyChange::Changed {
                key: key.clone(),
                value: value.clone(),
                was: was.clone(),
            }),
            _ => {}
        }
    }
    for (key, was) in &old {
        if !new.iter().any(|(i, _)| i == key) {
            changes.push(KeyChange::Removed {
                key: key.clone(),
                was: was.clone(),
            });
        }
    }
    changes
}

/// The first three of `changes`, joined, and how many more there are.
pub(crate) fn first_changes(changes: &[KeyChange]) -> String {
    let more = changes.len().saturating_sub(3);
    let shown: Vec<String> = changes.iter().take(3).map(ToString::to_string).collect();
    let shown = shown.join("; ");
    if more > 0 {
        format!("{shown} (and {more} more)")
    } else {
        shown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str, sets: &[&str]) -> String {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        format!("{:#}", Scene::with_overrides(text, &sets).unwrap_err())
    }

    /// A value of the wrong kind is refused in words a user reads (a whole
    /// number, true or false), not Rust's type names, from --set and from a file.
    #[test]
    fn values_of_the_wrong_kind_are_refused_in_words() {
        for (text, sets, says) in [
            (
                "",
                &["tissue.cells=-5"][..],
                "--set `tissue.cells=-5`: expected a whole number",
            ),
            (
                "",
                &["run.steps=-1"],
                "expected a whole number, 0 or more, got -1",
            ),
            (
                "",
                &["disorder.kind=substrat"],
                "`disorder.kind` (from --set): unknown variant `substrat`",
            ),
            (
                "",
                &["disorder.normalize=yes"],
                "expected true or false, got yes",
            ),
            (
                "",
                &["disorder.normalize=1"],
                "expected true or false, got 1",
            ),
            (
                "[tissue]\ncells = -5\n",
                &[],
                "`tissue.cells`: invalid value: integer `-5`, expected a whole number, 0 or more",
            ),
            ("[disorder]\nnormalize = 1\n", &[], "expected true or false"),
        ] {
            let e = err(text, sets);
            assert!(e.contains(says), "{text:?} {sets:?}: {e}");
            assert!(
                !e.contains("usize") && !e.contains("u64") && !e.contains("boolean"),
                "{e}"
            );
        }
        let e = err("", &["disorder.kind=cell", "disorder.xi=2"]);
        assert!(
            e.starts_with(
                "`disorder.xi` = 2.0 (from --set) has no effect with disorder.kind = \"cell\""
            ),
            "{e}"
        );
        let e = err("[disorder]\nkind = \"none\"\nnormalize = true\n", &[]);
        assert!(
            e.starts_with("`disorder.normalize` = true has no effect"),
            "{e}"
        );
        let on = |v: &str| Scene::with_overrides("", &[format!("disorder.normalize={v}")]);
        assert!(on("true").unwrap().disorder.normalize && !on("false").unwrap().disorder.normalize);
    }

    /// Computed tiles take no memory, so only an averaged substrate warns of its size.
    #[test]
    fn only_a_stored_substrate_warns_of_its_memory() {
        let warns = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            let w = Scene::with_overrides("", &sets).unwrap().warnings();
            w.iter().any(|w| w.contains("GB of memory"))
        };
        assert!(!warns(&["tissue.cells=1000000"]));
        assert!(warns(&["tissue.cells=1000000", "disorder.xi=0.5"]));
        assert!(!warns(&["tissue.cells=65536", "disorder.xi=0.5"]));
    }

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let s = Scene::default();
        s.validate().unwrap();
        assert_eq!(Scene::from_toml(&s.to_toml()).unwrap(), s);
        assert_eq!(Scene::from_toml("").unwrap(), s);
    }

    #[test]
    fn overrides_apply() {
        let s = Scene::with_overrides(
            "[tissue]\ncells = 256\n",
            &[
                "disorder.kind=cell".into(),
                "run.seed = 9".into(),
                "motility.v0=0.2".into(),
            ],
        )
        .unwrap();
        assert_eq!(s.tissue.cells, 256);
        assert_eq!(s.disorder.kind, DisorderKind::Cell);
        assert_eq!(s.run.seed, 9);
        assert_eq!(s.motility.v0, 0.2);
    }

    #[test]
    fn every_bad_key_is_named() {
        assert!(err("", &["tissue.cells=8"]).contains("tissue.cells"));
        assert!(err("", &["tissue.cells=31", "disorder.kind=cell"]).contains("tissue.cells"));
        assert!(err("", &["tissue.shape_index=-1"]).contains("tissue.shape_index"));
        assert!(err("", &["tissue.area_modulus=nan"]).contains("tissue.area_modulus"));
        assert!(err("", &["tissue.perimeter_modulus=-1"]).contains("tissue.perimeter_modulus"));
        assert!(err("", &["tissue.preferred_area=0"]).contains("tissue.preferred_area"));
        assert!(err("", &["motility.v0=-0.1"]).contains("motility.v0"));
        assert!(err("", &["observe.threshold=-1"]).contains("`observe.threshold` = -1"));
        assert!(err("", &["observe.every=0"]).contains("`observe.every` = 0"));
        assert!(err("", &["observe.tension_bins=0"]).contains("observe.tension_bins"));
        assert!(
            err("", &["observe.tension_max=-2"]).contains("`observe.tension_max` = -2"),
            "{}",
            err("", &["observe.tension_max=-2"])
        );
        let gas = [
            "observe.rigidity=true",
            "tissue.area_modulus=0",
            "tissue.perimeter_modulus=0",
        ];
        assert!(err("", &gas).contains("`observe.rigidity` = true"));
        assert!(err("[observe]\nrigid = true\n", &[]).contains("rigid"));
        assert!(
            err("", &["motility.rotational_diffusion=-1"])
                .contains("motility.rotational_diffusion")
        );
        assert!(err("", &["motility.mobility=0"]).contains("motility.mobility"));
        assert!(err("", &["disorder.sigma=-0.1"]).contains("disorder.sigma"));
        assert!(err("", &["disorder.kind=none", "disorder.sigma=0.1"]).contains("disorder.sigma"));
        assert!(err("", &["disorder.kind=wobbly"]).contains("wobbly"));
        assert!(err("", &["disorder.tile=0.3"]).contains("must tile the box"));
        assert!(err("", &["disorder.tile=-1"]).contains("disorder.tile"));
        assert!(err("", &["disorder.xi=40"]).contains("disorder.xi"));
        assert!(err("", &["run.dt=0"]).contains("run.dt"));
        assert!(err("", &["run.dt=1"]).contains("run.dt"));
        assert!(err("", &["run.steps=0"]).contains("run.steps"));
        assert!(err("", &["run.index=2000000"]).contains("run.index"));
        assert!(err("", &["run.msd_every=0"]).contains("run.msd_every"));
        assert!(err("", &["run.fit_from_step=200000"]).contains("run.fit_from_step"));
        assert!(
            err("", &["run.seed=-1"]).contains("run.seed"),
            "{}",
            err("", &["run.seed=-1"])
        );
        assert!(
            err("", &["tissue.cell=100"]).contains("unknown key (did you mean `tissue.cells`?")
        );
        let e = err("", &["tisue.cells=100"]);
        assert!(e.contains("did you mean `tissue.cells`?"), "{e}");
        let e = err("", &["colour.red=1"]);
        assert!(
            e.contains("unknown key") && !e.contains("did you mean"),
            "{e}"
        );
        assert!(err("", &["cells"]).contains("KEY=VALUE"));
        assert!(err("[tissue]\ncels = 3\n", &[]).contains("cels"));
        assert!(err("[tissue\n", &[]).contains("scene file"));
        assert!(err("", &["run.dt=1", "run.dt=2"]).contains("twice"));
        assert!(err("", &["run.steps=1.5"]).contains("whole number"));
        // Always validated, whatever the disorder.
        for kind in ["none", "cell"] {
            let k = format!("disorder.kind={kind}");
            assert!(err("", &[&k, "disorder.tile=-1"]).contains("disorder.tile"));
            assert!(err("", &[&k, "disorder.xi=nan"]).contains("disorder.xi"));
        }
        // Negative shape indices are refused, blaming what the user wrote.
        let e = err("", &["disorder.sigma=2"]);
        assert!(
            e.starts_with("`disorder.sigma` (from --set)") && e.contains("negative"),
            "{e}"
        );
        let e = err("[tissue]\nshape_index = 0.5\n", &[]);
        assert!(e.starts_with("`tissue.shape_index`:"), "{e}");
        // Found by an adversary: each named, none a panic or a silent NaN.
        let e = err(
            "",
            &[
                "tissue.cells=256",
                "disorder.tile=0.031249999996875",
                "disorder.xi=15.999999999",
            ],
        );
        assert!(
            e.starts_with("`disorder.xi` = 15.999999999 (from --set)"),
            "{e}"
        );
        assert!(err("", &["run.dt=1e-300"]).starts_with("`run.dt` = 1e-300 (from --set)"));
        assert!(err("", &["motility.rotational_diffusion=1e40"]).contains("rotational_diffusion"));
        assert!(err("", &["tissue.preferred_area=1e61"]).contains("preferred_area"));
        assert!(err("foo = 1\n", &[]).contains("unknown key `foo`"));
        assert!(err("", &["motility.v0=60"]).starts_with("`motility.v0` = 60.0 (from --set)"));
        assert!(
            err("", &["tissue.shape_index=1e300"]).starts_with("`tissue.shape_index` = 1e300 ")
        );
        // An unstable step blames the key the user wrote.
        let e = err("", &["tissue.area_modulus=1e6"]);
        assert!(
            e.starts_with("`tissue.area_modulus` = 1000000.0 (from --set)"),
            "{e}"
        );
        let e = err("", &["tissue.preferred_area=1e6"]);
        assert!(e.starts_with("`tissue.preferred_area`"), "{e}");
    }

    #[test]
    fn output_keys_are_validated() {
        let ok = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            Scene::with_overrides("", &sets).unwrap_or_else(|e| panic!("{sets:?}: {e:#}"))
        };
        let s = ok(&[
            "output.trajectory_every=1000",
            "output.trajectory_fields=p0, area",
        ]);
        assert_eq!(s.output.trajectory_fields, ["p0", "area"]);
        let s = ok(&[
            "output.trajectory_every=200",
            r#"output.trajectory_fields=["theta","cluster_shape"]"#,
            "observe.rigidity=true",
        ]);
        assert_eq!(Scene::from_toml(&s.to_toml()).unwrap(), s);
        let e = err("", &["output.trajectory_every=300"]);
        assert!(
            e.starts_with("`output.trajectory_every` = 300 (from --set)")
                && e.contains("divide run.steps = 200000"),
            "{e}"
        );
        let e = err(
            "",
            &[
                "output.trajectory_every=100",
                "output.trajectory_fields=p0,speed",
            ],
        );
        assert!(
            e.starts_with(r#"`output.trajectory_fields` = ["p0", "speed"] (from --set): `speed` is not a field"#),
            "{e}"
        );
        let e = err(
            "",
            &[
                "output.trajectory_every=100",
                "output.trajectory_fields=p0,p0",
            ],
        );
        assert!(e.contains("`p0` is given twice"), "{e}");
        let e = err("[output]\ntrajectory_fields = [\"p0\"]\n", &[]);
        assert!(
            e.starts_with("`output.trajectory_fields` = [\"p0\"] is out of range")
                && e.contains("set output.trajectory_every"),
            "{e}"
        );
        let e = err(
            "",
            &[
                "output.trajectory_every=100",
                "output.trajectory_fields=cluster_pref",
            ],
        );
        assert!(e.contains("set observe.rigidity = true"), "{e}");
        let e = err(
            "",
            &[
                "output.trajectory_every=100",
                "output.trajectory_fields=cluster_pref",
                "observe.rigidity=true",
                "observe.every=30",
            ],
        );
        assert!(
            e.starts_with("`output.trajectory_every` = 100 (from --set)")
                && e.contains("multiple of observe.every = 30"),
            "{e}"
        );
        let gas = [
            "tissue.area_modulus=0",
            "tissue.perimeter_modulus=0",
            "output.trajectory_every=100",
        ];
        let e = err("", &[&gas[..], &["output.trajectory_fields=area"]].concat());
        assert!(e.contains("active gas"), "{e}");
        ok(&[&gas[..], &["output.trajectory_fields=p0,theta"]].concat());
        assert!(err("[output]\nevery = 3\n", &[]).contains("every"));
        let w = ok(&["output.trajectory_every=1"]).warnings();
        assert!(w.iter().any(|l| l.contains("about 4.9 GB")), "{w:?}");
        assert!(ok(&["output.trajectory_every=100"]).warnings().is_empty());
    }

    /// D fitted over a few persistence times (the MSD still ballistic) is
    /// flagged; the default protocol, an active gas without rotation, or a
    /// tissue without propulsion are not.
    #[test]
    fn a_fit_within_the_ballistic_regime_is_flagged() {
        let short = |sets: &[&str]| {
            let w =
                Scene::with_overrides("", &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())
                    .unwrap()
                    .warnings();
            w.iter().any(|l| l.contains("persistence times"))
        };
        assert!(short(&[
            "run.steps=5",
            "run.fit_from_step=1",
            "run.msd_every=1"
        ]));
        assert!(short(&[
            "run.steps=400",
            "run.fit_from_step=100",
            "run.msd_every=10"
        ]));
        // Long enough, but from a start inside the first persistence time.
        assert!(short(&[
            "run.steps=4000",
            "run.fit_from_step=50",
            "run.msd_every=10"
        ]));
        assert!(short(&["motility.rotational_diffusion=0.001"]));
        assert!(!short(&[]));
        assert!(!short(&[
            "run.steps=4000",
            "run.fit_from_step=1000",
            "run.msd_every=10"
        ]));
        let still = [
            "motility.v0=0",
            "run.steps=400",
            "run.fit_from_step=100",
            "run.msd_every=10",
        ];
        assert!(!short(&still));
        // The warning says which of the two is wrong.
        let said = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            Scene::with_overrides("", &sets)
                .unwrap()
                .warnings()
                .join("\n")
        };
        let w = said(&["run.steps=4000", "run.fit_from_step=50", "run.msd_every=10"]);
        assert!(
            w.contains("still ballistic") && !w.contains("too short"),
            "{w}"
        );
        let w = said(&[
            "run.steps=1000",
            "run.fit_from_step=500",
            "run.msd_every=10",
        ]);
        assert!(w.contains("too short") && !w.contains("ballistic"), "{w}");
        assert!(w.contains("raise run.steps"), "{w}");
    }

    /// A --set that breaks a value the file pins is what the error names.
    #[test]
    fn an_error_blames_the_set_key_over_the_files() {
        let e = err(
            "[run]\nsteps = 100000\nfit_from_step = 50000\n",
            &["run.steps=20000"],
        );
        assert!(
            e.starts_with("`run.steps` = 20000 (from --set) is out of range"),
            "{e}"
        );
    }

    /// Defaults that depend on other keys follow what the user set, so that no error
    /// names a default the user never wrote.
    #[test]
    fn defaults_follow_what_was_set() {
        let ok = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            Scene::with_overrides("", &sets).unwrap_or_else(|e| panic!("{sets:?}: {e:#}"))
        };
        assert_eq!(ok(&["disorder.kind=none"]).disorder.sigma, 0.0);
        let s = ok(&["tissue.cells=64", "tissue.preferred_area=1e-5"]);
        assert_eq!((s.disorder.xi, s.tiles_per_side()), (0.0, 256));
        let s = ok(&["run.steps=1000"]);
        assert_eq!((s.run.msd_every, s.run.fit_from_step), (10, 250));
        let s = ok(&["run.steps=50"]);
        assert_eq!((s.run.msd_every, s.run.fit_from_step), (1, 12));
        let s = ok(&["run.steps=2"]);
        assert_eq!((s.run.msd_every, s.run.fit_from_step), (1, 0));
        let s = ok(&["run.steps=1e4", "run.dt=.005"]);
        assert_eq!((s.run.steps, s.run.dt), (10_000, 0.005));
        for cells in ["1000", "500", "4097", "64"] {
            let s = ok(&[&format!("tissue.cells={cells}")]);
            let n = s.side_in_cells() / s.disorder.tile;
            assert!((n - n.round()).abs() < 1e-9 && (s.disorder.tile * 32.0 - 1.0).abs() < 0.02);
            assert_eq!(s.disorder.xi, 0.0);
        }
        let s = ok(&["tissue.preferred_area=2"]);
        assert_eq!((s.tiles_per_side(), s.disorder.tile), (1024, 0.03125));
        // The resolved scene reads back to itself.
        assert_eq!(Scene::from_toml(&s.to_toml()).unwrap(), s);
        // What the user wrote is kept, and then checked.
        assert_eq!(ok(&["run.steps=1000", "run.msd_every=7"]).run.msd_every, 7);
        assert!(
            err("", &["run.steps=2", "run.msd_every=5"])
                .contains("`run.msd_every` = 5 (from --set)")
        );
        let e = err("", &["run.steps=1"]);
        assert!(e.starts_with("`run.steps` = 1 (from --set)"), "{e}");
    }
}
