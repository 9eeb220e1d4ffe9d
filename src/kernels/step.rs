//! CPU port of `shaders/step.wgsl`: one whole BGN step of one curve, the fusion of
//! `assemble`, `solve` and `update` that the GPU runs by default
//! ([`Sequence::Fused`](crate::kernels::sequence::Sequence::Fused)).
//!
//! - Pass 1, forward over nodes `1 .. J-1`: assemble node `j` (`assemble::assemble_edges`,
//!   the very formulas of `assemble`) and eliminate it (`solve::Sweep::eliminate`, the
//!   forward sweep of `solve`), keeping only the Schur sums of node 0; the 2x2 Schur
//!   complement gives `d_0` (`solve::Sweep::schur`). Nothing is stored.
//! - Pass 2, forward again with `d_0` known (`solve::Chain`): the same elimination with the
//!   coupling to node 0 on the right-hand side; it stores `sinv = (S_j^{-1}, a_j)` and
//!   `g'_j = g_j + c_j d_0` (in `d`): 6 reals per node, where one pass keeps 10 (`c_j` too).
//! - Backward sweep over nodes `J-1 .. 1`: `d_j = S_j^{-1} (g'_j + a_{j+1} d_{j+1})`
//!   (`solve::chain_back_substitute`); then, as in `update`, the curvature
//!   `kappa_j = -(d_j . w_j) / (tau l_j)` on the old polygon, `X_j += d_j`, and the new
//!   edge `j+1` enters area, length and the extreme edges. Node 0 and edge 1 come last.
//!
//! The second pass trades an assembly and elimination per node for 8 of the 28 storage
//! accesses per node (GPU kernels are limited by memory traffic, lavapipe by accesses).
//! `g'_j` is `g_j + c_j d_0` in exact arithmetic, so the increment equals the unfused
//! `solve`'s to rounding (`tests/reference.rs` and `tests/gpu.rs` check this port against
//! the unfused sequence); the old neighbours and the new `X_{j+1}` are carried from one
//! node to the next, which is why the sums run in a different order than in `update`.

#![allow(clippy::needless_range_loop, reason = "comparable to the WGSL")]

use crate::kernels::assemble::assemble_edges_with;
use crate::kernels::position::Position;
use crate::kernels::solve::{Chain, SolveFailure, Sweep, chain_back_substitute};
use crate::kernels::update::add_curvature_offset;
use crate::model::real::Real;
use crate::model::record::StepDiagnostics;

/// One step of one curve: `x <- x + d`; returns the diagnostics of the new polygon. On
/// failure `x` is unchanged. `sinv` and `d` are scratch of one entry per node;
/// `prev_length` is the polygon's length after the previous step (the diagnostics the
/// curve carries), from which fixed-point positions scale their sums.
///
/// Everything is computed in `T`; positions are kept as `X` stores them
/// (`kernels::position`): with `X = [T; 2]` this is the plain f32 or f64 step; with
/// `T = f32` and `X = [f64; 2]` or [`Fixed`](crate::kernels::position::Fixed) the
/// increment is solved in f32 from edges formed exactly (or in f64) and accumulated into
/// f64 or fixed-point positions, with area and length summed the same way. That removes
/// the rounding of `X + d` to f32 that dominates plain f32's error after thousands of
/// steps.
pub fn step<T: Real, X: Position<T>>(
    x: &mut [X],
    tau: T,
    prev_length: T,
    sinv: &mut [[T; 4]],
    d: &mut [[T; 2]],
) -> Result<StepDiagnostics<T>, SolveFailure> {
    step_forced(x, tau, T::zero(), prev_length, sinv, d)
}

/// [`step`] of the forced flow `V = -kappa + F` (SPEC §7): the right-hand side `b_j + F w_j`
/// and the curvature `F - (d_j . w_j)/(tau l_j)` where `F != 0`
/// (`assemble::assemble_edges_with`, `update::add_curvature_offset`); `F = 0` is [`step`].
pub fn step_forced<T: Real, X: Position<T>>(
    x: &mut [X],
    tau: T,
    forcing: T,
    prev_length: T,
    sinv: &mut [[T; 4]],
    d: &mut [[T; 2]],
) -> Result<StepDiagnostics<T>, SolveFailure> {
    let n = x.len();
    let zero = T::zero();
    let diff = X::diff;
    let edge_length = X::edge_length;
    let f = forcing;
    let (diag0, rhs0) = assemble_edges_with(diff(x[n - 1], x[0]), diff(x[0], x[1 % n]), tau, f);
    let node =
        |j: usize| assemble_edges_with(diff(x[j - 1], x[j]), diff(x[j], x[(j + 1) % n]), tau, f);

    // Pass 1: the Schur sums of node 0 (the sweep of `solve`), nothing stored.
    let mut sweep = Sweep::default();
    for j in 1..n {
        let (dj, bj) = node(j);
        if sweep.eliminate(j, n, dj, bj, diag0[3]).is_none() {
            return Err(SolveFailure::Pivot { node: j });
        }
    }
    let d0 = sweep.schur(diag0, rhs0)?;

    // Pass 2: the elimination again, d_0 on the right-hand side; g' in d.
    let mut chain = Chain::default();
    for j in 1..n {
        let (dj, bj) = node(j);
        let Some((p, g)) = chain.eliminate(j, n, dj, bj, diag0[3], d0) else {
            return Err(SolveFailure::Pivot { node: j });
        };
        sinv[j] = p;
        d[j] = g;
    }

    // Backward sweep. Carried from node j+1: its old position, the old length of edge
    // j+1, its new position, its increment and a_{j+1}.
    let x0_old = x[0];
    let x_last_old = x[n - 1];
    let mut old_next = x0_old;
    let mut len_next: T = edge_length(x[n - 1], x0_old);
    let x0_new = x0_old.moved(d0);
    let mut new_next = x0_new;
    let mut d_next = [zero; 2];
    let mut a_next = zero;
    let mut max_curvature = zero;
    let mut sums = X::sums_start(prev_length);
    let mut min_edge = T::infinity();
    let mut max_edge = zero;
    // kappa of one node and the new edge ending at the next: shared by nodes j and 0.
    let mut record =
        |prev: X, next: X, len_here: T, len_next: T, dj: [T; 2], new_here: X, new_next: X| {
            let wn = diff(prev, next);
            add_curvature_offset(&mut max_curvature, wn, len_here, len_next, dj, tau, f);
            let e: T = edge_length(new_here, new_next);
            X::sums_add_edge(&mut sums, x0_new, new_here, new_next, e);
            if e < min_edge || e.is_nan() {
                min_edge = e;
            }
            if e > max_edge || e.is_nan() {
                max_edge = e;
            }
        };
    for j in (1..n).rev() {
        let p = sinv[j];
        let dj = chain_back_substitute(p, d[j], j < n - 1, a_next, d_next);
        let here = x[j];
        let prev = x[j - 1];
        let len_here: T = edge_length(prev, here);
        let new_here = here.moved(dj);
        record(prev, old_next, len_here, len_next, dj, new_here, new_next);
        x[j] = new_here;
        old_next = here;
        len_next = len_here;
        new_next = new_here;
        d_next = dj;
        a_next = p[3];
    }
    let len0: T = edge_length(x_last_old, x0_old);
    record(x_last_old, old_next, len0, len_next, d0, x0_new, new_next);
    x[0] = x0_new;
    d[0] = d0;
    Ok(StepDiagnostics {
        area: X::sums_area(&sums),
        length: X::sums_length(&sums),
        min_edge,
        max_edge,
        max_curvature,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::scheme;
    use crate::model::shapes::Shape;

    fn norm(v: &[[f64; 2]]) -> f64 {
        v.iter()
            .map(|p| p[0] * p[0] + p[1] * p[1])
            .sum::<f64>()
            .sqrt()
    }

    fn condition(x: &[[f64; 2]], tau: f64) -> f64 {
        let n = x.len();
        let (mut diag, mut rhs) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        crate::kernels::assemble::assemble(x, tau, &mut diag, &mut rhs);
        crate::kernels::solve::condition(&diag).unwrap()
    }

    /// The fused step (two forward passes, `g' = g + c d_0` formed on the way) and the
    /// three kernels (`solve`'s one pass with `c` kept) solve the same system with
    /// different rounding. Both are backward stable, so each increment is within
    /// cond(A) * c J eps of the exact one (c = 4 for the few flops per node and entry)
    /// and they differ by at most twice that, relative; each new position adds one
    /// rounding of x + d (eps |x| per node, on each side). The diagnostics are sums of J
    /// terms on polygons that differ by that much (n eps of the sum of |terms|, twice).
    fn check<T: Real>(n: usize, seed: u64) {
        let shape = Shape::Star {
            seed,
            modes: 4,
            amplitude: 0.3,
        };
        let x0: Vec<[T; 2]> = shape
            .sample(n)
            .iter()
            .map(|p| [T::of(p[0] + 0.3), T::of(p[1] - 0.2)])
            .collect();
        let tau = T::of(1.0 / (n * n) as f64);
        let mut a = x0.clone();
        let da = scheme::step(&mut a, tau).unwrap();
        let mut b = x0.clone();
        let (mut sinv, mut d) = (vec![[T::zero(); 4]; n], vec![[T::zero(); 2]; n]);
        let prev_length = crate::model::record::measure(&x0, T::zero()).length;
        let db = step(&mut b, tau, prev_length, &mut sinv, &mut d).unwrap();
        let eps = T::epsilon().f64();
        let f = |v: &[[T; 2]]| -> Vec<[f64; 2]> {
            v.iter().map(|p| [p[0].f64(), p[1].f64()]).collect()
        };
        let (x0f, af, bf) = (f(&x0), f(&a), f(&b));
        let sub = |p: &[[f64; 2]], q: &[[f64; 2]]| -> Vec<[f64; 2]> {
            p.iter()
                .zip(q)
                .map(|(u, v)| [u[0] - v[0], u[1] - v[1]])
                .collect()
        };
        let inc = norm(&sub(&af, &x0f));
        let e = norm(&sub(&bf, &af));
        let bound =
            2.0 * condition(&x0f, tau.f64()) * 4.0 * n as f64 * eps * inc + 4.0 * eps * norm(&x0f);
        assert!(e <= bound, "J={n}: positions differ by {e:e} > {bound:e}");
        let tol = 2.0 * n as f64 * eps + e / inc;
        let rel = |p: T, q: T, scale: f64| (p.f64() - q.f64()).abs() / scale;
        let area_scale: f64 = b
            .iter()
            .map(|p| p[0].f64().abs() + p[1].f64().abs())
            .map(|s| s * s)
            .sum();
        assert!(rel(da.area, db.area, area_scale) <= tol, "J={n}: area");
        for (what, p, q) in [
            ("length", da.length, db.length),
            ("min_edge", da.min_edge, db.min_edge),
            ("max_edge", da.max_edge, db.max_edge),
        ] {
            assert!(rel(p, q, p.f64()) <= tol, "J={n}: {what} {p} vs {q}");
        }
        // max |kappa| = |d . w| / (tau l): relative to it, the increments' difference.
        let k = da.max_curvature.f64();
        assert!(
            (k - db.max_curvature.f64()).abs() <= (tol + e / inc) * k,
            "J={n}: max_curvature"
        );
    }

    #[test]
    fn fused_step_agrees_with_the_three_kernels() {
        for (k, n) in [3usize, 4, 5, 17, 64, 255, 1000].into_iter().enumerate() {
            check::<f64>(n, k as u64);
            check::<f32>(n, k as u64 + 100);
        }
    }

    #[test]
    fn failed_step_leaves_positions_unchanged() {
        let mut x = vec![[0.0f64, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        let before = x.clone();
        let n = x.len();
        let (mut sinv, mut d) = (vec![[0.0; 4]; n], vec![[0.0; 2]; n]);
        assert!(step(&mut x, 1e-3, 4.0, &mut sinv, &mut d).is_err());
        assert_eq!(x, before);
    }
}
