//! The onset line: where, along each sigma curve, D crosses the value the collapse
//! gives at the percolation threshold, `D_c = sigma exp(s(f_r*))` with s the
//! collapsed curve; the crossings fitted as a straight line `p0bar_c = c0 + c1 sigma`.

use super::collapse::{BANDWIDTH, CurvePoint};
use super::percolation::Estimate;
use super::stats::{least_squares, rigid_fraction};
use super::table::Point;

/// One curve's crossing.
#[derive(Clone, Copy, Debug)]
pub struct Crossing {
    /// The curve's sigma.
    pub sigma: f64,
    /// Where D crosses D_c, with its error from D's errors at the two points
    /// around it.
    pub p0bar: Estimate,
}

/// The fitted line `p0bar_c = c0 + c1 sigma` and the crossings it went through.
#[derive(Clone, Debug)]
pub struct Onset {
    /// `ln(D_c / sigma)`, the collapsed curve at f_r*.
    pub log_d_over_sigma: f64,
    /// Per sigma curve that crosses.
    pub crossings: Vec<Crossing>,
    /// The intercept c0 (the onset at sigma = 0).
    pub c0: Estimate,
    /// The slope c1 = d p0bar_c / d sigma.
    pub c1: Estimate,
}

/// The collapsed curve at `x`: the local linear smoother through every point.
fn collapsed_at(points: &[CurvePoint], p0_star: f64, x: f64) -> Option<f64> {
    let (mut s0, mut s1, mut s2, mut t0, mut t1) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let dx = rigid_fraction(p.p0bar, p.sd, p0_star) - x;
        let w = (-0.5 * (dx / BANDWIDTH).powi(2)).exp();
        s0 += w;
        s1 += w * dx;
        s2 += w * dx * dx;
        t0 += w * p.y;
        t1 += w * dx * p.y;
    }
    if s0 < 1e-3 {
        return None;
    }
    let det = s0 * s2 - s1 * s1;
    Some(if det > 1e-9 * s0 * s0 * BANDWIDTH * BANDWIDTH {
        (s2 * t0 - s1 * t1) / det
    } else {
        t0 / s0
    })
}

/// The onset of a family's points given the collapse's p0* and the threshold f_r*.
/// None when the collapsed curve does not reach f_r* or fewer than two curves cross.
pub fn onset(points: &[&Point], p0_star: f64, fr_star: f64) -> Option<Onset> {
    let curve: Vec<CurvePoint> = points
        .iter()
        .filter(|p| p.get("D").0 > 0.0)
        .map(|p| CurvePoint {
            curve: 0,
            p0bar: p.scene.p0bar,
            sd: p.scene.sd,
            y: (p.get("D").0 / p.scene.sigma).ln(),
        })
        .collect();
    let s = collapsed_at(&curve, p0_star, fr_star)?;
    let mut sigmas: Vec<f64> = points.iter().map(|p| p.scene.sigma).collect();
    sigmas.sort_by(f64::total_cmp);
    sigmas.dedup();
    let mut crossings = Vec::new();
    for &sigma in &sigmas {
        let dc = sigma * s.exp();
        let mut row: Vec<&&Point> = points.iter().filter(|p| p.scene.sigma == sigma).collect();
        row.sort_by(|a, b| a.scene.p0bar.total_cmp(&b.scene.p0bar));
        // The first crossing from below D_c (rigid) to above it (fluid).
        for w in row.windows(2) {
            let ((d1, e1), (d2, e2)) = (w[0].get("D"), w[1].get("D"));
            if d1 < dc && d2 >= dc {
                let (p1, p2) = (w[0].scene.p0bar, w[1].scene.p0bar);
                let v = d2 - d1;
                let dp = p2 - p1;
                let value = p1 + (dc - d1) * dp / v;
                let g1 = dp * (dc - d2) / (v * v);
                let g2 = -dp * (dc - d1) / (v * v);
                let se = ((g1 * e1).powi(2) + (g2 * e2).powi(2)).sqrt();
                crossings.push(Crossing {
                    sigma,
                    p0bar: Estimate { value, se },
                });
                break;
            }
        }
    }
    if crossings.len() < 2 {
        return None;
    }
    let xs: Vec<f64> = crossings.iter().map(|c| c.sigma).collect();
    let ys: Vec<f64> = crossings.iter().map(|c| c.p0bar.value).collect();
    let ws: Vec<f64> = crossings
        .iter()
        .map(|c| 1.0 / c.p0bar.se.max(1e-9).powi(2))
        .collect();
    let (c, cov) = least_squares(&xs, &ys, &ws, |x| [1.0, x])?;
    Some(Onset {
        log_d_over_sigma: s,
        crossings,
        c0: Estimate {
            value: c[0],
            se: cov[0][0].sqrt(),
        },
        c1: Estimate {
            value: c[1],
            se: cov[1][1].sqrt(),
        },
    })
}
