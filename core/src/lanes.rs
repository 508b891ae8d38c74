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
use wide::{f32x4, f32x8, f64x2, f64x4, u64x4};

/// Sine and cosine of four angles, with the bits of `wide`'s `f64x4::sin_cos`
/// (the vector class library's reduction by `π/2` in three parts and Cephes'
/// polynomials) for every `|x| < 2^50`; other lanes (and NaN) go through it.
/// (`tests::sin_cos_has_wides_bits` holds it to the `wide` this builds with.)
///
/// On AVX2, which has no f64 → i64 conversion, `wide` converts the quadrant
/// lane by lane; here its low two bits, all the signs and the swap need, are
/// read from the mantissa of `y + 2^52` (exact for the integer `0 ≤ y < 2^52`).
/// At N = 1024 that took the move stage from 8.5-9.2 to 7.0-7.4 ns per
/// cell-step (docs/benchmarks.md, "The polarity's sine and cosine").
// Cephes' coefficients as published: each rounds to the double `wide` uses.
#[allow(clippy::excessive_precision)]
#[inline(always)]
pub(crate) fn sin_cos(x: f64x4) -> (f64x4, f64x4) {
    let xa = x.abs();
    if !xa.simd_lt(f64x4::splat(LARGE_ANGLE)).all() {
        return x.sin_cos();
    }
    let s = |c: [f64; 6]| c.map(f64x4::splat);
    let sin_c = s([
        -1.666_666_666_666_663_072_95e-1,
        8.333_333_333_322_118_588_78e-3,
        -1.984_126_982_958_953_859_96e-4,
        2.755_731_362_138_572_452_13e-6,
        -2.505_074_776_285_780_728_66e-8,
        1.589_623_015_765_465_680_60e-10,
    ]);
    let cos_c = s([
        4.166_666_666_666_659_292_18e-2,
        -1.388_888_888_887_305_641_16e-3,
        2.480_158_728_885_170_453_48e-5,
        -2.755_731_417_929_673_881_12e-7,
        2.087_570_084_197_473_167_78e-9,
        -1.135_853_652_138_768_173_00e-11,
    ]);
    // π/2 as the sum of three doubles, for a reduction exact to about 2^-100.
    let [p1, p2, p3] = [
        7.853_981_554_508_209_228_515_625e-1 * 2.0,
        7.946_627_356_147_928_367_14e-9 * 2.0,
        3.061_616_997_868_382_943_07e-17 * 2.0,
    ]
    .map(f64x4::splat);
    let y = (xa * f64x4::splat(2.0 / core::f64::consts::PI)).round_ties_even();
    let q = (y + f64x4::splat(TWO_52)).to_bits();
    let r = y.mul_neg_add(p3, y.mul_neg_add(p2, y.mul_neg_add(p1, xa)));
    let r2 = r * r;
    // Degree 5 in r², in the grouping `wide` evaluates.
    let poly = |c: [f64x4; 6]| {
        let (z2, z4) = (r2 * r2, (r2 * r2) * (r2 * r2));
        c[3].mul_add(r2, c[2]).mul_add(
            z2,
            c[5].mul_add(r2, c[4]).mul_add(z4, c[1].mul_add(r2, c[0])),
        )
    };
    let sin_r = (r * r2).mul_add(poly(sin_c), r);
    let one = f64x4::splat(1.0);
    let cos_r = (r2 * r2).mul_add(poly(cos_c), r2.mul_neg_add(f64x4::splat(0.5), one));
    let swap = f64x4::from_bits((q & u64x4::splat(1)).simd_eq(u64x4::splat(1)));
    let sign = f64x4::splat(-0.0).to_bits();
    let sin_sign = f64x4::from_bits(((q << 62) ^ x.to_bits()) & sign);
    let cos_sign = f64x4::from_bits(((q + u64x4::splat(1)) & u64x4::splat(2)) << 62);
    (
        swap.select(cos_r, sin_r) ^ sin_sign,
        swap.select(sin_r, cos_r) ^ cos_sign,
    )
}

/// Where [`sin_cos`] hands its lanes to `wide`'s.
const LARGE_ANGLE: f64 = (1u64 << 50) as f64;
/// `2^52`: its sum with an integer below it holds the integer in its mantissa.
const TWO_52: f64 = (1u64 << 52) as f64;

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
    /// Two columns at once from pairs, lane `l`'s at `at(l)`: for f64x4 four
    /// 16-byte loads and two shuffles, not eight loads and their inserts.
    ///
    /// # Safety
    ///
    /// Every `at(l)`, `l < N`, is valid for reads.
    #[inline(always)]
    unsafe fn pairs(at: impl Fn(usize) -> *const [f64; 2]) -> (Self, Self) {
        // SAFETY: the caller's promise.
        (
            Self::gather(|l| unsafe { (*at(l))[0] }),
            Self::gather(|l| unsafe { (*at(l))[1] }),
        )
    }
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
    /// Adds `(a[k][l], b[k][l])` to the pair at `at(l, k)`, lane by lane in
    /// ascending order and, within a lane, corner by corner: the order of a
    /// scalar loop over the triangles, so the sums' bits are its bits.
    ///
    /// # Safety
    ///
    /// Every `at(l, k)`, `l < N`, `k < 3`, is valid for reads and writes.
    #[inline(always)]
    unsafe fn add_pairs(a: [Self; 3], b: [Self; 3], at: impl Fn(usize, usize) -> *mut [f64; 2]) {
        let (a, b) = (a.map(Self::widen), b.map(Self::widen));
        for l in 0..Self::N {
            for k in 0..3 {
                // SAFETY: the caller's promise.
                let p = unsafe { &mut *at(l, k) };
                p[0] += a[k][l];
                p[1] += b[k][l];
            }
        }
    }
    /// [`Lanes::difference`] of both coordinates, from pairs `(x, y)`: `l` and
    /// `half` the box's sides and half-sides.
    ///
    /// # Safety
    ///
    /// Every `to(l)` and `from(l)`, `l < N`, is valid for reads.
    #[inline(always)]
    unsafe fn differences(
        to: impl Fn(usize) -> *const [f64; 2],
        from: impl Fn(usize) -> *const [f64; 2],
        l: [f64; 2],
        half: [f64; 2],
    ) -> (Self, Self) {
        // SAFETY: the caller's promise.
        let c = |p: *const [f64; 2], k: usize| unsafe { (*p)[k] };
        (
            Self::difference(|i| c(to(i), 0), |i| c(from(i), 0), l[0], half[0]),
            Self::difference(|i| c(to(i), 1), |i| c(from(i), 1), l[1], half[1]),
        )
    }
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
    // Without AVX, the trait's default (the same values).
    #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
    #[inline(always)]
    unsafe fn pairs(at: impl Fn(usize) -> *const [f64; 2]) -> (Self, Self) {
        // Lanes 0 and 2's pairs in one vector, 1 and 3's in another: unpacking
        // their halves then gives the lanes in order. (Built from arrays, the
        // compiler loaded each value on its own.)
        use core::arch::x86_64::{
            __m256d, _mm_loadu_pd, _mm256_set_m128d, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
        };
        // SAFETY: the caller's promise; the intrinsics' target feature, AVX,
        // is enabled (cfg above); an f64x4 is an __m256d.
        unsafe {
            let half = |l: usize| _mm_loadu_pd(at(l).cast::<f64>());
            let (even, odd) = (
                _mm256_set_m128d(half(2), half(0)),
                _mm256_set_m128d(half(3), half(1)),
            );
            let lanes = |v: __m256d| core::mem::transmute::<__m256d, f64x4>(v);
            (
                lanes(_mm256_unpacklo_pd(even, odd)),
                lanes(_mm256_unpackhi_pd(even, odd)),
            )
        }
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
    // Without AVX, the trait's default (the same additions).
    #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
    #[inline(always)]
    unsafe fn add_pairs(a: [Self; 3], b: [Self; 3], at: impl Fn(usize, usize) -> *mut [f64; 2]) {
        // Each corner's lanes 0 and 2 in one vector's halves, 1 and 3 in
        // another's; each half then one 16-byte add to its cell.
        use core::arch::x86_64::{
            __m256d, _mm_add_pd, _mm_loadu_pd, _mm_storeu_pd, _mm256_castpd256_pd128,
            _mm256_extractf128_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
        };
        // SAFETY: the caller's promise; the intrinsics' target feature,
        // AVX, is enabled (cfg above); an f64x4 is an __m256d.
        unsafe {
            let m = |v: f64x4| core::mem::transmute::<f64x4, __m256d>(v);
            let even = [0, 1, 2].map(|k| _mm256_unpacklo_pd(m(a[k]), m(b[k])));
            let odd = [0, 1, 2].map(|k| _mm256_unpackhi_pd(m(a[k]), m(b[k])));
            for l in 0..4 {
                for k in 0..3 {
                    let half = match l {
                        0 => _mm256_castpd256_pd128(even[k]),
                        1 => _mm256_castpd256_pd128(odd[k]),
                        2 => _mm256_extractf128_pd::<1>(even[k]),
                        _ => _mm256_extractf128_pd::<1>(odd[k]),
                    };
                    let p = at(l, k).cast::<f64>();
                    _mm_storeu_pd(p, _mm_add_pd(_mm_loadu_pd(p), half));
                }
            }
        }
    }
    #[inline(always)]
    unsafe fn differences(
        to: impl Fn(usize) -> *const [f64; 2],
        from: impl Fn(usize) -> *const [f64; 2],
        l: [f64; 2],
        half: [f64; 2],
    ) -> (Self, Self) {
        // SAFETY: the caller's promise.
        let ((tx, ty), (fx, fy)) = unsafe { (Self::pairs(to), Self::pairs(from)) };
        (
            min_image4(tx - fx, l[0], half[0]),
            min_image4(ty - fy, l[1], half[1]),
        )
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::hashed_u64;

    /// The quadrant read from the mantissa gives `wide`'s bits wherever it is
    /// used, and hands every other lane to `wide`.
    #[test]
    fn sin_cos_has_wides_bits() {
        let mut k = 0;
        let mut draw = || {
            k += 1;
            (hashed_u64(17, k) >> 11) as f64 / (1u64 << 53) as f64
        };
        let half_pi = core::f64::consts::FRAC_PI_2;
        let mut angles = [0.0f64; 4];
        for case in 0..400_000 {
            for a in &mut angles {
                let u = draw();
                *a = match case % 8 {
                    // Polarities: a random walk from [-π, π).
                    0 => (u - 0.5) * 8.0 * core::f64::consts::PI,
                    1 => (u - 0.5) * 2e3,
                    // Every scale up to the hand-over and past it.
                    2 => (u - 0.5) * 2f64.powf(draw() * 56.0 - 4.0),
                    // Near the middle of a quadrant, where the quadrant's rounding
                    // tips, and near its ends.
                    3 => ((draw() * 1e4).floor() + 0.5) * half_pi * (1.0 + (u - 0.5) * 1e-15),
                    4 => (draw() * 1e4).floor() * half_pi * (1.0 + (u - 0.5) * 1e-15),
                    5 => (u - 0.5) * 1e-300,
                    6 => (LARGE_ANGLE * (1.0 + (u - 0.5) * 1e-3)).copysign(draw() - 0.5),
                    _ => [
                        0.0,
                        -0.0,
                        f64::NAN,
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                        f64::MIN_POSITIVE,
                    ][(u * 6.0) as usize],
                };
            }
            let x = f64x4::new(angles);
            let ((s, c), (ws, wc)) = (sin_cos(x), x.sin_cos());
            let bits = |v: f64x4| v.to_array().map(f64::to_bits);
            assert!(
                bits(s) == bits(ws) && bits(c) == bits(wc),
                "{angles:?}: {:?} {:?} against {:?} {:?}",
                s.to_array(),
                c.to_array(),
                ws.to_array(),
                wc.to_array()
            );
        }
    }
}
