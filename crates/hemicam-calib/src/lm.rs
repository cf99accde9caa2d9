//! A small dense Levenberg–Marquardt solver with a central-difference Jacobian.
//!
//! The problems here are small (a camera's intrinsics and a dozen board poses, a
//! camera's three rotation angles), so a dense normal-equation solve per iteration is
//! both simple and fast.

use nalgebra::{DMatrix, DVector};

/// The outcome of a solve.
#[derive(Clone, Debug)]
pub struct LmResult {
    /// Final parameters.
    pub params: DVector<f64>,
    /// Final sum of squared residuals.
    pub cost: f64,
    /// Number of residuals.
    pub residuals: usize,
    /// The residuals at `params`.
    pub final_residuals: Vec<f64>,
    /// Iterations taken.
    pub iterations: usize,
    /// JᵀJ at the solution (for covariances and conditioning).
    pub normal_matrix: DMatrix<f64>,
}

impl LmResult {
    /// The residual variance σ̂²: the final cost over the degrees of freedom.
    pub fn residual_variance(&self) -> f64 {
        self.cost / self.residuals.saturating_sub(self.params.len()).max(1) as f64
    }

    /// The parameters' covariance σ̂²·(JᵀJ)⁻¹; `None` where JᵀJ is singular.
    pub fn covariance(&self) -> Option<DMatrix<f64>> {
        Some(self.normal_matrix.clone().try_inverse()? * self.residual_variance())
    }

    /// Standard deviation of each parameter, from [`Self::covariance`]; `None` where
    /// JᵀJ is singular.
    pub fn std_devs(&self) -> Option<DVector<f64>> {
        let cov = self.covariance()?;
        Some(DVector::from_iterator(
            self.params.len(),
            (0..self.params.len()).map(|i| cov[(i, i)].max(0.0).sqrt()),
        ))
    }

    /// Reciprocal condition number of JᵀJ scaled to unit diagonal (1 is perfect, 0
    /// singular).
    pub fn rcond(&self) -> f64 {
        let n = self.normal_matrix.nrows();
        let d: Vec<f64> = (0..n)
            .map(|i| self.normal_matrix[(i, i)].max(1e-300).sqrt())
            .collect();
        let scaled = DMatrix::from_fn(n, n, |i, j| self.normal_matrix[(i, j)] / (d[i] * d[j]));
        let sv = scaled.symmetric_eigenvalues();
        let (lo, hi) = sv.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        if hi <= 0.0 {
            0.0
        } else {
            (lo / hi).max(0.0)
        }
    }
}

/// Minimises Σ r(x)² from `x0`. `residuals(x, out)` fills `out` (same length every
/// call); `steps[i]` is the finite-difference step of parameter i.
pub fn minimize(
    x0: DVector<f64>,
    steps: &[f64],
    max_iterations: usize,
    residuals: impl Fn(&DVector<f64>, &mut Vec<f64>),
) -> LmResult {
    let n = x0.len();
    let mut x = x0;
    let mut r = Vec::new();
    residuals(&x, &mut r);
    let m = r.len();
    let mut cost: f64 = r.iter().map(|v| v * v).sum();
    let mut lambda = 1e-3;
    let mut jtj = DMatrix::zeros(n, n);
    let mut iterations = 0;
    let mut rp = Vec::with_capacity(m);
    let mut rm = Vec::with_capacity(m);
    for it in 0..max_iterations {
        iterations = it + 1;
        // Jacobian, column by column.
        let mut jac = DMatrix::zeros(m, n);
        for j in 0..n {
            let h = steps[j];
            let mut xp = x.clone();
            xp[j] += h;
            let mut xm = x.clone();
            xm[j] -= h;
            residuals(&xp, &mut rp);
            residuals(&xm, &mut rm);
            for i in 0..m {
                jac[(i, j)] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        let rv = DVector::from_vec(r.clone());
        jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * &rv;
        let mut improved = false;
        for _ in 0..12 {
            let mut a = jtj.clone();
            for i in 0..n {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-&jtr));
            let xn = &x + &delta;
            let mut rn = Vec::new();
            residuals(&xn, &mut rn);
            let cn: f64 = rn.iter().map(|v| v * v).sum();
            if cn.is_finite() && cn < cost {
                let rel = (cost - cn) / cost.max(1e-300);
                x = xn;
                r = rn;
                cost = cn;
                lambda = (lambda * 0.3).max(1e-12);
                improved = true;
                if rel < 1e-12 || delta.norm() < 1e-14 {
                    return LmResult {
                        params: x,
                        cost,
                        residuals: m,
                        final_residuals: r,
                        iterations,
                        normal_matrix: jtj,
                    };
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    LmResult {
        params: x,
        cost,
        residuals: m,
        final_residuals: r,
        iterations,
        normal_matrix: jtj,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_an_exponential() {
        // y = a·exp(b·t), a = 2, b = −0.7.
        let ts: Vec<f64> = (0..30).map(|i| i as f64 * 0.1).collect();
        let ys: Vec<f64> = ts.iter().map(|t| 2.0 * (-0.7 * t).exp()).collect();
        let res = minimize(
            DVector::from_vec(vec![1.0, 0.0]),
            &[1e-6, 1e-6],
            100,
            |x, out| {
                out.clear();
                out.extend(ts.iter().zip(&ys).map(|(t, y)| x[0] * (x[1] * t).exp() - y));
            },
        );
        assert!(
            (res.params[0] - 2.0).abs() < 1e-8 && (res.params[1] + 0.7).abs() < 1e-8,
            "{:?}",
            res.params
        );
    }
}
