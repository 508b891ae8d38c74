//! Topology-only edits of triangle and adjacency arrays, shared by the planar build
//! and the torus: no coordinates, no predicates.

use super::NONE;

/// Half-edge `m` of triangle `t`, as stored in the adjacency.
#[inline]
pub(super) fn he(t: u32, m: usize) -> u32 {
    3 * t + m as u32
}

/// Points half-edge `h` at its new twin `target`; a missing neighbour (the planar
/// build's outer boundary) has nothing to update.
#[inline]
pub(super) fn link(adj: &mut [[u32; 3]], h: u32, target: u32) {
    if h != NONE {
        adj[(h / 3) as usize][(h % 3) as usize] = target;
    }
}

/// Flips edge `m` of triangle `t`.
///
/// Reading `t` from edge `m` as `(a, b, c)` (edge `a -> b`, apex `c`) and its neighbour
/// as `u = (b, a, d)`, the result is `t = (a, d, c)` and `u = (d, b, c)`: the apex `c`
/// stays last in both, which the insertion loop of the build relies on. Returns `u`.
pub(super) fn flip(tri: &mut [[u32; 3]], adj: &mut [[u32; 3]], t: u32, m: usize) -> u32 {
    let ti = t as usize;
    let (a, b, c) = (tri[ti][m], tri[ti][(m + 1) % 3], tri[ti][(m + 2) % 3]);
    let h = adj[ti][m];
    let (u, j) = (h / 3, (h % 3) as usize);
    let ui = u as usize;
    let d = tri[ui][(j + 2) % 3];
    let x1 = adj[ti][(m + 1) % 3]; // b -> c
    let x2 = adj[ti][(m + 2) % 3]; // c -> a
    let y1 = adj[ui][(j + 1) % 3]; // a -> d
    let y2 = adj[ui][(j + 2) % 3]; // d -> b
    tri[ti] = [a, d, c];
    tri[ui] = [d, b, c];
    adj[ti] = [y1, he(u, 2), x2];
    adj[ui] = [y2, x1, he(t, 1)];
    link(adj, y1, he(t, 0));
    link(adj, x2, he(t, 2));
    link(adj, y2, he(u, 0));
    link(adj, x1, he(u, 1));
    u
}
