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

use crate::cells::Cells;
use crate::error::MeshError;
use crate::mesh::Buffer;
use crate::periodic::PeriodicBox;
use crate::rng::Stream;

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

impl<B: Buffer<f64>> Motion<B> {
    /// Zeroes the accumulated displacements (start of production).
    pub fn reset_displacement(&mut self) {
        self.dx.as_mut().fill(0.0);
        self.dy.as_mut().fill(0.0);
    }

    /// Mean squared displacement since the last reset.
    pub fn msd(&self) -> f64 {
        let (dx, dy) = (self.dx.as_ref(), self.dy.as_ref());
        let sum: f64 = dx.iter().zip(dy).map(|(x, y)| x * x + y * y).sum();
        sum / dx.len().max(1) as f64
    }
}

/// Where each cell's preferred perimeter comes from.
pub trait ShapeIndex {
    /// Updates `p0` for the current positions (no-op for fixed shape indices).
    fn refresh(&self, x: &[f64], y: &[f64], p0: &mut [f64]);
}

/// Shape indices fixed per cell: the same for all (homogeneous scene) or drawn once
/// per cell (cell disorder). Set `p0` once; nothing happens per step.
#[derive(Clone, Copy, Debug, Default)]
pub struct Fixed;

impl ShapeIndex for Fixed {
    #[inline(always)]
    fn refresh(&self, _: &[f64], _: &[f64], _: &mut [f64]) {}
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
    ) -> Result<Self, MeshError> {
        if nx == 0 || ny == 0 || values.len() != nx * ny {
            return Err(MeshError::BufferLength {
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
    fn refresh(&self, x: &[f64], y: &[f64], p0: &mut [f64]) {
        for ((p, &x), &y) in p0.iter_mut().zip(x).zip(y) {
            *p = self.at(x, y);
        }
    }
}

/// Self-propulsion and rotational noise.
pub trait Activity {
    /// Self-propulsion speed `v0`.
    fn speed(&self) -> f64;
    /// Advances the polarities `theta` by one step's noise.
    fn rotate(&self, theta: &mut [f64], dt: f64, rng: &mut Stream);
}

/// No self-propulsion: cells move only under forces.
#[derive(Clone, Copy, Debug, Default)]
pub struct Passive;

impl Activity for Passive {
    #[inline(always)]
    fn speed(&self) -> f64 {
        0.0
    }
    #[inline(always)]
    fn rotate(&self, _: &mut [f64], _: f64, _: &mut Stream) {}
}

/// Self-propulsion at speed `v0` with fixed polarities (no rotational noise).
#[derive(Clone, Copy, Debug)]
pub struct Ballistic {
    /// Speed `v0`.
    pub v0: f64,
}

impl Activity for Ballistic {
    #[inline(always)]
    fn speed(&self) -> f64 {
        self.v0
    }
    #[inline(always)]
    fn rotate(&self, _: &mut [f64], _: f64, _: &mut Stream) {}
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
    #[inline]
    fn rotate(&self, theta: &mut [f64], dt: f64, rng: &mut Stream) {
        let amp = libm::sqrt(2.0 * self.rotational_diffusion * dt);
        for t in theta.iter_mut() {
            *t += amp * rng.normal();
        }
    }
}

/// Moves every cell by `dt (μ F + v0 n)`, wraps it into the box, accumulates its
/// unwrapped displacement, then advances the polarities.
///
/// Needs `fx`, `fy` for the current positions. A non-finite force or a move of more
/// than a box leaves a position the next [`crate::update::update`] refuses, so a
/// broken step stops the run rather than continuing on garbage.
pub fn integrate<A: Activity, B: Buffer<f64>>(
    bx: &PeriodicBox,
    cells: &mut Cells<B>,
    motion: &mut Motion<B>,
    activity: &A,
    dt: f64,
    mobility: f64,
    rng: &mut Stream,
) {
    let v0 = activity.speed();
    let (x, y) = (cells.x.as_mut(), cells.y.as_mut());
    let (fx, fy) = (cells.fx.as_ref(), cells.fy.as_ref());
    let theta = motion.theta.as_mut();
    let (ux, uy) = (motion.dx.as_mut(), motion.dy.as_mut());
    for i in 0..x.len() {
        let (mut vx, mut vy) = (mobility * fx[i], mobility * fy[i]);
        if v0 != 0.0 {
            let (s, c) = libm::sincos(theta[i]);
            vx += v0 * c;
            vy += v0 * s;
        }
        let (ddx, ddy) = (dt * vx, dt * vy);
        let (nx, ny) = bx.wrap(x[i] + ddx, y[i] + ddy);
        x[i] = nx;
        y[i] = ny;
        ux[i] += ddx;
        uy[i] += ddy;
    }
    activity.rotate(theta, dt, rng);
}
