//! Renumbering the cells along the Hilbert curve (`run.resort_every`): the same
//! dynamics in another summation order, outputs in the scene's numbering, and
//! checkpoints that resume bit for bit across renumberings.

use confluent::simulation::Simulation;
use confluent_suite::{canonical, scene_with};

fn small(sets: &[&str]) -> confluent::config::Scene {
    let defaults = [
        "tissue.cells=256",
        "disorder.kind=cell",
        "run.relax_steps=100",
        "run.steps=600",
        "run.msd_every=50",
        "run.fit_from_step=100",
    ];
    scene_with(&defaults, sets)
}

fn run(sim: &mut Simulation) {
    let end = sim.total_steps() + 1;
    sim.run_until(end, &mut |_| {}).unwrap();
}

/// A column of the simulation in the scene's numbering.
fn scene_col(sim: &Simulation, col: &[f64]) -> Vec<f64> {
    sim.in_scene_order(col).into_owned()
}

/// The mesh's triangles in the scene's numbering, canonical and sorted.
fn scene_triangles(sim: &Simulation) -> Vec<[u32; 3]> {
    let id = |i: u32| {
        if sim.ids.is_empty() {
            i
        } else {
            sim.ids[i as usize]
        }
    };
    let mut v: Vec<_> = sim
        .tissue
        .mesh
        .triangles()
        .iter()
        .map(|t| canonical(t.map(id)))
        .collect();
    v.sort_unstable();
    v
}

/// Without noise (no rotational diffusion) a renumbered run follows the
/// trajectory of the run that keeps its numbers, up to the rounding of sums taken
/// in another order; the quenched shape indices and polarities move with their
/// cells exactly, and the mesh is the same Delaunay mesh.
#[test]
fn renumbering_keeps_the_dynamics() {
    let sets = ["motility.rotational_diffusion=0", "motility.v0=0.2"];
    let mut kept = Simulation::new(small(&sets)).unwrap();
    let mut renumbered =
        Simulation::new(small(&[&sets[..], &["run.resort_every=37"]].concat())).unwrap();
    run(&mut kept);
    run(&mut renumbered);
    // Before every step from 37 to 700 that is a multiple of 37.
    assert_eq!(renumbered.counters.renumberings, 18);
    assert_eq!(kept.counters.renumberings, 0);
    assert!(kept.ids.is_empty());
    let n = kept.tissue.len();
    assert_ne!(
        renumbered.ids,
        (0..n as u32).collect::<Vec<_>>(),
        "diffusion changed the Hilbert order"
    );
    let (k, r) = (&kept.tissue.cells, &renumbered.tissue.cells);
    assert_eq!(k.p0, scene_col(&renumbered, &r.p0));
    assert_eq!(
        kept.motion.theta,
        scene_col(&renumbered, &renumbered.motion.theta)
    );
    let bx = kept.tissue.bx;
    let (rx, ry) = (scene_col(&renumbered, &r.x), scene_col(&renumbered, &r.y));
    for i in 0..n {
        let (dx, dy) = bx.min_image(rx[i] - k.x[i], ry[i] - k.y[i]);
        assert!(dx.hypot(dy) < 1e-9, "cell {i} is {} away", dx.hypot(dy));
    }
    for (a, b) in [(&k.area, &r.area), (&k.perimeter, &r.perimeter)] {
        let b = scene_col(&renumbered, b);
        for i in 0..n {
            assert!(
                (a[i] - b[i]).abs() < 1e-9,
                "cell {i}: {} against {}",
                a[i],
                b[i]
            );
        }
    }
    let (dk, dr) = (
        &kept.motion.dx,
        scene_col(&renumbered, &renumbered.motion.dx),
    );
    for i in 0..n {
        assert!((dk[i] - dr[i]).abs() < 1e-9);
    }
    for (a, b) in kept.samples.iter().zip(&renumbered.samples) {
        assert!(
            (a.msd - b.msd).abs() <= 1e-12 * a.msd.max(1e-3),
            "{a:?} {b:?}"
        );
        assert!((a.q - b.q).abs() < 1e-12 && (a.energy - b.energy).abs() < 1e-12);
    }
    assert_eq!(scene_triangles(&kept), scene_triangles(&renumbered));
    renumbered.tissue.validate().unwrap();
}

/// A renumbering restores a fresh tissue's locality: after it, cells are in
/// Hilbert order of their positions and triangles in the order of their lowest
/// cell, as a fresh build stores them.
#[test]
fn a_renumbered_tissue_is_numbered_as_a_fresh_one() {
    let mut sim = Simulation::new(small(&["tissue.shape_index=3.95", "motility.v0=0.5"])).unwrap();
    sim.run_until(400, &mut |_| {}).unwrap();
    let c = &sim.tissue.cells;
    let order = confluent::tissue::hilbert_order(&sim.tissue.bx, &c.x, &c.y);
    assert_ne!(order, (0..order.len() as u32).collect::<Vec<_>>());
    sim.renumber().unwrap();
    let c = &sim.tissue.cells;
    let order = confluent::tissue::hilbert_order(&sim.tissue.bx, &c.x, &c.y);
    assert_eq!(order, (0..order.len() as u32).collect::<Vec<_>>());
    let lowest: Vec<u32> = sim
        .tissue
        .mesh
        .triangles()
        .iter()
        .map(|t| *t.iter().min().unwrap())
        .collect();
    assert!(lowest.is_sorted());
    let fresh = confluent_suite::rebuilt(&sim.tissue).unwrap();
    assert_eq!(fresh.mesh.triangles(), sim.tissue.mesh.triangles());
}

/// Stopped anywhere (before, at and after a renumbering), saved through JSON and
/// resumed, a renumbered noisy run gives the uninterrupted run's bits; a checkpoint
/// whose numbering is not a permutation is refused.
#[test]
fn renumbered_runs_resume_bit_for_bit() {
    let sc = small(&[
        "run.resort_every=50",
        "observe.rigidity=true",
        "observe.every=100",
    ]);
    let mut whole = Simulation::new(sc.clone()).unwrap();
    run(&mut whole);
    assert_eq!(whole.counters.renumberings, 13);
    for stop in [49, 50, 51, 100, 333, 700] {
        let mut first = Simulation::new(sc.clone()).unwrap();
        first.run_until(stop, &mut |_| {}).unwrap();
        let json = serde_json::to_string(&first.state()).unwrap();
        let mut second = Simulation::from_state(serde_json::from_str(&json).unwrap()).unwrap();
        run(&mut second);
        assert!(whole.state() == second.state(), "stopped at {stop}");
        assert_eq!(whole.tissue.cells.area, second.tissue.cells.area);
        assert_eq!(
            whole.observers.as_ref().unwrap().labels,
            second.observers.as_ref().unwrap().labels
        );
    }
    // The outputs' labels follow their rule in the scene's numbering: 0 the
    // largest cluster (the first such by lowest cell), 1, 2, ... by lowest cell.
    for labels in &whole.observers.as_ref().unwrap().labels {
        let labels = confluent::simulation::scene_labels(&whole.ids, labels);
        let count = *labels.iter().max().unwrap() as usize + 1;
        assert!(count > 3, "{count} clusters");
        let mut first = vec![usize::MAX; count];
        let mut size = vec![0; count];
        for (i, &l) in labels.iter().enumerate().filter(|p| *p.1 >= 0) {
            first[l as usize] = first[l as usize].min(i);
            size[l as usize] += 1;
        }
        let largest = *size.iter().max().unwrap();
        assert_eq!(size[0], largest);
        let tie = (0..count).find(|&l| size[l] == largest).unwrap();
        assert!(first[0] <= first[tie]);
        assert!(first[1..].is_sorted(), "{first:?}");
    }
    let mut state = whole.state();
    let ids = state.ids.clone();
    for (what, bad) in [
        ("short", ids[1..].to_vec()),
        ("repeated", [&ids[..1], &ids[..ids.len() - 1]].concat()),
        (
            "out of range",
            [&ids[..ids.len() - 1], &[ids.len() as u32]].concat(),
        ),
    ] {
        state.ids = bad;
        let e = format!(
            "{:#}",
            Simulation::from_state(state.clone()).err().expect(what)
        );
        assert!(e.contains("`ids`"), "{what}: {e}");
    }
}

/// Trajectory frames and a host's columns are in the scene's numbering: between
/// frames five steps apart every cell moves a small fraction of a spacing, as it
/// would not if renumberings (every three steps) reached the frames, and a host's
/// shape indices and forces reach the cells it numbered.
#[test]
fn frames_and_hosts_see_the_scene_numbering() {
    let mut sim = Simulation::new(small(&[
        "run.resort_every=3",
        "output.trajectory_every=5",
        "tissue.shape_index=3.95",
        "motility.v0=0.5",
    ]))
    .unwrap();
    sim.run_until(300, &mut |_| {}).unwrap();
    let bx = sim.tissue.bx;
    let frames = std::mem::take(&mut sim.frames);
    assert!(frames.len() > 30);
    for w in frames.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        for i in 0..a.x.len() {
            let (dx, dy) = bx.min_image(b.x[i] - a.x[i], b.y[i] - a.y[i]);
            // Half the mean spacing (1 here): a renumbering that reached the
            // frames would show another cell, at least about 0.7 away. (Fluid
            // cells near T1s move up to 0.27 in five steps: 12 seeds.)
            assert!(
                dx.hypot(dy) < 0.5,
                "cell {i} jumped {} between frames",
                dx.hypot(dy)
            );
            // The unwrapped displacement grew by the same move.
            assert!((b.dx[i] - a.dx[i] - dx).abs() < 1e-9);
        }
    }
    let n = sim.tissue.len();
    let p0: Vec<f64> = (0..n).map(|i| 3.7 + 1e-3 * i as f64).collect();
    sim.set_p0(&p0).unwrap();
    assert_eq!(scene_col(&sim, &sim.tissue.cells.p0), p0);
    // A push on the scene's cell 7 alone moves that cell, whether the step it is
    // given to follows a renumbering (step 300: renumbered before it) or not.
    assert_eq!(sim.step, 300);
    sim.frames.clear();
    for _ in 0..3 {
        let at = sim.step;
        let mut probe = Simulation::from_state(sim.state()).unwrap();
        let mut fx = vec![0.0; n];
        fx[7] = 100.0;
        sim.step_by(1, Some((&fx, &vec![0.0; n]))).unwrap();
        probe.step_by(1, None).unwrap();
        let (pushed, free) = (
            scene_col(&sim, &sim.tissue.cells.x),
            scene_col(&probe, &probe.tissue.cells.x),
        );
        let moved: Vec<usize> = (0..n)
            .filter(|&i| bx.min_image(pushed[i] - free[i], 0.0).0.abs() > 0.5)
            .collect();
        assert_eq!(moved, [7], "pushed at step {at}");
        probe.frames.clear();
        sim = probe;
    }
}

/// An active gas keeps its numbers (its step reads no neighbours): the key changes
/// nothing of its run.
#[test]
fn an_active_gas_is_never_renumbered() {
    let gas = ["tissue.area_modulus=0", "tissue.perimeter_modulus=0"];
    let mut kept = Simulation::new(small(&gas)).unwrap();
    let mut asked = Simulation::new(small(&[&gas[..], &["run.resort_every=10"]].concat())).unwrap();
    run(&mut kept);
    run(&mut asked);
    assert_eq!(asked.counters.renumberings, 0);
    assert!(asked.ids.is_empty());
    let (a, b) = (kept.state(), asked.state());
    assert_eq!((a.x, a.y, a.theta), (b.x, b.y, b.theta));
    let msd = |s: &Simulation| s.samples.iter().map(|p| p.msd).collect::<Vec<_>>();
    assert_eq!(msd(&kept), msd(&asked));
}
