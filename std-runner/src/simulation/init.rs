//! A fresh run: the initial state drawn from the scene's seeds.

use super::{MeshCounters, Observers, Report, Simulation, moduli, substrate_of};
use crate::config::{DisorderKind, Scene};
use crate::substrate::SubstrateField;
use crate::tissue::{Tissue, hilbert_order, permuted};
use anyhow::{Context, Result};
use confluent_core::dynamics::{Motion, ShapeIndex, Substrate};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::{MeshError, PeriodicBox};

impl Simulation {
    /// A fresh run of `scene`: random positions and polarities, disorder drawn, mesh
    /// built. Everything is drawn from the run's streams, so it is reproducible.
    pub fn new(scene: Scene) -> Result<Self> {
        Self::new_reporting(scene, &|_, _, _| {})
    }

    /// [`Simulation::new`], reporting the progress of long preparations (the
    /// substrate's averaging).
    pub fn new_reporting(scene: Scene, report: Report<'_>) -> Result<Self> {
        scene.validate()?;
        let n = scene.tissue.cells;
        let l = scene.box_side();
        let bx = PeriodicBox::new(l, l)?;
        let mut init = Stream::new(scene.run.seed, scene.run.index, Purpose::Initial);
        let (substrate, substrate_disk) = substrate_of(&scene, report)?;
        let p0 = match scene.disorder.kind {
            DisorderKind::Cell => {
                let mut rng = Stream::new(scene.run.seed, scene.run.index, Purpose::Disorder);
                (0..n)
                    .map(|_| scene.tissue.shape_index + scene.disorder.sigma * rng.normal())
                    .collect()
            }
            _ => vec![scene.tissue.shape_index; n],
        };
        let theta: Vec<f64> = (0..n)
            .map(|_| std::f64::consts::TAU * init.uniform())
            .collect();
        // Uniform random centres now and then leave a hole too large for a small box;
        // redraw (deterministically, from the same stream) rather than fail.
        let mut tries = 0;
        let mut tissue = loop {
            let x: Vec<f64> = (0..n).map(|_| bx.wrap(l * init.uniform(), 0.0).0).collect();
            let y: Vec<f64> = (0..n).map(|_| bx.wrap(0.0, l * init.uniform()).1).collect();
            // Renumbering is free: cells are statistically identical before their
            // disorder is assigned.
            let order = hilbert_order(&bx, &x, &y);
            let (x, y) = (permuted(&x, &order), permuted(&y, &order));
            match Tissue::new(bx, x, y, p0.clone(), moduli(&scene)) {
                Ok(t) => break t,
                Err(MeshError::EdgeTooLong { .. }) if tries < 100 => tries += 1,
                Err(e) => return Err(e).context("building the initial mesh"),
            }
        };
        // Each step refreshes the shape indices again; refreshed here too, the state
        // before the first step (a checkpoint of it) is already the scene's.
        let c = &mut tissue.cells;
        match &substrate {
            None => {}
            Some(SubstrateField::Tiles { tiles, .. }) => tiles.refresh(&c.x, &c.y, &mut c.p0),
            Some(SubstrateField::Averaged(f)) => Substrate::new(&bx, &f.values, f.n, f.n)
                .expect("field sized by the scene")
                .refresh(&c.x, &c.y, &mut c.p0),
        }
        Ok(Self {
            tissue,
            motion: Motion {
                theta: crate::pages::copied(&theta),
                dx: crate::pages::filled(n, 0.0),
                dy: crate::pages::filled(n, 0.0),
            },
            substrate,
            substrate_disk,
            last_tiles: Vec::new(),
            noise: Stream::new(scene.run.seed, scene.run.index, Purpose::Noise),
            step: 0,
            samples: Vec::new(),
            counters: MeshCounters::default(),
            observers: scene
                .observe
                .rigidity
                .then(|| Observers::new(&scene.observe, n)),
            observed: Observers::empty(&scene.observe),
            frames: Vec::new(),
            ids: Vec::new(),
            scene,
        })
    }
}
