//! The SPV energy and its exact gradient.
//!
//! `E = Σ_i K_A (A_i - A_0)² + K_P (P_i - P0_i)²`, where the preferred perimeter is
//! `P0_i = p0_i sqrt(A_0)` for the dimensionless shape index `p0_i` held in
//! [`Cells::p0`]. With `α_i = 2 K_A (A_i - A_0)` and `β_i = 2 K_P (P_i - P0_i)`,
//! the force `F_j = -∂E/∂r_j` is a sum over the triangles `t` at cell `j`, each
//! through its circumcentre `h_t` (a Voronoi vertex) and its own corners.
//!
//! Each triangle's terms are its own. The segments from a circumcentre `h_t` to
//! the midpoints of its triangle's edges cut every Voronoi polygon into one
//! piece per triangle at its cell: two right triangles, over half an edge each
//! (length `ℓ_m / 2`, height `σ_m`, the signed distance from the midpoint to
//! `h_t`). So over the edges `m` of the triangles at cell `k` that end at `k`,
//! `P_k = Σ σ_m` and `A_k = Σ σ_m ℓ_m / 4`, and the energy's gradient is a sum
//! over triangles of what each contributes to its three cells. For triangle `t`
//! with edges `m = 0, 1, 2` from vertex `m` to `m + 1` (unit vectors `ê_m`,
//! inward normals `u_m`, so `∂σ_m/∂h_t = u_m`), through its circumcentre
//!
//! `∂E/∂h_t = Σ_m [ β_m + β_{m+1} + ¼ (α_m + α_{m+1}) ℓ_m ] u_m`,
//!
//! and, the corners moving at fixed `h_t`, through the edge lengths: edge `m`
//! adds `¼ (α_m + α_{m+1}) σ_m ê_m` to `∂E/∂r_{m+1}` and takes it from
//! `∂E/∂r_m`. The midpoints move too, which moves each `σ_m` by `-½ u_m` per
//! corner; but the two triangles beside an edge have the same cells, the same
//! `ℓ_m` and opposite normals, so those terms cancel between them and are left
//! out. A triangle's forces therefore need only its corners and their `α` and
//! `β`: no neighbour's `σ`, no adjacency. Nothing divides by a Voronoi edge's
//! length, so co-circular cells (zero-length Voronoi edges) give finite forces:
//! the one-sided derivative along the current topology. The circumcentre
//! Jacobian is the closed form of
//! `h = r0 + (b_y|a|² - a_y|b|², a_x|b|² - b_x|a|²) / D`.

use crate::cells::{Cells, CellsMut, CellsRef};
use crate::error::MeshError;
use crate::geometry::{
    AHEAD, CHUNK, PART_ALIGN, Precision, SHAPE_ROWS, STREAM_AHEAD, ShapeRow, cached, cached_shape,
    check, check_lanes, index_error, indices_below, load_shape_unchecked, pair_rooms, prefetch,
    prefetch_corners, prefetches, prefetches_streams, read_pairs, write_pairs,
};
use crate::lanes::{Lanes, Real, V2};
use crate::mesh::{Buffer, Mesh};
use crate::parallel::{self, Column, Parallel, Scatter, Serial, Split};
use crate::periodic::PeriodicBox;
use core::ops::Range;
use wide::{f32x8, f64x4};

/// Elastic moduli of the SPV energy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moduli {
    /// Area modulus `K_A`.
    pub area: f64,
    /// Perimeter modulus `K_P`.
    pub perimeter: f64,
    /// Preferred area `A_0`; it also sets the length unit of the shape index, so the
    /// preferred perimeter of cell `i` is `p0_i sqrt(A_0)`.
    pub preferred_area: f64,
}

impl Moduli {
    /// `sqrt(A_0)`: the preferred perimeter per unit of shape index.
    #[inline]
    pub fn perimeter_unit(&self) -> f64 {
        libm::sqrt(self.preferred_area)
    }
}

impl Default for Moduli {
    /// The study's `K_A = K_P = A_0 = 1`.
    fn default() -> Self {
        Self {
            area: 1.0,
            perimeter: 1.0,
            preferred_area: 1.0,
        }
    }
}

/// Total energy from measured areas and perimeters (cells in index order).
pub fn energy(cells: &CellsRef<'_>, moduli: &Moduli) -> f64 {
    let unit = moduli.perimeter_unit();
    let (a, p, p0) = (cells.area, cells.perimeter, cells.p0);
    a.iter()
        .zip(p)
        .zip(p0)
        .map(|((&a, &p), &p0)| {
            let da = a - moduli.preferred_area;
            let dp = p - p0 * unit;
            moduli.area * da * da + moduli.perimeter * dp * dp
        })
        .sum()
}

/// The forces of triangles `t0..t0 + R::N`, each corner's to `add(cell, fx, fy)`,
/// from their shape in `rows` (the block's rows of the shape cache) or, if it is
/// empty, measured afresh, and their corners' `α` and `β` from `excess`
/// ([`write_excess`]) or, if it is empty, from the cells' columns.
///
/// # Safety
///
/// Every vertex of `tri[t0..t0 + R::N]` is below the cell columns' common length
/// (`force_range` checks them); `excess` and `acc` are empty or hold every
/// cell.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn force_block<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    moduli: &Moduli,
    x: &[f64],
    y: &[f64],
    p0: &[f64],
    area: &[f64],
    perimeter: &[f64],
    rows: &[ShapeRow],
    excess: &[ShapeRow],
    t0: usize,
    unit: f64,
    (mut add, acc): (impl FnMut(u32, f64, f64), &mut [ShapeRow]),
) {
    // The block's own triangles, bounds-checked once: its lanes then index the
    // cells unchecked.
    let tri = &tri[t0..t0 + R::N];
    // SAFETY (the shape and `cell`): the caller's promise.
    let sh = if rows.is_empty() {
        unsafe { load_shape_unchecked::<R>(tri, bx, x, y) }
    } else {
        let cached = cached_shape::<R>(rows);
        // A stale block (a cache not from the latest measure) fails every test.
        #[cfg(debug_assertions)]
        {
            let fresh = unsafe { load_shape_unchecked::<R>(tri, bx, x, y) };
            let bits = |s: &crate::geometry::Shape<R>| {
                [s.a.x, s.a.y, s.b.x, s.b.y, s.aa, s.bb, s.inv_d]
                    .into_iter()
                    .chain(s.len)
                    .chain(s.sigma)
                    .flat_map(|v| {
                        let w = v.widen();
                        (0..R::N).map(move |l| w[l].to_bits())
                    })
                    .collect::<heapless::Vec<u64, 104>>()
            };
            assert!(bits(&cached) == bits(&fresh), "a stale shape cache at {t0}");
        }
        cached
    };
    let v = |l: usize, k: usize| tri[l][k] as usize;
    let cell = |col: &[f64], l: usize, k: usize| unsafe { *col.get_unchecked(v(l, k)) };
    let two_ka = R::splat(2.0 * moduli.area);
    let two_kp = R::splat(2.0 * moduli.perimeter);
    let a0 = moduli.preferred_area;
    // `unit` is 1 in the study's units, where the product is exact: same bits as P0 = p0.
    let (alpha, beta): ([R; 3], [R; 3]) = if excess.is_empty() {
        (
            core::array::from_fn(|k| two_ka * R::excess(|l| cell(area, l, k), |_| a0, 1.0)),
            core::array::from_fn(|k| {
                two_kp * R::excess(|l| cell(perimeter, l, k), |l| cell(p0, l, k), unit)
            }),
        )
    } else {
        // Cell `c`'s pair is the `c`-th 16 bytes of the rows.
        let at = excess.as_ptr().cast::<[f64; 2]>();
        // SAFETY: every vertex is below the cells' length (the caller's promise),
        // all of whose pairs `excess` holds.
        let p: [(R, R); 3] = core::array::from_fn(|k| unsafe { R::pairs(|l| at.add(v(l, k))) });
        (p.map(|q| q.0), p.map(|q| q.1))
    };
    let (a, b) = (sh.a, sh.b);
    let edge = [a, b.sub(a), V2::new(-b.x, -b.y)];
    let quarter = R::splat(0.25);
    let mut g = V2::new(R::splat(0.0), R::splat(0.0));
    let mut w = [V2::new(R::splat(0.0), R::splat(0.0)); 3];
    for m in 0..3 {
        let n = (m + 1) % 3;
        let e = edge[m].scale(sh.len[m].recip());
        let qa = quarter * (alpha[m] + alpha[n]);
        let cu = beta[m] + beta[n];
        // u_m = (-e_y, e_x), and ℓ_m u_m the edge turned a quarter.
        g = V2::new(
            (-qa).mul_add(edge[m].y, (-cu).mul_add(e.y, g.x)),
            qa.mul_add(edge[m].x, cu.mul_add(e.x, g.y)),
        );
        w[m] = e.scale(qa * sh.sigma[m]);
    }
    let (aa, bb, inv) = (sh.aa, sh.bb, sh.inv_d);
    let two = R::splat(2.0);
    let c = V2::new(
        b.y.mul_add(aa, -(a.y * bb)) * inv,
        a.x.mul_add(bb, -(b.x * aa)) * inv,
    );
    let gc = g.x.mul_add(c.x, g.y * c.y);
    let (ta, tb) = (a.scale(two), b.scale(two));
    // g · ∂c/∂a and g · ∂c/∂b, from ∂c/∂q = (∂N/∂q - c ∂D/∂q) / D.
    let g1 = V2::new(
        g.x.mul_add(ta.x * b.y, g.y.mul_add(bb - ta.x * b.x, -(gc * tb.y))) * inv,
        g.x.mul_add(ta.y * b.y - bb, (-g.y).mul_add(ta.y * b.x, gc * tb.x)) * inv,
    );
    let g2 = V2::new(
        g.y.mul_add(tb.x * a.x - aa, (-g.x).mul_add(tb.x * a.y, gc * ta.y)) * inv,
        g.x.mul_add(aa - tb.y * a.y, g.y.mul_add(tb.y * a.x, -(gc * ta.x))) * inv,
    );
    // h = r0 + c(a, b): ∂h/∂r0 = I - ∂c/∂a - ∂c/∂b.
    let f = [
        V2::new(
            g1.x + g2.x - g.x + (w[0].x - w[2].x),
            g1.y + g2.y - g.y + (w[0].y - w[2].y),
        ),
        V2::new(w[1].x - w[0].x - g1.x, w[1].y - w[0].y - g1.y),
        V2::new(w[2].x - w[1].x - g2.x, w[2].y - w[1].y - g2.y),
    ];
    if !acc.is_empty() {
        // Cell `c`'s pair is the `c`-th 16 bytes of the rows.
        let at = acc.as_mut_ptr().cast::<[f64; 2]>();
        // SAFETY: every vertex is below the cells' length (the caller's
        // promise), all of whose pairs `acc` holds.
        let (fx, fy) = (f.map(|fk| fk.x), f.map(|fk| fk.y));
        unsafe { R::add_pairs(fx, fy, |l, k| at.add(tri[l][k] as usize)) };
        return;
    }
    let f = f.map(|fk| (fk.x.widen(), fk.y.widen()));
    for (l, cells) in tri.iter().enumerate() {
        for (&c, fk) in cells.iter().zip(&f) {
            add(c, fk.0[l], fk.1[l]);
        }
    }
}

/// Triangles `range`: vector blocks of `R::N` from its start, then the scalar
/// tail; each corner's force goes to `add(cell, fx, fy)` in ascending
/// triangle order. An error, before a chunk is computed, if one of its vertices
/// is not below `cells.x.len()`; `add` may rely on its cell being below
/// `cells.x.len()`.
/// `far`: whether to prefetch the far gathers ([`prefetches`]), `streams` the
/// triangles ([`prefetches_streams`]); the same
/// forces either way, as with `rows`, the shape cache's blocks from the mesh's
/// first (or empty: every shape measured afresh), and `excess` every cell's
/// `α` and `β` (or empty: gathered from the cells' columns). `acc`: every
/// cell's force in pairs, which the corners' forces are added to in place of
/// `add` (the same order), or empty. (A room too short for every cell is not
/// used.)
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn force_range<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    moduli: &Moduli,
    cells: &CellsRef<'_>,
    (rows, excess): (&[ShapeRow], &[ShapeRow]),
    range: Range<usize>,
    (far, streams): (bool, bool),
    (mut add, acc): (impl FnMut(u32, f64, f64), &mut [ShapeRow]),
) -> Result<(), MeshError> {
    let CellsRef {
        x,
        y,
        p0,
        area,
        perimeter,
        ..
    } = *cells;
    // One length for every cell column (they are equal, `check`): a single bound
    // for the compiler to keep in a register, not five.
    let n = x.len();
    let (y, p0, area, perimeter) = (&y[..n], &p0[..n], &area[..n], &perimeter[..n]);
    let excess = if 2 * excess.len() >= n { excess } else { &[] };
    let acc: &mut [ShapeRow] = if 2 * acc.len() >= n { acc } else { &mut [] };
    // Once per call, not per block: libm's square root is a legacy-SSE `sqrtsd`,
    // which between AVX instructions stalled the kernel (perf: 60% of its time).
    let unit = moduli.perimeter_unit();
    // A cached block is the one of the same triangles.
    debug_assert!(rows.is_empty() || range.start.is_multiple_of(R::N));
    for start in (range.start..range.end).step_by(CHUNK) {
        let end = (start + CHUNK).min(range.end);
        let t = &tri[start..end];
        if !indices_below(t, n, &[], 0) {
            return Err(index_error(t, n, &[], 0, start));
        }
        let full = start + (end - start) / R::N * R::N;
        // SAFETY (both loops): the blocks' vertices were checked just above,
        // and every column cut to x's length.
        for t0 in (start..full).step_by(R::N) {
            if far {
                let cols = [x, y, p0, area, perimeter].map(<[f64]>::as_ptr);
                prefetch_corners(tri, t0 + AHEAD, R::N, cols);
            }
            if streams {
                prefetch(tri.as_ptr(), t0 + STREAM_AHEAD);
            }
            let block = match rows {
                [] => rows,
                _ => &rows[t0 / R::N * SHAPE_ROWS..],
            };
            unsafe {
                force_block::<R>(
                    tri,
                    bx,
                    moduli,
                    x,
                    y,
                    p0,
                    area,
                    perimeter,
                    block,
                    excess,
                    t0,
                    unit,
                    (&mut add, &mut *acc),
                )
            };
        }
        // The tail is in no block of the cache: measured afresh.
        let none: &[ShapeRow] = &[];
        for t in full..end {
            unsafe {
                force_block::<R::Scalar>(
                    tri,
                    bx,
                    moduli,
                    x,
                    y,
                    p0,
                    area,
                    perimeter,
                    none,
                    excess,
                    t,
                    unit,
                    (&mut add, &mut *acc),
                )
            };
        }
    }
    Ok(())
}

/// Refuses moduli the f32 kernel cannot keep accurate (a no-op for f64 lanes).
fn check_moduli<R: Real>(moduli: &Moduli) -> Result<(), MeshError> {
    if R::ROUNDING == 0.0 {
        return Ok(());
    }
    let (range, area_range) = (
        crate::limits::F32_MODULUS_RANGE,
        crate::limits::F32_AREA_RANGE,
    );
    for (what, value, range, zero) in [
        ("K_A", moduli.area, range, true),
        ("K_P", moduli.perimeter, range, true),
        ("A_0", moduli.preferred_area, area_range, false),
    ] {
        if !((range.0..=range.1).contains(&value) || zero && value == 0.0) {
            return Err(MeshError::F32Range { what, value, range });
        }
    }
    Ok(())
}

fn forces_with<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    moduli: &Moduli,
    cells: &mut CellsMut<'_>,
    shapes: &mut [ShapeRow],
) -> Result<(), MeshError> {
    check(mesh, cells, None, None)?;
    let tri = mesh.triangles();
    let (view, fx, fy) = split_forces(cells);
    let n = view.x.len();
    let (head, [excess, acc]) = pair_rooms(shapes, tri.len(), n);
    let excess = excess_lanes::<R>(excess);
    let acc: &mut [ShapeRow] = if 2 * acc.len() >= n { acc } else { &mut [] };
    let rows = cached::<R, T, C>(head, mesh, mesh.edits());
    check_lanes::<R>(bx, mesh.cells())?;
    check_moduli::<R>(moduli)?;
    let (fx, fy) = (&mut fx[..n], &mut fy[..n]);
    // The forces go to pairs where there is room (one 16-byte add per corner),
    // then to the columns: the same additions in the same order.
    if acc.is_empty() {
        fx.fill(0.0);
        fy.fill(0.0);
    }
    acc.fill(ShapeRow::default());
    write_excess(&Serial, excess, &view, moduli);
    // SAFETY (`add`): its cell is below x.len() (`force_range`), the length of the
    // columns it writes.
    let add = |c: u32, x: f64, y: f64| unsafe {
        *fx.get_unchecked_mut(c as usize) += x;
        *fy.get_unchecked_mut(c as usize) += y;
    };
    let far = (prefetches(tri.len()), prefetches_streams(tri.len()));
    let pairs = (rows, &*excess);
    let r = 0..tri.len();
    let done = force_range::<R>(tri, bx, moduli, &view, pairs, r, far, (add, acc));
    // Even after an error: the forces so far, as the columns would hold them.
    read_pairs(acc, [fx, fy]);
    done
}

/// The room for the cells' `α` and `β` ([`pair_rooms`]) if the lanes are
/// f64; none for f32 lanes, which round each term their own way.
fn excess_lanes<R: Lanes>(room: &mut [ShapeRow]) -> &mut [ShapeRow] {
    if R::ROUNDING == 0.0 { room } else { &mut [] }
}

/// Every cell's `α = 2 K_A (A - A_0)` and `β = 2 K_P (P - P0)` to `room`, as
/// the kernel's lanes compute them from the columns, the same bits, so that a
/// triangle gathers one pair per corner, not three columns: 1.5 ns off the
/// force stage at N = 1024 (docs/benchmarks.md).
fn write_excess<P: Parallel>(
    par: &P,
    room: &mut [ShapeRow],
    cells: &CellsRef<'_>,
    moduli: &Moduli,
) {
    let (two_ka, two_kp) = (2.0 * moduli.area, 2.0 * moduli.perimeter);
    let (a0, unit) = (moduli.preferred_area, moduli.perimeter_unit());
    let cols = [cells.area, cells.perimeter, cells.p0];
    // The kernel's own expression, so that the pairs are the lanes' bits.
    let excess = |v: f64, base: f64, unit: f64| <f64 as Lanes>::excess(|_| v, |_| base, unit);
    let pair = |a: f64, p: f64, q: f64| [two_ka * excess(a, a0, 1.0), two_kp * excess(p, q, unit)];
    write_pairs(par, room, cols, pair);
}

/// The inputs of the force kernel, and the force columns apart.
fn split_forces<'a>(cells: &'a mut CellsMut<'_>) -> (CellsRef<'a>, &'a mut [f64], &'a mut [f64]) {
    let Cells {
        x,
        y,
        p0,
        area,
        perimeter,
        fx,
        fy,
    } = cells;
    let view = Cells {
        x: &**x,
        y: &**y,
        p0: &**p0,
        area: &**area,
        perimeter: &**perimeter,
        fx: &[],
        fy: &[],
    };
    (view, fx, fy)
}

/// [`forces`] split into `par.parts()` ranges of triangles run at once, with the
/// same bits (see [`crate::parallel`]); serial for one part, or when a part's
/// share of `split`'s deferred list overflows. `precision` picks the kernel's
/// arithmetic: [`Precision::F64`] is [`forces`]. `shapes`: the shape cache of
/// the latest measure of these positions ([`crate::geometry`]), or `&mut []`;
/// read if its stamp matches this mesh and precision, and the same bits either
/// way. The kernel also writes the scratch columns after the blocks, where it
/// has room for them (the module notes of [`crate::geometry`]). A cache from an
/// older measure whose stamp still matches (the positions moved, the topology
/// did not, and the measure since was given no cache) gives wrong forces, as
/// areas and perimeters of other positions do.
#[allow(clippy::too_many_arguments)]
pub fn forces_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    precision: Precision,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    moduli: &Moduli,
    cells: &mut CellsMut<'_>,
    shapes: &mut [ShapeRow],
) -> Result<(), MeshError> {
    match precision {
        Precision::F64 => {
            forces_split::<f64x4, P, T, C>(par, split, mesh, bx, moduli, cells, shapes)
        }
        Precision::F32 => {
            forces_split::<f32x8, P, T, C>(par, split, mesh, bx, moduli, cells, shapes)
        }
    }
}

fn forces_split<R: Lanes, P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    moduli: &Moduli,
    cells: &mut CellsMut<'_>,
    shapes: &mut [ShapeRow],
) -> Result<(), MeshError> {
    if par.parts() <= 1 {
        return forces_with::<R, T, C>(mesh, bx, moduli, cells, shapes);
    }
    check(mesh, cells, None, None)?;
    let tri = mesh.triangles();
    let (head, [excess, _]) = pair_rooms(shapes, tri.len(), mesh.cells());
    let excess = excess_lanes::<R>(excess);
    let rows = cached::<R, T, C>(head, mesh, mesh.edits());
    check_lanes::<R>(bx, mesh.cells())?;
    check_moduli::<R>(moduli)?;
    let (first, deferred) = split.scratch(mesh)?;
    let (view, fx, fy) = split_forces(cells);
    fx.fill(0.0);
    fy.fill(0.0);
    write_excess(par, excess, &view, moduli);
    let excess = &*excess;
    let ranges = parallel::ranges(tri.len(), par.parts(), PART_ALIGN);
    let mut jobs = parallel::parts(&ranges, deferred, |_| ());
    let far = (prefetches(tri.len()), prefetches_streams(tri.len()));
    {
        let (cx, cy) = (Column::new(fx), Column::new(fy));
        par.each(&mut jobs, |job| {
            let range = job.range.clone();
            let mut s = Scatter::new(range.start, first, &cx, &cy, job.deferred);
            // SAFETY (`add`): its cell is below x.len() (`force_range`), the
            // length of `first` and of the columns `s` writes (`check`). A part
            // that finds a bad index falls back to the serial kernel, which
            // reports it.
            let checked = force_range::<R>(
                tri,
                bx,
                moduli,
                &view,
                (rows, excess),
                range,
                far,
                (|c, x, y| unsafe { s.add(c, x, y) }, &mut []),
            );
            (job.count, job.overflow) = (s.count, s.overflow || checked.is_err());
        });
    }
    if !parallel::finish(&jobs, fx, fy) {
        drop(jobs);
        split.fell_back();
        return forces_with::<R, T, C>(mesh, bx, moduli, cells, shapes);
    }
    Ok(())
}

/// Writes `fx`, `fy` = `-dE/dr` for every cell.
///
/// Needs `area` and `perimeter` from [`crate::geometry::measure`] at the same
/// positions. SIMD over four triangles; bit-identical to [`reference::forces`]. The
/// energy itself is [`energy`], a separate pass, since a dynamics step has no use
/// for it.
pub fn forces<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    moduli: &Moduli,
    cells: &mut CellsMut<'_>,
) -> Result<(), MeshError> {
    forces_with::<f64x4, T, C>(mesh, bx, moduli, cells, &mut [])
}

/// Scalar reference versions of the force kernels.
pub mod reference {
    use super::*;

    /// One triangle at a time; the definition [`super::forces`] is tested against.
    pub fn forces<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        mesh: &Mesh<T, C>,
        bx: &PeriodicBox,
        moduli: &Moduli,
        cells: &mut CellsMut<'_>,
    ) -> Result<(), MeshError> {
        forces_with::<f64, T, C>(mesh, bx, moduli, cells, &mut [])
    }

    /// One triangle at a time in f32: the definition of [`Precision::F32`]'s
    /// kernel ([`super::forces_on`]), bit for bit.
    pub fn forces_f32<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        mesh: &Mesh<T, C>,
        bx: &PeriodicBox,
        moduli: &Moduli,
        cells: &mut CellsMut<'_>,
    ) -> Result<(), MeshError> {
        forces_with::<f32, T, C>(mesh, bx, moduli, cells, &mut [])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::tests::{Scattered, scattered};
    use wide::f32x8;

    /// The prefetching force kernel gives the same corner forces in the same
    /// order, for both lane widths, over whole meshes and over parts whose
    /// prefetches run past their end (into triangles of vertices out of range)
    /// or the mesh's.
    #[test]
    fn prefetching_gives_the_same_forces() {
        const C: usize = 40;
        const T: usize = 301;
        let Scattered { x, y, tri } = scattered::<C, T>(5);
        let p0: [f64; C] = core::array::from_fn(|i| 3.5 + 0.01 * i as f64);
        let area: [f64; C] = core::array::from_fn(|i| 0.8 + 0.01 * i as f64);
        let perimeter: [f64; C] = core::array::from_fn(|i| 3.6 + 0.02 * i as f64);
        let cells = Cells {
            x: &x[..],
            y: &y[..],
            p0: &p0[..],
            area: &area[..],
            perimeter: &perimeter[..],
            fx: &[][..],
            fy: &[][..],
        };
        let bx = PeriodicBox::new(8.0, 8.0).unwrap();
        let moduli = Moduli::default();
        for range in [0..T, 0..AHEAD + 3, T - AHEAD - 9..T, 5..T - 2] {
            // Outside the range, indices the kernel must not read: only its
            // prefetches see them.
            let mut tri = tri;
            for t in (0..T).filter(|t| !range.contains(t)) {
                tri[t] = [u32::MAX; 3];
            }
            let run = |lanes: usize, far: bool| {
                let mut forces = [(0u32, 0u64, 0u64); 3 * T];
                let mut k = 0;
                let add = |c: u32, fx: f64, fy: f64| {
                    forces[k] = (c, fx.to_bits(), fy.to_bits());
                    k += 1;
                };
                let (r, m) = (range.clone(), &moduli);
                let done = match lanes {
                    4 => force_range::<f64x4>(
                        &tri,
                        &bx,
                        m,
                        &cells,
                        (&[], &[]),
                        r,
                        (far, far),
                        (add, &mut []),
                    ),
                    _ => force_range::<f32x8>(
                        &tri,
                        &bx,
                        m,
                        &cells,
                        (&[], &[]),
                        r,
                        (far, far),
                        (add, &mut []),
                    ),
                };
                assert_eq!(done, Ok(()));
                assert_eq!(k, 3 * range.len());
                forces
            };
            for lanes in [4, 8] {
                assert!(
                    run(lanes, false) == run(lanes, true),
                    "{lanes} lanes, {range:?}"
                );
            }
        }
    }
}
