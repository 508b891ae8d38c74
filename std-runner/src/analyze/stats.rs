//! The statistics the analysis shares: means with errors over samples, weighted
//! least squares, the Gaussian prediction of the rigid fraction, and a bootstrap
//! stream that repeats bit for bit.

use confluent_core::rng::{Purpose, Stream};

/// The mean and its standard error (sample standard deviation over sqrt(n)).
pub fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

/// The standard deviation of bootstrap replicates (NaN ones left out).
pub fn spread(v: &[f64]) -> f64 {
    let ok: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if ok.len() < 2 {
        return f64::NAN;
    }
    let m = ok.iter().sum::<f64>() / ok.len() as f64;
    (ok.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (ok.len() - 1) as f64).sqrt()
}

/// The fixed stream every bootstrap draws from, one per use, so that an analysis
/// repeats bit for bit.
pub fn bootstrap_stream(purpose: u64) -> Stream {
    Stream::new(0x6f6e_6669_7275_656e, purpose, Purpose::Disorder)
}

/// A uniform index in `0..n`.
pub fn pick(rng: &mut Stream, n: usize) -> usize {
    ((rng.uniform() * n as f64) as usize).min(n - 1)
}

/// Weighted least squares of `y` on the columns `basis(x)`: the coefficients and
/// their covariance `(X^T W X)^-1` (errors from the weights, taken as 1/se^2).
/// None when the system is singular.
pub fn least_squares<const K: usize>(
    xs: &[f64],
    ys: &[f64],
    weights: &[f64],
    basis: impl Fn(f64) -> [f64; K],
) -> Option<([f64; K], [[f64; K]; K])> {
    let mut a = [[0.0; K]; K];
    let mut b = [0.0; K];
    for ((&x, &y), &w) in xs.iter().zip(ys).zip(weights) {
        let f = basis(x);
        for i in 0..K {
            b[i] += w * f[i] * y;
            for j in 0..K {
                a[i][j] += w * f[i] * f[j];
            }
        }
    }
    let inv = invert(a)?;
    let mut c = [0.0; K];
    for i in 0..K {
        for j in 0..K {
            c[i] += inv[i][j] * b[j];
        }
    }
    Some((c, inv))
}

/// Gauss-Jordan inverse of a small symmetric positive matrix; None if singular.
fn invert<const K: usize>(mut a: [[f64; K]; K]) -> Option<[[f64; K]; K]> {
    let mut inv = [[0.0; K]; K];
    for (i, row) in inv.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    let scale = (0..K).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    for col in 0..K {
        let p = (col..K).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[p][col].abs() <= 1e-13 * scale || !a[p][col].is_finite() {
            return None;
        }
        a.swap(col, p);
        inv.swap(col, p);
        let d = a[col][col];
        for j in 0..K {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for i in 0..K {
            if i != col {
                let f = a[i][col];
                for j in 0..K {
                    a[i][j] -= f * a[col][j];
                    inv[i][j] -= f * inv[col][j];
                }
            }
        }
    }
    Some(inv)
}

/// The predicted fraction of rigid cells, `(1/2) erfc((p0bar - p0*) / (sqrt(2) sd))`
/// for a Gaussian of sd `sd`; a step at `p0*` without disorder.
pub fn rigid_fraction(p0bar: f64, sd: f64, p0_star: f64) -> f64 {
    if sd > 0.0 {
        0.5 * libm::erfc((p0bar - p0_star) / (core::f64::consts::SQRT_2 * sd))
    } else if p0bar < p0_star {
        1.0
    } else if p0bar > p0_star {
        0.0
    } else {
        0.5
    }
}

/// The inverse of erfc on (0, 2), by bisection (erfc is monotone; 200 halvings
/// reach the last bit).
pub fn erfc_inv(y: f64) -> f64 {
    let (mut lo, mut hi) = (-30.0_f64, 30.0_f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if libm::erfc(mid) > y {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The standard error of a mean over samples is right on synthetic data: over
    /// many synthetic sweeps, the error covers the truth as often as it should.
    #[test]
    fn sample_error_covers_the_truth() {
        let mut rng = Stream::new(5, 0, Purpose::Noise);
        let (truth, sd, n, trials) = (0.02, 0.004, 10, 2000);
        let (mut within, mut var) = (0, 0.0);
        for _ in 0..trials {
            let v: Vec<f64> = (0..n).map(|_| truth + sd * rng.normal()).collect();
            let (m, se) = mean_se(&v);
            var += se * se;
            if (m - truth).abs() < se {
                within += 1;
            }
        }
        // The squared error is unbiased for the variance of the mean, sd^2 / n.
        let ratio = var / trials as f64 / (sd * sd / n as f64);
        assert!((ratio - 1.0).abs() < 0.06, "{ratio}");
        // One standard error: 68% for a normal mean (a little less with t, n = 10).
        let f = within as f64 / trials as f64;
        assert!((0.62..0.72).contains(&f), "{f}");
    }

    #[test]
    fn least_squares_recovers_a_line_and_its_errors() {
        let xs: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let ys: Vec<f64> = xs.iter().map(|x| 0.5 - 2.0 * x).collect();
        let (c, cov) = least_squares(&xs, &ys, &[4.0; 20], |x| [1.0, x]).unwrap();
        assert!(
            (c[0] - 0.5).abs() < 1e-13 && (c[1] + 2.0).abs() < 1e-13,
            "{c:?}"
        );
        // Var(slope) = sigma^2 / sum (x - xbar)^2 with sigma = 1/2.
        let sxx: f64 = xs.iter().map(|x| (x - 0.95) * (x - 0.95)).sum();
        assert!((cov[1][1] - 0.25 / sxx).abs() < 1e-12, "{}", cov[1][1]);
        assert!(least_squares(&[1.0, 1.0], &[0.0, 1.0], &[1.0, 1.0], |x| [1.0, x]).is_none());
    }

    #[test]
    fn rigid_fraction_and_its_inverse() {
        assert_eq!(rigid_fraction(3.8, 0.1, 3.8), 0.5);
        assert_eq!(rigid_fraction(3.7, 0.0, 3.8), 1.0);
        // One sd below p0*: Phi(1) = 0.841344746...
        assert!((rigid_fraction(3.7, 0.1, 3.8) - 0.841_344_746_068_543).abs() < 1e-12);
        for y in [0.01, 0.3, 1.0, 1.7] {
            assert!((libm::erfc(erfc_inv(y)) - y).abs() < 1e-14, "{y}");
        }
    }
}
