//! Colour maps over a grid (the phase diagram), with a colour bar, straight lines
//! (onset lines) and markers.

use super::chart::{label_at, marker, ticks};
use super::{
    Axis, ColorScale, Drawn, Figure, INK, MISSING, STYLE, Ticked, draw_colorbar, font, palette,
};
use anyhow::{Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A straight line `y = a + b x` across the map, with a legend label.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// Legend entry (empty: none).
    pub label: String,
    /// Intercept.
    pub a: f64,
    /// Slope.
    pub b: f64,
    /// Palette index of its colour (default: its position among the lines).
    pub color: Option<usize>,
}

impl Line {
    /// The line `y = a + b x` labelled `label`.
    pub fn new(label: &str, a: f64, b: f64) -> Self {
        Self {
            label: label.to_string(),
            a,
            b,
            color: None,
        }
    }
}

/// A colour map of `values` over the grid `x` by `y`: cell `(i, j)` is centred on
/// `(x[i], y[j])` and spans half-way to its neighbours, coloured by
/// `values[j * x.len() + i]` (NaN: grey). Lines and labelled markers go on top.
#[derive(Clone, Debug, PartialEq)]
pub struct Heatmap {
    /// Title (empty: none).
    pub title: String,
    /// Horizontal axis label (its scale is linear).
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// Grid columns, increasing.
    pub x: Vec<f64>,
    /// Grid rows, increasing.
    pub y: Vec<f64>,
    /// Values, row-major.
    pub values: Vec<f64>,
    /// Colour scale (its label heads the colour bar).
    pub scale: ColorScale,
    /// Lines over the map.
    pub lines: Vec<Line>,
    /// Markers `(label, points)`, one palette colour and shape per entry.
    pub markers: Vec<(String, Vec<(f64, f64)>)>,
    /// Pixel size.
    pub size: (u32, u32),
}

impl Heatmap {
    /// A map of `values` over `x` by `y` on `scale`, without lines or markers.
    pub fn new(
        title: &str,
        (x_label, x): (&str, Vec<f64>),
        (y_label, y): (&str, Vec<f64>),
        values: Vec<f64>,
        scale: ColorScale,
    ) -> Self {
        Self {
            title: title.to_string(),
            x_label: x_label.to_string(),
            y_label: y_label.to_string(),
            x,
            y,
            values,
            scale,
            lines: Vec::new(),
            markers: Vec::new(),
            size: STYLE.size,
        }
    }

    /// With one more line.
    pub fn line(mut self, line: Line) -> Self {
        self.lines.push(line);
        self
    }

    /// With labelled markers at `points`.
    pub fn markers(mut self, label: &str, points: Vec<(f64, f64)>) -> Self {
        self.markers.push((label.to_string(), points));
        self
    }

    fn check(&self) -> Result<()> {
        let name = &self.title;
        for (axis, v) in [(&self.x_label, &self.x), (&self.y_label, &self.y)] {
            if v.is_empty() {
                bail!("colour map `{name}`: no grid values on the {axis} axis");
            }
            if let Some(k) = v.windows(2).position(|w| w[0] >= w[1] || w[0].is_nan()) {
                bail!(
                    "colour map `{name}`: the {axis} grid must increase, but {} is followed by {}",
                    v[k],
                    v[k + 1]
                );
            }
            if v.iter().any(|g| !g.is_finite()) {
                bail!("colour map `{name}`: the {axis} grid has a non-finite value");
            }
        }
        if self.values.len() != self.x.len() * self.y.len() {
            bail!(
                "colour map `{name}`: {} values for a grid of {} x {}",
                self.values.len(),
                self.x.len(),
                self.y.len()
            );
        }
        Ok(())
    }
}

/// Cell edges around grid centres: midpoints, and half a spacing beyond the ends
/// (a single value gets a unit-wide cell).
fn edges(c: &[f64]) -> Vec<f64> {
    if c.len() == 1 {
        return vec![c[0] - 0.5, c[0] + 0.5];
    }
    let n = c.len();
    let mut e = Vec::with_capacity(n + 1);
    e.push(c[0] - 0.5 * (c[1] - c[0]));
    e.extend(c.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    e.push(c[n - 1] + 0.5 * (c[n - 1] - c[n - 2]));
    e
}

/// The part of `y = a + b x` inside the rectangle, if any.
fn segment(line: &Line, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Option<[(f64, f64); 2]> {
    let (mut lo, mut hi) = (x0, x1);
    if line.b == 0.0 {
        if !(y0..=y1).contains(&line.a) {
            return None;
        }
    } else {
        let (xa, xb) = ((y0 - line.a) / line.b, (y1 - line.a) / line.b);
        lo = lo.max(xa.min(xb));
        hi = hi.min(xa.max(xb));
    }
    (lo < hi && line.a.is_finite() && line.b.is_finite())
        .then_some([(lo, line.a + line.b * lo), (hi, line.a + line.b * hi)])
}

impl Figure for Heatmap {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        self.check()?;
        let (ex, ey) = (edges(&self.x), edges(&self.y));
        let (xr, yr) = ((ex[0], ex[ex.len() - 1]), (ey[0], ey[ey.len() - 1]));
        area.fill(&WHITE).drawn()?;
        let (w, _) = area.dim_in_pixel();
        let (left, right) = area.split_horizontally(w - 150.min(w / 3));
        let mut builder = ChartBuilder::on(&left);
        builder
            .margin(STYLE.margin)
            .x_label_area_size(64)
            .y_label_area_size(90);
        if !self.title.is_empty() {
            builder.caption(&self.title, font(STYLE.title));
        }
        let (x_ticks, x_labels) = ticks(&Axis::linear(&self.x_label), xr.0, xr.1);
        let (y_ticks, y_labels) = ticks(&Axis::linear(&self.y_label), yr.0, yr.1);
        let mut chart = builder
            .build_cartesian_2d(
                Ticked {
                    lo: xr.0,
                    hi: xr.1,
                    ticks: x_ticks,
                },
                Ticked {
                    lo: yr.0,
                    hi: yr.1,
                    ticks: y_ticks,
                },
            )
            .drawn()?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(font(STYLE.tick))
            .axis_desc_style(font(STYLE.label))
            .x_label_formatter(&|v| label_at(&x_labels, *v))
            .y_label_formatter(&|v| label_at(&y_labels, *v))
            .axis_style(INK)
            .draw()
            .drawn()?;
        let nx = self.x.len();
        chart
            .draw_series(self.values.iter().enumerate().map(|(k, &v)| {
                let (i, j) = (k % nx, k / nx);
                let color = if v.is_nan() {
                    MISSING
                } else {
                    self.scale.color(v)
                };
                Rectangle::new([(ex[i], ey[j]), (ex[i + 1], ey[j + 1])], color.filled())
            }))
            .drawn()?;
        let mut labelled = false;
        for (k, line) in self.lines.iter().enumerate() {
            let color = palette(line.color.unwrap_or(k));
            let Some(seg) = segment(line, xr, yr) else {
                continue;
            };
            // A white halo keeps the line visible on every colour of the map.
            chart
                .draw_series(std::iter::once(PathElement::new(
                    seg.to_vec(),
                    WHITE.stroke_width(STYLE.line + 3),
                )))
                .drawn()?;
            let drawn = chart
                .draw_series(std::iter::once(PathElement::new(
                    seg.to_vec(),
                    color.stroke_width(STYLE.line + 1),
                )))
                .drawn()?;
            if !line.label.is_empty() {
                labelled = true;
                drawn.label(&line.label).legend(move |(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 24, y)],
                        color.stroke_width(STYLE.line + 1),
                    )
                });
            }
        }
        for (k, (label, points)) in self.markers.iter().enumerate() {
            let slot = self.lines.len() + k;
            let color = palette(slot);
            let r = STYLE.marker + 1;
            let inside = points
                .iter()
                .filter(|(x, y)| (xr.0..=xr.1).contains(x) && (yr.0..=yr.1).contains(y));
            let drawn = chart
                .draw_series(inside.map(|&p| {
                    EmptyElement::at(p)
                        + Polygon::new(marker(slot, r + 2, (0, 0)), WHITE.filled())
                        + Polygon::new(marker(slot, r, (0, 0)), color.filled())
                }))
                .drawn()?;
            if !label.is_empty() {
                labelled = true;
                drawn.label(label).legend(move |(x, y)| {
                    Polygon::new(marker(slot, r, (x + 12, y)), color.filled())
                });
            }
        }
        if labelled {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .label_font(font(STYLE.legend))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(190, 190, 190))
                .draw()
                .drawn()?;
        }
        draw_colorbar(&right, &self.scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::{check, render_png};

    fn map() -> Heatmap {
        let x: Vec<f64> = (0..7).map(|k| 3.7 + 0.05 * k as f64).collect();
        let y: Vec<f64> = (0..6).map(|k| 0.05 * k as f64).collect();
        let mut values = Vec::new();
        for &s in &y {
            for &p in &x {
                values.push(10f64.powf(20.0 * (p - 3.8) - 5.0 * s));
            }
        }
        values[3] = f64::NAN;
        let scale = ColorScale::fit("D/D*", &values, true).unwrap();
        Heatmap::new("phase diagram", ("⟨p₀⟩", x), ("σ", y), values, scale)
            .line(Line::new("S", -3.0, 0.8))
            .line(Line::new("C", -11.0, 3.0))
            .markers("p0*", vec![(3.8, 0.1), (3.82, 0.2)])
    }

    #[test]
    fn a_map_with_lines_markers_and_a_log_colour_bar_is_drawn() {
        check::drawn(&map(), "heatmap");
        assert_eq!(edges(&[1.0, 2.0, 4.0]), vec![0.5, 1.5, 3.0, 5.0]);
        let seg = segment(&Line::new("", 0.0, 1.0), (0.0, 2.0), (0.0, 1.0)).unwrap();
        assert_eq!(seg, [(0.0, 0.0), (1.0, 1.0)]);
        assert!(segment(&Line::new("", 5.0, 0.0), (0.0, 2.0), (0.0, 1.0)).is_none());
    }

    #[test]
    fn a_bad_grid_is_named() {
        let mut m = map();
        m.values.pop();
        let e = render_png(&m).unwrap_err().to_string();
        assert!(e.contains("41 values for a grid of 7 x 6"), "{e}");
        let mut m = map();
        m.y.swap(0, 1);
        let e = render_png(&m).unwrap_err().to_string();
        assert!(e.contains("the σ grid must increase"), "{e}");
    }
}
