//! `confluent forces` as a library call: Voronoi areas, perimeters and SPV forces
//! of cells given as columns. The command line, the Python binding and the C
//! binding all compute through [`compute`], so their numbers and errors agree.

use crate::tissue::Tissue;
use anyhow::{Result, anyhow, bail};
use confluent_core::{MeshError, Moduli, PeriodicBox};

/// What [`compute`] returns: per-cell columns in input order, and the total energy.
#[derive(Clone, Debug, PartialEq)]
pub struct Forces {
    /// Voronoi area of each cell.
    pub area: Vec<f64>,
    /// Voronoi perimeter of each cell.
    pub perimeter: Vec<f64>,
    /// Force `-dE/dx` on each cell.
    pub fx: Vec<f64>,
    /// Force `-dE/dy` on each cell.
    pub fy: Vec<f64>,
    /// `E = Σ K_A (A_i - A_0)² + K_P (P_i - P0_i)²`.
    pub energy: f64,
}

/// How errors name the cells and the moduli: as the caller's user wrote them.
#[derive(Clone, Copy, Debug)]
pub enum Names<'a> {
    /// A `forces` input file called `name`: cells by their 1-based line (`lines[i]`
    /// for cell `i`), the moduli as command-line options (`--ka`).
    File {
        /// The file as the user named it.
        name: &'a str,
        /// Line of each cell.
        lines: &'a [usize],
    },
    /// A host's arrays (Python, C): cells by 0-based index, the moduli by
    /// argument name (`ka`).
    Arrays,
}

impl Names<'_> {
    fn prefix(&self) -> String {
        match self {
            Names::File { name, .. } => format!("in {name}: "),
            Names::Arrays => String::new(),
        }
    }

    fn cell(&self, i: u32) -> String {
        match self {
            Names::File { lines, .. } => format!(
                "the cell on line {}",
                lines.get(i as usize).copied().unwrap_or(0)
            ),
            Names::Arrays => format!("cell {i}"),
        }
    }

    fn cells(&self, a: u32, b: u32) -> String {
        match self {
            Names::File { lines, .. } => {
                let l = |c: u32| lines.get(c as usize).copied().unwrap_or(0);
                format!("the cells on lines {} and {}", l(a), l(b))
            }
            Names::Arrays => format!("cells {a} and {b}"),
        }
    }

    fn modulus(&self, name: &str) -> String {
        match self {
            Names::File { .. } => format!("--{name}"),
            Names::Arrays => name.to_string(),
        }
    }
}

/// The moduli `K_A`, `K_P`, `A_0` of a `forces` call, each finite and non-negative
/// (an error names the one that is not, as `names` calls it).
pub fn moduli(ka: f64, kp: f64, a0: f64, names: Names<'_>) -> Result<Moduli> {
    let check = |name: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(anyhow!(
                "{} must be finite and non-negative, got {v}",
                names.modulus(name)
            ))
        }
    };
    Ok(Moduli {
        area: check("ka", ka)?,
        perimeter: check("kp", kp)?,
        preferred_area: check("a0", a0)?,
    })
}

/// [`compute`] for a host's arrays (the Python and C bindings): checks that `x`,
/// `y` and `p0` have one length and finite values, that the box sides are finite
/// and positive (`ly` defaults to `lx`) and the moduli as [`moduli`] does, wraps
/// the coordinates into the box as a `forces` file's are ([`crate::io::wrap`]),
/// and names cells by index in every error.
#[allow(clippy::too_many_arguments)]
pub fn compute_arrays(
    x: &[f64],
    y: &[f64],
    p0: &[f64],
    lx: f64,
    ly: Option<f64>,
    ka: f64,
    kp: f64,
    a0: f64,
) -> Result<Forces> {
    let moduli = moduli(ka, kp, a0, Names::Arrays)?;
    let ly = ly.unwrap_or(lx);
    let bx = PeriodicBox::new(lx, ly).map_err(|e| anyhow!("lx, ly: {e}"))?;
    if y.len() != x.len() || p0.len() != x.len() {
        bail!(
            "x, y and p0 must have one length, got {}, {} and {}",
            x.len(),
            y.len(),
            p0.len()
        );
    }
    for (name, col) in [("x", x), ("y", y), ("p0", p0)] {
        if let Some(i) = col.iter().position(|v| !v.is_finite()) {
            bail!("{name}[{i}] = {} is not finite", col[i]);
        }
    }
    let x = x.iter().map(|&v| crate::io::wrap(v, lx)).collect();
    let y = y.iter().map(|&v| crate::io::wrap(v, ly)).collect();
    compute(bx, x, y, p0.to_vec(), moduli, Names::Arrays)
}

/// Areas, perimeters, forces and energy of cells at `(x, y)` (wrapped into `bx`)
/// with shape indices `p0` (preferred perimeters `p0 sqrt(A_0)`). Refuses
/// coincident cells, too few cells, cells leaving a gap of half the box, and
/// results that overflow double precision, naming the cells as `names` says.
pub fn compute(
    bx: PeriodicBox,
    x: Vec<f64>,
    y: Vec<f64>,
    p0: Vec<f64>,
    moduli: Moduli,
    names: Names<'_>,
) -> Result<Forces> {
    let pre = names.prefix();
    let mut tissue = Tissue::new(bx, x, y, p0, moduli).map_err(|e| match e {
        MeshError::Duplicate { a, b } => anyhow!(
            "{pre}{} coincide (possibly through the periodic boundary)",
            names.cells(a, b)
        ),
        MeshError::TooFewCells { cells } => anyhow!(
            "{pre}{cells} cells are too few for a periodic tissue (at least {} needed)",
            confluent_core::mesh::MIN_CELLS
        ),
        MeshError::EdgeTooLong { a, b } => anyhow!(
            "{pre}{} are Delaunay neighbours across half the box or more in x or y, where the periodic images are ambiguous: the cells leave a gap that wide (crowded into part of the box)",
            names.cells(a, b)
        ),
        other => anyhow!("{pre}{other}"),
    })?;
    let energy = tissue.evaluate()?;
    // Finite inputs can still overflow (K_A = 1e308, p0 = 1e300): never return that.
    let c = &tissue.cells;
    let bad = (0..tissue.len()).find(|&i| {
        ![c.area[i], c.perimeter[i], c.fx[i], c.fy[i]]
            .iter()
            .all(|v| v.is_finite())
    });
    if let Some(i) = bad.or((!energy.is_finite()).then_some(0)) {
        let (ka, kp, a0) = (
            names.modulus("ka"),
            names.modulus("kp"),
            names.modulus("a0"),
        );
        let p0 = match names {
            Names::File { .. } => "the p0 column",
            Names::Arrays => "p0",
        };
        bail!(
            "{pre}the energy or the forces overflow double precision (first at {}): the moduli ({ka}, {kp}, {a0}) or {p0} are too large",
            names.cell(i as u32)
        );
    }
    let c = tissue.cells;
    Ok(Forces {
        area: c.area,
        perimeter: c.perimeter,
        fx: c.fx,
        fy: c.fy,
        energy,
    })
}
