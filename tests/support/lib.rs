//! Shared helpers for the integration tests and benchmarks: seeded point sets,
//! lattices, and an independent Delaunay oracle.

pub mod soak;

use confluent::Tissue;
use confluent::tissue::{hilbert_order, permuted};
use confluent_core::{Moduli, PeriodicBox};
use rand_core::{Rng as _, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// A seeded stream of uniform and normal deviates.
pub struct Rng(Xoshiro256PlusPlus);

impl Rng {
    /// Stream for `seed`.
    pub fn new(seed: u64) -> Self {
        Self(Xoshiro256PlusPlus::seed_from_u64(seed))
    }

    /// Uniform on `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.uniform();
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Uniform integer in `0..n`.
    pub fn below(&mut self, n: usize) -> usize {
        (self.uniform() * n as f64) as usize % n
    }
}

/// Point sets used across the tests.
pub struct Points {
    /// The box.
    pub bx: PeriodicBox,
    /// x coordinates, wrapped.
    pub x: Vec<f64>,
    /// y coordinates, wrapped.
    pub y: Vec<f64>,
}

impl Points {
    /// `n` uniform random points in a square box of area `n`.
    pub fn uniform(n: usize, rng: &mut Rng) -> Self {
        let l = (n as f64).sqrt();
        let bx = PeriodicBox::new(l, l).unwrap();
        let x = (0..n).map(|_| rng.uniform() * l).collect();
        let y = (0..n).map(|_| rng.uniform() * l).collect();
        Self { bx, x, y }
    }

    /// A triangular lattice of `nx` by `ny` (even) cells of area 1, in the rectangle
    /// that fits it exactly.
    pub fn hexagonal(nx: usize, ny: usize) -> Self {
        assert!(ny.is_multiple_of(2), "rows must be even to be periodic");
        let spacing = (2.0 / 3f64.sqrt()).sqrt();
        let row = spacing * 3f64.sqrt() / 2.0;
        let bx = PeriodicBox::new(nx as f64 * spacing, ny as f64 * row).unwrap();
        let mut x = Vec::new();
        let mut y = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                x.push((i as f64 + 0.5 * (j % 2) as f64 + 0.25) * spacing);
                y.push((j as f64 + 0.5) * row);
            }
        }
        Self { bx, x, y }
    }

    /// A square lattice of `k * k` unit cells.
    pub fn square(k: usize) -> Self {
        let bx = PeriodicBox::new(k as f64, k as f64).unwrap();
        let mut x = Vec::new();
        let mut y = Vec::new();
        for j in 0..k {
            for i in 0..k {
                x.push(i as f64 + 0.5);
                y.push(j as f64 + 0.5);
            }
        }
        Self { bx, x, y }
    }

    /// Moves every point by up to `amp` in each direction and wraps it.
    pub fn jitter(mut self, amp: f64, rng: &mut Rng) -> Self {
        for i in 0..self.x.len() {
            let (x, y) = self.bx.wrap(
                self.x[i] + amp * (2.0 * rng.uniform() - 1.0),
                self.y[i] + amp * (2.0 * rng.uniform() - 1.0),
            );
            self.x[i] = x;
            self.y[i] = y;
        }
        self
    }

    /// The same points in a box scaled by `s`, positions rounded and wrapped.
    pub fn scaled(&self, s: f64) -> Self {
        let bx = PeriodicBox::new(s * self.bx.lx(), s * self.bx.ly()).unwrap();
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for (&xi, &yi) in self.x.iter().zip(&self.y) {
            let (a, b) = bx.wrap(s * xi, s * yi);
            x.push(a);
            y.push(b);
        }
        Self { bx, x, y }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// A tissue on these points with preferred perimeter `p0` for every cell.
    pub fn tissue(&self, p0: f64) -> Tissue {
        let n = self.len();
        Tissue::new(
            self.bx,
            self.x.clone(),
            self.y.clone(),
            vec![p0; n],
            Moduli::default(),
        )
        .expect("valid point set")
    }
}

struct Vertex {
    pos: Point2<f64>,
    cell: u32,
    primary: bool,
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.pos
    }
}

/// The periodic Delaunay triangulation computed by `spade` on enough periodic copies
/// of the points, with the span of every edge.
pub struct Oracle {
    /// Cell triples rotated to start at their lowest index, sorted.
    pub triangles: Vec<[u32; 3]>,
    /// Every edge (once per triangle side) as `(a, b, span_x, span_y)`, `a < b`, the
    /// spans as fractions of the box's sides.
    pub edges: Vec<(u32, u32, f64, f64)>,
}

impl Oracle {
    /// The largest span of an edge along x and along y, as fractions of the box.
    pub fn max_span(&self) -> (f64, f64) {
        self.edges
            .iter()
            .fold((0.0, 0.0), |m, e| (e.2.max(m.0), e.3.max(m.1)))
    }

    /// Whether every edge spans less than `limit` of the box along x and along y.
    pub fn all_shorter_than(&self, limit: f64) -> bool {
        let (sx, sy) = self.max_span();
        sx < limit && sy < limit
    }

    /// Whether cells `a` and `b` are joined by an edge spanning `limit` of the box or
    /// more along x or y.
    pub fn has_long_edge(&self, a: u32, b: u32, limit: f64) -> bool {
        let (a, b) = (a.min(b), a.max(b));
        self.edges
            .iter()
            .any(|e| (e.0, e.1) == (a, b) && (e.2 >= limit || e.3 >= limit))
    }
}

/// The periodic Delaunay triangulation of `p` by `spade`, on the points replicated
/// 5 x 5 for fewer than 256 points and 3 x 3 above. An empty circle of a periodic set
/// has a radius below half the box's diagonal, so for boxes of aspect below √3 five
/// copies a side hold every circumcircle through a point of the box, whatever its
/// edges span; random sets of 256 points or more have no empty circle near the box
/// size.
/// The triangles kept are those whose lowest-indexed vertex is an original.
/// Valid only for point sets in general position (spade breaks ties its own way).
pub fn oracle(p: &Points) -> Oracle {
    let (lx, ly) = (p.bx.lx(), p.bx.ly());
    let reps: i32 = if p.len() < 256 { 2 } else { 1 };
    let side = (2 * reps + 1) as usize;
    let mut verts = Vec::with_capacity(side * side * p.len());
    for kx in -reps..=reps {
        for ky in -reps..=reps {
            for i in 0..p.len() {
                verts.push(Vertex {
                    pos: Point2::new(p.x[i] + kx as f64 * lx, p.y[i] + ky as f64 * ly),
                    cell: i as u32,
                    primary: kx == 0 && ky == 0,
                });
            }
        }
    }
    let dt: DelaunayTriangulation<Vertex> = DelaunayTriangulation::bulk_load(verts).unwrap();
    let mut triangles = Vec::new();
    let mut edges = Vec::new();
    for f in dt.inner_faces() {
        let v = f.vertices();
        let d = [v[0].data(), v[1].data(), v[2].data()];
        let lowest = (0..3).min_by_key(|&k| d[k].cell).unwrap();
        if !d[lowest].primary {
            continue;
        }
        triangles.push(canonical([d[0].cell, d[1].cell, d[2].cell]));
        for m in 0..3 {
            let (a, b) = (d[m], d[(m + 1) % 3]);
            edges.push((
                a.cell.min(b.cell),
                a.cell.max(b.cell),
                (b.pos.x - a.pos.x).abs() / lx,
                (b.pos.y - a.pos.y).abs() / ly,
            ));
        }
    }
    triangles.sort_unstable();
    Oracle { triangles, edges }
}

/// The triangles of [`oracle`].
pub fn oracle_triangles(p: &Points) -> Vec<[u32; 3]> {
    oracle(p).triangles
}

/// A triangle rotated to start at its lowest index (orientation kept).
pub fn canonical(t: [u32; 3]) -> [u32; 3] {
    let k = (0..3).min_by_key(|&k| t[k]).unwrap();
    [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
}

/// The mesh's triangles, canonical and sorted.
pub fn mesh_triangles(t: &Tissue) -> Vec<[u32; 3]> {
    let mut v: Vec<_> = t.mesh.triangles().iter().map(|&t| canonical(t)).collect();
    v.sort_unstable();
    v
}

/// A tissue-like configuration: `n` random cells relaxed by `steps` steps of
/// overdamped motion under the SPV forces (dt = 0.05), shape index `p0`.
pub fn relaxed_tissue(n: usize, p0: f64, steps: usize, seed: u64) -> Tissue {
    let mut rng = Rng::new(seed);
    let mut t = loop {
        let p = Points::uniform(n, &mut rng);
        let order = hilbert_order(&p.bx, &p.x, &p.y);
        let (x, y) = (permuted(&p.x, &order), permuted(&p.y, &order));
        if let Ok(t) = Tissue::new(p.bx, x, y, vec![p0; n], Moduli::default()) {
            break t;
        }
    };
    for _ in 0..steps {
        t.evaluate().unwrap();
        for i in 0..n {
            let (x, y) = t.bx.wrap(
                t.cells.x[i] + 0.05 * t.cells.fx[i],
                t.cells.y[i] + 0.05 * t.cells.fy[i],
            );
            t.cells.x[i] = x;
            t.cells.y[i] = y;
        }
        t.repair().unwrap();
    }
    t.evaluate().unwrap();
    t
}

/// A fresh build of the mesh for `t`'s current positions (what a repair must equal).
pub fn rebuilt(t: &Tissue) -> Result<Tissue, confluent_core::MeshError> {
    Tissue::new(
        t.bx,
        t.cells.x.clone(),
        t.cells.y.clone(),
        t.cells.p0.clone(),
        t.moduli,
    )
}

/// A scene from `defaults` overridden by `sets` (`KEY=VALUE`): a key in `sets`
/// replaces the default of that key, since a scene takes each key once.
pub fn scene_with(defaults: &[&str], sets: &[&str]) -> confluent::config::Scene {
    let key = |s: &&str| s.split('=').next().unwrap_or("").to_string();
    let given: Vec<String> = sets.iter().map(key).collect();
    let all: Vec<String> = defaults
        .iter()
        .filter(|d| !given.contains(&key(d)))
        .chain(sets)
        .map(|s| s.to_string())
        .collect();
    confluent::config::Scene::with_overrides("", &all).unwrap_or_else(|e| panic!("{all:?}: {e:#}"))
}

/// Runs jobs in reverse, with `parts` parts: a split kernel's result may not
/// depend on the order its parts run in.
pub struct Reversed(pub usize);

impl confluent_core::parallel::Parallel for Reversed {
    fn parts(&self) -> usize {
        self.0
    }
    fn each<J: Send>(&self, jobs: &mut [J], f: impl Fn(&mut J) + Sync) {
        jobs.iter_mut().rev().for_each(f);
    }
}
