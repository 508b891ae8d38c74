//! The integrators and mesh filters a scene can choose (`run.integrator`,
//! `run.mesh_filter`): Heun's second order against Euler's first on the
//! deterministic motion, the exact filter's bits against the certified one's, and
//! every variant deterministic and resumable.

use confluent::config::Scene;
use confluent::simulation::Simulation;
use confluent_core::dynamics::{Ballistic, Fixed, Motion};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::{Dynamics, Integrator, Stepper};
use confluent_suite::{Rng, relaxed_tissue};

/// The displacements after time `t` of ballistic propulsion under the SPV forces
/// (no noise: the motion is an ODE), from one relaxed tissue, and the edges
/// flipped on the way.
fn displacements(integrator: Integrator, dt: f64, t: f64) -> ((Vec<f64>, Vec<f64>), u32) {
    let mut tissue = relaxed_tissue(64, 3.7, 300, 11);
    let n = tissue.len();
    let mut rng = Rng::new(4);
    let mut motion = Motion {
        theta: (0..n)
            .map(|_| std::f64::consts::TAU * rng.uniform())
            .collect::<Vec<f64>>(),
        dx: vec![0.0; n],
        dy: vec![0.0; n],
    };
    let dynamics = Dynamics {
        dt,
        mobility: 1.0,
        max_move: f64::INFINITY,
        integrator,
    };
    let stepper = Stepper::new(
        tissue.bx,
        tissue.moduli,
        dynamics,
        Fixed,
        Ballistic { v0: 0.3 },
    );
    let mut noise = Stream::new(1, 0, Purpose::Noise);
    let steps = (t / dt).round() as usize;
    let mut flips = 0;
    for _ in 0..steps {
        flips += tissue
            .step(
                &stepper,
                &mut motion.view_mut(),
                &mut noise,
                |_, _, _, _| {},
            )
            .unwrap()
            .flips;
    }
    ((motion.dx, motion.dy), flips)
}

fn max_difference(a: &(Vec<f64>, Vec<f64>), b: &(Vec<f64>, Vec<f64>)) -> f64 {
    let d = |u: &[f64], v: &[f64]| {
        u.iter()
            .zip(v)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    };
    d(&a.0, &b.0).max(d(&a.1, &b.1))
}

/// Halving dt halves Euler's error and quarters Heun's, against a Heun reference
/// at a time step 32 times finer (its own error is then below 1e-3 of the
/// coarsest's). Over a stretch without topology changes: at an edge flip the
/// forces are continuous but not smooth, and a step across one is first order
/// for both schemes (with a flip on the way the ratios here fall to 1.3-2.9).
#[test]
fn heun_is_second_order_and_euler_first() {
    let t = 0.16;
    let (reference, flips) = displacements(Integrator::Heun, 0.01 / 32.0, t);
    assert_eq!(flips, 0, "the premise: a smooth stretch");
    let moved = reference.0.iter().map(|d| d.abs()).fold(0.0, f64::max);
    assert!(moved > 0.02, "the cells move: {moved}");
    let errors = |integrator| {
        [0.02, 0.01, 0.005]
            .map(|dt| max_difference(&displacements(integrator, dt, t).0, &reference))
    };
    let (euler, heun) = (errors(Integrator::Euler), errors(Integrator::Heun));
    // The numbers docs/accuracy.md quotes (`-- --nocapture` shows them).
    eprintln!("errors at dt = 0.02, 0.01, 0.005: Euler {euler:?}, Heun {heun:?}");
    for w in euler.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (1.7..2.4).contains(&ratio),
            "Euler {euler:?}: ratio {ratio}"
        );
    }
    for w in heun.windows(2) {
        let ratio = w[0] / w[1];
        assert!((3.2..4.8).contains(&ratio), "Heun {heun:?}: ratio {ratio}");
    }
    assert!(
        heun[0] < euler[2],
        "Heun at 0.02 {heun:?} beats Euler at 0.005 {euler:?}"
    );
}

fn scene(sets: &[&str]) -> Scene {
    let defaults = [
        "tissue.cells=128",
        "run.relax_steps=300",
        "run.steps=1000",
        "run.msd_every=50",
        "run.fit_from_step=200",
        "disorder.kind=cell",
    ];
    confluent_suite::scene_with(&defaults, sets)
}

fn run(sc: &Scene) -> Simulation {
    let mut sim = Simulation::new(sc.clone()).unwrap();
    let end = sim.total_steps() + 1;
    sim.run_until(end, &mut |_| {}).unwrap();
    sim
}

/// The exact filter tests every edge exactly and reaches the same mesh: the run is
/// the certified run bit for bit, with either integrator, while it sends every
/// edge to the exact predicates.
#[test]
fn exact_mesh_filter_gives_the_certified_bits() {
    for integrator in ["euler", "heun"] {
        let i = format!("run.integrator={integrator}");
        let certified = run(&scene(&[&i]));
        let exact = run(&scene(&[&i, "run.mesh_filter=exact"]));
        assert_eq!(certified.samples, exact.samples, "{integrator}");
        assert!(certified.state().x == exact.state().x, "{integrator}");
        assert_eq!(certified.counters.flips, exact.counters.flips);
        assert!(exact.counters.flips > 0, "the run flips edges");
    }
}

/// A Heun run is deterministic, resumes from its checkpoint bit for bit, draws
/// Euler's noise, and differs from the Euler run only by the integration error.
#[test]
fn heun_runs_are_deterministic_and_resume_exactly() {
    let sc = scene(&["run.integrator=heun", "disorder.kind=substrate"]);
    let whole = run(&sc);
    assert!(whole.state() == run(&sc).state());
    for stop in [1, 300, 301, 777] {
        let mut first = Simulation::new(sc.clone()).unwrap();
        first.run_until(stop, &mut |_| {}).unwrap();
        let json = serde_json::to_string(&first.state()).unwrap();
        let mut second = Simulation::from_state(serde_json::from_str(&json).unwrap()).unwrap();
        let end = second.total_steps() + 1;
        second.run_until(end, &mut |_| {}).unwrap();
        assert_eq!(whole.samples, second.samples, "stopped at {stop}");
        assert!(whole.state() == second.state(), "stopped at {stop}");
    }
    let euler = run(&scene(&["disorder.kind=substrate"]));
    let (h, e) = (whole.state(), euler.state());
    assert_eq!(h.theta, e.theta, "the same noise, draw for draw");
    assert!(h.dx != e.dx, "another integration");
}

/// A host's force reaches both of Heun's evaluations: a constant pull on a cell
/// moves it as far under Heun as under Euler (the trapezoid of a constant is the
/// constant).
#[test]
fn host_forces_act_at_both_heun_evaluations() {
    let pulled = |integrator: &str| {
        let sc = scene(&[
            &format!("run.integrator={integrator}"),
            "motility.v0=0",
            "tissue.area_modulus=0",
            "tissue.perimeter_modulus=0",
        ]);
        let mut sim = Simulation::new(sc).unwrap();
        let end = sim.total_steps() + 1;
        sim.run_until(end, &mut |c| c.fx[3] += 0.5).unwrap();
        sim.state()
    };
    let (euler, heun) = (pulled("euler"), pulled("heun"));
    assert_eq!(euler.x, heun.x);
}
