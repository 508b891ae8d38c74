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
// `oriented` (the exact test of a triangle), its Lawson driver (`Mesh::lawson`) and
// the walk around a cell.

use crate::cells::{Cells, CellsMut};
use crate::error::MeshError;
use crate::geometry::{
    self, Listing, PART_ALIGN, Precision, SHAPE_ROWS, ShapeRow, Suspects, Visit, cache_shape,
    contribution, load_shape,
};
use crate::lanes::Lanes;
use crate::mesh::{Buffer, Mesh, RepairReport, oriented};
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
/// `perimeter` and the per-triangle records `sigma` and `slack`.
///
/// Errors as [`Mesh::repair`]: on [`MeshError::Inverted`] the caller mends the
/// mesh ([`Mesh::recover`]) or rebuilds it, then calls `update` again. The mesh is unchanged, or, when a flip would
/// have made an edge spanning half the box, left unbuilt. `stack` is scratch of any
/// length (`3 * cells` never overflows in practice; its back half holds, until
/// the flips, the triangles the geometry kernel lists for the scan, about a
/// third of them, and a shorter one scans every record instead).
// Out of line: inlined into the step's mesh stage it split its flip refresh out
// and cost 3 instructions more per cell-step (callgrind).
#[inline(never)]
pub fn update<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &mut Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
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
        slack,
        &mut [],
        stack,
    )
}

/// [`update`] with its measures split into `par.parts()` ranges of triangles run at
/// once ([`geometry::measure_on`]), and the scan of the suspects each part listed
/// split the same way (`candidates_on`): the same mesh and bits. The certification of the uncertain
/// edges and the flips stay serial; they are a small part of the update.
/// `precision` picks the geometry kernels' arithmetic (the mesh is the same).
/// `shapes`: the shape cache ([`crate::geometry`]) for [`crate::forces::forces_on`]
/// to read, or `&mut []`.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
pub fn update_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    split: &mut Split<'_>,
    precision: Precision,
    mesh: &mut Mesh<T, C>,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    sigma: &mut [[f64; 3]],
    slack: &mut [f64],
    shapes: &mut [ShapeRow],
    stack: &mut [u32],
) -> Result<RepairReport, MeshError> {
    check_positions_on(par, mesh, bx, cells.x, cells.y)?;
    // The scan's candidates take the first half of `stack`, the Lawson driver the
    // rest; until the flips, that rest holds the measure's suspects, a share
    // for each of its parts.
    let half = stack.len() / 2;
    let records = (&mut *sigma, &mut *slack, &mut *shapes);
    let measured = if par.parts() <= 1 {
        // One part: the scan runs inside the measure, a chunk at a time.
        let (candidates, list) = stack.split_at_mut(half);
        let mut scan = Interleaved::new(mesh, bx, list, candidates);
        geometry::measure_visiting(precision, mesh, bx, cells, records, &mut scan)?;
        Measured::Scanned(scan.finish())
    } else {
        let list = &mut stack[half..];
        let listed =
            geometry::measure_listing(par, split, precision, mesh, bx, cells, records, list)?;
        Measured::Listed(listed)
    };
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
    // The suspects the measure listed (or, where a part's list overflowed, that
    // part's records) check the triangles of non-finite slack exactly and list
    // the candidate edges (`candidates_in`), in the measure's parts; a
    // one-thread measure has scanned them already.
    let (candidates, stack) = stack.split_at_mut(half);
    let (tri, adj) = (mesh.triangles(), mesh.adjacency());
    let check = |t: usize| oriented(bx, x, y, tri[t]);
    let every = |candidates: &mut [u32]| {
        candidates_in(sigma, slack, adj, 0..sigma.len(), candidates, &check)
    };
    let scan = match measured {
        Measured::Scanned(Some(scan)) => scan,
        // The suspects overflowed their list: every record is scanned.
        Measured::Scanned(None) => every(candidates),
        Measured::Listed(suspects) => {
            let listed = Listed {
                list: stack,
                suspects: &suspects,
            };
            match (suspects.counts.len(), listed.part(0)) {
                (1, Some(list)) => candidates_listed(sigma, slack, adj, list, candidates, &check),
                // A split measure that fell back to serial (counted there):
                // the scan of its list is serial too.
                (1, None) => every(candidates),
                _ => candidates_on(par, sigma, slack, adj, &listed, candidates, &check)
                    .unwrap_or_else(|| {
                        split.fell_back();
                        every(candidates)
                    }),
            }
        }
    };
    if let Some(triangle) = scan.inverted {
        return Err(MeshError::Inverted { triangle });
    }
    report.exact_tests += scan.tested;
    let (count, complete) = (scan.count, scan.complete);
    // The rest of the candidates' buffer lists the triangles the flips rewrite,
    // for the refresh.
    let (candidates, rewritten) = candidates.split_at_mut(count);
    let mut marked = Marked {
        list: rewritten,
        count: 0,
    };
    candidates.sort_unstable();
    let all = (0..3 * mesh.triangles().len() as u32).filter(|_| !complete);
    let mut lawson = mesh.lawson(bx, x, y, stack);
    let mut last = u32::MAX;
    for h in candidates.iter().copied().filter(|_| complete).chain(all) {
        let (t, m) = (h / 3, (h % 3) as usize);
        let twin = lawson.twin(h);
        // A slot rewritten by a flip since detection had its edges tested by that
        // flip's cascade; so had an edge whose lower side moved.
        if h == last
            || h > twin
            || slack[t as usize].is_nan()
            || certain(sigma[t as usize][m], slack[t as usize], sigma, slack, twin)
        {
            continue;
        }
        last = h;
        report.exact_tests += 1;
        lawson.legalize(h, |t, u| {
            slack[t as usize] = f64::NAN;
            slack[u as usize] = f64::NAN;
            marked.push(t);
            marked.push(u);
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
    // A list that overflowed its room (the candidates filled the buffer) means
    // a full measure, as many flips do.
    // The shape cache the measure filled (stamped before the flips), if any.
    let rows = match precision {
        Precision::F64 => geometry::cached::<f64, T, C>(shapes, mesh, before).len(),
        Precision::F32 => geometry::cached::<f32, T, C>(shapes, mesh, before).len(),
    };
    let refreshed = !overflow
        && few
        && marked.list().is_some_and(|list| {
            let records = (
                &mut *sigma,
                &mut *slack,
                shapes.get_mut(1..1 + rows).unwrap_or_default(),
            );
            match precision {
                Precision::F64 => {
                    refresh::<f64, T, C>(mesh, bx, x, y, records, area, perimeter, first, list)
                }
                Precision::F32 => {
                    refresh::<f32, T, C>(mesh, bx, x, y, records, area, perimeter, first, list)
                }
            }
        });
    if refreshed {
        // Stamped only if kept: a serial update through a sized split must leave
        // its lowest triangles stale, not marked current.
        if kept {
            split.set_current(mesh);
        }
        if rows > 0 {
            match precision {
                Precision::F64 => geometry::cache_done::<f64, T, C>(shapes, mesh),
                Precision::F32 => geometry::cache_done::<f32, T, C>(shapes, mesh),
            }
        }
    } else {
        let records = (&mut *sigma, &mut *slack, &mut *shapes);
        geometry::measure_listing(par, split, precision, mesh, bx, cells, records, &mut [])?;
    }
    Ok(report)
}

/// `Mesh::check_positions` with its scan of the positions split into
/// `par.parts()` ranges of cells: the error of the lowest bad cell, as the serial
/// scan returns it (serial for one part, or if the host's pool skipped a job).
fn check_positions_on<P: Parallel, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    par: &P,
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
) -> Result<(), MeshError> {
    if par.parts() <= 1 {
        return mesh.check_positions(bx, x, y);
    }
    mesh.check_sizes(bx, x, y)?;
    let mut jobs = heapless::Vec::<_, { parallel::MAX_PARTS }>::new();
    for r in parallel::ranges(x.len(), par.parts(), 4) {
        let _ = jobs.push((r, None));
    }
    par.each(&mut jobs, |(r, found)| {
        let (xs, ys) = (&x[r.clone()], &y[r.clone()]);
        *found = Some(
            crate::mesh::check_positions(bx, xs, ys).map_err(|e| match e {
                MeshError::NonFinite { cell } => MeshError::NonFinite {
                    cell: cell + r.start as u32,
                },
                MeshError::OutsideBox { cell } => MeshError::OutsideBox {
                    cell: cell + r.start as u32,
                },
                e => e,
            }),
        );
    });
    if jobs.iter().any(|j| j.1.is_none()) {
        return mesh.check_positions(bx, x, y);
    }
    jobs.iter().try_for_each(|j| j.1.unwrap_or(Ok(())))
}

/// The triangles a flip rewrote, in the order of the flips, until `list` is full.
struct Marked<'a> {
    list: &'a mut [u32],
    count: usize,
}

impl Marked<'_> {
    #[inline]
    fn push(&mut self, t: u32) {
        if let Some(slot) = self.list.get_mut(self.count) {
            *slot = t;
        }
        self.count += 1;
    }

    /// Every rewritten triangle (some twice), or `None` if they did not fit.
    fn list(&self) -> Option<&[u32]> {
        self.list.get(..self.count)
    }
}

/// What the scan of the records found ([`candidates_in`]).
#[derive(Clone, Copy)]
struct Scan {
    /// Candidates written.
    count: usize,
    /// Whether the output held every candidate.
    complete: bool,
    /// Triangles of non-finite slack tested exactly.
    tested: u32,
    /// The first of them found inverted (or with an edge its minimum images cannot
    /// close): the scan stopped there.
    inverted: Option<u32>,
}

impl Scan {
    /// Nothing scanned yet.
    const EMPTY: Scan = Scan {
        count: 0,
        complete: true,
        tested: 0,
        inverted: None,
    };
}

/// The scan of the records of `triangles` (ascending) before any flip, in one
/// pass over their own records, sequentially: every triangle of a range, or the
/// suspects the measure listed (all of a split measure's that fell back to one
/// part, or one part's of a split one; a one-thread update scans its own in
/// chunks as the measure goes, [`Interleaved`]), those of a σ not above their
/// slack (the others it would skip).
///
/// Triangles of non-finite slack (nearly flat, inverted, or with an edge near the
/// length limit) go to `check`, the exact test: checking them makes every
/// triangle's minimum images consistent before any flip, which the Lawson driver
/// relies on to place a quadrilateral's far apex. The edges the filter cannot
/// certify go to `out`, until it is full. An edge whose two σ both exceed their
/// triangles' slacks is certain (the sum exceeds the sum), so every uncertain edge
/// has a side whose σ is within its slack: only there is the twin's record
/// gathered, and the edge listed unless the two records certify it ([`certain`]).
/// The update tests each listed edge again as the flips before it left it; an
/// edge certain here that a flip later rewrote was tested by that flip's cascade.
#[inline(always)]
fn candidates_in(
    sigma: &[[f64; 3]],
    slack: &[f64],
    adj: &[[u32; 3]],
    triangles: impl Iterator<Item = usize>,
    out: &mut [u32],
    check: &impl Fn(usize) -> bool,
) -> Scan {
    let mut scan = Scan::EMPTY;
    // Columns of one length: one bound for both.
    let slack = &slack[..sigma.len()];
    for t in triangles {
        // By reference: a copy of the record went through the stack.
        let (rt, st) = (&sigma[t], slack[t]);
        if rt[0] > st && rt[1] > st && rt[2] > st {
            continue;
        }
        if !scan.oriented(t, st, check) {
            return scan;
        }
        scan.edges(t, (sigma, slack, adj), out);
    }
    scan
}

impl Scan {
    /// Whether triangle `t`, of slack `st`, is positively oriented: certainly if
    /// its slack is finite, else by `check`, the exact test (counted). A
    /// triangle found inverted is recorded, and the scan stops there.
    #[inline(always)]
    fn oriented(&mut self, t: usize, st: f64, check: impl FnOnce(usize) -> bool) -> bool {
        if st.is_finite() {
            return true;
        }
        self.tested += 1;
        let ok = check(t);
        if !ok {
            self.inverted = Some(t as u32);
        }
        ok
    }

    /// Lists to `out` the edges of triangle `t` whose σ is not above its slack
    /// and that its twin's record does not certify ([`candidates_in`]).
    #[inline(always)]
    fn edges(&mut self, t: usize, (sigma, slack, adj): Sides<'_>, out: &mut [u32]) {
        let (rt, st) = (&sigma[t], slack[t]);
        for m in 0..3 {
            if rt[m] > st {
                continue;
            }
            let twin = adj[t][m];
            if certain(rt[m], st, sigma, slack, twin) {
                continue;
            }
            if self.count == out.len() {
                self.complete = false;
                continue;
            }
            // Each edge once, from its lower half-edge, as `Mesh::repair` visits it.
            out[self.count] = (3 * t as u32 + m as u32).min(twin);
            self.count += 1;
        }
    }
}

/// What the scan reads of both sides of an edge: the records and the twins.
type Sides<'a> = (&'a [[f64; 3]], &'a [f64], &'a [[u32; 3]]);

/// How the measure left the suspects for the scan.
// One a step, on the stack: a boxed list needs an allocator core does without.
#[allow(clippy::large_enum_variant)]
enum Measured {
    /// Scanned as it went ([`Interleaved`]), or `None` if its list overflowed.
    Scanned(Option<Scan>),
    /// Listed by part ([`geometry::measure_listing`]).
    Listed(Suspects),
}

/// The serial update's scan ([`candidates_in`] over the measure's suspects),
/// run inside the measure each time it has measured [`geometry::SCAN_CHUNK`]
/// more triangles, while the caches still hold their records: at N = 10^6 the
/// scan of the list after the whole measure read every record again from the
/// L3 (9 ns per cell-step, docs/benchmarks.md). A suspect whose twin at a
/// suspect side is not measured yet waits, at the front of the list, for the
/// end of the measure. The inverted triangles are tested in the list's order
/// and the first stops the scan, and the candidates are sorted after, so the
/// result is the list's scan: the same edges, count and first inverted
/// triangle.
struct Interleaved<'a, 'm> {
    listing: Listing<'a>,
    candidates: &'a mut [u32],
    tri: &'m [[u32; 3]],
    adj: &'m [[u32; 3]],
    bx: &'m PeriodicBox,
    /// Suspects listed so far that were scanned.
    cursor: usize,
    /// Suspects waiting for their twins, at the front of the list.
    waiting: usize,
    scan: Scan,
    /// Whether the list held every suspect so far.
    listed: bool,
    /// Whether to prefetch each suspect's twins ([`geometry::prefetches`]).
    far: bool,
}

impl<'a, 'm> Interleaved<'a, 'm> {
    fn new<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        mesh: &'m Mesh<T, C>,
        bx: &'m PeriodicBox,
        list: &'a mut [u32],
        candidates: &'a mut [u32],
    ) -> Self {
        Self {
            listing: Listing { list, count: 0 },
            candidates,
            tri: mesh.triangles(),
            adj: mesh.adjacency(),
            bx,
            cursor: 0,
            waiting: 0,
            scan: Scan::EMPTY,
            listed: true,
            far: geometry::prefetches(mesh.triangles().len()),
        }
    }

    /// The scan, or `None` if the suspects did not fit their list.
    fn finish(self) -> Option<Scan> {
        self.listed.then_some(self.scan)
    }
}

impl Visit for Interleaved<'_, '_> {
    #[inline(always)]
    fn suspect(&mut self, t: usize) {
        self.listing.suspect(t);
        if self.far {
            // The scan reads the suspect's twins soon; the measure does not
            // read the adjacency, so it would wait on the L3 for it.
            geometry::prefetch(self.adj.as_ptr(), t);
        }
    }

    fn measured(&mut self, end: usize, sigma: &[[f64; 3]], slack: &[f64], x: &[f64], y: &[f64]) {
        if !self.listed || self.scan.inverted.is_some() {
            return;
        }
        let Some(count) = self.listing.listed() else {
            self.listed = false;
            return;
        };
        let sides = (sigma, slack, self.adj);
        for k in self.cursor..count {
            let t = self.listing.list[k] as usize;
            let (rt, st) = (&sigma[t], slack[t]);
            let (bx, tri) = (self.bx, self.tri);
            if !self.scan.oriented(t, st, |t| oriented(bx, x, y, tri[t])) {
                return;
            }
            // A side `edges` tests (σ not above the slack, or either NaN)
            // whose twin lies in a triangle not measured yet.
            let tested = |m: usize| rt[m].partial_cmp(&st) != Some(core::cmp::Ordering::Greater);
            let unmeasured = |m: usize| tested(m) && self.adj[t][m] as usize / 3 >= end;
            if (0..3).any(unmeasured) {
                // Behind the cursor: every slot up to `k` is read already.
                self.listing.list[self.waiting] = t as u32;
                self.waiting += 1;
                continue;
            }
            self.scan.edges(t, sides, self.candidates);
        }
        self.cursor = count;
        if end == self.tri.len() {
            for k in 0..self.waiting {
                let t = self.listing.list[k] as usize;
                self.scan.edges(t, sides, self.candidates);
            }
            self.waiting = 0;
        }
    }
}

/// [`candidates_in`] over the triangles of `list`.
// Out of line: inlined into `update_on`, its loop kept its bounds and columns
// on the stack (3 instructions more per cell-step, callgrind).
#[inline(never)]
fn candidates_listed(
    sigma: &[[f64; 3]],
    slack: &[f64],
    adj: &[[u32; 3]],
    list: &[u32],
    out: &mut [u32],
    check: &impl Fn(usize) -> bool,
) -> Scan {
    let triangles = list.iter().map(|&t| t as usize);
    candidates_in(sigma, slack, adj, triangles, out, check)
}

/// Whether an edge whose one side has σ `s` and slack `st`, and whose other side
/// is half-edge `twin`, is certainly locally Delaunay: its Voronoi length exceeds
/// both slacks. (Symmetric in the two sides; a NaN slack, the mark of a triangle
/// a flip rewrote, is never certain.)
#[inline(always)]
fn certain(s: f64, st: f64, sigma: &[[f64; 3]], slack: &[f64], twin: u32) -> bool {
    s + sigma.as_flattened()[twin as usize] > st + slack[(twin / 3) as usize]
}

/// The suspects a measure listed, by part, in the list they were written to.
struct Listed<'a> {
    list: &'a [u32],
    suspects: &'a Suspects,
}

impl Listed<'_> {
    /// Part `p`'s suspects, or `None` if they did not fit its share of the list
    /// (its scan then visits all its triangles: the same scan, since the list
    /// holds exactly the triangles `candidates_in` does not skip).
    fn part(&self, p: usize) -> Option<&[u32]> {
        let start = p * self.suspects.share;
        self.suspects.counts[p].map(|count| &self.list[start..start + count])
    }
}

/// [`candidates_in`] over the split measure's parts at once (each part's listed
/// suspects, or its range of triangles where they did not fit), each into its
/// share of `out`, then packed to the front (the list is sorted next, so its order
/// does not matter), with the first inverted triangle of the lowest range that
/// found one, as the serial scan stops at. `None` for one part, for parts other
/// than the measure's, or if a share overflowed: the serial scan then decides,
/// as it would have.
fn candidates_on<P: Parallel>(
    par: &P,
    sigma: &[[f64; 3]],
    slack: &[f64],
    adj: &[[u32; 3]],
    listed: &Listed<'_>,
    out: &mut [u32],
    check: &(impl Fn(usize) -> bool + Sync),
) -> Option<Scan> {
    let ranges = parallel::ranges(sigma.len(), par.parts(), PART_ALIGN);
    // Only over the parts the measure listed for (the caller sends a measure
    // that fell back to one part to the serial scan).
    if par.parts() <= 1 || ranges.len() != listed.suspects.counts.len() {
        return None;
    }
    let share = out.len() / ranges.len();
    let mut jobs = heapless::Vec::<_, { parallel::MAX_PARTS }>::new();
    let mut rest = &mut *out;
    for (p, r) in ranges.into_iter().enumerate() {
        let (mine, more) = core::mem::take(&mut rest).split_at_mut(share);
        rest = more;
        let _ = jobs.push((p, r, mine, None));
    }
    par.each(&mut jobs, |(p, r, mine, scan)| {
        *scan = Some(match listed.part(*p) {
            Some(list) => candidates_listed(sigma, slack, adj, list, mine, check),
            None => candidates_in(sigma, slack, adj, r.clone(), mine, check),
        });
    });
    // A job the host's pool did not run (against the contract of `each`) leaves
    // its share unscanned: the serial scan then decides.
    let scans: heapless::Vec<Scan, { parallel::MAX_PARTS }> =
        jobs.iter().map_while(|j| j.3).collect();
    let all_ran = scans.len() == jobs.len();
    drop(jobs);
    if !all_ran {
        return None;
    }
    if let Some(first) = scans.iter().find(|s| s.inverted.is_some()) {
        return Some(*first);
    }
    if scans.iter().any(|s| !s.complete) {
        return None;
    }
    let mut total = Scan::EMPTY;
    for (p, s) in scans.iter().enumerate() {
        out.copy_within(p * share..p * share + s.count, total.count);
        total.count += s.count;
        total.tested += s.tested;
    }
    Some(total)
}

/// Re-measures the triangles of `marked` whose slack is NaN (those a flip rewrote,
/// some listed twice), in their records and, if `rows` is not empty, in the
/// shape cache's, and every cell they touch, summing each cell's contributions
/// in ascending triangle order exactly as `measure` does, so the bits equal a full
/// measure whatever the order of `marked`, and sets the `first` (lowest) triangle
/// of each cell it touches. Returns false if a fan was too large.
#[allow(clippy::too_many_arguments)]
fn refresh<R: Lanes, T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
    (sigma, slack, rows): geometry::Records<'_>,
    area: &mut [f64],
    perimeter: &mut [f64],
    mut first: Option<&mut [u32]>,
    marked: &[u32],
) -> bool {
    let tri = mesh.triangles();
    // The records first, each cell of a rewritten triangle marked by a NaN area;
    // then each marked cell's fan once (a cell shared by several rewritten
    // triangles was summed once per triangle before: a third of the refresh).
    for &t in marked {
        let t = t as usize;
        if !slack[t].is_nan() {
            continue;
        }
        let shape = load_shape::<R>(tri, bx, x, y, t);
        // A triangle past the last whole block is measured afresh by the forces.
        if !rows.is_empty() && t < tri.len() / R::BLOCK * R::BLOCK {
            cache_shape(&shape, &mut rows[t / R::BLOCK * SHAPE_ROWS..], t % R::BLOCK);
        }
        let record = contribution(&shape, bx).record;
        let [s0, s1, s2, st] = record.map(|r| r.widen()[0]);
        (sigma[t], slack[t]) = ([s0, s1, s2], st);
        for &v in &tri[t] {
            area[v as usize] = f64::NAN;
        }
    }
    for &t in marked {
        for &v in &tri[t as usize] {
            if !area[v as usize].is_nan() {
                continue;
            }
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
