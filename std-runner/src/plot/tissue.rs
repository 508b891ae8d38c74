//! Tissue pictures: the Voronoi cells from core's periodic Delaunay mesh, and
//! substrate fields under the cell outlines.
//!
//! A cell's Voronoi polygon has a vertex at the circumcentre of each Delaunay
//! triangle around it, in the mesh's counter-clockwise order. Each is computed in
//! the cell's own frame from the minimum images of its neighbours (every mesh edge
//! is shorter than half the box, so those are the triangle's images), then placed
//! at the cell's position: a polygon is whole and may reach out of the box. The
//! pictures draw each polygon and its periodic images clipped to the box.

use super::{
    ColorScale, Drawn, FLUID, Figure, INK, RIGID, STYLE, Ticked, draw_colorbar, font, nice_ticks,
    tick_label,
};
use crate::tissue::Tissue;
use anyhow::{Context, Result, bail};
use confluent_core::mesh::{Buffer, Mesh};
use confluent_core::{Moduli, PeriodicBox};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A cell's Voronoi polygon: vertices counter-clockwise, in box coordinates around
/// the cell's position in the box (so possibly beyond the box's edges).
pub type Polygon = Vec<(f64, f64)>;

/// The Voronoi polygon of every cell of a built `mesh` of the positions `(x, y)`
/// (wrapped into `bx`), indexed by cell. An unbuilt mesh gives empty polygons.
pub fn mesh_polygons<T: Buffer<[u32; 3]>, C: Buffer<u32>>(
    mesh: &Mesh<T, C>,
    bx: &PeriodicBox,
    x: &[f64],
    y: &[f64],
) -> Vec<Polygon> {
    (0..mesh.cells() as u32)
        .map(|i| {
            let c = i as usize;
            let rel = |j: u32| bx.min_image(x[j as usize] - x[c], y[j as usize] - y[c]);
            let ring: Vec<(f64, f64)> = mesh.neighbors(i).map(rel).collect();
            (0..ring.len())
                .map(|m| {
                    let (cx, cy) = circumcentre(ring[m], ring[(m + 1) % ring.len()]);
                    (x[c] + cx, y[c] + cy)
                })
                .collect()
        })
        .collect()
}

/// The circumcentre of the triangle `(0, a, b)`.
fn circumcentre(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let (aa, bb) = (a.0 * a.0 + a.1 * a.1, b.0 * b.0 + b.1 * b.1);
    let d = 2.0 * (a.0 * b.1 - a.1 * b.0);
    ((b.1 * aa - a.1 * bb) / d, (a.0 * bb - b.0 * aa) / d)
}

/// The Voronoi polygons of cells at `(x, y)` in the periodic box `bx`, from a mesh
/// built for them (positions are wrapped into the box first). Errors name the
/// problem (coincident cells, too few cells, a gap of half the box).
pub fn voronoi_polygons(bx: &PeriodicBox, x: &[f64], y: &[f64]) -> Result<Vec<Polygon>> {
    if x.len() != y.len() {
        bail!("{} x positions but {} y positions", x.len(), y.len());
    }
    let (x, y): (Vec<f64>, Vec<f64>) = x.iter().zip(y).map(|(&a, &b)| bx.wrap(a, b)).unzip();
    let n = x.len();
    let moduli = Moduli {
        area: 1.0,
        perimeter: 1.0,
        preferred_area: 1.0,
    };
    let t = Tissue::new(*bx, x, y, vec![0.0; n], moduli)
        .with_context(|| format!("triangulating {n} cells for their Voronoi polygons"))?;
    Ok(mesh_polygons(&t.mesh, &t.bx, &t.cells.x, &t.cells.y))
}

/// The signed area of a polygon (positive counter-clockwise).
pub fn polygon_area(p: &[(f64, f64)]) -> f64 {
    let n = p.len();
    0.5 * (0..n)
        .map(|k| {
            let (a, b) = (p[k], p[(k + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum::<f64>()
}

/// `p` clipped to the rectangle `[0, lx] x [0, ly]` (Sutherland-Hodgman; the
/// polygons are convex, so the result is one convex polygon or empty).
fn clip(p: &[(f64, f64)], lx: f64, ly: f64) -> Polygon {
    let mut out: Polygon = p.to_vec();
    // Each edge of the box as (axis, bound, keep below).
    for (axis, bound, below) in [
        (0, 0.0, false),
        (0, lx, true),
        (1, 0.0, false),
        (1, ly, true),
    ] {
        let coord = |q: (f64, f64)| if axis == 0 { q.0 } else { q.1 };
        let keep = |q: (f64, f64)| {
            if below {
                coord(q) <= bound
            } else {
                coord(q) >= bound
            }
        };
        let input = std::mem::take(&mut out);
        for k in 0..input.len() {
            let (a, b) = (input[k], input[(k + 1) % input.len()]);
            if keep(a) {
                out.push(a);
            }
            if keep(a) != keep(b) {
                let t = (bound - coord(a)) / (coord(b) - coord(a));
                let mut q = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                // Exactly on the edge: no sliver from rounding.
                if axis == 0 {
                    q.0 = bound;
                } else {
                    q.1 = bound;
                }
                out.push(q);
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

/// The pieces of `p` and of its periodic images that lie in the box.
fn pieces(p: &[(f64, f64)], lx: f64, ly: f64) -> Vec<Polygon> {
    if p.len() < 3 {
        return Vec::new();
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in p {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let shifts = |lo: f64, hi: f64, l: f64| {
        let mut s = vec![0.0];
        if lo < 0.0 {
            s.push(l);
        }
        if hi > l {
            s.push(-l);
        }
        s
    };
    let mut out = Vec::new();
    for &sx in &shifts(x0, x1, lx) {
        for &sy in &shifts(y0, y1, ly) {
            let moved: Polygon = p.iter().map(|&(x, y)| (x + sx, y + sy)).collect();
            let c = clip(&moved, lx, ly);
            if c.len() >= 3 {
                out.push(c);
            }
        }
    }
    out
}

/// Cell colours for rigid (`true`: [`RIGID`], black) and fluid ([`FLUID`], grey) cells.
pub fn rigidity_colors(rigid: &[bool]) -> Vec<RGBColor> {
    rigid
        .iter()
        .map(|&r| if r { RIGID } else { FLUID })
        .collect()
}

/// A tissue picture: every cell's polygon filled with its colour, thin edges, the
/// box as the frame; an optional colour bar (for colours from a [`ColorScale`])
/// and legend swatches (for categories).
#[derive(Clone, Debug, PartialEq)]
pub struct TissueView {
    /// Title (empty: none).
    pub title: String,
    /// Box side lengths `(lx, ly)`.
    pub side: (f64, f64),
    /// Cell polygons ([`voronoi_polygons`]).
    pub polygons: Vec<Polygon>,
    /// Fill colour per cell.
    pub fill: Vec<RGBColor>,
    /// Edge colour.
    pub edge: RGBColor,
    /// Edge width in pixels (0: no edges).
    pub edge_width: u32,
    /// The colour bar of the fill colours' scale.
    pub color_bar: Option<ColorScale>,
    /// Legend swatches `(label, colour)`, e.g. rigid and fluid.
    pub legend: Vec<(String, RGBColor)>,
    /// Pixel size.
    pub size: (u32, u32),
}

impl TissueView {
    /// Cells filled by `fill`, with thin dark edges, no colour bar, no legend.
    pub fn new(title: &str, bx: &PeriodicBox, polygons: Vec<Polygon>, fill: Vec<RGBColor>) -> Self {
        Self {
            title: title.to_string(),
            side: (bx.lx(), bx.ly()),
            polygons,
            fill,
            edge: INK,
            edge_width: 1,
            color_bar: None,
            legend: Vec::new(),
            // Square: no colour bar.
            size: (STYLE.square.1, STYLE.square.1),
        }
    }

    /// Cells coloured by `values` on `scale`, with its colour bar (e.g. p0).
    pub fn colored(
        title: &str,
        bx: &PeriodicBox,
        polygons: Vec<Polygon>,
        values: &[f64],
        scale: ColorScale,
    ) -> Self {
        let fill = values.iter().map(|&v| scale.color(v)).collect();
        Self {
            color_bar: Some(scale),
            size: STYLE.square,
            ..Self::new(title, bx, polygons, fill)
        }
    }

    /// Rigid cells black and fluid cells grey, with a legend saying so.
    pub fn rigidity(title: &str, bx: &PeriodicBox, polygons: Vec<Polygon>, rigid: &[bool]) -> Self {
        let count = rigid.iter().filter(|&&r| r).count();
        Self {
            legend: vec![
                (format!("rigid ({count})"), RIGID),
                (format!("fluid ({})", rigid.len() - count), FLUID),
            ],
            // Mid-grey edges show on both black and grey cells.
            edge: RGBColor(105, 105, 105),
            ..Self::new(title, bx, polygons, rigidity_colors(rigid))
        }
    }
}

impl Figure for TissueView {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        if self.fill.len() != self.polygons.len() {
            bail!(
                "tissue picture `{}`: {} fill colours for {} cells",
                self.title,
                self.fill.len(),
                self.polygons.len()
            );
        }
        let outlines = (self.edge_width > 0).then_some((self.edge, self.edge_width));
        draw_box(
            area,
            &self.title,
            self.side,
            self.color_bar.as_ref(),
            &self.legend,
            |chart| {
                let (lx, ly) = self.side;
                let shapes = self
                    .polygons
                    .iter()
                    .zip(&self.fill)
                    .flat_map(|(p, &c)| pieces(p, lx, ly).into_iter().map(move |q| (q, c)));
                chart
                    .draw_series(
                        shapes.map(|(q, c)| plotters::element::Polygon::new(q, c.filled())),
                    )
                    .drawn()?;
                if let Some(edges) = outlines {
                    draw_outlines(chart, &self.polygons, self.side, edges)?;
                }
                Ok(())
            },
        )
    }
}

/// A raster field over the box (e.g. a substrate's tiles) with its colour bar, and
/// optionally the cell outlines over it.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldView {
    /// Title (empty: none).
    pub title: String,
    /// Box side lengths `(lx, ly)`.
    pub side: (f64, f64),
    /// Tiles per side.
    pub n: usize,
    /// Tile values, row-major: `values[j * n + i]` is column `i`, row `j` (as
    /// [`crate::substrate::Field`]).
    pub values: Vec<f64>,
    /// Colour scale of the values.
    pub scale: ColorScale,
    /// Cell polygons to outline over the field.
    pub outlines: Option<Vec<Polygon>>,
    /// Most rectangles drawn per side: a finer field is shown as the means over
    /// blocks of tiles (so an SVG of a 1024² substrate stays a few megabytes).
    pub max_blocks: usize,
    /// Pixel size.
    pub size: (u32, u32),
}

impl FieldView {
    /// The field of `n x n` tile `values` over `bx`, coloured by `scale`.
    pub fn new(
        title: &str,
        bx: &PeriodicBox,
        n: usize,
        values: Vec<f64>,
        scale: ColorScale,
    ) -> Self {
        Self {
            title: title.to_string(),
            side: (bx.lx(), bx.ly()),
            n,
            values,
            scale,
            outlines: None,
            max_blocks: 200,
            size: STYLE.square,
        }
    }

    /// With the outlines of the cells `polygons` over the field.
    pub fn with_outlines(mut self, polygons: Vec<Polygon>) -> Self {
        self.outlines = Some(polygons);
        self
    }
}

impl Figure for FieldView {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<()> {
        let n = self.n;
        if n == 0 || self.values.len() != n * n {
            bail!(
                "field picture `{}`: {} values for {n} x {n} tiles",
                self.title,
                self.values.len()
            );
        }
        let blocks = n.min(self.max_blocks.max(1));
        let (lx, ly) = self.side;
        draw_box(
            area,
            &self.title,
            self.side,
            Some(&self.scale),
            &[],
            |chart| {
                let rects = (0..blocks).flat_map(|bj| {
                    (0..blocks).map(move |bi| {
                        // Tiles bi*n/blocks .. (bi+1)*n/blocks: every tile in one block.
                        let (i0, i1) = (bi * n / blocks, (bi + 1) * n / blocks);
                        let (j0, j1) = (bj * n / blocks, (bj + 1) * n / blocks);
                        let (mut sum, mut count) = (0.0, 0usize);
                        for j in j0..j1 {
                            for v in &self.values[j * n + i0..j * n + i1] {
                                if v.is_finite() {
                                    sum += v;
                                    count += 1;
                                }
                            }
                        }
                        let mean = if count > 0 {
                            sum / count as f64
                        } else {
                            f64::NAN
                        };
                        let (fx, fy) = (lx / n as f64, ly / n as f64);
                        Rectangle::new(
                            [
                                (i0 as f64 * fx, j0 as f64 * fy),
                                (i1 as f64 * fx, j1 as f64 * fy),
                            ],
                            self.scale.color(mean).filled(),
                        )
                    })
                });
                chart.draw_series(rects).drawn()?;
                if let Some(p) = &self.outlines {
                    draw_outlines(chart, p, self.side, (INK, 1))?;
                }
                Ok(())
            },
        )
    }
}

type BoxChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Ticked, Ticked>>;

/// The frame shared by tissue and field pictures: a square plotting area over the
/// box (axes in units of sqrt(A0)), `content` drawn in it, then the colour bar on
/// the right and the legend swatches.
fn draw_box<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    (lx, ly): (f64, f64),
    color_bar: Option<&ColorScale>,
    legend: &[(String, RGBColor)],
    content: impl FnOnce(&mut BoxChart<'_, DB>) -> Result<()>,
) -> Result<()> {
    if !(lx > 0.0 && ly > 0.0 && lx.is_finite() && ly.is_finite()) {
        bail!("picture `{title}`: the box {lx} x {ly} is not a finite positive size");
    }
    area.fill(&WHITE).drawn()?;
    let (w, _) = area.dim_in_pixel();
    let bar_width = if color_bar.is_some() {
        150.min(w / 3)
    } else {
        0
    };
    let (left, right) = area.split_horizontally(w - bar_width);
    let left = if title.is_empty() {
        left
    } else {
        left.titled(title, font(STYLE.title)).drawn()?
    };
    let axis = |l: f64| {
        let (ticks, step) = nice_ticks(0.0, l, 5);
        let labels: Vec<(f64, String)> = ticks.iter().map(|&t| (t, tick_label(t, step))).collect();
        (
            Ticked {
                lo: 0.0,
                hi: l,
                ticks,
            },
            labels,
        )
    };
    let ((x_axis, x_labels), (y_axis, y_labels)) = (axis(lx), axis(ly));
    let build = |extra_w: u32, extra_h: u32| {
        ChartBuilder::on(&left)
            .margin(STYLE.margin)
            .margin_right(STYLE.margin + extra_w)
            .margin_bottom(STYLE.margin + extra_h)
            .x_label_area_size(56)
            .y_label_area_size(64)
            .build_cartesian_2d(x_axis.clone(), y_axis.clone())
            .drawn()
    };
    // A box of the box's proportions keeps cells their shape: shrink the area's
    // longer side.
    let (xs, ys) = build(0, 0)?.plotting_area().get_pixel_range();
    let (pw, ph) = ((xs.end - xs.start) as f64, (ys.end - ys.start) as f64);
    let scale = (pw / lx).min(ph / ly);
    let mut chart = build((pw - scale * lx) as u32, (ph - scale * ly) as u32)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (√A₀)")
        .y_desc("y (√A₀)")
        .label_style(font(STYLE.tick))
        .axis_desc_style(font(STYLE.label))
        .x_label_formatter(&|v| super::chart::label_at(&x_labels, *v))
        .y_label_formatter(&|v| super::chart::label_at(&y_labels, *v))
        .axis_style(INK)
        .draw()
        .drawn()?;
    content(&mut chart)?;
    for (label, color) in legend {
        let c = *color;
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .drawn()?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 7), (x + 16, y + 7)], c.filled()));
    }
    if !legend.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(font(STYLE.legend))
            .background_style(WHITE.mix(0.9))
            .border_style(INK)
            .draw()
            .drawn()?;
    }
    if let Some(scale) = color_bar {
        draw_colorbar(&right, scale)?;
    }
    Ok(())
}

/// The cell edges (each polygon's boundary and its images, clipped to the box).
fn draw_outlines<DB: DrawingBackend>(
    chart: &mut BoxChart<'_, DB>,
    polygons: &[Polygon],
    (lx, ly): (f64, f64),
    (color, width): (RGBColor, u32),
) -> Result<()> {
    let rings = polygons.iter().flat_map(|p| pieces(p, lx, ly));
    // A clipped piece's sides on the box edge are the frame, not cell edges; the
    // frame is drawn over them by the axes anyway, so the closed ring is fine.
    chart
        .draw_series(rings.map(|mut q| {
            q.push(q[0]);
            PathElement::new(q, color.stroke_width(width))
        }))
        .drawn()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::check;

    /// A jittered 16 x 16 lattice in a box of side 16 (N = 256, A0 = 1).
    fn jittered() -> (PeriodicBox, Vec<f64>, Vec<f64>) {
        let bx = PeriodicBox::new(16.0, 16.0).unwrap();
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut r = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for j in 0..16 {
            for i in 0..16 {
                // Shifted by half a cell so some cells straddle the box's edges.
                let (a, b) = bx.wrap(i as f64 + 0.8 * r() - 0.4 - 0.5, j as f64 + 0.8 * r() - 0.4);
                x.push(a);
                y.push(b);
            }
        }
        (bx, x, y)
    }

    #[test]
    fn polygons_tile_the_box_with_the_areas_core_measures() {
        let (bx, x, y) = jittered();
        let polygons = voronoi_polygons(&bx, &x, &y).unwrap();
        let areas: Vec<f64> = polygons.iter().map(|p| polygon_area(p)).collect();
        let total: f64 = areas.iter().sum();
        assert!(
            ((total - bx.area()) / bx.area()).abs() < 1e-9,
            "{total} against {}",
            bx.area()
        );
        let moduli = Moduli {
            area: 1.0,
            perimeter: 1.0,
            preferred_area: 1.0,
        };
        let mut t = Tissue::new(bx, x.clone(), y.clone(), vec![3.8; x.len()], moduli).unwrap();
        t.update().unwrap();
        for (i, a) in areas.iter().enumerate() {
            let core = t.cells.area[i];
            assert!(
                ((a - core) / core).abs() < 1e-9,
                "cell {i}: {a} against {core}"
            );
        }
        // Every polygon surrounds its own cell.
        for (i, p) in polygons.iter().enumerate() {
            assert!(p.len() >= 3);
            let n = p.len();
            for k in 0..n {
                let (a, b) = (p[k], p[(k + 1) % n]);
                let cross = (b.0 - a.0) * (y[i] - a.1) - (b.1 - a.1) * (x[i] - a.0);
                assert!(cross > 0.0, "cell {i} is outside its polygon");
            }
        }
    }

    #[test]
    fn bad_positions_are_named() {
        let bx = PeriodicBox::new(16.0, 16.0).unwrap();
        let e = voronoi_polygons(&bx, &[1.0, 2.0], &[1.0]).unwrap_err();
        assert!(e.to_string().contains("2 x positions but 1 y"), "{e}");
        let e = voronoi_polygons(&bx, &[1.0; 40], &[1.0; 40]).unwrap_err();
        assert!(format!("{e:#}").contains("40 cells"), "{e:#}");
    }

    #[test]
    fn tissue_and_field_pictures_are_drawn() {
        let (bx, x, y) = jittered();
        let polygons = voronoi_polygons(&bx, &x, &y).unwrap();
        let p0: Vec<f64> = x.iter().map(|v| 3.6 + 0.5 * v / 16.0).collect();
        let scale = ColorScale::fit("p₀", &p0, false).unwrap();
        let view = TissueView::colored("p₀", &bx, polygons.clone(), &p0, scale);
        check::drawn(&view, "tissue_p0");
        let rigid: Vec<bool> = p0.iter().map(|&p| p < 3.8).collect();
        let view = TissueView::rigidity("rigid by preference", &bx, polygons.clone(), &rigid);
        check::drawn(&view, "tissue_rigid");
        let n = 64;
        let values: Vec<f64> = (0..n * n)
            .map(|k| ((k % n) as f64 * 0.3).sin() + ((k / n) as f64 * 0.2).cos())
            .collect();
        let scale = ColorScale::fit("p₀ of the substrate", &values, false).unwrap();
        let field = FieldView::new("substrate", &bx, n, values, scale).with_outlines(polygons);
        check::drawn(&field, "field");
        let wrong = TissueView::new("short", &bx, vec![], vec![INK]);
        assert!(render_png_err(&wrong).contains("1 fill colours for 0 cells"));
    }

    fn render_png_err(f: &impl Figure) -> String {
        crate::plot::render_png(f).unwrap_err().to_string()
    }

    #[test]
    fn clipping_keeps_the_part_inside_and_images_fill_the_rest() {
        let square = vec![(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let c = clip(&square, 10.0, 10.0);
        assert!((polygon_area(&c) - 1.0).abs() < 1e-12);
        let all: f64 = pieces(&square, 10.0, 10.0)
            .iter()
            .map(|q| polygon_area(q))
            .sum();
        assert!((all - 4.0).abs() < 1e-12, "{all}");
        assert!(clip(&[(20.0, 20.0), (21.0, 20.0), (21.0, 21.0)], 10.0, 10.0).is_empty());
    }
}
