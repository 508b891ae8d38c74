//! One arithmetic vocabulary for scalar and SIMD kernels.
//!
//! Every per-triangle kernel is written once, generic over [`Real`], and instantiated
//! for `f64` (the scalar reference) and `wide::f64x4` (four triangles per call). Both
//! evaluate the same expression tree with correctly rounded operations and no fused
//! multiply-add, so the SIMD path reproduces the reference bit for bit; the tests
//! check that.

use core::ops::{Add, Mul, Neg, Sub};
use wide::f64x4;

/// A float or a vector of floats.
pub trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self>
{
    /// Every lane set to `v`.
    fn splat(v: f64) -> Self;
    /// Lane-wise square root, correctly rounded.
    fn sqrt(self) -> Self;
    /// Lane-wise reciprocal `1 / self`, correctly rounded.
    fn recip(self) -> Self;
    /// The periodic shift of [`crate::PeriodicBox::min_image`], lane-wise.
    fn min_image(self, l: f64, half: f64) -> Self;
    /// Lane-wise `if self > o { self } else { o }`.
    fn max(self, o: Self) -> Self;
    /// Lane-wise absolute value.
    fn abs(self) -> Self;
    /// Lane-wise `if self > limit { above } else { otherwise }` (NaN: `otherwise`).
    fn select_gt(self, limit: Self, above: Self, otherwise: Self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    // Through wide, not libm: libm's is an inline-asm legacy-SSE `sqrtsd`, which
    // costs an AVX-SSE transition among the kernels' AVX instructions. Both are
    // correctly rounded: the same bits.
    #[inline(always)]
    fn sqrt(self) -> Self {
        wide::f64x2::splat(self).sqrt().as_array()[0]
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline(always)]
    fn min_image(self, l: f64, half: f64) -> Self {
        if self > half {
            self - l
        } else if self < -half {
            self + l
        } else {
            self
        }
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
}

impl Real for f64x4 {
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
    fn min_image(self, l: f64, half: f64) -> Self {
        let hi = self.simd_gt(f64x4::splat(half));
        let lo = self.simd_lt(f64x4::splat(-half));
        let l = f64x4::splat(l);
        hi.select(self - l, lo.select(self + l, self))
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
}

/// A number type that can be loaded from and stored to `N` scalar lanes.
pub(crate) trait Lanes: Real {
    const N: usize;
    fn gather(f: impl Fn(usize) -> f64) -> Self;
    fn lane(self, i: usize) -> f64;
}

impl Lanes for f64 {
    const N: usize = 1;
    #[inline(always)]
    fn gather(f: impl Fn(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(self, _: usize) -> f64 {
        self
    }
}

impl Lanes for f64x4 {
    const N: usize = 4;
    #[inline(always)]
    fn gather(f: impl Fn(usize) -> f64) -> Self {
        f64x4::new([f(0), f(1), f(2), f(3)])
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.as_array()[i]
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
