//! Figures: one style, XY charts, colour maps and tissue pictures, each saved as
//! both PNG and SVG from the same drawing code.
//!
//! A figure is a value that implements [`Figure`]: [`Chart`] (lines and markers
//! with error bars, linear or log axes, a legend, an optional inset), [`Heatmap`]
//! (a colour map over a grid with a colour bar, straight lines and markers),
//! [`TissueView`] (the Voronoi cells of a tissue, filled per cell), [`FieldView`]
//! (a substrate's tiles, optionally under the cell outlines) and [`Grid`] (several
//! of those side by side), each optionally [`Captioned`]. [`save`] writes `STEM.png` and `STEM.svg`; a movie
//! draws the same values on plotters' GIF backend with [`Figure::draw`].
//!
//! Text comes from DejaVu Sans, embedded in the binary and registered on first
//! use as plotters' `sans-serif`, so no system font is needed (the SVG names the
//! family `sans-serif`, which any viewer has). Labels may use DejaVu's symbols:
//! `σ`, `ξ`, `χ`, `φ`, `⟨p₀⟩`, `√A₀`, `D*`, super- and subscript digits. Not
//! combining marks: plotters places each glyph by its own bounds, so the macron of
//! `p̄₀` lands beside the `p`; write the mean shape index `⟨p₀⟩` (or `p0bar`).
//!
//! ```no_run
//! use confluent::plot::{Axis, Chart, Point, Series, save};
//!
//! let points: Vec<Point> = [(3.7, 1e-4, 2e-5), (3.8, 1e-3, 1e-4), (3.9, 8e-3, 5e-4)]
//!     .iter()
//!     .map(|&(x, y, e)| Point::new(x, y).y_err(e))
//!     .collect();
//! let chart = Chart::new("Diffusion", Axis::linear("⟨p₀⟩"), Axis::log("D (units of D*)"))
//!     .series(Series::line_markers("S, σ = 0.184", points));
//! save(&chart, std::path::Path::new("plots/d_vs_p0")).unwrap(); // d_vs_p0.png, .svg
//! ```

pub mod chart;
pub mod heatmap;
pub mod run;
pub mod tissue;

pub use chart::{Axis, Chart, Corner, Inset, Mark, Point, Scale, Series};
pub use heatmap::{Heatmap, Line};
pub use tissue::{
    FieldView, Polygon, TissueView, mesh_polygons, polygon_area, rigidity_colors, voronoi_polygons,
};

use crate::output::write_atomic;
use anyhow::{Context, Result, anyhow, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

/// The one style of every figure: pixel sizes of text, lines and markers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Default figure size in pixels (width, height).
    pub size: (u32, u32),
    /// Size of a square picture (tissues, substrates), including its colour bar.
    pub square: (u32, u32),
    /// Title font size (pixels).
    pub title: f64,
    /// Axis label font size.
    pub label: f64,
    /// Tick label font size.
    pub tick: f64,
    /// Legend font size.
    pub legend: f64,
    /// Series line width.
    pub line: u32,
    /// Marker radius.
    pub marker: i32,
    /// Error bar cap half-width.
    pub cap: i32,
    /// Margin around a figure.
    pub margin: u32,
    /// Font sizes of an inset, relative to the main chart's.
    pub inset_scale: f64,
}

/// The style every figure uses.
pub const STYLE: Style = Style {
    size: (900, 640),
    square: (760, 640),
    title: 26.0,
    label: 22.0,
    tick: 17.0,
    legend: 17.0,
    line: 2,
    marker: 5,
    cap: 4,
    margin: 14,
    inset_scale: 0.75,
};

/// Seven colours that stay distinguishable, also to colour-blind readers (Okabe
/// and Ito's palette without its yellow, which is too light on white).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
];

/// The `i`-th palette colour (cycling).
pub fn palette(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Rigid cells in tissue pictures.
pub const RIGID: RGBColor = RGBColor(0, 0, 0);
/// Fluid cells in tissue pictures.
pub const FLUID: RGBColor = RGBColor(175, 175, 175);
/// A missing value (NaN) in a colour map; lighter than [`FLUID`], and outside viridis.
pub const MISSING: RGBColor = RGBColor(205, 205, 205);
/// Text, axes and cell edges.
pub const INK: RGBColor = RGBColor(30, 30, 30);

/// Registers the embedded DejaVu Sans as `sans-serif` (once per process). Every
/// drawing function calls it, so callers never need to.
pub fn register_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The fonts are the crate's own bytes: a failure is a broken build.
        for (style, bytes) in [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
            (FontStyle::Oblique, dejavu::sans::oblique()),
            (FontStyle::Italic, dejavu::sans::oblique()),
        ] {
            if plotters::style::register_font("sans-serif", style, bytes).is_err() {
                panic!("the embedded DejaVu Sans does not parse");
            }
        }
    });
}

/// Text in the figures' font at `size` pixels.
pub(crate) fn font(size: f64) -> TextStyle<'static> {
    register_fonts();
    ("sans-serif", size).into_font().color(&INK)
}

/// Something that draws itself on any plotters drawing area, so that one drawing
/// code serves PNG, SVG and GIF.
pub trait Figure {
    /// Pixel size (width, height) [`save`] draws it at.
    fn size(&self) -> (u32, u32) {
        STYLE.size
    }

    /// Draws the figure over the whole of `area` (white background included).
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Turns a plotters error (generic over the backend, so not `'static`) into ours.
pub(crate) trait Drawn<T> {
    /// The result, its error as text.
    fn drawn(self) -> Result<T>;
}

impl<T, E: std::fmt::Display> Drawn<T> for std::result::Result<T, E> {
    fn drawn(self) -> Result<T> {
        self.map_err(|e| anyhow!("drawing failed: {e}"))
    }
}

/// The figure as PNG bytes at its [`Figure::size`].
pub fn render_png(figure: &impl Figure) -> Result<Vec<u8>> {
    let (w, h) = figure.size();
    let mut rgb = vec![0u8; 3 * w as usize * h as usize];
    {
        let area = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        figure.draw(&area)?;
        area.present().drawn()?;
    }
    let mut png = Vec::new();
    let mut encoder = png::Encoder::new(&mut png, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut w| w.write_image_data(&rgb))
        .context("encoding the PNG")?;
    Ok(png)
}

/// The figure as an SVG document at its [`Figure::size`].
pub fn render_svg(figure: &impl Figure) -> Result<String> {
    let mut svg = String::new();
    {
        let area = SVGBackend::with_string(&mut svg, figure.size()).into_drawing_area();
        figure.draw(&area)?;
        area.present().drawn()?;
    }
    Ok(svg)
}

/// Writes `figure` to `STEM.png` and `STEM.svg` (an extension on `stem` is
/// replaced), each atomically, creating the folder; returns both paths. Errors
/// name the file.
pub fn save(figure: &impl Figure, stem: &Path) -> Result<[PathBuf; 2]> {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let bytes = render_png(figure).with_context(|| format!("drawing {}", png.display()))?;
    write_atomic(&png, &bytes)?;
    let text = render_svg(figure).with_context(|| format!("drawing {}", svg.display()))?;
    write_atomic(&svg, text.as_bytes())?;
    Ok([png, svg])
}

/// A map from values to colours: viridis over `[min, max]` (linear or log), with a
/// label for its colour bar. NaN (and, on a log scale, non-positive values) are
/// [`MISSING`]; values outside the range take the end colours.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorScale {
    /// Colour bar label, e.g. `"D/D*"`.
    pub label: String,
    /// Value at the dark end.
    pub min: f64,
    /// Value at the bright end.
    pub max: f64,
    /// Logarithmic scale (`min > 0`).
    pub log: bool,
}

impl ColorScale {
    /// A linear scale over `[min, max]`.
    pub fn linear(label: &str, min: f64, max: f64) -> Result<Self> {
        Self::checked(label, min, max, false)
    }

    /// A logarithmic scale over `[min, max]`, `0 < min`.
    pub fn log(label: &str, min: f64, max: f64) -> Result<Self> {
        Self::checked(label, min, max, true)
    }

    /// A scale spanning the finite values of `values` (positive ones when `log`);
    /// an error if there are none. Equal values get a small range around them.
    pub fn fit(label: &str, values: &[f64], log: bool) -> Result<Self> {
        let usable = values
            .iter()
            .copied()
            .filter(|v| v.is_finite() && (!log || *v > 0.0));
        let (lo, hi) = usable.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        if lo > hi {
            bail!(
                "colour scale `{label}`: no {} value among {} to scale colours by",
                if log { "positive finite" } else { "finite" },
                values.len()
            );
        }
        let (lo, hi) = if lo < hi {
            (lo, hi)
        } else if log {
            (lo / 1.1, hi * 1.1)
        } else {
            let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.05 };
            (lo - d, hi + d)
        };
        Self::checked(label, lo, hi, log)
    }

    fn checked(label: &str, min: f64, max: f64, log: bool) -> Result<Self> {
        if !(min.is_finite() && max.is_finite() && min < max) {
            bail!("colour scale `{label}`: the range [{min}, {max}] is not a finite interval");
        }
        if log && min <= 0.0 {
            bail!("colour scale `{label}`: a log scale needs a positive minimum, got {min}");
        }
        Ok(Self {
            label: label.to_string(),
            min,
            max,
            log,
        })
    }

    /// Where `v` sits on the scale, 0 (min) to 1 (max), clamped; `None` for a
    /// value the scale cannot place.
    pub fn position(&self, v: f64) -> Option<f64> {
        if !v.is_finite() || (self.log && v <= 0.0) {
            return None;
        }
        let t = if self.log {
            (v / self.min).ln() / (self.max / self.min).ln()
        } else {
            (v - self.min) / (self.max - self.min)
        };
        Some(t.clamp(0.0, 1.0))
    }

    /// The colour of `v`.
    pub fn color(&self, v: f64) -> RGBColor {
        self.position(v).map_or(MISSING, viridis)
    }
}

/// Viridis (matplotlib's perceptually uniform map) at `t` in `[0, 1]`: eight of
/// its colours, evenly spaced, interpolated linearly (plotters' table; its
/// `colormaps` feature does not build without `full_palette`).
pub fn viridis(t: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 8] = [
        (68.0, 1.0, 84.0),
        (70.0, 50.0, 127.0),
        (54.0, 92.0, 141.0),
        (39.0, 127.0, 143.0),
        (31.0, 162.0, 136.0),
        (74.0, 194.0, 110.0),
        (160.0, 219.0, 57.0),
        (254.0, 232.0, 37.0),
    ];
    let s = t.clamp(0.0, 1.0) * (ANCHORS.len() - 1) as f64;
    let k = (s.floor() as usize).min(ANCHORS.len() - 2);
    let f = s - k as f64;
    let (a, b) = (ANCHORS[k], ANCHORS[k + 1]);
    let mix = |p: f64, q: f64| (p + f * (q - p)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Several figures side by side in `columns` columns (rows as needed), each at
/// its own [`Figure::size`] scaled to the cell: e.g. the substrate at three ξ.
pub struct Grid<F> {
    /// The panels, row by row.
    pub panels: Vec<F>,
    /// Panels per row (at least 1).
    pub columns: usize,
}

impl<F: Figure> Figure for Grid<F> {
    fn size(&self) -> (u32, u32) {
        let cols = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols).max(1);
        let (w, h) = self
            .panels
            .iter()
            .map(Figure::size)
            .fold((0, 0), |(w, h), (a, b)| (w.max(a), h.max(b)));
        (w.max(1) * cols as u32, h.max(1) * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        if self.panels.is_empty() {
            bail!("a grid of figures needs at least one panel");
        }
        let cols = self.columns.clamp(1, self.panels.len());
        let rows = self.panels.len().div_ceil(cols);
        area.fill(&WHITE).drawn()?;
        for (panel, cell) in self.panels.iter().zip(area.split_evenly((rows, cols))) {
            panel.draw(&cell)?;
        }
        Ok(())
    }
}

/// A linear coordinate over `[lo, hi]` whose ticks are the ones given: the axis
/// of every chart here (plotters' `WithKeyPoints` would do, but cannot take a
/// label formatter).
#[derive(Clone, Debug)]
pub(crate) struct Ticked {
    pub lo: f64,
    pub hi: f64,
    pub ticks: Vec<f64>,
}

impl plotters::coord::ranged1d::Ranged for Ticked {
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = (v - self.lo) / (self.hi - self.lo);
        limit.0 + ((limit.1 - limit.0) as f64 * t + 1e-3).floor() as i32
    }

    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// A figure with a caption under it (e.g. what a quick-scale run cut: N, samples,
/// steps); the caption's lines are its `\n`-separated parts.
pub struct Captioned<F> {
    /// The figure.
    pub figure: F,
    /// The caption.
    pub text: String,
}

impl<F: Figure> Captioned<F> {
    fn line_height() -> u32 {
        (STYLE.legend * 1.5).round() as u32
    }

    fn band(&self) -> u32 {
        let lines = self.text.lines().count() as u32;
        if lines == 0 {
            0
        } else {
            lines * Self::line_height() + STYLE.margin
        }
    }
}

impl<F: Figure> Figure for Captioned<F> {
    fn size(&self) -> (u32, u32) {
        let (w, h) = self.figure.size();
        (w, h + self.band())
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let (_, h) = area.dim_in_pixel();
        let (top, bottom) = area.split_vertically(h.saturating_sub(self.band()));
        self.figure.draw(&top)?;
        bottom.fill(&WHITE).drawn()?;
        for (k, line) in self.text.lines().enumerate() {
            let y = (k as u32 * Self::line_height()) as i32;
            bottom
                .draw_text(line, &font(STYLE.legend), (STYLE.margin as i32, y))
                .drawn()?;
        }
        Ok(())
    }
}

/// Tick positions for an axis over `[lo, hi]`: about `target` "nice" values
/// (1, 2, 5 times a power of ten) and the step between them.
pub(crate) fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, f64) {
    let raw = (hi - lo) / target.max(1) as f64;
    let mut e = raw.log10().floor() as i32;
    let mag = 10f64.powi(e);
    let m = match [1.0, 2.0, 5.0].iter().find(|&&m| m * mag >= raw) {
        Some(&m) => m,
        None => {
            e += 1;
            1.0
        }
    };
    // k m 10^e divided, not multiplied, by a negative power: 0.6 rather than
    // 0.6000000000000001.
    let at = |k: f64| {
        if e >= 0 {
            k * m * 10f64.powi(e)
        } else {
            k * m / 10f64.powi(-e)
        }
    };
    let step = at(1.0);
    let (first, last) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
    // -0 reads as noise on a tick.
    let ticks = (first..=last).map(|k| at(k as f64) + 0.0).collect();
    (ticks, step)
}

/// A tick label for `v` on ticks `step` apart: as many decimals as the step needs,
/// or `m×10ⁿ` for very large or small values.
pub(crate) fn tick_label(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let e = a.log10().floor();
        let m = v / 10f64.powf(e);
        let decimals = (-(step / 10f64.powf(e)).log10().floor()).clamp(0.0, 3.0) as usize;
        let m = format!("{m:.decimals$}");
        return if m == "1" {
            format!("10{}", superscript(e as i64))
        } else {
            format!("{m}×10{}", superscript(e as i64))
        };
    }
    let decimals = (-step.log10().floor()).clamp(0.0, 10.0) as usize;
    format!("{v:.decimals$}")
}

/// `n` in superscript digits (`⁻³`).
pub(crate) fn superscript(n: i64) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut s = String::new();
    if n < 0 {
        s.push('⁻');
    }
    for c in n.unsigned_abs().to_string().chars() {
        s.push(DIGITS[c as usize - '0' as usize]);
    }
    s
}

/// The vertical colour bar of `scale` over `area`: the gradient with ticks and the
/// scale's label.
///
/// `span` is the main plotting area's vertical pixel range (absolute), which the
/// bar spans too; its label stands above it.
pub(crate) fn draw_colorbar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    scale: &ColorScale,
    span: std::ops::Range<i32>,
) -> Result<()> {
    let (_, h) = area.dim_in_pixel();
    let base = area.get_base_pixel().1;
    let top = (span.start - base).clamp(0, h as i32) as u32;
    let bottom = (h as i32 - (span.end - base)).clamp(0, h as i32) as u32;
    let (t0, t1) = if scale.log {
        (scale.min.log10(), scale.max.log10())
    } else {
        (scale.min, scale.max)
    };
    let axis = if scale.log {
        Axis::log(&scale.label)
    } else {
        Axis::linear(&scale.label)
    };
    let (ticks, labels) = chart::ticks(&axis, t0, t1);
    let mut chart = ChartBuilder::on(area)
        .margin_top(top)
        .margin_bottom(bottom)
        .margin_left(4)
        .margin_right(STYLE.margin)
        .set_label_area_size(LabelAreaPosition::Right, 70)
        .build_cartesian_2d(
            Ticked {
                lo: 0.0,
                hi: 1.0,
                ticks: Vec::new(),
            },
            Ticked {
                lo: t0,
                hi: t1,
                ticks,
            },
        )
        .drawn()?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_label_style(font(STYLE.tick))
        .y_label_formatter(&|v| chart::label_at(&labels, *v))
        .axis_style(INK)
        .draw()
        .drawn()?;
    let steps = 200;
    chart
        .draw_series((0..steps).map(|k| {
            let a = t0 + (t1 - t0) * k as f64 / steps as f64;
            let b = t0 + (t1 - t0) * (k + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                viridis((k as f64 + 0.5) / steps as f64).filled(),
            )
        }))
        .drawn()?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, t0), (1.0, t1)],
            INK.stroke_width(1),
        )))
        .drawn()?;
    let (xs, _) = chart.plotting_area().get_pixel_range();
    let at = (
        (xs.start + xs.end) / 2 - area.get_base_pixel().0,
        top as i32 - 8,
    );
    let style = font(STYLE.label).pos(Pos::new(HPos::Center, VPos::Bottom));
    area.draw_text(&scale.label, &style, at).drawn()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_nice_and_labels_read_well() {
        let (t, step) = nice_ticks(0.03, 0.97, 5);
        assert_eq!(step, 0.2);
        assert_eq!(t, vec![0.2, 0.4, 0.6, 0.8]);
        assert_eq!(tick_label(0.4, 0.2), "0.4");
        assert_eq!(tick_label(2e-5, 1e-5), "2×10⁻⁵");
        assert_eq!(tick_label(1e6, 1e6), "10⁶");
        assert_eq!(tick_label(3.85, 0.05), "3.85");
        assert_eq!(superscript(-12), "⁻¹²");
    }

    #[test]
    fn text_is_drawn_from_the_embedded_font() {
        // No system fonts here: every dark pixel comes from DejaVu.
        let (w, h) = (240u32, 60u32);
        let mut rgb = vec![255u8; 3 * (w * h) as usize];
        {
            let area = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            area.draw_text("⟨p₀⟩ σ ξ χ φ √A₀ f_r 10⁻³", &font(20.0), (4, 20))
                .unwrap();
            area.present().unwrap();
        }
        let dark = rgb.chunks(3).filter(|p| p[0] < 128).count();
        assert!(dark > 200, "only {dark} dark pixels: no glyphs drawn");
    }

    #[test]
    fn colour_scales_refuse_what_they_cannot_show() {
        assert!(ColorScale::fit("x", &[f64::NAN], false).is_err());
        let e = ColorScale::fit("D", &[-1.0, 0.0], true).unwrap_err();
        assert!(e.to_string().contains("positive"), "{e}");
        let s = ColorScale::fit("D", &[1.0, 100.0, f64::NAN], true).unwrap();
        assert_eq!(s.color(f64::NAN), MISSING);
        assert_eq!(s.position(10.0), Some(0.5));
        assert_eq!(s.color(1e9), viridis(1.0));
        let flat = ColorScale::fit("p0", &[3.8, 3.8], false).unwrap();
        assert!(flat.min < 3.8 && 3.8 < flat.max);
    }
}

/// Checks shared by the drawing tests.
#[cfg(test)]
pub(crate) mod check {
    use super::*;

    /// Renders `figure` both ways and checks each is a real picture: the PNG
    /// decodes at the figure's size and is not one colour, the SVG has shapes and
    /// text. Writes both to the temporary folder's `confluent-plot-tests/NAME`, for
    /// a look.
    pub fn drawn(figure: &impl Figure, name: &str) {
        let png = render_png(figure).unwrap();
        let (w, h) = figure.size();
        let decoder = png::Decoder::new(&png[..]);
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w, h));
        let pixels = &buf[..info.buffer_size()];
        let first = &pixels[..3];
        let distinct = pixels.chunks(3).filter(|p| p != &first).count();
        assert!(
            distinct > (w * h / 200) as usize,
            "{name}: the PNG is nearly blank"
        );
        let svg = render_svg(figure).unwrap();
        assert!(svg.contains("<svg"), "{name}: no <svg>");
        let shapes = [
            "<path",
            "<polygon",
            "<polyline",
            "<rect",
            "<circle",
            "<line",
        ]
        .iter()
        .map(|t| svg.matches(t).count())
        .sum::<usize>();
        assert!(shapes > 10, "{name}: only {shapes} shapes in the SVG");
        assert!(svg.contains("<text"), "{name}: no text in the SVG");
        let dir = std::env::temp_dir().join("confluent-plot-tests");
        save(figure, &dir.join(name)).unwrap();
    }
}
