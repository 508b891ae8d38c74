//! The periodic box and minimum-image displacements.

use core::fmt;

/// Box sides that are not both finite and positive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxError {
    /// Side along x, as given.
    pub lx: f64,
    /// Side along y, as given.
    pub ly: f64,
}

impl fmt::Display for BoxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "box sides must be finite and positive, got {} x {}",
            self.lx, self.ly
        )
    }
}

impl core::error::Error for BoxError {}

/// A periodic rectangle `[0, lx) x [0, ly)` (a flat torus).
///
/// ```
/// use confluent_core::PeriodicBox;
/// let b = PeriodicBox::new(10.0, 8.0).unwrap();
/// assert_eq!(b.min_image(9.0, -7.0), (-1.0, 1.0));
/// assert_eq!(b.wrap(-0.5, 8.5), (9.5, 0.5));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodicBox {
    lx: f64,
    ly: f64,
    half_x: f64,
    half_y: f64,
}

impl PeriodicBox {
    /// A box of sides `lx` by `ly`; both must be finite and positive.
    pub fn new(lx: f64, ly: f64) -> Result<Self, BoxError> {
        if !(lx.is_finite() && ly.is_finite() && lx > 0.0 && ly > 0.0) {
            return Err(BoxError { lx, ly });
        }
        Ok(Self {
            lx,
            ly,
            half_x: 0.5 * lx,
            half_y: 0.5 * ly,
        })
    }

    /// Side along x.
    #[inline]
    pub fn lx(&self) -> f64 {
        self.lx
    }

    /// Side along y.
    #[inline]
    pub fn ly(&self) -> f64 {
        self.ly
    }

    /// Area of the box.
    #[inline]
    pub fn area(&self) -> f64 {
        self.lx * self.ly
    }

    /// Minimum image of a displacement between two wrapped positions.
    ///
    /// Valid for `|dx| < 1.5 lx` (any difference of two points in the box). The shift
    /// is one rounded addition of `±L`, the same operation the mesh build applies to
    /// periodic images, so both give bit-identical relative coordinates.
    #[inline]
    pub fn min_image(&self, dx: f64, dy: f64) -> (f64, f64) {
        (
            shift(dx, self.lx, self.half_x),
            shift(dy, self.ly, self.half_y),
        )
    }

    /// Wraps a position into `[0, L)`. Valid for positions within one box of it.
    #[inline]
    pub fn wrap(&self, x: f64, y: f64) -> (f64, f64) {
        (wrap1(x, self.lx), wrap1(y, self.ly))
    }

    /// Whether `(x, y)` lies in `[0, lx) x [0, ly)`.
    #[inline]
    pub fn contains(&self, x: f64, y: f64) -> bool {
        (0.0..self.lx).contains(&x) && (0.0..self.ly).contains(&y)
    }
}

/// `d` shifted by `±l` to within `half` (the minimum image of one coordinate);
/// the kernels' lanes use it too, so that both give the same bits.
#[inline(always)]
pub(crate) fn shift(d: f64, l: f64, half: f64) -> f64 {
    if d > half {
        d - l
    } else if d < -half {
        d + l
    } else {
        d
    }
}

#[inline]
fn wrap1(x: f64, l: f64) -> f64 {
    let w = if x < 0.0 {
        x + l
    } else if x >= l {
        x - l
    } else {
        x
    };
    // x + l can round up to exactly l for tiny negative x.
    if w >= l { 0.0 } else { w }
}
