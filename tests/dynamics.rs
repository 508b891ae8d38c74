//! The dynamics: random streams, the integrator, active Brownian motion, the
//! homogeneous tissue's solid and fluid, determinism and restarts.

use confluent::config::Scene;
use confluent::simulation::Simulation;
use confluent_core::rng::{Purpose, Stream};

fn scene(sets: &[&str]) -> Scene {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scene::with_overrides("", &sets).unwrap()
}

fn no_hook() -> impl FnMut(&mut confluent_core::CellsMut<'_>) {
    |_| {}
}

fn run(sim: &mut Simulation) {
    let end = sim.total_steps() + 1;
    sim.run_until(end, &mut no_hook()).unwrap();
}

/// The standard normal generator: moments, and the Kolmogorov-Smirnov distance to
/// the normal CDF over 10^6 draws (1% critical value 1.63 / sqrt(n)).
#[test]
fn gaussian_deviates_are_standard_normal() {
    let mut rng = Stream::new(42, 0, Purpose::Noise);
    let n = 1_000_000;
    let mut v: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
    let mean = v.iter().sum::<f64>() / n as f64;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
    let skew = v.iter().map(|x| (x - mean).powi(3)).sum::<f64>() / n as f64 / var.powf(1.5);
    let kurt = v.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64 / (var * var);
    assert!(mean.abs() < 4.0 / (n as f64).sqrt(), "mean {mean}");
    assert!(
        (var - 1.0).abs() < 4.0 * (2.0 / n as f64).sqrt(),
        "var {var}"
    );
    assert!(skew.abs() < 4.0 * (6.0 / n as f64).sqrt(), "skew {skew}");
    assert!(
        (kurt - 3.0).abs() < 4.0 * (24.0 / n as f64).sqrt(),
        "kurtosis {kurt}"
    );
    v.sort_by(f64::total_cmp);
    let cdf = |x: f64| 0.5 * libm::erfc(-x / std::f64::consts::SQRT_2);
    let ks = v
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            let f = cdf(x);
            (f - i as f64 / n as f64)
                .abs()
                .max(((i + 1) as f64 / n as f64 - f).abs())
        })
        .fold(0.0, f64::max);
    assert!(ks < 1.63 / (n as f64).sqrt(), "KS distance {ks}");
}

#[test]
fn streams_are_reproducible_and_distinct() {
    let draw = |seed, run, p| {
        let mut s = Stream::new(seed, run, p);
        (0..8).map(|_| s.uniform().to_bits()).collect::<Vec<_>>()
    };
    assert_eq!(draw(1, 0, Purpose::Noise), draw(1, 0, Purpose::Noise));
    assert_ne!(draw(1, 0, Purpose::Noise), draw(1, 1, Purpose::Noise));
    assert_ne!(draw(1, 0, Purpose::Noise), draw(1, 0, Purpose::Initial));
    assert_ne!(draw(1, 0, Purpose::Noise), draw(2, 0, Purpose::Noise));
}

/// Without propulsion and without forces nothing moves, bit for bit.
#[test]
fn no_motion_without_propulsion_or_forces() {
    let mut sim = Simulation::new(scene(&[
        "tissue.cells=256",
        "tissue.area_modulus=0",
        "tissue.perimeter_modulus=0",
        "motility.v0=0",
        "disorder.kind=none",
        "disorder.sigma=0",
        "run.relax_steps=0",
        "run.steps=500",
        "run.fit_from_step=100",
    ]))
    .unwrap();
    let (x0, y0) = (sim.tissue.cells.x.clone(), sim.tissue.cells.y.clone());
    run(&mut sim);
    assert_eq!(sim.tissue.cells.x, x0);
    assert_eq!(sim.tissue.cells.y, y0);
    assert!(sim.samples.iter().all(|s| s.msd == 0.0));
}

/// The host hook adds forces between the force evaluation and the move: a constant
/// pull moves every cell by mu F dt per step.
#[test]
fn host_hook_forces_move_cells() {
    let mut sim = Simulation::new(scene(&[
        "tissue.cells=256",
        "tissue.area_modulus=0",
        "tissue.perimeter_modulus=0",
        "motility.v0=0",
        "motility.mobility=2",
        "disorder.kind=none",
        "disorder.sigma=0",
        "run.relax_steps=0",
        "run.steps=1000",
        "run.fit_from_step=100",
    ]))
    .unwrap();
    let mut hook = |c: &mut confluent_core::CellsMut<'_>| c.fx.iter_mut().for_each(|f| *f = 0.5);
    sim.run_until(sim.total_steps() + 1, &mut hook).unwrap();
    // 1000 steps of 2 * 0.5 * 0.01 = 10 in x.
    for (&dx, &dy) in sim.motion.dx.iter().zip(&sim.motion.dy) {
        assert!((dx - 10.0).abs() < 1e-9 && dy == 0.0);
    }
}

/// Rotational noise: increments have mean 0 and variance 2 D_r dt.
#[test]
fn angle_increments_have_variance_2_dr_dt() {
    let mut sim = Simulation::new(scene(&[
        "tissue.cells=4096",
        "tissue.area_modulus=0",
        "tissue.perimeter_modulus=0",
        "motility.rotational_diffusion=0.7",
        "disorder.kind=none",
        "disorder.sigma=0",
        "run.relax_steps=0",
        "run.steps=100",
        "run.msd_every=10",
        "run.fit_from_step=10",
    ]))
    .unwrap();
    let mut incs = Vec::new();
    for s in 1..=50 {
        let before = sim.motion.theta.clone();
        sim.run_until(s, &mut no_hook()).unwrap();
        incs.extend(sim.motion.theta.iter().zip(&before).map(|(a, b)| a - b));
    }
    let n = incs.len() as f64;
    let mean = incs.iter().sum::<f64>() / n;
    let var = incs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
    let want = 2.0 * 0.7 * 0.01;
    assert!(mean.abs() < 4.0 * (want / n).sqrt(), "mean {mean}");
    assert!(
        (var / want - 1.0).abs() < 4.0 * (2.0 / n).sqrt(),
        "var {var} vs {want}"
    );
}

/// With the mechanics off the cells are active Brownian particles. For the
/// Euler-Maruyama scheme the MSD after k steps is exactly
/// `v0² dt² Σ_{j,l<k} exp(-D_r dt |j - l|)`, which tends to
/// `2 (v0/D_r)² (D_r t - 1 + exp(-D_r t))` as dt -> 0. 4096 particles: the
/// statistical error of the MSD is about 1/sqrt(N) = 1.6%.
#[test]
fn active_gas_msd_is_abp() {
    let (v0, dr, dt) = (1.0, 1.0, 0.01);
    let mut sim = Simulation::new(scene(&[
        "tissue.cells=4096",
        "tissue.area_modulus=0",
        "tissue.perimeter_modulus=0",
        "motility.v0=1",
        "motility.rotational_diffusion=1",
        "disorder.kind=none",
        "disorder.sigma=0",
        "run.relax_steps=0",
        "run.steps=1000",
        "run.msd_every=10",
        "run.fit_from_step=500",
    ]))
    .unwrap();
    run(&mut sim);
    let rho = f64::exp(-dr * dt);
    for s in sim.samples.iter().skip(1) {
        let k = (s.t / dt).round() as i64;
        let sum: f64 = k as f64
            + 2.0
                * (1..k)
                    .map(|m| (k - m) as f64 * rho.powi(m as i32))
                    .sum::<f64>();
        let exact = v0 * v0 * dt * dt * sum;
        let t = s.t;
        let continuum = 2.0 * (v0 / dr).powi(2) * (dr * t - 1.0 + (-dr * t).exp());
        assert!(
            (s.msd / exact - 1.0).abs() < 0.07,
            "t {t}: msd {} vs {exact}",
            s.msd
        );
        assert!(
            (exact / continuum - 1.0).abs() < 0.01,
            "discretisation at t {t}"
        );
    }
}

fn homogeneous(p0: f64) -> Simulation {
    let mut sim = Simulation::new(scene(&[
        "tissue.cells=256",
        &format!("tissue.shape_index={p0}"),
        "disorder.kind=none",
        "disorder.sigma=0",
        "run.relax_steps=5000",
        "run.steps=50000",
        "run.msd_every=500",
        "run.fit_from_step=10000",
        "run.seed=3",
    ]))
    .unwrap();
    run(&mut sim);
    sim
}

/// Bi et al. 2016: below p0* ~ 3.81 the tissue is a solid (caged cells, MSD
/// saturates, observed shape index q stays near 3.81); above it flows and q follows
/// p0.
#[test]
fn homogeneous_tissue_solid_and_fluid() {
    use confluent::simulation::fit_diffusion;
    let solid = homogeneous(3.6);
    let fluid = homogeneous(4.0);
    let (d_solid, _) = fit_diffusion(&solid.samples, 100.0);
    let (d_fluid, se_fluid) = fit_diffusion(&fluid.samples, 100.0);
    let last = |s: &Simulation| s.samples.last().unwrap().msd;
    let q = |s: &Simulation| s.samples.iter().map(|x| x.q).sum::<f64>() / s.samples.len() as f64;
    eprintln!(
        "solid: D {d_solid:e} msd {} q {}; fluid: D {d_fluid:e} ± {se_fluid:e} msd {} q {}",
        last(&solid),
        q(&solid),
        last(&fluid),
        q(&fluid)
    );
    assert!(
        last(&solid) < 0.2,
        "caged cells move less than a cell radius"
    );
    // Over seeds 1-10 the solid's D ranged from -1e-5 to 7e-5 and the fluid's
    // from 8e-4 to 1.05e-3 (`confluent run` with this scene, both generators of
    // the polarity noise): a tenfold gap holds for every pair.
    assert!(d_fluid > 10.0 * se_fluid && d_fluid > 10.0 * d_solid.abs());
    assert!(
        last(&fluid) > 1.0,
        "fluid cells travel more than a cell size"
    );
    assert!((q(&solid) - 3.81).abs() < 0.05, "solid q {}", q(&solid));
    assert!((q(&fluid) - 4.0).abs() < 0.05, "fluid q {}", q(&fluid));
    solid.tissue.validate().unwrap_or_else(|e| panic!("{e}"));
}

fn small(sets: &[&str]) -> Scene {
    let defaults = [
        "tissue.cells=256",
        "run.relax_steps=300",
        "run.steps=1200",
        "run.msd_every=50",
        "run.fit_from_step=400",
    ];
    confluent_suite::scene_with(&defaults, sets)
}

fn assert_same(a: &Simulation, b: &Simulation) {
    // Compared through a hash-like digest first so a failure prints a line, not MBs.
    assert_eq!(a.step, b.step);
    assert_eq!(a.samples, b.samples, "samples differ");
    assert!(a.state() == b.state(), "states differ");
    assert_eq!(a.tissue.cells.area, b.tissue.cells.area);
    assert_eq!(a.tissue.mesh.triangles(), b.tissue.mesh.triangles());
}

#[test]
fn same_scene_and_seed_give_identical_runs() {
    for kind in [
        &["disorder.kind=substrate", "disorder.xi=0.5"][..],
        &["disorder.kind=cell"],
        &["disorder.kind=none", "disorder.sigma=0"],
    ] {
        let mut a = Simulation::new(small(kind)).unwrap();
        let mut b = Simulation::new(small(kind)).unwrap();
        run(&mut a);
        run(&mut b);
        assert_same(&a, &b);
        let mut c = Simulation::new(small(&[kind, &["run.seed=2"][..]].concat())).unwrap();
        run(&mut c);
        assert_ne!(a.state().x, c.state().x, "another seed is another run");
    }
}

/// Stopping anywhere, saving the state through its JSON form, and continuing gives
/// the uninterrupted run bit for bit (the mesh is rebuilt: the tie rule makes it
/// unique, so it is the same mesh).
#[test]
fn checkpoint_restart_is_bit_identical() {
    let sc = small(&["disorder.kind=substrate", "disorder.xi=0.25"]);
    let mut whole = Simulation::new(sc.clone()).unwrap();
    run(&mut whole);
    for stop in [1, 299, 300, 301, 777, 1500] {
        let mut first = Simulation::new(sc.clone()).unwrap();
        first.run_until(stop, &mut no_hook()).unwrap();
        let json = serde_json::to_string(&first.state()).unwrap();
        let mut second = Simulation::from_state(serde_json::from_str(&json).unwrap()).unwrap();
        run(&mut second);
        assert_same(&whole, &second);
    }
}

/// A corrupt checkpoint is refused with an error naming what is wrong, never a
/// panic or a run on garbage.
#[test]
fn restore_rejects_a_corrupt_checkpoint() {
    let mut sim = Simulation::new(small(&["disorder.kind=cell"])).unwrap();
    sim.run_until(350, &mut no_hook()).unwrap();
    let good = sim.state();
    type Corrupt = Box<dyn Fn(&mut confluent::simulation::State)>;
    let cases: Vec<(&str, Corrupt)> = vec![
        ("column `theta`", Box::new(|s| s.theta[3] = f64::NAN)),
        ("column `dx` has", Box::new(|s| s.dx.truncate(10))),
        ("past the end", Box::new(|s| s.step = 10_000_000)),
        ("checkpoint mesh", Box::new(|s| s.mesh.0[7][1] = 1_000_000)),
        ("checkpoint mesh", Box::new(|s| s.mesh.1[5][0] = 0)),
        ("checkpoint mesh", Box::new(|s| s.mesh.0.swap(0, 1))),
        (
            "sizes",
            Box::new(|s| {
                s.mesh.2.pop();
            }),
        ),
        ("rebuilding the mesh", Box::new(|s| s.x[0] = -1.0)),
        ("tissue.cells", Box::new(|s| s.scene.tissue.cells = 3)),
    ];
    for (what, corrupt) in cases {
        let mut st = good.clone();
        corrupt(&mut st);
        let r =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| Simulation::from_state(st)));
        let e = format!("{:#}", r.expect("no panic").err().expect("refused"));
        assert!(e.contains(what), "{what}: {e}");
    }
    Simulation::from_state(good).unwrap();
}

/// The same through `confluent run --resume`: outputs equal an uninterrupted run's.
#[test]
fn resumed_run_writes_the_same_outputs() {
    use confluent::run::{Outcome, RunOptions, checkpoint, run as run_scene};
    let base = std::env::temp_dir().join(format!("confluent-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let sc = small(&[
        "disorder.kind=cell",
        "run.checkpoint_every=400",
        "observe.rigidity=true",
        "observe.every=150",
    ]);
    let opts = |d: &str, resume| RunOptions {
        out: base.join(d),
        resume,
        force: false,
        progress: false,
        threads: None,
    };
    let ran = |o: Outcome| match o {
        Outcome::Ran(s) => s,
        _ => panic!("the run did not go to its end"),
    };
    let whole = ran(run_scene(sc.clone(), &opts("whole", false)).unwrap());
    // A run killed after 700 steps: its last checkpoint.
    let mut part = Simulation::new(sc.clone()).unwrap();
    part.run_until(700, &mut no_hook()).unwrap();
    std::fs::create_dir_all(base.join("resumed")).unwrap();
    std::fs::write(base.join("resumed/scene.toml"), sc.to_toml()).unwrap();
    checkpoint(&base.join("resumed"), &part, 0.0).unwrap();
    let resumed = ran(run_scene(sc.clone(), &opts("resumed", true)).unwrap());
    assert_eq!(whole.d.to_bits(), resumed.d.to_bits());
    for f in [
        "msd.csv",
        "positions.npy",
        "p0.npy",
        "area.npy",
        "perimeter.npy",
        "theta.npy",
        "observables.csv",
        "cluster_pref.npy",
        "cluster_shape.npy",
    ] {
        assert_eq!(
            std::fs::read(base.join("whole").join(f)).unwrap(),
            std::fs::read(base.join("resumed").join(f)).unwrap(),
            "{f}"
        );
    }
    // A finished run is never overwritten.
    let again = run_scene(sc, &opts("whole", false)).err().unwrap();
    assert!(format!("{again}").contains("finished run"), "{again}");
    std::fs::remove_dir_all(&base).unwrap();
}

/// The observers change nothing of the dynamics; they observe every
/// `observe.every` production steps and the final state, whose labels agree with
/// its shape indices and shapes.
#[test]
fn observers_observe_without_changing_the_run() {
    let plain = small(&["disorder.kind=cell", "tissue.shape_index=3.82"]);
    let observed = small(&[
        "disorder.kind=cell",
        "tissue.shape_index=3.82",
        "observe.rigidity=true",
        "observe.every=500",
    ]);
    let (mut a, mut b) = (
        Simulation::new(plain).unwrap(),
        Simulation::new(observed).unwrap(),
    );
    run(&mut a);
    run(&mut b);
    assert_eq!(a.samples, b.samples);
    assert!(a.state().x == b.state().x && a.state().theta == b.state().theta);
    assert!(a.observers.is_none() && a.observed.rows.is_empty());
    // Production steps 0, 500 and 1000, then the final state at 1200.
    let t: Vec<f64> = b.observed.rows.iter().map(|r| r.t).collect();
    assert_eq!(t, [0.0, 5.0, 10.0, 12.0]);
    let last = b.observed.rows.last().unwrap();
    let c = &b.tissue.cells;
    let n = c.x.len();
    let labels = &b.observers.as_ref().unwrap().labels;
    let by_pref: Vec<bool> = c.p0.iter().map(|&p| p < 3.8).collect();
    let by_shape: Vec<bool> = (0..n)
        .map(|i| c.perimeter[i] / c.area[i].sqrt() < 3.8)
        .collect();
    for (k, rigid) in [by_pref, by_shape].iter().enumerate() {
        let count = rigid.iter().filter(|&&r| r).count();
        assert!(count > 10 && count < n - 10, "{count} rigid of {n}");
        for i in 0..n {
            assert_eq!(labels[k][i] >= 0, rigid[i], "cell {i}");
        }
        let largest = labels[k].iter().filter(|&&l| l == 0).count();
        let (f_r, phi) = if k == 0 {
            (last.f_r_pref, last.phi_pref)
        } else {
            (last.f_r_shape, last.phi_shape)
        };
        assert_eq!(f_r, count as f64 / n as f64);
        assert_eq!(phi, largest as f64 / count as f64);
    }
    let h = &b.observed.tension;
    assert_eq!(
        h.counts.iter().sum::<u64>() + h.below + h.above,
        4 * n as u64
    );
}

/// The averaged substrate under both readings: as the text states (sd sigma /
/// sqrt(n)), and normalised (the same field rescaled about its mean to sd sigma).
#[test]
fn normalized_substrate_has_sd_sigma() {
    let sc = |normalize: &str| small(&["disorder.kind=substrate", "disorder.xi=1.0", normalize]);
    let plain = Simulation::new(sc("disorder.normalize=false")).unwrap();
    let norm = Simulation::new(sc("disorder.normalize=true")).unwrap();
    let (a, b) = (
        plain.substrate.clone().unwrap().to_field(),
        norm.substrate.clone().unwrap().to_field(),
    );
    let ((ma, sa), (mb, sb)) = (a.stats(), b.stats());
    let sigma = 0.184;
    let n = plain.substrate_disk as f64;
    assert!(n > 100.0, "{n} tiles in the disk");
    // The text's reading: about sigma / sqrt(n) (the disks overlap, so not exactly).
    assert!(
        sa < 3.0 * sigma / n.sqrt() && sa > 0.3 * sigma / n.sqrt(),
        "{sa}"
    );
    // Within the rounding of sums over 2^18 tiles.
    assert!(
        (sb - sigma).abs() < 1e-12 && (ma - mb).abs() < 1e-10,
        "{sb} {ma} {mb}"
    );
    // The same landscape, stretched.
    let k = sigma / sa;
    for (va, vb) in a.values.iter().zip(&b.values).step_by(97) {
        assert!((vb - mb - k * (va - ma)).abs() < 1e-10);
    }
    // The cells read the normalised field.
    let c = &norm.tissue.cells;
    let p0_sd = {
        let m = c.p0.iter().sum::<f64>() / c.p0.len() as f64;
        (c.p0.iter().map(|p| (p - m) * (p - m)).sum::<f64>() / c.p0.len() as f64).sqrt()
    };
    assert!(p0_sd > 0.5 * sigma, "{p0_sd}");
}

#[test]
fn shipped_scenes_are_valid() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/scenes");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        Scene::from_toml(&text).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()));
        // Shortened as the README does: the fit and the sampling follow run.steps.
        let short = ["run.steps=20000".to_string()];
        let s = Scene::with_overrides_from(&text, &[("--set", &short)])
            .unwrap_or_else(|e| panic!("{} shortened: {e:#}", p.display()));
        assert_eq!(s.run.fit_from_step, 5000, "{}", p.display());
        n += 1;
    }
    assert_eq!(n, 4);
}

fn high_shape_index(p0: f64, dt: f64, relax: u64, steps: u64) -> Result<Simulation, String> {
    high_shape_index_seeded(p0, dt, relax, steps, 1)
}

fn high_shape_index_seeded(
    p0: f64,
    dt: f64,
    relax: u64,
    steps: u64,
    seed: u64,
) -> Result<Simulation, String> {
    let mut sim = Simulation::new(scene(&[
        "tissue.cells=256",
        &format!("run.seed={seed}"),
        &format!("tissue.shape_index={p0}"),
        "disorder.kind=none",
        &format!("run.dt={dt}"),
        &format!("run.relax_steps={relax}"),
        &format!("run.steps={steps}"),
        &format!("run.msd_every={}", steps / 10),
        "run.fit_from_step=0",
    ]))
    .unwrap();
    let end = sim.total_steps() + 1;
    sim.run_until(end, &mut no_hook())
        .map_err(|e| format!("{e:#}"))?;
    sim.tissue.validate().unwrap_or_else(|e| panic!("{e}"));
    Ok(sim)
}

fn mean_q(sim: &Simulation) -> f64 {
    sim.samples.iter().map(|s| s.q).sum::<f64>() / sim.samples.len() as f64
}

/// Above p0 of about 4.5 the relaxed tissue is full of thin triangles whose forces
/// are far stiffer than the moduli. At p0 = 5.5 the default time step throws cells
/// across their neighbours in most steps: the run warns that moves inverted
/// triangles and were too long, and says to reduce run.dt. With dt ten
/// times smaller and a real relaxation, inversions are rare and q follows p0, as in
/// the fluid of Bi et al. 2016; a relaxation too short leaves triangles inverted in
/// most production steps, and the run warns. Ordinary scenes draw no warning.
#[test]
fn time_step_too_large_for_the_shape_index_is_reported() {
    // So hot a run may also blow up outright (the other sign of too long a
    // step), depending on its chaotic trajectory, which differs between builds
    // with and without FMA: the first seed that runs through.
    let hot = (1..=8)
        .find_map(
            |seed| match high_shape_index_seeded(5.5, 0.01, 20, 300, seed) {
                Ok(sim) => Some(sim),
                Err(e) if e.contains("blew up") => None,
                Err(e) => panic!("{e}"),
            },
        )
        .expect("some seed runs through");
    let w = hot.warnings();
    assert!(
        hot.counters.production_inversions > 250,
        "{:?}",
        hot.counters
    );
    assert!(hot.counters.coarse_steps > 0, "{:?}", hot.counters);
    assert!(
        w.len() == 2 && w.iter().all(|w| w.contains("run.dt")),
        "{w:?}"
    );
    assert!(mean_q(&hot) < 5.0, "q {}", mean_q(&hot));

    let cool = high_shape_index(5.5, 0.001, 4000, 2000).unwrap();
    assert!(
        cool.counters.production_inversions < 2000 / 5,
        "{:?}",
        cool.counters
    );
    assert!(cool.warnings().is_empty(), "{:?}", cool.warnings());
    assert!((mean_q(&cool) - 5.5).abs() < 0.05, "q {}", mean_q(&cool));

    let short = high_shape_index(5.5, 0.001, 200, 2000).unwrap();
    let w = short.warnings();
    assert!(
        w.len() == 1 && w[0].contains("run.dt") && w[0].contains("relax longer"),
        "{w:?} {:?}",
        short.counters
    );

    let ordinary = high_shape_index(3.85, 0.01, 20, 300).unwrap();
    assert!(ordinary.warnings().is_empty(), "{:?}", ordinary.warnings());
}

/// Production that starts from a barely relaxed random start blows up with cells
/// still almost on top of each other: the error blames the relaxation the user
/// shortened, not the time step they left alone. Seeds are tried until one blows
/// up (at N = 16384 after one relaxation step, most do).
#[test]
fn blow_up_after_a_short_relaxation_blames_it() {
    let e = (1..=20)
        .find_map(|seed| {
            let seed = format!("run.seed={seed}");
            let sets = [
                "run.relax_steps=1",
                "tissue.cells=16384",
                "run.steps=200",
                "run.fit_from_step=100",
                &seed,
            ];
            let mut sim = Simulation::new(small(&sets)).unwrap();
            sim.run_until(201, &mut no_hook()).err()
        })
        .expect("some seed blows up");
    let e = format!("{e:#}");
    assert!(
        e.contains("the dynamics blew up")
            && e.contains("run.relax_steps = 1")
            && !e.contains("reduce run.dt"),
        "{e}"
    );
}

/// A time step too large for the moduli (but not refused up front) stops the run
/// with an error that names the step, the cell and the likely cause, rather than
/// continuing on garbage.
#[test]
fn blow_up_is_an_error() {
    let mut sim = Simulation::new(small(&["motility.v0=1", "run.dt=0.1"])).unwrap();
    let e = format!("{:#}", sim.run_until(1500, &mut no_hook()).unwrap_err());
    assert!(
        e.starts_with("production step ")
            && e.contains(": the dynamics blew up: cell")
            && e.contains("reduce run.dt"),
        "{e}"
    );
    // Far beyond, the scene is refused before it starts, naming the key written.
    let e = format!(
        "{:#}",
        Scene::with_overrides("", &["tissue.area_modulus=1e6".into(), "run.dt=0.1".into()])
            .unwrap_err()
    );
    assert!(
        e.starts_with("`run.dt` = 0.1 (from --set)") && e.contains("unstable"),
        "{e}"
    );
}

/// A fluid tissue driven hard (p0 = 4, v0 = 0.5) at dt = 0.01 now and then pushes
/// two centres almost on top of each other, and their forces of order 1 / distance
/// throw them apart: the error names the pair and their distance, and the time step
/// (at dt = 0.005 the same runs go through). Seed 47 blows up within 2 x 10^4
/// steps on an FMA build (at production step 15012; 8 seeds of 1-160, and 14 with
/// the noise stream of `34f8100`); the trajectory is chaotic, so another
/// build's may not, and further seeds are tried.
#[test]
fn centres_pushed_together_are_named() {
    let seeds = [47].into_iter().chain(1..40);
    for seed in seeds {
        let seed = format!("run.seed={seed}");
        let sets = [
            "disorder.kind=none",
            "disorder.sigma=0",
            "tissue.shape_index=4.0",
            "motility.v0=0.5",
            "run.relax_steps=200",
            "run.steps=20000",
            &seed,
        ];
        let mut sim = Simulation::new(small(&sets)).unwrap();
        let Err(e) = sim.run_until(20_200, &mut no_hook()) else {
            continue;
        };
        let e = format!("{e:#}");
        assert!(e.contains(": the dynamics blew up: cell"), "{e}");
        let (_, after) = e.split_once(" sat ").unwrap_or_else(|| panic!("{e}"));
        let distance: f64 = after.split(' ').next().unwrap().parse().unwrap();
        assert!(distance < 0.05, "{e}");
        assert!(
            after.contains(" sqrt(A0) from its neighbour ") && e.ends_with("reduce run.dt"),
            "{e}"
        );
        return;
    }
    panic!("no seed blew up");
}

/// Every random start runs, at every N a scene accepts (32 and up): uniform centres
/// put some pairs almost on top of each
/// other, and the capped relaxation moves them apart without throwing them across
/// the box. Seeds and indices that blew up in the first steps before are among them.
#[test]
fn every_random_start_relaxes() {
    let mut started = 0;
    for (cells, seeds) in [
        (1024usize, 0..12u64),
        (256, 0..40),
        (100, 0..40),
        (64, 0..40),
        (32, 0..40),
    ] {
        for seed in seeds {
            let sc = scene(&[
                &format!("tissue.cells={cells}"),
                &format!("run.seed={seed}"),
                "run.relax_steps=60",
                "run.steps=40",
                "disorder.kind=cell",
            ]);
            let mut sim = Simulation::new(sc).unwrap();
            sim.run_until(101, &mut no_hook())
                .unwrap_or_else(|e| panic!("N = {cells}, seed {seed}: {e:#}"));
            sim.tissue.validate().unwrap();
            started += 1;
        }
    }
    let sc = scene(&["run.seed=28", "run.relax_steps=100", "run.steps=100"]);
    Simulation::new(sc)
        .unwrap()
        .run_until(201, &mut no_hook())
        .unwrap();
    let sc = scene(&["run.index=18", "run.relax_steps=100", "run.steps=100"]);
    Simulation::new(sc)
        .unwrap()
        .run_until(201, &mut no_hook())
        .unwrap();
    assert_eq!(started, 172);
}

/// Lengths are in units of sqrt(A0): with A0 = 4 (lengths doubled), K_A / 4 and
/// 2 v0, the run is the A0 = 1 run with every length doubled, bit for bit (scaling
/// by 2 is exact in binary), and the shape indices are the same numbers, for cell
/// disorder and for an averaged substrate (whose tile and xi scale too).
#[test]
fn a_larger_preferred_area_is_the_same_tissue_scaled() {
    for kind in [
        &["disorder.kind=cell"][..],
        &["disorder.kind=substrate", "disorder.xi=0.25"],
    ] {
        scaled_run_is_the_same(&[kind, &["run.relax_steps=100"][..]].concat());
    }
}

fn scaled_run_is_the_same(sets: &[&str]) {
    let base = small(sets);
    let mut scaled = base.clone();
    scaled.tissue.preferred_area = 4.0;
    scaled.tissue.area_modulus = 0.25;
    scaled.motility.v0 = 0.2;
    let (mut a, mut b) = (
        Simulation::new(base).unwrap(),
        Simulation::new(scaled).unwrap(),
    );
    run(&mut a);
    run(&mut b);
    let (ca, cb) = (&a.tissue.cells, &b.tissue.cells);
    assert_eq!(ca.p0, cb.p0);
    for i in 0..ca.x.len() {
        assert_eq!(
            (2.0 * ca.x[i], 2.0 * ca.y[i]),
            (cb.x[i], cb.y[i]),
            "cell {i}"
        );
        assert_eq!(4.0 * ca.area[i], cb.area[i]);
        assert_eq!(2.0 * ca.perimeter[i], cb.perimeter[i]);
    }
    for (sa, sb) in a.samples.iter().zip(&b.samples) {
        assert_eq!((4.0 * sa.msd, sa.q), (sb.msd, sb.q));
    }
}

/// In a substrate scene each cell's shape index is, at every step, the value of the
/// tile under its centre (and the disorder is fixed in space, not carried along):
/// for an averaged field, stored, and for independent tiles, computed on demand.
#[test]
fn substrate_scene_reads_the_tile_under_each_cell() {
    for xi in ["0.25", "0"] {
        let mut sim = Simulation::new(small(&[
            "disorder.kind=substrate",
            &format!("disorder.xi={xi}"),
            "disorder.sigma=0.3",
        ]))
        .unwrap();
        let field = sim.substrate.clone().unwrap().to_field();
        let (n, l) = (field.n, sim.tissue.bx.lx());
        let mut checked = 0;
        let mut hook = |c: &mut confluent_core::CellsMut<'_>| {
            for i in 0..c.x.len() {
                let ti = ((c.x[i] / l * n as f64) as usize).min(n - 1);
                let tj = ((c.y[i] / l * n as f64) as usize).min(n - 1);
                assert_eq!(c.p0[i], field.values[tj * n + ti]);
                checked += 1;
            }
        };
        sim.run_until(200, &mut hook).unwrap();
        assert_eq!(checked, 200 * 256);
        // The averaged field keeps the mean and shrinks the spread by sqrt(n): a disk
        // of diameter 0.25 over tiles of 1/32 holds the 45 tiles with di² + dj² < 16.
        let (mean, sd) = field.stats();
        let disk = if xi == "0" { 1 } else { 45 };
        assert_eq!(sim.substrate_disk, disk);
        assert!(
            (mean - 3.85).abs() < 0.01 && (sd / (0.3 / (disk as f64).sqrt()) - 1.0).abs() < 0.1,
            "xi {xi}: {mean} {sd}"
        );
    }
}

/// A format-2 checkpoint (before substrate tiles were computed from a hash) of a
/// substrate scene, and one of format 4 or older (before the polarities' noise
/// was drawn per block of cells) of a scene with that noise, are refused with the
/// reason, since they would resume on another substrate or with other noise; any
/// other resumes as before.
#[test]
fn old_checkpoints_resume_unless_their_substrate_or_noise_changed() {
    let still = "motility.rotational_diffusion=0";
    for (sets, version, resumes) in [
        (["disorder.kind=substrate", still], 2, false),
        (["disorder.kind=cell", still], 2, true),
        (["disorder.kind=none", "motility.v0=0"], 4, true),
        (["disorder.kind=none", "run.seed=1"], 4, false),
        (["disorder.kind=cell", "run.seed=1"], 3, false),
        (["disorder.kind=none", "run.seed=1"], 5, true),
    ] {
        let kind = format!("{sets:?}, format {version}");
        let mut sim = Simulation::new(small(&sets)).unwrap();
        sim.run_until(50, &mut |_| {}).unwrap();
        let mut state = sim.state();
        state.version = version;
        match Simulation::from_state(state) {
            Ok(resumed) => {
                assert!(resumes, "{kind}");
                assert_eq!(resumed.tissue.cells.x, sim.tissue.cells.x);
            }
            Err(e) => {
                assert!(!resumes, "{kind}: {e:#}");
                assert!(format!("{e:#}").contains("older confluent"), "{e:#}");
            }
        }
    }
}
