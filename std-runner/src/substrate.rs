//! Substrate fields: Gaussian tiles and their periodic disk averages.

use confluent_core::rng::Stream;
use rayon::prelude::*;

/// A square grid of `n x n` tiles of side `tile` over the box, row-major
/// (`values[j * n + i]` is column `i`, row `j`).
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    /// Tiles per side.
    pub n: usize,
    /// Tile side.
    pub tile: f64,
    /// Tile values.
    pub values: Vec<f64>,
}

impl Field {
    /// Independent Gaussian tiles, `mean + sigma N(0, 1)`, drawn in row-major order.
    pub fn gaussian(n: usize, tile: f64, mean: f64, sigma: f64, rng: &mut Stream) -> Self {
        let values = (0..n * n).map(|_| mean + sigma * rng.normal()).collect();
        Self { n, tile, values }
    }

    /// Mean and standard deviation of the tile values.
    pub fn stats(&self) -> (f64, f64) {
        let n = self.values.len() as f64;
        let mean = self.values.iter().sum::<f64>() / n;
        let var = self
            .values
            .iter()
            .map(|v| (v - mean) * (v - mean))
            .sum::<f64>()
            / n;
        (mean, var.sqrt())
    }

    /// The field rescaled about its mean to standard deviation `sd` (unchanged if
    /// it has no spread).
    pub fn rescaled(&self, sd: f64) -> Field {
        let (mean, now) = self.stats();
        let mut f = self.clone();
        if now > 0.0 {
            let k = sd / now;
            for v in f.values.iter_mut() {
                *v = mean + (*v - mean) * k;
            }
        }
        f
    }

    /// Each tile replaced by the mean of the original tiles whose centres lie at
    /// periodic distance `< xi / 2` from its centre. Returns the averaged field and
    /// the number of tiles in each disk.
    ///
    /// Cost O(tiles x disk diameter): per row of the disk, one lookup in that row's
    /// prefix sums; rows run in parallel. Values are centred on their mean before
    /// summing so the prefix sums stay small and exact to ~1e-15.
    pub fn disk_average(&self, xi: f64) -> (Field, usize) {
        self.disk_average_reporting(xi, &|_| {})
    }

    /// [`Field::disk_average`], calling `rows_done(k)` as output rows complete (`k`
    /// of `n`, in no particular order): large averages take seconds to minutes.
    pub fn disk_average_reporting(
        &self,
        xi: f64,
        rows_done: &(dyn Fn(usize) + Sync),
    ) -> (Field, usize) {
        let n = self.n;
        let done = std::sync::atomic::AtomicUsize::new(0);
        let half = disk_half_widths(xi, self.tile);
        let count: usize = half.iter().map(|&w| 2 * w + 1).sum::<usize>() * 2 - (2 * half[0] + 1);
        let r = half.len() - 1;
        assert!(2 * r < n, "disk diameter must be smaller than the box");
        let (mean, _) = self.stats();
        // prefix[j * (n + 1) + i] = sum of row j's first i centred values
        let mut prefix = vec![0.0; n * (n + 1)];
        prefix.par_chunks_mut(n + 1).enumerate().for_each(|(j, p)| {
            let row = &self.values[j * n..(j + 1) * n];
            for i in 0..n {
                p[i + 1] = p[i] + (row[i] - mean);
            }
        });
        let row_sum = |j: usize, c: usize, w: usize| -> f64 {
            let p = &prefix[j * (n + 1)..(j + 1) * (n + 1)];
            let (a, b) = (c as isize - w as isize, c + w + 1); // [a, b)
            if a < 0 {
                (p[n] - p[(a + n as isize) as usize]) + p[b]
            } else if b > n {
                (p[n] - p[a as usize]) + p[b - n]
            } else {
                p[b] - p[a as usize]
            }
        };
        let mut out = vec![0.0; n * n];
        out.par_chunks_mut(n).enumerate().for_each(|(j, row)| {
            for (i, v) in row.iter_mut().enumerate() {
                let mut s = row_sum(j, i, half[0]);
                for (dj, &w) in half.iter().enumerate().skip(1) {
                    s += row_sum((j + dj) % n, i, w);
                    s += row_sum((j + n - dj) % n, i, w);
                }
                *v = mean + s / count as f64;
            }
            rows_done(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
        });
        (
            Field {
                n,
                tile: self.tile,
                values: out,
            },
            count,
        )
    }
}

/// For each row offset `dj = 0, 1, ..., R`, the largest column offset `di` with
/// `di² + dj² < (xi / (2 tile))²`: the disk of tiles whose centres lie within
/// `xi / 2`. Always contains `dj = 0` (the tile itself).
pub fn disk_half_widths(xi: f64, tile: f64) -> Vec<usize> {
    let r = xi / (2.0 * tile);
    let r2 = r * r;
    let mut out = Vec::new();
    let mut dj = 0usize;
    loop {
        let rest = r2 - (dj * dj) as f64;
        if rest <= 0.0 && dj > 0 {
            break;
        }
        // largest di with di² < rest (di = 0 always for dj = 0: 0 < r2 or r = 0)
        let mut di = rest.max(0.0).sqrt().floor() as usize;
        while di > 0 && (di * di) as f64 >= rest {
            di -= 1;
        }
        while (((di + 1) * (di + 1)) as f64) < rest {
            di += 1;
        }
        out.push(di);
        dj += 1;
    }
    out
}

/// Number of tiles in the averaging disk.
pub fn disk_count(xi: f64, tile: f64) -> usize {
    let half = disk_half_widths(xi, tile);
    half.iter().map(|&w| 2 * w + 1).sum::<usize>() * 2 - (2 * half[0] + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use confluent_core::rng::Purpose;

    fn brute_count(xi: f64, tile: f64) -> usize {
        let r = (xi / tile).ceil() as i64 + 2;
        let mut c = 0;
        for a in -r..=r {
            for b in -r..=r {
                if tile * ((a * a + b * b) as f64).sqrt() < xi / 2.0 {
                    c += 1;
                }
            }
        }
        c
    }

    #[test]
    fn disk_counts_are_exact() {
        assert_eq!(disk_count(0.03125, 0.03125), 1);
        assert_eq!(disk_count(0.01, 0.03125), 1);
        assert_eq!(disk_count(0.125, 0.03125), 9);
        for xi in [0.05, 0.0625, 0.1, 0.125, 0.3, 0.5, 1.0, 2.0] {
            assert_eq!(disk_count(xi, 0.03125), brute_count(xi, 0.03125), "xi {xi}");
        }
        // About pi (xi / 2 tile)^2 tiles: 3209 for xi = 2.
        let n = disk_count(2.0, 0.03125);
        assert!(
            (n as f64 - std::f64::consts::PI * 32.0 * 32.0).abs() < 40.0,
            "{n}"
        );
    }

    fn brute_average(f: &Field, xi: f64) -> Vec<f64> {
        let n = f.n as i64;
        let mut out = vec![0.0; f.values.len()];
        for j in 0..n {
            for i in 0..n {
                let (mut s, mut c) = (0.0, 0);
                for b in 0..n {
                    for a in 0..n {
                        let da = (a - i).rem_euclid(n).min((i - a).rem_euclid(n));
                        let db = (b - j).rem_euclid(n).min((j - b).rem_euclid(n));
                        if f.tile * ((da * da + db * db) as f64).sqrt() < xi / 2.0 {
                            s += f.values[(b * n + a) as usize];
                            c += 1;
                        }
                    }
                }
                out[(j * n + i) as usize] = s / c as f64;
            }
        }
        out
    }

    #[test]
    fn averaging_matches_brute_force_with_periodic_wrap() {
        let mut rng = Stream::new(3, 0, Purpose::Disorder);
        let f = Field::gaussian(24, 0.25, 3.85, 0.2, &mut rng);
        for xi in [0.25, 0.6, 1.0, 2.2, 4.0] {
            let (avg, count) = f.disk_average(xi);
            assert_eq!(count, disk_count(xi, 0.25));
            let brute = brute_average(&f, xi);
            for (a, b) in avg.values.iter().zip(&brute) {
                assert!((a - b).abs() < 1e-13, "xi {xi}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn no_averaging_at_or_below_one_tile() {
        let mut rng = Stream::new(4, 0, Purpose::Disorder);
        let f = Field::gaussian(16, 0.5, 3.85, 0.2, &mut rng);
        for xi in [0.0, 0.2, 0.5] {
            let (avg, count) = f.disk_average(xi);
            assert_eq!(count, 1);
            for (a, b) in avg.values.iter().zip(&f.values) {
                assert!((a - b).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn mean_kept_and_sd_follows_sigma_over_sqrt_n() {
        let mut rng = Stream::new(5, 0, Purpose::Disorder);
        let f = Field::gaussian(512, 0.03125, 3.85, 0.184, &mut rng);
        let (m0, s0) = f.stats();
        assert!((s0 - 0.184).abs() < 0.002);
        for xi in [0.125, 0.25, 0.5] {
            let (avg, n) = f.disk_average(xi);
            let (m, s) = avg.stats();
            // Averaging keeps the mean exactly (every tile is in n disks).
            assert!((m - m0).abs() < 1e-12, "mean {m} vs {m0}");
            let want = 0.184 / (n as f64).sqrt();
            // Sample sd of 512² correlated tiles: a few percent at these n.
            assert!((s / want - 1.0).abs() < 0.05, "xi {xi}: sd {s} vs {want}");
        }
    }
}
