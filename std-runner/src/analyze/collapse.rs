//! The data collapse of D/sigma against the predicted rigid fraction f_r, and the
//! search for the p0* that collapses best.
//!
//! The measure: with `y = ln(D/sigma)` and `x = f_r(p0bar, sd; p0*)`, each point is
//! compared with a local linear smoother (Gaussian kernel of width [`BANDWIDTH`] in
//! f_r) through the points of the *other* sigma curves; the measure is the mean
//! squared residual over the points inside the others' f_r range. A perfect
//! collapse gives the noise alone; a wrong p0* shifts the curves apart. The search
//! scans p0* on a grid, refines the minimum by a parabola through its neighbours,
//! and takes the error from a bootstrap over each point's samples.

use super::stats::{bootstrap_stream, pick, rigid_fraction, spread};
use super::table::Point;

/// The smoother's kernel width in f_r.
pub const BANDWIDTH: f64 = 0.05;
/// The scan's step in p0*.
const STEP: f64 = 0.0005;
/// Bootstrap replicates for the error of p0*.
const REPLICATES: usize = 100;
/// How far from the best p0* the replicates scan.
const WINDOW: f64 = 0.02;

/// One curve point of a collapse: its curve (an index per sigma), sd and p0bar,
/// and `ln(D/sigma)`.
#[derive(Clone, Copy, Debug)]
pub struct CurvePoint {
    /// Which curve (one per sigma).
    pub curve: usize,
    /// p0bar.
    pub p0bar: f64,
    /// The sd the cells see (for f_r).
    pub sd: f64,
    /// `ln(D / sigma)`.
    pub y: f64,
}

/// What the search found.
#[derive(Clone, Debug)]
pub struct Collapse {
    /// The best p0*.
    pub p0_star: f64,
    /// Its bootstrap standard error (NaN when no replicate found a minimum).
    pub p0_star_se: f64,
    /// The measure at the best p0*.
    pub measure: f64,
    /// Whether the minimum lies on the edge of the range (then the best p0* is
    /// outside it, or the data do not constrain it).
    pub at_edge: bool,
    /// The scan: `(p0*, measure)`.
    pub scan: Vec<(f64, f64)>,
    /// The points used.
    pub points: usize,
}

/// The collapse measure at one p0* (NaN when fewer than half the points, or fewer
/// than three, have other curves around them).
pub fn measure(points: &[CurvePoint], p0_star: f64) -> f64 {
    let xs: Vec<f64> = points
        .iter()
        .map(|p| rigid_fraction(p.p0bar, p.sd, p0_star))
        .collect();
    let (mut sum, mut used) = (0.0, 0usize);
    for (i, p) in points.iter().enumerate() {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut s0, mut s1, mut s2, mut t0, mut t1) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (j, q) in points.iter().enumerate() {
            if q.curve == p.curve {
                continue;
            }
            lo = lo.min(xs[j]);
            hi = hi.max(xs[j]);
            let dx = xs[j] - xs[i];
            let w = (-0.5 * (dx / BANDWIDTH).powi(2)).exp();
            s0 += w;
            s1 += w * dx;
            s2 += w * dx * dx;
            t0 += w * q.y;
            t1 += w * dx * q.y;
        }
        if xs[i] < lo || xs[i] > hi || s0 < 1e-3 {
            continue;
        }
        let det = s0 * s2 - s1 * s1;
        // A local line where the neighbours spread in x, their weighted mean where
        // they sit at one x (saturated f_r).
        let fit = if det > 1e-9 * s0 * s0 * BANDWIDTH * BANDWIDTH {
            (s2 * t0 - s1 * t1) / det
        } else {
            t0 / s0
        };
        sum += (p.y - fit).powi(2);
        used += 1;
    }
    if used < 3 || 2 * used < points.len() {
        f64::NAN
    } else {
        sum / used as f64
    }
}

/// The scan's minimum over `range`, refined by a parabola: `(p0*, measure, at the
/// edge)`, or None when the measure is nowhere defined.
fn minimum(
    points: &[CurvePoint],
    range: (f64, f64),
    scan: &mut Vec<(f64, f64)>,
) -> Option<(f64, f64, bool)> {
    scan.clear();
    let n = ((range.1 - range.0) / STEP).round() as usize;
    for k in 0..=n {
        let p = range.0 + (range.1 - range.0) * k as f64 / n.max(1) as f64;
        scan.push((p, measure(points, p)));
    }
    let best = (0..scan.len())
        .filter(|&k| scan[k].1.is_finite())
        .min_by(|&a, &b| scan[a].1.total_cmp(&scan[b].1))?;
    if best == 0 || best + 1 == scan.len() {
        return Some((scan[best].0, scan[best].1, true));
    }
    let (m0, m1, m2) = (scan[best - 1].1, scan[best].1, scan[best + 1].1);
    let curv = m0 - 2.0 * m1 + m2;
    let shift = if curv > 0.0 && m0.is_finite() && m2.is_finite() {
        0.5 * (m0 - m2) / curv
    } else {
        0.0
    };
    let h = scan[best + 1].0 - scan[best].0;
    Some((scan[best].0 + shift * h, m1, false))
}

/// The best p0* over `range` for points given with their samples' D: `(points,
/// each point's D per sample)`, sigma per point for the `D/sigma`.
pub fn search(points: &[(CurvePoint, f64, &[f64])], range: (f64, f64)) -> Option<Collapse> {
    let build = |d: &dyn Fn(usize) -> f64| -> Vec<CurvePoint> {
        points
            .iter()
            .enumerate()
            .filter_map(|(i, (c, sigma, _))| {
                let v = d(i);
                (v > 0.0).then(|| CurvePoint {
                    y: (v / sigma).ln(),
                    ..*c
                })
            })
            .collect()
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let base = build(&|i| mean(points[i].2));
    let mut scan = Vec::new();
    let (p0_star, m, at_edge) = minimum(&base, range, &mut scan)?;
    let kept = scan.clone();
    let mut rng = bootstrap_stream(1);
    let mut boots = Vec::with_capacity(REPLICATES);
    for _ in 0..REPLICATES {
        let resampled: Vec<f64> = points
            .iter()
            .map(|(_, _, d)| {
                (0..d.len())
                    .map(|_| d[pick(&mut rng, d.len())])
                    .sum::<f64>()
                    / d.len() as f64
            })
            .collect();
        let pts = build(&|i| resampled[i]);
        // Replicates scan near the minimum only: they move by about the error.
        let near = (
            (p0_star - WINDOW).max(range.0),
            (p0_star + WINDOW).min(range.1),
        );
        if let Some((p, _, _)) = minimum(&pts, near, &mut scan) {
            boots.push(p);
        }
    }
    Some(Collapse {
        p0_star,
        p0_star_se: spread(&boots),
        measure: m,
        at_edge,
        scan: kept,
        points: base.len(),
    })
}

/// The collapse inputs of a family's points: one curve per sigma, D > 0 or not
/// (the search leaves out the points whose D, or a replicate's, is not positive).
pub fn curve_points(points: &[&Point]) -> Vec<(CurvePoint, f64, Vec<f64>)> {
    let mut sigmas: Vec<f64> = Vec::new();
    for p in points {
        if !sigmas.contains(&p.scene.sigma) {
            sigmas.push(p.scene.sigma);
        }
    }
    points
        .iter()
        .map(|p| {
            let curve = sigmas
                .iter()
                .position(|&s| s == p.scene.sigma)
                .expect("listed");
            (
                CurvePoint {
                    curve,
                    p0bar: p.scene.p0bar,
                    sd: p.scene.sd,
                    y: f64::NAN,
                },
                p.scene.sigma,
                p.d_runs.clone(),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use confluent_core::rng::{Purpose, Stream};

    /// D = sigma g(f_r(p0*)) with g falling steeply, five sigma curves over the
    /// study's p0bar grid and 5 noisy samples a point: the search finds the planted
    /// p0*, within its error and a few thousandths.
    #[test]
    fn a_planted_p0_star_is_recovered() {
        let truth = 3.812;
        let mut rng = Stream::new(11, 0, Purpose::Noise);
        let mut within = 0;
        let repeats = 5;
        for _ in 0..repeats {
            let mut pts: Vec<(CurvePoint, f64, Vec<f64>)> = Vec::new();
            for (c, sigma) in [0.068, 0.126, 0.184, 0.242, 0.3].into_iter().enumerate() {
                for k in 0..=20 {
                    let p0bar = 3.75 + 0.01 * k as f64;
                    let f = rigid_fraction(p0bar, sigma, truth);
                    let d = sigma * 0.1 * (-6.0 * f).exp();
                    let runs = (0..5).map(|_| d * (1.0 + 0.1 * rng.normal())).collect();
                    pts.push((
                        CurvePoint {
                            curve: c,
                            p0bar,
                            sd: sigma,
                            y: f64::NAN,
                        },
                        sigma,
                        runs,
                    ));
                }
            }
            let input: Vec<(CurvePoint, f64, &[f64])> =
                pts.iter().map(|(c, s, d)| (*c, *s, d.as_slice())).collect();
            let got = search(&input, (3.70, 3.90)).unwrap();
            assert!(!got.at_edge);
            assert!((got.p0_star - truth).abs() < 0.004, "{got:?}");
            assert!(got.p0_star_se > 0.0 && got.p0_star_se < 0.004, "{got:?}");
            if (got.p0_star - truth).abs() < 2.0 * got.p0_star_se {
                within += 1;
            }
        }
        assert!(within >= repeats - 1, "{within} of {repeats} within 2 se");
    }

    /// Curves that collapse exactly at p0* = 3.8: the measure there is the smoother's
    /// bias alone, and ten times more 0.05 away.
    #[test]
    fn the_measure_is_the_noise_at_a_perfect_collapse() {
        let pts: Vec<CurvePoint> = [0.1, 0.2, 0.3]
            .into_iter()
            .enumerate()
            .flat_map(|(c, sigma)| {
                (0..=20).map(move |k| {
                    let p0bar = 3.75 + 0.01 * k as f64;
                    CurvePoint {
                        curve: c,
                        p0bar,
                        sd: sigma,
                        y: -3.0 * rigid_fraction(p0bar, sigma, 3.8),
                    }
                })
            })
            .collect();
        assert!(measure(&pts, 3.8) < 1e-3, "{}", measure(&pts, 3.8));
        assert!(measure(&pts, 3.85) > 10.0 * measure(&pts, 3.8));
    }
}
