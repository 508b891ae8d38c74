//! The mesh's rare paths, reached through the public API only: the flip budget of a
//! repair, and the fallbacks of the filtered update (a full candidate list, an
//! overflowing flip stack, a fan too large to refresh locally, many flips), each of
//! which must give what the exact path gives, down to the forces read through
//! the shape cache each fallback keeps.

use confluent::Tissue;
use confluent_core::geometry::{ShapeRow, holds_shapes, shape_rows};
use confluent_core::mesh::RepairReport;
use confluent_core::parallel::{Serial, Split};
use confluent_core::{MeshError, PeriodicBox, Precision, forces, update};
use confluent_suite::{Points, Rng, mesh_triangles, rebuilt};

/// Moves cell `i` by `moves[i]` and wraps it.
fn shift(t: &mut Tissue, moves: &[(f64, f64)]) {
    for (i, &(dx, dy)) in moves.iter().enumerate() {
        let (x, y) = t.bx.wrap(t.cells.x[i] + dx, t.cells.y[i] + dy);
        t.cells.x[i] = x;
        t.cells.y[i] = y;
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Each triangle's three σ and its slack, as bits.
fn record_bits(t: &Tissue) -> Vec<[u64; 4]> {
    let records = t.sigma.iter().zip(&t.slack);
    records
        .map(|(r, &s)| [r[0], r[1], r[2], s].map(f64::to_bits))
        .collect()
}

/// Equal slices, or a failure naming the first difference (not thousands of values).
fn assert_same<T: PartialEq + std::fmt::Debug>(a: &[T], b: &[T], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let differ = a.iter().zip(b).filter(|(x, y)| x != y).count();
    if let Some(i) = a.iter().zip(b).position(|(x, y)| x != y) {
        panic!(
            "{what}: {differ} of {} differ, first at {i}: {:?} != {:?}",
            a.len(),
            a[i],
            b[i]
        );
    }
}

/// Same mesh arrays and the same bits of every measured quantity.
fn assert_identical(a: &Tissue, b: &Tissue, what: &str) {
    let (ma, mb) = (&a.mesh, &b.mesh);
    assert_same(
        ma.triangles(),
        mb.triangles(),
        &format!("{what}: triangles"),
    );
    assert_same(
        ma.adjacency(),
        mb.adjacency(),
        &format!("{what}: adjacency"),
    );
    assert_same(
        ma.cell_triangles(),
        mb.cell_triangles(),
        &format!("{what}: cell_triangles"),
    );
    let (ca, cb) = (&a.cells, &b.cells);
    assert_same(&bits(&ca.area), &bits(&cb.area), &format!("{what}: area"));
    assert_same(
        &bits(&ca.perimeter),
        &bits(&cb.perimeter),
        &format!("{what}: perimeter"),
    );
    assert_same(
        &record_bits(a),
        &record_bits(b),
        &format!("{what}: records"),
    );
    assert_same(&bits(&ca.fx), &bits(&cb.fx), &format!("{what}: fx"));
    assert_same(&bits(&ca.fy), &bits(&cb.fy), &format!("{what}: fy"));
}

/// The tissue on `p` after `moves`, brought up to date by `update` with a stack of
/// `stack` entries, and its forces from the shape cache the update kept (which
/// debug builds check block by block against a fresh measure).
fn updated(p: &Points, moves: &[(f64, f64)], stack: usize) -> (Tissue, RepairReport) {
    let mut t = p.tissue(3.8);
    shift(&mut t, moves);
    let mut shapes = vec![ShapeRow::default(); shape_rows(t.sigma.len())];
    let (serial, f64) = (&Serial, Precision::F64);
    let report = update::update_on(
        serial,
        &mut Split::none(),
        f64,
        &mut t.mesh,
        &t.bx,
        &mut t.cells.view_mut(),
        &mut t.sigma,
        &mut t.slack,
        &mut shapes,
        &mut vec![0; stack],
    )
    .unwrap_or_else(|e| panic!("update with a stack of {stack}: {e}"));
    t.validate().unwrap();
    assert!(
        holds_shapes(&shapes, &t.mesh, f64),
        "stack {stack}: no cache"
    );
    let (c, none) = (&mut t.cells.view_mut(), &mut Split::none());
    forces::forces_on(serial, none, f64, &t.mesh, &t.bx, &t.moduli, c, &mut shapes).unwrap();
    (t, report)
}

/// A stack no repair of these tests overflows.
fn large(p: &Points) -> usize {
    6 * p.len()
}

/// The reference for an update: exact repair (a stack that does not overflow), then
/// a full measure.
fn reference(p: &Points, moves: &[(f64, f64)]) -> (Tissue, RepairReport) {
    let mut t = p.tissue(3.8);
    shift(&mut t, moves);
    let report = t
        .mesh
        .repair(&t.bx, &t.cells.x, &t.cells.y, &mut vec![0; large(p)])
        .unwrap();
    assert_eq!(report.passes, 1, "the reference's stack overflowed");
    t.measure().unwrap();
    let cells = &mut t.cells.view_mut();
    forces::forces(&t.mesh, &t.bx, &t.moduli, cells).unwrap();
    t.validate().unwrap();
    assert_eq!(mesh_triangles(&t), mesh_triangles(&rebuilt(&t).unwrap()));
    (t, report)
}

/// The constrained update against the unconstrained one and the reference, bit for
/// bit; returns both updates' reports.
fn check_against_exact(
    p: &Points,
    moves: &[(f64, f64)],
    stack: usize,
    what: &str,
) -> (RepairReport, RepairReport) {
    let (a, ra) = updated(p, moves, stack);
    let (b, rb) = updated(p, moves, large(p));
    let (c, rc) = reference(p, moves);
    assert_eq!(rb.passes, 1, "{what}: the large stack overflowed");
    assert_eq!((ra.flips, rb.flips), (rc.flips, rc.flips), "{what}: flips");
    assert!(rc.flips > 0, "{what}: the move must need flips");
    assert_identical(&a, &b, &format!("{what}: against a large stack"));
    assert_identical(&a, &c, &format!("{what}: against repair + measure"));
    (ra, rb)
}

/// Gaussian moves of width `amp` for every cell.
fn gaussian(n: usize, amp: f64, rng: &mut Rng) -> Vec<(f64, f64)> {
    (0..n)
        .map(|_| (amp * rng.normal(), amp * rng.normal()))
        .collect()
}

/// Edges of the moved, unrepaired mesh that the documented filter cannot certify
/// (`σ + σ'` not above the two slacks, see `confluent_core::geometry`): each must go
/// to an exact test, so the update's candidate list needs a slot for each.
fn uncertain_edges(p: &Points, moves: &[(f64, f64)]) -> usize {
    let mut t = p.tissue(3.8);
    shift(&mut t, moves);
    t.measure().unwrap();
    let adj = t.mesh.adjacency();
    let mut count = 0;
    let flat = t.sigma.as_flattened();
    for (tri, r) in t.sigma.iter().enumerate() {
        for m in 0..3 {
            let h = adj[tri][m] as usize;
            if 3 * tri + m < h && r[m] + flat[h] <= t.slack[tri] + t.slack[h / 3] {
                count += 1;
            }
        }
    }
    count
}

/// Shears a hexagonal lattice of `nx` by 4 cells by one box width over the box's
/// height, `x += (Lx / Ly) y`: a map of the torus onto itself of determinant one, so
/// every triangle of the old mesh stays counter-clockwise, and its edges' spans grow
/// by a quarter of the box (one row of four), short of half. Row `j` moves by
/// `(j + 1/2) nx / 4` lattice sites, so the cells land on lattice sites again and the
/// Delaunay triangulation is the lattice's own; but the old edges between rows now
/// join cells `nx / 4` sites apart along the row, and Lawson's flips shorten them one
/// site at a time, `N` flips a site: `(nx / 4) N` flips (measured for nx = 16, 24,
/// 32).
fn sheared(nx: usize) -> Tissue {
    let mut t = Points::hexagonal(nx, 4).tissue(3.8);
    let g = t.bx.lx() / t.bx.ly();
    for i in 0..t.len() {
        let (x, y) = t.bx.wrap(t.cells.x[i] + g * t.cells.y[i], t.cells.y[i]);
        t.cells.x[i] = x;
        t.cells.y[i] = y;
    }
    t
}

/// A move that needs more flips than a repair's budget (`8 N + 64`): the repair, and
/// the update, stop with `FlipLimit` and leave the mesh unbuilt, so nothing can read
/// the half-repaired, non-Delaunay triangulation as if it were the mesh; a build
/// recovers.
#[test]
fn too_many_flips_leave_the_mesh_unbuilt_until_a_build() {
    // Four sites a row: 4 N flips, half the budget. The same construction is
    // repaired exactly, so what stops the wider one is the budget alone.
    let mut t = sheared(16);
    let n = t.len();
    let r = t
        .mesh
        .repair(&t.bx, &t.cells.x, &t.cells.y, &mut vec![0; 3 * n])
        .unwrap();
    assert!(r.flips as usize >= 3 * n, "{r:?}");
    t.validate().unwrap();
    assert_eq!(mesh_triangles(&t), mesh_triangles(&rebuilt(&t).unwrap()));

    // Sixteen sites a row: 16 N flips, twice the budget.
    for via_update in [false, true] {
        let mut t = sheared(64);
        let n = t.len();
        let mut stack = vec![0; 3 * n];
        let e = if via_update {
            update::update(
                &mut t.mesh,
                &t.bx,
                &mut t.cells.view_mut(),
                &mut t.sigma,
                &mut t.slack,
                &mut stack,
            )
        } else {
            t.mesh.repair(&t.bx, &t.cells.x, &t.cells.y, &mut stack)
        }
        .unwrap_err();
        let what = if via_update { "update" } else { "repair" };
        let MeshError::FlipLimit { flips } = e else {
            panic!("{what}: {e}");
        };
        assert!(flips as usize > 8 * n, "{what}: {flips}");
        assert!(!t.mesh.is_ready(), "{what}");
        // Refused, not measured on the non-Delaunay triangulation.
        let area = t.cells.area.clone();
        let e = t.measure().unwrap_err();
        assert!(matches!(e, MeshError::Invalid { .. }), "{what}: {e}");
        assert_same(
            &bits(&t.cells.area),
            &bits(&area),
            &format!("{what}: measure wrote"),
        );
        let e = t
            .mesh
            .repair(&t.bx, &t.cells.x, &t.cells.y, &mut stack)
            .unwrap_err();
        assert!(matches!(e, MeshError::Invalid { .. }), "{what}: {e}");
        let e = update::update(
            &mut t.mesh,
            &t.bx,
            &mut t.cells.view_mut(),
            &mut t.sigma,
            &mut t.slack,
            &mut stack,
        )
        .unwrap_err();
        assert!(matches!(e, MeshError::Invalid { .. }), "{what}: {e}");
        let e = t.validate().unwrap_err();
        assert!(matches!(e, MeshError::Invalid { .. }), "{what}: {e}");
        assert_eq!(t.mesh.neighbors(0).count(), 0, "{what}");
        assert_eq!(t.mesh.edges().count(), 0, "{what}");

        // Mesh::build, through the tissue's growing workspace.
        t.build().unwrap();
        assert!(t.mesh.is_ready());
        t.validate().unwrap();
        assert_eq!(mesh_triangles(&t), mesh_triangles(&rebuilt(&t).unwrap()));
        let r = t
            .mesh
            .repair(&t.bx, &t.cells.x, &t.cells.y, &mut stack)
            .unwrap();
        assert_eq!(r.flips, 0, "{what}");
        // The cells sit on the sites of a lattice of unit cells again.
        t.measure().unwrap();
        for (i, a) in t.cells.area.iter().enumerate() {
            assert!((a - 1.0).abs() < 1e-9, "{what}: cell {i} area {a}");
        }
    }
}

/// A stack too short to hold the candidate edges: the update tests every edge
/// instead, with the same result as with room for them all, while the flip stack
/// (the stack's other half) still never overflows.
#[test]
fn full_candidate_list_falls_back_to_every_edge() {
    let mut rng = Rng::new(61);
    let p = Points::hexagonal(32, 32).jitter(0.3, &mut rng);
    let moves = gaussian(p.len(), 0.05, &mut rng);
    // Eight candidate slots, under half the edges the filter cannot certify, and
    // eight for the flip stack.
    let stack = 16;
    let uncertain = uncertain_edges(&p, &moves);
    assert!(uncertain > stack, "{uncertain} edges to test exactly");
    let (ra, rb) = check_against_exact(&p, &moves, stack, "short candidate list");
    assert_eq!(ra.passes, 1, "the flip stack overflowed: {ra:?}");
    // Testing every edge also tests those beside a triangle rewritten by an earlier
    // flip, which the candidate list leaves out: the count shows the fallback ran.
    assert!(ra.exact_tests > rb.exact_tests, "{ra:?} {rb:?}");
}

/// A flip stack too short for the edges a flip makes suspect: the update finishes
/// with exact sweeps (`passes > 1`). The candidate list is then short too (the two
/// halves of one stack), so every edge is tested as well.
///
/// The sweeps restart from a half-repaired mesh, so they reach the same Delaunay
/// triangulation in other triangle slots than an update that did not overflow, and
/// sums over triangles in slot order differ in the last bits (up to 8 cells here):
/// the comparison is with the update's own mesh measured again, and with the
/// reference's triangles as a set and its areas and perimeters to rounding.
#[test]
fn overflowing_flip_stack_falls_back_to_repair() {
    let mut rng = Rng::new(62);
    // Cells on a circle, one pulled inwards: the 17 diagonals inside the circle
    // (within rounding of co-circular) flip to a fan from it, in cascades that
    // overflow a stack of 12. And a shaken lattice, whose flips are scattered.
    let circle = ring(20, 16.0, false);
    let mut inwards = vec![(0.0, 0.0); circle.len()];
    inwards[3] = radial(&circle, 3, -0.05);
    let lattice = Points::hexagonal(16, 16).jitter(0.3, &mut rng);
    let moves = gaussian(lattice.len(), 0.05, &mut rng);
    let cases = [
        ("circle", &circle, &inwards, &[0, 2, 6, 12][..]),
        ("lattice", &lattice, &moves, &[0, 2, 6][..]),
    ];
    for (name, p, moves, stacks) in cases {
        let (c, rc) = reference(p, moves);
        for &stack in stacks {
            let what = format!("{name}, stack {stack}");
            let (mut a, ra) = updated(p, moves, stack);
            assert_eq!(ra.flips, rc.flips, "{what}");
            assert!(ra.passes > 1, "{what}: no overflow, {ra:?}");
            assert_eq!(mesh_triangles(&a), mesh_triangles(&c), "{what}");
            let (area, perimeter, sigma) = (
                bits(&a.cells.area),
                bits(&a.cells.perimeter),
                record_bits(&a),
            );
            a.measure().unwrap();
            assert_same(&area, &bits(&a.cells.area), &format!("{what}: area"));
            let again = bits(&a.cells.perimeter);
            assert_same(&perimeter, &again, &format!("{what}: perimeter"));
            assert_same(&sigma, &record_bits(&a), &format!("{what}: records"));
            for i in 0..a.len() {
                assert!((a.cells.area[i] - c.cells.area[i]).abs() < 1e-12, "{what}");
                assert!(
                    (a.cells.perimeter[i] - c.cells.perimeter[i]).abs() < 1e-12,
                    "{what}"
                );
            }
        }
    }
}

/// `m` cells on a circle of circumference `m` in the middle of a square box of side
/// `l`, a hexagonal pattern of unit spacing outside it (at least 0.8 from the circle),
/// and, with `hub`, a cell at the centre first, whose Voronoi neighbours are then the
/// whole circle.
fn ring(m: usize, l: f64, hub: bool) -> Points {
    let r = m as f64 / std::f64::consts::TAU;
    let c = 0.5 * l;
    let (mut x, mut y) = (Vec::new(), Vec::new());
    if hub {
        x.push(c);
        y.push(c);
    }
    for k in 0..m {
        let a = std::f64::consts::TAU * k as f64 / m as f64;
        x.push(c + r * a.cos());
        y.push(c + r * a.sin());
    }
    let row = 3f64.sqrt() / 2.0;
    for j in 0..(l / row) as usize {
        for i in 0..l as usize {
            let px = i as f64 + 0.25 + 0.5 * (j % 2) as f64;
            let py = (j as f64 + 0.5) * row;
            let inside = px < l - 0.3 && py < l - 0.3;
            if inside && (px - c).hypot(py - c) > r + 0.8 {
                x.push(px);
                y.push(py);
            }
        }
    }
    Points {
        bx: PeriodicBox::new(l, l).unwrap(),
        x,
        y,
    }
}

/// A move of cell `k` by `d` away from the box's centre.
fn radial(p: &Points, k: usize, d: f64) -> (f64, f64) {
    let (dx, dy) = (p.x[k] - 0.5 * p.bx.lx(), p.y[k] - 0.5 * p.bx.ly());
    let r = dx.hypot(dy);
    (d * dx / r, d * dy / r)
}

/// A flip beside a cell with more than 64 neighbours (the local refresh's fan limit):
/// the update measures everything instead, with the same bits.
#[test]
fn large_fan_falls_back_to_a_full_measure() {
    let p = ring(70, 26.0, true);
    let t = p.tissue(3.8);
    assert_eq!(t.mesh.neighbors(0).count(), 70);
    // A circle cell pushed outwards leaves the circle through the hub and its two
    // neighbours on the circle: the hub-cell edge flips, rewriting two of the hub's
    // triangles, and the hub keeps 69 neighbours.
    let mut moves = vec![(0.0, 0.0); p.len()];
    moves[4] = radial(&p, 4, 0.1);
    let (ra, _) = check_against_exact(&p, &moves, large(&p), "large fan");
    let (a, _) = updated(&p, &moves, large(&p));
    assert_eq!(a.mesh.neighbors(0).count(), 69);
    // Neither of the other fallbacks: no overflow, and few enough flips to refresh.
    assert_eq!(ra.passes, 1, "{ra:?}");
    assert!(
        ra.flips as usize * 128 <= a.mesh.triangles().len(),
        "{ra:?}"
    );
}

/// More flips than one per 128 triangles: a full measure instead of local refreshes,
/// with the same bits.
#[test]
fn many_flips_fall_back_to_a_full_measure() {
    let mut rng = Rng::new(64);
    let p = Points::hexagonal(16, 16).jitter(0.3, &mut rng);
    let moves = gaussian(p.len(), 0.05, &mut rng);
    let (ra, _) = check_against_exact(&p, &moves, large(&p), "many flips");
    assert_eq!(ra.passes, 1, "{ra:?}");
    assert!(ra.flips as usize * 128 > 2 * p.len(), "{ra:?}");
}
