//! The periodic triangulation against an independent oracle, and its invariants.

use confluent::Tissue;
use confluent_core::mesh::EDGE_LIMIT;
use confluent_core::{MeshError, Moduli, PeriodicBox};
use confluent_suite::{Points, Rng, mesh_triangles, oracle, oracle_triangles};

fn try_tissue(p: &Points) -> Result<Tissue, MeshError> {
    Tissue::new(
        p.bx,
        p.x.clone(),
        p.y.clone(),
        vec![3.8; p.len()],
        Moduli::default(),
    )
}

#[test]
fn uniform_points_match_oracle() {
    let mut rng = Rng::new(1);
    for case in 0..400 {
        let n = [64, 256, 500, 1000][case % 4];
        let p = Points::uniform(n, &mut rng);
        let t = try_tissue(&p).unwrap_or_else(|e| panic!("case {case} (N = {n}): {e}"));
        t.validate().unwrap();
        assert_eq!(mesh_triangles(&t), oracle_triangles(&p), "case {case}");
    }
}

/// Small uniform sets: a set is accepted exactly when its periodic Delaunay
/// triangulation (by the oracle) has every edge spanning less than the limit, and is
/// then triangulated exactly; the others are refused naming one of their long edges.
/// Nearly every set of 32 cells (box side 5.7) qualifies, and every larger one.
#[test]
fn small_uniform_sets_are_accepted_exactly() {
    let mut rng = Rng::new(7);
    for (n, tries, needed) in [
        (32, 500, 450),
        (64, 400, 400),
        (100, 300, 300),
        (256, 100, 100),
    ] {
        let mut accepted = 0;
        for case in 0..tries {
            let p = Points::uniform(n, &mut rng);
            let o = oracle(&p);
            let short = o.all_shorter_than(EDGE_LIMIT);
            match try_tissue(&p) {
                Ok(mut t) => {
                    // The torus predicates agree with the planar build's: no flips after
                    // folding, the far apexes included.
                    assert_eq!(
                        t.build().unwrap().flips_after_fold,
                        0,
                        "N = {n} case {case}"
                    );
                    assert!(
                        short,
                        "N = {n} case {case}: accepted with spans {:?}",
                        o.max_span()
                    );
                    t.validate().unwrap();
                    assert_eq!(mesh_triangles(&t), o.triangles, "N = {n} case {case}");
                    accepted += 1;
                }
                Err(MeshError::EdgeTooLong { a, b }) => {
                    assert!(
                        o.has_long_edge(a, b, EDGE_LIMIT),
                        "N = {n} case {case}: refused for edge {a}-{b}; oracle spans {:?}",
                        o.max_span()
                    );
                }
                Err(e) => panic!("N = {n} case {case}: {e}"),
            }
        }
        eprintln!("N = {n}: accepted {accepted} / {tries}");
        assert!(accepted >= needed, "N = {n}: accepted {accepted} / {tries}");
    }
}

/// The smallest perfect lattices: hexagonal ones of 16 and 20 cells (edges a quarter
/// and a fifth of the box) and the 4 x 4 square lattice (co-circular everywhere), and
/// the same shaken a little, against the oracle.
#[test]
fn smallest_lattices_are_accepted() {
    let mut rng = Rng::new(9);
    for p in [
        Points::hexagonal(4, 4),
        Points::hexagonal(5, 4),
        Points::hexagonal(4, 6),
        Points::square(4),
        Points::square(5),
    ] {
        let mut t = try_tissue(&p).unwrap_or_else(|e| panic!("N = {}: {e}", p.len()));
        t.validate().unwrap();
        let exact = t.repair().unwrap();
        assert_eq!(exact.flips, 0);
        // The exact repair tests every triangle and every edge exactly, and says so
        // (it used to report none).
        let (triangles, cells) = (t.mesh.triangles().len(), p.len());
        assert!(
            exact.exact_tests as usize >= triangles + 3 * cells,
            "{exact:?} for {triangles} triangles"
        );
        assert_eq!(t.update().unwrap().flips, 0);
        t.validate().unwrap();
        for amp in [1e-6, 1e-3, 0.05] {
            let q = Points {
                bx: p.bx,
                x: p.x.clone(),
                y: p.y.clone(),
            }
            .jitter(amp, &mut rng);
            let t = try_tissue(&q).unwrap_or_else(|e| panic!("N = {} amp {amp}: {e}", q.len()));
            t.validate().unwrap();
            assert_eq!(
                mesh_triangles(&t),
                oracle_triangles(&q),
                "N = {} amp {amp}",
                q.len()
            );
        }
    }
}

/// A real configuration whose periodic Delaunay triangulation has edges spanning more
/// than half the box (and less than a whole one): 64 cells in a box of side 8 with an
/// empty band 4.5 wide. It is refused naming one of those edges.
#[test]
fn gap_of_half_the_box_is_refused() {
    let mut rng = Rng::new(10);
    let bx = PeriodicBox::new(8.0, 8.0).unwrap();
    let (mut x, mut y) = (Vec::new(), Vec::new());
    while x.len() < 64 {
        let (u, v) = (8.0 * rng.uniform(), 8.0 * rng.uniform());
        if !(1.0..5.5).contains(&u) {
            x.push(u);
            y.push(v);
        }
    }
    let p = Points { bx, x, y };
    let o = oracle(&p);
    let (sx, sy) = o.max_span();
    assert!(sx > 0.5 && sx < 0.9 && sy < 0.5, "spans {sx} {sy}");
    match try_tissue(&p) {
        Err(e @ MeshError::EdgeTooLong { a, b }) => {
            assert!(o.has_long_edge(a, b, 0.5), "edge {a}-{b}");
            assert!(e.to_string().contains("half the box"), "{e}");
        }
        other => panic!("{:?}", other.err()),
    }
}

/// Lattices shaken by amounts from 1e-12 to 1e-2: nearly co-circular everywhere.
#[test]
fn nearly_degenerate_lattices_match_oracle() {
    let mut rng = Rng::new(2);
    let mut checked = 0;
    for case in 0..600 {
        let amp = 10f64.powi(-2 - (case % 11) as i32);
        let p = if case % 2 == 0 {
            Points::square(8 + case % 9)
        } else {
            Points::hexagonal(8 + case % 7, 8 + 2 * (case % 4))
        }
        .jitter(amp, &mut rng);
        let t = try_tissue(&p).unwrap_or_else(|e| panic!("case {case}: {e}"));
        t.validate().unwrap();
        // Below ~1e-9 the shaken quadrilaterals are co-circular within the rounding
        // of the images' coordinates, where spade's tie-breaking legitimately
        // differs; the invariants above still hold there.
        if amp >= 1e-9 {
            assert_eq!(
                mesh_triangles(&t),
                oracle_triangles(&p),
                "case {case} amp {amp:e}"
            );
            checked += 1;
        }
    }
    assert!(checked > 400);
}

/// Cells bunched into Gaussian clusters over a sparse background.
#[test]
fn clustered_points_match_oracle() {
    let mut rng = Rng::new(3);
    let mut accepted = 0;
    for case in 0..600 {
        let n = 200 + case % 300;
        let l = (n as f64).sqrt();
        let clusters: Vec<(f64, f64)> = (0..3 + case % 8)
            .map(|_| (rng.uniform() * l, rng.uniform() * l))
            .collect();
        let spread = 0.3 + 2.0 * rng.uniform();
        let mut p = Points::uniform(n, &mut rng);
        for i in 0..n {
            if rng.uniform() < 0.7 {
                let (cx, cy) = clusters[rng.below(clusters.len())];
                let (x, y) =
                    p.bx.wrap(cx + spread * rng.normal(), cy + spread * rng.normal());
                let (x, y) = p.bx.wrap(x, y);
                p.x[i] = x;
                p.y[i] = y;
            }
        }
        match try_tissue(&p) {
            Ok(t) => {
                t.validate().unwrap();
                assert_eq!(mesh_triangles(&t), oracle_triangles(&p), "case {case}");
                accepted += 1;
            }
            // Refused only for an edge the oracle finds too long.
            Err(MeshError::EdgeTooLong { a, b }) => {
                assert!(
                    oracle(&p).has_long_edge(a, b, EDGE_LIMIT),
                    "case {case}: refused for edge {a}-{b}"
                );
            }
            Err(e) => panic!("case {case}: {e}"),
        }
    }
    assert!(accepted > 300, "accepted {accepted}");
}

/// Exact lattices: every quadrilateral of the square lattice is co-circular, every
/// hexagonal one has collinear rows. The tie rule must give a valid, stable mesh.
#[test]
fn exact_lattices_are_valid_and_stable() {
    for k in 5..40 {
        let mut t = try_tissue(&Points::square(k)).unwrap();
        t.validate().unwrap();
        assert_eq!(t.repair().unwrap().flips, 0);
    }
    for (nx, ny) in [(6, 6), (8, 10), (9, 12), (32, 32), (20, 6)] {
        let mut t = try_tissue(&Points::hexagonal(nx, ny)).unwrap();
        t.validate().unwrap();
        assert_eq!(t.repair().unwrap().flips, 0);
    }
}

/// Cells exactly on the box's edges and corners, whose images sit exactly on the
/// band's edges: all accepted, valid and stable. Cells closer to each other than the
/// rounding of their images' coordinates (`1e-16` against a box of 16) cannot be
/// told apart and are refused as coincident, never given a wrong mesh.
#[test]
fn cells_on_the_boundary() {
    let mut rng = Rng::new(4);
    let mut refused = (0, 0);
    for case in 0..50 {
        let mut p = Points::uniform(256, &mut rng);
        let l = p.bx.lx();
        let edge = [0.0, 0.25 * l, l - l * f64::EPSILON, 0.5 * l];
        for i in 0..16 {
            p.x[i] = edge[i % 4];
            p.y[i] = edge[i / 4];
        }
        let mut t = try_tissue(&p).unwrap_or_else(|e| panic!("case {case}: {e}"));
        t.validate().unwrap();
        assert_eq!(t.repair().unwrap().flips, 0);
        assert_eq!(t.update().unwrap().flips, 0);
        // Three cells within 4e-15 of the corner, two within 2e-16 of each other.
        let near = [0.0, f64::EPSILON, l - l * f64::EPSILON, 0.5 * l];
        for i in 0..16 {
            p.x[i] = near[i % 4];
            p.y[i] = near[i / 4];
        }
        match try_tissue(&p) {
            Ok(mut t) => {
                t.validate().unwrap();
                assert_eq!(t.repair().unwrap().flips, 0);
                refused.1 += 1;
            }
            Err(MeshError::Duplicate { .. }) => refused.0 += 1,
            Err(e) => panic!("case {case}: {e}"),
        }
    }
    eprintln!(
        "near-coincident cells: refused {}, accepted {}",
        refused.0, refused.1
    );
}

/// Lengths anywhere in the range the exact predicates handle give the same mesh:
/// scaling by a power of two is exact, so the mesh is the unscaled one; other
/// factors round the positions, and the oracle decides. Beyond the range, at either
/// end, the box is refused up front, naming the range.
#[test]
fn scale_range() {
    use confluent_core::mesh::{SPACING_MAX, SPACING_MIN};
    let mut rng = Rng::new(11);
    let p = Points::uniform(100, &mut rng);
    let base = mesh_triangles(&try_tissue(&p).unwrap());
    for k in [-100, -99, -60, -20, 20, 60, 99, 100] {
        let q = p.scaled(2f64.powi(k));
        let mut t = try_tissue(&q).unwrap_or_else(|e| panic!("2^{k}: {e}"));
        t.validate().unwrap();
        assert_eq!(mesh_triangles(&t), base, "2^{k}");
        assert!(t.evaluate().unwrap().is_finite(), "2^{k}");
        assert!(t.cells.fx.iter().all(|f| f.is_finite()), "2^{k}");
    }
    // Exact and nearly co-circular lattices need the predicates' exact stages.
    for q in [
        Points::square(8),
        Points::hexagonal(8, 8).jitter(1e-12, &mut rng),
    ] {
        let base = mesh_triangles(&try_tissue(&q).unwrap());
        for k in [-99, 99] {
            let t = try_tissue(&q.scaled(2f64.powi(k))).unwrap();
            t.validate().unwrap();
            assert_eq!(mesh_triangles(&t), base, "2^{k}");
        }
    }
    for s in [1e-30, 3.7e-17, 7.1e12, 1e30] {
        let q = p.scaled(s);
        let t = try_tissue(&q).unwrap_or_else(|e| panic!("{s:e}: {e}"));
        t.validate().unwrap();
        assert_eq!(mesh_triangles(&t), oracle_triangles(&q), "{s:e}");
    }
    for s in [
        SPACING_MIN * (1.0 - 1e-15),
        SPACING_MAX * (1.0 + 1e-15),
        1e-149,
        1e151,
        1e-300,
        1e300,
    ] {
        match try_tissue(&p.scaled(s)) {
            Err(e @ MeshError::ScaleOutOfRange { spacing }) => {
                assert!((spacing / s - 1.0).abs() < 1e-12, "{s:e}: {spacing:e}");
                let text = e.to_string();
                assert!(text.contains("7.888609052210118e-31"), "{text}");
                assert!(text.contains("1.2676506002282294e30"), "{text}");
            }
            other => panic!("{s:e}: {:?}", other.err()),
        }
    }
    // The same cells squeezed into a thin box: 2^20 times longer and shorter is a
    // gap across the short side; 2^36 is beyond the lengths the predicates handle.
    let squeezed = |k: i32| {
        let (f, g) = (2f64.powi(k), 2f64.powi(-k));
        Points {
            bx: PeriodicBox::new(p.bx.lx() * f, p.bx.ly() * g).unwrap(),
            x: p.x.iter().map(|x| x * f).collect(),
            y: p.y.iter().map(|y| y * g).collect(),
        }
    };
    let e = try_tissue(&squeezed(20)).err();
    assert!(matches!(e, Some(MeshError::EdgeTooLong { .. })), "{e:?}");
    match try_tissue(&squeezed(36)).err() {
        Some(e @ MeshError::ScaleOutOfRange { spacing }) => {
            assert_eq!(spacing, 1.0);
            assert!(e.to_string().contains("2^32"), "{e}");
        }
        e => panic!("{e:?}"),
    }
}

#[test]
fn bad_inputs_get_named_errors() {
    let mut rng = Rng::new(5);
    let p = Points::uniform(100, &mut rng);
    let with = |f: &dyn Fn(&mut Points)| {
        let mut q = Points {
            bx: p.bx,
            x: p.x.clone(),
            y: p.y.clone(),
        };
        f(&mut q);
        try_tissue(&q).err()
    };
    assert_eq!(
        with(&|q| q.x[3] = f64::NAN),
        Some(MeshError::NonFinite { cell: 3 })
    );
    assert_eq!(
        with(&|q| q.y[4] = f64::INFINITY),
        Some(MeshError::NonFinite { cell: 4 })
    );
    assert_eq!(
        with(&|q| q.x[5] = -0.1),
        Some(MeshError::OutsideBox { cell: 5 })
    );
    assert_eq!(
        with(&|q| q.y[6] = q.bx.ly()),
        Some(MeshError::OutsideBox { cell: 6 })
    );
    let dup = with(&|q| {
        q.x[9] = q.x[2];
        q.y[9] = q.y[2];
    });
    assert!(
        matches!(
            dup,
            Some(MeshError::Duplicate { a: 2, b: 9 } | MeshError::Duplicate { a: 9, b: 2 })
        ),
        "{dup:?}"
    );
    let few = Points::uniform(10, &mut rng);
    assert_eq!(
        try_tissue(&few).err(),
        Some(MeshError::TooFewCells { cells: 10 })
    );
    // 50 cells crowded into a corner of a box of side 100.
    let sparse = Points {
        bx: confluent_core::PeriodicBox::new(100.0, 100.0).unwrap(),
        x: (0..50)
            .map(|i| (i % 7) as f64 + 0.1 * (i % 3) as f64)
            .collect(),
        y: (0..50)
            .map(|i| (i / 7) as f64 + 0.13 * (i % 5) as f64)
            .collect(),
    };
    // Refused as spanning half the box, never as "too few cells".
    let e = try_tissue(&sparse).err();
    assert!(matches!(e, Some(MeshError::EdgeTooLong { .. })), "{e:?}");
    assert!(!e.unwrap().to_string().contains("too few"));
    // All cells on one line: no triangulation with short edges exists.
    let line = Points {
        bx: confluent_core::PeriodicBox::new(10.0, 10.0).unwrap(),
        x: (0..100).map(|i| 0.1 * i as f64).collect(),
        y: vec![5.0; 100],
    };
    let e = try_tissue(&line).err();
    assert!(matches!(e, Some(MeshError::EdgeTooLong { .. })), "{e:?}");
    for (lx, ly) in [
        (0.0, 1.0),
        (f64::NAN, 1.0),
        (1.0, -2.0),
        (f64::INFINITY, 1.0),
    ] {
        let e = confluent_core::PeriodicBox::new(lx, ly).unwrap_err();
        assert!(e.lx.to_bits() == lx.to_bits() && e.ly == ly, "{e:?}");
        assert!(e.to_string().contains("finite and positive"), "{e}");
    }
}

/// The neighbour and edge queries agree with each other and with the counts of a
/// torus triangulation: 3N edges, degrees summing to 6N, neighbourship symmetric.
#[test]
fn neighbour_queries_are_consistent() {
    let mut rng = Rng::new(6);
    let p = Points::uniform(500, &mut rng);
    let t = try_tissue(&p).unwrap();
    let edges: Vec<(u32, u32)> = t.mesh.edges().collect();
    assert_eq!(edges.len(), 3 * 500);
    let mut set = std::collections::HashSet::new();
    for &(a, b) in &edges {
        assert!(
            set.insert((a.min(b), a.max(b))),
            "edge {a}-{b} listed twice"
        );
    }
    let mut degree_sum = 0;
    for c in 0..500u32 {
        let nb: Vec<u32> = t.mesh.neighbors(c).collect();
        degree_sum += nb.len();
        for &d in &nb {
            assert!(set.contains(&(c.min(d), c.max(d))));
            assert!(t.mesh.neighbors(d).any(|e| e == c));
        }
    }
    assert_eq!(degree_sum, 6 * 500);
    assert_eq!(
        t.mesh.neighbors(10_000).count(),
        0,
        "out-of-range cell: no neighbours"
    );
}

/// A random start's largest empty circles (about 4 spacings across at N = 65536)
/// stick out of a band of 2.5 spacings, which used to cost a second build. Where
/// the workspace holds a wider band the build starts with it and runs once; a
/// workspace too small for it is told how many points it needs, as before.
#[test]
fn random_starts_build_in_one_attempt() {
    use confluent_core::mesh::{BuildWorkspace, Mesh, PlanarPoint};
    use confluent_core::step::StepSizes;
    let mut rng = Rng::new(5);
    let p = Points::uniform(65536, &mut rng);
    let n = p.len();
    let build = |planar_points: usize| {
        let s = StepSizes::with_build_points(n, planar_points);
        let mut mesh = Mesh::new(
            n,
            vec![[0; 3]; s.triangles],
            vec![[0; 3]; s.triangles],
            vec![0; n],
        )
        .unwrap();
        let mut pts = vec![PlanarPoint::default(); s.build.points];
        let (mut tri, mut adj) = (
            vec![[0; 3]; s.build.triangles],
            vec![[0; 3]; s.build.triangles],
        );
        let (mut stack, mut edges) = (vec![0; s.build.stack], vec![(0, 0); s.build.edges]);
        let mut ws = BuildWorkspace::new(&mut pts, &mut tri, &mut adj, &mut stack, &mut edges);
        let report = mesh.build(&p.bx, &p.x, &p.y, &mut ws)?;
        mesh.validate(&p.bx, &p.x, &p.y).unwrap();
        let mut t: Vec<[u32; 3]> = mesh
            .triangles()
            .iter()
            .map(|&t| confluent_suite::canonical(t))
            .collect();
        t.sort_unstable();
        Ok::<_, MeshError>((report, t))
    };
    let (wide, a) = build(StepSizes::for_cells(n).build.points).unwrap();
    assert_eq!(wide.attempts, 1, "{wide:?}");
    assert!(wide.margin > 2.5 * 1.2, "{wide:?}");
    let needed = match build(n + 16 * n.isqrt() + 64) {
        Err(MeshError::WorkspaceTooSmall { needed_points, .. }) => needed_points,
        other => panic!("{:?}", other.map(|r| r.0)),
    };
    let (grown, b) = build(needed).unwrap();
    assert_eq!(grown.attempts, 1, "{grown:?}");
    assert_eq!(a, b);
}
