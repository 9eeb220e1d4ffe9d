// mat3: the 3x3 block algebra of the curve-diffusion solve, port of the helpers of
// `kernels::diffusion` (src/kernels/diffusion.rs: `mul_vec`, `mul`, `mul_tn`,
// `mul_tn_vec`, `adjugate`, `scaled`, `pivot_inverse`, `solve_border`; read it for the
// derivation). A matrix is row-major as the port's `Mat3` (rows r0, r1, r2); every entry
// is formed with the port's operations in the port's order (sums left to right, no dot
// or cross builtins, whose order the platform chooses), so the GPU rounds as the CPU does
// up to the compiler's own rewriting.

struct Mat3 {
    r0: vec3<real>,
    r1: vec3<real>,
    r2: vec3<real>,
}

fn mat3_zero() -> Mat3 {
    let z = vec3<real>(real(0.0));
    return Mat3(z, z, z);
}

// diag(e).
fn mat3_diagonal(e: vec3<real>) -> Mat3 {
    let zero = real(0.0);
    return Mat3(
        vec3<real>(e.x, zero, zero),
        vec3<real>(zero, e.y, zero),
        vec3<real>(zero, zero, e.z),
    );
}

fn mat3_add(a: Mat3, b: Mat3) -> Mat3 {
    return Mat3(a.r0 + b.r0, a.r1 + b.r1, a.r2 + b.r2);
}

fn mat3_sub(a: Mat3, b: Mat3) -> Mat3 {
    return Mat3(a.r0 - b.r0, a.r1 - b.r1, a.r2 - b.r2);
}

// m v (port `mul_vec`).
fn mat3_mul_vec(m: Mat3, v: vec3<real>) -> vec3<real> {
    return vec3<real>(
        m.r0.x * v.x + m.r0.y * v.y + m.r0.z * v.z,
        m.r1.x * v.x + m.r1.y * v.y + m.r1.z * v.z,
        m.r2.x * v.x + m.r2.y * v.y + m.r2.z * v.z,
    );
}

// Row i of a b: (a b)[i][k] = a[i][0] b[0][k] + a[i][1] b[1][k] + a[i][2] b[2][k].
fn mat3_row_mul(ai: vec3<real>, b: Mat3) -> vec3<real> {
    return ai.x * b.r0 + ai.y * b.r1 + ai.z * b.r2;
}

// a b (port `mul`).
fn mat3_mul(a: Mat3, b: Mat3) -> Mat3 {
    return Mat3(mat3_row_mul(a.r0, b), mat3_row_mul(a.r1, b), mat3_row_mul(a.r2, b));
}

// a^T b (port `mul_tn`): (a^T b)[i][k] = a[0][i] b[0][k] + a[1][i] b[1][k] + a[2][i] b[2][k].
fn mat3_mul_tn(a: Mat3, b: Mat3) -> Mat3 {
    return Mat3(
        a.r0.x * b.r0 + a.r1.x * b.r1 + a.r2.x * b.r2,
        a.r0.y * b.r0 + a.r1.y * b.r1 + a.r2.y * b.r2,
        a.r0.z * b.r0 + a.r1.z * b.r1 + a.r2.z * b.r2,
    );
}

// a^T v (port `mul_tn_vec`): (a^T v)[i] = a[0][i] v[0] + a[1][i] v[1] + a[2][i] v[2].
fn mat3_mul_tn_vec(a: Mat3, v: vec3<real>) -> vec3<real> {
    return a.r0 * v.x + a.r1 * v.y + a.r2 * v.z;
}

// m r for a scalar r (port `scaled`).
fn mat3_scaled(m: Mat3, r: real) -> Mat3 {
    return Mat3(m.r0 * r, m.r1 * r, m.r2 * r);
}

// The cofactors of row i of a matrix from its rows p = i+1 and q = i+2 (cyclically):
// component k is p[k+1] q[k+2] - p[k+2] q[k+1] (indices mod 3), the port's `c(i, k)`.
fn cofactor_row(p: vec3<real>, q: vec3<real>) -> vec3<real> {
    return vec3<real>(p.y * q.z - p.z * q.y, p.z * q.x - p.x * q.z, p.x * q.y - p.y * q.x);
}

// The adjugate and determinant of m (port `adjugate`).
struct Adjugate {
    adj: Mat3,
    det: real,
}

fn mat3_adjugate(m: Mat3) -> Adjugate {
    // c_i = the cofactors of row i; adj[k][i] = c_i[k] (the cyclic index order gives the
    // signs).
    let c0 = cofactor_row(m.r1, m.r2);
    let c1 = cofactor_row(m.r2, m.r0);
    let c2 = cofactor_row(m.r0, m.r1);
    let adj = Mat3(
        vec3<real>(c0.x, c1.x, c2.x),
        vec3<real>(c0.y, c1.y, c2.y),
        vec3<real>(c0.z, c1.z, c2.z),
    );
    // det = m[0][0] adj[0][0] + m[0][1] adj[1][0] + m[0][2] adj[2][0].
    let det = m.r0.x * adj.r0.x + m.r0.y * adj.r1.x + m.r0.z * adj.r2.x;
    return Adjugate(adj, det);
}

// The inverse of a pivot of the open system (port `pivot_inverse`); ok is false where it
// does not have the inertia (+, -, -) of a quasi-definite pivot, or is not finite.
struct Inverse3 {
    ok: bool,
    inv: Mat3,
}

fn pivot_inverse3(s: Mat3) -> Inverse3 {
    let zero = real(0.0);
    let alpha = s.r0.x;
    if !(alpha > zero && is_finite(alpha)) {
        return Inverse3(false, mat3_zero());
    }
    // The complement of alpha must be negative definite.
    let g00 = s.r1.y - s.r0.y * s.r1.x / alpha;
    let g01 = s.r1.z - s.r0.y * s.r2.x / alpha;
    let g11 = s.r2.z - s.r0.z * s.r2.x / alpha;
    let det_g = g00 * g11 - g01 * g01;
    if !(g00 < zero && det_g > zero && is_finite(det_g)) {
        return Inverse3(false, mat3_zero());
    }
    let ad = mat3_adjugate(s);
    if !(is_finite(ad.det) && ad.det > zero) {
        return Inverse3(false, mat3_zero());
    }
    return Inverse3(true, mat3_scaled(ad.adj, real(1.0) / ad.det));
}

// m u = r for the Schur complement of node 0 (port `solve_border`); ok is false where it
// is singular: |det| <= SINGULAR_FACTOR eps prod_i |row_i| (Hadamard's bound, invariant
// under scaling a row), or det not finite.
struct Border {
    ok: bool,
    u: vec3<real>,
}

fn mat3_row_norm(r: vec3<real>) -> real {
    return sqrt(r.x * r.x + r.y * r.y + r.z * r.z);
}

fn solve_border(m: Mat3, r: vec3<real>) -> Border {
    let ad = mat3_adjugate(m);
    let bound = singular_factor_eps() * mat3_row_norm(m.r0) * mat3_row_norm(m.r1)
        * mat3_row_norm(m.r2);
    if !(abs(ad.det) > bound && is_finite(ad.det)) {
        return Border(false, vec3<real>(real(0.0)));
    }
    let u = mat3_mul_vec(ad.adj, r);
    return Border(true, vec3<real>(u.x / ad.det, u.y / ad.det, u.z / ad.det));
}
