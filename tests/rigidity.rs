//! The rigidity observers against answers known independently: a breadth-first
//! search with unwrapped positions on random meshes, and site percolation on the
//! triangular lattice and on random Voronoi tessellations (threshold 1/2 for both,
//! by self-matching).

use confluent::Tissue;
use confluent_core::rigidity::{ClusterNode, Clusters, clusters, observe};
use confluent_suite::{Points, Rng};

/// Clusters by breadth-first search: each cell of a cluster gets an unwrapped
/// position, built edge by edge from the minimum images; an edge that reaches a
/// visited cell at another copy of it closes a winding cycle.
fn brute_force(t: &Tissue, rigid: &[bool]) -> (Clusters, Vec<i32>) {
    let n = t.len();
    let (x, y, bx) = (&t.cells.x, &t.cells.y, &t.bx);
    let mut seen: Vec<Option<(f64, f64)>> = vec![None; n];
    let mut labels = vec![-1i32; n];
    let mut found: Vec<(usize, u8, usize)> = Vec::new(); // (size, wraps, first cell)
    for start in 0..n {
        if !rigid[start] || seen[start].is_some() {
            continue;
        }
        seen[start] = Some((x[start], y[start]));
        let mut queue = std::collections::VecDeque::from([start]);
        let mut members = vec![start];
        let mut windings: Vec<(i64, i64)> = Vec::new();
        while let Some(c) = queue.pop_front() {
            let (ux, uy) = seen[c].unwrap();
            for d in t.mesh.neighbors(c as u32) {
                let d = d as usize;
                if !rigid[d] {
                    continue;
                }
                let (dx, dy) = bx.min_image(x[d] - x[c], y[d] - y[c]);
                let (vx, vy) = (ux + dx, uy + dy);
                match seen[d] {
                    None => {
                        seen[d] = Some((vx, vy));
                        members.push(d);
                        queue.push_back(d);
                    }
                    Some((wx, wy)) => {
                        let k = (
                            ((vx - wx) / bx.lx()).round() as i64,
                            ((vy - wy) / bx.ly()).round() as i64,
                        );
                        if k != (0, 0) {
                            windings.push(k);
                        }
                    }
                }
            }
        }
        let rank = match windings.first() {
            None => 0,
            Some(&(a, b)) => {
                if windings.iter().any(|&(c, d)| a * d != b * c) {
                    2
                } else {
                    1
                }
            }
        };
        let label = found.len() as i32;
        for &m in &members {
            labels[m] = label;
        }
        found.push((members.len(), rank, start));
    }
    let mut out = Clusters {
        rigid: rigid.iter().filter(|&&r| r).count(),
        count: found.len(),
        ..Clusters::default()
    };
    // The largest: among equals, the one with the lowest cell (found in that order).
    let mut best = None;
    for (k, &(size, wraps, _)) in found.iter().enumerate() {
        if size > out.largest {
            out.largest = size;
            out.wraps = wraps;
            best = Some(k as i32);
        }
    }
    // Labels as the observer numbers them: 0 the largest, then by lowest cell.
    let mut relabel = vec![0i32; found.len()];
    let mut next = 1;
    for (k, r) in relabel.iter_mut().enumerate() {
        *r = if Some(k as i32) == best {
            0
        } else {
            next += 1;
            next - 1
        };
    }
    for l in labels.iter_mut() {
        if *l >= 0 {
            *l = relabel[*l as usize];
        }
    }
    (out, labels)
}

fn observed(t: &Tissue, rigid: &[bool]) -> (Clusters, Vec<i32>) {
    let n = t.len();
    let mut nodes = vec![ClusterNode::default(); n];
    let mut labels = vec![0; n];
    let c = clusters(
        &t.mesh,
        &t.bx,
        &t.cells.x,
        &t.cells.y,
        |i| rigid[i],
        &mut nodes,
        Some(&mut labels),
    )
    .unwrap();
    (c, labels)
}

/// Union-find with image offsets against the breadth-first search on hundreds of
/// random meshes and rigid sets, including the study's two definitions on relaxed
/// tissues with disordered p0.
#[test]
fn union_find_agrees_with_breadth_first_search() {
    let mut rng = Rng::new(11);
    let mut wrapping = [0usize; 3];
    for case in 0..300 {
        let n = [32, 64, 100, 256][case % 4];
        let p = Points::uniform(n, &mut rng);
        let Ok(t) = std::panic::catch_unwind(|| p.tissue(3.8)) else {
            continue;
        };
        let f = 0.3 + 0.5 * rng.uniform();
        let rigid: Vec<bool> = (0..n).map(|_| rng.uniform() < f).collect();
        let (want, want_labels) = brute_force(&t, &rigid);
        let (got, got_labels) = observed(&t, &rigid);
        assert_eq!(got, want, "case {case}");
        assert_eq!(got_labels, want_labels, "case {case}");
        wrapping[got.wraps as usize] += 1;
    }
    // Every outcome was exercised.
    assert!(wrapping.iter().all(|&k| k > 10), "{wrapping:?}");
    // Both definitions of the study on a tissue with disordered p0.
    for seed in 0..20 {
        let mut t = confluent_suite::relaxed_tissue(256, 3.8, 30, seed);
        let mut r = Rng::new(100 + seed);
        for p0 in t.cells.p0.iter_mut() {
            *p0 = 3.82 + 0.1 * r.normal();
        }
        t.evaluate().unwrap();
        let n = t.len();
        let by_pref: Vec<bool> = t.cells.p0.iter().map(|&p| p < 3.8).collect();
        let by_shape: Vec<bool> = (0..n)
            .map(|i| t.cells.perimeter[i] / t.cells.area[i].sqrt() < 3.8)
            .collect();
        let mut nodes = vec![ClusterNode::default(); n];
        let (mut lp, mut ls) = (vec![0; n], vec![0; n]);
        let o = observe(
            &t.mesh,
            &t.bx,
            &t.cells.view(),
            1.0,
            3.8,
            &mut nodes,
            [Some(&mut lp), Some(&mut ls)],
        )
        .unwrap();
        for (k, (rigid, labels)) in [(&by_pref, &lp), (&by_shape, &ls)].into_iter().enumerate() {
            let (want, want_labels) = brute_force(&t, rigid);
            assert_eq!(o.f_r[k], want.rigid as f64 / n as f64, "seed {seed}");
            assert_eq!(o.phi[k], want.largest as f64 / want.rigid.max(1) as f64);
            assert_eq!(o.wraps[k], want.wraps);
            assert_eq!(labels, &want_labels);
        }
        let tau: Vec<f64> = (0..n)
            .map(|i| t.cells.perimeter[i] - t.cells.p0[i])
            .collect();
        let mean = tau.iter().sum::<f64>() / n as f64;
        assert!((o.tau.mean() - mean).abs() < 1e-12);
    }
}

/// Site percolation at `f` over `trials` random rigid sets on the mesh of `t`: the
/// mean phi and the probability that the largest cluster wraps.
fn percolation(t: &Tissue, f: f64, trials: usize, rng: &mut Rng) -> (f64, f64) {
    let n = t.len();
    let mut nodes = vec![ClusterNode::default(); n];
    let (mut phi, mut wraps) = (0.0, 0.0);
    for _ in 0..trials {
        let rigid: Vec<bool> = (0..n).map(|_| rng.uniform() < f).collect();
        let c = clusters(
            &t.mesh,
            &t.bx,
            &t.cells.x,
            &t.cells.y,
            |i| rigid[i],
            &mut nodes,
            None,
        )
        .unwrap();
        phi += c.phi();
        wraps += f64::from(u8::from(c.wraps > 0));
    }
    (phi / trials as f64, wraps / trials as f64)
}

/// Site percolation with threshold 1/2 (triangular lattice; Voronoi cells of random
/// points, by self-matching): below it the largest cluster is a small part of the
/// rigid cells and rarely wraps, above it holds most of them and nearly always
/// wraps, more sharply for larger systems; at 1/2 the wrapping probability is about
/// the same at every size.
#[test]
fn percolation_threshold_is_one_half() {
    let mut rng = Rng::new(3);
    for lattice in [true, false] {
        let sizes = [16usize, 32, 64];
        let mut at_half = Vec::new();
        let mut below = Vec::new();
        let mut above = Vec::new();
        for &l in &sizes {
            let p = if lattice {
                Points::hexagonal(l, l)
            } else {
                Points::uniform(l * l, &mut rng)
            };
            let t = p.tissue(3.8);
            let trials = 400;
            let (phi_lo, w_lo) = percolation(&t, 0.4, trials, &mut rng);
            let (_, w_half) = percolation(&t, 0.5, trials, &mut rng);
            let (phi_hi, w_hi) = percolation(&t, 0.6, trials, &mut rng);
            assert!(
                phi_lo < 0.5 && phi_hi > 0.8,
                "L = {l}: phi {phi_lo} {phi_hi}"
            );
            below.push(w_lo);
            at_half.push(w_half);
            above.push(w_hi);
        }
        let what = if lattice { "lattice" } else { "voronoi" };
        // The figures docs/accuracy.md quotes (`-- --nocapture` shows them).
        eprintln!("{what}: wrapping at f = 0.4 {below:?}, 0.5 {at_half:?}, 0.6 {above:?}");
        // Sharper with size on both sides.
        assert!(
            below[2] < below[0] && below[2] < 0.05,
            "{what}: below {below:?}"
        );
        assert!(
            above[2] > above[0] && above[2] > 0.95,
            "{what}: above {above:?}"
        );
        // Size-independent at 1/2, well inside (0, 1): within the sampling error
        // (sd about 0.025 for 400 trials) of each other.
        for w in &at_half {
            assert!((0.2..0.9).contains(w), "{what}: at 1/2 {at_half:?}");
        }
        assert!(
            (at_half[1] - at_half[2]).abs() < 0.12,
            "{what}: at 1/2 {at_half:?}"
        );
    }
}
