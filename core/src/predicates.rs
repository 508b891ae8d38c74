//! Exact geometric predicates with a fixed symbolic tie rule.
//!
//! Topology decisions (which diagonal a quadrilateral gets, whether a triangle is
//! inverted) go through Shewchuk's adaptive predicates (`robust`): a floating-point
//! evaluation with an error bound, and an exact fallback only when the bound is not
//! met, so the common case costs about as much as the plain determinant.
//!
//! **Frames.** Every predicate is evaluated on coordinates relative to one of its
//! points, the *base*, chosen from the cell indices alone (the lowest index). The
//! relative coordinates are each cell's right periodic copy (the minimum image for a
//! cell sharing an edge with the base, the copy nearest two edges away for a
//! quadrilateral's far apex: see the mesh's `delaunay` module), a function of the two cells
//! only, so any two callers that ask about the same cells get bit-identical inputs and
//! the same answer: the two triangles beside an edge always agree on whether to flip
//! it, and every periodic copy of a configuration in the planar build is decided the
//! same way.
//!
//! **Tie rule.** Four co-circular points (every square of a square lattice) are
//! resolved by Simulation of Simplicity: each point's lifted coordinate `x² + y²` is
//! raised by an infinitesimal `ε_i`, with `ε_i ≫ ε_j` whenever point `i` has the lower
//! key (cell index). The perturbed determinant is never zero for distinct points, so
//! exactly one diagonal of a co-circular quadrilateral is Delaunay, chosen by the
//! cell indices only. The mesh therefore never flips back and forth, and the answer is
//! the same on every machine and every step.

/// A point in a predicate frame: coordinates relative to the frame's base.
///
/// glam's `DVec2` does plain scalar IEEE arithmetic lane by lane (never a fused
/// multiply-add), so frames built from it have the bits that the tuple expressions it
/// replaced had; the exact predicates depend on nothing else.
pub type Point = glam::DVec2;

#[inline]
fn coord(p: Point) -> robust::Coord<f64> {
    robust::Coord { x: p.x, y: p.y }
}

/// Exact orientation of `(a, b, c)`: positive when counter-clockwise, zero when
/// collinear. The sign is exact; the magnitude is an approximation of twice the area.
#[inline]
pub fn orient(a: Point, b: Point, c: Point) -> f64 {
    robust::orient2d(coord(a), coord(b), coord(c))
}

/// Exact in-circle determinant of `p = [a, b, c, d]`: positive when `d` lies strictly
/// inside the circle through the counter-clockwise `(a, b, c)`, zero when the four
/// are co-circular (no tie rule). The sign is exact.
#[inline]
pub fn in_circle_det(p: [Point; 4]) -> f64 {
    robust::incircle(coord(p[0]), coord(p[1]), coord(p[2]), coord(p[3]))
}

/// Whether `d` lies strictly inside the circle through the counter-clockwise triangle
/// `(a, b, c)`, with co-circular ties broken by the perturbation keyed by `key`
/// (lower key: larger perturbation). Keys of the four points must be distinct.
#[inline]
pub fn in_circle(p: [Point; 4], key: [u64; 4]) -> bool {
    let det = in_circle_det(p);
    if det != 0.0 {
        return det > 0.0;
    }
    in_circle_tie(p, key)
}

/// Sign of the perturbed lifted determinant when the plain one is exactly zero.
///
/// `det(x, y, x² + y² + ε, 1)` is linear in each `ε_i`; its coefficient for point `i`
/// is the signed orientation of the other three. The dominant `ε` (lowest key) with a
/// nonzero coefficient decides.
#[cold]
fn in_circle_tie(p: [Point; 4], key: [u64; 4]) -> bool {
    let [a, b, c, d] = p;
    let coeff = [
        orient(b, c, d),
        -orient(a, c, d),
        orient(a, b, d),
        -orient(a, b, c),
    ];
    let mut order = [0usize, 1, 2, 3];
    order.sort_unstable_by_key(|&i| key[i]);
    for i in order {
        if coeff[i] != 0.0 {
            // Raising a point's lifted coordinate moves it outward; the coefficient's
            // sign says whether "d inside" gains or loses from that.
            return coeff[i] > 0.0;
        }
    }
    // Only reachable when three of the points coincide; callers reject duplicates
    // before asking.
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::dvec2;

    #[test]
    fn orientation_signs() {
        assert!(orient(dvec2(0.0, 0.0), dvec2(1.0, 0.0), dvec2(0.0, 1.0)) > 0.0);
        assert!(orient(dvec2(0.0, 0.0), dvec2(0.0, 1.0), dvec2(1.0, 0.0)) < 0.0);
        assert_eq!(
            orient(dvec2(0.0, 0.0), dvec2(1.0, 1.0), dvec2(2.0, 2.0)),
            0.0
        );
    }

    #[test]
    fn strict_in_circle() {
        let t = [dvec2(0.0, 0.0), dvec2(1.0, 0.0), dvec2(0.0, 1.0)];
        assert!(in_circle([t[0], t[1], t[2], dvec2(0.5, 0.5)], [0, 1, 2, 3]));
        assert!(!in_circle(
            [t[0], t[1], t[2], dvec2(2.0, 2.0)],
            [0, 1, 2, 3]
        ));
    }

    /// For a co-circular square exactly one diagonal must win, whichever triangle asks.
    #[test]
    fn square_tie_is_consistent() {
        let sq = [
            dvec2(0.0, 0.0),
            dvec2(1.0, 0.0),
            dvec2(1.0, 1.0),
            dvec2(0.0, 1.0),
        ];
        let keys = [[0u64, 1, 2, 3], [3, 2, 1, 0], [2, 0, 3, 1], [1, 3, 0, 2]];
        for k in keys {
            // Diagonal 0-2: triangles (0,1,2) and (0,2,3); flip iff 3 in circle(0,1,2).
            let flip_02 = in_circle([sq[0], sq[1], sq[2], sq[3]], [k[0], k[1], k[2], k[3]]);
            // Same edge asked from the other side: 1 in circle(2,3,0).
            let flip_02_other = in_circle([sq[2], sq[3], sq[0], sq[1]], [k[2], k[3], k[0], k[1]]);
            assert_eq!(flip_02, flip_02_other);
            // Diagonal 1-3: triangles (1,2,3) and (1,3,0); flip iff 0 in circle(1,2,3).
            let flip_13 = in_circle([sq[1], sq[2], sq[3], sq[0]], [k[1], k[2], k[3], k[0]]);
            assert_ne!(flip_02, flip_13, "exactly one diagonal is Delaunay");
        }
    }
}
