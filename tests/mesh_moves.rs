//! Random sequences of moves, small and large, always end in a valid mesh, and in
//! the same mesh a fresh build gives (with the tie rule the periodic Delaunay
//! triangulation is unique, so repair and build must agree exactly).

use confluent::Tissue;
use confluent_core::step::MeshFilter;
use confluent_core::{MeshError, Moduli, Precision};
use confluent_suite::{Points, Rng, mesh_triangles, rebuilt};

fn fresh(t: &Tissue) -> Tissue {
    rebuilt(t).unwrap()
}

/// Moves cell `i` by `moves[i]` and wraps it.
fn shift(t: &mut Tissue, moves: &[(f64, f64)]) {
    for (i, &(dx, dy)) in moves.iter().enumerate() {
        let (x, y) = t.bx.wrap(t.cells.x[i] + dx, t.cells.y[i] + dy);
        t.cells.x[i] = x;
        t.cells.y[i] = y;
    }
}

/// Moves every cell by a Gaussian step of width `amp`.
fn move_all(t: &mut Tissue, rng: &mut Rng, amp: f64) {
    let moves: Vec<(f64, f64)> = (0..t.len())
        .map(|_| (amp * rng.normal(), amp * rng.normal()))
        .collect();
    shift(t, &moves);
}

#[test]
fn small_moves_repair_by_flips() {
    let mut rng = Rng::new(21);
    let mut flips = 0;
    for case in 0..6 {
        let mut t = Points::hexagonal(16, 16).jitter(0.2, &mut rng).tissue(3.8);
        for step in 0..200 {
            move_all(&mut t, &mut rng, 0.01);
            flips += t.repair().unwrap().flips;
            if step % 40 == 0 {
                t.validate().unwrap();
                assert_eq!(
                    mesh_triangles(&t),
                    mesh_triangles(&fresh(&t)),
                    "case {case} step {step}"
                );
            }
        }
        t.validate().unwrap();
        assert_eq!(mesh_triangles(&t), mesh_triangles(&fresh(&t)));
        assert_eq!(t.rebuilds, 0, "moves of 0.01 never invert a triangle here");
    }
    assert!(flips > 100, "the moves should have needed flips ({flips})");
}

#[test]
fn large_moves_invert_and_recover() {
    let mut rng = Rng::new(22);
    let mut rebuilt = 0;
    for case in 0..20 {
        let mut t = Points::uniform(400, &mut rng).tissue(3.8);
        for step in 0..10 {
            let amp = [0.05, 0.3, 1.0, 3.0][(case + step) % 4];
            move_all(&mut t, &mut rng, amp);
            match t.repair() {
                Ok(_) => {}
                // A large move can open a hole too wide for the box; the refusal is
                // the correct answer and the next move may close it.
                Err(MeshError::EdgeTooLong { .. }) => continue,
                Err(e) => panic!("case {case} step {step}: {e}"),
            }
            t.validate().unwrap();
            assert_eq!(
                mesh_triangles(&t),
                mesh_triangles(&fresh(&t)),
                "case {case} step {step}"
            );
        }
        rebuilt += t.rebuilds;
    }
    assert!(
        rebuilt > 10,
        "large moves should have inverted triangles ({rebuilt})"
    );
}

/// One cell dragged across a whole lattice, through every kind of neighbourhood,
/// in steps small enough for flips alone.
#[test]
fn one_cell_crosses_the_tissue() {
    let mut t = Points::hexagonal(12, 12).tissue(3.8);
    let (lx, ly) = (t.bx.lx(), t.bx.ly());
    for step in 0..2000 {
        let (x, y) =
            t.bx.wrap(t.cells.x[0] + lx * 1.37e-3, t.cells.y[0] + ly * 0.71e-3);
        t.cells.x[0] = x;
        t.cells.y[0] = y;
        t.repair().unwrap();
        if step % 100 == 0 {
            t.validate().unwrap();
        }
    }
    t.validate().unwrap();
    assert_eq!(mesh_triangles(&t), mesh_triangles(&fresh(&t)));
}

/// The filtered update gives the same mesh and the same bits as an exact repair
/// followed by a full measure (`MeshFilter::Exact`), whether or not the move needed
/// flips.
#[test]
fn filtered_update_equals_exact_repair_and_measure() {
    let mut rng = Rng::new(23);
    let mut flips = 0;
    for case in 0..8 {
        let mut a = Points::hexagonal(16, 16).jitter(0.3, &mut rng).tissue(3.8);
        let mut b = fresh(&a);
        for _ in 0..100 {
            let amp = [0.002, 0.02, 0.05][case % 3];
            let moves: Vec<(f64, f64)> = (0..a.len())
                .map(|_| (amp * rng.normal(), amp * rng.normal()))
                .collect();
            shift(&mut a, &moves);
            shift(&mut b, &moves);
            flips += a.update().unwrap().flips;
            b.update_with(MeshFilter::Exact, Precision::F64).unwrap();
            assert_eq!(a.mesh.triangles(), b.mesh.triangles());
            assert_eq!(a.cells.area, b.cells.area);
            assert_eq!(a.cells.perimeter, b.cells.perimeter);
            assert_eq!(a.sigma, b.sigma);
        }
        a.validate().unwrap();
    }
    assert!(flips > 100, "flips {flips}");
}

/// On an exact square lattice every edge is within rounding of co-circular: the
/// filter must send them all to the exact test, which keeps every diagonal.
#[test]
fn filtered_update_on_degenerate_lattice() {
    let mut t = Points::square(16).tissue(3.9);
    let before = t.mesh.triangles().to_vec();
    let r = t.update().unwrap();
    assert_eq!(r.flips, 0);
    assert!(
        r.exact_tests as usize >= t.mesh.triangles().len() / 2,
        "{r:?}"
    );
    assert_eq!(before, t.mesh.triangles());
}

/// Near-degenerate configurations, where float Voronoi lengths sit within a few
/// ulps of zero: the filter must never certify an edge the exact predicates would
/// flip. Lattices shaken by 1e-15..1e-9 and moved by as little again, updated by
/// the filter and checked with the exact predicates.
#[test]
fn filter_is_safe_near_degeneracy() {
    let mut rng = Rng::new(24);
    let mut exact = 0;
    for case in 0..120 {
        let amp = 10f64.powi(-9 - (case % 7) as i32);
        let p = if case % 2 == 0 {
            Points::square(12 + case % 5)
        } else {
            Points::hexagonal(12, 12)
        };
        let mut a = p.jitter(amp, &mut rng).tissue(3.8);
        let mut b = fresh(&a);
        for _ in 0..5 {
            let moves: Vec<(f64, f64)> = (0..a.len())
                .map(|_| (amp * rng.normal(), amp * rng.normal()))
                .collect();
            shift(&mut a, &moves);
            shift(&mut b, &moves);
            exact += a.update().unwrap().exact_tests;
            b.repair().unwrap();
            if let Err(e) = a.validate() {
                panic!(
                    "case {case} amp {amp:e}: {e}; exact repair: {:?}; rebuild: {:?}",
                    b.validate(),
                    fresh(&a).validate()
                );
            }
            assert_eq!(mesh_triangles(&a), mesh_triangles(&b), "case {case}");
        }
    }
    assert!(
        exact > 1000,
        "the filter should have deferred many edges ({exact})"
    );
}

/// A uniform random tissue of `n` cells that the mesh accepts.
fn small_tissue(n: usize, rng: &mut Rng) -> Tissue {
    loop {
        let p = Points::uniform(n, rng);
        if let Ok(t) = Tissue::new(p.bx, p.x, p.y, vec![3.8; n], Moduli::default()) {
            return t;
        }
    }
}

/// Small systems, where edges span up to half the box and a quadrilateral's far apex
/// can be most of a box from its base: after every move the repaired mesh is the
/// fresh build, or both refuse (an edge of half the box or more).
#[test]
fn small_systems_repair_to_the_fresh_build() {
    let mut rng = Rng::new(25);
    let (mut flips, mut refused, mut rebuilds, mut checked) = (0, 0, 0, 0);
    for case in 0..60 {
        let n = [32, 40, 48, 64][case % 4];
        let amp = [0.03, 0.1, 0.3][case % 3];
        let mut t = small_tissue(n, &mut rng);
        for step in 0..60 {
            move_all(&mut t, &mut rng, amp);
            let fresh = Tissue::new(
                t.bx,
                t.cells.x.clone(),
                t.cells.y.clone(),
                t.cells.p0.clone(),
                Moduli::default(),
            );
            let repaired = t.repair();
            match (repaired, fresh) {
                (Ok(r), Ok(f)) => {
                    flips += r.flips;
                    t.validate().unwrap();
                    assert_eq!(
                        mesh_triangles(&t),
                        mesh_triangles(&f),
                        "case {case} step {step}"
                    );
                    checked += 1;
                }
                (Err(MeshError::EdgeTooLong { .. }), Err(MeshError::EdgeTooLong { .. })) => {
                    refused += 1;
                    break;
                }
                (r, f) => panic!("case {case} step {step}: repair {r:?}, build {:?}", f.err()),
            }
        }
        rebuilds += t.rebuilds;
    }
    eprintln!("checked {checked}, flips {flips}, rebuilds {rebuilds}, refused {refused}");
    assert!(
        checked > 2000 && flips > 5000,
        "checked {checked}, flips {flips}"
    );
}

/// The filtered update on small systems: the same mesh and bits as an exact repair
/// followed by a full measure, including the steps whose moves inverted triangles
/// and were mended locally (the same patches, in the same order, on both sides).
/// The f32 kernels' wider error bounds keep the mesh exactly the f64 one's.
#[test]
fn small_systems_update_equals_repair_and_measure() {
    let mut rng = Rng::new(26);
    let (mut flips, mut recovered) = (0, 0);
    let mut worst = 0.0f64;
    for case in 0..40 {
        let n = [32, 48, 64, 64][case % 4];
        let mut a = small_tissue(n, &mut rng);
        let (mut b, mut c, mut d) = (fresh(&a), fresh(&a), fresh(&a));
        for _ in 0..60 {
            let amp = [0.01, 0.05, 0.2][case % 3];
            let moves: Vec<(f64, f64)> = (0..a.len())
                .map(|_| (amp * rng.normal(), amp * rng.normal()))
                .collect();
            for t in [&mut a, &mut b, &mut c, &mut d] {
                shift(t, &moves);
            }
            let (ra, rb) = (a.update(), b.update_with(MeshFilter::Exact, Precision::F64));
            let rc = c.update_with(MeshFilter::Certified, Precision::F32);
            let rd = d.update_with(MeshFilter::Exact, Precision::F32);
            match (ra, rb) {
                (Ok(r), Ok(_)) => {
                    flips += r.flips;
                    recovered += r.recovered;
                    rc.unwrap();
                    rd.unwrap();
                }
                (Err(MeshError::EdgeTooLong { .. }), Err(MeshError::EdgeTooLong { .. })) => {
                    assert!(matches!(rc, Err(MeshError::EdgeTooLong { .. })), "{rc:?}");
                    break;
                }
                (ra, rb) => panic!("case {case}: update {ra:?}, repair {rb:?}"),
            }
            assert_eq!(a.mesh.triangles(), b.mesh.triangles(), "case {case}");
            assert_eq!(a.cells.area, b.cells.area);
            assert_eq!(a.cells.perimeter, b.cells.perimeter);
            assert_eq!(a.sigma, b.sigma);
            assert_eq!(mesh_triangles(&a), mesh_triangles(&c), "case {case}, f32");
            assert_eq!(c.mesh.triangles(), d.mesh.triangles(), "case {case}, f32");
            assert_eq!(c.cells.area, d.cells.area);
            assert_eq!(c.cells.perimeter, d.cells.perimeter);
            assert_eq!(c.sigma, d.sigma);
            for i in 0..a.len() {
                let e = (c.cells.area[i] - a.cells.area[i]).abs() / a.cells.area[i];
                worst = worst.max(e);
            }
        }
    }
    eprintln!("flips {flips}, patches recovered {recovered}, f32 area error {worst:.2e}");
    assert!(
        flips > 2000 && recovered > 20,
        "flips {flips}, recovered {recovered}"
    );
    // Random moves of up to 0.2 spacings make thin triangles, whose σ = ℓ dot / D
    // amplify the f32 roundings (2e-5 seen, against 1e-7 for round cells).
    assert!(worst < 1e-4, "f32 areas off by {worst:.2e} (relative)");
}

/// Asserts that `t` has the mesh of a fresh build for its positions and, to
/// rounding, its geometry (the triangles sit in other slots, so sums run in
/// another order).
fn assert_fresh(t: &Tissue, what: &str) {
    t.validate().unwrap_or_else(|e| panic!("{what}: {e}"));
    let mut f = fresh(t);
    f.update().unwrap();
    assert_eq!(mesh_triangles(t), mesh_triangles(&f), "{what}");
    for i in 0..t.len() {
        let (a, fa) = (t.cells.area[i], f.cells.area[i]);
        let (p, fp) = (t.cells.perimeter[i], f.cells.perimeter[i]);
        assert!(
            (a - fa).abs() <= 1e-12 * fa && (p - fp).abs() <= 1e-12 * fp,
            "{what}: cell {i}: area {a} against {fa}, perimeter {p} against {fp}"
        );
    }
}

/// A few cells jump across their neighbours, alone or with their whole
/// neighbourhood: the update mends the inverted patches locally and ends in the
/// fresh build's mesh and geometry, with either filter. A lone cell jumping (by up
/// to three spacings) is nearly always mended in place; a neighbourhood shifted by
/// as much needs a patch wider than recovery takes, and then a rebuild.
#[test]
fn inverted_patches_recover_to_the_fresh_build() {
    let mut rng = Rng::new(27);
    // (steps that inverted triangles, of them rebuilt), for lone jumps and shifts.
    let (mut lone, mut shifted, mut patches) = ((0, 0), (0, 0), 0);
    for case in 0..40 {
        let filter = [MeshFilter::Certified, MeshFilter::Exact][case % 2];
        let mut t = Points::uniform(400, &mut rng).tissue(3.8);
        for step in 0..10 {
            let mut moves = vec![(0.0, 0.0); t.len()];
            let together = step % 3 == 2;
            for _ in 0..1 + rng.below(6) {
                let i = rng.below(t.len());
                let amp = [0.5, 0.7, 1.0][rng.below(3)];
                let d = (amp * rng.normal(), amp * rng.normal());
                if together {
                    for j in t.mesh.neighbors(i as u32).chain([i as u32]) {
                        moves[j as usize] = (d.0 + 0.3 * rng.normal(), d.1 + 0.3 * rng.normal());
                    }
                } else {
                    moves[i] = d;
                }
            }
            shift(&mut t, &moves);
            let r = t.update_with(filter, Precision::F64).unwrap();
            patches += r.recovered;
            let count = if together { &mut shifted } else { &mut lone };
            count.0 += u32::from(r.rebuilt || r.recovered > 0);
            count.1 += u32::from(r.rebuilt);
            assert_fresh(&t, &format!("case {case} step {step} ({filter:?}): {r:?}"));
        }
    }
    eprintln!("lone jumps {lone:?}, shifts {shifted:?} (inverted, rebuilt); patches {patches}");
    assert!(lone.0 > 150 && shifted.0 > 80, "{lone:?} {shifted:?}");
    assert!(
        20 * lone.1 < lone.0,
        "lone jumps inverted {}, rebuilt {}",
        lone.0,
        lone.1
    );
    assert!(patches > 500, "patches {patches}");
}

/// A random start, every cell moved by up to a spacing at once: inverted triangles
/// everywhere, in patches that touch and merge. Recovery mends them or gives up for
/// a rebuild; either way the mesh is the fresh build's.
#[test]
fn random_starts_recover_or_rebuild_to_the_fresh_build() {
    let mut rng = Rng::new(28);
    let (mut patches, mut rebuilt) = (0, 0);
    for case in 0..12 {
        let n = [64, 256, 1024][case % 3];
        let mut t = Points::uniform(n, &mut rng).tissue(3.8);
        for step in 0..8 {
            let amp = [0.1, 0.3, 0.6][(case + step) % 3];
            move_all(&mut t, &mut rng, amp);
            let r = match t.update() {
                Ok(r) => r,
                // As for the exact repair: a hole too wide for the box is refused.
                Err(MeshError::EdgeTooLong { .. }) => continue,
                Err(e) => panic!("case {case} step {step}: {e}"),
            };
            patches += r.recovered;
            rebuilt += u32::from(r.rebuilt);
            assert_fresh(&t, &format!("case {case} step {step}: {r:?}"));
        }
    }
    eprintln!("patches {patches}, rebuilt {rebuilt}");
    assert!(
        patches > 300 && rebuilt > 10,
        "patches {patches}, rebuilt {rebuilt}"
    );
}
