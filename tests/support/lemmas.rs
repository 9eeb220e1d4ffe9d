//! Numerical checks of the expansion lemmas of the paper's Section 4 (`sec:bea`), one
//! function per lemma, on a single smooth curve ([`SmoothCurve`] of
//! `bgn_ensemble::paper::expansions`).
//!
//! The discrete objects are those of the paper at `J` nodes `rho_j = j/J` (`h = 1/J`,
//! node `j` is grid point `j N/J`). Differences of nodal values (`h_j = Y_j - Y_{j-1}`,
//! `h_{j+1} - h_j`, `u_j - u_{j-1}`) are formed in Fourier space with the exact multipliers
//! `1 - e^{-2 pi i k h}` and `-4 sin^2(pi k h)`: mathematically the same numbers as the
//! nodal differences, without the cancellation of subtracting O(1) samples, so that the
//! `O(h^6)` remainders stay above rounding up to `J = 2^8`.
//!
//! Integrals against the nodal hat functions `psi_j` are exact in Fourier space:
//! `int_I f psi_j drho = h sum_k f^_k sinc^2(pi k h) e^{2 pi i k rho_j}`.
//! A remainder `r(phi_h) = sum_j r_j . phi_j` claimed to be `O(h^p) ||phi_h||_{0,h}` for all
//! `phi_h` is measured by its dual norm `sup |r(phi_h)| / ||phi_h||_{0,h} =
//! (sum_j |r_j|^2 / h)^{1/2}`; a pointwise claim (`L^infty`) by the maximum over the nodes
//! (the piecewise-linear remainder takes its maximum at a node).
//!
//! This module only measures; it never decides whether a rate is good enough.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops follow the formulas"
)]

use std::f64::consts::PI;

use bgn_ensemble::Shape;
use bgn_ensemble::paper::expansions::*;
use bgn_ensemble::paper::spectral::{
    Grid, V2, add, dot, dual_norm, dual_norm_v, norm, rot, scale, sub,
};

/// The nodal quantities of the interpolating polygon `Y_h = I_h Y` at `J` nodes
/// (paper eq. `def of N,T`; SPEC §1).
#[derive(Clone, Debug)]
pub struct Polygon {
    pub nodes: usize,
    /// Edge `j`: `h_j = Y_j - Y_{j-1}`.
    pub edge: Vec<V2>,
    /// `h_{j+1} - h_j` (a second difference, centred at node `j`).
    pub dedge: Vec<V2>,
    /// `|h_j|`.
    pub len: Vec<f64>,
    /// `l_j = (|h_j| + |h_{j+1}|)/2`.
    pub lumped: Vec<f64>,
    /// `N~_j = R(h_j + h_{j+1}) / (|h_j| + |h_{j+1}|)`.
    pub ntilde: Vec<V2>,
    /// Unit nodal tangent `T_j`.
    pub t: Vec<V2>,
    /// Unit edge tangent `tau_j = h_j/|h_j|`.
    pub tau: Vec<V2>,
}

impl Polygon {
    /// The polygon `I_h Y` of a smooth curve at `J` nodes.
    pub fn new(c: &SmoothCurve, nodes: usize) -> Self {
        let edge = c.grid.backward_diff(&c.f.y, nodes);
        let dedge = c.grid.second_diff(&c.f.y, nodes);
        let len: Vec<f64> = edge.iter().map(|&e| norm(e)).collect();
        let mut lumped = vec![0.0; nodes];
        let mut ntilde = vec![[0.0; 2]; nodes];
        let mut t = vec![[0.0; 2]; nodes];
        for j in 0..nodes {
            let jn = (j + 1) % nodes;
            let sum = add(edge[j], edge[jn]);
            lumped[j] = 0.5 * (len[j] + len[jn]);
            ntilde[j] = scale(1.0 / (len[j] + len[jn]), rot(sum));
            t[j] = scale(1.0 / norm(sum), sum);
        }
        let tau = edge
            .iter()
            .zip(&len)
            .map(|(&e, &l)| scale(1.0 / l, e))
            .collect();
        Polygon {
            nodes,
            edge,
            dedge,
            len,
            lumped,
            ntilde,
            t,
            tau,
        }
    }

    /// `h = 1/J`.
    pub fn h(&self) -> f64 {
        1.0 / self.nodes as f64
    }

    /// `|h_j| - |h_{j+1}|` without cancellation: `-(h_{j+1} - h_j).(h_{j+1} + h_j) /
    /// (|h_j| + |h_{j+1}|)`.
    pub fn len_drop(&self, j: usize) -> f64 {
        let jn = (j + 1) % self.nodes;
        -dot(self.dedge[j], add(self.edge[j], self.edge[jn])) / (self.len[j] + self.len[jn])
    }

    /// `tau_{j+1} - tau_j` without cancellation.
    pub fn dtau(&self, j: usize) -> V2 {
        let jn = (j + 1) % self.nodes;
        let (a, b) = (self.len[j], self.len[jn]);
        add(
            scale(1.0 / b, self.dedge[j]),
            scale(self.len_drop(j) / (a * b), self.edge[j]),
        )
    }

    /// The tangential stiffness load `(d_s Y_h, d_s I_h[psi_j T_h])_{Gamma_h}
    /// = (tau_j - tau_{j+1}) . T_j`, in the exact factored form of eq. `equidistribution`:
    /// `(|h_j| - |h_{j+1}|) |tau_{j+1} - tau_j|^2 / (2 |h_j + h_{j+1}|)`.
    pub fn tangential_load(&self, j: usize) -> f64 {
        let jn = (j + 1) % self.nodes;
        let d = self.dtau(j);
        self.len_drop(j) * dot(d, d) / (2.0 * norm(add(self.edge[j], self.edge[jn])))
    }

    /// `[K u]_j = (u_j - u_{j-1})/|h_j| - (u_{j+1} - u_j)/|h_{j+1}|` (the stiffness of this
    /// polygon applied to `I_h u`), from the backward differences `du_j = u_j - u_{j-1}`.
    pub fn stiffness(&self, du: &[V2]) -> Vec<V2> {
        (0..self.nodes)
            .map(|j| {
                let jn = (j + 1) % self.nodes;
                sub(
                    scale(1.0 / self.len[j], du[j]),
                    scale(1.0 / self.len[jn], du[jn]),
                )
            })
            .collect()
    }
}

/// The two remainders of one expansion at one `J`: with every term the lemma claims
/// (`full`, expected `O(h^p)`) and without the highest correction term (`truncated`,
/// expected `O(h^{p-2})`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Remainders {
    pub nodes: usize,
    pub full: f64,
    pub truncated: f64,
}

fn max_abs_v(r: &[V2]) -> f64 {
    r.iter().map(|&x| norm(x)).fold(0.0, f64::max)
}

/// Lemma `lem:weakquadrature`, eq. `interval-mass-expansion`, for a scalar `f` on the grid:
/// `int I_h[f phi_h] - int f phi_h + (h^2/12) int f_rhorho phi_h = O(h^4) ||phi_h||_{0,h}`.
pub fn interval_mass(grid: &Grid, f: &[f64], nodes: usize) -> Remainders {
    let h = 1.0 / nodes as f64;
    let fj = grid.at_nodes(f, nodes);
    let exact = grid.hat(f, nodes);
    let f2 = grid.hat(&grid.d(f, 2), nodes);
    let trunc: Vec<f64> = (0..nodes).map(|j| h * fj[j] - exact[j]).collect();
    let full: Vec<f64> = (0..nodes)
        .map(|j| trunc[j] + h * h / 12.0 * f2[j])
        .collect();
    Remainders {
        nodes,
        full: dual_norm(&full),
        truncated: dual_norm(&trunc),
    }
}

/// Lemma `lem:frameexpansion`: `L^infty` remainders of eq. `nodal-frame-expansion`
/// (`N~_h[Y_h]`, first) and eq. `nodal-tangent-expansion` (`T_h[Y_h]`, second), `O(h^4)`.
pub fn frame(c: &SmoothCurve, nodes: usize) -> (Remainders, Remainders) {
    let p = Polygon::new(c, nodes);
    let h2 = p.h() * p.h();
    let s = c.grid.stride(nodes);
    let f = &c.f;
    let (mut rn, mut rn0, mut rt, mut rt0) = (vec![], vec![], vec![], vec![]);
    for j in 0..nodes {
        let i = j * s;
        let a = frame_coefficient(f, i);
        let l2k2 = f.l[i] * f.l[i] * f.kappa[i] * f.kappa[i];
        let ncorr = add(scale(a, f.tau[i]), scale(-l2k2 / 8.0, f.n[i]));
        rn0.push(sub(p.ntilde[j], f.n[i]));
        rn.push(sub(rn0[j], scale(h2, ncorr)));
        rt0.push(sub(p.t[j], f.tau[i]));
        rt.push(add(rt0[j], scale(h2 * a, f.n[i])));
    }
    (
        Remainders {
            nodes,
            full: max_abs_v(&rn),
            truncated: max_abs_v(&rn0),
        },
        Remainders {
            nodes,
            full: max_abs_v(&rt),
            truncated: max_abs_v(&rt0),
        },
    )
}

/// Lemma `lem:weakquadrature, mass-lumping`, eq. `mass-expansion`, for a smooth vector
/// field `u` on the grid: the mass-lumped normal term `(u_h . N~_h, phi_h . N~_h)^h` against
/// `int L (u.n) n . phi_h + (h^2/12) int [ -(L (u.n) n)_rhorho + 2 (L n (x) n)_rhorho u
/// + (L^3 kappa^2 / 2)(9 (u.n) n - 8 u) ] . phi_h`, remainder `O(h^4) ||phi_h||_{0,h}`.
pub fn mass_lumping(c: &SmoothCurve, u: &[V2], nodes: usize) -> Remainders {
    let (g, f) = (&c.grid, &c.f);
    let p = Polygon::new(c, nodes);
    let h2 = p.h() * p.h();
    let m = f.len();
    let un: Vec<f64> = (0..m).map(|i| dot(u[i], f.n[i])).collect();
    let lead: Vec<V2> = (0..m).map(|i| scale(f.l[i] * un[i], f.n[i])).collect();
    let lead_pp = g.dv(&lead, 2);
    // (L n (x) n)_rhorho as three scalar fields (xx, xy, yy).
    let comp = |a: usize, b: usize| -> Vec<f64> {
        let t: Vec<f64> = (0..m).map(|i| f.l[i] * f.n[i][a] * f.n[i][b]).collect();
        g.d(&t, 2)
    };
    let (mxx, mxy, myy) = (comp(0, 0), comp(0, 1), comp(1, 1));
    let corr: Vec<V2> = (0..m)
        .map(|i| {
            let mu = [
                mxx[i] * u[i][0] + mxy[i] * u[i][1],
                mxy[i] * u[i][0] + myy[i] * u[i][1],
            ];
            let k = f.l[i].powi(3) * f.kappa[i] * f.kappa[i] / 2.0;
            let last = sub(scale(9.0 * un[i], f.n[i]), scale(8.0, u[i]));
            scale(
                1.0 / 12.0,
                add(add(scale(-1.0, lead_pp[i]), scale(2.0, mu)), scale(k, last)),
            )
        })
        .collect();
    let lead_w = g.hat_v(&lead, nodes);
    let corr_w = g.hat_v(&corr, nodes);
    let uj = g.at_nodes(u, nodes);
    let (mut full, mut trunc) = (vec![], vec![]);
    for j in 0..nodes {
        let nt = p.ntilde[j];
        let discrete = scale(p.lumped[j] * dot(uj[j], nt), nt);
        trunc.push(sub(discrete, lead_w[j]));
        full.push(sub(trunc[j], scale(h2, corr_w[j])));
    }
    Remainders {
        nodes,
        full: dual_norm_v(&full),
        truncated: dual_norm_v(&trunc),
    }
}

/// The stiffness flux `u_rho/L + h^2 ( L_rho u_rhorho/(12 L^2) + (|Y_rhorho|^2 - 3 L_rho^2)
/// u_rho/(24 L^3) )` of eq. `stiffness-expansion`: its `h^0` and `h^2` parts.
fn stiffness_flux(c: &SmoothCurve, u: &[V2]) -> (Vec<V2>, Vec<V2>) {
    let (g, f) = (&c.grid, &c.f);
    let u1 = g.dv(u, 1);
    let u2 = g.dv(u, 2);
    let lead = (0..f.len()).map(|i| scale(1.0 / f.l[i], u1[i])).collect();
    let corr = (0..f.len())
        .map(|i| {
            let l = f.l[i];
            let a = f.l1[i] / (12.0 * l * l);
            let b = (dot(f.y2[i], f.y2[i]) - 3.0 * f.l1[i] * f.l1[i]) / (24.0 * l.powi(3));
            add(scale(a, u2[i]), scale(b, u1[i]))
        })
        .collect();
    (lead, corr)
}

/// `int_I g . psi_j' drho = -int_I g_rho psi_j drho`.
fn hat_flux(g: &Grid, flux: &[V2], nodes: usize) -> Vec<V2> {
    let d = g.dv(flux, 1);
    g.hat_v(&d, nodes)
        .into_iter()
        .map(|v| scale(-1.0, v))
        .collect()
}

/// Lemma `lem:weakflux`, eq. `stiffness-expansion`, for a smooth vector field `u`:
/// `(d_s I_h u, d_s phi_h)_{Gamma_h[Y_h]}` against `int flux . phi_{h,rho}`, remainder
/// `O(h^4) ||phi_h||_{0,h}`.
pub fn stiffness(c: &SmoothCurve, u: &[V2], nodes: usize) -> Remainders {
    let p = Polygon::new(c, nodes);
    let h2 = p.h() * p.h();
    let ku = p.stiffness(&c.grid.backward_diff(u, nodes));
    let (lead, corr) = stiffness_flux(c, u);
    let lw = hat_flux(&c.grid, &lead, nodes);
    let cw = hat_flux(&c.grid, &corr, nodes);
    let trunc: Vec<V2> = (0..nodes).map(|j| sub(ku[j], lw[j])).collect();
    let full: Vec<V2> = (0..nodes)
        .map(|j| sub(trunc[j], scale(h2, cw[j])))
        .collect();
    Remainders {
        nodes,
        full: dual_norm_v(&full),
        truncated: dual_norm_v(&trunc),
    }
}

/// `(1/4) L L_rho kappa^2`, the `h^2` coefficient of eq. `tangential-geometric-expansion`.
pub fn tangential_leading(f: &Fields) -> Vec<f64> {
    (0..f.len())
        .map(|i| 0.25 * f.l[i] * f.l1[i] * f.kappa[i] * f.kappa[i])
        .collect()
}

/// Lemma `lem:tangentexpansion`, eq. `tangential-geometric-expansion`:
/// `(d_s Y_h, d_s I_h[beta_h T_h])` against `-h^2 int (1/4) L L_rho kappa^2 beta_h
/// + h^4 int S_4 beta_h`, remainder `O(h^6) ||beta_h||_{0,h}`; `truncated` drops `S_4`.
pub fn tangential_geometric(c: &SmoothCurve, nodes: usize) -> Remainders {
    let p = Polygon::new(c, nodes);
    let h2 = p.h() * p.h();
    let lead = c.grid.hat(&tangential_leading(&c.f), nodes);
    let corr = c.grid.hat(&s4(&c.f), nodes);
    let trunc: Vec<f64> = (0..nodes)
        .map(|j| p.tangential_load(j) + h2 * lead[j])
        .collect();
    let full: Vec<f64> = (0..nodes).map(|j| trunc[j] - h2 * h2 * corr[j]).collect();
    Remainders {
        nodes,
        full: dual_norm(&full),
        truncated: dual_norm(&trunc),
    }
}

/// The intermediate expansions in the proof of `lem:tangentexpansion`, pointwise at the
/// nodes (maximum over `j` of the remainder).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LengthExpansions {
    pub nodes: usize,
    /// `|h_j + h_{j+1}|/(2h) - L - (h^2/6)(L_rhorho - L^3 kappa^2)`: the corrected eq.
    /// `perturbation of length` (`tau . Y_rhorhorho`), expected `O(h^4)`.
    pub length_corrected: f64,
    /// The same with the printed `h^2/6 Y_rho . Y_rhorhorho` (an extra factor `L`).
    pub length_printed: f64,
    /// `|h_j + h_{j+1}|/(2h) - L`, `O(h^2)`.
    pub length_leading: f64,
    /// eq. `perturbation of h`: `(|h_{j+1}| - |h_j|)/h^2 - L_rho - (h^2/24)(2 L_rhorhorho -
    /// (L^3 kappa^2)_rho)`, expected `O(h^4)`.
    pub edge_growth: f64,
    /// eq. `perturbation of tangent`: `|tau_{j+1} - tau_j|^2/h^2 - L^2 kappa^2 - (h^2/12)(4 L
    /// L_rhorho kappa^2 + 6 L L_rho kappa kappa_rho + 2 L^2 kappa kappa_rhorho - L^4
    /// kappa^4)`, expected `O(h^4)`.
    pub tangent_turn: f64,
    /// The factored identity eq. `factored-tangential-load` (exact): the largest
    /// difference between `(tau_j - tau_{j+1}) . T_j` and its factored form, relative to
    /// the largest load.
    pub factored_identity: f64,
}

/// The expansions inside the proof of `lem:tangentexpansion` (eqs. `perturbation of
/// length`, `perturbation of h`, `perturbation of tangent`, `factored-tangential-load`).
pub fn tangential_proof_steps(c: &SmoothCurve, nodes: usize) -> LengthExpansions {
    let (g, f) = (&c.grid, &c.f);
    let p = Polygon::new(c, nodes);
    let h = p.h();
    let s = g.stride(nodes);
    let l3k2: Vec<f64> = (0..f.len())
        .map(|i| f.l[i].powi(3) * f.kappa[i] * f.kappa[i])
        .collect();
    let l3k2_1 = g.d(&l3k2, 1);
    let mut out = LengthExpansions {
        nodes,
        length_corrected: 0.0,
        length_printed: 0.0,
        length_leading: 0.0,
        edge_growth: 0.0,
        tangent_turn: 0.0,
        factored_identity: 0.0,
    };
    let mut load_max = 0.0f64;
    for j in 0..nodes {
        let i = j * s;
        let jn = (j + 1) % nodes;
        let (l, l1, l2, l3) = (f.l[i], f.l1[i], f.l2[i], f.l3[i]);
        let (k, k1, k2) = (f.kappa[i], f.k1[i], f.k2[i]);
        let chord = norm(add(p.edge[j], p.edge[jn])) / (2.0 * h);
        let tyyy = l2 - l3k2[i]; // tau . Y_rhorhorho (eq. Y3)
        let m = |a: &mut f64, v: f64| *a = a.max(v.abs());
        m(&mut out.length_leading, chord - l);
        m(&mut out.length_corrected, chord - l - h * h / 6.0 * tyyy);
        m(&mut out.length_printed, chord - l - h * h / 6.0 * l * tyyy);
        let growth = -p.len_drop(j) / (h * h);
        m(
            &mut out.edge_growth,
            growth - l1 - h * h / 24.0 * (2.0 * l3 - l3k2_1[i]),
        );
        let d = p.dtau(j);
        let turn = dot(d, d) / (h * h);
        let coeff = 4.0 * l * l2 * k * k + 6.0 * l * l1 * k * k1 + 2.0 * l * l * k * k2
            - l.powi(4) * k.powi(4);
        m(
            &mut out.tangent_turn,
            turn - l * l * k * k - h * h / 12.0 * coeff,
        );
        let direct = -dot(d, p.t[j]);
        let factored = p.tangential_load(j);
        m(&mut out.factored_identity, direct - factored);
        load_max = load_max.max(factored.abs());
    }
    out.factored_identity /= load_max;
    out
}

/// `-(u_rho/L)_rho . tau`, minus the `h^0` coefficient of eq. `tangential-stiffness-expansion`.
fn tangential_flux_leading(c: &SmoothCurve, u: &[V2]) -> Vec<f64> {
    let su = c.f.ds_v(&c.grid, u);
    let d = c.grid.dv(&su, 1);
    (0..c.f.len()).map(|i| -dot(d[i], c.f.tau[i])).collect()
}

/// Lemma `lem:tangentflux`, eq. `tangential-stiffness-expansion`, for a smooth `u`:
/// `(d_s I_h u, d_s I_h[beta_h T_h])` against `-int (u_rho/L)_rho . tau beta_h + h^2 int
/// S_2[u, Y] beta_h`, remainder `O(h^4) ||beta_h||_{0,h}`; `truncated` drops `S_2`.
pub fn tangential_stiffness(c: &SmoothCurve, u: &[V2], nodes: usize) -> Remainders {
    let p = Polygon::new(c, nodes);
    let h2 = p.h() * p.h();
    let ku = p.stiffness(&c.grid.backward_diff(u, nodes));
    let lead = c.grid.hat(&tangential_flux_leading(c, u), nodes);
    let corr = c.grid.hat(&s2(c, u), nodes);
    let trunc: Vec<f64> = (0..nodes).map(|j| dot(ku[j], p.t[j]) - lead[j]).collect();
    let full: Vec<f64> = (0..nodes).map(|j| trunc[j] - h2 * corr[j]).collect();
    Remainders {
        nodes,
        full: dual_norm(&full),
        truncated: dual_norm(&trunc),
    }
}

/// An explicit `h`-dependent test flow for `lem:general-defect-expansion`:
/// `Y(t) = Y_0 + t A + (t^2/2) B + h^2 t C`, so that `Y_t = V_0 + h^2 V_2` with
/// `V_0 = A + t B`, `V_2 = C`, `(V_0)_t = B = Y_tt + O(h^2)`, and the difference quotient
/// `v = (Y(t + h^2) - Y(t))/h^2 = A + (t + h^2/2) B + h^2 C` exactly.
#[derive(Clone, Debug)]
pub struct PolynomialFlow {
    pub y0: Vec<V2>,
    pub a: Vec<V2>,
    pub b: Vec<V2>,
    pub c: Vec<V2>,
}

impl PolynomialFlow {
    /// A flow from `shape` with fixed smooth trigonometric velocity fields (normal and
    /// tangential parts of every size, several modes).
    pub fn from_shape(shape: &Shape, n: usize) -> Self {
        let y0 = shape.sample(n);
        let field = |c: [[f64; 4]; 2]| -> Vec<V2> {
            (0..n)
                .map(|i| {
                    let th = 2.0 * PI * i as f64 / n as f64;
                    let comp = |q: [f64; 4]| {
                        q[0] * th.cos()
                            + q[1] * (2.0 * th).sin()
                            + q[2] * (3.0 * th).cos()
                            + q[3] * (5.0 * th).sin()
                    };
                    [comp(c[0]), comp(c[1])]
                })
                .collect()
        };
        PolynomialFlow {
            y0,
            a: field([[-0.8, 0.2, 0.1, -0.05], [0.3, -0.6, 0.15, 0.04]]),
            b: field([[0.5, -0.3, 0.2, 0.1], [-0.2, 0.4, -0.25, 0.06]]),
            c: field([[0.7, 0.1, -0.3, 0.08], [0.2, 0.5, 0.1, -0.07]]),
        }
    }

    fn combine(&self, terms: &[(f64, &Vec<V2>)]) -> Vec<V2> {
        (0..self.y0.len())
            .map(|i| {
                terms
                    .iter()
                    .fold([0.0; 2], |acc, (s, f)| add(acc, scale(*s, f[i])))
            })
            .collect()
    }

    /// `Y(t)` for mesh size `h`.
    pub fn position(&self, t: f64, h: f64) -> Vec<V2> {
        self.combine(&[
            (1.0, &self.y0),
            (t, &self.a),
            (0.5 * t * t, &self.b),
            (h * h * t, &self.c),
        ])
    }
}

/// The remainders of `lem:general-defect-expansion` at one `J`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DefectRemainders {
    /// eq. `defect-expansion`: full `O(h^4)`, truncated (no `h^2` term) `O(h^2)`.
    pub normal: Remainders,
    /// eq. `general-tangential-defect-expansion`: full `O(h^6)`, truncated (no `h^4` term)
    /// `O(h^4)`.
    pub tangential: Remainders,
}

/// `L [(-d_ss + kappa^2) beta - 2 kappa d_s alpha - alpha d_s kappa]`
/// (right side of eq. `general-tangential-leading-identity`).
pub fn tangential_operator(c: &SmoothCurve, alpha: &[f64], beta: &[f64]) -> Vec<f64> {
    let (g, f) = (&c.grid, &c.f);
    let bss = f.dss(g, beta);
    let as_ = f.ds(g, alpha);
    (0..f.len())
        .map(|i| {
            let k = f.kappa[i];
            f.l[i] * (-bss[i] + k * k * beta[i] - 2.0 * k * as_[i] - alpha[i] * f.k1[i] / f.l[i])
        })
        .collect()
}

/// The `h^2` coefficient of eq. `defect-expansion` for velocity `V_0 = alpha_0 n + beta_0
/// tau`, `V_2` with normal part `alpha_2`, and `(V_0)_t` (its normal part only enters).
pub fn defect_h2_coefficient(c: &SmoothCurve, v0: &[V2], alpha2: &[f64], v0t: &[V2]) -> Vec<V2> {
    let (g, f) = (&c.grid, &c.f);
    let m = f.len();
    let a0: Vec<f64> = (0..m).map(|i| dot(v0[i], f.n[i])).collect();
    let la0n: Vec<V2> = (0..m).map(|i| scale(f.l[i] * a0[i], f.n[i])).collect();
    let la0n_pp = g.dv(&la0n, 2);
    let comp = |a: usize, b: usize| -> Vec<f64> {
        let t: Vec<f64> = (0..m).map(|i| f.l[i] * f.n[i][a] * f.n[i][b]).collect();
        g.d(&t, 2)
    };
    let (mxx, mxy, myy) = (comp(0, 0), comp(0, 1), comp(1, 1));
    let sv0 = f.ds_v(g, v0);
    let flux: Vec<V2> = (0..m)
        .map(|i| {
            let l = f.l[i];
            let k = f.kappa[i];
            add(
                sv0[i],
                add(
                    scale(l * l * k * k / 24.0, f.tau[i]),
                    scale(-f.l1[i] * k / 12.0, f.n[i]),
                ),
            )
        })
        .collect();
    let flux1 = g.dv(&flux, 1);
    (0..m)
        .map(|i| {
            let (l, k, n) = (f.l[i], f.kappa[i], f.n[i]);
            let u = v0[i];
            let mu = [mxx[i] * u[0] + mxy[i] * u[1], mxy[i] * u[0] + myy[i] * u[1]];
            let mut e = scale(l * (alpha2[i] + 0.5 * dot(v0t[i], n)), n);
            e = add(e, scale(-1.0 / 12.0, la0n_pp[i]));
            e = add(e, scale(1.0 / 6.0, mu));
            let last = sub(scale(9.0 * a0[i], n), scale(8.0, u));
            e = add(e, scale(l.powi(3) * k * k / 24.0, last));
            sub(e, flux1[i])
        })
        .collect()
}

/// The `h^4` coefficient of eq. `general-tangential-defect-expansion`:
/// `S_4 + S_2[V_0, Y] + L[(-d_ss + kappa^2) beta_2 - 2 kappa d_s alpha_2 - alpha_2 d_s kappa]
/// - (1/2) ((V_0)_{t rho}/L)_rho . tau`.
pub fn tangential_h4_coefficient(c: &SmoothCurve, v0: &[V2], v2: &[V2], v0t: &[V2]) -> Vec<f64> {
    let f = &c.f;
    let m = f.len();
    let a2: Vec<f64> = (0..m).map(|i| dot(v2[i], f.n[i])).collect();
    let b2: Vec<f64> = (0..m).map(|i| dot(v2[i], f.tau[i])).collect();
    let op = tangential_operator(c, &a2, &b2);
    let acc = tangential_flux_leading(c, v0t); // -(V0t_rho/L)_rho . tau
    let (sf, ss) = (s4(f), s2(c, v0));
    (0..m)
        .map(|i| sf[i] + ss[i] + op[i] + 0.5 * acc[i])
        .collect()
}

/// Lemma `lem:general-defect-expansion` on a [`PolynomialFlow`] at time `t`, `J` nodes.
///
/// The defect (eq. `assembled-defect-definition`) has nodal residuals
/// `r_j = l_j (N~_j . v_j) N~_j + [K Y_h]_j + h^2 [K v_h]_j` (SPEC §5); its tangential part
/// is `T_j . r_j`, where the mass part drops out exactly (eq. `general-tangential-mass-zero`).
pub fn general_defect(flow: &PolynomialFlow, n: usize, t: f64, nodes: usize) -> DefectRemainders {
    let h = 1.0 / nodes as f64;
    let h2 = h * h;
    let grid = Grid::new(n);
    let c = SmoothCurve::from_samples(grid, &flow.position(t, h));
    let (g, f) = (&c.grid, &c.f);
    let m = f.len();
    let p = Polygon::new(&c, nodes);
    let v = flow.combine(&[(1.0, &flow.a), (t + 0.5 * h2, &flow.b), (h2, &flow.c)]);
    let v0 = flow.combine(&[(1.0, &flow.a), (t, &flow.b)]);
    let v2 = &flow.c;
    let v0t = &flow.b;
    let vj = g.at_nodes(&v, nodes);
    let ky: Vec<V2> = (0..nodes)
        .map(|j| sub(p.tau[j], p.tau[(j + 1) % nodes]))
        .collect();
    let kv = p.stiffness(&g.backward_diff(&v, nodes));

    // Normal defect, eq. defect-expansion.
    let a0: Vec<f64> = (0..m).map(|i| dot(v0[i], f.n[i])).collect();
    let a2: Vec<f64> = (0..m).map(|i| dot(v2[i], f.n[i])).collect();
    let e0: Vec<V2> = (0..m)
        .map(|i| scale(f.l[i] * (a0[i] + f.kappa[i]), f.n[i]))
        .collect();
    let e2 = defect_h2_coefficient(&c, &v0, &a2, v0t);
    let (e0w, e2w) = (g.hat_v(&e0, nodes), g.hat_v(&e2, nodes));
    let (mut nt, mut nf) = (vec![], vec![]);
    for j in 0..nodes {
        let mass = scale(p.lumped[j] * dot(vj[j], p.ntilde[j]), p.ntilde[j]);
        let r = add(mass, add(ky[j], scale(h2, kv[j])));
        nt.push(sub(r, e0w[j]));
        nf.push(sub(nt[j], scale(h2, e2w[j])));
    }

    // Tangential defect, eq. general-tangential-defect-expansion.
    let b0: Vec<f64> = (0..m).map(|i| dot(v0[i], f.tau[i])).collect();
    let lead0 = tangential_operator(&c, &a0, &b0);
    let tl = tangential_leading(f);
    let f2: Vec<f64> = (0..m).map(|i| lead0[i] - tl[i]).collect();
    let f4 = tangential_h4_coefficient(&c, &v0, v2, v0t);
    let (f2w, f4w) = (g.hat(&f2, nodes), g.hat(&f4, nodes));
    let (mut tt, mut tf) = (vec![], vec![]);
    for j in 0..nodes {
        // (tau_j - tau_{j+1}) . T_j in the factored form, plus h^2 T_j . [K v]_j.
        let r = p.tangential_load(j) + h2 * dot(kv[j], p.t[j]);
        tt.push(r - h2 * f2w[j]);
        tf.push(tt[j] - h2 * h2 * f4w[j]);
    }
    DefectRemainders {
        normal: Remainders {
            nodes,
            full: dual_norm_v(&nf),
            truncated: dual_norm_v(&nt),
        },
        tangential: Remainders {
            nodes,
            full: dual_norm(&tf),
            truncated: dual_norm(&tt),
        },
    }
}

// ---------------------------------------------------------------------------------------
// The coefficients of the approximation flows (`thm:comparison-flow-defects`).
// ---------------------------------------------------------------------------------------

/// `(V_0)_t = DV_0[Y] V_0[Y]`, the time derivative of `V_0` along `Y_t = V_0` (the `h^0`
/// part along `Y^[2]`), by a Richardson-extrapolated centred difference
/// `(4 D(eps/2) - D(eps))/3`, `D(e) = (V_0[Y + e V_0] - V_0[Y - e V_0])/(2e)`: error
/// `O(eps^4)` plus rounding `~1e-12/eps`.
pub fn v0_time_derivative(c: &SmoothCurve, v0: &[V2], eps: f64) -> Result<Vec<V2>, SolveError> {
    let central = |e: f64| -> Result<Vec<V2>, SolveError> {
        let shifted = |s: f64| -> Result<Vec<V2>, SolveError> {
            let y: Vec<V2> = (0..v0.len())
                .map(|i| add(c.f.y[i], scale(s, v0[i])))
                .collect();
            let cs = SmoothCurve::from_samples(c.grid.clone(), &y);
            Ok(velocity0(&cs, 1.0)?.0)
        };
        let (p, m) = (shifted(e)?, shifted(-e)?);
        Ok((0..v0.len())
            .map(|i| scale(0.5 / e, sub(p[i], m[i])))
            .collect())
    };
    let (d1, d2) = (central(eps)?, central(0.5 * eps)?);
    Ok((0..v0.len())
        .map(|i| scale(1.0 / 3.0, sub(scale(4.0, d2[i]), d1[i])))
        .collect())
}

/// The cancellations of `thm:comparison-flow-defects`, pointwise on one curve, each as
/// the largest absolute value on the grid together with the size of the terms that
/// cancel (so `residual / scale` is a relative error).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cancellations {
    /// Tangential part of the `h^2` coefficient of eq. `defect-expansion` with `alpha_0 =
    /// -kappa` and `beta_0` of eq. `comparison-beta0`: vanishes (eq.
    /// `alpha2-tangential-coefficient`).
    pub h2_tangential: (f64, f64),
    /// Its normal part with `alpha_2` of eq. `comparison-alpha2`: vanishes at `h = 0`.
    pub h2_normal: (f64, f64),
    /// The `h^4` coefficient of eq. `general-tangential-defect-expansion` with `beta_2` of
    /// eq. `comparison-beta2`: vanishes at `h = 0` (eq. `beta2-explicit-acceleration-remainder`).
    pub h4_tangential: (f64, f64),
    /// eq. `alpha2-normal-acceleration` (`h^0` part) against the difference quotient.
    pub normal_acceleration: (f64, f64),
}

/// Checks the cancellations of `thm:comparison-flow-defects` on a curve, with `(V_0)_t`
/// from [`v0_time_derivative`] (the only ingredient not in closed form).
pub fn cancellations(c: &SmoothCurve) -> Result<Cancellations, SolveError> {
    let f = &c.f;
    let m = f.len();
    let co = FlowCoefficients::new(c)?;
    let v0t = v0_time_derivative(c, &co.v0, 1e-3)?;
    let e2 = defect_h2_coefficient(c, &co.v0, &co.alpha2, &v0t);
    let maxabs = |x: &mut dyn Iterator<Item = f64>| x.map(f64::abs).fold(0.0, f64::max);
    let la2 = maxabs(&mut (0..m).map(|i| f.l[i] * co.alpha2[i]));
    let lv0t = maxabs(&mut (0..m).map(|i| f.l[i] * dot(v0t[i], f.n[i])));
    let lb0 = maxabs(&mut (0..m).map(|i| f.l[i] * co.beta0[i] * f.kappa[i] * f.kappa[i]));
    let h2_tangential = (
        maxabs(&mut (0..m).map(|i| dot(e2[i], f.tau[i]))),
        lb0.max(maxabs(
            &mut (0..m).map(|i| f.l[i] * f.kappa[i] * f.k1[i] / f.l[i]),
        )),
    );
    let h2_normal = (
        maxabs(&mut (0..m).map(|i| dot(e2[i], f.n[i]))),
        la2.max(lv0t),
    );
    let f4 = tangential_h4_coefficient(c, &co.v0, &co.v2, &v0t);
    let s4v = s4(f);
    let acc = tangential_flux_leading(c, &v0t);
    let h4_tangential = (
        maxabs(&mut f4.iter().copied()),
        maxabs(&mut s4v.iter().copied()).max(maxabs(&mut acc.iter().copied())),
    );
    // eq. alpha2-normal-acceleration at h = 0: (V_0)_t . n = -d_ss kappa - kappa^3
    // - 2 beta_0 d_s kappa - kappa beta_0^2.
    let kss = f.dss(&c.grid, &f.kappa);
    let closed: Vec<f64> = (0..m)
        .map(|i| {
            let (k, b) = (f.kappa[i], co.beta0[i]);
            -kss[i] - k.powi(3) - 2.0 * b * f.k1[i] / f.l[i] - k * b * b
        })
        .collect();
    let normal_acceleration = (
        maxabs(&mut (0..m).map(|i| dot(v0t[i], f.n[i]) - closed[i])),
        maxabs(&mut closed.iter().copied()),
    );
    Ok(Cancellations {
        h2_tangential,
        h2_normal,
        h4_tangential,
        normal_acceleration,
    })
}
