//! Overdamped self-propelled dynamics and the sources of each cell's shape index.
//!
//! One step of a scene is
//! `shape.refresh` → [`crate::update::update`] → [`crate::forces::forces`] →
//! (host forces) → [`integrate`]. Each effect is a type, so the step is
//! monomorphised for exactly the effects the scene has: a uniform shape index costs
//! nothing per step, a scene without noise draws no random numbers.
//!
//! Equations (model units, Euler-Maruyama):
//! `r_i += dt (μ F_i + v0 n_i)`, `n_i = (cos θ_i, sin θ_i)`,
//! `θ_i += sqrt(2 D_r dt) ξ_i`, `ξ_i ~ N(0, 1)`.

use crate::cells::CellsMut;
use crate::error::LengthError;
use crate::mesh::Buffer;
use crate::parallel::{self, Parallel, Serial};
use crate::periodic::PeriodicBox;
use crate::rng::{NOISE_BLOCK, Stream, block_stream};
use core::fmt;
use core::ops::Range;
use core::sync::atomic::{AtomicU64, Ordering};
use wide::f64x4;

/// What the integrator refuses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MoveError {
    /// A motion column's length differs from the cells'.
    Length(LengthError),
    /// A time step moved a cell by more than `limit` (two mean cell spacings),
    /// or by a non-finite distance: the integration blew up.
    LargeMove {
        /// The cell that moved farthest (or first non-finitely).
        cell: u32,
        /// How far it moved in the step (NaN or infinite: a non-finite force).
        distance: f64,
        /// The largest move accepted.
        limit: f64,
    },
}

impl From<LengthError> for MoveError {
    fn from(e: LengthError) -> Self {
        MoveError::Length(e)
    }
}

impl fmt::Display for MoveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MoveError::Length(e) => e.fmt(f),
            MoveError::LargeMove {
                cell,
                distance,
                limit,
            } => {
                if distance.is_finite() {
                    write!(
                        f,
                        "cell {cell} moved by {distance:.3e} in one step, more than two mean cell spacings ({limit:.3e})"
                    )
                } else {
                    write!(f, "cell {cell} moved by a non-finite distance in one step")
                }
            }
        }
    }
}

impl core::error::Error for MoveError {}

/// Per-cell motion columns.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion<B> {
    /// Polarity angle `θ_i`.
    pub theta: B,
    /// Unwrapped x displacement accumulated since the last reset (for the MSD).
    pub dx: B,
    /// Unwrapped y displacement accumulated since the last reset.
    pub dy: B,
}

/// The motion columns as the integrator writes them.
pub type MotionMut<'a> = Motion<&'a mut [f64]>;

impl<B: Buffer<f64>> Motion<B> {
    /// The columns, borrowed for the integrator.
    pub fn view_mut(&mut self) -> MotionMut<'_> {
        Motion {
            theta: self.theta.as_mut(),
            dx: self.dx.as_mut(),
            dy: self.dy.as_mut(),
        }
    }

    /// Zeroes the accumulated displacements (start of production).
    pub fn reset_displacement(&mut self) {
        self.dx.as_mut().fill(0.0);
        self.dy.as_mut().fill(0.0);
    }
}

impl<B: AsRef<[f64]>> Motion<B> {
    /// Mean squared displacement since the last reset.
    pub fn msd(&self) -> f64 {
        let (dx, dy) = (self.dx.as_ref(), self.dy.as_ref());
        let sum: f64 = dx.iter().zip(dy).map(|(x, y)| x * x + y * y).sum();
        sum / dx.len().max(1) as f64
    }
}

/// Where each cell's shape index comes from. `Sync`, so that a step split over
/// threads ([`crate::Stepper::step_on`]) refreshes ranges of cells at once.
pub trait ShapeIndex: Sync {
    /// Updates `p0` for the current positions (no-op for fixed shape indices).
    fn refresh(&self, x: &[f64], y: &[f64], p0: &mut [f64]) {
        self.refresh_range(0, x, y, p0);
    }
    /// [`ShapeIndex::refresh`] of the cells `start..start + p0.len()` alone, `x`,
    /// `y` and `p0` their columns' slices; each cell's value depends on that cell
    /// alone.
    fn refresh_range(&self, start: usize, x: &[f64], y: &[f64], p0: &mut [f64]);
}

/// `shape`'s refresh of every cell, split into `par.parts()` ranges of cells run at
/// once: the same values.
pub fn refresh_on<P: Parallel, S: ShapeIndex>(
    par: &P,
    shape: &S,
    x: &[f64],
    y: &[f64],
    p0: &mut [f64],
) {
    // Columns of unequal length: the serial refresh zips them, and the step's
    // kernels report the length.
    if par.parts() <= 1 || x.len() != p0.len() || y.len() != p0.len() {
        return shape.refresh(x, y, p0);
    }
    let mut jobs = heapless::Vec::<(usize, &mut [f64]), { parallel::MAX_PARTS }>::new();
    let mut rest = p0;
    for r in parallel::ranges(x.len(), par.parts(), 4) {
        let (mine, more) = core::mem::take(&mut rest).split_at_mut(r.len());
        rest = more;
        let _ = jobs.push((r.start, mine));
    }
    par.each(&mut jobs, |(start, p0)| {
        let r = *start..*start + p0.len();
        shape.refresh_range(*start, &x[r.clone()], &y[r], p0);
    });
}

/// Shape indices fixed per cell: the same for all (homogeneous scene) or drawn once
/// per cell (cell disorder). Set `p0` once; nothing happens per step.
#[derive(Clone, Copy, Debug, Default)]
pub struct Fixed;

impl ShapeIndex for Fixed {
    #[inline(always)]
    fn refresh(&self, _: &[f64], _: &[f64], _: &mut [f64]) {}
    #[inline(always)]
    fn refresh_range(&self, _: usize, _: &[f64], _: &[f64], _: &mut [f64]) {}
}

/// A substrate field: a grid of square-ish tiles covering the box; a cell's shape
/// index is the value of the tile under its centre.
#[derive(Clone, Copy, Debug)]
pub struct Substrate<'a> {
    values: &'a [f64],
    nx: usize,
    ny: usize,
    sx: f64,
    sy: f64,
}

impl<'a> Substrate<'a> {
    /// `values[j * nx + i]` is tile `(i, j)`; tiles are `lx / nx` by `ly / ny`.
    pub fn new(
        bx: &PeriodicBox,
        values: &'a [f64],
        nx: usize,
        ny: usize,
    ) -> Result<Self, LengthError> {
        if nx == 0 || ny == 0 || values.len() != nx * ny {
            return Err(LengthError {
                buffer: "substrate",
                expected: nx * ny,
                found: values.len(),
            });
        }
        Ok(Self {
            values,
            nx,
            ny,
            sx: nx as f64 / bx.lx(),
            sy: ny as f64 / bx.ly(),
        })
    }

    /// Value of the tile under `(x, y)` (a wrapped position).
    #[inline(always)]
    pub fn at(&self, x: f64, y: f64) -> f64 {
        // Wrapped positions are in [0, L); the min guards x * nx / L rounding to nx.
        let i = ((x * self.sx) as usize).min(self.nx - 1);
        let j = ((y * self.sy) as usize).min(self.ny - 1);
        self.values[j * self.nx + i]
    }
}

impl ShapeIndex for Substrate<'_> {
    #[inline]
    fn refresh_range(&self, _: usize, x: &[f64], y: &[f64], p0: &mut [f64]) {
        for ((p, &x), &y) in p0.iter_mut().zip(x).zip(y) {
            *p = self.at(x, y);
        }
    }
}

/// A random substrate computed where it is read: tile `(i, j)` of an `nx x ny`
/// grid holds `mean + sigma z`, `z` the standard normal
/// [`hashed_normal`](crate::rng::hashed_normal)`(key, j nx + i)`. The tiles are
/// independent Gaussians like [`Substrate`]'s stored ones, but need no memory at
/// any size (a stored grid at the study's tile of 1/32 is 8 GB at 10^6 cells) and
/// never miss the cache; a lookup costs a hash and a rational function.
///
/// ```
/// use confluent_core::PeriodicBox;
/// use confluent_core::dynamics::{GaussianTiles, ShapeIndex};
/// let bx = PeriodicBox::new(8.0, 8.0).unwrap();
/// let tiles = GaussianTiles::new(&bx, 7, 256, 256, 3.85, 0.184);
/// let mut p0 = [0.0; 2];
/// tiles.refresh(&[0.01, 7.99], &[0.01, 0.01], &mut p0);
/// assert_eq!(p0, [tiles.value(0, 0), tiles.value(255, 0)]);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianTiles {
    key: u64,
    mean: f64,
    sigma: f64,
    nx: usize,
    ny: usize,
    sx: f64,
    sy: f64,
}

impl GaussianTiles {
    /// `nx x ny` tiles over `bx` (at least one each way) drawn from `key`.
    pub fn new(bx: &PeriodicBox, key: u64, nx: usize, ny: usize, mean: f64, sigma: f64) -> Self {
        let (nx, ny) = (nx.max(1), ny.max(1));
        Self {
            key,
            mean,
            sigma,
            nx,
            ny,
            sx: nx as f64 / bx.lx(),
            sy: ny as f64 / bx.ly(),
        }
    }

    /// Tiles along x and along y.
    pub fn tiles(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// The mean and standard deviation the tiles are drawn with.
    pub fn distribution(&self) -> (f64, f64) {
        (self.mean, self.sigma)
    }

    /// Value of tile `(i, j)`, `i < nx`, `j < ny`.
    #[inline(always)]
    pub fn value(&self, i: usize, j: usize) -> f64 {
        let z = crate::rng::hashed_normal(self.key, (j * self.nx + i) as u64);
        self.mean + self.sigma * z
    }

    /// Value of the tile under `(x, y)` (a wrapped position).
    #[inline(always)]
    pub fn at(&self, x: f64, y: f64) -> f64 {
        // As in Substrate::at: the min guards x * nx / L rounding up to nx.
        let i = ((x * self.sx) as usize).min(self.nx - 1);
        let j = ((y * self.sy) as usize).min(self.ny - 1);
        self.value(i, j)
    }
}

impl ShapeIndex for GaussianTiles {
    #[inline]
    fn refresh_range(&self, _: usize, x: &[f64], y: &[f64], p0: &mut [f64]) {
        for ((p, &x), &y) in p0.iter_mut().zip(x).zip(y) {
            *p = self.at(x, y);
        }
    }
}

/// [`GaussianTiles`] read through each cell's last tile: a cell's tile changes
/// only when it crosses a tile edge (every few dozen steps at the study's speeds),
/// so most refreshes cost a tile index and a comparison, not a tile's computation.
/// `p0` is written every refresh, as [`GaussianTiles`] writes it, with the same
/// bits. `last` is one slot per cell, `[tile, value bits]`, lent by the host;
/// [`RememberedTiles::FORGOTTEN`] in a slot (how a host starts them) makes its next
/// refresh compute.
///
/// ```
/// use confluent_core::PeriodicBox;
/// use confluent_core::dynamics::{GaussianTiles, RememberedTiles, ShapeIndex};
/// let bx = PeriodicBox::new(8.0, 8.0).unwrap();
/// let tiles = GaussianTiles::new(&bx, 7, 256, 256, 3.85, 0.184);
/// let mut last = [RememberedTiles::FORGOTTEN; 2];
/// let (x, y) = ([0.01, 5.3], [0.01, 2.2]);
/// let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
/// RememberedTiles::new(tiles, &mut last).refresh(&x, &y, &mut a);
/// tiles.refresh(&x, &y, &mut b);
/// assert_eq!(a, b);
/// ```
#[derive(Clone, Copy, Debug)]
pub struct RememberedTiles<'a> {
    tiles: GaussianTiles,
    // Atomics, relaxed (plain loads and stores), so that ranges of cells refresh
    // from several threads through a shared reference; each slot is one cell's.
    last: &'a [[AtomicU64; 2]],
}

const _: () = assert!(core::mem::align_of::<AtomicU64>() == core::mem::align_of::<u64>());

impl<'a> RememberedTiles<'a> {
    /// A slot that remembers no tile.
    pub const FORGOTTEN: [u64; 2] = [u64::MAX, 0];

    /// The tiles, with `last[i]` holding cell `i`'s last `[tile, value.to_bits()]`.
    pub fn new(tiles: GaussianTiles, last: &'a mut [[u64; 2]]) -> Self {
        // SAFETY: AtomicU64 has u64's size and (asserted above) alignment, so the
        // arrays match; the exclusive borrow for 'a makes the atomics the only
        // access to `last` meanwhile.
        let last = unsafe { &*(last as *mut [[u64; 2]] as *const [[AtomicU64; 2]]) };
        Self { tiles, last }
    }
}

impl ShapeIndex for RememberedTiles<'_> {
    /// # Panics
    /// If `last` does not have a slot for every cell of the range.
    #[inline]
    fn refresh_range(&self, start: usize, x: &[f64], y: &[f64], p0: &mut [f64]) {
        let last = &self.last[start..start + p0.len()];
        let t = &self.tiles;
        for (((p, &x), &y), slot) in p0.iter_mut().zip(x).zip(y).zip(last) {
            let i = ((x * t.sx) as usize).min(t.nx - 1);
            let j = ((y * t.sy) as usize).min(t.ny - 1);
            let tile = (j * t.nx + i) as u64;
            let v = if slot[0].load(Ordering::Relaxed) == tile {
                f64::from_bits(slot[1].load(Ordering::Relaxed))
            } else {
                let v = t.value(i, j);
                slot[0].store(tile, Ordering::Relaxed);
                slot[1].store(v.to_bits(), Ordering::Relaxed);
                v
            };
            *p = v;
        }
    }
}

/// Self-propulsion and rotational noise (`Sync`: the split move rotates
/// ranges of polarities at once).
pub trait Activity: Sync {
    /// Whether [`Activity::rotate`] changes the polarities: if not, a step
    /// draws no key and skips the pass.
    const ROTATES: bool = true;
    /// Self-propulsion speed `v0`.
    fn speed(&self) -> f64;
    /// Advances the polarities `theta`, those of cells `first..first +
    /// theta.len()`, by one step's noise. `key` is the step's: drawn once from
    /// the run's noise stream, the same for every range of cells, so that each
    /// cell's noise may depend on its index and `key` alone, and any split of
    /// the cells gives the same bits ([`crate::rng::block_stream`]).
    /// `Passive` and `Ballistic` have none: [`Activity::ROTATES`] is false.
    fn rotate(&self, theta: &mut [f64], first: usize, dt: f64, key: u64);
}

/// No self-propulsion: cells move only under forces.
#[derive(Clone, Copy, Debug, Default)]
pub struct Passive;

impl Activity for Passive {
    const ROTATES: bool = false;
    #[inline(always)]
    fn speed(&self) -> f64 {
        0.0
    }
    #[inline(always)]
    fn rotate(&self, _: &mut [f64], _: usize, _: f64, _: u64) {}
}

/// Self-propulsion at speed `v0` with fixed polarities (no rotational noise).
#[derive(Clone, Copy, Debug)]
pub struct Ballistic {
    /// Speed `v0`.
    pub v0: f64,
}

impl Activity for Ballistic {
    const ROTATES: bool = false;
    #[inline(always)]
    fn speed(&self) -> f64 {
        self.v0
    }
    #[inline(always)]
    fn rotate(&self, _: &mut [f64], _: usize, _: f64, _: u64) {}
}

/// Self-propulsion at `v0` with rotational diffusion `D_r` (the SPV model).
#[derive(Clone, Copy, Debug)]
pub struct Active {
    /// Speed `v0`.
    pub v0: f64,
    /// Rotational diffusion constant `D_r`.
    pub rotational_diffusion: f64,
}

impl Activity for Active {
    #[inline(always)]
    fn speed(&self) -> f64 {
        self.v0
    }
    /// Cell `i`'s Gaussian deviate is the `i % 4096`-th ziggurat draw of
    /// [`block_stream`]`(key, i / 4096)`: so the ranges of a split move draw
    /// their own blocks, and a range that starts inside a block draws (and
    /// drops) the block's deviates before it.
    #[inline(always)]
    fn rotate(&self, theta: &mut [f64], first: usize, dt: f64, key: u64) {
        let amp = libm::sqrt(2.0 * self.rotational_diffusion * dt);
        let mut i = 0;
        while i < theta.len() {
            let (block, skip) = ((first + i) / NOISE_BLOCK, (first + i) % NOISE_BLOCK);
            let mut noise = block_stream(key, block as u64);
            for _ in 0..skip {
                noise.normal();
            }
            let take = (NOISE_BLOCK - skip).min(theta.len() - i);
            for t in &mut theta[i..i + take] {
                *t += amp * noise.normal();
            }
            i += take;
        }
    }
}

/// Moves every cell by `dt (μ F + v0 n)`, wraps it into the box, accumulates its
/// unwrapped displacement, then advances the polarities.
///
/// Needs `fx`, `fy` for the current positions. Returns the longest move of the
/// step (a caller can judge the time step by it: a move of half a cell spacing
/// already crosses neighbours). A move of more than two mean cell spacings
/// `sqrt(area / N)`, or a non-finite one, is a blown-up integration, not dynamics:
/// it returns [`MoveError::LargeMove`] naming the cell (after the move; the caller
/// stops the run).
///
/// Four cells at a time (`f64x4`, the polarity's sine and cosine by the vector
/// class library's polynomial, within an ulp or two of `libm`, in the crate's own
/// `sin_cos`, which reads the quadrant without a conversion per lane); the last block is
/// padded, so every cell goes through the same arithmetic whatever N is.
///
/// Errors (and moves nothing) if a column's length differs from the cells'.
// Kept out of line: inlined into the caller's step loop, its vector loop compiled
// to about 9 more instructions per cell.
#[inline(never)]
pub fn integrate<A: Activity>(
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    motion: &mut MotionMut<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
    rng: &mut Stream,
) -> Result<f64, MoveError> {
    integrate_with::<Serial, A, false>(
        &Serial,
        bx,
        cells,
        motion,
        activity,
        dt,
        mobility,
        f64::INFINITY,
        rng,
    )
}

/// [`integrate`] with every move longer than `max_move` shortened to `max_move`
/// (same direction): a relaxation from a random start, where two centres drawn
/// almost on top of each other feel forces that would throw them across the box.
/// Only a non-finite move is an error here; returns the longest move before capping.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub fn integrate_capped<A: Activity>(
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    motion: &mut MotionMut<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
    max_move: f64,
    rng: &mut Stream,
) -> Result<f64, MoveError> {
    integrate_with::<Serial, A, true>(
        &Serial, bx, cells, motion, activity, dt, mobility, max_move, rng,
    )
}

/// [`integrate`] (or [`integrate_capped`] for a finite `max_move`) with the move
/// split into `par.parts()` ranges of cells run at once: the same bits, since
/// each cell's move is its own. The polarities' noise is then drawn in ranges
/// of whole blocks of cells ([`crate::rng::NOISE_BLOCK`]), each from its own
/// stream, also split: the same bits.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub fn integrate_on<P: Parallel, A: Activity>(
    par: &P,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    motion: &mut MotionMut<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
    max_move: f64,
    rng: &mut Stream,
) -> Result<f64, MoveError> {
    if max_move.is_finite() {
        integrate_with::<P, A, true>(
            par, bx, cells, motion, activity, dt, mobility, max_move, rng,
        )
    } else {
        integrate_with::<P, A, false>(
            par, bx, cells, motion, activity, dt, mobility, max_move, rng,
        )
    }
}

/// The move of a range of cells, four at a time (the last block padded):
/// the lanes' `ok` and longest squared move.
// Out of line, each column its own argument: the compiler then knows they do not
// overlap (inlined, reading them from the job's struct cost 7 more instructions
// per cell-step, callgrind).
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn move_range<const CAPPED: bool>(
    x: &mut [f64],
    y: &mut [f64],
    ux: &mut [f64],
    uy: &mut [f64],
    fx: &[f64],
    fy: &[f64],
    theta: &[f64],
    k: &MoveConstants,
) -> (f64x4, f64x4) {
    let MoveConstants {
        lx,
        ly,
        dt,
        mobility,
        v0,
        limit,
        max_move,
    } = *k;
    let (dt4, mu4, v04) = (f64x4::splat(dt), f64x4::splat(mobility), f64x4::splat(v0));
    let (limit2, cap) = (f64x4::splat(limit * limit), f64x4::splat(max_move));
    // Lanes all-ones while every move is finite and within the limit; a NaN
    // fails the comparisons too.
    let mut ok = f64x4::splat(0.0).simd_le(f64x4::splat(0.0));
    let mut longest = f64x4::ZERO;
    // Every column cut to one length: then the compiler drops the bounds checks
    // of whole blocks' loads and stores (16 instructions per cell-step, callgrind).
    let n = x.len();
    let (y, ux, uy) = (&mut y[..n], &mut ux[..n], &mut uy[..n]);
    let (fx, fy, theta) = (&fx[..n], &fy[..n], &theta[..n]);
    for i in (0..n).step_by(4) {
        let len = (n - i).min(4);
        let (mut vx, mut vy) = (mu4 * load(fx, i, len), mu4 * load(fy, i, len));
        // Compiled out for `Passive`, whose speed is the constant 0.
        if v0 != 0.0 {
            let (s, c) = crate::lanes::sin_cos(load(theta, i, len));
            vx += v04 * c;
            vy += v04 * s;
        }
        let (mut ddx, mut ddy) = (dt4 * vx, dt4 * vy);
        let d2 = ddx * ddx + ddy * ddy;
        if CAPPED {
            let long = d2.simd_gt(cap * cap);
            let scale = long.select(cap / d2.sqrt(), f64x4::splat(1.0));
            ddx *= scale;
            ddy *= scale;
        }
        // The padded lanes of the last block are not cells: they neither fail nor
        // count as the longest move.
        let d2 = if len == 4 {
            d2
        } else {
            d2 * f64x4::new(core::array::from_fn(|l| if l < len { 1.0 } else { 0.0 }))
        };
        // Capped, only a non-finite move fails (an infinite one too: capping it
        // would give 0 x inf); otherwise a move beyond the limit.
        ok &= if CAPPED {
            d2.simd_lt(f64x4::splat(f64::INFINITY))
        } else {
            d2.simd_le(limit2)
        };
        longest = longest.max(d2);
        store(x, i, len, wrap4(load(x, i, len) + ddx, lx));
        store(y, i, len, wrap4(load(y, i, len) + ddy, ly));
        store(ux, i, len, load(ux, i, len) + ddx);
        store(uy, i, len, load(uy, i, len) + ddy);
    }
    (ok, longest)
}

/// The move's parameters, shared by its parts.
#[derive(Clone, Copy)]
struct MoveConstants {
    lx: f64,
    ly: f64,
    dt: f64,
    mobility: f64,
    v0: f64,
    limit: f64,
    max_move: f64,
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn integrate_with<P: Parallel, A: Activity, const CAPPED: bool>(
    par: &P,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    motion: &mut MotionMut<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
    max_move: f64,
    rng: &mut Stream,
) -> Result<f64, MoveError> {
    let n = cells.len()?;
    for (buffer, found) in [
        ("theta", motion.theta.len()),
        ("dx", motion.dx.len()),
        ("dy", motion.dy.len()),
    ] {
        LengthError::check(buffer, n, found)?;
    }
    let v0 = activity.speed();
    let (lx, ly) = (bx.lx(), bx.ly());
    let limit = if CAPPED {
        f64::INFINITY
    } else {
        2.0 * libm::sqrt(bx.area() / n.max(1) as f64)
    };
    let k = MoveConstants {
        lx,
        ly,
        dt,
        mobility,
        v0,
        limit,
        max_move,
    };
    let (ok, longest) = {
        let write = [
            &mut *cells.x,
            &mut *cells.y,
            &mut *motion.dx,
            &mut *motion.dy,
        ];
        let read = [&*cells.fx, &*cells.fy, &*motion.theta];
        let mut jobs = Jobs::new();
        cut(write, read, &parallel::ranges(n, par.parts(), 4), &mut jobs);
        each(par, &mut jobs, |j| {
            let [x, y, ux, uy] = &mut j.write;
            let [fx, fy, theta] = j.read;
            let (ok, longest) = move_range::<CAPPED>(x, y, ux, uy, fx, fy, theta, &k);
            (j.ok, j.longest) = (ok.all(), longest);
        });
        found(&jobs)
    };
    let (fx, fy, theta) = (&*cells.fx, &*cells.fy, &mut *motion.theta);
    if !ok {
        // The rare path: find the cell, recomputing its move (the polarities are not
        // rotated yet).
        let mut worst = (0u32, 0.0f64);
        for i in 0..n {
            let (s, c) = libm::sincos(theta[i]);
            let (vx, vy) = (mobility * fx[i] + v0 * c, mobility * fy[i] + v0 * s);
            let d = dt * libm::sqrt(vx * vx + vy * vy);
            if !d.is_finite() {
                worst = (i as u32, d);
                break;
            }
            if d > worst.1 {
                worst = (i as u32, d);
            }
        }
        return Err(MoveError::LargeMove {
            cell: worst.0,
            distance: worst.1,
            limit,
        });
    }
    if A::ROTATES {
        rotate_on(par, activity, theta, dt, rng.bits());
    }
    Ok(longest)
}

/// The polarities' step, in ranges of whole noise blocks ([`NOISE_BLOCK`],
/// so that no block is drawn twice): the same bits for any split.
fn rotate_on<P: Parallel, A: Activity>(
    par: &P,
    activity: &A,
    theta: &mut [f64],
    dt: f64,
    key: u64,
) {
    let ranges = parallel::ranges(theta.len(), par.parts(), NOISE_BLOCK);
    let mut jobs = Jobs::new();
    cut([theta], [], &ranges, &mut jobs);
    each(par, &mut jobs, |j| {
        let [theta] = &mut j.write;
        activity.rotate(theta, j.first, dt, key)
    });
}

/// Heun's scratch: the step's starting positions, its first velocity and the
/// rotated polarities, five columns of the cells' length lent by the host
/// ([`crate::StepSizes::predictor`]).
pub struct Predictor<'a> {
    /// `x` at the start of the step.
    pub x: &'a mut [f64],
    /// `y` at the start of the step.
    pub y: &'a mut [f64],
    /// The first velocity `μ F + v0 n(θ)`, x.
    pub vx: &'a mut [f64],
    /// The first velocity, y.
    pub vy: &'a mut [f64],
    /// The polarities at the end of the step, `θ'`.
    pub theta: &'a mut [f64],
}

impl<'a> Predictor<'a> {
    /// Errors unless every column is `n` long.
    fn check(&self, n: usize) -> Result<(), LengthError> {
        for (name, len) in [
            ("predictor x", self.x.len()),
            ("predictor y", self.y.len()),
            ("predictor vx", self.vx.len()),
            ("predictor vy", self.vy.len()),
            ("predictor theta", self.theta.len()),
        ] {
            LengthError::check(name, n, len)?;
        }
        Ok(())
    }

    /// Splits one buffer of `5 n` values into the five columns.
    pub fn split(buffer: &'a mut [f64], n: usize) -> Result<Self, LengthError> {
        LengthError::check("predictor", 5 * n, buffer.len())?;
        let (x, rest) = buffer.split_at_mut(n);
        let (y, rest) = rest.split_at_mut(n);
        let (vx, rest) = rest.split_at_mut(n);
        let (vy, theta) = rest.split_at_mut(n);
        Ok(Self {
            x,
            y,
            vx,
            vy,
            theta,
        })
    }
}

/// The first half of a stochastic Heun step: saves the positions, the velocity
/// `v = μ F + v0 n(θ)` and the rotated polarities `θ' = θ + sqrt(2 D_r dt) ξ` (the
/// same draws as [`integrate`]'s) in `saved`, and moves the cells to the predicted
/// `r* = r + dt v`. Neither `theta` nor the displacements change: [`heun_correct`]
/// commits the step, and a step abandoned after the prediction is undone by
/// [`heun_restore`] (with the stream as it was before the draws). Returns the
/// longest predicted move; a move beyond two mean spacings is
/// [`MoveError::LargeMove`], with the cells restored.
///
/// Heun's velocities are the trapezoid of the two ends of the step, so its error
/// in the deterministic part of the motion is second order in `dt` where Euler's
/// is first, at the price of a second mesh update and force evaluation per step.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub fn heun_predict<A: Activity>(
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    theta: &[f64],
    saved: &mut Predictor<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
    rng: &mut Stream,
) -> Result<f64, MoveError> {
    heun_predict_on(
        &Serial, bx, cells, theta, saved, activity, dt, mobility, rng,
    )
}

/// [`heun_predict`] split into `par.parts()` ranges of cells run at once: the
/// same bits, since each cell's prediction, like its noise, is its own.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub fn heun_predict_on<P: Parallel, A: Activity>(
    par: &P,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    theta: &[f64],
    saved: &mut Predictor<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
    rng: &mut Stream,
) -> Result<f64, MoveError> {
    let n = cells.len()?;
    LengthError::check("theta", n, theta.len())?;
    saved.check(n)?;
    let (v0, lx, ly) = (activity.speed(), bx.lx(), bx.ly());
    let (ok, longest) = {
        let write = [
            &mut *cells.x,
            &mut *cells.y,
            &mut *saved.x,
            &mut *saved.y,
            &mut *saved.vx,
            &mut *saved.vy,
        ];
        let read = [&*cells.fx, &*cells.fy, theta];
        let mut jobs = Jobs::new();
        cut(write, read, &parallel::ranges(n, par.parts(), 4), &mut jobs);
        each(par, &mut jobs, |j| {
            let [x, y, sx, sy, vx, vy] = &mut j.write;
            let [fx, fy, theta] = j.read;
            let (dt4, mu4, v04) = (f64x4::splat(dt), f64x4::splat(mobility), f64x4::splat(v0));
            for i in (0..x.len()).step_by(4) {
                let len = (x.len() - i).min(4);
                let (mut wx, mut wy) = (mu4 * load(fx, i, len), mu4 * load(fy, i, len));
                if v0 != 0.0 {
                    let (s, c) = crate::lanes::sin_cos(load(theta, i, len));
                    wx += v04 * c;
                    wy += v04 * s;
                }
                let (px, py) = (load(x, i, len), load(y, i, len));
                store(sx, i, len, px);
                store(sy, i, len, py);
                store(vx, i, len, wx);
                store(vy, i, len, wy);
                let (ddx, ddy) = (dt4 * wx, dt4 * wy);
                let d2 = masked(ddx * ddx + ddy * ddy, len);
                // A NaN fails every comparison: it is caught below.
                j.ok &= d2.simd_lt(f64x4::splat(f64::INFINITY)).all();
                j.longest = j.longest.max(d2);
                store(x, i, len, wrap4(px + ddx, lx));
                store(y, i, len, wrap4(py + ddy, ly));
            }
        });
        found(&jobs)
    };
    let limit = 2.0 * libm::sqrt(bx.area() / n.max(1) as f64);
    if !ok || longest > limit {
        heun_restore(cells, saved);
        let (cell, distance) = worst(n, |i| (dt * saved.vx[i], dt * saved.vy[i]));
        return Err(MoveError::LargeMove {
            cell,
            distance,
            limit,
        });
    }
    saved.theta.copy_from_slice(theta);
    if A::ROTATES {
        rotate_on(par, activity, saved.theta, dt, rng.bits());
    }
    Ok(longest)
}

/// The second half of a Heun step, on the forces at the predicted positions: the
/// step's move is `dt (v + v*) / 2` from the saved positions, with
/// `v* = μ F* + v0 n(θ')`; it is added to the displacements, and `θ'` becomes
/// `theta`. Returns the longest move. A move beyond two mean spacings is
/// [`MoveError::LargeMove`], and nothing is committed: the cells stay at the
/// predicted positions.
#[inline(never)]
pub fn heun_correct<A: Activity>(
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    motion: &mut MotionMut<'_>,
    saved: &Predictor<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
) -> Result<f64, MoveError> {
    heun_correct_on(&Serial, bx, cells, motion, saved, activity, dt, mobility)
}

/// [`heun_correct`] split into `par.parts()` ranges of cells run at once: the
/// same bits, since each cell's correction is its own.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub fn heun_correct_on<P: Parallel, A: Activity>(
    par: &P,
    bx: &PeriodicBox,
    cells: &mut CellsMut<'_>,
    motion: &mut MotionMut<'_>,
    saved: &Predictor<'_>,
    activity: &A,
    dt: f64,
    mobility: f64,
) -> Result<f64, MoveError> {
    let n = cells.len()?;
    for (buffer, found) in [
        ("theta", motion.theta.len()),
        ("dx", motion.dx.len()),
        ("dy", motion.dy.len()),
    ] {
        LengthError::check(buffer, n, found)?;
    }
    saved.check(n)?;
    let (v0, lx, ly) = (activity.speed(), bx.lx(), bx.ly());
    // The move, as one expression for the check and the commit (same bits):
    // `[vx, vy, fx, fy, θ', ..]` of a range of cells, its block from `i`.
    let step = |c: &[&[f64]], i: usize| {
        let len = (c[0].len() - i).min(4);
        let (mu4, v04, half4) = (
            f64x4::splat(mobility),
            f64x4::splat(v0),
            f64x4::splat(0.5 * dt),
        );
        let mut vx = load(c[0], i, len) + mu4 * load(c[2], i, len);
        let mut vy = load(c[1], i, len) + mu4 * load(c[3], i, len);
        if v0 != 0.0 {
            let (s, c) = crate::lanes::sin_cos(load(c[4], i, len));
            vx += v04 * c;
            vy += v04 * s;
        }
        (half4 * vx, half4 * vy)
    };
    let ranges = parallel::ranges(n, par.parts(), 4);
    let read = [saved.vx, saved.vy, &*cells.fx, &*cells.fy, saved.theta];
    let (ok, longest) = {
        let mut jobs = Jobs::new();
        cut([], read, &ranges, &mut jobs);
        each(par, &mut jobs, |j| {
            for i in (0..j.read[0].len()).step_by(4) {
                let (ddx, ddy) = step(&j.read, i);
                let d2 = masked(ddx * ddx + ddy * ddy, (j.read[0].len() - i).min(4));
                j.ok &= d2.simd_lt(f64x4::splat(f64::INFINITY)).all();
                j.longest = j.longest.max(d2);
            }
        });
        found(&jobs)
    };
    let limit = 2.0 * libm::sqrt(bx.area() / n.max(1) as f64);
    if !ok || longest > limit {
        let (cell, distance) = worst(n, |i| {
            let (d, l) = (step(&read, i & !3), i & 3);
            (d.0.as_array()[l], d.1.as_array()[l])
        });
        return Err(MoveError::LargeMove {
            cell,
            distance,
            limit,
        });
    }
    let write = [
        &mut *cells.x,
        &mut *cells.y,
        &mut *motion.dx,
        &mut *motion.dy,
        &mut *motion.theta,
    ];
    let [vx, vy, fx, fy, th] = read;
    let mut jobs = Jobs::new();
    cut(
        write,
        [vx, vy, fx, fy, th, saved.x, saved.y],
        &ranges,
        &mut jobs,
    );
    each(par, &mut jobs, |j| {
        let [x, y, dx, dy, theta] = &mut j.write;
        let r = j.read;
        let [sx, sy] = [r[5], r[6]];
        for i in (0..x.len()).step_by(4) {
            let len = (x.len() - i).min(4);
            let (ddx, ddy) = step(&r, i);
            store(x, i, len, wrap4(load(sx, i, len) + ddx, lx));
            store(y, i, len, wrap4(load(sy, i, len) + ddy, ly));
            store(dx, i, len, load(dx, i, len) + ddx);
            store(dy, i, len, load(dy, i, len) + ddy);
        }
        theta.copy_from_slice(r[4]);
    });
    Ok(longest)
}

/// One part of a split per-cell pass: its range of the columns it writes and
/// reads, whether every move it made was finite (and within the move's limit,
/// if it has one), and the longest.
struct Cut<'a, const W: usize, const R: usize> {
    /// The first cell of the range.
    first: usize,
    write: [&'a mut [f64]; W],
    read: [&'a [f64]; R],
    ok: bool,
    longest: f64x4,
}

/// The parts of a pass over the cells ([`cut`]).
type Jobs<'a, const W: usize, const R: usize> =
    heapless::Vec<Cut<'a, W, R>, { parallel::MAX_PARTS }>;

/// Every column of `write` and `read` (each as long as the cells) cut at
/// `ranges` into `parts`, one part a range. Filled in place, not returned: a
/// returned `Vec` of room for every part was copied whole, some 10 KB twice a
/// step (callgrind: 10 instructions per cell-step at N = 1024).
fn cut<'a, const W: usize, const R: usize>(
    mut write: [&'a mut [f64]; W],
    mut read: [&'a [f64]; R],
    ranges: &[Range<usize>],
    parts: &mut Jobs<'a, W, R>,
) {
    for r in ranges {
        let write = core::array::from_fn(|k| {
            let (mine, rest) = core::mem::take(&mut write[k]).split_at_mut(r.len());
            write[k] = rest;
            mine
        });
        let read = core::array::from_fn(|k| {
            let (mine, rest) = read[k].split_at(r.len());
            read[k] = rest;
            mine
        });
        let _ = parts.push(Cut {
            first: r.start,
            write,
            read,
            ok: true,
            longest: f64x4::ZERO,
        });
    }
}

/// Runs `f` on every part: on this thread if there is one.
fn each<P: Parallel, J: Send>(par: &P, jobs: &mut [J], f: impl Fn(&mut J) + Sync) {
    if jobs.len() == 1 {
        f(&mut jobs[0]);
    } else {
        par.each(jobs, f);
    }
}

/// Whether every part's moves passed ([`Cut::ok`]), and the longest move of all.
fn found<const W: usize, const R: usize>(parts: &[Cut<'_, W, R>]) -> (bool, f64) {
    let ok = parts.iter().all(|p| p.ok);
    (
        ok,
        max_lane(parts.iter().fold(f64x4::ZERO, |m, p| m.max(p.longest))),
    )
}

/// Puts the cells back where [`heun_predict`] found them (the caller restores its
/// stream): the prediction is undone exactly.
pub fn heun_restore(cells: &mut CellsMut<'_>, saved: &Predictor<'_>) {
    cells.x.copy_from_slice(saved.x);
    cells.y.copy_from_slice(saved.y);
}

/// The padded lanes of a last, partial block zeroed: they are not cells.
#[inline(always)]
fn masked(d2: f64x4, len: usize) -> f64x4 {
    if len == 4 {
        d2
    } else {
        d2 * f64x4::new(core::array::from_fn(|l| if l < len { 1.0 } else { 0.0 }))
    }
}

/// The square root of the largest lane of squared moves.
#[inline(always)]
fn max_lane(d2: f64x4) -> f64 {
    let l = d2.as_array();
    libm::sqrt(l[0].max(l[1]).max(l[2]).max(l[3]))
}

/// The cell with the longest (or the first non-finite) move, on the rare path.
fn worst(n: usize, d: impl Fn(usize) -> (f64, f64)) -> (u32, f64) {
    let mut worst = (0u32, 0.0f64);
    for i in 0..n {
        let (x, y) = d(i);
        let dist = libm::sqrt(x * x + y * y);
        if !dist.is_finite() {
            return (i as u32, dist);
        }
        if dist > worst.1 {
            worst = (i as u32, dist);
        }
    }
    worst
}

#[inline(always)]
fn load(a: &[f64], i: usize, len: usize) -> f64x4 {
    if len == 4 {
        f64x4::new([a[i], a[i + 1], a[i + 2], a[i + 3]])
    } else {
        let mut v = [0.0; 4];
        v[..len].copy_from_slice(&a[i..i + len]);
        f64x4::new(v)
    }
}

#[inline(always)]
fn store(a: &mut [f64], i: usize, len: usize, v: f64x4) {
    // A constant length for whole blocks: a variable one was a call to memcpy
    // per column and block (11 instructions per cell-step, callgrind).
    if len == 4 {
        a[i..i + 4].copy_from_slice(v.as_array());
    } else {
        a[i..i + len].copy_from_slice(&v.as_array()[..len]);
    }
}

/// [`PeriodicBox::wrap`], four lanes at a time.
#[inline(always)]
fn wrap4(x: f64x4, l: f64) -> f64x4 {
    let l4 = f64x4::splat(l);
    let w = x
        .simd_lt(f64x4::ZERO)
        .select(x + l4, x.simd_ge(l4).select(x - l4, x));
    // x + l can round up to exactly l for tiny negative x.
    w.simd_ge(l4).select(f64x4::ZERO, w)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::Cells;
    use crate::rng::Purpose;
    use std::vec::Vec;

    /// Remembered tiles give the bits computed tiles give, step after step, as
    /// cells wander across tile edges and the box's wrap, including after the host
    /// forgets some slots; and the tile under a cell is the one its position names
    /// (counted here independently, from the box's side).
    #[test]
    fn remembered_tiles_read_what_computed_tiles_read() {
        let bx = PeriodicBox::new(6.0, 4.0).unwrap();
        let tiles = GaussianTiles::new(&bx, 11, 48, 32, 3.85, 0.2);
        let n = 300;
        let mut rng = Stream::new(2, 0, Purpose::Initial);
        let mut x: Vec<f64> = (0..n).map(|_| 6.0 * rng.uniform()).collect();
        let mut y: Vec<f64> = (0..n).map(|_| 4.0 * rng.uniform()).collect();
        let mut last = std::vec![RememberedTiles::FORGOTTEN; n];
        let (mut a, mut b) = (std::vec![0.0; n], std::vec![0.0; n]);
        let mut computed = 0;
        for step in 0..400 {
            let before = last.clone();
            RememberedTiles::new(tiles, &mut last).refresh(&x, &y, &mut a);
            computed += last.iter().zip(&before).filter(|(l, b)| l != b).count();
            tiles.refresh(&x, &y, &mut b);
            for k in 0..n {
                assert_eq!(a[k].to_bits(), b[k].to_bits(), "step {step} cell {k}");
                let (i, j) = ((x[k] / 6.0 * 48.0) as usize, (y[k] / 4.0 * 32.0) as usize);
                assert_eq!(a[k], tiles.value(i, j));
            }
            if step % 97 == 0 {
                last[step % n] = RememberedTiles::FORGOTTEN;
            }
            for k in 0..n {
                (x[k], y[k]) = bx.wrap(x[k] + 0.01 * rng.normal(), y[k] + 0.01 * rng.normal());
            }
        }
        // Tiles of 1/8 crossed by steps of 0.01: most refreshes remembered.
        assert!(
            computed > n && computed < 400 * n / 5,
            "{computed} computed"
        );
    }

    /// The vector integrator against the scalar equations with `libm`'s sine and
    /// cosine: agreement to a few ulps, and exactly the same wrapping.
    #[test]
    fn integrate_matches_scalar_equations() {
        let bx = PeriodicBox::new(7.0, 5.0).unwrap();
        let mut rng = Stream::new(1, 0, Purpose::Initial);
        for n in [1usize, 3, 4, 5, 17] {
            let col = |rng: &mut Stream, s: f64, o: f64| {
                (0..n).map(|_| o + s * rng.uniform()).collect::<Vec<f64>>()
            };
            let mut cells = Cells {
                x: col(&mut rng, 7.0, 0.0),
                y: col(&mut rng, 5.0, 0.0),
                p0: col(&mut rng, 0.0, 3.8),
                area: col(&mut rng, 0.0, 1.0),
                perimeter: col(&mut rng, 0.0, 3.8),
                fx: col(&mut rng, 20.0, -10.0),
                fy: col(&mut rng, 20.0, -10.0),
            };
            cells.x[0] = 1e-18; // wraps through the rounding guard
            let mut motion = Motion {
                theta: col(&mut rng, 2000.0, -1000.0),
                dx: col(&mut rng, 0.0, 0.5),
                dy: col(&mut rng, 0.0, -0.5),
            };
            let before = (cells.clone(), motion.clone());
            let mut noise = Stream::new(1, 0, Purpose::Noise);
            let act = Ballistic { v0: 0.3 };
            integrate(
                &bx,
                &mut cells.view_mut(),
                &mut motion.view_mut(),
                &act,
                0.01,
                1.5,
                &mut noise,
            )
            .unwrap();
            let mut short = motion.clone();
            short.dx.pop();
            let e = integrate(
                &bx,
                &mut cells.view_mut(),
                &mut short.view_mut(),
                &act,
                0.01,
                1.5,
                &mut noise,
            );
            assert!(matches!(
                e,
                Err(MoveError::Length(LengthError { buffer: "dx", .. }))
            ));
            for i in 0..n {
                let (c0, m0) = (&before.0, &before.1);
                let (s, c) = libm::sincos(m0.theta[i]);
                let ddx = 0.01 * (1.5 * c0.fx[i] + 0.3 * c);
                let ddy = 0.01 * (1.5 * c0.fy[i] + 0.3 * s);
                let (wx, wy) = bx.wrap(c0.x[i] + ddx, c0.y[i] + ddy);
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * (1.0 + b.abs());
                assert!(close(motion.dx[i] - m0.dx[i], ddx) && close(motion.dy[i] - m0.dy[i], ddy));
                assert!(
                    close(cells.x[i], wx) && close(cells.y[i], wy),
                    "{} vs {wx}",
                    cells.x[i]
                );
                assert!(bx.contains(cells.x[i], cells.y[i]));
            }
        }
    }

    /// Heun's two halves against the scalar equations: the prediction moves by
    /// `dt v` and saves what the correction needs, the correction moves by
    /// `dt (v + v*) / 2` from the start, and the polarities take Euler's draws.
    #[test]
    fn heun_matches_scalar_equations() {
        let bx = PeriodicBox::new(7.0, 5.0).unwrap();
        let mut rng = Stream::new(2, 0, Purpose::Initial);
        for n in [1usize, 3, 4, 5, 17] {
            let col = |rng: &mut Stream, s: f64, o: f64| {
                (0..n).map(|_| o + s * rng.uniform()).collect::<Vec<f64>>()
            };
            let mut cells = Cells {
                x: col(&mut rng, 7.0, 0.0),
                y: col(&mut rng, 5.0, 0.0),
                p0: col(&mut rng, 0.0, 3.8),
                area: col(&mut rng, 0.0, 1.0),
                perimeter: col(&mut rng, 0.0, 3.8),
                fx: col(&mut rng, 20.0, -10.0),
                fy: col(&mut rng, 20.0, -10.0),
            };
            let mut motion = Motion {
                theta: col(&mut rng, 20.0, -10.0),
                dx: col(&mut rng, 0.0, 0.5),
                dy: col(&mut rng, 0.0, -0.5),
            };
            let (c0, m0) = (cells.clone(), motion.clone());
            let act = Active {
                v0: 0.3,
                rotational_diffusion: 0.7,
            };
            let (dt, mu) = (0.01, 1.5);
            let mut buffer = std::vec![0.0; 5 * n];
            let mut saved = Predictor::split(&mut buffer, n).unwrap();
            let mut noise = Stream::new(1, 0, Purpose::Noise);
            let mut euler_noise = noise.clone();
            let theta = motion.theta.clone();
            let c = &mut cells.view_mut();
            heun_predict(&bx, c, &theta, &mut saved, &act, dt, mu, &mut noise).unwrap();
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * (1.0 + b.abs());
            let amp = libm::sqrt(2.0 * 0.7 * dt);
            let mut draws = block_stream(euler_noise.bits(), 0);
            for i in 0..n {
                let (s, c) = libm::sincos(m0.theta[i]);
                let (vx, vy) = (mu * c0.fx[i] + 0.3 * c, mu * c0.fy[i] + 0.3 * s);
                assert!(close(saved.vx[i], vx) && close(saved.vy[i], vy));
                let (wx, wy) = bx.wrap(c0.x[i] + dt * vx, c0.y[i] + dt * vy);
                assert!(close(cells.x[i], wx) && close(cells.y[i], wy));
                assert_eq!((saved.x[i], saved.y[i]), (c0.x[i], c0.y[i]));
                let drawn = m0.theta[i] + amp * draws.normal();
                assert_eq!(saved.theta[i], drawn);
            }
            assert_eq!(motion, m0, "the prediction commits nothing");
            // New forces at the predicted positions, then the correction.
            cells.fx = col(&mut rng, 20.0, -10.0);
            cells.fy = col(&mut rng, 20.0, -10.0);
            let c1 = cells.clone();
            let c = &mut cells.view_mut();
            heun_correct(&bx, c, &mut motion.view_mut(), &saved, &act, dt, mu).unwrap();
            for i in 0..n {
                let (s, c) = libm::sincos(saved.theta[i]);
                let (vx, vy) = (mu * c1.fx[i] + 0.3 * c, mu * c1.fy[i] + 0.3 * s);
                let ddx = 0.5 * dt * (saved.vx[i] + vx);
                let ddy = 0.5 * dt * (saved.vy[i] + vy);
                let (wx, wy) = bx.wrap(c0.x[i] + ddx, c0.y[i] + ddy);
                assert!(close(cells.x[i], wx) && close(cells.y[i], wy));
                assert!(close(motion.dx[i] - m0.dx[i], ddx) && close(motion.dy[i] - m0.dy[i], ddy));
                assert_eq!(motion.theta[i], saved.theta[i]);
                assert!(bx.contains(cells.x[i], cells.y[i]));
            }
            // Restoring after a prediction gives the start back, bit for bit.
            let mut again = c0.clone();
            let mut noise = Stream::new(1, 0, Purpose::Noise);
            let c = &mut again.view_mut();
            heun_predict(&bx, c, &theta, &mut saved, &act, dt, mu, &mut noise).unwrap();
            heun_restore(&mut again.view_mut(), &saved);
            assert_eq!(again, c0);
        }
    }

    /// Heun refuses a blown-up prediction (restoring the cells) and a blown-up
    /// correction (committing nothing), naming the cell.
    #[test]
    fn heun_refuses_large_moves() {
        let bx = PeriodicBox::new(4.0, 4.0).unwrap();
        let n = 16;
        let mut cells = Cells {
            x: (0..n).map(|i| (i % 4) as f64 + 0.5).collect::<Vec<f64>>(),
            y: (0..n).map(|i| (i / 4) as f64 + 0.5).collect(),
            p0: std::vec![3.8; n],
            area: std::vec![1.0; n],
            perimeter: std::vec![3.8; n],
            fx: std::vec![0.0; n],
            fy: std::vec![0.0; n],
        };
        let mut motion = Motion {
            theta: std::vec![0.0; n],
            dx: std::vec![0.0; n],
            dy: std::vec![0.0; n],
        };
        let mut buffer = std::vec![0.0; 5 * n];
        let mut saved = Predictor::split(&mut buffer, n).unwrap();
        let mut noise = Stream::new(1, 0, Purpose::Noise);
        let theta = motion.theta.clone();
        let c0 = cells.clone();
        cells.fx[5] = 30.0;
        cells.fy[5] = 40.0;
        let e = heun_predict(
            &bx,
            &mut cells.view_mut(),
            &theta,
            &mut saved,
            &Passive,
            0.1,
            1.0,
            &mut noise,
        );
        assert_eq!(
            e,
            Err(MoveError::LargeMove {
                cell: 5,
                distance: 5.0,
                limit: 2.0
            })
        );
        assert_eq!((&cells.x, &cells.y), (&c0.x, &c0.y));
        cells.fx[5] = 0.0;
        cells.fy[5] = 0.0;
        heun_predict(
            &bx,
            &mut cells.view_mut(),
            &theta,
            &mut saved,
            &Passive,
            0.1,
            1.0,
            &mut noise,
        )
        .unwrap();
        cells.fx[9] = f64::NAN;
        let m0 = motion.clone();
        let e = heun_correct(
            &bx,
            &mut cells.view_mut(),
            &mut motion.view_mut(),
            &saved,
            &Passive,
            0.1,
            1.0,
        );
        assert!(
            matches!(e, Err(MoveError::LargeMove { cell: 9, .. })),
            "{e:?}"
        );
        assert_eq!(motion, m0);
        assert!(matches!(
            Predictor::split(&mut [0.0; 9], 2),
            Err(LengthError {
                buffer: "predictor",
                expected: 10,
                found: 9
            })
        ));
    }

    /// A move of more than half the mean spacing is an error naming the cell; the
    /// capped variant shortens it instead, keeping its direction.
    #[test]
    fn large_moves_are_refused_or_capped() {
        let bx = PeriodicBox::new(4.0, 4.0).unwrap();
        let n = 16;
        let mut cells = Cells {
            x: (0..n).map(|i| (i % 4) as f64 + 0.5).collect::<Vec<f64>>(),
            y: (0..n).map(|i| (i / 4) as f64 + 0.5).collect(),
            p0: std::vec![3.8; n],
            area: std::vec![1.0; n],
            perimeter: std::vec![3.8; n],
            fx: std::vec![0.0; n],
            fy: std::vec![0.0; n],
        };
        cells.fx[5] = 30.0;
        cells.fy[5] = 40.0;
        let mut motion = Motion {
            theta: std::vec![0.0; n],
            dx: std::vec![0.0; n],
            dy: std::vec![0.0; n],
        };
        let mut noise = Stream::new(1, 0, Purpose::Noise);
        let (c0, m0) = (cells.clone(), motion.clone());
        let (c1, m1) = (cells.clone(), motion.clone());
        let e = integrate(
            &bx,
            &mut cells.view_mut(),
            &mut motion.view_mut(),
            &Passive,
            0.1,
            1.0,
            &mut noise,
        );
        assert_eq!(
            e,
            Err(MoveError::LargeMove {
                cell: 5,
                distance: 5.0,
                limit: 2.0
            })
        );
        let (mut cells, mut motion) = (c0.clone(), m0.clone());
        integrate_capped(
            &bx,
            &mut cells.view_mut(),
            &mut motion.view_mut(),
            &Passive,
            0.1,
            1.0,
            0.05,
            &mut noise,
        )
        .unwrap();
        assert!((motion.dx[5] - 0.03).abs() < 1e-15 && (motion.dy[5] - 0.04).abs() < 1e-15);
        assert_eq!(motion.dx[4], 0.0);
        let (mut cells, mut motion) = (c0, m0);
        cells.fx[2] = f64::NAN;
        let e = integrate_capped(
            &bx,
            &mut cells.view_mut(),
            &mut motion.view_mut(),
            &Passive,
            0.1,
            1.0,
            0.05,
            &mut noise,
        );
        assert!(
            matches!(e, Err(MoveError::LargeMove { cell: 2, .. })),
            "{e:?}"
        );
        // An infinite force is refused when capped too (capping it gave 0 x inf).
        let (mut cells, mut motion) = (c1.clone(), m1.clone());
        cells.fx[9] = f64::INFINITY;
        let e = integrate_capped(
            &bx,
            &mut cells.view_mut(),
            &mut motion.view_mut(),
            &Passive,
            0.1,
            1.0,
            0.05,
            &mut noise,
        );
        assert!(
            matches!(e, Err(MoveError::LargeMove { cell: 9, .. })),
            "{e:?}"
        );
        // The padded lanes of a last, partial block are not cells: 13 cells with
        // propulsion and forces that cancel it move nowhere, and nothing is "longest".
        let n = 13;
        let mut cells = Cells {
            x: (0..n).map(|i| 0.3 * i as f64).collect::<Vec<f64>>(),
            y: std::vec![1.0; n],
            p0: std::vec![3.8; n],
            area: std::vec![1.0; n],
            perimeter: std::vec![3.8; n],
            fx: std::vec![-0.5; n],
            fy: std::vec![0.0; n],
        };
        let mut motion = Motion {
            theta: std::vec![0.0; n],
            dx: std::vec![0.0; n],
            dy: std::vec![0.0; n],
        };
        let act = Ballistic { v0: 0.5 };
        let longest = integrate(
            &bx,
            &mut cells.view_mut(),
            &mut motion.view_mut(),
            &act,
            0.1,
            1.0,
            &mut noise,
        )
        .unwrap();
        assert_eq!(longest, 0.0);
    }
}
