//! One pass that restores the Delaunay property and measures the geometry.
//!
//! After a move, [`update`] measures every triangle (the SIMD geometry kernel),
//! which yields each edge's signed Voronoi length `s = σ + σ'` with a rigorous error
//! bound. `s` has the sign of the in-circle determinant, so an edge with `s` above
//! its bound is certainly locally Delaunay and a triangle with a certainly positive
//! area is certainly not inverted. Only the rest (edges within rounding of
//! co-circular, and real flips) go to the exact predicates, and only the cells
//! around a flip are measured again. The result is the same mesh and the same bits
//! as [`Mesh::repair`] followed by [`geometry::measure`], at a fraction of the cost,
//! as long as the flip stack holds every suspect edge (a stack of `3 N`, what
//! [`crate::StepSizes`] gives, always has): after an overflow the fallback sweeps
//! reach the same Delaunay triangles, but possibly in other storage slots, and
//! sums in slot order may then differ in the last bits (`tests/mesh_fallbacks.rs`).

// Above `mesh` and `geometry`, not inside the mesh: `geometry::measure` takes a
// `Mesh`, so a mesh that called the geometry would make the two depend on each other.
// The mesh lends what the update needs through its own crate API instead:
// `check_triangles`, its Lawson driver (`Mesh::lawson`) and the walk around a cell.

use crate::cells::{Cells, CellsMut};
use crate::error::MeshError;
use crate::geometry::{self, Precision, contribution, load_shape};
use crate::lanes::Lanes;
use crate::mesh::{Buffer, Mesh, RepairReport};
use crate::parallel::{self, Parallel, Serial, Split};
use crate::periodic::PeriodicBox;

/// Largest fan refreshed locally after a flip; larger ones trigger a full measure.
const MAX_FAN: usize = 64;

/// A local refresh re-measures two triangles and three whole fans per flip: past one
/// flip per this many triangles a full (vector) measure is cheaper. Both give the
/// same bits. At p0 = 5.5 some 60-80 edges flip every step (near-T1 edges flipping
/// back and forth), where refreshing took 60% of the step (measured by callgrind).
const REFRESH_TRIANGLES_PER_FLIP: usize = 128;

/// Repairs the mesh for the cells' current positions and measures `area`,
/// `perimeter` and the per-triangle records `sigma`.
///
/// Errors as [`Mesh::repair`]: on [`MeshError::Inverted`] the caller mends the
/// mesh ([`Mesh::recover`]) or rebuilds it, then calls `update` again. The mesh is unchanged, or, when a flip would
/// have made an edge spanning half the box, left unbuilt. `stack` is scratch of any
/// length (`3 * cells` never overflows in practice).
// Out of line: inlined into the step's mesh stage it split its flip refresh out
// and cost 3 instructions more per cell-step (callgrind).
#[inline(never)]
pub fn update<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &mut Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 4]],
    stack: &mut [u32],
) -> Result<RepairReport, MeshError> {
    let f64 = Precision::F64;
    update_on(
        &Serial,
        &mut Split::none(),
        f64,
        mesh,
        bx,
        cells,
        sigma,
        stack,
    )
}

/// [`update`] with its measures split into `par.parts()` ranges of triangles run at
/// once ([`geometry::measure_on`]): the same mesh and bits. The certification's
/// scan and the flips stay serial; they are a small part of the update.
/// `precision` picks the geometry kernels' arithmetic (the mesh is the same).
#[inline(never)]
#[allow(clippy::too_many_arguments)]
pub fn update_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    precision: Precision,
    mesh: &mut Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 4]],
    stack: &mut [u32],
) -> Result<RepairReport, MeshError> {
    mesh.check_positions(bx, cells.x, cells.y)?;
    geometry::measure_on(par, split, precision, mesh, bx, cells, sigma)?;
    let before = mesh.edits();
    let Cells {
        x,
        y,
        area,
        perimeter,
        ..
    } = cells;
    let (x, y) = (&**x, &**y);
    let mut report = RepairReport {
        passes: 1,
        ..RepairReport::default()
    };
    // Non-finite slack: nearly flat, inverted, or an edge near the length limit.
    // Checking these exactly makes every triangle's minimum images consistent before
    // any flip, which the Lawson driver relies on to place a quadrilateral's far apex.
    report.exact_tests += mesh.check_triangles(bx, x, y, |t| !sigma[t][3].is_finite())?;
    // Candidates: edges where this side's σ is within its slack. An edge whose two σ
    // both exceed their triangles' slacks is certain (the sum exceeds the sum), so
    // every uncertain edge has a candidate side, and this pass reads each triangle's
    // own record only, sequentially; twins are gathered for candidates alone.
    let (candidates, stack) = stack.split_at_mut(stack.len() / 2);
    let adj = mesh.adjacency();
    let (count, complete) = match candidates_on(par, sigma, adj, candidates) {
        Some(found) => found,
        None => {
            if par.parts() > 1 {
                split.fell_back();
            }
            candidates_in(sigma, adj, 0, candidates)
        }
    };
    let candidates = &mut candidates[..count];
    candidates.sort_unstable();
    // Certain: the Voronoi length exceeds both slacks. NaN slack marks a triangle
    // rewritten by a flip, never certain.
    let certain = |sigma: &[[f64; 4]], t: u32, m: usize, h: u32| {
        let (rt, ru) = (sigma[t as usize], sigma[(h / 3) as usize]);
        rt[m] + ru[(h % 3) as usize] > rt[3] + ru[3]
    };
    let all = (0..3 * mesh.triangles().len() as u32).filter(|_| !complete);
    let mut lawson = mesh.lawson(bx, x, y, stack);
    let mut last = u32::MAX;
    for h in candidates.iter().copied().filter(|_| complete).chain(all) {
        let (t, m) = (h / 3, (h % 3) as usize);
        let twin = lawson.twin(h);
        // A slot rewritten by a flip since detection had its edges tested by that
        // flip's cascade; so had an edge whose lower side moved.
        if h == last || h > twin || sigma[t as usize][3].is_nan() || certain(sigma, t, m, twin) {
            continue;
        }
        last = h;
        report.exact_tests += 1;
        lawson.legalize(h, |t, u| {
            sigma[t as usize][3] = f64::NAN;
            sigma[u as usize][3] = f64::NAN;
        })?;
    }
    report.flips = lawson.flips();
    let overflow = lawson.overflowed();
    if overflow {
        // Some suspect edges were not re-tested: finish with full exact sweeps.
        let more = mesh.repair(bx, x, y, stack)?;
        report.flips += more.flips;
        report.passes += more.passes;
    }
    if report.flips == 0 {
        return Ok(report);
    }
    let few = report.flips as usize <= mesh.triangles().len() / REFRESH_TRIANGLES_PER_FLIP;
    let n = mesh.cells();
    // The refresh sorts each touched cell's fan, so it can keep the split's lowest
    // triangles current too, if they were before the flips.
    let first = (par.parts() > 1 && split.was_current(n, before)).then(|| split.first_mut(n));
    let kept = first.is_some();
    let refreshed = !overflow
        && few
        && match precision {
            Precision::F64 => refresh::<f64, T, C>(mesh, bx, x, y, sigma, area, perimeter, first),
            Precision::F32 => refresh::<f32, T, C>(mesh, bx, x, y, sigma, area, perimeter, first),
        };
    if refreshed {
        // Stamped only if kept: a serial update through a sized split must leave
        // its lowest triangles stale, not marked current.
        if kept {
            split.set_current(mesh);
        }
    } else {
        geometry::measure_on(par, split, precision, mesh, bx, cells, sigma)?;
    }
    Ok(report)
}

/// The half-edges of `sigma`'s triangles (numbered from `base`) that the filter
/// cannot certify, written to `out`: how many, and whether `out` held them all.
// Candidates: edges where this side's σ is within its slack. An edge whose two σ
// both exceed their triangles' slacks is certain (the sum exceeds the sum), so
// every uncertain edge has a candidate side, and this pass reads each triangle's
// own record only, sequentially; twins are gathered for candidates alone.
#[inline(always)]
fn candidates_in(
    sigma: &[[f64; 4]],
    adj: &[[u32; 3]],
    base: usize,
    out: &mut [u32],
) -> (usize, bool) {
    let mut count = 0;
    for (i, rt) in sigma.iter().enumerate() {
        if rt[0] > rt[3] && rt[1] > rt[3] && rt[2] > rt[3] {
            continue;
        }
        let t = base + i;
        for m in 0..3 {
            if rt[m] > rt[3] {
                continue;
            }
            if count == out.len() {
                return (count, false);
            }
            // Each edge once, from its lower half-edge, as `Mesh::repair` visits it.
            out[count] = (3 * t as u32 + m as u32).min(adj[t][m]);
            count += 1;
        }
    }
    (count, true)
}

/// [`candidates_in`] over `par.parts()` ranges of triangles at once, each into its
/// share of `out`, then packed to the front (the list is sorted next, so its order
/// does not matter). `None` for one part, or if a share overflowed: the serial
/// scan then decides, as it would have.
fn candidates_on<P: Parallel>(
    par: &P,
    sigma: &[[f64; 4]],
    adj: &[[u32; 3]],
    out: &mut [u32],
) -> Option<(usize, bool)> {
    if par.parts() <= 1 {
        return None;
    }
    let ranges = parallel::ranges(sigma.len(), par.parts(), 4);
    let share = out.len() / ranges.len();
    let mut jobs = heapless::Vec::<_, { parallel::MAX_PARTS }>::new();
    let mut rest = &mut *out;
    for r in ranges {
        let (mine, more) = core::mem::take(&mut rest).split_at_mut(share);
        rest = more;
        let _ = jobs.push((r, mine, 0usize, true));
    }
    par.each(&mut jobs, |(r, mine, count, complete)| {
        (*count, *complete) = candidates_in(&sigma[r.clone()], adj, r.start, mine);
    });
    if jobs.iter().any(|j| !j.3) {
        return None;
    }
    let counts: heapless::Vec<usize, { parallel::MAX_PARTS }> = jobs.iter().map(|j| j.2).collect();
    drop(jobs);
    let mut total = 0;
    for (p, &c) in counts.iter().enumerate() {
        out.copy_within(p * share..p * share + c, total);
        total += c;
    }
    Some((total, true))
}

/// Re-measures the triangles marked by a NaN slack and every cell they touch, summing
/// each cell's contributions in ascending triangle order exactly as `measure` does,
/// so the bits equal a full measure, and sets the `first` (lowest) triangle of each
/// cell it touches. Returns false if a fan was too large.
#[allow(clippy::too_many_arguments)]
fn refresh<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    sigma: &mut [[f64; 4]],
    area: &mut [f64],
    perimeter: &mut [f64],
    mut first: Option<&mut [u32]>,
) -> bool {
    let tri = mesh.triangles();
    for t in 0..tri.len() {
        if !sigma[t][3].is_nan() {
            continue;
        }
        let record = contribution(&load_shape::<R>(tri, bx, x, y, t), bx).record;
        sigma[t] = record.map(|r| r.widen()[0]);
        for &v in &tri[t] {
            // Triangle and corner packed as `4 t + k` (triangles number under 2^30),
            // so that sorting orders by triangle and the corner needs no search.
            let mut fan = heapless::Vec::<u32, MAX_FAN>::new();
            for (s, k) in mesh.fan(v) {
                if fan.push(4 * s + k as u32).is_err() {
                    return false;
                }
            }
            fan.sort_unstable();
            if let (Some(f), Some(&lowest)) = (first.as_deref_mut(), fan.first()) {
                f[v as usize] = lowest / 4;
            }
            let (mut a, mut p) = (0.0, 0.0);
            for &e in fan.iter() {
                let (s, k) = ((e / 4) as usize, (e % 4) as usize);
                let c = contribution(&load_shape::<R>(tri, bx, x, y, s), bx);
                p += c.dp[k].widen()[0];
                a += c.da[k].widen()[0];
            }
            area[v as usize] = a;
            perimeter[v as usize] = p;
        }
    }
    true
}
