//! The diffusion constant fitted to a run's samples.

use super::sample::Sample;

/// Least-squares fit of `msd = a + 4 D t` over the samples with `t >= t_min`:
/// returns `(D, standard error of D)`.
pub fn fit_diffusion(samples: &[Sample], t_min: f64) -> (f64, f64) {
    let pts: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t >= t_min)
        .map(|s| (s.t, s.msd))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 3 {
        return (f64::NAN, f64::NAN);
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    let a = my - slope * mx;
    let ssr: f64 = pts.iter().map(|p| (p.1 - a - slope * p.0).powi(2)).sum();
    let se = (ssr / (n - 2.0) / sxx).sqrt();
    (slope / 4.0, se / 4.0)
}
