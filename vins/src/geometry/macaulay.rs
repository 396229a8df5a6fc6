//! All solutions of three cubic equations in three unknowns through a Macaulay (resultant)
//! matrix and a multiplication ("action") matrix (crate-private; used by
//! [`dls_pnp`](super::dls_pnp())).
//!
//! # Method
//!
//! For three generic cubics `f_k(x, y, z)` (Bézout: 27 solutions, none at infinity) the
//! Macaulay matrix of degree `D = Σ(d_k − 1) + 1 = 7` has one row per product `μ f_k`
//! (`deg μ ≤ 4`, 105 rows) and one column per monomial of degree ≤ 7 (120 columns); its rank is
//! 120 − 27 = 93. Gaussian elimination in a degree-descending column order leaves 27 pivot-free
//! columns: the normal set `B` (a monomial basis of the quotient ring, degrees 0…6 with
//! multiplicities 1, 3, 6, 7, 6, 3, 1), containing `1, x, y, z`. Every other monomial reduces to
//! a combination of `B` modulo the equations, in particular the products `x·b ∉ B` (set `R`),
//! which gives the 27×27 multiplication matrix `A_x` with `Σ_c (A_x)_bc c(s) = x b(s)` at every
//! solution `s`: the solutions are its eigenpairs (eigenvalue `x`, eigenvector the normal
//! monomials evaluated at `s`, read off as `s = (v_x, v_y, v_z) / v_1`).
//!
//! The matrix is built **symbolically once** ([`CubicSystemTemplate`], on first use): the
//! monomial products, the normal set and the column partition `[E | R | B]` (E: the other
//! monomials to eliminate) are fixed from a random generic instance, and rows not needed for
//! the reduction are dropped greedily (every removal re-checked on two random instances).
//! Online, the data fill the template linearly, `E` is eliminated, the `R` block gives
//! `R = −U⁻¹ N B` — the Schur complement of the eliminated block onto the 27 basis columns —
//! and the real eigenvalues of `A_x` (real Schur form) with their eigenvectors (inverse
//! iteration) give the real solutions, polished by Newton's method on the equations.
//!
//! The system is solved in rotated unknowns `u = Lᵀ s` (`L` a fixed generic rotation, the
//! cubics substituted once per call by a 20×20 matrix) so that distinct solutions have
//! distinct eigenvalues `u₁` even for structured data (solutions on a grid); a repeated
//! eigenvalue would mix eigenvectors.

use super::error::{GeometryError, Result};
use factorgraph::lie::exp_so3;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;

/// Highest degree of the Macaulay matrix.
const MAX_DEGREE: usize = 7;
/// Number of monomials of degree ≤ 7 in three variables.
const NUM_MONOMIALS: usize = 120;
/// Number of monomials of degree ≤ 3 (coefficients of one cubic).
pub(crate) const NUM_CUBIC: usize = 20;
/// Number of monomials of degree ≤ 4 (coefficients of a quartic).
pub(crate) const NUM_QUARTIC: usize = 35;
/// Dimension of the quotient ring (Bézout number 3·3·3).
const NUM_SOLUTIONS: usize = 27;

/// Exponents `(a, b, c)` of `xᵃ yᵇ zᶜ`, ordered by degree, then lexicographically
/// (`1, x, y, z, x², xy, xz, y², yz, z², x³, …`).
pub(crate) fn monomials() -> &'static [[u8; 3]] {
    static LIST: OnceLock<Vec<[u8; 3]>> = OnceLock::new();
    LIST.get_or_init(|| {
        let mut list = Vec::with_capacity(NUM_MONOMIALS);
        for d in 0..=MAX_DEGREE as u8 {
            for a in (0..=d).rev() {
                for b in (0..=d - a).rev() {
                    list.push([a, b, d - a - b]);
                }
            }
        }
        list
    })
}

/// Index of `xᵃ yᵇ zᶜ` in [`monomials`] (`a + b + c ≤ 7`).
pub(crate) fn monomial_index(e: [u8; 3]) -> usize {
    let (a, b, c) = (e[0] as usize, e[1] as usize, e[2] as usize);
    let d = a + b + c;
    // Monomials of degree < d: C(d + 2, 3); within degree d: by decreasing a, then b.
    let below = d * (d + 1) * (d + 2) / 6;
    let before_a = (d - a) * (d - a + 1) / 2; // number with larger a
    below + before_a + (d - a - b)
}

fn degree(e: [u8; 3]) -> usize {
    (e[0] + e[1] + e[2]) as usize
}

/// Evaluates a polynomial given by its first `coefficients.len()` monomial coefficients.
pub(crate) fn evaluate(coefficients: &[f64], s: &Vector3<f64>) -> f64 {
    monomials()
        .iter()
        .zip(coefficients)
        .map(|(e, c)| c * s.x.powi(e[0] as i32) * s.y.powi(e[1] as i32) * s.z.powi(e[2] as i32))
        .sum()
}

/// Coefficients (degree ≤ 3) of `∂q/∂s_k` for a quartic `q` (35 coefficients).
pub(crate) fn gradient_of_quartic(q: &[f64; NUM_QUARTIC]) -> [[f64; NUM_CUBIC]; 3] {
    let mono = monomials();
    let mut g = [[0.0; NUM_CUBIC]; 3];
    for (i, e) in mono.iter().take(NUM_QUARTIC).enumerate() {
        for k in 0..3 {
            if e[k] > 0 {
                let mut d = *e;
                d[k] -= 1;
                g[k][monomial_index(d)] += f64::from(e[k]) * q[i];
            }
        }
    }
    g
}

/// `∂f/∂s` of a cubic (coefficients), evaluated at `s`.
fn cubic_gradient(f: &[f64; NUM_CUBIC], s: &Vector3<f64>) -> Vector3<f64> {
    let mut g = Vector3::zeros();
    for (e, c) in monomials().iter().zip(f) {
        for k in 0..3 {
            if e[k] > 0 {
                let mut p = f64::from(e[k]) * c;
                for (v, &pw) in e.iter().enumerate() {
                    let pw = if v == k { pw - 1 } else { pw };
                    p *= s[v].powi(pw as i32);
                }
                g[k] += p;
            }
        }
    }
    g
}

/// What `x · b` is for a basis monomial `b`.
#[derive(Debug, Clone, Copy)]
enum Shift {
    /// Another basis monomial (its position in `B`).
    Basis(usize),
    /// A reducible monomial (its position in `R`).
    Reduced(usize),
}

/// The symbolic part of the solver, built once.
#[derive(Debug)]
pub(crate) struct CubicSystemTemplate {
    /// For every template row: the equation `k` and the template column of each of the 20
    /// products `μ · (monomial t of f_k)`.
    rows: Vec<(usize, [u16; NUM_CUBIC])>,
    /// Number of columns to eliminate (`E`), then of reducible columns (`R`); the last 27
    /// columns are `B`.
    num_eliminated: usize,
    num_reduced: usize,
    /// `x · b` for every `b ∈ B`.
    shifts: [Shift; NUM_SOLUTIONS],
    /// Positions of `1, x, y, z` in `B`.
    unit: [usize; 4],
    /// The fixed generic rotation `L` of the unknowns, `s = L u`: the system is solved in `u`,
    /// whose first coordinate (the eigenvalue) is then distinct for distinct solutions even
    /// when the data are structured (e.g. solutions on a grid).
    rotation: Matrix3<f64>,
    /// Coefficients of `f(L u)` from those of `f(s)` (20×20).
    substitution: DMatrix<f64>,
}

/// Product of two polynomials given by coefficient slices (result truncated to degree ≤ 7).
fn multiply(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mono = monomials();
    let mut out = vec![0.0; NUM_MONOMIALS];
    for (i, ca) in a.iter().enumerate() {
        if *ca == 0.0 {
            continue;
        }
        for (j, cb) in b.iter().enumerate() {
            let (ea, eb) = (mono[i], mono[j]);
            let e = [ea[0] + eb[0], ea[1] + eb[1], ea[2] + eb[2]];
            if degree(e) <= MAX_DEGREE {
                out[monomial_index(e)] += ca * cb;
            }
        }
    }
    out
}

/// The matrix `T` with `coeffs(f(L u)) = T coeffs(f)` for cubics.
fn substitution_matrix(l: &Matrix3<f64>) -> DMatrix<f64> {
    let mono = monomials();
    // (L u)_k as a linear polynomial in u.
    let linear: Vec<Vec<f64>> = (0..3)
        .map(|k| vec![0.0, l[(k, 0)], l[(k, 1)], l[(k, 2)]])
        .collect();
    let mut t = DMatrix::zeros(NUM_CUBIC, NUM_CUBIC);
    for (j, e) in mono.iter().take(NUM_CUBIC).enumerate() {
        let mut p = vec![1.0];
        for k in 0..3 {
            for _ in 0..e[k] {
                p = multiply(&p, &linear[k]);
            }
        }
        for (i, c) in p.iter().take(NUM_CUBIC).enumerate() {
            t[(i, j)] = *c;
        }
    }
    t
}

fn random_instance(rng: &mut ChaCha8Rng) -> [[f64; NUM_CUBIC]; 3] {
    // A random quartic's gradient: the structure of the DLS equations.
    let mut q = [0.0; NUM_QUARTIC];
    q.iter_mut().for_each(|c| *c = rng.random_range(-1.0..1.0));
    gradient_of_quartic(&q)
}

/// Partial-pivoting elimination of the columns `0..cols_to_eliminate` of a row-major matrix;
/// returns the pivot row of each column (`None`: the column vanished in the remaining rows).
fn eliminate(
    m: &mut [f64],
    nrows: usize,
    ncols: usize,
    cols_to_eliminate: usize,
    tol: f64,
) -> Vec<Option<usize>> {
    let mut pivots = Vec::with_capacity(cols_to_eliminate);
    let mut next = 0; // rows next.. are not yet pivots
    for col in 0..cols_to_eliminate {
        let mut best = next;
        let mut best_val = 0.0;
        for r in next..nrows {
            let v = m[r * ncols + col].abs();
            if v > best_val {
                best_val = v;
                best = r;
            }
        }
        if best_val <= tol || next >= nrows {
            pivots.push(None);
            continue;
        }
        if best != next {
            for c in col..ncols {
                m.swap(best * ncols + c, next * ncols + c);
            }
        }
        let (head, tail) = m.split_at_mut((next + 1) * ncols);
        let prow = &head[next * ncols..];
        let piv = prow[col];
        for row in tail.chunks_exact_mut(ncols).take(nrows - next - 1) {
            let f = row[col] / piv;
            if f == 0.0 {
                continue;
            }
            row[col] = 0.0;
            for c in col + 1..ncols {
                row[c] -= f * prow[c];
            }
        }
        pivots.push(Some(next));
        next += 1;
    }
    pivots
}

impl CubicSystemTemplate {
    /// The template, built on first use.
    pub(crate) fn get() -> Result<&'static CubicSystemTemplate> {
        static TEMPLATE: OnceLock<std::result::Result<CubicSystemTemplate, GeometryError>> =
            OnceLock::new();
        TEMPLATE
            .get_or_init(Self::build)
            .as_ref()
            .map_err(|e| e.clone())
    }

    fn build() -> Result<Self> {
        let mono = monomials();
        let mut rng = ChaCha8Rng::seed_from_u64(0x05ee_dd15);
        let instances = [random_instance(&mut rng), random_instance(&mut rng)];
        // All products μ f_k, deg μ ≤ 4, in monomial columns.
        let mut products: Vec<(usize, [usize; NUM_CUBIC])> = Vec::new();
        for k in 0..3 {
            for mu in mono.iter().filter(|e| degree(**e) <= MAX_DEGREE - 3) {
                let mut cols = [0usize; NUM_CUBIC];
                for (t, e) in mono.iter().take(NUM_CUBIC).enumerate() {
                    cols[t] = monomial_index([mu[0] + e[0], mu[1] + e[1], mu[2] + e[2]]);
                }
                products.push((k, cols));
            }
        }
        // Normal set: pivot-free columns of the full matrix in degree-descending order.
        let order: Vec<usize> = (0..NUM_MONOMIALS).rev().collect();
        let position: Vec<usize> = {
            let mut p = vec![0; NUM_MONOMIALS];
            for (i, &m) in order.iter().enumerate() {
                p[m] = i;
            }
            p
        };
        let fill = |rows: &[(usize, [usize; NUM_CUBIC])],
                    colmap: &[usize],
                    ncols: usize,
                    f: &[[f64; NUM_CUBIC]; 3]| {
            let mut m = vec![0.0; rows.len() * ncols];
            for (r, (k, cols)) in rows.iter().enumerate() {
                for t in 0..NUM_CUBIC {
                    m[r * ncols + colmap[cols[t]]] = f[*k][t];
                }
            }
            m
        };
        let tol = 1e-9;
        let mut full = fill(&products, &position, NUM_MONOMIALS, &instances[0]);
        let piv = eliminate(&mut full, products.len(), NUM_MONOMIALS, NUM_MONOMIALS, tol);
        let mut basis: Vec<usize> = order
            .iter()
            .zip(&piv)
            .filter(|(_, p)| p.is_none())
            .map(|(m, _)| *m)
            .collect();
        basis.sort_unstable();
        if basis.len() != NUM_SOLUTIONS || basis[..4] != [0, 1, 2, 3] {
            return Err(GeometryError::Numerical(
                "cubic template: unexpected normal set",
            ));
        }
        let in_basis = |m: usize| basis.iter().position(|&b| b == m);
        let mut reduced: Vec<usize> = Vec::new();
        let mut shifts = [Shift::Basis(0); NUM_SOLUTIONS];
        for (i, &b) in basis.iter().enumerate() {
            let e = mono[b];
            let xb = monomial_index([e[0] + 1, e[1], e[2]]);
            shifts[i] = match in_basis(xb) {
                Some(j) => Shift::Basis(j),
                None => {
                    reduced.push(xb);
                    Shift::Reduced(reduced.len() - 1)
                }
            };
        }
        // Column layout [E | R | B] for a row subset; E = monomials of those rows not in R ∪ B,
        // degree-descending.
        let layout = |rows: &[(usize, [usize; NUM_CUBIC])]| {
            let mut used = [false; NUM_MONOMIALS];
            rows.iter()
                .for_each(|(_, c)| c.iter().for_each(|&m| used[m] = true));
            let e: Vec<usize> = order
                .iter()
                .copied()
                .filter(|&m| used[m] && in_basis(m).is_none() && !reduced.contains(&m))
                .collect();
            let mut colmap = vec![usize::MAX; NUM_MONOMIALS];
            for (i, &m) in e.iter().chain(&reduced).chain(&basis).enumerate() {
                colmap[m] = i;
            }
            (e.len(), colmap)
        };
        let works = |rows: &[(usize, [usize; NUM_CUBIC])]| {
            let (ne, colmap) = layout(rows);
            let ncols = ne + reduced.len() + NUM_SOLUTIONS;
            instances.iter().all(|f| {
                let mut m = fill(rows, &colmap, ncols, f);
                let piv = eliminate(&mut m, rows.len(), ncols, ne + reduced.len(), tol);
                piv[ne..].iter().all(Option::is_some)
            })
        };
        if !works(&products) {
            return Err(GeometryError::Numerical(
                "cubic template: reduction impossible",
            ));
        }
        // Drop rows greedily, highest shift degree first.
        let mut rows = products;
        let mut candidate = rows.len();
        while candidate > 0 {
            candidate -= 1;
            let mut trial = rows.clone();
            trial.remove(candidate);
            if works(&trial) {
                rows = trial;
            }
        }
        let (ne, colmap) = layout(&rows);
        let rows = rows
            .into_iter()
            .map(|(k, cols)| {
                let mut c = [0u16; NUM_CUBIC];
                for t in 0..NUM_CUBIC {
                    c[t] = colmap[cols[t]] as u16;
                }
                (k, c)
            })
            .collect();
        let rotation = exp_so3(&Vector3::new(0.4, -0.7, 0.25))
            .to_rotation_matrix()
            .into_inner();
        Ok(Self {
            rows,
            num_eliminated: ne,
            num_reduced: reduced.len(),
            shifts,
            unit: [0, 1, 2, 3],
            substitution: substitution_matrix(&rotation),
            rotation,
        })
    }

    /// Template size `(rows, columns)`.
    pub(crate) fn size(&self) -> (usize, usize) {
        (
            self.rows.len(),
            self.num_eliminated + self.num_reduced + NUM_SOLUTIONS,
        )
    }

    /// The multiplication matrix `A_x` for the cubics `f` (coefficients in [`monomials`]
    /// order). Errors: a singular elimination (non-generic system).
    fn action_matrix(&self, f: &[[f64; NUM_CUBIC]; 3]) -> Result<DMatrix<f64>> {
        let (nrows, ncols) = self.size();
        let mut m = vec![0.0; nrows * ncols];
        for (r, (k, cols)) in self.rows.iter().enumerate() {
            let row = &mut m[r * ncols..(r + 1) * ncols];
            let scale = f[*k].iter().fold(0.0_f64, |a, b| a.max(b.abs()));
            if !(scale > 0.0 && scale.is_finite()) {
                return Err(GeometryError::Numerical("vanishing or non-finite equation"));
            }
            for t in 0..NUM_CUBIC {
                row[cols[t] as usize] = f[*k][t] / scale;
            }
        }
        let (ne, nr) = (self.num_eliminated, self.num_reduced);
        let piv = eliminate(&mut m, nrows, ncols, ne + nr, 1e-13);
        // R rows: U X = N (U: nr × nr upper triangular, N: nr × 27), back substitution.
        let mut x = DMatrix::<f64>::zeros(nr, NUM_SOLUTIONS);
        let mut r_rows = Vec::with_capacity(nr);
        for p in &piv[ne..] {
            r_rows.push(p.ok_or(GeometryError::Numerical("singular resultant matrix"))?);
        }
        for i in (0..nr).rev() {
            let row = &m[r_rows[i] * ncols..(r_rows[i] + 1) * ncols];
            let u_ii = row[ne + i];
            for c in 0..NUM_SOLUTIONS {
                let mut v = row[ne + nr + c];
                for j in i + 1..nr {
                    v -= row[ne + j] * x[(j, c)];
                }
                x[(i, c)] = v / u_ii;
            }
        }
        // R_i + Σ_c X_ic B_c ≡ 0  ⇒  R_i ≡ −X_i · B.
        let mut a = DMatrix::<f64>::zeros(NUM_SOLUTIONS, NUM_SOLUTIONS);
        for (b, shift) in self.shifts.iter().enumerate() {
            match *shift {
                Shift::Basis(j) => a[(b, j)] = 1.0,
                Shift::Reduced(r) => {
                    for c in 0..NUM_SOLUTIONS {
                        a[(b, c)] = -x[(r, c)];
                    }
                }
            }
        }
        Ok(a)
    }

    /// The real solutions of `f_k(s) = 0`, `k = 0, 1, 2` (each polished by Newton's method and
    /// kept when `|f_k(s)| ≤ 1e-8 max|coeff| (1 + |s|)³`).
    pub(crate) fn solve(&self, f_s: &[[f64; NUM_CUBIC]; 3]) -> Result<Vec<Vector3<f64>>> {
        let mut f = [[0.0; NUM_CUBIC]; 3];
        for k in 0..3 {
            for i in 0..NUM_CUBIC {
                f[k][i] = (0..NUM_CUBIC)
                    .map(|j| self.substitution[(i, j)] * f_s[k][j])
                    .sum();
            }
        }
        let f = &f;
        let a = self.action_matrix(f)?;
        if !a.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::Numerical("non-finite action matrix"));
        }
        let mut out: Vec<Vector3<f64>> = Vec::new();
        for v in real_eigenvectors(&a)? {
            let [one, ix, iy, iz] = self.unit;
            if v[one].abs() < 1e-12 * v.amax() {
                continue; // a solution at infinity
            }
            let s = Vector3::new(v[ix], v[iy], v[iz]) / v[one];
            let u = polish(f, s);
            let scale = f.iter().flatten().fold(0.0_f64, |m, c| m.max(c.abs()));
            let tol = 1e-8 * scale * (1.0 + u.norm()).powi(3);
            if !(0..3).all(|k| evaluate(&f[k], &u).abs() <= tol) {
                continue; // the real part of a complex pair that polished to nothing real
            }
            let s = self.rotation * u;
            if s.iter().all(|c| c.is_finite())
                && !out
                    .iter()
                    .any(|o| (o - s).norm() <= 1e-9 * (1.0 + s.norm()))
            {
                out.push(s);
            }
        }
        Ok(out)
    }
}

/// Eigenvalues with `|Im λ| ≤ NEARLY_REAL (1 + |Re λ|)` are treated as real: a real root pair
/// close to merging can show up as a complex pair with a small imaginary part; keeping its
/// real part (then polished) costs a few extra candidates and loses no minimum.
const NEARLY_REAL: f64 = 1e-2;

/// Eigenvectors of the (nearly) real eigenvalues of `a`: eigenvalues from the real Schur form
/// (nalgebra), each eigenvector by two steps of inverse iteration at the real part.
fn real_eigenvectors(a: &DMatrix<f64>) -> Result<Vec<DVector<f64>>> {
    let schur = nalgebra::Schur::try_new(a.clone(), 1e-14, 10_000).ok_or(
        GeometryError::Numerical("Schur decomposition did not converge"),
    )?;
    let eig = schur.complex_eigenvalues();
    Ok(eig
        .iter()
        .filter(|z| z.im.abs() <= NEARLY_REAL * (1.0 + z.re.abs()))
        .filter_map(|z| eigenvector(a, z.re))
        .collect())
}

/// Eigenvector of `a` for the (real) eigenvalue `lambda`, by two steps of inverse iteration.
fn eigenvector(a: &DMatrix<f64>, lambda: f64) -> Option<DVector<f64>> {
    let n = a.nrows();
    let shift = lambda + 1e-10 * (1.0 + lambda.abs());
    let mut m = a.clone();
    for i in 0..n {
        m[(i, i)] -= shift;
    }
    let lu = m.lu();
    let mut v = DVector::from_element(n, 1.0);
    for _ in 0..2 {
        v = lu.solve(&v)?;
        let norm = v.amax();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        v /= norm;
    }
    Some(v)
}

/// Newton's method on the three cubics from `s` (at most 5 steps; stops when a step does not
/// decrease the residual).
fn polish(f: &[[f64; NUM_CUBIC]; 3], mut s: Vector3<f64>) -> Vector3<f64> {
    let residual =
        |s: &Vector3<f64>| Vector3::new(evaluate(&f[0], s), evaluate(&f[1], s), evaluate(&f[2], s));
    let mut r = residual(&s);
    for _ in 0..5 {
        let j = Matrix3::from_rows(&[
            cubic_gradient(&f[0], &s).transpose(),
            cubic_gradient(&f[1], &s).transpose(),
            cubic_gradient(&f[2], &s).transpose(),
        ]);
        let Some(step) = j.lu().solve(&r) else {
            break;
        };
        let next = s - step;
        let rn = residual(&next);
        if !(rn.norm() < r.norm()) {
            break;
        }
        s = next;
        r = rn;
    }
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn monomial_indexing_round_trips() {
        let mono = monomials();
        assert_eq!(mono.len(), NUM_MONOMIALS);
        for (i, e) in mono.iter().enumerate() {
            assert_eq!(monomial_index(*e), i);
        }
        assert_eq!(mono[1], [1, 0, 0]);
        assert_eq!(mono[NUM_CUBIC - 1], [0, 0, 3]);
    }

    #[test]
    fn finds_every_real_solution_of_a_product_system() {
        // f_k = (s_k − a_k)(s_k − b_k)(s_k − c_k) plus a small generic perturbation that keeps
        // the roots real: 27 real solutions on a grid.
        let roots = [[-1.0, 0.5, 2.0], [-2.0, 0.2, 1.0], [-0.5, 1.5, 3.0]];
        let mut f = [[0.0; NUM_CUBIC]; 3];
        for k in 0..3 {
            let [a, b, c] = roots[k];
            // s³ − (a+b+c) s² + (ab+bc+ca) s − abc in variable k.
            let mut e = [0u8; 3];
            f[k][0] = -a * b * c;
            e[k] = 1;
            f[k][monomial_index(e)] = a * b + b * c + c * a;
            e[k] = 2;
            f[k][monomial_index(e)] = -(a + b + c);
            e[k] = 3;
            f[k][monomial_index(e)] = 1.0;
        }
        let template = CubicSystemTemplate::get().unwrap();
        let sols = template.solve(&f).unwrap();
        assert_eq!(sols.len(), 27, "{sols:?}");
        for s in &sols {
            for k in 0..3 {
                assert!(roots[k].iter().any(|r| (r - s[k]).abs() < 1e-9), "{s}");
            }
        }
        let (rows, cols) = template.size();
        println!("template {rows}×{cols}, {} reduced", template.num_reduced);
        assert!(rows <= 105 && cols <= 120);
    }

    #[test]
    fn gradient_system_roots_are_critical_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let template = CubicSystemTemplate::get().unwrap();
        for _ in 0..20 {
            let mut q = [0.0; NUM_QUARTIC];
            q.iter_mut().for_each(|c| *c = rng.random_range(-1.0..1.0));
            let g = gradient_of_quartic(&q);
            let sols = template.solve(&g).unwrap();
            assert!(
                !sols.is_empty() && sols.len() <= 27 && sols.len() % 2 == 1,
                "{}",
                sols.len()
            );
            for s in sols {
                for gk in &g {
                    assert!(
                        evaluate(gk, &s).abs() < 1e-8 * (1.0 + s.norm().powi(3)),
                        "{s}"
                    );
                }
            }
        }
    }
}
