//! One arithmetic vocabulary for scalar and SIMD kernels.
//!
//! Every per-triangle kernel is written once, generic over [`Real`], and instantiated
//! for `f64` (the scalar reference) and `wide::f64x4` (four triangles per call), and
//! for `f32` and `wide::f32x8` (eight), the f32 kernels of [`crate::Precision::F32`].
//! Each pair evaluates the same expression tree with correctly rounded operations,
//! so the SIMD path reproduces its scalar reference bit for bit; the tests check
//! that. The force kernel fuses its multiply-adds ([`Real::mul_add`]) on builds
//! with FMA, in both lanes alike; the geometry, whose error bounds certify the
//! mesh, rounds every product (fusing it gained nothing measurable). Positions are always f64: an f32 kernel rounds each
//! triangle's edge vectors, taken in f64 from its first vertex, and nothing before.

use crate::periodic::shift;
use core::ops::{Add, Mul, Neg, Sub};
use wide::{f32x4, f32x8, f64x2, f64x4};

/// A float or a vector of floats.
pub trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self>
{
    /// The unit roundoff of the lanes' arithmetic beyond f64's: 0 for f64, and
    /// `f32::EPSILON` for f32 (the error bounds of [`crate::geometry`] add it).
    const ROUNDING: f64;
    /// Every lane set to `v` (rounded to the lanes' precision).
    fn splat(v: f64) -> Self;
    /// Lane-wise square root, correctly rounded.
    fn sqrt(self) -> Self;
    /// Lane-wise reciprocal `1 / self`, correctly rounded.
    fn recip(self) -> Self;
    /// Lane-wise `if self > o { self } else { o }`.
    fn max(self, o: Self) -> Self;
    /// Lane-wise absolute value.
    fn abs(self) -> Self;
    /// Lane-wise `if self > limit { above } else { otherwise }` (NaN: `otherwise`).
    fn select_gt(self, limit: Self, above: Self, otherwise: Self) -> Self;
    /// Lane-wise `self * b + c`: one rounding on builds with FMA, two without, for
    /// scalar and vector lanes alike (so a kernel and its scalar reference agree on
    /// every build).
    fn mul_add(self, b: Self, c: Self) -> Self;
}

impl Real for f64 {
    const ROUNDING: f64 = 0.0;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    // Through wide, not libm: libm's is an inline-asm legacy-SSE `sqrtsd`, which
    // costs an AVX-SSE transition among the kernels' AVX instructions. Both are
    // correctly rounded: the same bits.
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64x2::splat(self).sqrt().as_array()[0]
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        if self > o { self } else { o }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn select_gt(self, limit: Self, above: Self, otherwise: Self) -> Self {
        if self > limit { above } else { otherwise }
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        f64x2::splat(self)
            .mul_add(f64x2::splat(b), f64x2::splat(c))
            .as_array()[0]
    }
}

impl Real for f64x4 {
    const ROUNDING: f64 = 0.0;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        f64x4::splat(v)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64x4::sqrt(self)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        f64x4::ONE / self
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.simd_gt(o).select(self, o)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64x4::abs(self)
    }
    #[inline(always)]
    fn select_gt(self, limit: Self, above: Self, otherwise: Self) -> Self {
        self.simd_gt(limit).select(above, otherwise)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        f64x4::mul_add(self, b, c)
    }
}

impl Real for f32 {
    const ROUNDING: f64 = f32::EPSILON as f64;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v as f32
    }
    // Through wide, as f64's: the same correctly rounded bits as the vector lanes.
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32x4::splat(self).sqrt().as_array()[0]
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        if self > o { self } else { o }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline(always)]
    fn select_gt(self, limit: Self, above: Self, otherwise: Self) -> Self {
        if self > limit { above } else { otherwise }
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        f32x4::splat(self)
            .mul_add(f32x4::splat(b), f32x4::splat(c))
            .as_array()[0]
    }
}

impl Real for f32x8 {
    const ROUNDING: f64 = f32::EPSILON as f64;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        f32x8::splat(v as f32)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32x8::sqrt(self)
    }
    // A division, not `f32x8::recip`: that is an approximation (`rcpps`).
    #[inline(always)]
    fn recip(self) -> Self {
        f32x8::ONE / self
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.simd_gt(o).select(self, o)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32x8::abs(self)
    }
    #[inline(always)]
    fn select_gt(self, limit: Self, above: Self, otherwise: Self) -> Self {
        self.simd_gt(limit).select(above, otherwise)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        f32x8::mul_add(self, b, c)
    }
}

/// [`shift`] (the periodic shift of [`crate::PeriodicBox::min_image`]) on four
/// lanes.
#[inline(always)]
fn min_image4(d: f64x4, l: f64, half: f64) -> f64x4 {
    let hi = d.simd_gt(f64x4::splat(half));
    let lo = d.simd_lt(f64x4::splat(-half));
    let l = f64x4::splat(l);
    hi.select(d - l, lo.select(d + l, d))
}

/// Eight f64 rounded to f32, in two vector conversions.
#[inline(always)]
fn narrow(lo: [f64; 4], hi: [f64; 4]) -> f32x8 {
    f32x8::new([
        lo[0] as f32,
        lo[1] as f32,
        lo[2] as f32,
        lo[3] as f32,
        hi[0] as f32,
        hi[1] as f32,
        hi[2] as f32,
        hi[3] as f32,
    ])
}

/// One row of the shape cache ([`crate::geometry::ShapeRow`]): the bits of four
/// f64 or eight f32 lanes, aligned as a vector.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct ShapeRow(pub(crate) [u64; 4]);

impl ShapeRow {
    /// The row as eight f32 lanes' bits (the layout both f32 kinds share).
    #[inline(always)]
    fn halves(self) -> [u32; 8] {
        // SAFETY: two arrays of plain integers, 32 bytes each.
        unsafe { core::mem::transmute(self.0) }
    }
    #[inline(always)]
    fn from_halves(h: [u32; 8]) -> Self {
        // SAFETY: as in `halves`.
        Self(unsafe { core::mem::transmute::<[u32; 8], [u64; 4]>(h) })
    }
}

/// A number type that can be loaded from and stored to `N` scalar lanes.
pub(crate) trait Lanes: Real {
    const N: usize;
    /// The lanes of this arithmetic's vector blocks (4 for f64, 8 for f32), for
    /// scalar and vector alike: a cached shape's block width.
    const BLOCK: usize;
    /// The lanes from a row of the shape cache (vectors; a scalar reads lane 0).
    fn load(row: &ShapeRow) -> Self;
    /// Writes the lanes to `row` (vectors, `lane` 0), or a scalar to lane `lane`
    /// of a row of its vector's width.
    fn store(self, row: &mut ShapeRow, lane: usize);
    /// The one-lane type of the same arithmetic, for a range's tail.
    type Scalar: Lanes<Scalar = Self::Scalar>;
    /// The lanes as f64, indexed by lane.
    type Wide: Copy + core::ops::Index<usize, Output = f64>;
    fn gather(f: impl Fn(usize) -> f64) -> Self;
    /// Every lane as f64, at once (for f32, two vector conversions rather than
    /// one per lane).
    fn widen(self) -> Self::Wide;
    /// `to - from` per lane, shifted to its minimum image in f64, then rounded to
    /// the lanes' precision.
    fn difference(
        to: impl Fn(usize) -> f64,
        from: impl Fn(usize) -> f64,
        l: f64,
        half: f64,
    ) -> Self;
    /// `value - base * unit` per lane in f64, then rounded to the lanes'
    /// precision: a small excess (a relaxed cell's `A - A_0`) keeps f64's digits.
    fn excess(value: impl Fn(usize) -> f64, base: impl Fn(usize) -> f64, unit: f64) -> Self;
    /// A bit per lane, lane `l` at bit `l`: whether `self > bound` there (not
    /// where either is NaN).
    fn above(self, bound: Self) -> u32;
}

impl Lanes for f64 {
    const N: usize = 1;
    const BLOCK: usize = 4;
    #[inline(always)]
    fn load(row: &ShapeRow) -> Self {
        f64::from_bits(row.0[0])
    }
    #[inline(always)]
    fn store(self, row: &mut ShapeRow, lane: usize) {
        row.0[lane] = self.to_bits();
    }
    type Scalar = f64;
    type Wide = [f64; 1];
    #[inline(always)]
    fn gather(f: impl Fn(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn widen(self) -> [f64; 1] {
        [self]
    }
    #[inline(always)]
    fn difference(
        to: impl Fn(usize) -> f64,
        from: impl Fn(usize) -> f64,
        l: f64,
        half: f64,
    ) -> Self {
        shift(to(0) - from(0), l, half)
    }
    #[inline(always)]
    fn excess(value: impl Fn(usize) -> f64, base: impl Fn(usize) -> f64, unit: f64) -> Self {
        value(0) - base(0) * unit
    }
    #[inline(always)]
    fn above(self, bound: Self) -> u32 {
        u32::from(self > bound)
    }
}

impl Lanes for f64x4 {
    const N: usize = 4;
    const BLOCK: usize = 4;
    #[inline(always)]
    fn load(row: &ShapeRow) -> Self {
        f64x4::new(row.0.map(f64::from_bits))
    }
    #[inline(always)]
    fn store(self, row: &mut ShapeRow, _: usize) {
        row.0 = self.to_array().map(f64::to_bits);
    }
    type Scalar = f64;
    type Wide = [f64; 4];
    #[inline(always)]
    fn gather(f: impl Fn(usize) -> f64) -> Self {
        f64x4::new([f(0), f(1), f(2), f(3)])
    }
    #[inline(always)]
    fn widen(self) -> [f64; 4] {
        self.to_array()
    }
    #[inline(always)]
    fn difference(
        to: impl Fn(usize) -> f64,
        from: impl Fn(usize) -> f64,
        l: f64,
        half: f64,
    ) -> Self {
        min_image4(Self::gather(to) - Self::gather(from), l, half)
    }
    #[inline(always)]
    fn excess(value: impl Fn(usize) -> f64, base: impl Fn(usize) -> f64, unit: f64) -> Self {
        Self::gather(value) - Self::gather(base) * f64x4::splat(unit)
    }
    #[inline(always)]
    fn above(self, bound: Self) -> u32 {
        self.simd_gt(bound).to_bitmask()
    }
}

impl Lanes for f32 {
    const N: usize = 1;
    const BLOCK: usize = 8;
    #[inline(always)]
    fn load(row: &ShapeRow) -> Self {
        f32::from_bits(row.halves()[0])
    }
    #[inline(always)]
    fn store(self, row: &mut ShapeRow, lane: usize) {
        let mut h = row.halves();
        h[lane] = self.to_bits();
        *row = ShapeRow::from_halves(h);
    }
    type Scalar = f32;
    type Wide = [f64; 1];
    #[inline(always)]
    fn gather(f: impl Fn(usize) -> f64) -> Self {
        f(0) as f32
    }
    #[inline(always)]
    fn widen(self) -> [f64; 1] {
        [self as f64]
    }
    #[inline(always)]
    fn difference(
        to: impl Fn(usize) -> f64,
        from: impl Fn(usize) -> f64,
        l: f64,
        half: f64,
    ) -> Self {
        shift(to(0) - from(0), l, half) as f32
    }
    #[inline(always)]
    fn excess(value: impl Fn(usize) -> f64, base: impl Fn(usize) -> f64, unit: f64) -> Self {
        (value(0) - base(0) * unit) as f32
    }
    #[inline(always)]
    fn above(self, bound: Self) -> u32 {
        u32::from(self > bound)
    }
}

impl Lanes for f32x8 {
    const N: usize = 8;
    const BLOCK: usize = 8;
    #[inline(always)]
    fn load(row: &ShapeRow) -> Self {
        f32x8::new(row.halves().map(f32::from_bits))
    }
    #[inline(always)]
    fn store(self, row: &mut ShapeRow, _: usize) {
        *row = ShapeRow::from_halves(self.to_array().map(f32::to_bits));
    }
    type Scalar = f32;
    type Wide = [f64; 8];
    #[inline(always)]
    fn gather(f: impl Fn(usize) -> f64) -> Self {
        narrow([f(0), f(1), f(2), f(3)], [f(4), f(5), f(6), f(7)])
    }
    #[inline(always)]
    fn widen(self) -> [f64; 8] {
        let a = self.to_array();
        [
            a[0] as f64,
            a[1] as f64,
            a[2] as f64,
            a[3] as f64,
            a[4] as f64,
            a[5] as f64,
            a[6] as f64,
            a[7] as f64,
        ]
    }
    // In two f64 halves, as f64x4's, rounded only at the end. Written out: as a
    // closure the halves were not inlined (perf: 30% of the f32 step).
    #[inline(always)]
    fn difference(
        to: impl Fn(usize) -> f64,
        from: impl Fn(usize) -> f64,
        l: f64,
        half: f64,
    ) -> Self {
        let lo = f64x4::new([to(0), to(1), to(2), to(3)])
            - f64x4::new([from(0), from(1), from(2), from(3)]);
        let hi = f64x4::new([to(4), to(5), to(6), to(7)])
            - f64x4::new([from(4), from(5), from(6), from(7)]);
        let (lo, hi) = (min_image4(lo, l, half), min_image4(hi, l, half));
        narrow(lo.to_array(), hi.to_array())
    }
    #[inline(always)]
    fn excess(value: impl Fn(usize) -> f64, base: impl Fn(usize) -> f64, unit: f64) -> Self {
        let unit = f64x4::splat(unit);
        let lo = f64x4::new([value(0), value(1), value(2), value(3)])
            - f64x4::new([base(0), base(1), base(2), base(3)]) * unit;
        let hi = f64x4::new([value(4), value(5), value(6), value(7)])
            - f64x4::new([base(4), base(5), base(6), base(7)]) * unit;
        narrow(lo.to_array(), hi.to_array())
    }
    #[inline(always)]
    fn above(self, bound: Self) -> u32 {
        self.simd_gt(bound).to_bitmask()
    }
}

/// A 2-vector of lanes.
#[derive(Clone, Copy)]
pub(crate) struct V2<R> {
    pub x: R,
    pub y: R,
}

impl<R: Real> V2<R> {
    #[inline(always)]
    pub fn new(x: R, y: R) -> Self {
        Self { x, y }
    }
    #[inline(always)]
    pub fn dot(self, o: Self) -> R {
        self.x * o.x + self.y * o.y
    }
    #[inline(always)]
    pub fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y)
    }
    #[inline(always)]
    pub fn scale(self, s: R) -> Self {
        Self::new(self.x * s, self.y * s)
    }
}
