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
    /// Substrate tile side delta.
    pub tile: f64,
    /// Averaging diameter xi of the substrate (xi <= tile: no averaging).
    pub xi: f64,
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
            xi: 0.03125,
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
            checkpoint_every: 0,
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
        }
    }
}

/// Fewest cells a scene accepts.
pub const MIN_SCENE_CELLS: usize = 64;

fn check(ok: bool, key: &str, allowed: &str, value: impl std::fmt::Display) -> Result<()> {
    if ok {
        Ok(())
    } else {
        bail!("`{key}` = {value} is out of range: {allowed}")
    }
}

fn finite(v: f64) -> bool {
    v.is_finite()
}

impl Scene {
    /// Side of the square box, sqrt(N A_0): the mean cell area is A_0.
    pub fn box_side(&self) -> f64 {
        (self.tissue.cells as f64 * self.tissue.preferred_area).sqrt()
    }

    /// Substrate tiles per box side.
    pub fn tiles_per_side(&self) -> usize {
        (self.box_side() / self.disorder.tile).round() as usize
    }

    /// Whether the elastic forces are on (both moduli zero: an active gas, no mesh).
    pub fn has_mechanics(&self) -> bool {
        self.tissue.area_modulus != 0.0 || self.tissue.perimeter_modulus != 0.0
    }

    /// Checks every key; the error names the key and its allowed range.
    pub fn validate(&self) -> Result<()> {
        let t = &self.tissue;
        // Random initial positions in a smaller box rarely keep every Delaunay edge under
        // a quarter of the box, the mesh's minimum-image limit.
        check(
            (MIN_SCENE_CELLS..=1 << 26).contains(&t.cells),
            "tissue.cells",
            &format!(
                "an integer from {MIN_SCENE_CELLS} to 2^26 (fewer random cells cannot keep every Delaunay edge under a quarter of the periodic box)"
            ),
            t.cells,
        )?;
        check(
            finite(t.shape_index) && t.shape_index > 0.0,
            "tissue.shape_index",
            "finite and > 0",
            t.shape_index,
        )?;
        check(
            finite(t.area_modulus) && t.area_modulus >= 0.0,
            "tissue.area_modulus",
            "finite and >= 0",
            t.area_modulus,
        )?;
        check(
            finite(t.perimeter_modulus) && t.perimeter_modulus >= 0.0,
            "tissue.perimeter_modulus",
            "finite and >= 0",
            t.perimeter_modulus,
        )?;
        check(
            finite(t.preferred_area) && t.preferred_area > 0.0,
            "tissue.preferred_area",
            "finite and > 0",
            t.preferred_area,
        )?;
        let m = &self.motility;
        check(
            finite(m.v0) && m.v0 >= 0.0,
            "motility.v0",
            "finite and >= 0",
            m.v0,
        )?;
        check(
            finite(m.rotational_diffusion) && m.rotational_diffusion >= 0.0,
            "motility.rotational_diffusion",
            "finite and >= 0",
            m.rotational_diffusion,
        )?;
        check(
            finite(m.mobility) && m.mobility > 0.0,
            "motility.mobility",
            "finite and > 0",
            m.mobility,
        )?;
        let d = &self.disorder;
        let l = self.box_side();
        check(
            finite(d.sigma) && d.sigma >= 0.0,
            "disorder.sigma",
            "finite and >= 0",
            d.sigma,
        )?;
        if d.kind == DisorderKind::None && d.sigma != 0.0 {
            bail!(
                "`disorder.sigma` = {} has no effect with disorder.kind = \"none\": set it to 0 or choose \"cell\" or \"substrate\"",
                d.sigma
            );
        }
        if d.kind == DisorderKind::Substrate {
            check(
                finite(d.tile) && d.tile > 0.0 && d.tile <= l,
                "disorder.tile",
                &format!("finite, > 0 and <= the box side {l}"),
                d.tile,
            )?;
            let n = l / d.tile;
            check(
                (n - n.round()).abs() < 1e-9 * n,
                "disorder.tile",
                &format!(
                    "a tile that tiles the box: box side {l} / tile must be an integer (it is {n})"
                ),
                d.tile,
            )?;
            check(
                n.round() <= 16384.0,
                "disorder.tile",
                "at most 16384 tiles per side",
                d.tile,
            )?;
            check(
                finite(d.xi) && d.xi >= 0.0 && d.xi < l,
                "disorder.xi",
                &format!("finite, >= 0 and < the box side {l}"),
                d.xi,
            )?;
        }
        let r = &self.run;
        check(
            finite(r.dt) && r.dt > 0.0 && r.dt <= 0.1,
            "run.dt",
            "finite, > 0 and <= 0.1",
            r.dt,
        )?;
        check(r.steps >= 1, "run.steps", ">= 1", r.steps)?;
        // Each index is a long jump of the generator (about a microsecond).
        check(
            r.index < 1 << 20,
            "run.index",
            "below 2^20 = 1048576",
            r.index,
        )?;
        check(
            r.msd_every >= 1 && r.msd_every <= r.steps,
            "run.msd_every",
            &format!("from 1 to run.steps = {}", r.steps),
            r.msd_every,
        )?;
        let fit_points =
            (r.steps / r.msd_every).saturating_sub(r.fit_from_step.div_ceil(r.msd_every)) + 1;
        check(
            r.fit_from_step < r.steps && fit_points >= 3,
            "run.fit_from_step",
            "below run.steps, leaving at least 3 MSD samples (run.msd_every apart) to fit",
            r.fit_from_step,
        )?;
        Ok(())
    }

    /// Parses a scene file (missing keys take the defaults) and validates it.
    pub fn from_toml(text: &str) -> Result<Self> {
        let value: toml::Table = toml::from_str(text).map_err(|e| anyhow!("scene file: {e}"))?;
        Self::from_table(value)
    }

    fn from_table(table: toml::Table) -> Result<Self> {
        let scene: Scene =
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                let inner: &toml::de::Error = e.inner();
                anyhow!("scene key `{}`: {}", e.path(), inner.message())
            })?;
        scene.validate()?;
        Ok(scene)
    }

    /// Applies `KEY=VALUE` overrides (dotted keys, as in the file) to a scene file's
    /// text (empty: the defaults), then parses and validates.
    pub fn with_overrides(text: &str, overrides: &[String]) -> Result<Self> {
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| anyhow!("scene file: {e}"))?;
        let known = toml::Table::try_from(Scene::default())?;
        for o in overrides {
            let (key, raw) = o
                .split_once('=')
                .ok_or_else(|| anyhow!("--set `{o}`: expected KEY=VALUE"))?;
            let key = key.trim();
            let parts: Vec<&str> = key.split('.').collect();
            if parts.len() != 2 || known.get(parts[0]).and_then(|s| s.get(parts[1])).is_none() {
                bail!(
                    "--set `{key}`: unknown key (keys are section.name, e.g. tissue.cells, disorder.kind)"
                );
            }
            let raw = raw.trim();
            let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(raw.to_string()));
            let section = table
                .entry(parts[0])
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            let Some(section) = section.as_table_mut() else {
                bail!("scene file: `{}` must be a table", parts[0]);
            };
            section.insert(parts[1].to_string(), value);
        }
        Self::from_table(table)
    }

    /// The scene as TOML (every key, resolved).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scene always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str, sets: &[&str]) -> String {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        format!("{:#}", Scene::with_overrides(text, &sets).unwrap_err())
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
        assert!(err("", &["tissue.cells=63", "disorder.kind=cell"]).contains("tissue.cells"));
        assert!(err("", &["tissue.shape_index=-1"]).contains("tissue.shape_index"));
        assert!(err("", &["tissue.area_modulus=nan"]).contains("tissue.area_modulus"));
        assert!(err("", &["tissue.perimeter_modulus=-1"]).contains("tissue.perimeter_modulus"));
        assert!(err("", &["tissue.preferred_area=0"]).contains("tissue.preferred_area"));
        assert!(err("", &["motility.v0=-0.1"]).contains("motility.v0"));
        assert!(
            err("", &["motility.rotational_diffusion=-1"])
                .contains("motility.rotational_diffusion")
        );
        assert!(err("", &["motility.mobility=0"]).contains("motility.mobility"));
        assert!(err("", &["disorder.sigma=-0.1"]).contains("disorder.sigma"));
        assert!(err("", &["disorder.kind=none"]).contains("disorder.sigma"));
        assert!(err("", &["disorder.kind=wobbly"]).contains("wobbly"));
        assert!(err("", &["disorder.tile=0.3"]).contains("tiles the box"));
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
        assert!(err("", &["tissue.cell=100"]).contains("unknown key"));
        assert!(err("", &["cells"]).contains("KEY=VALUE"));
        assert!(err("[tissue]\ncels = 3\n", &[]).contains("cels"));
        assert!(err("[tissue\n", &[]).contains("scene file"));
    }
}
