//! A step split over threads gives the one-thread step's bits: every position,
//! area and force after random starts (inverted triangles mended and rebuilt),
//! relaxation, flips, both integrators, both mesh filters and both precisions.

use confluent::Tissue;
use confluent::config::Scene;
use confluent::simulation::Simulation;
use confluent::tissue::OwnedMesh;
use confluent_core::geometry::{ShapeRow, shape_rows};
use confluent_core::parallel::{Deferred, Parallel, Serial, Split, SplitSizes};
use confluent_core::{Cells, Moduli, PeriodicBox, Precision, forces, geometry, update};
use confluent_suite::{Points, Reversed, Rng};

fn scene(sets: &[String]) -> Scene {
    Scene::with_overrides("", sets).unwrap()
}

/// Runs `sets` with `threads` and returns every per-cell column, the mesh's
/// counters (rebuilds, recoveries, flips) and the serial fallbacks.
fn run(sets: &[String], threads: usize) -> (Vec<Vec<u64>>, [u64; 3], u64) {
    let mut sim = Simulation::new(scene(sets)).unwrap();
    sim.tissue.set_threads(threads).unwrap();
    assert_eq!(sim.tissue.threads(), threads);
    let end = sim.total_steps() + 1;
    sim.run_until(end, &mut |_: &mut confluent_core::CellsMut<'_>| {})
        .unwrap();
    let c = &sim.tissue.cells;
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let cols = vec![
        bits(&c.x),
        bits(&c.y),
        bits(&c.area),
        bits(&c.perimeter),
        bits(&c.fx),
        bits(&c.fy),
        bits(&sim.motion.theta),
        bits(&sim.motion.dx),
    ];
    let (t, c) = (&sim.tissue, &sim.counters);
    let counters = [t.rebuilds, t.recoveries, c.flips];
    (cols, counters, c.serial_fallbacks)
}

#[test]
fn split_steps_equal_the_serial_step_bit_for_bit() {
    let cases: [&[&str]; 4] = [
        // The default scene from a random start: the capped relaxation mends and
        // rebuilds inverted triangles, then production flips.
        &["tissue.cells=3000", "run.relax_steps=150", "run.steps=150"],
        &[
            "tissue.cells=2048",
            "run.relax_steps=100",
            "run.steps=100",
            "run.integrator=\"heun\"",
            "disorder.kind=\"cell\"",
            "run.precision=\"f32\"",
        ],
        &[
            "tissue.cells=1500",
            "run.relax_steps=60",
            "run.steps=60",
            "run.mesh_filter=\"exact\"",
            "disorder.kind=\"none\"",
            "tissue.shape_index=3.95",
        ],
        // A hot tissue: many flips every step, past the local refresh.
        &[
            "tissue.cells=1024",
            "run.relax_steps=100",
            "run.steps=200",
            "tissue.shape_index=4.6",
            "motility.v0=0.5",
        ],
    ];
    for case in cases {
        let mut sets: Vec<String> = case.iter().map(|s| s.to_string()).collect();
        sets.extend(["run.msd_every=10".into(), "run.fit_from_step=0".into()]);
        let serial = run(&sets, 1);
        assert!(serial.1[2] > 0, "{case:?}: the run should flip edges");
        assert_eq!(serial.2, 0, "{case:?}: one thread never falls back");
        let mut fallbacks = 0;
        for threads in [2, 3, 5] {
            let split = run(&sets, threads);
            assert_eq!(split.1, serial.1, "{case:?}, {threads} threads");
            fallbacks += split.2;
            for (k, (a, b)) in split.0.iter().zip(&serial.0).enumerate() {
                let first = a.iter().zip(b).position(|(a, b)| a != b);
                assert!(
                    first.is_none(),
                    "{case:?}, {threads} threads: column {k} differs at cell {first:?}"
                );
            }
        }
        // The hot tissue's cells leave their Hilbert neighbourhoods: its deferred
        // lists overflow, and the reports count the serial reruns.
        let hot = case.contains(&"motility.v0=0.5");
        assert_eq!(hot, fallbacks > 0, "{case:?}: {fallbacks} serial fallbacks");
    }
}

/// The mesh of a fresh build for these positions (cells in the given order).
fn built(bx: PeriodicBox, x: &[f64], y: &[f64]) -> OwnedMesh {
    let p0 = vec![3.8; x.len()];
    Tissue::new(bx, x.to_vec(), y.to_vec(), p0, Moduli::default())
        .unwrap()
        .mesh
}

/// The split kernels against the serial ones, for cells numbered along the build's
/// order and shuffled, with deferred lists that overflow (the serial fallback) and
/// ones that do not, the parts run in reverse.
#[test]
fn split_kernels_equal_the_serial_ones_in_any_order() {
    let mut rng = Rng::new(11);
    for (n, shuffled) in [(200, false), (777, true), (4096, false), (4096, true)] {
        let pts = Points::uniform(n, &mut rng);
        let (bx, mut x, mut y) = (pts.bx, pts.x, pts.y);
        if shuffled {
            // A numbering with no spatial order.
            let order: Vec<usize> = (0..n).map(|i| (i * 7919) % n).collect();
            x = order.iter().map(|&i| x[i]).collect();
            y = order.iter().map(|&i| y[i]).collect();
        }
        let mesh = built(bx, &x, &y);
        let p0: Vec<f64> = (0..n).map(|_| 3.7 + 0.3 * rng.uniform()).collect();
        let fresh = || Cells {
            x: x.clone(),
            y: y.clone(),
            p0: p0.clone(),
            area: vec![0.0; n],
            perimeter: vec![0.0; n],
            fx: vec![0.0; n],
            fy: vec![0.0; n],
        };
        let moduli = Moduli::default();
        for precision in [Precision::F64, Precision::F32] {
            let mut serial = fresh();
            let (mut sigma, mut slack) = (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
            let none = &mut Split::none();
            geometry::measure_on(
                &Serial,
                none,
                precision,
                &mesh,
                &bx,
                &mut serial.view_mut(),
                &mut sigma,
                &mut slack,
                &mut [],
            )
            .unwrap();
            forces::forces_on(
                &Serial,
                none,
                precision,
                &mesh,
                &bx,
                &moduli,
                &mut serial.view_mut(),
                &mut [],
            )
            .unwrap();
            let split_sizes = SplitSizes::for_cells(n);
            for deferred in [split_sizes.deferred, 16] {
                for parts in [2, 3, 4, 7] {
                    let mut first = vec![0u32; split_sizes.first];
                    let mut list = vec![Deferred::default(); deferred];
                    let mut split = Split::new(&mut first, &mut list);
                    let mut cells = fresh();
                    let (mut sig, mut sl) = (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
                    // The split kernels through the shape cache, the serial without.
                    let mut shapes = vec![ShapeRow::default(); shape_rows(2 * n)];
                    let par = Reversed(parts);
                    geometry::measure_on(
                        &par,
                        &mut split,
                        precision,
                        &mesh,
                        &bx,
                        &mut cells.view_mut(),
                        &mut sig,
                        &mut sl,
                        &mut shapes,
                    )
                    .unwrap();
                    forces::forces_on(
                        &par,
                        &mut split,
                        precision,
                        &mesh,
                        &bx,
                        &moduli,
                        &mut cells.view_mut(),
                        &mut shapes,
                    )
                    .unwrap();
                    if deferred == 16 {
                        assert!(
                            split.fallbacks() > 0,
                            "16 deferred terms cannot hold a seam"
                        );
                    }
                    let what = format!(
                        "{precision:?}, n {n}, shuffled {shuffled}, {parts} parts, {deferred} deferred"
                    );
                    assert_eq!((&sig, &sl), (&sigma, &slack), "{what}");
                    assert_eq!(cells, serial, "{what}");
                }
            }
        }
        // Too short a `first` is refused by name.
        let (mut first, mut list) = (vec![0u32; n], vec![Deferred::default(); 64]);
        let (mut sigma, mut slack) = (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
        let e = geometry::measure_on(
            &Reversed(2),
            &mut Split::new(&mut first, &mut list),
            Precision::F64,
            &mesh,
            &bx,
            &mut fresh().view_mut(),
            &mut sigma,
            &mut slack,
            &mut [],
        )
        .unwrap_err();
        assert!(e.to_string().contains("first triangle"), "{e}");
    }
}

/// A serial update through a sized split (a host that mixes serial and split
/// calls on one workspace) must not mark the split's lowest triangles current
/// after its flips: the split forces after it equal the serial ones.
#[test]
fn a_serial_update_leaves_the_split_scratch_honest() {
    let mut rng = Rng::new(5);
    // A perturbed lattice: nearly co-circular quadrilaterals flip under small
    // moves, and no triangle is thin enough to invert.
    let pts = Points::hexagonal(40, 50);
    let (bx, mut x, mut y) = (pts.bx, pts.x, pts.y);
    let n = x.len();
    for i in 0..n {
        (x[i], y[i]) = bx.wrap(
            x[i] + 0.6 * (rng.uniform() - 0.5),
            y[i] + 0.6 * (rng.uniform() - 0.5),
        );
    }
    let mut mesh = built(bx, &x, &y);
    let sz = SplitSizes::for_cells(n);
    let (mut first, mut list) = (vec![0u32; sz.first], vec![Deferred::default(); sz.deferred]);
    let mut split = Split::new(&mut first, &mut list);
    let par = Reversed(3);
    let moduli = Moduli::default();
    let (mut sigma, mut slack) = (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
    let mut stack = vec![0u32; 3 * n];
    // Through the shape cache, which the flips' refresh keeps current.
    let mut shapes = vec![ShapeRow::default(); shape_rows(2 * n)];
    let mut flips = 0;
    for round in 0..40 {
        let mut cells = cells_at(&x, &y);
        // Alternately split and serial updates, each after a small move.
        let r = if round % 2 == 0 {
            confluent_core::update::update_on(
                &par,
                &mut split,
                Precision::F64,
                &mut mesh,
                &bx,
                &mut cells.view_mut(),
                &mut sigma,
                &mut slack,
                &mut shapes,
                &mut stack,
            )
        } else {
            confluent_core::update::update_on(
                &Serial,
                &mut split,
                Precision::F64,
                &mut mesh,
                &bx,
                &mut cells.view_mut(),
                &mut sigma,
                &mut slack,
                &mut shapes,
                &mut stack,
            )
        };
        flips += r.unwrap().flips;
        let mut serial = cells.clone();
        forces::forces(&mesh, &bx, &moduli, &mut serial.view_mut()).unwrap();
        forces::forces_on(
            &par,
            &mut split,
            Precision::F64,
            &mesh,
            &bx,
            &moduli,
            &mut cells.view_mut(),
            &mut shapes,
        )
        .unwrap();
        assert_eq!(cells, serial, "round {round}");
        for i in 0..n {
            (x[i], y[i]) = bx.wrap(
                x[i] + 0.05 * (rng.uniform() - 0.5),
                y[i] + 0.05 * (rng.uniform() - 0.5),
            );
        }
    }
    assert!(flips > 20, "the moves should flip edges: {flips}");
}

/// A split update lists each part's suspects in its share of the flip stack's
/// back half, or scans that part's records where they do not fit: either way it
/// gives the serial update's mesh and bits. Stacks of `3 N` (every list fits),
/// 60 entries a part (none does) and 200 a part (about as many as a part lists);
/// both precisions; and a deferred list too short for a seam, where the split
/// measure falls back to the serial kernel and its one list.
#[test]
fn split_updates_equal_the_serial_one_whatever_their_lists_hold() {
    let pts = Points::hexagonal(40, 50);
    let (bx, x0, y0) = (pts.bx, pts.x, pts.y);
    let n = x0.len();
    let cases = [2, 3, 7].into_iter().flat_map(|parts| {
        [3 * n, 2 * parts * 60, 2 * parts * 200]
            .into_iter()
            .flat_map(move |stack| {
                let full = SplitSizes::for_cells(n).deferred;
                [
                    (Precision::F64, full),
                    (Precision::F32, full),
                    (Precision::F64, 16),
                ]
                .map(|(precision, deferred)| (parts, stack, precision, deferred))
            })
    });
    for (parts, stack_len, precision, deferred) in cases {
        let mut rng = Rng::new(9);
        let (mut x, mut y) = (x0.clone(), y0.clone());
        for i in 0..n {
            (x[i], y[i]) = bx.wrap(
                x[i] + 0.6 * (rng.uniform() - 0.5),
                y[i] + 0.6 * (rng.uniform() - 0.5),
            );
        }
        let (mut serial_mesh, mut split_mesh) = (built(bx, &x, &y), built(bx, &x, &y));
        let sz = SplitSizes::for_cells(n);
        let mut first = vec![0u32; sz.first];
        let mut list = vec![Deferred::default(); deferred];
        let mut split = Split::new(&mut first, &mut list);
        let records = || (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
        let ((mut sigma, mut slack), (mut sig, mut sl)) = (records(), records());
        let (mut stack, mut short) = (vec![0u32; 3 * n], vec![0u32; stack_len]);
        // The split update through the shape cache, the serial without.
        let mut shapes = vec![ShapeRow::default(); shape_rows(2 * n)];
        let mut flips = 0;
        for round in 0..12 {
            let (mut serial, mut cells) = (cells_at(&x, &y), cells_at(&x, &y));
            let r = update::update_on(
                &Serial,
                &mut Split::none(),
                precision,
                &mut serial_mesh,
                &bx,
                &mut serial.view_mut(),
                &mut sigma,
                &mut slack,
                &mut [],
                &mut stack,
            )
            .unwrap();
            let s = update::update_on(
                &Reversed(parts),
                &mut split,
                precision,
                &mut split_mesh,
                &bx,
                &mut cells.view_mut(),
                &mut sig,
                &mut sl,
                &mut shapes,
                &mut short,
            )
            .unwrap();
            let what = format!(
                "{parts} parts, a stack of {stack_len}, {precision:?}, {deferred} deferred, round {round}"
            );
            assert_eq!((r.flips, r.passes), (s.flips, s.passes), "{what}");
            assert_eq!(split_mesh.triangles(), serial_mesh.triangles(), "{what}");
            let bits = |v: &[[f64; 3]]| v.iter().flatten().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&sig), bits(&sigma), "{what}");
            let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&sl), bits(&slack), "{what}");
            assert_eq!(cells, serial, "{what}");
            // The forces from the cache the split update kept, as from none.
            let moduli = Moduli::default();
            let (c, s) = (&mut serial.view_mut(), &mut Split::none());
            forces::forces_on(
                &Serial,
                s,
                precision,
                &serial_mesh,
                &bx,
                &moduli,
                c,
                &mut [],
            )
            .unwrap();
            let c = &mut cells.view_mut();
            let p = &Reversed(parts);
            forces::forces_on(
                p,
                &mut split,
                precision,
                &split_mesh,
                &bx,
                &moduli,
                c,
                &mut shapes,
            )
            .unwrap();
            assert_eq!(cells, serial, "{what}: forces");
            flips += r.flips;
            for i in 0..n {
                (x[i], y[i]) = bx.wrap(
                    x[i] + 0.05 * (rng.uniform() - 0.5),
                    y[i] + 0.05 * (rng.uniform() - 0.5),
                );
            }
        }
        assert!(flips > 5, "the moves should flip edges: {flips}");
        // Every round split (the lists, not a serial scan, were compared),
        // unless the deferred list cannot hold a seam.
        let fell_back = split.fallbacks() > 0;
        assert_eq!(
            fell_back,
            deferred == 16,
            "{parts} parts, {stack_len}: {}",
            split.fallbacks()
        );
    }
}

/// The serial update scans the suspects inside the measure, a chunk of
/// `geometry::SCAN_CHUNK` triangles at a time, and a suspect whose twin lies in
/// a later chunk waits for the end; the split update scans each part's list
/// after the measure. Over several chunks both give the same flips, mesh and
/// bits, and on moves that invert triangles the same first inverted triangle,
/// with room for the lists and without (the serial scan of every record).
#[test]
fn the_serial_scan_in_chunks_equals_the_listed_scan() {
    let pts = Points::hexagonal(120, 150);
    let (bx, mut x0, mut y0) = (pts.bx, pts.x, pts.y);
    let n = x0.len();
    // Numbered at random: a triangle's twins are stored anywhere, as often as
    // not in a later chunk.
    let mut rng = Rng::new(4);
    for i in (1..n).rev() {
        let j = rng.below(i + 1);
        x0.swap(i, j);
        y0.swap(i, j);
    }
    assert!(2 * n > 2 * geometry::SCAN_CHUNK, "fewer than three chunks");
    let (mut inverted, mut flips) = (0, 0);
    for (precision, stack_len) in [
        (Precision::F64, 3 * n),
        (Precision::F32, 3 * n),
        (Precision::F64, 2 * 300),
    ] {
        let mut rng = Rng::new(5);
        let (mut x, mut y) = (x0.clone(), y0.clone());
        let jitter = |x: &mut [f64], y: &mut [f64], rng: &mut Rng, amp: f64| {
            for i in 0..n {
                (x[i], y[i]) = bx.wrap(
                    x[i] + amp * (rng.uniform() - 0.5),
                    y[i] + amp * (rng.uniform() - 0.5),
                );
            }
        };
        jitter(&mut x, &mut y, &mut rng, 0.6);
        let (mut serial_mesh, mut split_mesh) = (built(bx, &x, &y), built(bx, &x, &y));
        let sz = SplitSizes::for_cells(n);
        let mut first = vec![0u32; sz.first];
        let mut list = vec![Deferred::default(); sz.deferred];
        let mut split = Split::new(&mut first, &mut list);
        let records = || (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
        let ((mut sigma, mut slack), (mut sig, mut sl)) = (records(), records());
        let (mut stack, mut other) = (vec![0u32; stack_len], vec![0u32; stack_len]);
        for round in 0..8 {
            // Every third round moves far enough to invert some triangles.
            let amp = if round % 3 == 2 { 1.2 } else { 0.05 };
            jitter(&mut x, &mut y, &mut rng, amp);
            // Records that would certify every edge: a scan that read one
            // before the measure rewrote it would miss flips.
            for (records, slacks) in [(&mut sigma, &mut slack), (&mut sig, &mut sl)] {
                records.fill([1e300; 3]);
                slacks.fill(0.0);
            }
            let (mut serial, mut cells) = (cells_at(&x, &y), cells_at(&x, &y));
            let r = update::update_on(
                &Serial,
                &mut Split::none(),
                precision,
                &mut serial_mesh,
                &bx,
                &mut serial.view_mut(),
                &mut sigma,
                &mut slack,
                &mut [],
                &mut stack,
            );
            let s = update::update_on(
                &Reversed(2),
                &mut split,
                precision,
                &mut split_mesh,
                &bx,
                &mut cells.view_mut(),
                &mut sig,
                &mut sl,
                &mut [],
                &mut other,
            );
            let what = format!("{precision:?}, a stack of {stack_len}, round {round}");
            match (r, s) {
                (Ok(r), Ok(s)) => {
                    let report =
                        |r: confluent_core::mesh::RepairReport| (r.flips, r.passes, r.exact_tests);
                    assert_eq!(report(r), report(s), "{what}");
                    flips += r.flips;
                }
                (Err(r), Err(s)) => {
                    assert_eq!(format!("{r:?}"), format!("{s:?}"), "{what}");
                    inverted += 1;
                    // Both meshes afresh for the moved cells, as a step rebuilds.
                    (serial_mesh, split_mesh) = (built(bx, &x, &y), built(bx, &x, &y));
                    continue;
                }
                (r, s) => panic!("{what}: {r:?} against {s:?}"),
            }
            assert_eq!(split_mesh.triangles(), serial_mesh.triangles(), "{what}");
            let bits = |v: &[[f64; 3]]| v.iter().flatten().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&sig), bits(&sigma), "{what}");
            assert_eq!(cells, serial, "{what}");
        }
    }
    assert!(flips > 100, "the moves should flip edges: {flips}");
    assert!(
        inverted >= 3,
        "the far moves should invert triangles: {inverted}"
    );
}

/// A split update refuses bad positions with the serial update's error: the
/// lowest bad cell, whichever part finds it and in whatever order the parts run.
#[test]
fn a_split_update_names_the_lowest_bad_position() {
    let mut rng = Rng::new(5);
    let n = 2000;
    let pts = Points::uniform(n, &mut rng);
    let (bx, x, y) = (pts.bx, pts.x, pts.y);
    for bad in [
        vec![(1500, f64::NAN), (1700, -1.0)],
        vec![(300, bx.lx()), (1999, f64::INFINITY)],
        vec![(1999, -0.5)],
    ] {
        let mut xs = x.clone();
        for &(i, v) in &bad {
            xs[i] = v;
        }
        let serial = update_error(&Serial, bx, &x, &y, &xs);
        assert!(serial.contains(&format!("cell: {}", bad[0].0)), "{serial}");
        for parts in [2, 3, 7] {
            let split = update_error(&Reversed(parts), bx, &x, &y, &xs);
            assert_eq!(split, serial, "{bad:?}, {parts} parts");
        }
    }
}

/// The error of an update under `par` of the mesh built for `(x, y)`, after the
/// cells' x moved to `moved`.
fn update_error(
    par: &impl Parallel,
    bx: PeriodicBox,
    x: &[f64],
    y: &[f64],
    moved: &[f64],
) -> String {
    let n = x.len();
    let mut mesh = built(bx, x, y);
    let mut cells = cells_at(moved, y);
    let sizes = SplitSizes::for_cells(n);
    let mut first = vec![0u32; sizes.first];
    let mut list = vec![Deferred::default(); sizes.deferred];
    let (mut sigma, mut slack) = (vec![[0.0; 3]; 2 * n], vec![0.0; 2 * n]);
    let mut stack = vec![0u32; 3 * n];
    let e = update::update_on(
        par,
        &mut Split::new(&mut first, &mut list),
        Precision::F64,
        &mut mesh,
        &bx,
        &mut cells.view_mut(),
        &mut sigma,
        &mut slack,
        &mut [],
        &mut stack,
    );
    format!("{:?}", e.unwrap_err())
}

/// Cells at `(x, y)` with p0 = 3.8 and nothing measured yet.
fn cells_at(x: &[f64], y: &[f64]) -> Cells<Vec<f64>> {
    let n = x.len();
    Cells {
        x: x.to_vec(),
        y: y.to_vec(),
        p0: vec![3.8; n],
        area: vec![0.0; n],
        perimeter: vec![0.0; n],
        fx: vec![0.0; n],
        fy: vec![0.0; n],
    }
}

/// The split move, polarities included, and the split Heun prediction and
/// correction, against the serial ones over five noise blocks (the last one
/// short), the parts run in reverse; each cell's noise against its draw of its
/// block's stream; and the noise of any range, even one starting inside a block,
/// against the same cells' noise drawn whole.
#[test]
fn split_moves_draw_the_serial_noise() {
    use confluent_core::dynamics::{
        Active, Activity, Motion, Predictor, heun_correct, heun_correct_on, heun_predict,
        heun_predict_on, integrate, integrate_on,
    };
    use confluent_core::rng::{NOISE_BLOCK, Purpose, Stream, block_stream};
    let n = 4 * NOISE_BLOCK + 1234;
    let bx = PeriodicBox::new(200.0, 201.0).unwrap();
    let mut rng = Rng::new(17);
    let col = |rng: &mut Rng, s: f64| (0..n).map(|_| s * rng.uniform()).collect::<Vec<f64>>();
    let mut cells = cells_at(&col(&mut rng, 200.0), &col(&mut rng, 200.0));
    cells.fx = col(&mut rng, 1.0);
    cells.fy = col(&mut rng, 1.0);
    let motion = Motion {
        theta: col(&mut rng, 6.0),
        dx: vec![0.0; n],
        dy: vec![0.0; n],
    };
    let act = Active {
        v0: 0.4,
        rotational_diffusion: 0.9,
    };
    let (dt, mu, inf) = (0.01, 1.0, f64::INFINITY);
    let noise = Stream::new(5, 1, Purpose::Noise);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    // Euler.
    let (mut serial_cells, mut serial) = (cells.clone(), motion.clone());
    let (mut c, mut m) = (serial_cells.view_mut(), serial.view_mut());
    integrate(&bx, &mut c, &mut m, &act, dt, mu, &mut noise.clone()).unwrap();
    let key = noise.clone().bits();
    let amp = (2.0 * 0.9 * dt).sqrt();
    for b in 0..n.div_ceil(NOISE_BLOCK) {
        let mut draws = block_stream(key, b as u64);
        for i in b * NOISE_BLOCK..((b + 1) * NOISE_BLOCK).min(n) {
            let want = motion.theta[i] + amp * draws.normal();
            assert_eq!(serial.theta[i].to_bits(), want.to_bits(), "cell {i}");
        }
    }
    for parts in [2, 3, 5, 7] {
        let (mut split_cells, mut split) = (cells.clone(), motion.clone());
        let (mut c, mut m) = (split_cells.view_mut(), split.view_mut());
        let par = Reversed(parts);
        integrate_on(
            &par,
            &bx,
            &mut c,
            &mut m,
            &act,
            dt,
            mu,
            inf,
            &mut noise.clone(),
        )
        .unwrap();
        assert_eq!(bits(&split.theta), bits(&serial.theta), "{parts} parts");
        assert_eq!(bits(&split.dx), bits(&serial.dx), "{parts} parts");
        assert_eq!(bits(&split_cells.x), bits(&serial_cells.x), "{parts} parts");
    }
    // Heun: the prediction, new forces, the correction.
    let heun = |par: Option<&Reversed>| {
        let (mut cells, mut motion) = (cells.clone(), motion.clone());
        let mut buffer = vec![0.0; 5 * n];
        let mut saved = Predictor::split(&mut buffer, n).unwrap();
        let theta = motion.theta.clone();
        let mut c = cells.view_mut();
        let mut r = noise.clone();
        match par {
            Some(p) => heun_predict_on(p, &bx, &mut c, &theta, &mut saved, &act, dt, mu, &mut r),
            None => heun_predict(&bx, &mut c, &theta, &mut saved, &act, dt, mu, &mut r),
        }
        .unwrap();
        let mut out = vec![bits(c.x), bits(c.y), bits(saved.x), bits(saved.y)];
        out.extend([bits(saved.vx), bits(saved.vy), bits(saved.theta)]);
        for f in c.fx.iter_mut().chain(c.fy.iter_mut()) {
            *f *= -0.5;
        }
        let mut m = motion.view_mut();
        match par {
            Some(p) => heun_correct_on(p, &bx, &mut c, &mut m, &saved, &act, dt, mu),
            None => heun_correct(&bx, &mut c, &mut m, &saved, &act, dt, mu),
        }
        .unwrap();
        out.extend([bits(&cells.x), bits(&cells.y), bits(&motion.theta)]);
        out.extend([bits(&motion.dx), bits(&motion.dy)]);
        out
    };
    let serial_heun = heun(None);
    assert_eq!(
        serial_heun[9],
        bits(&serial.theta),
        "Euler's and Heun's noise"
    );
    for parts in [2, 3, 5, 7] {
        assert!(
            heun(Some(&Reversed(parts))) == serial_heun,
            "Heun, {parts} parts"
        );
    }
    // No noise, no draw.
    use confluent_core::dynamics::{Ballistic, Passive};
    let mut untouched = noise.clone();
    let (mut c, mut m) = (cells.clone(), motion.clone());
    let (c, m) = (&mut c.view_mut(), &mut m.view_mut());
    integrate(&bx, c, m, &Passive, dt, mu, &mut untouched).unwrap();
    integrate(&bx, c, m, &Ballistic { v0: 0.3 }, dt, mu, &mut untouched).unwrap();
    assert_eq!(untouched, noise, "a step without noise draws nothing");
    // Ranges of the noise drawn on their own.
    let mut whole = motion.theta.clone();
    act.rotate(&mut whole, 0, dt, key);
    for cuts in [
        [1, 4095],
        [4096, 4097],
        [100, 9000],
        [5000, n],
        [12000, 15000],
    ] {
        let mut theta = motion.theta.clone();
        let (head, tail) = theta.split_at_mut(cuts[1]);
        let (head, middle) = head.split_at_mut(cuts[0]);
        act.rotate(middle, cuts[0], dt, key);
        act.rotate(tail, cuts[1], dt, key);
        act.rotate(head, 0, dt, key);
        assert_eq!(bits(&theta), bits(&whole), "cut at {cuts:?}");
    }
}
