//! Generalized symmetric eigenproblem K φ = λ M φ for banded matrices (the FE beam lines of
//! [`super::fe`]): every eigenpair below a cap, or the lowest few, with a Sturm-sequence guarantee that
//! none is missed.
//!
//! Method (no dense solve of the full matrices):
//! - K and M are symmetric band matrices ([`SymBand`], lower band stored by rows, half-bandwidth `kd`).
//! - [`Ldlt`] is a banded LDLᵀ factorization without pivoting (fill-in stays inside the band; cost
//!   n·kd²). By Sylvester's law of inertia the number of negative pivots of LDLᵀ(K − μM) is the number of
//!   eigenvalues below μ: the Sturm-sequence count [`sturm_count`].
//! - [`solve`] runs shift-invert block Lanczos on Op = (K − σM)⁻¹M, which is self-adjoint in the
//!   M-inner product, with full reorthogonalization (modified Gram–Schmidt, two passes, against the whole
//!   basis and the locked vectors). The projected matrix T = QᵀM·Op·Q (block tridiagonal in exact
//!   arithmetic, symmetrized) is solved densely with nalgebra's `SymmetricEigen`; a Ritz pair (θ, Qs)
//!   has the residual norm ‖Op y − θy‖_M = ‖(coefficients beyond the expanded block)·s‖, so convergence
//!   costs nothing extra. Converged pairs are locked and the iteration restarts from a new random block
//!   M-orthogonal to them until the number of locked eigenvalues below the cap equals the Sturm count:
//!   multiple eigenvalues of any multiplicity are found (each run finds up to `block_size` copies).
//! - A final Rayleigh–Ritz with K and M on the locked vectors (small dense generalized problem through a
//!   Cholesky factor of ΦᵀMΦ) makes the returned vectors M-orthonormal to rounding: ΦᵀMΦ = I.
//!
//! Requirement: K − σM positive definite (σ = the shift, 0 by default, below the whole spectrum), as for
//! a finite-element model whose supports remove every rigid-body motion; otherwise [`solve`] reports an
//! error naming the number of eigenvalues below the shift.

use nalgebra::{DMatrix, SymmetricEigen};

use super::EigenError;

/// A real symmetric band matrix: entries (i, j) with |i − j| ≤ `kd` are stored (lower band, by rows).
#[derive(Debug, Clone, PartialEq)]
pub struct SymBand {
    n: usize,
    kd: usize,
    data: Vec<f64>,
}

impl SymBand {
    /// The n × n zero matrix with half-bandwidth `kd`.
    pub fn zeros(n: usize, kd: usize) -> Self {
        SymBand {
            n,
            kd,
            data: vec![0.0; n * (kd + 1)],
        }
    }

    /// Order of the matrix.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth: entries with |i − j| > kd are zero.
    pub fn kd(&self) -> usize {
        self.kd
    }

    #[inline]
    fn at(&self, i: usize, j: usize) -> usize {
        // j ≤ i ≤ j + kd
        i * (self.kd + 1) + (self.kd + j) - i
    }

    /// Entry (i, j) (zero outside the band).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i - j > self.kd || i >= self.n {
            0.0
        } else {
            self.data[self.at(i, j)]
        }
    }

    /// Adds `v` to entries (i, j) and (j, i). Panics if the entry lies outside the band (a programming
    /// error of the caller, which sized the band).
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        assert!(
            i - j <= self.kd && i < self.n,
            "entry ({i}, {j}) outside the band (n = {}, kd = {})",
            self.n,
            self.kd
        );
        let k = self.at(i, j);
        self.data[k] += v;
    }

    /// Calls `f(i, j, a_ij)` for every stored entry with j ≤ i.
    pub fn for_each_lower(&self, mut f: impl FnMut(usize, usize, f64)) {
        for i in 0..self.n {
            for j in i.saturating_sub(self.kd)..=i {
                f(i, j, self.data[self.at(i, j)]);
            }
        }
    }

    /// y = A x.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        y.fill(0.0);
        let w = self.kd + 1;
        for i in 0..self.n {
            let row = &self.data[i * w..(i + 1) * w];
            let j0 = i.saturating_sub(self.kd);
            let mut acc = 0.0;
            for j in j0..i {
                let a = row[self.kd + j - i];
                acc += a * x[j];
                y[j] += a * x[i];
            }
            y[i] += acc + row[self.kd] * x[i];
        }
    }

    /// a·self + b·other (same order; the band is the wider of the two).
    pub fn combine(&self, a: f64, other: &SymBand, b: f64) -> SymBand {
        assert_eq!(self.n, other.n, "matrices of different order");
        let mut out = SymBand::zeros(self.n, self.kd.max(other.kd));
        self.for_each_lower(|i, j, v| {
            if v != 0.0 {
                out.add(i, j, a * v)
            }
        });
        other.for_each_lower(|i, j, v| {
            if v != 0.0 {
                out.add(i, j, b * v)
            }
        });
        out
    }

    /// The principal submatrix on the rows/columns `idx` (strictly increasing), with the smallest band
    /// that holds its nonzero entries.
    pub fn sub_matrix(&self, idx: &[usize]) -> SymBand {
        let mut kd = 0;
        for r in 0..idx.len() {
            for s in (0..r).rev() {
                if idx[r] - idx[s] > self.kd {
                    break;
                }
                if self.get(idx[r], idx[s]) != 0.0 {
                    kd = kd.max(r - s);
                }
            }
        }
        let mut out = SymBand::zeros(idx.len(), kd);
        for r in 0..idx.len() {
            for s in (0..=r).rev() {
                if r - s > kd || idx[r] - idx[s] > self.kd {
                    break;
                }
                let v = self.get(idx[r], idx[s]);
                if v != 0.0 {
                    out.add(r, s, v);
                }
            }
        }
        out
    }

    /// The full dense matrix (for tests and small checks).
    pub fn to_dense(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.n, self.n, |i, j| self.get(i, j))
    }
}

/// Banded LDLᵀ factorization (no pivoting) of a symmetric band matrix: L unit lower triangular with the
/// same band, D diagonal.
#[derive(Debug, Clone)]
pub struct Ldlt {
    n: usize,
    kd: usize,
    /// L below the diagonal and D on it, in the layout of [`SymBand`].
    f: Vec<f64>,
}

impl Ldlt {
    /// Factors A = L D Lᵀ. Fails on a zero (|d| ≤ 1e-14·|a_ii|, or non-finite) pivot, which means a shift
    /// at an eigenvalue or a singular matrix.
    pub fn factor(a: &SymBand) -> Result<Self, EigenError> {
        let (n, kd) = (a.n, a.kd);
        let w = kd + 1;
        let at = |i: usize, j: usize| i * w + (kd + j) - i;
        let mut f = a.data.clone();
        let mut t = vec![0.0; w];
        for i in 0..n {
            let j0 = i.saturating_sub(kd);
            for j in j0..i {
                // s = a_ij − Σ_k L_ik D_k L_jk, with t[k − j0] = L_ik D_k already computed in this row.
                let mut s = f[at(i, j)];
                for k in j0..j {
                    s -= t[k - j0] * f[at(j, k)];
                }
                t[j - j0] = s;
                f[at(i, j)] = s / f[at(j, j)];
            }
            let aii = f[at(i, i)];
            let mut d = aii;
            for j in j0..i {
                d -= t[j - j0] * f[at(i, j)];
            }
            if !d.is_finite() || d.abs() <= 1e-14 * aii.abs().max(f64::MIN_POSITIVE) {
                return Err(EigenError::ZeroPivot { row: i });
            }
            f[at(i, i)] = d;
        }
        Ok(Ldlt { n, kd, f })
    }

    /// Number of negative pivots (entries of D): the number of eigenvalues below the shift.
    pub fn negative_pivots(&self) -> usize {
        (0..self.n)
            .filter(|&i| self.f[i * (self.kd + 1) + self.kd] < 0.0)
            .count()
    }

    /// Solves A x = b in place.
    pub fn solve(&self, b: &mut [f64]) {
        let (n, kd) = (self.n, self.kd);
        let w = kd + 1;
        for i in 0..n {
            let row = &self.f[i * w..(i + 1) * w];
            let j0 = i.saturating_sub(kd);
            let mut s = b[i];
            for j in j0..i {
                s -= row[kd + j - i] * b[j];
            }
            b[i] = s;
        }
        for (i, bi) in b.iter_mut().enumerate().take(n) {
            *bi /= self.f[i * w + kd];
        }
        for i in (0..n).rev() {
            let hi = n.min(i + kd + 1);
            let mut s = b[i];
            for (r, br) in b.iter().enumerate().take(hi).skip(i + 1) {
                s -= self.f[r * w + (kd + i) - r] * br;
            }
            b[i] = s;
        }
    }
}

/// Sturm-sequence count: the number of eigenvalues of K φ = λ M φ below `lambda` (negative pivots of
/// LDLᵀ(K − λM)). If `lambda` hits an eigenvalue to rounding (zero pivot) it is raised by a relative
/// 1e-11, 1e-10, … so that an eigenvalue equal to `lambda` counts.
pub fn sturm_count(k: &SymBand, m: &SymBand, lambda: f64) -> Result<usize, EigenError> {
    let mut mu = lambda;
    let mut row = 0;
    for attempt in 0..6 {
        match Ldlt::factor(&k.combine(1.0, m, -mu)) {
            Ok(f) => return Ok(f.negative_pivots()),
            Err(e) => {
                if let EigenError::ZeroPivot { row: r } = e {
                    row = r;
                }
                mu = lambda + lambda.abs().max(1e-300) * 10f64.powi(attempt - 11);
            }
        }
    }
    Err(EigenError::Sturm { lambda, row })
}

/// Which eigenpairs [`solve`] looks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Want {
    /// Every eigenvalue ≤ the given λ (all of them, as counted by the Sturm sequence).
    Below(f64),
    /// The given number of lowest eigenvalues.
    Lowest(usize),
}

/// Settings of the Lanczos iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Vectors per Lanczos block (≥ 1); eigenvalues of higher multiplicity are caught by restarts.
    pub block_size: usize,
    /// Convergence: Lanczos residual ‖Op y − θy‖_M ≤ tolerance·θ (default 1e-11; the eigenvalue error
    /// is of the order of its square).
    pub tolerance: f64,
    /// Shift σ; K − σM must be positive definite.
    pub shift: f64,
    /// Most restarts (new random blocks) before giving up.
    pub max_restarts: usize,
    /// Seed of the random start blocks (results do not depend on it beyond rounding).
    pub seed: u64,
    /// Largest Lanczos basis per run (0 = automatic: 4 × the eigenpairs still wanted + 10 blocks + 40,
    /// growing by half at each restart); a run that locks nothing grows it by half in either case.
    pub max_basis: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            block_size: 3,
            tolerance: 1e-11,
            shift: 0.0,
            max_restarts: 40,
            seed: 0x5eed_f00d,
            max_basis: 0,
        }
    }
}

/// Eigenpairs, ascending, with unit modal mass (φᵢᵀMφⱼ = δᵢⱼ).
#[derive(Debug, Clone, PartialEq)]
pub struct EigenPairs {
    pub values: Vec<f64>,
    pub vectors: Vec<Vec<f64>>,
    /// For [`Want::Below`]: the Sturm count at the cap (equal to `values.len()`); for [`Want::Lowest`]:
    /// the Sturm count just above the largest returned eigenvalue.
    pub sturm_count: usize,
    /// Largest relative residual ‖Kφ − λMφ‖ / ‖Kφ‖ of the returned pairs.
    pub max_residual: f64,
    /// Number of applications of (K − σM)⁻¹M.
    pub operator_applications: usize,
    /// Number of Lanczos runs after the first.
    pub restarts: usize,
}

struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[inline]
fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// A vector with its product by M.
struct MVec {
    v: Vec<f64>,
    mv: Vec<f64>,
}

/// M-orthogonalizes `w` against `locked` and `basis` (modified Gram–Schmidt, two passes); returns the
/// coefficients on `basis`.
fn orthogonalize(w: &mut [f64], locked: &[MVec], basis: &[MVec]) -> Vec<f64> {
    let mut coef = vec![0.0; basis.len()];
    for _ in 0..2 {
        for l in locked {
            let a = dot(w, &l.mv);
            axpy(-a, &l.v, w);
        }
        for (c, q) in coef.iter_mut().zip(basis) {
            let a = dot(w, &q.mv);
            *c += a;
            axpy(-a, &q.v, w);
        }
    }
    coef
}

/// A random unit-M-norm vector M-orthogonal to `locked` and `basis`, or `None` if they span the space.
fn random_orthonormal(m: &SymBand, locked: &[MVec], basis: &[MVec], rng: &mut Rng) -> Option<MVec> {
    let n = m.n();
    let mut mv = vec![0.0; n];
    for _ in 0..4 {
        let mut v: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        m.mul_vec(&v, &mut mv);
        let norm0 = dot(&v, &mv).sqrt();
        orthogonalize(&mut v, locked, basis);
        m.mul_vec(&v, &mut mv);
        let norm = dot(&v, &mv).sqrt();
        if norm > 1e-8 * norm0 && norm.is_finite() {
            v.iter_mut().for_each(|x| *x /= norm);
            mv.iter_mut().for_each(|x| *x /= norm);
            return Some(MVec { v, mv });
        }
    }
    None
}

/// One Ritz value of a Lanczos run.
struct Ritz {
    lambda: f64,
    converged: bool,
    index: usize,
}

/// One block-Lanczos run; returns its converged Ritz pairs (λ, φ), M-orthogonal to `locked`.
#[allow(clippy::too_many_arguments)]
fn lanczos_run(
    fact: &Ldlt,
    m: &SymBand,
    sigma: f64,
    locked: &[MVec],
    opts: &Options,
    max_dim: usize,
    rng: &mut Rng,
    ops: &mut usize,
    enough: &dyn Fn(&[Ritz]) -> bool,
) -> Vec<(f64, Vec<f64>)> {
    let n = m.n();
    let remaining = n.saturating_sub(locked.len());
    let p = opts.block_size.clamp(1, remaining.max(1));
    let mut basis: Vec<MVec> = Vec::new();
    for _ in 0..p {
        if let Some(q) = random_orthonormal(m, locked, &basis, rng) {
            basis.push(q);
        }
    }
    if basis.is_empty() {
        return Vec::new();
    }
    // t[c][i]: coefficient of basis vector i in Op q_c.
    let mut t: Vec<Vec<f64>> = Vec::new();
    let mut next_check = p;
    let mut mw = vec![0.0; n];
    loop {
        let c = t.len();
        let mut w = basis[c].mv.clone();
        fact.solve(&mut w);
        *ops += 1;
        m.mul_vec(&w, &mut mw);
        let norm0 = dot(&w, &mw).sqrt();
        let mut col = orthogonalize(&mut w, locked, &basis);
        if basis.len() < remaining {
            m.mul_vec(&w, &mut mw);
            let beta = dot(&w, &mw).sqrt();
            if beta > 1e-9 * norm0 && beta.is_finite() {
                w.iter_mut().for_each(|x| *x /= beta);
                let mv: Vec<f64> = mw.iter().map(|x| x / beta).collect();
                basis.push(MVec { v: w, mv });
                col.push(beta);
            } else if let Some(q) = random_orthonormal(m, locked, &basis, rng) {
                // Invariant subspace found: continue with a fresh direction (no coupling).
                basis.push(q);
                col.push(0.0);
            }
        }
        t.push(col);
        let expanded = t.len();
        let complete = expanded == basis.len();
        // The basis is at its size limit (unless it spans the whole space: then keep expanding until
        // every vector is expanded and the Ritz pairs are exact).
        let full = basis.len() >= max_dim && basis.len() < remaining;
        if !(complete || full || expanded >= next_check) {
            continue;
        }
        let tget = |i: usize, c: usize| t[c].get(i).copied().unwrap_or(0.0);
        let h = DMatrix::from_fn(expanded, expanded, |i, j| 0.5 * (tget(i, j) + tget(j, i)));
        let eig = SymmetricEigen::new(h);
        let mut ritz: Vec<Ritz> = (0..expanded)
            .map(|j| {
                let theta = eig.eigenvalues[j];
                let s = eig.eigenvectors.column(j);
                let mut r2 = 0.0;
                for i in expanded..basis.len() {
                    let mut ri = 0.0;
                    for (cc, tc) in t.iter().enumerate() {
                        ri += tc.get(i).copied().unwrap_or(0.0) * s[cc];
                    }
                    r2 += ri * ri;
                }
                let ok = theta > 0.0 && r2.sqrt() <= opts.tolerance * theta;
                Ritz {
                    lambda: if theta > 0.0 {
                        sigma + 1.0 / theta
                    } else {
                        f64::INFINITY
                    },
                    converged: ok,
                    index: j,
                }
            })
            .collect();
        ritz.sort_by(|a, b| a.lambda.total_cmp(&b.lambda));
        if complete || full || enough(&ritz) {
            return ritz
                .iter()
                .filter(|r| r.converged)
                .map(|r| {
                    let s = eig.eigenvectors.column(r.index);
                    let mut y = vec![0.0; n];
                    for (cc, q) in basis.iter().take(expanded).enumerate() {
                        axpy(s[cc], &q.v, &mut y);
                    }
                    (r.lambda, y)
                })
                .collect();
        }
        next_check = expanded + p.max(expanded / 4);
    }
}

/// Rayleigh–Ritz with K and M on the given vectors: returns ascending (λ, φ) with ΦᵀMΦ = I.
fn rayleigh_ritz(
    k: &SymBand,
    m: &SymBand,
    vecs: &[Vec<f64>],
) -> Result<(Vec<f64>, Vec<Vec<f64>>), EigenError> {
    let n = k.n();
    let nv = vecs.len();
    if nv == 0 {
        return Ok((Vec::new(), Vec::new()));
    }
    let mut kv = vec![vec![0.0; n]; nv];
    let mut mv = vec![vec![0.0; n]; nv];
    for j in 0..nv {
        k.mul_vec(&vecs[j], &mut kv[j]);
        m.mul_vec(&vecs[j], &mut mv[j]);
    }
    let a = DMatrix::from_fn(nv, nv, |i, j| {
        0.5 * (dot(&vecs[i], &kv[j]) + dot(&vecs[j], &kv[i]))
    });
    let b = DMatrix::from_fn(nv, nv, |i, j| {
        0.5 * (dot(&vecs[i], &mv[j]) + dot(&vecs[j], &mv[i]))
    });
    let chol = nalgebra::Cholesky::new(b).ok_or(EigenError::RayleighRitz {
        reason: "the locked vectors are not M-independent",
    })?;
    let l = chol.l();
    let x = l
        .solve_lower_triangular(&a)
        .ok_or(EigenError::RayleighRitz {
            reason: "singular Cholesky factor",
        })?;
    let c = l
        .solve_lower_triangular(&x.transpose())
        .ok_or(EigenError::RayleighRitz {
            reason: "singular Cholesky factor",
        })?;
    let c = (&c + c.transpose()) * 0.5;
    let eig = SymmetricEigen::new(c);
    let z = l
        .transpose()
        .solve_upper_triangular(&eig.eigenvectors)
        .ok_or(EigenError::RayleighRitz {
            reason: "singular Cholesky factor",
        })?;
    let mut order: Vec<usize> = (0..nv).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let values = order.iter().map(|&j| eig.eigenvalues[j]).collect();
    let vectors = order
        .iter()
        .map(|&j| {
            let mut y = vec![0.0; n];
            for (i, v) in vecs.iter().enumerate() {
                axpy(z[(i, j)], v, &mut y);
            }
            y
        })
        .collect();
    Ok((values, vectors))
}

/// Eigenpairs of K φ = λ M φ (K, M symmetric band, K − σM positive definite): see the module docs.
pub fn solve(
    k: &SymBand,
    m: &SymBand,
    want: Want,
    opts: &Options,
) -> Result<EigenPairs, EigenError> {
    let n = k.n();
    if m.n() != n {
        return Err(EigenError::SizeMismatch { k: n, m: m.n() });
    }
    if opts.block_size == 0 || !(opts.tolerance > 0.0 && opts.tolerance < 1e-2) {
        return Err(EigenError::Options {
            block_size: opts.block_size,
            tolerance: opts.tolerance,
        });
    }
    let empty = |sturm_count| EigenPairs {
        values: Vec::new(),
        vectors: Vec::new(),
        sturm_count,
        max_residual: 0.0,
        operator_applications: 0,
        restarts: 0,
    };
    let need = match want {
        Want::Below(cap) => sturm_count(k, m, cap)?,
        Want::Lowest(c) => c.min(n),
    };
    if n == 0 || need == 0 {
        return Ok(empty(0));
    }
    let sigma = opts.shift;
    let fact = Ldlt::factor(&k.combine(1.0, m, -sigma)).map_err(|e| match e {
        EigenError::ZeroPivot { row } => EigenError::ShiftSingular { sigma, row },
        other => other,
    })?;
    let below_shift = fact.negative_pivots();
    if below_shift > 0 {
        return Err(EigenError::NotPositiveDefinite {
            sigma,
            below: below_shift,
        });
    }
    let mut rng = Rng(opts.seed);
    let mut locked: Vec<MVec> = Vec::new();
    let mut locked_values: Vec<f64> = Vec::new();
    let mut ops = 0;
    let mut runs = 0;
    let mut growth = 1.0;
    loop {
        let have = match want {
            Want::Below(cap) => locked_values.iter().filter(|&&l| l <= cap).count(),
            Want::Lowest(_) => locked_values.len(),
        };
        if have >= need {
            let done = match want {
                Want::Below(_) => true,
                Want::Lowest(c) => {
                    // No eigenvalue missed below the c-th lowest found?
                    let mut v = locked_values.clone();
                    v.sort_by(f64::total_cmp);
                    let lc = v[c - 1];
                    sturm_count(k, m, lc - 1e-9 * lc.abs())? < c
                }
            };
            if done {
                break;
            }
        }
        if locked.len() >= n {
            break;
        }
        if runs > opts.max_restarts {
            return Err(EigenError::NotConverged {
                found: have,
                needed: need,
                runs,
            });
        }
        let more = need.saturating_sub(have).max(1);
        let p = opts.block_size;
        let base = if opts.max_basis > 0 {
            opts.max_basis
        } else {
            4 * more + 10 * p + 40
        };
        let max_dim = (n - locked.len())
            .min((base as f64 * growth) as usize)
            .max(p + 1);
        let nlocked = locked.len();
        let enough = |ritz: &[Ritz]| -> bool {
            match want {
                Want::Below(cap) => {
                    ritz.iter()
                        .filter(|r| r.converged && r.lambda <= cap)
                        .count()
                        >= more
                }
                Want::Lowest(c) => {
                    let more = c.saturating_sub(nlocked).max(1);
                    ritz.len() >= more && ritz.iter().take(more).all(|r| r.converged)
                }
            }
        };
        let found = lanczos_run(
            &fact, m, sigma, &locked, opts, max_dim, &mut rng, &mut ops, &enough,
        );
        if found.is_empty() || opts.max_basis == 0 {
            growth *= 1.5;
        }
        let mut mv = vec![0.0; n];
        for (l, v) in found {
            m.mul_vec(&v, &mut mv);
            locked.push(MVec { v, mv: mv.clone() });
            locked_values.push(l);
        }
        runs += 1;
    }
    let vecs: Vec<Vec<f64>> = locked.into_iter().map(|q| q.v).collect();
    let (mut values, mut vectors) = rayleigh_ritz(k, m, &vecs)?;
    let sturm = match want {
        Want::Below(cap) => {
            let keep = values.iter().filter(|&&l| l <= cap).count();
            values.truncate(keep);
            vectors.truncate(keep);
            if keep != need {
                return Err(EigenError::CountMismatch {
                    found: keep,
                    cap,
                    sturm: need,
                });
            }
            need
        }
        Want::Lowest(c) => {
            values.truncate(c);
            vectors.truncate(c);
            let top = values.last().copied().unwrap_or(0.0);
            sturm_count(k, m, top + 1e-9 * top.abs())?
        }
    };
    let mut max_residual: f64 = 0.0;
    let (mut kv, mut mv) = (vec![0.0; n], vec![0.0; n]);
    for (l, v) in values.iter().zip(&vectors) {
        k.mul_vec(v, &mut kv);
        m.mul_vec(v, &mut mv);
        let kn = dot(&kv, &kv).sqrt();
        let r: f64 = kv
            .iter()
            .zip(&mv)
            .map(|(a, b)| (a - l * b).powi(2))
            .sum::<f64>()
            .sqrt();
        if kn > 0.0 {
            max_residual = max_residual.max(r / kn);
        }
    }
    Ok(EigenPairs {
        values,
        vectors,
        sturm_count: sturm,
        max_residual,
        operator_applications: ops,
        restarts: runs.saturating_sub(1),
    })
}
