//! XY charts: series of points with error bars on linear or log axes, a legend, an
//! optional inset.
//!
//! Values are drawn in axis coordinates (`log10 v` on a log axis) on one linear
//! plotters coordinate system, with ticks and labels placed here: one code path
//! for the four axis combinations, and decade labels that read `10⁻³`.

use super::{
    Drawn, Figure, INK, STYLE, Ticked, font, nice_ticks, palette, superscript, tick_label,
};
use anyhow::{Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;

/// How an axis maps values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    /// Linear.
    Linear,
    /// Logarithmic: non-positive values are left out.
    Log,
}

/// One axis: its label (with symbol and units, e.g. `"D (units of D*)"`), its
/// scale, and optionally a fixed range (otherwise the data's, with a margin).
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Axis label.
    pub label: String,
    /// Linear or log.
    pub scale: Scale,
    /// Fixed `(min, max)` in data values; points outside are left out.
    pub range: Option<(f64, f64)>,
}

impl Axis {
    /// A linear axis labelled `label`.
    pub fn linear(label: &str) -> Self {
        Self {
            label: label.to_string(),
            scale: Scale::Linear,
            range: None,
        }
    }

    /// A log axis labelled `label`.
    pub fn log(label: &str) -> Self {
        Self {
            scale: Scale::Log,
            ..Self::linear(label)
        }
    }

    /// The same axis over the fixed range `[min, max]`.
    pub fn range(mut self, min: f64, max: f64) -> Self {
        self.range = Some((min, max));
        self
    }

    fn is_log(&self) -> bool {
        self.scale == Scale::Log
    }

    /// `v` in axis coordinates; `None` if the axis cannot show it.
    fn to_axis(&self, v: f64) -> Option<f64> {
        match self.scale {
            _ if !v.is_finite() => None,
            Scale::Linear => Some(v),
            Scale::Log => (v > 0.0).then(|| v.log10()),
        }
    }
}

/// One data point with optional symmetric error bars (0: none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// x value.
    pub x: f64,
    /// y value.
    pub y: f64,
    /// Half-width of the x error bar.
    pub x_err: f64,
    /// Half-height of the y error bar.
    pub y_err: f64,
}

impl Point {
    /// A point without error bars.
    pub fn new(x: f64, y: f64) -> Self {
        Self {
            x,
            y,
            x_err: 0.0,
            y_err: 0.0,
        }
    }

    /// With a y error bar `y ± err`.
    pub fn y_err(mut self, err: f64) -> Self {
        self.y_err = err;
        self
    }

    /// With an x error bar `x ± err`.
    pub fn x_err(mut self, err: f64) -> Self {
        self.x_err = err;
        self
    }

    /// Points from paired columns (the shorter one sets the length).
    pub fn xy(x: &[f64], y: &[f64]) -> Vec<Point> {
        x.iter().zip(y).map(|(&x, &y)| Point::new(x, y)).collect()
    }
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    /// A line through the points, with a marker on each.
    LineMarkers,
    /// Markers only.
    Markers,
    /// A line only (fits, references).
    Line,
    /// A dashed line only.
    Dashed,
}

/// A labelled series of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry (empty: none).
    pub label: String,
    /// The points, in drawing order.
    pub points: Vec<Point>,
    /// How it is drawn.
    pub mark: Mark,
    /// Palette index of its colour and marker shape (default: its position).
    pub color: Option<usize>,
}

impl Series {
    /// A series drawn as `mark`.
    pub fn new(label: &str, points: Vec<Point>, mark: Mark) -> Self {
        Self {
            label: label.to_string(),
            points,
            mark,
            color: None,
        }
    }

    /// Line and markers.
    pub fn line_markers(label: &str, points: Vec<Point>) -> Self {
        Self::new(label, points, Mark::LineMarkers)
    }

    /// Markers only.
    pub fn markers(label: &str, points: Vec<Point>) -> Self {
        Self::new(label, points, Mark::Markers)
    }

    /// A line only.
    pub fn line(label: &str, points: Vec<Point>) -> Self {
        Self::new(label, points, Mark::Line)
    }

    /// With the palette colour and marker shape `i` (to match series across charts).
    pub fn color(mut self, i: usize) -> Self {
        self.color = Some(i);
        self
    }
}

/// A corner of the plotting area.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Corner {
    /// Top left.
    UpperLeft,
    /// Top right.
    UpperRight,
    /// Bottom left.
    LowerLeft,
    /// Bottom right.
    LowerRight,
}

/// A small chart drawn over a corner of the main chart's plotting area.
#[derive(Clone, Debug, PartialEq)]
pub struct Inset {
    /// The inset (its own axes and series; its inset, if any, is ignored).
    pub chart: Chart,
    /// Where it sits.
    pub corner: Corner,
    /// Its width and height as a fraction of the plotting area's (default 0.45).
    pub fraction: f64,
}

/// An XY chart: title, two axes, series, a legend and an optional inset.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Title (empty: none).
    pub title: String,
    /// Horizontal axis.
    pub x: Axis,
    /// Vertical axis.
    pub y: Axis,
    /// Series, drawn in order (later on top).
    pub series: Vec<Series>,
    /// Legend position (`None`: no legend).
    pub legend: Option<Corner>,
    /// Inset chart.
    pub inset: Option<Box<Inset>>,
    /// Pixel size.
    pub size: (u32, u32),
}

impl Chart {
    /// An empty chart with a legend in the upper left.
    pub fn new(title: &str, x: Axis, y: Axis) -> Self {
        Self {
            title: title.to_string(),
            x,
            y,
            series: Vec::new(),
            legend: Some(Corner::UpperLeft),
            inset: None,
            size: STYLE.size,
        }
    }

    /// With one more series.
    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// With the legend at `corner` (`None`: no legend).
    pub fn legend(mut self, corner: Option<Corner>) -> Self {
        self.legend = corner;
        self
    }

    /// With `chart` as an inset at `corner`.
    pub fn inset(mut self, chart: Chart, corner: Corner) -> Self {
        self.inset = Some(Box::new(Inset {
            chart,
            corner,
            fraction: 0.45,
        }));
        self
    }

    /// The series in axis coordinates, without the points the axes cannot show,
    /// and the axes' ranges. An error when nothing is left to draw.
    fn prepare(&self) -> Result<Prepared> {
        let name = if self.title.is_empty() {
            format!("the chart of {} against {}", self.y.label, self.x.label)
        } else {
            format!("chart `{}`", self.title)
        };
        for axis in [&self.x, &self.y] {
            if let Some((lo, hi)) = axis.range {
                let ok = lo < hi && lo.is_finite() && hi.is_finite();
                if !ok || (axis.is_log() && lo <= 0.0) {
                    bail!(
                        "{name}: the {} axis range [{lo}, {hi}] is not a {}finite interval",
                        axis.label,
                        if axis.is_log() { "positive " } else { "" }
                    );
                }
            }
        }
        let inside = |axis: &Axis, v: f64| axis.range.is_none_or(|(lo, hi)| lo <= v && v <= hi);
        let mut series = Vec::new();
        let (mut finite, mut total) = (0usize, 0usize);
        for (i, s) in self.series.iter().enumerate() {
            let mut pts = Vec::new();
            for p in &s.points {
                total += 1;
                if !(p.x.is_finite() && p.y.is_finite()) {
                    continue;
                }
                finite += 1;
                if !(inside(&self.x, p.x) && inside(&self.y, p.y)) {
                    continue;
                }
                let (Some(x), Some(y)) = (self.x.to_axis(p.x), self.y.to_axis(p.y)) else {
                    continue;
                };
                let bar = |axis: &Axis, v: f64, e: f64| {
                    (e.is_finite() && e > 0.0).then(|| {
                        // A lower end a log axis cannot show runs to the axis's end.
                        let lo = axis.to_axis(v - e).unwrap_or(f64::NEG_INFINITY);
                        (lo, axis.to_axis(v + e).unwrap_or(f64::INFINITY))
                    })
                };
                pts.push(AxisPoint {
                    x,
                    y,
                    x_bar: bar(&self.x, p.x, p.x_err),
                    y_bar: bar(&self.y, p.y, p.y_err),
                });
            }
            if !pts.is_empty() {
                series.push((i, pts));
            }
        }
        if series.is_empty() {
            let why = if total == 0 {
                "it has no points".to_string()
            } else if finite == 0 {
                format!("none of its {total} points is finite")
            } else {
                let logs: Vec<&str> = [&self.x, &self.y]
                    .iter()
                    .filter(|a| a.is_log())
                    .map(|a| a.label.as_str())
                    .collect();
                let mut why = format!("none of its {finite} finite points");
                if !logs.is_empty() {
                    why.push_str(&format!(
                        " is positive on the log axis {}",
                        logs.join(" and ")
                    ));
                    if self.x.range.is_some() || self.y.range.is_some() {
                        why.push_str(" and");
                    }
                }
                if self.x.range.is_some() || self.y.range.is_some() {
                    why.push_str(" lies in the fixed axis range");
                }
                why
            };
            bail!("{name}: nothing to draw: {why}");
        }
        let x = axis_range(
            &self.x,
            series.iter().flat_map(|(_, p)| p).flat_map(|p| {
                let (lo, hi) = p.x_bar.unwrap_or((p.x, p.x));
                [p.x, lo, hi]
            }),
        );
        let y = axis_range(
            &self.y,
            series.iter().flat_map(|(_, p)| p).flat_map(|p| {
                let (lo, hi) = p.y_bar.unwrap_or((p.y, p.y));
                [p.y, lo, hi]
            }),
        );
        Ok(Prepared { series, x, y })
    }

    /// Draws the chart over `area` with fonts and margins scaled by `k`.
    fn draw_scaled<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>, k: f64) -> Result<()> {
        let prepared = self.prepare()?;
        let (x0, x1) = prepared.x;
        let (y0, y1) = prepared.y;
        let (x_ticks, x_labels) = ticks(&self.x, x0, x1);
        let (y_ticks, y_labels) = ticks(&self.y, y0, y1);
        let px = |v: f64| (v * k).round() as u32;
        area.fill(&WHITE).drawn()?;
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(px(STYLE.margin as f64))
            .margin_right(px(STYLE.margin as f64 + 14.0))
            .x_label_area_size(px(64.0))
            .y_label_area_size(px(104.0));
        if !self.title.is_empty() {
            builder.caption(&self.title, font(STYLE.title * k));
        }
        let mut chart = builder
            .build_cartesian_2d(
                Ticked {
                    lo: x0,
                    hi: x1,
                    ticks: x_ticks,
                },
                Ticked {
                    lo: y0,
                    hi: y1,
                    ticks: y_ticks,
                },
            )
            .drawn()?;
        chart
            .configure_mesh()
            .x_desc(&self.x.label)
            .y_desc(&self.y.label)
            .label_style(font(STYLE.tick * k))
            .axis_desc_style(font(STYLE.label * k))
            .x_label_formatter(&|v| label_at(&x_labels, *v))
            .y_label_formatter(&|v| label_at(&y_labels, *v))
            .bold_line_style(RGBColor(228, 228, 228))
            .light_line_style(TRANSPARENT)
            .axis_style(INK)
            .draw()
            .drawn()?;

        let clamp_x = |v: f64| v.clamp(x0, x1);
        let clamp_y = |v: f64| v.clamp(y0, y1);
        let cap = (STYLE.cap as f64 * k).round() as i32;
        let radius = (STYLE.marker as f64 * k).round() as i32;
        let line = ((STYLE.line as f64 * k).round() as u32).max(1);
        let mut labelled = false;
        for (i, pts) in &prepared.series {
            let s = &self.series[*i];
            let slot = s.color.unwrap_or(*i);
            let color = palette(slot);
            // Error bars first, under the markers.
            let bars = pts.iter().flat_map(|p| {
                let v = p
                    .y_bar
                    .map(|(lo, hi)| ((p.x, clamp_y(lo)), (p.x, clamp_y(hi))));
                let h = p
                    .x_bar
                    .map(|(lo, hi)| ((clamp_x(lo), p.y), (clamp_x(hi), p.y)));
                [v, h].into_iter().flatten()
            });
            chart
                .draw_series(bars.map(|(a, b)| PathElement::new(vec![a, b], color.stroke_width(1))))
                .drawn()?;
            let caps = pts.iter().flat_map(|p| {
                let mut c = Vec::new();
                if let Some((lo, hi)) = p.y_bar {
                    for v in [lo, hi].into_iter().filter(|v| (y0..=y1).contains(v)) {
                        c.push(((p.x, v), [(-cap, 0), (cap, 0)]));
                    }
                }
                if let Some((lo, hi)) = p.x_bar {
                    for v in [lo, hi].into_iter().filter(|v| (x0..=x1).contains(v)) {
                        c.push(((v, p.y), [(0, -cap), (0, cap)]));
                    }
                }
                c
            });
            chart
                .draw_series(caps.map(|(at, [a, b])| {
                    EmptyElement::at(at) + PathElement::new(vec![a, b], color.stroke_width(1))
                }))
                .drawn()?;
            let xy = pts.iter().map(|p| (p.x, p.y));
            match s.mark {
                Mark::LineMarkers | Mark::Line => {
                    chart
                        .draw_series(LineSeries::new(xy, color.stroke_width(line)))
                        .drawn()?;
                }
                Mark::Dashed => {
                    let (dash, gap) = (px(10.0), px(6.0));
                    chart
                        .draw_series(DashedLineSeries::new(
                            xy,
                            dash,
                            gap,
                            color.stroke_width(line),
                        ))
                        .drawn()?;
                }
                Mark::Markers => {}
            }
            let has_markers = matches!(s.mark, Mark::LineMarkers | Mark::Markers);
            if has_markers {
                chart
                    .draw_series(pts.iter().map(|p| {
                        EmptyElement::at((p.x, p.y))
                            + Polygon::new(marker(slot, radius, (0, 0)), color.filled())
                    }))
                    .drawn()?;
            }
            if !s.label.is_empty() {
                labelled = true;
                let has_line = s.mark != Mark::Markers;
                let shape = if has_markers {
                    marker(slot, radius, (12, 0))
                } else {
                    Vec::new()
                };
                let style = if has_line {
                    color.stroke_width(line)
                } else {
                    TRANSPARENT.stroke_width(0)
                };
                chart
                    .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                    .drawn()?
                    .label(&s.label)
                    .legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (24, 0)], style)
                            + Polygon::new(shape.clone(), color.filled())
                    });
            }
        }
        if let (Some(corner), true) = (self.legend, labelled) {
            chart
                .configure_series_labels()
                .position(match corner {
                    Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
                    Corner::UpperRight => SeriesLabelPosition::UpperRight,
                    Corner::LowerLeft => SeriesLabelPosition::LowerLeft,
                    Corner::LowerRight => SeriesLabelPosition::LowerRight,
                })
                .margin(px(10.0))
                .label_font(font(STYLE.legend * k))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(190, 190, 190))
                .draw()
                .drawn()?;
        }
        if let Some(inset) = &self.inset {
            let (xs, ys) = chart.plotting_area().get_pixel_range();
            let base = area.get_base_pixel();
            let f = inset.fraction.clamp(0.1, 0.9);
            let w = ((xs.end - xs.start) as f64 * f) as i32;
            let h = ((ys.end - ys.start) as f64 * f) as i32;
            let pad = px(6.0) as i32;
            let left = match inset.corner {
                Corner::UpperLeft | Corner::LowerLeft => xs.start + pad,
                Corner::UpperRight | Corner::LowerRight => xs.end - pad - w,
            };
            let top = match inset.corner {
                Corner::UpperLeft | Corner::UpperRight => ys.start + pad,
                Corner::LowerLeft | Corner::LowerRight => ys.end - pad - h,
            };
            let sub = area.clone().shrink(
                (left - base.0, top - base.1),
                (w.max(1) as u32, h.max(1) as u32),
            );
            let mut small = inset.chart.clone();
            small.inset = None;
            small.draw_scaled(&sub, k * STYLE.inset_scale)?;
            sub.draw(&Rectangle::new(
                [(0, 0), (w - 1, h - 1)],
                RGBColor(150, 150, 150).stroke_width(1),
            ))
            .drawn()?;
        }
        Ok(())
    }
}

impl Figure for Chart {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        self.draw_scaled(area, 1.0)
    }
}

/// A point in axis coordinates, with its error bars' ends (a lower end a log axis
/// cannot show is `-inf`).
struct AxisPoint {
    x: f64,
    y: f64,
    x_bar: Option<(f64, f64)>,
    y_bar: Option<(f64, f64)>,
}

struct Prepared {
    /// Palette slot (the series' index) and its drawable points.
    series: Vec<(usize, Vec<AxisPoint>)>,
    x: (f64, f64),
    y: (f64, f64),
}

/// The range of an axis in axis coordinates: the fixed one, or the finite values'
/// with a margin of 4% each side (a single value gets a range around it).
fn axis_range(axis: &Axis, values: impl Iterator<Item = f64>) -> (f64, f64) {
    if let Some((lo, hi)) = axis.range {
        return match axis.scale {
            Scale::Linear => (lo, hi),
            Scale::Log => (lo.log10(), hi.log10()),
        };
    }
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo < hi {
        let m = 0.04 * (hi - lo);
        (lo - m, hi + m)
    } else {
        let d = match axis.scale {
            Scale::Log => 0.5,
            Scale::Linear if lo == 0.0 => 1.0,
            Scale::Linear => 0.1 * lo.abs(),
        };
        (lo - d, hi + d)
    }
}

/// Tick positions (axis coordinates) over `[t0, t1]` and their labels: decades on
/// a log axis spanning one or more (with 2 and 5 between when there are few),
/// otherwise 1-2-5 steps in data values.
pub(crate) fn ticks(axis: &Axis, t0: f64, t1: f64) -> (Vec<f64>, Vec<(f64, String)>) {
    let mut out: Vec<(f64, String)> = Vec::new();
    if axis.is_log() && t1 - t0 >= 1.0 {
        let (first, last) = (t0.ceil() as i64, t1.floor() as i64);
        let step = ((last - first + 1) as f64 / 7.0).ceil().max(1.0) as i64;
        for e in (first..=last).step_by(step as usize) {
            out.push((e as f64, format!("10{}", superscript(e))));
        }
        if out.len() <= 2 {
            for e in (first - 1)..=last {
                for m in [2.0, 5.0] {
                    let t = e as f64 + f64::log10(m);
                    if (t0..=t1).contains(&t) {
                        let v = m * 10f64.powi(e as i32);
                        out.push((t, tick_label(v, v)));
                    }
                }
            }
            out.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
    } else if axis.is_log() {
        let (lo, hi) = (10f64.powf(t0), 10f64.powf(t1));
        let (values, step) = nice_ticks(lo, hi, 4);
        for v in values.into_iter().filter(|v| *v > 0.0) {
            out.push((v.log10(), tick_label(v, step)));
        }
    } else {
        let (values, step) = nice_ticks(t0, t1, 6);
        for v in values {
            out.push((v, tick_label(v, step)));
        }
    }
    (out.iter().map(|(t, _)| *t).collect(), out)
}

/// The label of the tick at `v`.
pub(crate) fn label_at(labels: &[(f64, String)], v: f64) -> String {
    labels
        .iter()
        .min_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()))
        .map(|(_, s)| s.clone())
        .unwrap_or_default()
}

/// The marker outline of palette slot `slot` (circle, square, triangle, diamond,
/// inverted triangle, hexagon), radius `r` pixels, centred at `at`.
pub(crate) fn marker(slot: usize, r: i32, at: (i32, i32)) -> Vec<(i32, i32)> {
    let poly = |n: usize, phase: f64, scale: f64| -> Vec<(i32, i32)> {
        (0..n)
            .map(|k| {
                let a = phase + std::f64::consts::TAU * k as f64 / n as f64;
                let rr = r as f64 * scale;
                (
                    at.0 + (rr * a.cos()).round() as i32,
                    at.1 - (rr * a.sin()).round() as i32,
                )
            })
            .collect()
    };
    use std::f64::consts::FRAC_PI_2;
    match slot % 6 {
        0 => poly(16, 0.0, 1.0),
        1 => poly(4, FRAC_PI_2 / 2.0, 1.2),
        2 => poly(3, FRAC_PI_2, 1.3),
        3 => poly(4, 0.0, 1.3),
        4 => poly(3, -FRAC_PI_2, 1.3),
        _ => poly(6, 0.0, 1.15),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::{check, render_png};

    fn msd_like() -> Vec<Point> {
        (1..60)
            .map(|k| {
                let t = 0.5 * 1.12f64.powi(k);
                Point::new(t, 4e-3 * t * (1.0 + 0.2 / t)).y_err(4e-4 * t)
            })
            .collect()
    }

    #[test]
    fn charts_with_log_axes_error_bars_legend_and_inset_are_drawn() {
        let inset = Chart::new("", Axis::linear("σ"), Axis::linear("p0*"))
            .series(Series::markers(
                "",
                vec![Point::new(0.1, 3.8).y_err(0.01), Point::new(0.2, 3.82)],
            ))
            .legend(None);
        let chart = Chart::new("MSD", Axis::log("t (1/D_r)"), Axis::log("⟨Δr²⟩ (A₀)"))
            .series(Series::markers("measured", msd_like()))
            .series(Series::line(
                "4Dt",
                vec![Point::new(0.5, 2e-3), Point::new(400.0, 1.6)],
            ))
            .series(Series::new(
                "dashed",
                vec![Point::new(1.0, 1e-2), Point::new(100.0, 1.0)],
                Mark::Dashed,
            ))
            .series(Series::line_markers(
                "with NaN, zero and x errors",
                vec![
                    Point::new(2.0, f64::NAN),
                    Point::new(3.0, 0.0),
                    Point::new(5.0, 0.05).x_err(1.0).y_err(0.1),
                    Point::new(20.0, 0.3),
                ],
            ))
            .series(Series::markers("empty", vec![]))
            .inset(inset, Corner::LowerRight);
        check::drawn(&chart, "chart_log");
        let linear = Chart::new("q(t)", Axis::linear("t"), Axis::linear("q")).series(Series::line(
            "q",
            Point::xy(&[0.0, 1.0, 2.0], &[3.9, 3.88, 3.87]),
        ));
        check::drawn(&linear, "chart_linear");
        let flat = Chart::new("one point", Axis::linear("x"), Axis::log("y"))
            .series(Series::markers("", vec![Point::new(1.0, 1.0)]));
        check::drawn(&flat, "chart_one_point");
    }

    #[test]
    fn nothing_drawable_is_an_error_naming_why() {
        let err = |c: &Chart| render_png(c).unwrap_err().to_string();
        let empty = Chart::new("E", Axis::linear("x"), Axis::linear("y"))
            .series(Series::markers("a", vec![]));
        assert_eq!(err(&empty), "chart `E`: nothing to draw: it has no points");
        let nan = Chart::new("N", Axis::linear("x"), Axis::linear("y"))
            .series(Series::markers("a", vec![Point::new(f64::NAN, 1.0)]));
        assert!(
            err(&nan).contains("none of its 1 points is finite"),
            "{}",
            err(&nan)
        );
        let log = Chart::new("L", Axis::linear("x"), Axis::log("D")).series(Series::markers(
            "a",
            vec![Point::new(1.0, 0.0), Point::new(2.0, -1.0)],
        ));
        assert!(
            err(&log).contains("is positive on the log axis D"),
            "{}",
            err(&log)
        );
        let range = Chart::new("R", Axis::log("x").range(0.0, 1.0), Axis::linear("y"))
            .series(Series::markers("a", vec![Point::new(1.0, 1.0)]));
        assert!(
            err(&range).contains("not a positive finite interval"),
            "{}",
            err(&range)
        );
    }

    #[test]
    fn log_ticks_are_decades_or_nice_values() {
        let (t, labels) = ticks(&Axis::log("x"), -3.2, 1.1);
        assert_eq!(t, vec![-3.0, -2.0, -1.0, 0.0, 1.0]);
        assert_eq!(labels[0].1, "10⁻³");
        let (_, labels) = ticks(&Axis::log("x"), 0.55, 0.62);
        assert!(
            labels
                .iter()
                .all(|(_, l)| l.starts_with('3') || l.starts_with('4')),
            "{labels:?}"
        );
        let (_, labels) = ticks(&Axis::log("x"), -0.1, 1.2);
        let names: Vec<&str> = labels.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(names, ["10⁰", "2", "5", "10¹"]);
    }
}
