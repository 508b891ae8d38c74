//! The percolation of rigid cells: the threshold f_r* from the peak of chi(f_r), its
//! extrapolation to infinite N, and the exponent beta of phi ~ (f_r - f_r*)^beta.
//!
//! Errors come from a parametric bootstrap: each point's value is redrawn from a
//! normal of its mean and standard error (over samples), and the whole procedure
//! (argmax included) is repeated.

use super::stats::{bootstrap_stream, least_squares, spread};

/// Bootstrap replicates.
const REPLICATES: usize = 1000;
/// The correlation-length exponent of 2D random percolation: the extrapolation is
/// `f_r*(N) = f_r* + a N^(-1/(2 nu))`, N^(1/2) being the box side in cells.
pub const NU: f64 = 4.0 / 3.0;

/// A curve sampled at points: `x` with its error, `y` with its error.
#[derive(Clone, Copy, Debug)]
pub struct Sampled {
    /// The abscissa (here f_r, measured).
    pub x: f64,
    /// Its standard error.
    pub x_se: f64,
    /// The ordinate (chi or phi).
    pub y: f64,
    /// Its standard error.
    pub y_se: f64,
}

/// A value and its standard error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Its standard error.
    pub se: f64,
}

/// The peak of a sampled curve: the weighted parabola through the highest point
/// and up to two neighbours on each side (sorted by x); the highest point itself
/// when the parabola opens upward or its vertex leaves those points' span.
fn peak_of(points: &[Sampled]) -> Option<f64> {
    let best = (0..points.len())
        .filter(|&i| points[i].y.is_finite() && points[i].x.is_finite())
        .max_by(|&a, &b| points[a].y.total_cmp(&points[b].y))?;
    let lo = best.saturating_sub(2);
    let hi = (best + 3).min(points.len());
    let w: &[Sampled] = &points[lo..hi];
    if w.len() < 3 {
        return Some(points[best].x);
    }
    let xs: Vec<f64> = w.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = w.iter().map(|p| p.y).collect();
    let floor = ys.iter().fold(0.0_f64, |m, y| m.max(y.abs())) * 1e-6 + f64::MIN_POSITIVE;
    let ws: Vec<f64> = w.iter().map(|p| 1.0 / p.y_se.max(floor).powi(2)).collect();
    let x0 = points[best].x;
    match least_squares(&xs, &ys, &ws, |x| [1.0, x - x0, (x - x0) * (x - x0)]) {
        Some((c, _)) if c[2] < 0.0 => {
            let v = x0 - c[1] / (2.0 * c[2]);
            let (a, b) = (xs[0].min(xs[xs.len() - 1]), xs[0].max(xs[xs.len() - 1]));
            Some(if (a..=b).contains(&v) { v } else { x0 })
        }
        _ => Some(x0),
    }
}

/// Fewest rigid cells (f_r N, on average) at a point where chi can say anything:
/// phi, the largest cluster's share of the rigid cells, is 1 or 0 by chance when
/// there are one or two of them, so chi peaks there whatever the percolation (the
/// averaged substrate as written, whose f_r is about 0 or 1, did exactly that).
pub const MIN_RIGID_CELLS: f64 = 10.0;

/// Why a curve gives no threshold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NoPeak {
    /// Fewer than three finite points.
    TooFewPoints,
    /// chi is highest at the first or last point (at this f_r): it rises or falls
    /// across the whole sampled range, which then holds no peak.
    AtEdge(f64),
}

/// The threshold f_r* where chi peaks, with its bootstrap error. Points are
/// sorted by x here.
pub fn chi_peak(points: &[Sampled]) -> Result<Estimate, NoPeak> {
    let mut pts: Vec<Sampled> = points
        .iter()
        .copied()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    if pts.len() < 3 {
        return Err(NoPeak::TooFewPoints);
    }
    pts.sort_by(|a, b| a.x.total_cmp(&b.x));
    let best = (0..pts.len())
        .max_by(|&a, &b| pts[a].y.total_cmp(&pts[b].y))
        .expect("three points");
    if best == 0 || best == pts.len() - 1 {
        return Err(NoPeak::AtEdge(pts[best].x));
    }
    let value = peak_of(&pts).expect("finite points");
    let mut rng = bootstrap_stream(2);
    let mut draw = pts.clone();
    let boots: Vec<f64> = (0..REPLICATES)
        .filter_map(|_| {
            for (d, p) in draw.iter_mut().zip(&pts) {
                d.x = p.x + finite_or_zero(p.x_se) * rng.normal();
                d.y = p.y + finite_or_zero(p.y_se) * rng.normal();
            }
            draw.sort_by(|a, b| a.x.total_cmp(&b.x));
            peak_of(&draw)
        })
        .collect();
    Ok(Estimate {
        value,
        se: spread(&boots),
    })
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// The extrapolation of thresholds at several N: `f_r*(N) = f_r* + a N^(-1/(2 nu))`
/// by weighted least squares; `(f_r* at infinite N, a)`. Needs two N or more.
pub fn extrapolate(thresholds: &[(u64, Estimate)]) -> Option<(Estimate, Estimate)> {
    let mut ns: Vec<u64> = thresholds.iter().map(|t| t.0).collect();
    ns.sort_unstable();
    ns.dedup();
    if ns.len() < 2 {
        return None;
    }
    let xs: Vec<f64> = thresholds
        .iter()
        .map(|t| (t.0 as f64).powf(-1.0 / (2.0 * NU)))
        .collect();
    let ys: Vec<f64> = thresholds.iter().map(|t| t.1.value).collect();
    let ws: Vec<f64> = thresholds
        .iter()
        .map(|t| 1.0 / t.1.se.max(1e-12).powi(2))
        .collect();
    let (c, cov) = least_squares(&xs, &ys, &ws, |x| [1.0, x])?;
    Some((
        Estimate {
            value: c[0],
            se: cov[0][0].sqrt(),
        },
        Estimate {
            value: c[1],
            se: cov[1][1].sqrt(),
        },
    ))
}

/// Above this fraction of samples spanning, phi is saturated: bounded by 1, it no
/// longer follows a power law of the distance to the threshold, and a fit through
/// such points returns an exponent near zero whatever the transition's.
pub const PHI_SATURATED: f64 = 0.9;

/// The exponent of `phi = A (f_r - f_r*)^beta` above the threshold, fitted on log
/// axes to the points with `0 < f_r - f_r* <= width` and `phi <` [`PHI_SATURATED`];
/// with a bootstrap error that redraws the points and f_r*: `(beta, ln A, points
/// used)`. Needs three such points.
pub fn beta(points: &[Sampled], threshold: Estimate, width: f64) -> Option<(Estimate, f64, usize)> {
    let fit = |pts: &[Sampled], t: f64| -> Option<(f64, f64, usize)> {
        let (mut xs, mut ys, mut ws) = (Vec::new(), Vec::new(), Vec::new());
        for p in pts {
            let dx = p.x - t;
            if dx > 0.0 && dx <= width && p.y > 0.0 && p.y < PHI_SATURATED {
                xs.push(dx.ln());
                ys.push(p.y.ln());
                let rel = finite_or_zero(p.y_se) / p.y;
                ws.push(1.0 / rel.max(1e-6).powi(2));
            }
        }
        if xs.len() < 3 {
            return None;
        }
        least_squares(&xs, &ys, &ws, |x| [1.0, x]).map(|(c, _)| (c[1], c[0], xs.len()))
    };
    let (value, ln_a, used) = fit(points, threshold.value)?;
    let mut rng = bootstrap_stream(3);
    let mut draw = points.to_vec();
    let boots: Vec<f64> = (0..REPLICATES)
        .filter_map(|_| {
            for (d, p) in draw.iter_mut().zip(points) {
                d.x = p.x + finite_or_zero(p.x_se) * rng.normal();
                d.y = p.y + finite_or_zero(p.y_se) * rng.normal();
            }
            let t = threshold.value + finite_or_zero(threshold.se) * rng.normal();
            fit(&draw, t).map(|f| f.0)
        })
        .collect();
    Some((
        Estimate {
            value,
            se: spread(&boots),
        },
        ln_a,
        used,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use confluent_core::rng::{Purpose, Stream};

    /// A planted chi peak (a Gaussian bump on the study's f_r grid, noisy with known
    /// errors) is found, and its bootstrap error covers the truth about as often
    /// as a standard error should.
    #[test]
    fn a_planted_chi_peak_is_recovered_with_an_honest_error() {
        let mut rng = Stream::new(3, 0, Purpose::Noise);
        let (repeats, mut within1, mut within2) = (200, 0, 0);
        let mut ses = 0.0;
        for r in 0..repeats {
            let truth = 0.40 + 0.0013 * (r % 37) as f64;
            let pts: Vec<Sampled> = (0..21)
                .map(|k| {
                    let x = 0.05 * k as f64;
                    let y0 = 0.08 * (-0.5 * ((x - truth) / 0.12).powi(2)).exp();
                    let se = 0.004;
                    Sampled {
                        x,
                        x_se: 0.0,
                        y: y0 + se * rng.normal(),
                        y_se: se,
                    }
                })
                .collect();
            let got = chi_peak(&pts).unwrap();
            ses += got.se;
            let off = (got.value - truth).abs();
            within1 += usize::from(off < got.se);
            within2 += usize::from(off < 2.0 * got.se);
        }
        let (f1, f2) = (
            within1 as f64 / repeats as f64,
            within2 as f64 / repeats as f64,
        );
        assert!(
            f1 > 0.55 && f2 > 0.88,
            "coverage {f1} {f2}, mean se {}",
            ses / repeats as f64
        );
    }

    #[test]
    fn thresholds_extrapolate_along_the_planted_form() {
        let truth = (0.45, -0.8);
        let t: Vec<(u64, Estimate)> = [256u64, 1024, 4096, 16384]
            .into_iter()
            .map(|n| {
                let v = truth.0 + truth.1 * (n as f64).powf(-1.0 / (2.0 * NU));
                (n, Estimate { value: v, se: 0.01 })
            })
            .collect();
        let (inf, a) = extrapolate(&t).unwrap();
        assert!((inf.value - truth.0).abs() < 1e-12 && (a.value - truth.1).abs() < 1e-11);
        assert!(inf.se > 0.005 && inf.se < 0.05, "{inf:?}");
        assert!(extrapolate(&t[..1]).is_none());
    }

    /// A planted beta = 5/36 above a threshold known to 0.005, with 3% noise on phi:
    /// the fit recovers it, and its error covers the truth in most repeats: 83 of
    /// 100 within two errors (the bootstrap's error runs about a third small, as
    /// ln(f_r - f_r*) is far from linear in f_r* near the threshold).
    #[test]
    fn a_planted_beta_is_recovered_with_an_honest_error() {
        let mut rng = Stream::new(4, 0, Purpose::Noise);
        let (beta_true, fr_star, t_se) = (5.0 / 36.0, 0.45, 0.005);
        let (repeats, mut within2) = (100, 0);
        for _ in 0..repeats {
            let pts: Vec<Sampled> = (0..21)
                .map(|k| {
                    let x = 0.05 * k as f64;
                    let y0 = if x > fr_star {
                        0.9 * (x - fr_star).powf(beta_true)
                    } else {
                        0.2
                    };
                    let se = 0.03 * y0;
                    Sampled {
                        x,
                        x_se: 0.0,
                        y: y0 + se * rng.normal(),
                        y_se: se,
                    }
                })
                .collect();
            let t = Estimate {
                value: fr_star + t_se * rng.normal(),
                se: t_se,
            };
            let (b, _, used) = beta(&pts, t, 1.0).unwrap();
            assert!(used >= 9, "{used}");
            within2 += usize::from((b.value - beta_true).abs() < 2.0 * b.se);
        }
        assert!(within2 >= 75, "{within2} of {repeats} within 2 se");
    }

    /// chi highest at either end of the sampled f_r (a threshold outside the range,
    /// or the averaged substrate as written, whose f_r jumps from 0 to 1) is no
    /// peak: it is refused, naming where chi is highest, rather than placed there.
    #[test]
    fn chi_highest_at_an_edge_is_no_peak() {
        let point = |x: f64, y: f64| Sampled {
            x,
            x_se: 0.0,
            y,
            y_se: 0.001,
        };
        let falling: Vec<Sampled> = (0..6)
            .map(|k| point(0.1 * k as f64, 0.05 - 0.008 * k as f64))
            .collect();
        assert_eq!(chi_peak(&falling), Err(NoPeak::AtEdge(0.0)));
        let rising: Vec<Sampled> = falling
            .iter()
            .rev()
            .map(|p| point(p.x, 0.1 - p.y))
            .collect();
        assert_eq!(chi_peak(&rising), Err(NoPeak::AtEdge(0.5)));
        assert_eq!(chi_peak(&rising[..2]), Err(NoPeak::TooFewPoints));
    }

    /// A spanning cluster in nearly every sample (phi 0.95-1 above the threshold,
    /// as at quick scale by shape) gives no exponent rather than a meaningless one
    /// near zero; points below saturation among them are still fitted, and only
    /// those.
    #[test]
    fn saturated_phi_gives_no_beta() {
        let t = Estimate {
            value: 0.45,
            se: 0.005,
        };
        let point = |x: f64, y: f64| Sampled {
            x,
            x_se: 0.0,
            y,
            y_se: 0.01,
        };
        let saturated: Vec<Sampled> = (0..8)
            .map(|k| point(0.5 + 0.05 * k as f64, 0.95 + 0.005 * k as f64))
            .collect();
        assert!(beta(&saturated, t, 1.0).is_none());
        // Three points on a planted power law below saturation, among them.
        let mut mixed = saturated.clone();
        for x in [0.46, 0.47, 0.49] {
            mixed.push(point(x, 0.6 * ((x - 0.45) / 0.01f64).powf(5.0 / 36.0)));
        }
        let (b, _, used) = beta(&mixed, t, 1.0).unwrap();
        assert_eq!(used, 3);
        assert!((b.value - 5.0 / 36.0).abs() < 1e-9, "{b:?}");
    }
}
