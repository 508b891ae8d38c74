//! Substrate fields: Gaussian tiles and their periodic disk averages.
//!
//! A scene's tiles are [`GaussianTiles`], computed where they are read, so an
//! unaveraged substrate takes no memory at any size. An averaged one is stored
//! ([`Field`]), built a band of rows at a time from the tiles: its peak memory is
//! the averaged field itself plus a window of prefix sums per thread.

use confluent_core::dynamics::GaussianTiles;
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

/// A scene's substrate as its cells read it.
#[derive(Clone, Debug, PartialEq)]
pub enum SubstrateField {
    /// Independent tiles (no averaging: `xi` at most a tile), computed on demand.
    Tiles {
        /// The tiles.
        tiles: GaussianTiles,
        /// Tile side.
        tile: f64,
    },
    /// The averaged field, stored.
    Averaged(Field),
}

impl SubstrateField {
    /// Tiles per side.
    pub fn tiles_per_side(&self) -> usize {
        match self {
            Self::Tiles { tiles, .. } => tiles.tiles().0,
            Self::Averaged(f) => f.n,
        }
    }

    /// Mean and standard deviation of the tile values (for computed tiles, summed
    /// a row at a time in parallel and the rows in order: the same bits on any
    /// number of threads).
    pub fn stats(&self) -> (f64, f64) {
        match self {
            Self::Averaged(f) => f.stats(),
            Self::Tiles { tiles, .. } => {
                let n = tiles.tiles().0;
                let (centre, _) = tiles.distribution();
                let rows: Vec<(f64, f64)> = (0..n)
                    .into_par_iter()
                    .map(|j| {
                        (0..n).fold((0.0, 0.0), |(s, q), i| {
                            let d = tiles.value(i, j) - centre;
                            (s + d, q + d * d)
                        })
                    })
                    .collect();
                let (s, q) = rows.iter().fold((0.0, 0.0), |(s, q), r| (s + r.0, q + r.1));
                let count = (n * n) as f64;
                let m = s / count;
                (centre + m, (q / count - m * m).max(0.0).sqrt())
            }
        }
    }

    /// The field's values, stored (computed tiles materialised: for pictures and
    /// statistics of small boxes).
    pub fn to_field(&self) -> Field {
        match self {
            Self::Tiles { tiles, tile } => Field::from_tiles(tiles, *tile),
            Self::Averaged(f) => f.clone(),
        }
    }
}

impl Field {
    /// The tiles' values, stored.
    pub fn from_tiles(tiles: &GaussianTiles, tile: f64) -> Self {
        let n = tiles.tiles().0;
        let mut values = vec![0.0; n * n];
        values.par_chunks_mut(n).enumerate().for_each(|(j, row)| {
            for (i, v) in row.iter_mut().enumerate() {
                *v = tiles.value(i, j);
            }
        });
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

    /// Rescales the field about its mean to standard deviation `sd` (unchanged if
    /// it has no spread).
    pub fn rescale(&mut self, sd: f64) {
        let (mean, now) = self.stats();
        if now > 0.0 {
            let k = sd / now;
            for v in self.values.iter_mut() {
                *v = mean + (*v - mean) * k;
            }
        }
    }

    /// Computed tiles of side `tile`, each replaced by the mean of the tiles whose
    /// centres lie at periodic distance `< xi / 2` from its centre, without storing
    /// the tiles. Returns the averaged field and the number of tiles in each disk.
    /// Values are centred on the mean they are drawn with before summing, so the
    /// prefix sums stay small and exact to ~1e-15. Calls `rows_done(k)` as output
    /// rows complete (`k` of `n`, in no particular order): large averages take
    /// seconds to minutes, so a signal ([`crate::interrupt::signalled`]) stops
    /// them within a row, and is returned.
    pub fn averaged(
        tiles: &GaussianTiles,
        tile: f64,
        xi: f64,
        rows_done: &(dyn Fn(usize) + Sync),
    ) -> Result<(Field, usize), crate::interrupt::Interrupted> {
        let n = tiles.tiles().0;
        let (centre, _) = tiles.distribution();
        let (values, count) =
            disk_average_of(n, tile, centre, xi, rows_done, |i, j| tiles.value(i, j))?;
        Ok((Field { n, tile, values }, count))
    }
}

/// The periodic disk average of an `n x n` grid whose tile `(i, j)` is
/// `value(i, j)`, summed relative to `centre`.
///
/// Cost O(tiles x disk diameter): per row of the disk, one lookup in that row's
/// prefix sums. Output rows are split into bands that run in parallel; each band
/// keeps the prefix sums of the `2R + 1` rows its current output row needs in a
/// ring, computing each input row once (plus `2R` rows to start the band). A row's
/// prefix sums and an output tile's sum run in a fixed order, so the result is the
/// same for any band split and thread count.
fn disk_average_of<F: Fn(usize, usize) -> f64 + Sync>(
    n: usize,
    tile: f64,
    centre: f64,
    xi: f64,
    rows_done: &(dyn Fn(usize) + Sync),
    value: F,
) -> Result<(Vec<f64>, usize), crate::interrupt::Interrupted> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let stop = std::sync::OnceLock::new();
    let half = disk_half_widths(xi, tile);
    let count: usize = half.iter().map(|&w| 2 * w + 1).sum::<usize>() * 2 - (2 * half[0] + 1);
    let r = half.len() - 1;
    assert!(2 * r < n, "disk diameter must be smaller than the box");
    let window = 2 * r + 1;
    let band = (4 * window).max(16).min(n);
    let stride = n + 1;
    // Prefix sums of absolute row `k` (any integer; the grid wraps) into its slot.
    let fill = |ring: &mut [f64], k: isize| {
        let row = k.rem_euclid(n as isize) as usize;
        let slot = k.rem_euclid(window as isize) as usize;
        let p = &mut ring[slot * stride..(slot + 1) * stride];
        p[0] = 0.0;
        for i in 0..n {
            p[i + 1] = p[i] + (value(i, row) - centre);
        }
    };
    // Sum of the `2w + 1` tiles of a row, from its prefix sums `p`, centred on
    // column `c`, wrapping.
    let row_sum = |p: &[f64], c: usize, w: usize| -> f64 {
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
    out.par_chunks_mut(band * n)
        .enumerate()
        .for_each(|(b, rows)| {
            let (j0, r) = ((b * band) as isize, r as isize);
            let mut ring = vec![0.0; window * stride];
            for k in j0 - r..j0 + r {
                fill(&mut ring, k);
            }
            // The disk's rows in summation order (its centre row, then +1, -1,
            // +2, -2, ...) as ring slots and half widths, found once per output row.
            let mut disk: Vec<(usize, usize)> = Vec::with_capacity(window);
            for (dj, row) in rows.chunks_mut(n).enumerate() {
                if let Some(i) = crate::interrupt::signalled() {
                    let _ = stop.set(i);
                }
                if stop.get().is_some() {
                    return;
                }
                let j = j0 + dj as isize;
                fill(&mut ring, j + r);
                let slot = |k: isize| k.rem_euclid(window as isize) as usize * stride;
                disk.clear();
                disk.push((slot(j), half[0]));
                for (d, &w) in half.iter().enumerate().skip(1) {
                    disk.push((slot(j + d as isize), w));
                    disk.push((slot(j - d as isize), w));
                }
                for (i, v) in row.iter_mut().enumerate() {
                    let mut s = 0.0;
                    for &(at, w) in &disk {
                        s += row_sum(&ring[at..at + stride], i, w);
                    }
                    *v = centre + s / count as f64;
                }
                rows_done(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            }
        });
    match stop.into_inner() {
        Some(i) => Err(i),
        None => Ok((out, count)),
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
    use confluent_core::PeriodicBox;

    fn tiles(n: usize, tile: f64, mean: f64, sigma: f64, key: u64) -> GaussianTiles {
        let l = n as f64 * tile;
        GaussianTiles::new(&PeriodicBox::new(l, l).unwrap(), key, n, n, mean, sigma)
    }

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
        let t = tiles(24, 0.25, 3.85, 0.2, 3);
        let f = Field::from_tiles(&t, 0.25);
        for xi in [0.25, 0.6, 1.0, 2.2, 4.0] {
            let (avg, count) = Field::averaged(&t, 0.25, xi, &|_| {}).unwrap();
            assert_eq!(count, disk_count(xi, 0.25));
            let brute = brute_average(&f, xi);
            for (a, b) in avg.values.iter().zip(&brute) {
                assert!((a - b).abs() < 1e-13, "xi {xi}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn no_averaging_at_or_below_one_tile() {
        let t = tiles(16, 0.5, 3.85, 0.2, 4);
        let f = Field::from_tiles(&t, 0.5);
        for xi in [0.0, 0.2, 0.5] {
            let (avg, count) = Field::averaged(&t, 0.5, xi, &|_| {}).unwrap();
            assert_eq!(count, 1);
            for (a, b) in avg.values.iter().zip(&f.values) {
                assert!((a - b).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn mean_kept_and_sd_follows_sigma_over_sqrt_n() {
        let t = tiles(512, 0.03125, 3.85, 0.184, 5);
        let (m0, s0) = Field::from_tiles(&t, 0.03125).stats();
        assert!((s0 - 0.184).abs() < 0.002);
        for xi in [0.125, 0.25, 0.5] {
            let (avg, n) = Field::averaged(&t, 0.03125, xi, &|_| {}).unwrap();
            let (m, s) = avg.stats();
            // Averaging keeps the mean exactly (every tile is in n disks).
            assert!((m - m0).abs() < 1e-12, "mean {m} vs {m0}");
            let want = 0.184 / (n as f64).sqrt();
            // Sample sd of 512² correlated tiles: a few percent at these n.
            assert!((s / want - 1.0).abs() < 0.05, "xi {xi}: sd {s} vs {want}");
        }
    }

    /// The average built from computed tiles, a band of rows at a time (here five
    /// bands, the last one short), is the brute-force average of the same tiles
    /// stored, and the same bits on one thread as on two.
    #[test]
    fn averaged_tiles_match_brute_force_in_every_band() {
        let t = tiles(70, 0.25, 3.85, 0.2, 6);
        let stored = Field::from_tiles(&t, 0.25);
        for xi in [0.6, 1.0] {
            let (avg, count) = Field::averaged(&t, 0.25, xi, &|_| {}).unwrap();
            assert_eq!(count, disk_count(xi, 0.25));
            for (a, b) in avg.values.iter().zip(brute_average(&stored, xi)) {
                assert!((a - b).abs() < 1e-13, "xi {xi}: {a} vs {b}");
            }
            let one = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap();
            let (serial, _) = one
                .install(|| Field::averaged(&t, 0.25, xi, &|_| {}))
                .unwrap();
            assert_eq!(serial, avg);
        }
    }

    /// Statistics of computed tiles equal the stored tiles' (summed differently),
    /// and the tiles are independent N(mean, sigma): no correlation with a
    /// neighbour along a row or a column.
    #[test]
    fn computed_tiles_are_independent_gaussians() {
        let t = tiles(600, 0.03125, 3.85, 0.184, 8);
        let field = SubstrateField::Tiles {
            tiles: t,
            tile: 0.03125,
        };
        let stored = field.to_field();
        let ((m, s), (ms, ss)) = (field.stats(), stored.stats());
        assert!(
            (m - ms).abs() < 1e-12 && (s - ss).abs() < 1e-12,
            "{m} {s} vs {ms} {ss}"
        );
        // 360000 tiles: mean within 5 standard errors, sd within 1%.
        assert!((m - 3.85).abs() < 5.0 * 0.184 / 600.0, "mean {m}");
        assert!((s / 0.184 - 1.0).abs() < 0.01, "sd {s}");
        let n = 600;
        let v = &stored.values;
        let corr = |di: usize, dj: usize| {
            let mut c = 0.0;
            for j in 0..n {
                for i in 0..n {
                    let w = v[((j + dj) % n) * n + (i + di) % n];
                    c += (v[j * n + i] - m) * (w - m);
                }
            }
            c / (n * n) as f64 / (s * s)
        };
        for (di, dj) in [(1, 0), (0, 1), (1, 1), (599, 0)] {
            let c = corr(di, dj);
            assert!(c.abs() < 5.0 / 600.0, "lag ({di}, {dj}): {c}");
        }
    }
}
