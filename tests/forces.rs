//! The SPV forces are the exact negative gradient of the energy (against finite
//! differences and against a second derivation), and the geometry
//! obeys its identities.

use confluent::Tissue;
use confluent_core::{Moduli, PeriodicBox};
use confluent_suite::{Points, Rng};

/// Random tissue with per-cell shape indices and non-default moduli. Uniform
/// random points now and then leave a hole too wide for a small box; those draws are
/// skipped (the refusal itself is tested in `mesh_build`).
fn random_tissue(n: usize, seed: u64) -> Tissue {
    let mut rng = Rng::new(seed);
    loop {
        let p = Points::uniform(n, &mut rng);
        let p0 = (0..n).map(|_| 3.6 + 0.5 * rng.uniform()).collect();
        let moduli = Moduli {
            area: 0.5 + rng.uniform(),
            perimeter: 0.5 + rng.uniform(),
            preferred_area: 0.8 + 0.4 * rng.uniform(),
        };
        match Tissue::new(p.bx, p.x, p.y, p0, moduli) {
            Ok(t) => return t,
            Err(confluent_core::MeshError::EdgeTooLong { .. }) => continue,
            Err(e) => panic!("seed {seed}: {e}"),
        }
    }
}

/// Energy of cell `i` and its neighbours (the only cells whose shape depends on
/// `r_i`) with cell `i` displaced by `(dx, dy)`, on the current topology. Summing
/// only these keeps the rounding noise of the difference at the level of a few cell
/// energies rather than the whole tissue's.
fn energy_moved(t: &mut Tissue, i: usize, dx: f64, dy: f64) -> f64 {
    let (x0, y0) = (t.cells.x[i], t.cells.y[i]);
    let (x, y) = t.bx.wrap(x0 + dx, y0 + dy);
    t.cells.x[i] = x;
    t.cells.y[i] = y;
    t.energy().unwrap();
    t.cells.x[i] = x0;
    t.cells.y[i] = y0;
    let m = t.moduli;
    let cell_energy = |j: usize| {
        let da = t.cells.area[j] - m.preferred_area;
        // The model's definition: the preferred perimeter is p0 sqrt(A0).
        let dp = t.cells.perimeter[j] - t.cells.p0[j] * m.preferred_area.sqrt();
        m.area * da * da + m.perimeter * dp * dp
    };
    cell_energy(i)
        + t.mesh
            .neighbors(i as u32)
            .map(|j| cell_energy(j as usize))
            .sum::<f64>()
}

/// Central difference of the energy along one axis.
fn central(t: &mut Tissue, i: usize, h: f64, axis: usize) -> f64 {
    let (ex, ey) = if axis == 0 { (h, 0.0) } else { (0.0, h) };
    (energy_moved(t, i, ex, ey) - energy_moved(t, i, -ex, -ey)) / (2.0 * h)
}

/// Richardson-extrapolated central differences, `(4 D(h/2) - D(h)) / 3`, have
/// truncation error O(h⁴ |E⁽⁵⁾|) and E's derivatives grow like inverse powers of the
/// shortest edge ℓ at the cell (uniform random points put cells 0.01 apart), so the
/// step is h = 1e-3 ℓ: measured truncation then stays below 1e-10 (1 + |F|).
/// Rounding adds ε · e_local / h ≈ 1e-16 · 10 / 1e-5 = 1e-10. The tolerance,
/// 1e-8 (1 + |F|), is well above both; a wrong term in the force shows up at 1e-3
/// or more.
#[test]
fn force_is_minus_gradient() {
    let mut worst: f64 = 0.0;
    for seed in 0..24 {
        let n = [64, 100, 256][seed as usize % 3];
        let mut t = random_tissue(n, seed);
        t.evaluate().unwrap();
        let (fx, fy) = (t.cells.fx.clone(), t.cells.fy.clone());
        for i in (0..n).step_by(5) {
            let shortest = t
                .mesh
                .neighbors(i as u32)
                .map(|j| {
                    let d = t.bx.min_image(
                        t.cells.x[j as usize] - t.cells.x[i],
                        t.cells.y[j as usize] - t.cells.y[i],
                    );
                    d.0.hypot(d.1)
                })
                .fold(f64::INFINITY, f64::min);
            let h = 1e-3 * shortest.min(1.0);
            for (axis, f) in [(0, fx[i]), (1, fy[i])] {
                let g =
                    (4.0 * central(&mut t, i, h / 2.0, axis) - central(&mut t, i, h, axis)) / 3.0;
                let err = (f + g).abs() / (1.0 + f.abs());
                worst = worst.max(err);
                assert!(
                    err < 1e-8,
                    "seed {seed} cell {i} axis {axis}: F = {f}, -grad = {}",
                    -g
                );
            }
        }
    }
    eprintln!("worst |F + grad E| / (1 + |F|) = {worst:e}");
}

/// The forces by a second derivation: the energy as a function of the Voronoi
/// vertices alone. Moving vertex `h_t` changes cell `m`'s area by half the
/// rotated chord between `h_t`'s two neighbours on its polygon, `½ (s_m ê_m -
/// s_{m+2} ê_{m+2})` with `s_m = σ_m + σ'_m` the Voronoi edge's length (the twin's
/// `σ'` through the adjacency), and its perimeter by `u_m + u_{m+2}`; then the
/// chain rule through the circumcentre. Plain scalar code, each `σ` from its
/// circumcentre: none of the kernels' expressions.
fn forces_through_voronoi_vertices(t: &Tissue) -> (Vec<f64>, Vec<f64>) {
    let (tri, adj) = (t.mesh.triangles(), t.mesh.adjacency());
    let c = &t.cells;
    let m = t.moduli;
    let alpha: Vec<f64> = c
        .area
        .iter()
        .map(|&a| 2.0 * m.area * (a - m.preferred_area))
        .collect();
    let beta: Vec<f64> = (0..c.x.len())
        .map(|i| 2.0 * m.perimeter * (c.perimeter[i] - c.p0[i] * m.preferred_area.sqrt()))
        .collect();
    // Per triangle: its edges from vertex 0 (minimum images), the circumcentre
    // relative to vertex 0, and each edge's σ.
    struct Tri {
        a: (f64, f64),
        b: (f64, f64),
        h: (f64, f64),
        sigma: [f64; 3],
    }
    let shapes: Vec<Tri> = tri
        .iter()
        .map(|v| {
            let r = |k: usize| (c.x[v[k] as usize], c.y[v[k] as usize]);
            let (r0, r1, r2) = (r(0), r(1), r(2));
            let a = t.bx.min_image(r1.0 - r0.0, r1.1 - r0.1);
            let b = t.bx.min_image(r2.0 - r0.0, r2.1 - r0.1);
            let (aa, bb) = (a.0 * a.0 + a.1 * a.1, b.0 * b.0 + b.1 * b.1);
            let d = 2.0 * (a.0 * b.1 - a.1 * b.0);
            let h = ((b.1 * aa - a.1 * bb) / d, (a.0 * bb - b.0 * aa) / d);
            let corners = [(0.0, 0.0), a, b];
            let sigma = core::array::from_fn(|k| {
                let (p, q) = (corners[k], corners[(k + 1) % 3]);
                let (ex, ey) = (q.0 - p.0, q.1 - p.1);
                let l = ex.hypot(ey);
                let mid = (0.5 * (p.0 + q.0), 0.5 * (p.1 + q.1));
                ((h.0 - mid.0) * -ey + (h.1 - mid.1) * ex) / l
            });
            Tri { a, b, h, sigma }
        })
        .collect();
    let (mut fx, mut fy) = (vec![0.0; c.x.len()], vec![0.0; c.x.len()]);
    for (k, (v, s)) in tri.iter().zip(&shapes).enumerate() {
        let (a, b) = (s.a, s.b);
        let edges = [a, (b.0 - a.0, b.1 - a.1), (-b.0, -b.1)];
        let mut g = (0.0, 0.0);
        for e in 0..3 {
            let n = (e + 1) % 3;
            let twin = adj[k][e] as usize;
            let length = s.sigma[e] + shapes[twin / 3].sigma[twin % 3];
            let l = edges[e].0.hypot(edges[e].1);
            let (ux, uy) = (edges[e].0 / l, edges[e].1 / l);
            let (ca, cp) = (
                0.5 * length * (alpha[v[e] as usize] - alpha[v[n] as usize]),
                beta[v[e] as usize] + beta[v[n] as usize],
            );
            g.0 += ca * ux - cp * uy;
            g.1 += ca * uy + cp * ux;
        }
        // ∂h/∂a and ∂h/∂b from h = N / D.
        let (aa, bb) = (a.0 * a.0 + a.1 * a.1, b.0 * b.0 + b.1 * b.1);
        let d = 2.0 * (a.0 * b.1 - a.1 * b.0);
        let h = s.h;
        let dn_da = [
            [2.0 * b.1 * a.0, 2.0 * b.1 * a.1 - bb],
            [bb - 2.0 * b.0 * a.0, -2.0 * b.0 * a.1],
        ];
        let dd_da = [2.0 * b.1, -2.0 * b.0];
        let dn_db = [
            [-2.0 * a.1 * b.0, aa - 2.0 * a.1 * b.1],
            [2.0 * a.0 * b.0 - aa, 2.0 * a.0 * b.1],
        ];
        let dd_db = [-2.0 * a.1, 2.0 * a.0];
        let pull = |dn: [[f64; 2]; 2], dd: [f64; 2]| -> (f64, f64) {
            let col = |q: usize| {
                let dh = ((dn[0][q] - h.0 * dd[q]) / d, (dn[1][q] - h.1 * dd[q]) / d);
                g.0 * dh.0 + g.1 * dh.1
            };
            (col(0), col(1))
        };
        let (g1, g2) = (pull(dn_da, dd_da), pull(dn_db, dd_db));
        let f = [
            (g1.0 + g2.0 - g.0, g1.1 + g2.1 - g.1),
            (-g1.0, -g1.1),
            (-g2.0, -g2.1),
        ];
        for (vertex, fk) in v.iter().zip(f) {
            fx[*vertex as usize] += fk.0;
            fy[*vertex as usize] += fk.1;
        }
    }
    (fx, fy)
}

/// The kernel's per-triangle gradient against the Voronoi vertices' chain rule,
/// an independent derivation: equal to rounding on random points (large
/// forces) and on a tissue near mechanical equilibrium (small differences of
/// large terms).
#[test]
fn forces_agree_with_the_voronoi_vertex_derivation() {
    for seed in 200..212 {
        let n = [64, 256, 1000][seed as usize % 3];
        let mut t = random_tissue(n, seed);
        t.evaluate().unwrap();
        let rms = |fx: &[f64], fy: &[f64]| {
            (fx.iter().zip(fy).map(|(x, y)| x * x + y * y).sum::<f64>() / n as f64).sqrt()
        };
        let check = |t: &Tissue, what: &str| {
            let (ox, oy) = forces_through_voronoi_vertices(t);
            let scale = rms(&ox, &oy);
            let worst = (0..n)
                .map(|i| {
                    (t.cells.fx[i] - ox[i])
                        .abs()
                        .max((t.cells.fy[i] - oy[i]).abs())
                })
                .fold(0.0, f64::max);
            assert!(
                worst <= 1e-12 * scale.max(1e-3),
                "seed {seed}, {what}: |F - F_oracle| up to {worst:e}, rms force {scale:e}"
            );
        };
        check(&t, "random points");
        // Down the gradient towards a local minimum (300 small steps): forces two
        // to three orders of magnitude below the random points'.
        for _ in 0..300 {
            for i in 0..n {
                let (x, y) = t.bx.wrap(
                    t.cells.x[i] + 0.02 * t.cells.fx[i],
                    t.cells.y[i] + 0.02 * t.cells.fy[i],
                );
                t.cells.x[i] = x;
                t.cells.y[i] = y;
            }
            t.evaluate().unwrap();
        }
        check(&t, "relaxed");
    }
}

#[test]
fn areas_tile_the_box_and_forces_balance() {
    for seed in 100..140 {
        let n = [64, 256, 1000][seed as usize % 3];
        let mut t = random_tissue(n, seed);
        t.evaluate().unwrap();
        let total: f64 = t.cells.area.iter().sum();
        let box_area = t.bx.area();
        assert!(
            (total - box_area).abs() < 1e-12 * box_area,
            "areas sum to {total}, box {box_area}"
        );
        let fmax = t
            .cells
            .fx
            .iter()
            .chain(&t.cells.fy)
            .fold(0.0f64, |m, f| m.max(f.abs()));
        let sx: f64 = t.cells.fx.iter().sum();
        let sy: f64 = t.cells.fy.iter().sum();
        assert!(
            sx.abs() < 1e-12 * n as f64 * fmax && sy.abs() < 1e-12 * n as f64 * fmax,
            "net force ({sx}, {sy})"
        );
        assert!(t.cells.perimeter.iter().all(|&p| p > 0.0));
    }
}

#[test]
fn translation_invariance() {
    let mut rng = Rng::new(7);
    for seed in 0..10 {
        let mut t = random_tissue(256, 200 + seed);
        let e0 = t.evaluate().unwrap();
        let (fx0, area0) = (t.cells.fx.clone(), t.cells.area.clone());
        let (dx, dy) = (rng.uniform() * t.bx.lx(), rng.uniform() * t.bx.ly());
        let bx = t.bx;
        let x: Vec<f64> = t.cells.x.iter().map(|&x| bx.wrap(x + dx, 0.0).0).collect();
        let y: Vec<f64> = t.cells.y.iter().map(|&y| bx.wrap(0.0, y + dy).1).collect();
        let mut moved = Tissue::new(bx, x, y, t.cells.p0.clone(), t.moduli).unwrap();
        let e1 = moved.evaluate().unwrap();
        assert!(
            (e0 - e1).abs() < 1e-11 * e0.abs().max(1.0),
            "energy {e0} vs {e1}"
        );
        for i in 0..t.len() {
            assert!((fx0[i] - moved.cells.fx[i]).abs() < 1e-10);
            assert!((area0[i] - moved.cells.area[i]).abs() < 1e-12);
        }
    }
}

#[test]
fn simd_kernels_match_reference_bit_for_bit() {
    for seed in 300..330 {
        let n = [64, 65, 67, 256, 1001][seed as usize % 5];
        let mut t = random_tissue(n, seed);
        let e_ref = t.evaluate_reference().unwrap();
        let reference = (
            t.cells.area.clone(),
            t.cells.perimeter.clone(),
            t.cells.fx.clone(),
            t.cells.fy.clone(),
            t.sigma.clone(),
            t.slack.clone(),
        );
        let e = t.evaluate().unwrap();
        assert_eq!(e.to_bits(), e_ref.to_bits());
        assert_eq!(reference.0, t.cells.area);
        assert_eq!(reference.1, t.cells.perimeter);
        assert_eq!(reference.2, t.cells.fx);
        assert_eq!(reference.3, t.cells.fy);
        assert_eq!(reference.4, t.sigma);
        assert_eq!(reference.5, t.slack);
    }
}

/// The f32 kernels (SIMD over eight triangles, split into parts) against their
/// scalar f32 reference, bit for bit, and against the f64 kernels: areas and
/// perimeters to a few f32 roundings, forces to a few roundings of their terms.
#[test]
fn f32_kernels_match_their_reference_and_f64_to_rounding() {
    use confluent_core::geometry::{ShapeRow, shape_rows};
    use confluent_core::parallel::{Serial, Split};
    use confluent_core::{Precision, forces, geometry};
    let (mut geometry_err, mut force_err) = (0.0f64, 0.0f64);
    for seed in 400..430 {
        let n = [64, 65, 67, 256, 1001][seed as usize % 5];
        let mut t = random_tissue(n, seed);
        t.evaluate().unwrap();
        let f64_cells = t.cells.clone();
        let (mesh, bx, moduli) = (&t.mesh, &t.bx, &t.moduli);
        let mut reference = t.cells.clone();
        let (mut sigma_ref, mut slack_ref) = (t.sigma.clone(), t.slack.clone());
        let view = &mut reference.view_mut();
        geometry::reference::measure_f32(mesh, bx, view, &mut sigma_ref, &mut slack_ref).unwrap();
        forces::reference::forces_f32(mesh, bx, moduli, &mut reference.view_mut()).unwrap();
        let mut fast = t.cells.clone();
        let (mut sigma, mut slack) = (t.sigma.clone(), t.slack.clone());
        let (view, none) = (&mut fast.view_mut(), &mut Split::none());
        let f32 = Precision::F32;
        let mut shapes = vec![ShapeRow::default(); shape_rows(sigma.len())];
        let (sigma_slack, shapes_mut) = ((&mut sigma, &mut slack), &mut shapes);
        let (sg, sl) = sigma_slack;
        geometry::measure_on(&Serial, none, f32, mesh, bx, view, sg, sl, shapes_mut).unwrap();
        forces::forces_on(
            &Serial,
            none,
            Precision::F32,
            mesh,
            bx,
            moduli,
            view,
            &mut shapes,
        )
        .unwrap();
        assert_eq!(fast, reference, "seed {seed}");
        assert_eq!((sigma, slack), (sigma_ref, slack_ref), "seed {seed}");
        // The force scale: the largest force term a cell's triangles add, about
        // |α| + |β| per unit length of edge.
        let scale = (0..n)
            .map(|i| {
                let da = f64_cells.area[i] - moduli.preferred_area;
                let dp = f64_cells.perimeter[i] - f64_cells.p0[i] * moduli.preferred_area.sqrt();
                2.0 * (moduli.area * da.abs() + moduli.perimeter * dp.abs())
            })
            .fold(0.0, f64::max);
        for i in 0..n {
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
            geometry_err = geometry_err
                .max(rel(fast.area[i], f64_cells.area[i]))
                .max(rel(fast.perimeter[i], f64_cells.perimeter[i]));
            let df = (fast.fx[i] - f64_cells.fx[i]).hypot(fast.fy[i] - f64_cells.fy[i]);
            force_err = force_err.max(df / scale);
        }
    }
    eprintln!("f32 against f64: geometry {geometry_err:.2e}, forces {force_err:.2e} of the scale");
    // Outside the f32 kernels' lengths and moduli, they refuse rather than round
    // into subnormals or infinities.
    use confluent_core::{MeshError, step::MeshFilter};
    let p = Points::uniform(256, &mut Rng::new(9));
    let side = p.bx.lx();
    let tiny = PeriodicBox::new(side * 1e-4, side * 1e-4).unwrap();
    let (x, y) = (
        p.x.iter().map(|v| v * 1e-4).collect(),
        p.y.iter().map(|v| v * 1e-4).collect(),
    );
    let mut t = Tissue::new(tiny, x, y, vec![3.8; 256], Moduli::default()).unwrap();
    t.update().unwrap();
    let e = t
        .update_with(MeshFilter::Certified, Precision::F32)
        .unwrap_err();
    assert!(
        matches!(
            e,
            MeshError::F32Range {
                what: "mean cell spacing",
                ..
            }
        ),
        "{e}"
    );
    let stiff = Moduli {
        area: 1e6,
        ..Moduli::default()
    };
    let mut t = Tissue::new(p.bx, p.x, p.y, vec![3.8; 256], stiff).unwrap();
    t.update_with(MeshFilter::Certified, Precision::F32)
        .unwrap();
    let e = t.forces_with(Precision::F32).unwrap_err();
    assert!(e.to_string().contains("K_A 1e6 is outside"), "{e}");
    assert!(geometry_err < 1e-5, "geometry {geometry_err:.2e}");
    assert!(force_err < 1e-4, "forces {force_err:.2e}");
}

#[test]
fn hexagonal_lattice_is_regular_and_force_free() {
    for (nx, ny) in [(8, 8), (16, 12), (32, 32)] {
        let p = Points::hexagonal(nx, ny);
        let mut t = p.tissue(3.7);
        t.validate().unwrap();
        t.evaluate().unwrap();
        let hex_perimeter = (8.0 * 3f64.sqrt()).sqrt();
        for i in 0..t.len() {
            assert!(
                (t.cells.area[i] - 1.0).abs() < 1e-13,
                "area {}",
                t.cells.area[i]
            );
            assert!((t.cells.perimeter[i] - hex_perimeter).abs() < 1e-13);
            assert!(
                t.cells.fx[i].abs() < 1e-12 && t.cells.fy[i].abs() < 1e-12,
                "force {} {}",
                t.cells.fx[i],
                t.cells.fy[i]
            );
        }
    }
}

#[test]
fn square_lattice_is_finite_symmetric_and_stable() {
    for k in [8, 16, 31] {
        let p = Points::square(k);
        for p0 in [3.6, 4.0, 4.2] {
            let mut t = p.tissue(p0);
            t.validate().unwrap();
            let e = t.evaluate().unwrap();
            assert!(e.is_finite());
            for i in 0..t.len() {
                assert!((t.cells.area[i] - 1.0).abs() < 1e-13);
                assert!((t.cells.perimeter[i] - 4.0).abs() < 1e-13);
                assert!(t.cells.fx[i].is_finite() && t.cells.fy[i].is_finite());
            }
            let sx: f64 = t.cells.fx.iter().sum();
            let sy: f64 = t.cells.fy.iter().sum();
            assert!(sx.abs() < 1e-10 && sy.abs() < 1e-10);
            // Every cell is at its preferred area, and at p0 = 4 at its preferred
            // perimeter too: no force whatever diagonal each square got.
            if p0 == 4.0 {
                assert!(
                    t.cells
                        .fx
                        .iter()
                        .chain(&t.cells.fy)
                        .all(|f| f.abs() < 1e-13)
                );
            }
            // Nothing moves: the tie rule must keep every diagonal.
            let before = t.mesh.triangles().to_vec();
            for _ in 0..5 {
                assert_eq!(t.repair().unwrap().flips, 0);
            }
            assert_eq!(before, t.mesh.triangles());
        }
    }
}

#[test]
fn rectangular_boxes_work() {
    let mut rng = Rng::new(11);
    for _ in 0..10 {
        let (lx, ly) = (16.0 + 24.0 * rng.uniform(), 16.0 + 24.0 * rng.uniform());
        let n = (lx * ly) as usize;
        let bx = PeriodicBox::new(lx, ly).unwrap();
        let x = (0..n).map(|_| rng.uniform() * lx).collect();
        let y = (0..n).map(|_| rng.uniform() * ly).collect();
        let mut t = Tissue::new(bx, x, y, vec![3.8; n], Moduli::default()).unwrap();
        t.validate().unwrap();
        t.evaluate().unwrap();
        let total: f64 = t.cells.area.iter().sum();
        assert!((total - lx * ly).abs() < 1e-12 * lx * ly);
    }
}

/// The shape index is dimensionless: scaling every length by `s` with `A_0 = s²`
/// and `K_A / s²` scales areas by `s²`, perimeters and forces by `s` and the energy
/// by `s²`, for the same shape indices (the model's units, `P0 = p0 sqrt(A_0)`).
#[test]
fn shape_index_is_dimensionless() {
    for seed in 0..4 {
        let mut t = random_tissue(200, 900 + seed);
        let e = t.evaluate().unwrap();
        for s in [2.0, 0.37] {
            let m = Moduli {
                area: t.moduli.area / (s * s),
                perimeter: t.moduli.perimeter,
                preferred_area: t.moduli.preferred_area * s * s,
            };
            let bx = PeriodicBox::new(t.bx.lx() * s, t.bx.ly() * s).unwrap();
            // (x s can round up to the box side: wrap it.)
            let (x, y): (Vec<f64>, Vec<f64>) = t
                .cells
                .x
                .iter()
                .zip(&t.cells.y)
                .map(|(&x, &y)| bx.wrap(x * s, y * s))
                .unzip();
            let mut u = Tissue::new(bx, x, y, t.cells.p0.clone(), m).unwrap();
            let eu = u.evaluate().unwrap();
            assert!((eu / (s * s * e) - 1.0).abs() < 1e-12, "energy {eu} vs {e}");
            let fmax = t.cells.fx.iter().map(|f| f.abs()).fold(0.0, f64::max);
            for i in 0..t.len() {
                assert!((u.cells.area[i] - s * s * t.cells.area[i]).abs() < 1e-12 * s * s);
                assert!((u.cells.perimeter[i] - s * t.cells.perimeter[i]).abs() < 1e-12 * s);
                assert!((u.cells.fx[i] - s * t.cells.fx[i]).abs() < 1e-10 * s * fmax);
                assert!((u.cells.fy[i] - s * t.cells.fy[i]).abs() < 1e-10 * s * fmax);
            }
        }
    }
}

/// The f64 kernel gathering each corner's `α` and `β` from the pairs it writes
/// after the shape cache's blocks, against the kernel reading the cells'
/// columns (no room for them), bit for bit: moduli away from 1 (so `P0 = p0
/// sqrt(A_0)` rounds), a shape index per cell, odd numbers of cells (a half
/// last row), one part and split ones run in reverse, with and without the
/// shape cache's stamp, and the forces summed in pairs (one part). The pairs
/// written (the measure's positions too) are checked, so that the test knows
/// the path it compares ran.
#[test]
fn the_cells_pairs_change_no_bit() {
    use confluent_core::geometry::{ShapeRow, shape_rows};
    use confluent_core::parallel::{Deferred, Serial, Split, SplitSizes};
    use confluent_core::{Precision, forces, geometry};
    use confluent_suite::Reversed;
    for seed in 500..512 {
        let n = [65, 67, 256, 1001][seed as usize % 4];
        let mut t = random_tissue(n, seed);
        t.evaluate().unwrap();
        let (mesh, bx, moduli) = (&t.mesh, &t.bx, &t.moduli);
        let mut reference = t.cells.clone();
        forces::forces(mesh, bx, moduli, &mut reference.view_mut()).unwrap();
        let rows = shape_rows(t.sigma.len());
        // After the blocks: the cells' α and β, then their positions (or forces).
        let excess_from = rows - 2 * t.sigma.len().div_ceil(4);
        let positions_from = rows - t.sigma.len().div_ceil(4);
        // `short`: a buffer one row short of the pairs (a shape cache sized by
        // an older `shape_rows`), which keeps the shapes and uses the columns.
        let cases = [
            (1, true, false),
            (1, false, false),
            (2, true, false),
            (3, false, false),
        ];
        for (parts, measured, short) in cases.into_iter().chain([(5, true, false), (1, true, true)])
        {
            let mut cells = t.cells.clone();
            let mut shapes = vec![ShapeRow::default(); rows - usize::from(short)];
            let sizes = SplitSizes::for_cells(n);
            let mut first = vec![0u32; sizes.first];
            let mut deferred = vec![Deferred::default(); sizes.deferred];
            let mut split = Split::new(&mut first, &mut deferred);
            let (view, f64) = (&mut cells.view_mut(), Precision::F64);
            let (mut sigma, mut slack) = (t.sigma.clone(), t.slack.clone());
            if measured {
                // The shape cache filled (and stamped) as a step fills it.
                geometry::measure_on(
                    &Serial,
                    &mut Split::none(),
                    f64,
                    mesh,
                    bx,
                    view,
                    &mut sigma,
                    &mut slack,
                    &mut shapes,
                )
                .unwrap();
            }
            let par = Reversed(parts);
            forces::forces_on(&par, &mut split, f64, mesh, bx, moduli, view, &mut shapes).unwrap();
            let fell_back = split.fallbacks() > 0;
            let case = format!("seed {seed}, N = {n}, {parts} parts, measured {measured}");
            assert_eq!(cells, reference, "{case}, short {short}");
            if short {
                assert!(
                    geometry::holds_shapes(&shapes, mesh, f64),
                    "{case}: no cache"
                );
                continue;
            }
            let unit = moduli.preferred_area.sqrt();
            let pair = |from: usize, c: usize| {
                let row = shapes[from + c / 2];
                [row_lane(row, 2 * (c % 2)), row_lane(row, 2 * (c % 2) + 1)]
            };
            for c in 0..n {
                let alpha = 2.0 * moduli.area * (cells.area[c] - moduli.preferred_area);
                let beta = 2.0 * moduli.perimeter * (cells.perimeter[c] - cells.p0[c] * unit);
                assert_eq!(pair(excess_from, c), [alpha, beta], "{case}, cell {c}");
                // The second column: the serial kernel's forces, summed there
                // (a split that fell back runs it too); the split kernel leaves
                // the measure's positions.
                let second = pair(positions_from, c);
                if parts == 1 || fell_back {
                    assert_eq!(
                        second,
                        [cells.fx[c], cells.fy[c]],
                        "{case}, cell {c}'s force"
                    );
                } else if measured {
                    assert_eq!(
                        second,
                        [cells.x[c], cells.y[c]],
                        "{case}, cell {c}'s position"
                    );
                }
            }
        }
    }
}

/// Lane `l` of a shape cache row, as f64.
fn row_lane(row: confluent_core::geometry::ShapeRow, l: usize) -> f64 {
    // A row is the bits of four f64 lanes, aligned as a vector: 32 bytes.
    // SAFETY: `ShapeRow` is `repr(C)` over `[u64; 4]`, 32 bytes, any bits valid.
    let bytes: [u8; 32] = unsafe { std::mem::transmute(row) };
    f64::from_ne_bytes(bytes[8 * l..8 * l + 8].try_into().unwrap())
}
