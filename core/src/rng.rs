//! The run's random streams.
//!
//! Each run draws from xoshiro256++ streams derived from `(seed, run index,
//! purpose)`: the generator seeded from `seed` is advanced by `run` long jumps
//! (2^192 draws each) and then by `purpose` jumps (2^128 draws each). Streams of
//! different runs and purposes therefore never overlap, and any run can be redone
//! alone, bit for bit, from its seed and index. Each purpose's stream is consumed in
//! a fixed order (cell index, then step), never by thread timing.

use rand_core::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

/// What a stream is used for; each gets its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Purpose {
    /// Initial cell positions and polarities.
    Initial = 0,
    /// Quenched disorder: per-cell shape indices or the substrate's tiles.
    Disorder = 1,
    /// Rotational noise during the dynamics.
    Noise = 2,
}

/// One random stream of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stream {
    g: Xoshiro256PlusPlus,
}

impl Stream {
    /// The stream for `purpose` of run `run` under master seed `seed`.
    ///
    /// Costs `run` long jumps (about a microsecond each): keep run indices below a
    /// few million.
    ///
    /// ```
    /// use confluent_core::rng::{Purpose, Stream};
    /// let mut a = Stream::new(7, 3, Purpose::Noise);
    /// let mut b = Stream::new(7, 3, Purpose::Noise);
    /// assert_eq!(a.normal().to_bits(), b.normal().to_bits());
    /// ```
    pub fn new(seed: u64, run: u64, purpose: Purpose) -> Self {
        let mut g = Xoshiro256PlusPlus::seed_from_u64(seed);
        for _ in 0..run {
            g.long_jump();
        }
        for _ in 0..purpose as u8 {
            g.jump();
        }
        Self { g }
    }

    /// Resumes a stream from a generator saved with [`Stream::generator`].
    pub fn from_generator(g: Xoshiro256PlusPlus) -> Self {
        Self { g }
    }

    /// The generator, for checkpoints.
    pub fn generator(&self) -> &Xoshiro256PlusPlus {
        &self.g
    }

    /// Uniform on `[0, 1)` with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.g.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal deviate (ziggurat, `rand_distr::StandardNormal`).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.g)
    }
}
