//! Splitting a step over threads without changing a bit of its result.
//!
//! Core starts no threads: the host implements [`Parallel`] over its own pool
//! (std-runner's is rayon) and passes it to [`crate::Stepper::step_on`]. [`Serial`]
//! is the one-thread executor that [`crate::Stepper::step`] uses.
//!
//! The per-triangle kernels (the geometry and the forces) scatter each triangle's
//! contribution onto its three cells, and a cell's sum runs in ascending triangle
//! order. Split into contiguous ranges of triangles, each range's part adds a
//! contribution directly only to the cells whose lowest triangle lies in its range
//! (only one part writes such a cell, and it writes the cell's first terms); a
//! contribution to a cell that an earlier range owns is deferred, in order, and the
//! deferred lists are added after the parts have joined, range by range. Every
//! cell's sum is then the serial sum, term for term: the same bits for any number
//! of parts. Cells are Hilbert-numbered and triangles built in that order, so the
//! deferred lists hold the few cells on the seams between ranges. The per-cell
//! stages (the move, the polarities' noise) split into ranges of cells, the noise
//! by blocks of cells each with its own stream ([`crate::rng::block_stream`]).
//!
//! The split kernels share their output columns as relaxed `AtomicU64`s (plain
//! loads and stores), so core needs a target with 64-bit atomics and 8-byte
//! aligned `f64` (x86-64, aarch64).
//!
//! [`Split`] is the scratch of a split step: each cell's lowest triangle
//! (kept up to date through [`crate::mesh::Mesh::edits`]) and the
//! deferred lists.

use crate::error::LengthError;
use crate::mesh::{Buffer, Mesh};
use core::ops::Range;
use core::sync::atomic::{AtomicU64, Ordering};

/// Most parts a step splits into.
pub const MAX_PARTS: usize = 64;

/// Runs independent jobs, possibly at once: the host's thread pool.
///
/// ```
/// use confluent_core::parallel::{Parallel, Serial};
/// let mut sums = [0u64; 4];
/// Serial.each(&mut sums, |s| *s += 1);
/// assert_eq!((Serial.parts(), sums), (1, [1; 4]));
/// ```
pub trait Parallel: Sync {
    /// True only for [`Serial`]: a step then compiles to the serial kernels alone.
    const SERIAL: bool = false;
    /// How many parts to split work into; 1 runs the serial kernels.
    fn parts(&self) -> usize;
    /// Calls `f` once on every job, in any order, possibly from several threads.
    fn each<J: Send>(&self, jobs: &mut [J], f: impl Fn(&mut J) + Sync);
}

/// One thread: jobs in order.
#[derive(Clone, Copy, Debug, Default)]
pub struct Serial;

impl Parallel for Serial {
    const SERIAL: bool = true;
    #[inline(always)]
    fn parts(&self) -> usize {
        1
    }
    #[inline]
    fn each<J: Send>(&self, jobs: &mut [J], f: impl Fn(&mut J) + Sync) {
        jobs.iter_mut().for_each(f);
    }
}

/// A contribution `(a, b)` to `cell` held back until the parts join.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Deferred {
    /// The cell it adds to.
    pub cell: u32,
    /// First component (perimeter, or force x).
    pub a: f64,
    /// Second component (area, or force y).
    pub b: f64,
}

/// Lengths of a split step's scratch for `cells` cells.
///
/// ```
/// use confluent_core::parallel::SplitSizes;
/// let s = SplitSizes::for_cells(4096);
/// assert_eq!(s.first, 4097);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitSizes {
    /// [`Split::new`]'s `first`: one slot per cell and one for the mesh state.
    pub first: usize,
    /// [`Split::new`]'s `deferred`, shared out between the parts. A part whose
    /// share overflows makes its kernel run again serially (same bits, more time).
    pub deferred: usize,
}

impl SplitSizes {
    /// Room for the seams of a Hilbert-ordered tissue split into up to 8 parts,
    /// with a wide margin for the disorder that moves bring.
    pub const fn for_cells(cells: usize) -> Self {
        Self {
            first: cells + 1,
            deferred: cells / 4 + 64 * cells.isqrt() + 1024,
        }
    }
}

/// The scratch of a split step, lent by the host ([`SplitSizes`]).
///
/// `first` outlives the step: its last slot records which state of the mesh the
/// rest describes, so that it is recomputed only after the mesh changed. A host
/// lends each mesh its own.
pub struct Split<'a> {
    first: &'a mut [u32],
    deferred: &'a mut [Deferred],
    fallbacks: u32,
}

impl<'a> Split<'a> {
    /// Scratch over the host's buffers, of any length (too short for a mesh, a
    /// split kernel reports it; see [`SplitSizes`]).
    pub fn new(first: &'a mut [u32], deferred: &'a mut [Deferred]) -> Self {
        Self {
            first,
            deferred,
            fallbacks: 0,
        }
    }

    /// No scratch: enough for [`Serial`].
    pub fn none() -> Self {
        Self::new(&mut [], &mut [])
    }

    /// How many split passes through this scratch ran serially instead: a kernel
    /// whose part overflowed its share of the deferred list, or a candidate scan
    /// whose part overflowed its share of the stack. The same bits, more time; a
    /// tissue whose cells have strayed far from their Hilbert neighbours' numbers
    /// overflows more.
    pub fn fallbacks(&self) -> u32 {
        self.fallbacks
    }

    pub(crate) fn fell_back(&mut self) {
        self.fallbacks += 1;
    }

    /// Each cell's lowest triangle for `mesh` as it is now (recomputed if the mesh
    /// changed since the last call; the mesh must be built), and the deferred lists.
    pub(crate) fn scratch<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
        &mut self,
        mesh: &Mesh<T, C>,
    ) -> Result<(&[u32], &mut [Deferred]), LengthError> {
        let n = mesh.cells();
        LengthError::check("first triangle", n + 1, self.first.len())?;
        let (first, stamp) = self.first.split_at_mut(n);
        if stamp[0] != mesh.edits() {
            // Descending, so that the last write to a cell is its lowest triangle.
            for (t, v) in mesh.triangles().iter().enumerate().rev() {
                for &c in v {
                    first[c as usize] = t as u32;
                }
            }
            stamp[0] = mesh.edits();
        }
        Ok((first, self.deferred))
    }

    /// Records that `first` already describes the mesh after edits the caller
    /// tracked itself (the update's local refresh).
    pub(crate) fn set_current<T: Buffer<[u32; 3]>, C: Buffer<u32>>(&mut self, mesh: &Mesh<T, C>) {
        if let Some(s) = self.first.get_mut(mesh.cells()) {
            *s = mesh.edits();
        }
    }

    /// Whether `first` describes `mesh` before its latest edits, `edits_before`.
    pub(crate) fn was_current(&self, cells: usize, edits_before: u32) -> bool {
        self.first.get(cells) == Some(&edits_before)
    }

    /// `first` as it is, for a caller keeping it current.
    pub(crate) fn first_mut(&mut self, cells: usize) -> &mut [u32] {
        &mut self.first[..cells]
    }
}

/// Contiguous ranges of `0..len` for `parts` parts, each a multiple of `align`
/// long but the last.
pub(crate) fn ranges(
    len: usize,
    parts: usize,
    align: usize,
) -> heapless::Vec<Range<usize>, MAX_PARTS> {
    let parts = parts.clamp(1, MAX_PARTS);
    let mut out = heapless::Vec::new();
    let mut start = 0;
    for p in 0..parts {
        let end = if p + 1 == parts {
            len
        } else {
            ((len * (p + 1) / parts) / align * align).max(start)
        };
        // Capacity is MAX_PARTS and parts is clamped to it.
        let _ = out.push(start..end);
        start = end;
    }
    out
}

/// A cell column shared by the parts of a split kernel, each writing only its own
/// cells (relaxed atomics: plain loads and stores on x86-64 and aarch64).
pub(crate) struct Column<'a>(&'a [AtomicU64]);

const _: () = assert!(core::mem::align_of::<AtomicU64>() == core::mem::align_of::<f64>());

impl<'a> Column<'a> {
    pub(crate) fn new(s: &'a mut [f64]) -> Self {
        // SAFETY: AtomicU64 has the size of f64 and (asserted above) its alignment,
        // and every bit pattern is valid for both; the exclusive borrow of `s` for
        // 'a makes these atomics its only access meanwhile.
        Self(unsafe { &*(s as *mut [f64] as *const [AtomicU64]) })
    }

    /// The column's start, for prefetching ([`crate::geometry::prefetch`]).
    pub(crate) fn as_ptr(&self) -> *const f64 {
        self.0.as_ptr().cast()
    }
}

/// One part of a split per-triangle kernel: its triangles, its share of the
/// deferred list and what it filled.
pub(crate) struct Part<'a, X> {
    pub range: Range<usize>,
    pub extra: X,
    pub deferred: &'a mut [Deferred],
    pub count: usize,
    /// Whether its deferred list overflowed, or its kernel found a bad index;
    /// true until its job ran.
    pub overflow: bool,
}

/// A part's writes while its kernel runs: the part's invariants copied out of it
/// and every cell column cut to one length, so that the compiler keeps one bound
/// in a register for all of them (read through the part, with a length each, they
/// were reloaded at every corner: the split kernels counted 1.3 to 1.9 times the
/// serial ones' instructions).
pub(crate) struct Scatter<'s> {
    start: usize,
    first: &'s [u32],
    a: &'s [AtomicU64],
    b: &'s [AtomicU64],
    deferred: &'s mut [Deferred],
    pub count: usize,
    pub overflow: bool,
}

impl<'s> Scatter<'s> {
    pub(crate) fn new(
        start: usize,
        first: &'s [u32],
        a: &'s Column<'s>,
        b: &'s Column<'s>,
        deferred: &'s mut [Deferred],
    ) -> Self {
        let n = first.len();
        Self {
            start,
            first,
            a: &a.0[..n],
            b: &b.0[..n],
            deferred,
            count: 0,
            overflow: false,
        }
    }

    /// Adds `(a, b)` to `cell` now if this part owns it, else defers it.
    ///
    /// # Safety
    ///
    /// `cell` is below the length of `first` (a vertex of the mesh, whose
    /// vertices the kernels check: `geometry::indices_below`).
    #[inline(always)]
    pub(crate) unsafe fn add(&mut self, cell: u32, a: f64, b: f64) {
        let c = cell as usize;
        // SAFETY: `c < first.len()`, the caller's promise, and the columns were cut
        // to that length.
        if unsafe { *self.first.get_unchecked(c) } as usize >= self.start {
            for (col, v) in [(self.a, a), (self.b, b)] {
                let x = unsafe { col.get_unchecked(c) };
                let old = f64::from_bits(x.load(Ordering::Relaxed));
                x.store((old + v).to_bits(), Ordering::Relaxed);
            }
        } else if let Some(d) = self.deferred.get_mut(self.count) {
            *d = Deferred { cell, a, b };
            self.count += 1;
        } else {
            self.overflow = true;
        }
    }
}

/// Splits `deferred` into one share per range.
pub(crate) fn parts<'a, X>(
    ranges: &[Range<usize>],
    mut deferred: &'a mut [Deferred],
    mut extra: impl FnMut(&Range<usize>) -> X,
) -> heapless::Vec<Part<'a, X>, MAX_PARTS> {
    let share = deferred.len() / ranges.len().max(1);
    let mut out = heapless::Vec::new();
    for r in ranges {
        let (mine, rest) = core::mem::take(&mut deferred).split_at_mut(share);
        deferred = rest;
        let _ = out.push(Part {
            range: r.clone(),
            extra: extra(r),
            deferred: mine,
            count: 0,
            // Until its job runs (which sets it): a part a host's pool skipped,
            // against the contract of `each`, sends the kernel to its serial
            // fallback instead of leaving its sums, records and list stale.
            overflow: true,
        });
    }
    out
}

/// Adds the parts' deferred lists in range order; false (nothing added) if one
/// overflowed, and the caller runs the kernel serially instead.
pub(crate) fn finish<X>(jobs: &[Part<'_, X>], a: &mut [f64], b: &mut [f64]) -> bool {
    if jobs.iter().any(|j| j.overflow) {
        return false;
    }
    for j in jobs {
        for d in &j.deferred[..j.count] {
            a[d.cell as usize] += d.a;
            b[d.cell as usize] += d.b;
        }
    }
    true
}
