//! The run's random streams.
//!
//! Each run draws from xoshiro256++ streams derived from `(seed, run index,
//! purpose)`: the generator seeded from `seed` is advanced by `run` long jumps
//! (2^192 draws each) and then by `purpose` jumps (2^128 draws each). Streams of
//! different runs and purposes therefore never overlap, and any run can be redone
//! alone, bit for bit, from its seed and index. Each purpose's stream is consumed in
//! a fixed order (cell index, then step), never by thread timing; the noise's
//! stream gives one key a step, and the polarities draw from a stream per block
//! of cells seeded from it ([`block_stream`]). Those seeds are 64 bits: two
//! (key, block) pairs of a long large run may share one (over 10^7 steps at
//! N = 10^6, about 2.4 x 10^9 block-steps, the chance that any two do is about
//! 0.16), and give two blocks of 4096 cells the same deviates for one step,
//! which no statistic of the run can see.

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

    /// 64 random bits (the key of a counter-based draw, [`hashed_normal`]).
    #[inline]
    pub fn bits(&mut self) -> u64 {
        self.g.next_u64()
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

/// The `counter`-th output of SplitMix64 started from `key`: a counter-based
/// generator, so each draw is computed on its own, in any order, with no state.
/// SplitMix64 passes BigCrush; a draw costs a multiply-add and the finalizer.
///
/// ```
/// use confluent_core::rng::hashed_u64;
/// assert_eq!(hashed_u64(9, 41), hashed_u64(9, 41));
/// assert_ne!(hashed_u64(9, 41), hashed_u64(9, 42));
/// ```
#[inline(always)]
pub fn hashed_u64(key: u64, counter: u64) -> u64 {
    let mut z = key.wrapping_add(counter.wrapping_add(1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A standard normal deviate for `(key, counter)`: [`normal_quantile`] of the
/// uniform `(k + 1/2) 2^-53` in `(0, 1)`, `k` the top 53 bits of
/// [`hashed_u64`]. Quenched disorder drawn this way needs no memory: the
/// substrate's tiles ([`crate::dynamics::GaussianTiles`]) are computed where a
/// cell reads them.
///
/// ```
/// use confluent_core::rng::hashed_normal;
/// let m = (0..100_000).map(|c| hashed_normal(5, c)).sum::<f64>() / 1e5;
/// assert!(m.abs() < 0.02);
/// ```
#[inline]
pub fn hashed_normal(key: u64, counter: u64) -> f64 {
    let k = hashed_u64(key, counter) >> 11;
    normal_quantile((k as f64 + 0.5) * (1.0 / (1u64 << 53) as f64))
}

/// The noise stream of block `block` of a draw keyed `key`: xoshiro256++
/// seeded (through SplitMix64, as `seed_from_u64`) from [`hashed_u64`]`(key,
/// block)`. The polarities' noise draws cells `4096 b .. 4096 (b + 1)`
/// ([`NOISE_BLOCK`]) from block `b`'s stream in cell order, so that the ranges of
/// a split move draw their own blocks, and any split gives the same bits
/// ([`crate::dynamics::Active`]).
///
/// ```
/// use confluent_core::rng::block_stream;
/// let (mut a, mut b) = (block_stream(9, 2), block_stream(9, 2));
/// assert_eq!(a.normal(), b.normal());
/// assert_ne!(block_stream(9, 3).normal(), block_stream(9, 2).normal());
/// ```
#[inline]
pub fn block_stream(key: u64, block: u64) -> Stream {
    Stream::from_generator(Xoshiro256PlusPlus::seed_from_u64(hashed_u64(key, block)))
}

/// Cells per stream of the polarities' noise ([`block_stream`]): seeding a
/// stream costs about as much as a few draws, so a block this long costs
/// nothing, and at 2^16 cells and more each of up to 16 parts still has blocks.
pub const NOISE_BLOCK: usize = 4096;

/// The standard normal quantile `Φ⁻¹(p)` for `p` in `(0, 1)`: Wichura's rational
/// approximations (Applied Statistics algorithm AS 241, PPND16), relative error
/// about 1e-16. `p` outside `(0, 1)` gives `±∞` or NaN.
///
/// ```
/// use confluent_core::rng::normal_quantile;
/// assert_eq!(normal_quantile(0.5), 0.0);
/// assert!((normal_quantile(0.975) - 1.959963984540054).abs() < 1e-15);
/// ```
// The coefficients as published (20 digits), so each can be checked against the
// paper; the compiler rounds them to the nearest f64.
#[allow(clippy::excessive_precision)]
pub fn normal_quantile(p: f64) -> f64 {
    // Horner's scheme, highest degree first.
    #[inline(always)]
    fn poly(c: &[f64; 8], x: f64) -> f64 {
        c.iter().fold(0.0, |acc, &k| acc * x + k)
    }
    const A: [f64; 8] = [
        2.509_080_928_730_122_672_7e3,
        3.343_057_558_358_812_810_5e4,
        6.726_577_092_700_870_085_3e4,
        4.592_195_393_154_987_145_7e4,
        1.373_169_376_550_946_112_5e4,
        1.971_590_950_306_551_442_7e3,
        1.331_416_678_917_843_774_5e2,
        3.387_132_872_796_366_608_0,
    ];
    const B: [f64; 8] = [
        5.226_495_278_852_854_561_0e3,
        2.872_908_573_572_194_267_4e4,
        3.930_789_580_009_271_061_0e4,
        2.121_379_430_158_659_586_7e4,
        5.394_196_021_424_751_107_7e3,
        6.871_870_074_920_579_083_0e2,
        4.231_333_070_160_091_125_2e1,
        1.0,
    ];
    const C: [f64; 8] = [
        7.745_450_142_783_414_076_40e-4,
        2.272_384_498_926_918_458_33e-2,
        2.417_807_251_774_506_117_70e-1,
        1.270_458_252_452_368_382_58,
        3.647_848_324_763_204_605_04,
        5.769_497_221_460_691_405_50,
        4.630_337_846_156_545_295_90,
        1.423_437_110_749_683_577_34,
    ];
    const D: [f64; 8] = [
        1.050_750_071_644_416_843_24e-9,
        5.475_938_084_995_344_946_00e-4,
        1.519_866_656_361_645_719_66e-2,
        1.481_039_764_274_800_745_90e-1,
        6.897_673_349_851_000_045_50e-1,
        1.676_384_830_183_803_849_40,
        2.053_191_626_637_758_821_87,
        1.0,
    ];
    const E: [f64; 8] = [
        2.010_334_399_292_288_132_65e-7,
        2.711_555_568_743_487_578_15e-5,
        1.242_660_947_388_078_438_60e-3,
        2.653_218_952_657_612_309_30e-2,
        2.965_605_718_285_048_912_30e-1,
        1.784_826_539_917_291_335_80,
        5.463_784_911_164_114_369_90,
        6.657_904_643_501_103_777_20,
    ];
    const F: [f64; 8] = [
        2.044_263_103_389_939_785_64e-15,
        1.421_511_758_316_445_888_70e-7,
        1.846_318_317_510_054_681_80e-5,
        7.868_691_311_456_132_591_00e-4,
        1.487_536_129_085_061_485_25e-2,
        1.369_298_809_227_358_053_10e-1,
        5.998_322_065_558_879_376_90e-1,
        1.0,
    ];
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180_625 - q * q;
        return q * poly(&A, r) / poly(&B, r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    if tail == 0.0 {
        return f64::INFINITY.copysign(q);
    }
    if tail.is_nan() || tail < 0.0 {
        return f64::NAN;
    }
    let r = libm::sqrt(-libm::log(tail));
    let x = if r <= 5.0 {
        let r = r - 1.6;
        poly(&C, r) / poly(&D, r)
    } else {
        let r = r - 5.0;
        poly(&E, r) / poly(&F, r)
    };
    x.copysign(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::vec::Vec;

    /// The standard normal CDF from libm's erfc: an independent oracle for the
    /// quantile.
    fn cdf(x: f64) -> f64 {
        0.5 * libm::erfc(-x / core::f64::consts::SQRT_2)
    }

    #[test]
    fn quantile_inverts_the_cdf_to_round_off() {
        // Probabilities over (0, 1): linear in the middle, log-spaced down to the
        // hashed draws' extreme 2^-54 in both tails. The CDF is compared in the
        // smaller tail, where it keeps its digits; there a relative error e in x
        // moves the probability by about x^2 e relative.
        let mut worst: f64 = 0.0;
        for k in 1..=4000 {
            let t = k as f64 / 4000.0;
            for p in [t * 0.5, libm::exp2(-54.0 * t)] {
                for p in [p, 1.0 - p] {
                    let x = normal_quantile(p);
                    let (tail, back) = if p < 0.5 {
                        (p, cdf(x))
                    } else {
                        (1.0 - p, cdf(-x))
                    };
                    let err = (back - tail).abs() / (tail * 1e-16 * (x * x).max(1.0));
                    worst = worst.max(err);
                }
            }
        }
        assert!(worst < 16.0, "worst error {worst}");
    }

    /// Against the quantile to 40 digits (mpmath's `sqrt(2) erfinv(2p - 1)`, and
    /// a root of its `ncdf` at 1e-300), rounded to f64.
    #[test]
    fn quantile_matches_high_precision() {
        let exact = [
            (5.551115123125783e-17, -8.292361075813595),
            (1e-300, -37.0470962993612),
            (1e-12, -7.034483825301132),
            (3e-07, -4.991217139907698),
            (0.0125, -2.2414027276049455),
            (0.074, -1.4466320671589785),
            (0.076, -1.4325027208258116),
            (0.3, -0.5244005127080408),
            (0.5000009536743164, 2.390507006295574e-06),
            (0.9, 1.2815515655446006),
            (0.99, 2.3263478740408408),
        ];
        for (p, want) in exact {
            let x = normal_quantile(p);
            assert!(
                (x - want).abs() <= 3.0 * f64::EPSILON * want.abs(),
                "p {p}: {x} vs {want}"
            );
        }
    }

    /// Neighbouring blocks' streams (neighbouring cells along the Hilbert
    /// curve) and the same block under the next key are uncorrelated, and their
    /// deviates have the normal's mean and variance.
    #[test]
    fn block_streams_are_independent() {
        let draws = 1 << 16;
        let take = |key: u64, block: u64| {
            let mut s = block_stream(key, block);
            (0..draws).map(|_| s.normal()).collect::<Vec<f64>>()
        };
        let se = 4.0 / libm::sqrt(draws as f64);
        for key in [0, 1, u64::MAX] {
            let (a, b, c) = (take(key, 0), take(key, 1), take(key.wrapping_add(1), 0));
            for (x, y, what) in [(&a, &b, "blocks 0 and 1"), (&a, &c, "keys k and k + 1")] {
                let r = x.iter().zip(y).map(|(x, y)| x * y).sum::<f64>() / draws as f64;
                assert!(r.abs() < se, "{what}: correlation {r}");
            }
            let mean = a.iter().sum::<f64>() / draws as f64;
            let var = a.iter().map(|v| v * v).sum::<f64>() / draws as f64;
            assert!(
                mean.abs() < se && (var - 1.0).abs() < 2.0 * se,
                "{mean} {var}"
            );
        }
    }

    #[test]
    fn quantile_is_odd_and_has_its_limits() {
        assert_eq!(normal_quantile(0.5), 0.0);
        // Dyadic p: 1 - p is exact, so oddness is exact too.
        for k in [1u32, 3, 100, 150, 155, 160, 400, 511] {
            let p = k as f64 / 1024.0;
            assert_eq!(normal_quantile(p), -normal_quantile(1.0 - p), "p {p}");
        }
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
        assert_eq!(normal_quantile(1.0), f64::INFINITY);
        for p in [f64::NAN, -0.1, 1.5] {
            assert!(normal_quantile(p).is_nan(), "p {p}");
        }
    }
}
