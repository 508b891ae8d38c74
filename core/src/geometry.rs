//! Voronoi geometry: each cell's area and perimeter from the Delaunay triangles.
//!
//! The Voronoi edge dual to a Delaunay edge of length `ℓ` lies on the edge's
//! perpendicular bisector, between the circumcentres of the two triangles beside it.
//! Each triangle contributes the signed distance from the edge midpoint to its own
//! circumcentre, `σ = (ℓ/2) cot θ`, where `θ` is the triangle's angle opposite the edge.
//! The Voronoi edge length is the sum of the two triangles' `σ` (non-negative exactly
//! when the edge is locally Delaunay), and the cell's area is `Σ σ ℓ / 4` over its
//! edges (triangles from the cell centre to the Voronoi edge).
//!
//! So every quantity is per-triangle, from the triangle's own three vertices: no
//! circumcentre is stored, no periodic image of one is ever needed, and zero-length
//! Voronoi edges (co-circular cells) are an ordinary `σ + σ' = 0`, not a 0/0.
//!
//! Triangle `t` stores `sigma[t] = [σ_0, σ_1, σ_2]`, `σ_m` for its edge `m` (from
//! vertex `m` to `m + 1`), so that flattened, `sigma` is indexed by half-edge
//! (`3 t + m`, the mesh's numbering): a twin's σ is one load, with no index
//! arithmetic. `slack[t]` is a rigorous bound on the error of each `σ_m` against the
//! exact value for the canonical-frame coordinates the predicates use (infinite
//! when the triangle is nearly flat or spans nearly half the box). An edge whose
//! computed Voronoi length `σ + σ'` exceeds the two triangles' slacks is certainly
//! locally Delaunay, so [`crate::update`] needs the exact predicates only for the
//! rare edges within rounding of co-circular.
//!
//! # The shape cache
//!
//! The force kernel needs each triangle's edge vectors, edge lengths, `1/D` and
//! `σ`: the shape the measure computed. A measure given room for it
//! ([`shape_rows`] rows of [`ShapeRow`]) keeps them, block by block of the
//! kernel's lanes, and stamps its first row with the mesh's
//! [`Mesh::edits`], the triangles and the lanes; a force kernel given the same rows
//! reads a block's shape back instead of gathering the corners and taking three
//! square roots and a division again, if the stamp matches, and recomputes it
//! otherwise: the same bits either way. At N = 1024 this takes a quarter to a
//! third off the force kernel (criterion's kernel alone; the bench's force
//! stage); from about 10^5 cells the rows no longer stay in the
//! caches, and writing and reading them back costs more than it saves
//! ([`crate::step::StepSizes::for_cells`] gives none there; docs/benchmarks.md).
//! The stamp knows the topology, not the positions: like `sigma`, the rows
//! describe the positions they were measured at, so the force kernel must be
//! given the cache of the latest measure of these positions (or none). A
//! measure clears the stamp before anything else, even one that then fails; in
//! debug builds the force kernel checks every block it reads back against a
//! fresh measure.
//!
//! After the blocks, the same rows hold two scratch columns of pairs, two
//! cells a row, each written by the kernel that uses it, whatever the stamp.
//! The measure sums each cell's perimeter and area in the first and reads the
//! positions `(x, y)` it wrote to the second; the force kernel then writes the
//! cells' `α` and `β` to the first (f64 lanes) and sums the forces in the
//! second (a split kernel's parts keep the columns). A triangle then gathers
//! or adds one pair per corner and lane, not two or three columns
//! (docs/benchmarks.md, "The cells' α and β, and their positions, in pairs").

// Crate-level API: `load_shape` and `load_shape_unchecked` (one triangle's `Shape`,
// or four's), `contribution` (what a triangle adds to its cells, and its record)
// and `check` (the buffers fit the mesh) are shared with the force kernel and the
// update's local refresh, so that all of them measure a triangle from one
// expression tree and agree in every bit.

use crate::cells::{Cells, CellsMut};
use crate::error::MeshError;
pub use crate::lanes::ShapeRow;
use crate::lanes::{Lanes, Real, V2};
use crate::mesh::{Buffer, Mesh};
use crate::parallel::{self, Column, Parallel, Scatter, Serial, Split};
use crate::periodic::PeriodicBox;
use core::ops::Range;
use wide::{f32x8, f64x4};

/// The arithmetic of the geometry and force kernels.
///
/// Positions, the exact predicates and every per-cell sum stay f64 at either
/// precision; only each triangle's own terms change.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    /// f64 throughout, four triangles per SIMD call: the reference.
    #[default]
    F64,
    /// f32 edge vectors (taken in f64 from each triangle's first vertex, then
    /// rounded), geometry and forces, eight triangles per SIMD call. The filter's
    /// error bounds grow to match, so the mesh stays exactly Delaunay; areas
    /// and perimeters carry relative errors of about `1e-6`, forces about `1e-6` to
    /// `1e-5` of the rms force on relaxed tissues (a relaxed cell's force is a
    /// small difference of large terms). Lengths and moduli must stay where no
    /// f32 term under- or overflows ([`crate::mesh::F32_SPACING_MIN`] and the
    /// limits beside it), or the kernels return [`MeshError::F32Range`].
    F32,
}

/// Rows of the shape cache per block of triangles: `a`, `b`, `1/D`, the three
/// `ℓ_m` and the three `σ_m` (`|a|²` and `|b|²` are recomputed: the same bits).
pub(crate) const SHAPE_ROWS: usize = 11;

/// The length of a shape cache for a mesh of `triangles` at either precision
/// (see the module notes): a stamp, 11 rows per block of four, then two
/// columns of pairs, the cells' `α` and `β` and their positions, a row per two
/// cells (a periodic mesh has half as many cells as triangles).
///
/// ```
/// use confluent_core::geometry::shape_rows;
/// assert_eq!(shape_rows(2048), 1 + 11 * 512 + 2 * 512);
/// ```
pub const fn shape_rows(triangles: usize) -> usize {
    blocks_end(triangles) + 2 * triangles.div_ceil(4)
}

/// Where the shape cache's blocks end at f64's four lanes (f32's eight end
/// before): the first row of the cells' `α` and `β`.
const fn blocks_end(triangles: usize) -> usize {
    1 + SHAPE_ROWS * (triangles / 4)
}

/// `shapes` cut where its blocks end: the stamp and the blocks, then the two
/// scratch columns of pairs for `cells` cells (module notes), both empty if
/// `shapes` has no room for them, or where the kernels prefetch
/// ([`prefetches`]: their prefetches read the columns, and at N = 10^6 the
/// pairs without them made the force stage slower, 51.9 against 40.4 ns per
/// cell-step). The measure accumulates the cells'
/// perimeters and areas in the first and reads their positions from the
/// second; the force kernel writes `α` and `β` to the first and accumulates
/// the forces in the second.
pub(crate) fn pair_rooms(
    shapes: &mut [ShapeRow],
    triangles: usize,
    cells: usize,
) -> (&mut [ShapeRow], [&mut [ShapeRow]; 2]) {
    let (head, rest) = shapes.split_at_mut(blocks_end(triangles).min(shapes.len()));
    let (column, rows) = (triangles.div_ceil(4), cells.div_ceil(2));
    let fits = cells <= 2 * column && rest.len() >= 2 * column && !prefetches(triangles);
    if !fits {
        return (head, [&mut [], &mut []]);
    }
    let (first, second) = rest.split_at_mut(column);
    (head, [&mut first[..rows], &mut second[..rows]])
}

/// Copies the pairs `(a, b)` of `sums`'s rows (two cells a row) to the columns
/// `a` and `b`, as many cells as both hold.
pub(crate) fn read_pairs(sums: &[ShapeRow], [a, b]: [&mut [f64]; 2]) {
    let cells = a.len().min(b.len()).min(2 * sums.len());
    let (a, b) = (&mut a[..cells], &mut b[..cells]);
    // Whole rows in a loop without branches (the compiler unrolls and
    // vectorizes it: 3% of the step at N = 1024 went to the loop over ragged
    // chunks before); then a last half row.
    let whole = cells / 2;
    let rows = sums[..whole].iter();
    for ((row, a), b) in rows.zip(a.chunks_exact_mut(2)).zip(b.chunks_exact_mut(2)) {
        let [a0, b0, a1, b1] = row.0.map(f64::from_bits);
        (a[0], b[0], a[1], b[1]) = (a0, b0, a1, b1);
    }
    if cells % 2 == 1 {
        let row = &sums[whole].0;
        (a[cells - 1], b[cells - 1]) = (f64::from_bits(row[0]), f64::from_bits(row[1]));
    }
}

/// Writes `pair(a, b, c)` of every cell's values in the columns `cols` to
/// `room` (two cells a row, as many as the columns' common length), split into
/// `par.parts()` ranges of rows run at once.
pub(crate) fn write_pairs<P: Parallel>(
    par: &P,
    room: &mut [ShapeRow],
    cols: [&[f64]; 3],
    pair: impl Fn(f64, f64, f64) -> [f64; 2] + Sync,
) {
    if room.is_empty() {
        return;
    }
    let cells = cols.iter().map(|c| c.len()).min().unwrap_or(0);
    // Whole rows in one loop the compiler can unroll; then a last half row.
    let write = |rows: &mut [ShapeRow], first: usize| {
        let end = cells.min(first + 2 * rows.len());
        let [a, b, c] = cols.map(|col| &col[first..end]);
        let two = |k: usize| {
            let ([a0, b0], [a1, b1]) = (pair(a[k], b[k], c[k]), pair(a[k + 1], b[k + 1], c[k + 1]));
            [a0, b0, a1, b1].map(f64::to_bits)
        };
        let whole = (end - first) / 2;
        for (r, row) in rows[..whole].iter_mut().enumerate() {
            row.0 = two(2 * r);
        }
        if (end - first) % 2 == 1 {
            let [a0, b0] = pair(a[end - first - 1], b[end - first - 1], c[end - first - 1]);
            rows[whole].0[..2].copy_from_slice(&[a0.to_bits(), b0.to_bits()]);
        }
    };
    if par.parts() <= 1 {
        return write(room, 0);
    }
    let mut parts = heapless::Vec::<(usize, &mut [ShapeRow]), { parallel::MAX_PARTS }>::new();
    let mut rest = room;
    for r in parallel::ranges(rest.len(), par.parts(), 1) {
        let (mine, tail) = core::mem::take(&mut rest).split_at_mut(r.len());
        let _ = parts.push((2 * r.start, mine));
        rest = tail;
    }
    par.each(&mut parts, |(first, rows)| write(rows, *first));
}

/// Ranges of triangles a split kernel's parts start at: a multiple of every
/// lane count, so that each part's blocks are whole blocks of the cache.
pub(crate) const PART_ALIGN: usize = 8;
const _: () = assert!(PART_ALIGN.is_multiple_of(4) && PART_ALIGN.is_multiple_of(8));
const _: () = assert!(CHUNK.is_multiple_of(PART_ALIGN));

/// Whether `shapes` holds a measure of `mesh` as it is now in `precision`'s
/// lanes, which [`crate::forces::forces_on`] would read (of the positions last
/// measured with it).
pub fn holds_shapes<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    shapes: &[ShapeRow],
    mesh: &Mesh<T, C>,
    precision: Precision,
) -> bool {
    let rows = match precision {
        Precision::F64 => cached::<f64, T, C>(shapes, mesh, mesh.edits()),
        Precision::F32 => cached::<f32, T, C>(shapes, mesh, mesh.edits()),
    };
    !rows.is_empty()
}

/// Clears the cache's stamp: what a measure does first.
fn cache_clear(shapes: &mut [ShapeRow]) {
    if let Some(head) = shapes.first_mut() {
        *head = ShapeRow::default();
    }
}

/// The cache's stamp: which measure its rows hold.
fn stamp(lanes: usize, triangles: usize, edits: u32) -> ShapeRow {
    const TAG: u64 = u64::from_le_bytes(*b"shapes\0\0");
    ShapeRow([TAG, lanes as u64, triangles as u64, u64::from(edits)])
}

/// The rows after the stamp a measure of `triangles` in `R`'s lanes fills
/// (after [`cache_clear`]), if `shapes` has room for them; otherwise empty.
pub(crate) fn cache_begin<R: Lanes>(shapes: &mut [ShapeRow], triangles: usize) -> &mut [ShapeRow] {
    shapes
        .get_mut(1..1 + triangles / R::BLOCK * SHAPE_ROWS)
        .unwrap_or_default()
}

/// Stamps the rows [`cache_begin`] gave as those of `mesh` as it is now.
pub(crate) fn cache_done<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    shapes: &mut [ShapeRow],
    mesh: &Mesh<T, C>,
) {
    let triangles = mesh.triangles().len();
    if !cache_begin::<R>(shapes, triangles).is_empty() {
        shapes[0] = stamp(R::BLOCK, triangles, mesh.edits());
    }
}

/// The rows after the stamp that hold a measure of `mesh` as it was after
/// `edits`, in `R`'s lanes: empty if `shapes` holds none.
pub(crate) fn cached<'s, R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    shapes: &'s [ShapeRow],
    mesh: &Mesh<T, C>,
    edits: u32,
) -> &'s [ShapeRow] {
    let triangles = mesh.triangles().len();
    match shapes.first() {
        Some(head) if *head == stamp(R::BLOCK, triangles, edits) => shapes
            .get(1..1 + triangles / R::BLOCK * SHAPE_ROWS)
            .unwrap_or_default(),
        _ => &[],
    }
}

/// Writes shape `s` to one block's `rows`: all its lanes, or a scalar's to lane
/// `lane`.
#[inline(always)]
pub(crate) fn cache_shape<R: Lanes>(s: &Shape<R>, rows: &mut [ShapeRow], lane: usize) {
    let values = [
        s.a.x, s.a.y, s.b.x, s.b.y, s.inv_d, s.len[0], s.len[1], s.len[2], s.sigma[0], s.sigma[1],
        s.sigma[2],
    ];
    for (row, v) in rows[..SHAPE_ROWS].iter_mut().zip(values) {
        v.store(row, lane);
    }
}

/// The shape [`cache_shape`] wrote to `rows`, but `d` (NaN: the force kernel
/// does not use it).
#[inline(always)]
pub(crate) fn cached_shape<R: Lanes>(rows: &[ShapeRow]) -> Shape<R> {
    let r: &[ShapeRow; SHAPE_ROWS] = rows[..SHAPE_ROWS].try_into().unwrap();
    let v = |i: usize| R::load(&r[i]);
    let (a, b) = (V2::new(v(0), v(1)), V2::new(v(2), v(3)));
    Shape {
        a,
        b,
        // As `shape` computes them.
        aa: a.dot(a),
        bb: b.dot(b),
        d: R::splat(f64::NAN),
        inv_d: v(4),
        len: [v(5), v(6), v(7)],
        sigma: [v(8), v(9), v(10)],
    }
}

/// Shape of one triangle (or four) from its edge vectors `a = r1 - r0`, `b = r2 - r0`.
#[derive(Clone, Copy)]
pub(crate) struct Shape<R> {
    pub a: V2<R>,
    pub b: V2<R>,
    pub aa: R,
    pub bb: R,
    /// `D = 2 (a × b)`, four times the triangle's area.
    pub d: R,
    /// `1 / D`.
    pub inv_d: R,
    /// Edge lengths `ℓ_m`.
    pub len: [R; 3],
    /// Signed midpoint-to-circumcentre distances `σ_m`.
    pub sigma: [R; 3],
}

#[inline(always)]
fn shape<R: Real>(a: V2<R>, b: V2<R>) -> Shape<R> {
    let aa = a.dot(a);
    let bb = b.dot(b);
    let ab = a.dot(b);
    let e1 = b.sub(a);
    let ee = e1.dot(e1);
    let d = R::splat(2.0) * (a.x * b.y - a.y * b.x);
    let inv_d = d.recip();
    let len = [aa.sqrt(), ee.sqrt(), bb.sqrt()];
    // σ_m = ℓ_m cos θ / (2 sin θ) with the opposite angle's cosine and sine taken from
    // the dot and cross products at that vertex: σ_m = ℓ_m (dot) / D.
    let sigma = [
        len[0] * (bb - ab) * inv_d,
        len[1] * ab * inv_d,
        len[2] * (aa - ab) * inv_d,
    ];
    Shape {
        a,
        b,
        aa,
        bb,
        d,
        inv_d,
        len,
        sigma,
    }
}

/// What one triangle adds to its cells, and its stored record.
pub(crate) struct Contribution<R> {
    /// `[σ_0, σ_1, σ_2, slack]`.
    pub record: [R; 4],
    /// Perimeter added to vertex `k`.
    pub dp: [R; 3],
    /// Area added to vertex `k`.
    pub da: [R; 3],
}

/// Error bound of each `σ_m`, or infinity where the triangle must be checked exactly.
///
/// Every frame coordinate is a difference of two wrapped positions (under `L` in
/// magnitude), rounded, perhaps shifted by `±L` and rounded again: within `ε L` of
/// exact (`L` the longer box side). The error scales with the box, not the edge: a
/// triangle across the boundary has differences near `±L` before the shift, and the
/// predicates' base may be the far apex of a neighbour, which no edge of this
/// triangle bounds. (An earlier bound of `12 ε M`, `M` the longest edge, certified
/// wrong edges at `L/M` above about `10^4`; `tests::slack_covers_rounding_across_the_boundary`.)
/// The kernel's relative vectors (from vertex 0, one possible shift) are thus within
/// `0.75 ε L` per coordinate of exact, the predicates' (differences of two frame
/// coordinates) within `2 ε L`: `δ = 3 ε L` apart at most. Perturbing the edge
/// vectors by `δ` moves each `dot` by at most `4 δ M` and `D` by `8 δ M`, so
/// `σ = ℓ dot / D` moves by at most `4 δ q (1 + 2q) = 12 ε L q (1 + 2q)`,
/// `q = M²/D`. The slack used, `512 ε L q (1 + 2q)`, is over forty times that, ample
/// for the formula's own roundings (a few `ε M q (1 + 2q)`, and `M < L`).
///
/// Orientation is certain once `D` exceeds its distance to the exact `D` of the
/// canonical frame: `8 δ M` plus its own rounding, under `30 ε M L`; the threshold
/// is `256 ε M L`.
#[inline(always)]
fn slack<R: Real>(s: &Shape<R>, bx: &PeriodicBox) -> R {
    let eps = f64::EPSILON;
    let l = bx.lx().max(bx.ly());
    let m = s.len[0].max(s.len[1]).max(s.len[2]);
    let q = m * m * s.inv_d;
    // f32 lanes round each edge vector coordinate once more (by `ε₃₂ M / 2` at
    // most), which moves σ by `2 ε₃₂ M q (1 + 2q)` and `D` by `4 ε₃₂ M²`; the
    // formula's own f32 roundings add about `8.5 ε₃₂ M q + ε₃₂ M q²` (`bb - ab`
    // reaches `2 M²`) and `2 ε₃₂ M²`. `64 ε₃₂ M` covers both about five times. (512
    // would be as safe and certify eight times fewer edges:
    // `f32_slack_covers_its_roundings`.) The lengths stay where no term under- or
    // overflows ([`check_lanes`]); a non-finite σ is never certified all the same.
    let (scale, flat) = if R::ROUNDING > 0.0 {
        let e = R::splat(512.0 * eps * l) + R::splat(64.0 * R::ROUNDING) * m;
        let f = R::splat(256.0 * eps * l) + R::splat(64.0 * R::ROUNDING) * m;
        (e, f)
    } else {
        (R::splat(512.0 * eps * l), R::splat(256.0 * eps * l))
    };
    let bound = scale * q * (R::splat(1.0) + R::splat(2.0) * q);
    let inf = R::splat(f64::INFINITY);
    let bound = s.d.select_gt(flat * m, bound, inf);
    let bound = if R::ROUNDING > 0.0 {
        let sigma = s.sigma[0].abs().max(s.sigma[1].abs()).max(s.sigma[2].abs());
        // NaN and infinite σ compare false: infinite slack.
        R::splat(f32::MAX as f64).select_gt(sigma, bound, inf)
    } else {
        bound
    };
    let (a, b) = (s.a, s.b);
    let span_x = a.x.abs().max(b.x.abs()).max((b.x - a.x).abs());
    let span_y = a.y.abs().max(b.y.abs()).max((b.y - a.y).abs());
    // The spans of f32 lanes are rounded twice (the edge vectors, the difference
    // `b - a`), and the limit once: shrunk by their error, an edge the f64 check
    // would send to the exact test is never certified. (1 for f64: the same bits.)
    let shrink = 1.0 - 8.0 * R::ROUNDING;
    let limit_x = R::splat(crate::mesh::EDGE_LIMIT * shrink * bx.lx());
    let limit_y = R::splat(crate::mesh::EDGE_LIMIT * shrink * bx.ly());
    let bound = limit_x.select_gt(span_x, bound, inf);
    limit_y.select_gt(span_y, bound, inf)
}

#[inline(always)]
pub(crate) fn contribution<R: Real>(s: &Shape<R>, bx: &PeriodicBox) -> Contribution<R> {
    let quarter = R::splat(0.25);
    let w = [
        s.sigma[0] * s.len[0] * quarter,
        s.sigma[1] * s.len[1] * quarter,
        s.sigma[2] * s.len[2] * quarter,
    ];
    // Vertex k owns edges k and k + 2.
    Contribution {
        record: [s.sigma[0], s.sigma[1], s.sigma[2], slack(s, bx)],
        dp: [
            s.sigma[0] + s.sigma[2],
            s.sigma[0] + s.sigma[1],
            s.sigma[1] + s.sigma[2],
        ],
        da: [w[0] + w[2], w[0] + w[1], w[1] + w[2]],
    }
}

/// Loads triangles `t0 .. t0 + R::N` and returns their shapes.
#[inline(always)]
pub(crate) fn load_shape<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    t0: usize,
) -> Shape<R> {
    let tri = &tri[t0..t0 + R::N];
    // One check for the block (per corner, the checks' closures were not inlined).
    assert!(indices_below(tri, x.len().min(y.len()), &[], 0));
    // SAFETY: checked just above.
    unsafe { load_shape_unchecked(tri, bx, x, y) }
}

/// [`load_shape`] of `tri[..R::N]` without a bounds check per corner: the
/// kernels check each chunk of triangles first ([`indices_below`]).
///
/// # Safety
///
/// Every vertex of `tri[..R::N]` is below `x.len()` and `y.len()`.
#[inline(always)]
pub(crate) unsafe fn load_shape_unchecked<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
) -> Shape<R> {
    let tri = &tri[..R::N];
    let (lx, ly) = (bx.lx(), bx.ly());
    let (hx, hy) = (0.5 * lx, 0.5 * ly);
    // SAFETY (`corner`): the caller's promise, for every vertex of `tri`.
    let dx = |k: usize| unsafe {
        R::difference(|l| corner(x, tri, l, k), |l| corner(x, tri, l, 0), lx, hx)
    };
    let dy = |k: usize| unsafe {
        R::difference(|l| corner(y, tri, l, k), |l| corner(y, tri, l, 0), ly, hy)
    };
    shape(V2::new(dx(1), dy(1)), V2::new(dx(2), dy(2)))
}

/// [`load_shape_unchecked`] from the cells' positions in pairs ([`pair_rooms`]):
/// the same values, the same bits.
///
/// # Safety
///
/// Every vertex of `tri[..R::N]` is below `2 xy.len()`.
#[inline(always)]
unsafe fn load_shape_paired<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    xy: &[ShapeRow],
) -> Shape<R> {
    let tri = &tri[..R::N];
    let (l, half) = ([bx.lx(), bx.ly()], [0.5 * bx.lx(), 0.5 * bx.ly()]);
    // Cell `c`'s pair is the `c`-th 16 bytes of the rows.
    let at = |l: usize, k: usize| {
        xy.as_ptr()
            .cast::<[f64; 2]>()
            .wrapping_add(tri[l][k] as usize)
    };
    // SAFETY: the caller's promise.
    let d = |k: usize| unsafe { R::differences(|i| at(i, k), |i| at(i, 0), l, half) };
    let ((ax, ay), (bx, by)) = (d(1), d(2));
    shape(V2::new(ax, ay), V2::new(bx, by))
}

/// Column `c` at corner `k` of triangle `l`, unchecked (a function, not a
/// closure: the refresh then inlines it).
///
/// # Safety
///
/// `tri[l][k] < c.len()`.
#[inline(always)]
unsafe fn corner(c: &[f64], tri: &[[u32; 3]], l: usize, k: usize) -> f64 {
    unsafe { *c.get_unchecked(tri[l][k] as usize) }
}

/// Whether every vertex of `tri` is below `cells` and every half-edge of `adj`
/// below `half_edges`: what lets the kernels gather and scatter without a bounds
/// check per corner. A built mesh always passes (its build or restore checked
/// more); the kernels check each chunk of triangles just before they measure it
/// ([`CHUNK`]), so that their safety rests on the slices they are given and on
/// nothing else, at the cost of a vectorised maximum over data about to be read.
#[inline(always)]
pub(crate) fn indices_below(
    tri: &[[u32; 3]],
    cells: usize,
    adj: &[[u32; 3]],
    half_edges: usize,
) -> bool {
    let most = |a: &[[u32; 3]]| a.as_flattened().iter().fold(0u32, |m, &v| m.max(v)) as usize;
    (tri.is_empty() || most(tri) < cells) && (adj.is_empty() || most(adj) < half_edges)
}

/// Triangles the kernels check at once ([`indices_below`]): a multiple of every
/// lane count, so that the blocks of four or eight are those of an unchunked pass.
pub(crate) const CHUNK: usize = 256;

/// The error for a mesh whose triangles `tri` (from triangle `start`) fail
/// [`indices_below`].
#[cold]
pub(crate) fn index_error(
    tri: &[[u32; 3]],
    cells: usize,
    adj: &[[u32; 3]],
    half_edges: usize,
    start: usize,
) -> MeshError {
    let at = |a: &[[u32; 3]], limit| {
        a.iter()
            .position(|v| v.iter().any(|&c| c as usize >= limit))
    };
    let (what, t) = match at(tri, cells) {
        Some(t) => ("vertex index out of range", t),
        None => ("adjacency out of range", at(adj, half_edges).unwrap_or(0)),
    };
    MeshError::Invalid {
        what,
        index: (start + t) as u32,
    }
}

/// Measures triangles `t0..t0 + R::N` from the positions `x`, `y` or, if it is
/// not empty, `xy` (every cell's, in pairs), writing their records to `sigma[t - base]`
/// and `slack[t - base]` and, if `rows` is not empty, their shape to the block
/// `(t0 - base) / R::N` of `rows`, handing each corner's perimeter and area terms to
/// `add(cell, dp, da)`, in ascending triangle order, and each triangle with a σ
/// not above its slack to `suspect(t)`, ascending too.
///
/// # Safety
///
/// Every vertex of `tri[t0..t0 + R::N]` is below `x.len()` and `y.len()`, and
/// `xy` and `acc` are empty or hold every cell.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn measure_block<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    (x, y, xy): (&[f64], &[f64], &[ShapeRow]),
    t0: usize,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
    rows: &mut [ShapeRow],
    base: usize,
    (mut add, acc): (impl FnMut(u32, f64, f64), &mut [ShapeRow]),
    suspect: &mut impl FnMut(usize),
) {
    // The block's own records, bounds-checked once (as in the force kernel).
    let tri = &tri[t0..t0 + R::N];
    let block = t0 - base..t0 - base + R::N;
    let (sigma, slack) = (&mut sigma[block.clone()], &mut slack[block]);
    // SAFETY: the caller's promise.
    let shape = unsafe {
        if xy.is_empty() {
            load_shape_unchecked::<R>(tri, bx, x, y)
        } else {
            load_shape_paired::<R>(tri, bx, xy)
        }
    };
    if !rows.is_empty() {
        cache_shape(&shape, &mut rows[(t0 - base) / R::N * SHAPE_ROWS..], 0);
    }
    let c = contribution(&shape, bx);
    // What the update's scan of the records would find, from the registers: a
    // no-op `suspect` compiles this out.
    let [s0, s1, s2, st] = c.record;
    let mut suspects = !(s0.above(st) & s1.above(st) & s2.above(st)) & ((1 << R::N) - 1);
    while suspects != 0 {
        suspect(t0 + suspects.trailing_zeros() as usize);
        suspects &= suspects - 1;
    }
    let record = c.record.map(R::widen);
    for l in 0..R::N {
        sigma[l] = [record[0][l], record[1][l], record[2][l]];
        slack[l] = record[3][l];
    }
    if !acc.is_empty() {
        // Cell `c`'s pair is the `c`-th 16 bytes of the rows.
        let at = acc.as_mut_ptr().cast::<[f64; 2]>();
        // SAFETY: every vertex is below the cells' length (the caller's
        // promise), all of whose pairs `acc` holds.
        unsafe { R::add_pairs(c.dp, c.da, |l, k| at.add(tri[l][k] as usize)) };
        return;
    }
    let (dp, da) = (c.dp.map(R::widen), c.da.map(R::widen));
    for l in 0..R::N {
        for (k, &v) in tri[l].iter().enumerate() {
            add(v, dp[k][l], da[k][l]);
        }
    }
}

/// How far ahead of their blocks, in triangles, the kernels prefetch: at
/// N = 10^6, 64 hid the force kernel's latency as well as 128, and 32 less well.
pub(crate) const AHEAD: usize = 64;

/// How far ahead of their blocks, in triangles, the kernels prefetch the
/// streams indexed by triangle (the triangles, and the measure's records):
/// the hardware's stream prefetcher stops at each 4 KiB page and starts again
/// behind the kernel, and the records cross a page every 170 triangles. At
/// N = 10^6, 256 and 512 took 4-5% off the step alike (docs/benchmarks.md,
/// "Streams prefetched across pages").
pub(crate) const STREAM_AHEAD: usize = 256;

/// Whether the kernels prefetch their triangle-indexed streams
/// ([`STREAM_AHEAD`]) over a mesh of `triangles`: from 2^18 (131072 cells, the
/// first size without the shape cache), where they took 4% off the step, and
/// 7% at 262144 cells; at 65536 and 16384 cells they gained nothing.
#[inline]
pub(crate) fn prefetches_streams(triangles: usize) -> bool {
    triangles >= 1 << 18
}

/// Whether the kernels prefetch over a mesh of `triangles`: from 2^20 (about
/// 5 x 10^5 cells), between the sizes measured for the force kernel. At
/// N = 262144 and below its prefetches cost it 0-10%; at 10^6 they took 29% off
/// it (criterion) and 8-16% off the step, and the geometry kernel's a further
/// 2.5-7% (in-process A/B, measured at 10^6 only; docs/benchmarks.md).
#[inline]
pub(crate) fn prefetches(triangles: usize) -> bool {
    triangles >= 1 << 20
}

/// Asks the caches for the line holding `base[i]`. A pointer, not a slice, so
/// that a kernel can prefetch the columns its `add` holds mutably: the address
/// is only computed (`i` may be past the end), never dereferenced, and a
/// prefetch never faults. A no-op without SSE.
#[inline(always)]
pub(crate) fn prefetch<T>(base: *const T, i: usize) {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
    {
        use core::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: the intrinsic's target feature, SSE, is enabled (cfg above),
        // and a prefetch may take any address.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(i).cast()) };
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse")))]
    let _ = (base, i);
}

/// Prefetches `cols` at corners 1 and 2 of triangles `t..t + n`, those that
/// exist. Triangles are stored by their lowest cell, which is near the cells
/// being read now and is corner 0 of some of them: at 10^6, prefetching corner 0
/// too was slower, and skipping only each triangle's lowest corner (a branch per
/// corner) slower still.
#[inline(always)]
pub(crate) fn prefetch_corners<const K: usize>(
    tri: &[[u32; 3]],
    t: usize,
    n: usize,
    cols: [*const f64; K],
) {
    for v in tri.get(t..t + n).into_iter().flatten() {
        for &c in &v[1..] {
            for col in cols {
                prefetch(col, c as usize);
            }
        }
    }
}

/// Triangles `range`: vector blocks of `R::N` from its start, then the scalar
/// tail; an error, before a chunk is measured, if one of its vertices is
/// not below `x.len()`. `add` may rely on its cell being below `x.len()`.
/// `sums`: the perimeter and area columns `add` adds to, if the kernel is to
/// prefetch ([`prefetches`]) them and the positions at corners 1 and 2
/// ([`prefetch_corners`]), and `streams` whether to prefetch the
/// triangle-indexed streams ([`prefetches_streams`]); the same results either
/// way. (Pointers, unlike the force kernel's flag: `add` holds these columns.)
/// `rows`: the range's blocks of the shape cache, from its first, or empty.
/// `xy`: every cell's position in pairs ([`pair_rooms`]), or empty (then the
/// blocks read `x` and `y`). `acc`: every cell's perimeter and area in pairs,
/// which the terms are added to in place of `add`, or empty. (A room too short
/// for every cell is not used.)
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn measure_range<R: Lanes>(
    tri: &[[u32; 3]],
    bx: &PeriodicBox,
    (x, y, xy): (&[f64], &[f64], &[ShapeRow]),
    range: Range<usize>,
    (sums, streams): (Option<[*const f64; 2]>, bool),
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
    rows: &mut [ShapeRow],
    (mut add, acc): (impl FnMut(u32, f64, f64), &mut [ShapeRow]),
    mut suspect: impl FnMut(usize),
) -> Result<(), MeshError> {
    // One length for both columns (see `forces::force_range`).
    let n = x.len();
    let y = &y[..n];
    let xy = if 2 * xy.len() >= n { xy } else { &[] };
    let acc: &mut [ShapeRow] = if 2 * acc.len() >= n { acc } else { &mut [] };
    let base = range.start;
    for start in (base..range.end).step_by(CHUNK) {
        let end = (start + CHUNK).min(range.end);
        let chunk = &tri[start..end];
        if !indices_below(chunk, n, &[], 0) {
            return Err(index_error(chunk, n, &[], 0, start));
        }
        let full = start + (end - start) / R::N * R::N;
        // SAFETY (both loops): the blocks' vertices were checked just above.
        for t0 in (start..full).step_by(R::N) {
            if let Some([p, a]) = sums {
                prefetch_corners(tri, t0 + AHEAD, R::N, [x.as_ptr(), y.as_ptr(), p, a]);
            }
            if streams {
                // A block's σ take 96 bytes: two prefetches 48 apart, with the
                // next blocks', reach every line.
                let r = t0 - base + STREAM_AHEAD;
                prefetch(tri.as_ptr(), t0 + STREAM_AHEAD);
                prefetch(sigma.as_ptr(), r);
                prefetch(sigma.as_ptr(), r + 2);
                prefetch(slack.as_ptr(), r);
            }
            unsafe {
                measure_block::<R>(
                    tri,
                    bx,
                    (x, y, xy),
                    t0,
                    sigma,
                    slack,
                    rows,
                    base,
                    (&mut add, &mut *acc),
                    &mut suspect,
                )
            };
        }
        // The tail is in no block: the force kernel measures it afresh.
        for t in full..end {
            let (a, s, none) = (&mut add, &mut suspect, &mut []);
            let pos = (x, y, xy);
            let a = (a, &mut *acc);
            unsafe { measure_block::<R::Scalar>(tri, bx, pos, t, sigma, slack, none, base, a, s) };
        }
    }
    Ok(())
}

fn measure_with<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
) -> Result<(), MeshError> {
    measure_serial::<R, T, C>(mesh, bx, cells, sigma, slack, &mut [], &mut ())
}

/// Triangles a one-thread update ([`crate::update::update`]) measures before
/// it scans their suspects: 16384 triangles' records are 512 KiB, which the
/// L2 still holds when the scan reads them back (at N = 10^6 a scan of the
/// whole mesh's records after the measure took 9 ns per cell-step,
/// docs/benchmarks.md). A multiple of the kernels' blocks, so the blocks are
/// those of an unchunked pass; the same bits as one chunk.
///
/// ```
/// assert_eq!(confluent_core::geometry::SCAN_CHUNK, 16384);
/// ```
pub const SCAN_CHUNK: usize = 1 << 14;
const _: () = assert!(SCAN_CHUNK.is_multiple_of(CHUNK));

/// What a serial measure tells its caller as it goes.
pub(crate) trait Visit {
    /// Triangle `t` has a σ not above its slack (in ascending order).
    fn suspect(&mut self, t: usize);
    /// Triangles `..end` are measured: their records in `sigma` and `slack`
    /// are final (every [`SCAN_CHUNK`] triangles, and at the end). Not called
    /// after an error.
    fn measured(&mut self, end: usize, sigma: &[[f64; 3]], slack: &[f64], x: &[f64], y: &[f64]);
}

/// No suspects wanted: the kernel's test compiles out.
impl Visit for () {
    #[inline(always)]
    fn suspect(&mut self, _: usize) {}
    #[inline(always)]
    fn measured(&mut self, _: usize, _: &[[f64; 3]], _: &[f64], _: &[f64], _: &[f64]) {}
}

/// [`measure`] in one part, listing each triangle with a σ not above its slack
/// to `visit`, in ascending order, with the records of every [`SCAN_CHUNK`]
/// triangles as soon as they are measured, and filling the shape cache `shapes`
/// if it has room.
fn measure_serial<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
    shapes: &mut [ShapeRow],
    visit: &mut impl Visit,
) -> Result<(), MeshError> {
    cache_clear(shapes);
    check(mesh, cells, Some(sigma), Some(slack))?;
    check_lanes::<R>(bx, mesh.cells())?;
    let tri = mesh.triangles();
    let Cells {
        x,
        y,
        area,
        perimeter,
        ..
    } = cells;
    let (x, y) = (&**x, &**y);
    let (area, perimeter) = (&mut area[..x.len()], &mut perimeter[..x.len()]);
    // The sums go to pairs where there is room (one 16-byte add per corner),
    // then to the columns: the same additions in the same order.
    let (shapes, [acc, xy]) = pair_rooms(shapes, tri.len(), x.len());
    let acc: &mut [ShapeRow] = if 2 * acc.len() >= x.len() {
        acc
    } else {
        &mut []
    };
    // The sums start from zero where they are added up (the pairs are then
    // copied over the columns).
    if acc.is_empty() {
        area.fill(0.0);
        perimeter.fill(0.0);
    }
    acc.fill(ShapeRow::default());
    write_pairs(&Serial, xy, [x, y, y], |x, y, _| [x, y]);
    let sums = prefetches(tri.len()).then_some([perimeter.as_ptr(), area.as_ptr()]);
    let sums = (sums, prefetches_streams(tri.len()));
    // SAFETY (`add`): its cell is below x.len() (`measure_range`), the length of
    // the columns it writes.
    let mut add = |v: u32, dp: f64, da: f64| unsafe {
        *perimeter.get_unchecked_mut(v as usize) += dp;
        *area.get_unchecked_mut(v as usize) += da;
    };
    let (pos, rows) = ((x, y, &*xy), cache_begin::<R>(shapes, tri.len()));
    let mut measured = Ok(());
    for start in (0..tri.len()).step_by(SCAN_CHUNK) {
        let end = (start + SCAN_CHUNK).min(tri.len());
        // The chunk's blocks of the cache, from its first (`measure_range`).
        let rows = rows
            .get_mut(start / R::N * SHAPE_ROWS..)
            .unwrap_or_default();
        let records = (&mut sigma[start..], &mut slack[start..]);
        let sink = (&mut add, &mut *acc);
        measured = measure_range::<R>(
            tri,
            bx,
            pos,
            start..end,
            sums,
            records.0,
            records.1,
            rows,
            sink,
            |t| visit.suspect(t),
        );
        if measured.is_err() {
            break;
        }
        visit.measured(end, sigma, slack, x, y);
    }
    // Even after an error: the sums so far, as the columns would hold them.
    read_pairs(acc, [perimeter, area]);
    measured?;
    cache_done::<R, T, C>(shapes, mesh);
    Ok(())
}

/// The triangles with a σ not above their slack, as a measure listed them for
/// the update's scan (those it would stop at), ascending, one list per part the
/// measure ran in: part `p`'s at `list[p * share..]`.
pub(crate) struct Suspects {
    /// Room for each part's list.
    pub share: usize,
    /// Each part's number of suspects, or `None` if they did not fit its share
    /// (its list then holds the first of them). One entry: a serial measure,
    /// whose list is all of `list`.
    pub counts: heapless::Vec<Option<usize>, { parallel::MAX_PARTS }>,
}

/// A sink for one part's suspects: `list`, until it is full, and their count.
pub(crate) struct Listing<'a> {
    pub(crate) list: &'a mut [u32],
    pub(crate) count: usize,
}

impl Visit for Listing<'_> {
    #[inline(always)]
    fn suspect(&mut self, t: usize) {
        self.push(t);
    }
    #[inline(always)]
    fn measured(&mut self, _: usize, _: &[[f64; 3]], _: &[f64], _: &[f64], _: &[f64]) {}
}

impl Listing<'_> {
    #[inline(always)]
    fn push(&mut self, t: usize) {
        if let Some(slot) = self.list.get_mut(self.count) {
            *slot = t as u32;
        }
        self.count += 1;
    }

    /// The number listed, or `None` if they did not fit, or if there was no
    /// room at all (the kernel then skips the suspects' test: nothing listed).
    pub(crate) fn listed(&self) -> Option<usize> {
        (!self.list.is_empty() && self.count <= self.list.len()).then_some(self.count)
    }
}

/// [`measure_on`], listing in `list` the triangles of each part with a σ not
/// above their slack ([`Suspects`]): serial for one part, as `measure_on` is,
/// and if the split fell back to the serial kernel.
#[allow(clippy::too_many_arguments)]
pub(crate) fn measure_listing<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    precision: Precision,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    records: Records<'_>,
    list: &mut [u32],
) -> Result<Suspects, MeshError> {
    match precision {
        Precision::F64 => {
            measure_split::<f64x4, P, T, C>(par, split, mesh, bx, cells, records, list)
        }
        Precision::F32 => {
            measure_split::<f32x8, P, T, C>(par, split, mesh, bx, cells, records, list)
        }
    }
}

/// [`measure`] in one part at `precision`, handing `visit` the suspects and
/// the records as they are measured ([`Visit`]): what lets a serial update
/// scan each chunk's records while the caches still hold them.
pub(crate) fn measure_visiting<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    precision: Precision,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    (sigma, slack, shapes): Records<'_>,
    visit: &mut impl Visit,
) -> Result<(), MeshError> {
    match precision {
        Precision::F64 => {
            measure_serial::<f64x4, T, C>(mesh, bx, cells, sigma, slack, shapes, visit)
        }
        Precision::F32 => {
            measure_serial::<f32x8, T, C>(mesh, bx, cells, sigma, slack, shapes, visit)
        }
    }
}

/// What a measure writes besides the cells' sums: `sigma`, `slack` and the
/// shape cache.
pub(crate) type Records<'a> = (&'a mut [[f64; 3]], &'a mut [f64], &'a mut [ShapeRow]);

/// [`measure_serial`] listing every suspect in `list`: one part.
fn measure_serial_listing<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    (sigma, slack, shapes): Records<'_>,
    list: &mut [u32],
) -> Result<Suspects, MeshError> {
    let share = list.len();
    let mut sink = Listing { list, count: 0 };
    if share == 0 {
        measure_serial::<R, T, C>(mesh, bx, cells, sigma, slack, shapes, &mut ())?;
    } else {
        measure_serial::<R, T, C>(mesh, bx, cells, sigma, slack, shapes, &mut sink)?;
    }
    let mut counts = heapless::Vec::new();
    let _ = counts.push(sink.listed());
    Ok(Suspects { share, counts })
}

/// [`measure`] split into `par.parts()` ranges of triangles run at once, with the
/// same bits (see [`crate::parallel`]); serial for one part, or when a part's
/// share of `split`'s deferred list overflows. `precision` picks the kernels'
/// arithmetic: [`Precision::F64`] is [`measure`]. `shapes`: the shape cache
/// (module notes) for [`crate::forces::forces_on`], or `&mut []` for none.
#[allow(clippy::too_many_arguments)]
pub fn measure_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    precision: Precision,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
    shapes: &mut [ShapeRow],
) -> Result<(), MeshError> {
    let records = (sigma, slack, shapes);
    measure_listing(par, split, precision, mesh, bx, cells, records, &mut [])?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn measure_split<R: Lanes, P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    (sigma, slack, shapes): Records<'_>,
    list: &mut [u32],
) -> Result<Suspects, MeshError> {
    if par.parts() <= 1 {
        let records = (sigma, slack, shapes);
        return measure_serial_listing::<R, T, C>(mesh, bx, cells, records, list);
    }
    cache_clear(shapes);
    check(mesh, cells, Some(sigma), Some(slack))?;
    check_lanes::<R>(bx, mesh.cells())?;
    let (first, deferred) = split.scratch(mesh)?;
    let tri = mesh.triangles();
    let Cells {
        x,
        y,
        area,
        perimeter,
        ..
    } = cells;
    let (x, y) = (&**x, &**y);
    area.fill(0.0);
    perimeter.fill(0.0);
    let (head, [_, xy]) = pair_rooms(shapes, tri.len(), x.len());
    write_pairs(par, xy, [x, y, y], |x, y, _| [x, y]);
    let xy = &*xy;
    let ranges = parallel::ranges(tri.len(), par.parts(), PART_ALIGN);
    let share = list.len() / ranges.len();
    let (mut rest, mut rest_slack, mut rest_list) = (&mut *sigma, &mut *slack, &mut *list);
    let mut rest_rows = cache_begin::<R>(head, tri.len());
    let cache = !rest_rows.is_empty();
    let mut jobs = parallel::parts(&ranges, deferred, |r| {
        let (mine, more) = core::mem::take(&mut rest).split_at_mut(r.len());
        let (mine_slack, more_slack) = core::mem::take(&mut rest_slack).split_at_mut(r.len());
        let (mine_list, more_list) = core::mem::take(&mut rest_list).split_at_mut(share);
        // Each part's whole blocks (its start is one's, `PART_ALIGN`).
        let blocks = if cache { r.len() / R::N } else { 0 };
        let (mine_rows, more_rows) =
            core::mem::take(&mut rest_rows).split_at_mut(blocks * SHAPE_ROWS);
        (rest, rest_slack, rest_list, rest_rows) = (more, more_slack, more_list, more_rows);
        let sink = Listing {
            list: mine_list,
            count: 0,
        };
        (mine, mine_slack, sink, mine_rows)
    });
    {
        let (pc, ac) = (Column::new(perimeter), Column::new(area));
        let (far, streams) = (prefetches(tri.len()), prefetches_streams(tri.len()));
        par.each(&mut jobs, |job| {
            // Made in the job: the closure must be `Sync`, a pointer is not.
            let sums = (far.then_some([pc.as_ptr(), ac.as_ptr()]), streams);
            let range = job.range.clone();
            let (sig, sl, sink, rows) = &mut job.extra;
            let mut s = Scatter::new(range.start, first, &pc, &ac, job.deferred);
            // SAFETY (`add`): its cell is below x.len() (`measure_range`), the
            // length of `first` and of the columns `s` writes (`check`). A part
            // that finds a bad index falls back to the serial kernel, which
            // reports it.
            let add = |v, dp, da| unsafe { s.add(v, dp, da) };
            // Without room for a list, the kernel skips the suspects' test.
            let checked = if share == 0 {
                let add = (add, &mut [][..]);
                measure_range::<R>(tri, bx, (x, y, xy), range, sums, sig, sl, rows, add, |_| {})
            } else {
                let push = |t| sink.push(t);
                let add = (add, &mut [][..]);
                measure_range::<R>(tri, bx, (x, y, xy), range, sums, sig, sl, rows, add, push)
            };
            (job.count, job.overflow) = (s.count, s.overflow || checked.is_err());
        });
    }
    if !parallel::finish(&jobs, perimeter, area) {
        drop(jobs);
        split.fell_back();
        let records = (sigma, slack, shapes);
        return measure_serial_listing::<R, T, C>(mesh, bx, cells, records, list);
    }
    let counts = jobs.iter().map(|j| j.extra.2.listed()).collect();
    drop(jobs);
    cache_done::<R, T, C>(shapes, mesh);
    Ok(Suspects { share, counts })
}

/// Refuses lengths the f32 kernels cannot keep accurate (`R` f32 lanes only; a
/// no-op for f64, which [`check`]'s mesh has already passed the exact
/// predicates' wider range for).
pub(crate) fn check_lanes<R: Real>(bx: &PeriodicBox, cells: usize) -> Result<(), MeshError> {
    if R::ROUNDING == 0.0 {
        return Ok(());
    }
    use crate::limits::{F32_SIDE_MAX, F32_SPACING_MAX, F32_SPACING_MIN};
    let spacing = libm::sqrt(bx.lx() / cells as f64) * libm::sqrt(bx.ly());
    let range = (F32_SPACING_MIN, F32_SPACING_MAX);
    if !(range.0..=range.1).contains(&spacing) {
        let what = "mean cell spacing";
        return Err(MeshError::F32Range {
            what,
            value: spacing,
            range,
        });
    }
    let side = bx.lx().max(bx.ly());
    if side > F32_SIDE_MAX {
        let range = (0.0, F32_SIDE_MAX);
        return Err(MeshError::F32Range {
            what: "box side",
            value: side,
            range,
        });
    }
    Ok(())
}

/// The cells and records fit the mesh; `slack` is checked when given (the force
/// kernel reads `sigma` alone).
pub(crate) fn check<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    cells: &CellsMut<'_>,
    sigma: Option<&[[f64; 3]]>,
    slack: Option<&[f64]>,
) -> Result<(), MeshError> {
    mesh.check_built()?;
    let n = cells.len()?;
    if n != mesh.cells() {
        return Err(MeshError::BufferLength {
            buffer: "cells",
            expected: mesh.cells(),
            found: n,
        });
    }
    for (buffer, found) in [
        ("sigma", sigma.map(<[_]>::len)),
        ("slack", slack.map(<[f64]>::len)),
    ] {
        match found {
            Some(found) if found != mesh.triangles().len() => {
                return Err(MeshError::BufferLength {
                    buffer,
                    expected: mesh.triangles().len(),
                    found,
                });
            }
            _ => {}
        }
    }
    Ok(())
}

/// Computes every cell's Voronoi `area` and `perimeter` from its position, and the
/// per-triangle records `sigma` and `slack` (see the module notes; each as long as
/// the mesh has triangles, `2N`) that the force kernel and [`crate::update`] read.
///
/// SIMD over four triangles at a time; bit-identical to [`reference::measure`].
/// The mesh must be Delaunay for these positions (call `repair` first after a move).
pub fn measure<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
) -> Result<(), MeshError> {
    measure_with::<f64x4, T, C>(mesh, bx, cells, sigma, slack)
}

/// Scalar reference versions of the geometry kernels.
pub mod reference {
    use super::*;

    /// One triangle at a time; the definition [`super::measure`] is tested against.
    pub fn measure<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        mesh: &Mesh<T, C>,
        bx: &PeriodicBox,
        cells: &mut CellsMut<'_>,
        sigma: &mut [[f64; 3]],
        slack: &mut [f64],
    ) -> Result<(), MeshError> {
        measure_with::<f64, T, C>(mesh, bx, cells, sigma, slack)
    }

    /// One triangle at a time in f32: the definition of [`Precision::F32`]'s
    /// kernels ([`super::measure_on`]), bit for bit.
    pub fn measure_f32<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        mesh: &Mesh<T, C>,
        bx: &PeriodicBox,
        cells: &mut CellsMut<'_>,
        sigma: &mut [[f64; 3]],
        slack: &mut [f64],
    ) -> Result<(), MeshError> {
        measure_with::<f32, T, C>(mesh, bx, cells, sigma, slack)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mesh::edge_flips;

    /// A small deterministic generator (the tests of core have no dependencies).
    pub(crate) struct Lcg(pub(crate) u64);
    impl Lcg {
        pub(crate) fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Cells scattered over an 8 x 8 box, and triangles of three distinct random
    /// corners: inputs for a kernel compared with itself.
    pub(crate) struct Scattered<const C: usize, const T: usize> {
        pub x: [f64; C],
        pub y: [f64; C],
        pub tri: [[u32; 3]; T],
    }

    pub(crate) fn scattered<const C: usize, const T: usize>(seed: u64) -> Scattered<C, T> {
        let mut rng = Lcg(seed);
        let mut pick = |n: usize| ((rng.uniform() * n as f64) as u32).min(n as u32 - 1);
        let x = core::array::from_fn(|_| 8.0 * f64::from(pick(1 << 20)) / (1 << 20) as f64);
        let y = core::array::from_fn(|_| 8.0 * f64::from(pick(1 << 20)) / (1 << 20) as f64);
        let tri = core::array::from_fn(|_| {
            let a = pick(C);
            let b = (a + 1 + pick(C - 1)) % C as u32;
            let c = (b + 1 + pick(C - 2)) % C as u32;
            [a, b, if c == a { (c + 1) % C as u32 } else { c }]
        });
        Scattered { x, y, tri }
    }

    /// The prefetching geometry kernel gives the same records and the same
    /// perimeter and area terms in the same order, for both lane widths, over
    /// whole meshes and over parts whose prefetches run past their end (into
    /// triangles of vertices out of range) or the mesh's; and either lists as
    /// suspects exactly the triangles of its records with a σ not above the
    /// slack, ascending (most of these random triangles, not all).
    #[test]
    fn prefetching_gives_the_same_geometry() {
        const C: usize = 40;
        const T: usize = 301;
        let Scattered { x, y, tri } = scattered::<C, T>(9);
        let bx = PeriodicBox::new(8.0, 8.0).unwrap();
        let (p, a) = ([0.0; C], [0.0; C]);
        for range in [0..T, 0..AHEAD + 3, T - AHEAD - 9..T, 5..T - 2] {
            // Outside the range, vertices the kernel must not read: only its
            // prefetches see them.
            let mut tri = tri;
            for t in (0..T).filter(|t| !range.contains(t)) {
                tri[t] = [u32::MAX; 3];
            }
            // The positions in pairs, as a measure writes them.
            let mut xy = [ShapeRow::default(); C / 2];
            write_pairs(&Serial, &mut xy, [&x[..], &y[..], &y[..]], |x, y, _| [x, y]);
            // `paired`: the positions read from pairs and the sums added in
            // pairs, in place of the columns and `add`.
            let run = |lanes: usize, far: bool, paired: bool| {
                let pos = (&x[..], &y[..], if paired { &xy[..] } else { &[] });
                let mut acc = [ShapeRow::default(); C / 2];
                let mut terms = [(0u32, 0u64, 0u64); 3 * T];
                let (mut sigma, mut slack) = ([[0.0; 3]; T], [0.0; T]);
                let (mut k, mut suspects, mut listed) = (0, [0usize; T], 0);
                let add = |c: u32, dp: f64, da: f64| {
                    terms[k] = (c, dp.to_bits(), da.to_bits());
                    k += 1;
                };
                let suspect = |t: usize| {
                    suspects[listed] = t;
                    listed += 1;
                };
                let (r, sums) = (
                    range.clone(),
                    (far.then_some([p.as_ptr(), a.as_ptr()]), far),
                );
                let (sig, sl) = (&mut sigma[range.clone()], &mut slack[range.clone()]);
                let rows: &mut [ShapeRow] = &mut [];
                let add = (add, if paired { &mut acc[..] } else { &mut [] });
                let done = match lanes {
                    4 => {
                        measure_range::<f64x4>(&tri, &bx, pos, r, sums, sig, sl, rows, add, suspect)
                    }
                    _ => {
                        measure_range::<f32x8>(&tri, &bx, pos, r, sums, sig, sl, rows, add, suspect)
                    }
                };
                assert_eq!(done, Ok(()));
                assert_eq!(k, if paired { 0 } else { 3 * range.len() });
                // Each cell's sums: the pairs, or `add`'s terms added in order.
                let (mut perimeter, mut area) = ([0.0; C], [0.0; C]);
                for &(c, dp, da) in &terms[..k] {
                    perimeter[c as usize] += f64::from_bits(dp);
                    area[c as usize] += f64::from_bits(da);
                }
                if paired {
                    read_pairs(&acc, [&mut perimeter, &mut area]);
                }
                let sums = (perimeter.map(f64::to_bits), area.map(f64::to_bits));
                let mut expected = range
                    .clone()
                    .filter(|&t| !sigma[t].iter().all(|&s| s > slack[t]));
                assert!(
                    suspects[..listed].iter().copied().eq(&mut expected),
                    "{lanes} lanes, {range:?}: suspects"
                );
                assert!(0 < listed && listed < range.len(), "{listed} suspects");
                let bits = sigma.map(|r| r.map(f64::to_bits));
                (terms, sums, bits, slack.map(f64::to_bits))
            };
            for lanes in [4, 8] {
                let columns = run(lanes, false, false);
                assert!(
                    columns == run(lanes, true, false),
                    "{lanes} lanes, {range:?}"
                );
                let (_, sums, records, slack) = run(lanes, false, true);
                assert!(
                    (sums, records, slack) == (columns.1, columns.2, columns.3),
                    "{lanes} lanes, {range:?}: in pairs"
                );
            }
        }
    }

    #[test]
    fn indices_are_checked_before_the_unchecked_gathers() {
        let tri = [[0u32, 1, 2], [2, 1, 3], [3, 1, 0]];
        let adj = [[3u32, 7, 8], [0, 5, 4], [2, 1, 6]];
        assert!(indices_below(&tri, 4, &adj, 9));
        assert!(!indices_below(&tri, 3, &[], 0));
        let invalid = |what, index| MeshError::Invalid { what, index };
        // A vertex equal to the number of cells, in triangle 1 of a chunk from 10.
        assert_eq!(
            index_error(&tri, 3, &adj, 9, 10),
            invalid("vertex index out of range", 11)
        );
        let mut bad = adj;
        bad[2][1] = 9;
        assert!(!indices_below(&tri, 4, &bad, 9));
        assert_eq!(
            index_error(&tri, 4, &bad, 9, 0),
            invalid("adjacency out of range", 2)
        );
        assert!(indices_below(&[], 0, &[], 0));
        // The kernel refuses such triangles with its error, before measuring.
        let (x, y) = ([0.5, 1.5, 0.5, 1.5], [0.5, 0.5, 1.5, 1.5]);
        let bx = PeriodicBox::new(2.0, 2.0).unwrap();
        let (mut sigma, mut slack) = ([[0.0; 3]; 3], [0.0; 3]);
        let mut calls = 0;
        let r = measure_range::<f64>(
            &tri,
            &bx,
            (&x[..3], &y[..3], &[]),
            0..3,
            (None, false),
            &mut sigma,
            &mut slack,
            &mut [],
            (|_, _, _| calls += 1, &mut []),
            |_| {},
        );
        assert_eq!(
            (r, calls),
            (Err(invalid("vertex index out of range", 1)), 0)
        );
        let (sig, sl) = (&mut sigma, &mut slack);
        let add = |_, _, _| calls += 1;
        let r = measure_range::<f64>(
            &tri,
            &bx,
            (&x, &y, &[]),
            0..3,
            (None, false),
            sig,
            sl,
            &mut [],
            (add, &mut []),
            |_| {},
        );
        assert_eq!((r, calls), (Ok(()), 9));
    }

    /// Nearly co-circular quadrilaterals straddling a corner of a box 2^20 wide (a
    /// mesh of 10^12 cells of spacing 1): a coordinate difference across the boundary
    /// is rounded near `±L` before its shift, an error of `ε L / 2`, far above the
    /// edges' `ε M`. The filter must never certify an edge that the exact predicate
    /// flips, and must still certify most.
    #[test]
    fn slack_covers_rounding_across_the_boundary() {
        for l in [32.0, (1u64 << 20) as f64] {
            let (certified, wrong) = certify_near_circles::<f64>(l, 20000, -3.0);
            assert_eq!(wrong, 0, "L = {l}: certified {certified}");
            // Above the slack: from eta ~ 1e-11 at L = 32, ~ 1e-6 at 2^20.
            assert!(certified > 2500, "L = {l}: certified {certified}");
        }
    }

    /// The same for the f32 kernels, whose roundings (`ε₃₂ M`, far above `ε L`
    /// at both sizes) the slack must cover too; the vector lanes give the scalar
    /// lanes' records bit for bit.
    #[test]
    fn f32_slack_covers_its_roundings() {
        for l in [32.0, (1u64 << 20) as f64] {
            let (certified, wrong) = certify_near_circles::<f32>(l, 20000, -1.0);
            assert_eq!(wrong, 0, "L = {l}: certified {certified}");
            // Above the slack: from eta ~ 1e-4.
            assert!(certified > 2500, "L = {l}: certified {certified}");
        }
        // Lengths of 2^43, outside the kernels' range (`check_lanes` refuses them):
        // σ overflows, and an infinite σ must never be certified.
        let (certified, wrong) = certify_scaled::<f32>(32.0, 4000, -1.0, 2f64.powi(43));
        assert_eq!(wrong, 0, "at 2^43: certified {certified}");
    }

    /// The f32 kernels refuse the lengths where their terms would under- or
    /// overflow, and accept the study's.
    #[test]
    fn f32_lengths_out_of_range_are_refused() {
        let bx = |l: f64| PeriodicBox::new(l, l).unwrap();
        assert!(check_lanes::<f32>(&bx(32.0), 1024).is_ok());
        assert!(check_lanes::<f64>(&bx(1e-20), 1024).is_ok());
        for (l, n) in [(32e-4, 1024), (32e4, 1024), (2e6, 4_000_000)] {
            let e = check_lanes::<f32x8>(&bx(l), n).unwrap_err();
            assert!(matches!(e, MeshError::F32Range { .. }), "{l}: {e}");
        }
    }

    /// Certifications by the filter, and wrong ones, over `trials` quadrilaterals
    /// whose fourth corner is off the circle by up to `10^top` (log-uniform from
    /// `10^(top - 9)`).
    fn certify_near_circles<R: Lanes>(l: f64, trials: usize, top: f64) -> (usize, usize) {
        certify_scaled::<R>(l, trials, top, 1.0)
    }

    /// [`certify_near_circles`] with every length times `scale`.
    fn certify_scaled<R: Lanes>(l: f64, trials: usize, top: f64, scale: f64) -> (usize, usize) {
        let l = l * scale;
        let bx = PeriodicBox::new(l, l).unwrap();
        let mut rng = Lcg(7);
        let (mut certified, mut wrong) = (0, 0);
        for _ in 0..trials {
            // Corners a, d, b, c counter-clockwise on a circle: edge a -> b, c on its
            // left, d on its right, d pushed off the circle by a relative eta.
            let mut angle = 2.0 * core::f64::consts::PI * rng.uniform();
            let mut gaps = [0.0; 4];
            for g in gaps.iter_mut() {
                *g = 0.3 + rng.uniform();
            }
            let total: f64 = gaps.iter().sum();
            let (cx, cy, r) = (
                rng.uniform() - 0.5,
                rng.uniform() - 0.5,
                0.5 + rng.uniform(),
            );
            let eta = (2.0 * rng.uniform() - 1.0) * 10f64.powf(top - 9.0 + 9.0 * rng.uniform());
            let mut corner = [(0.0, 0.0); 4];
            for (k, g) in gaps.iter().enumerate() {
                let radius = if k == 1 { r * (1.0 + eta) } else { r };
                corner[k] = (
                    scale * (cx + radius * libm::cos(angle)),
                    scale * (cy + radius * libm::sin(angle)),
                );
                angle += 2.0 * core::f64::consts::PI * g / total;
            }
            // Cell numbers in random order, so that every corner is sometimes the base.
            let mut cell = [0u32, 1, 2, 3];
            for k in (1..4).rev() {
                let j = (rng.uniform() * (k + 1) as f64) as usize;
                cell.swap(k, j);
            }
            let [a, d, b, c] = cell;
            let (mut x, mut y) = ([0.0; 4], [0.0; 4]);
            for (k, p) in corner.iter().enumerate() {
                x[cell[k] as usize] = p.0.rem_euclid(l);
                y[cell[k] as usize] = p.1.rem_euclid(l);
            }
            let tri = [[a, b, c], [b, a, d]];
            let record = |t: usize| {
                let r = contribution(&load_shape::<R>(&tri, &bx, &x, &y, t), &bx).record;
                r.map(|v| v.widen()[0])
            };
            let (rt, ru) = (record(0), record(1));
            if rt[0] + ru[0] > rt[3] + ru[3] {
                certified += 1;
                if edge_flips(&bx, &x, &y, [a, b, c, d]) {
                    wrong += 1;
                }
            }
        }
        (certified, wrong)
    }
}
