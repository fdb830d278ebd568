//! The box-constrained QP of control-limited DDP (Tassa, Mansard & Todorov, ICRA 2014):
//!
//! ```text
//! minimise  1/2 d^T H d + g^T d   subject to   lo <= d <= hi
//! ```
//!
//! solved by projected Newton: at each iterate the variables pinned at a bound with the gradient
//! pushing outward are *clamped*, a Newton step is taken in the *free* ones and projected back
//! onto the box with an Armijo backtracking search. The solution comes with the Cholesky factor
//! of `H` restricted to the free set (clamped rows and columns replaced by the identity), which
//! the backward pass uses for the feedback gains: clamped controls get no feedback.

use nalgebra::{Cholesky, Const, SMatrix, SVector};

/// Why the QP has no solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BoxQpError {
    /// `H` restricted to the free variables is not positive definite (raise the regularisation).
    NotPositiveDefinite,
}

impl core::fmt::Display for BoxQpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("box QP: Hessian on the free set is not positive definite")
    }
}

impl std::error::Error for BoxQpError {}

/// The minimiser with its active set.
#[derive(Clone, Debug)]
pub struct BoxQpSolution<const N: usize> {
    /// The minimiser `d`.
    pub x: SVector<f64, N>,
    /// Which variables are free (not clamped at a bound).
    pub free: [bool; N],
    /// Cholesky factor of `H` on the free set, identity on the clamped set.
    pub factor: Cholesky<f64, Const<N>>,
}

impl<const N: usize> BoxQpSolution<N> {
    /// Solves `H_ff y = rhs_f` on the free set, with `y = 0` on the clamped set.
    pub fn solve_free<const C: usize>(&self, rhs: &SMatrix<f64, N, C>) -> SMatrix<f64, N, C> {
        let mut masked = *rhs;
        for (i, &f) in self.free.iter().enumerate() {
            if !f {
                masked.row_mut(i).fill(0.0);
            }
        }
        self.factor.solve(&masked)
    }
}

fn objective<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    x: &SVector<f64, N>,
) -> f64 {
    0.5 * x.dot(&(h * x)) + g.dot(x)
}

fn masked_factor<const N: usize>(
    h: &SMatrix<f64, N, N>,
    free: &[bool; N],
) -> Result<Cholesky<f64, Const<N>>, BoxQpError> {
    let mut m = *h;
    for (i, &fi) in free.iter().enumerate() {
        if !fi {
            m.row_mut(i).fill(0.0);
            m.column_mut(i).fill(0.0);
            m[(i, i)] = 1.0;
        }
    }
    Cholesky::new(m).ok_or(BoxQpError::NotPositiveDefinite)
}

/// Minimises `1/2 x^T H x + g^T x` over `lo <= x <= hi`, starting from `x0` (projected onto the
/// box). `lo <= hi` is assumed (entries with `lo > hi` are pinned at `hi`).
pub fn solve<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
    x0: &SVector<f64, N>,
) -> Result<BoxQpSolution<N>, BoxQpError> {
    const MAX_ITER: usize = 100;
    const GRAD_TOL: f64 = 1e-10;
    const ARMIJO: f64 = 0.1;
    let project = |x: &SVector<f64, N>| x.zip_zip_map(lo, hi, |v, l, u| v.max(l).min(u));
    let mut x = project(x0);
    let mut value = objective(h, g, &x);
    for _ in 0..MAX_ITER {
        let grad = g + h * x;
        let mut free = [true; N];
        for (i, f) in free.iter_mut().enumerate() {
            let at_lo = x[i] <= lo[i] && grad[i] > 0.0;
            let at_hi = x[i] >= hi[i] && grad[i] < 0.0;
            *f = !(at_lo || at_hi);
        }
        let factor = masked_factor(h, &free)?;
        let mut grad_free = grad;
        for (i, &f) in free.iter().enumerate() {
            if !f {
                grad_free[i] = 0.0;
            }
        }
        if grad_free.amax() < GRAD_TOL {
            return Ok(BoxQpSolution { x, free, factor });
        }
        let dir = -factor.solve(&grad_free);
        let mut step = 1.0;
        let mut accepted = false;
        while step > 1e-12 {
            let cand = project(&(x + dir * step));
            let v = objective(h, g, &cand);
            if v - value <= ARMIJO * grad.dot(&(cand - x)) {
                accepted = v < value;
                x = cand;
                value = v;
                break;
            }
            step *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    // Out of iterations or no further decrease: report the active set at the final iterate.
    let grad = g + h * x;
    let mut free = [true; N];
    for (i, f) in free.iter_mut().enumerate() {
        *f = !((x[i] <= lo[i] && grad[i] > 0.0) || (x[i] >= hi[i] && grad[i] < 0.0));
    }
    let factor = masked_factor(h, &free)?;
    Ok(BoxQpSolution { x, free, factor })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kkt_holds(
        h: &SMatrix<f64, 3, 3>,
        g: &SVector<f64, 3>,
        lo: &SVector<f64, 3>,
        hi: &SVector<f64, 3>,
        x: &SVector<f64, 3>,
    ) -> bool {
        let grad = g + h * x;
        (0..3).all(|i| {
            let inside = x[i] > lo[i] + 1e-9 && x[i] < hi[i] - 1e-9;
            (inside && grad[i].abs() < 1e-8)
                || (x[i] <= lo[i] + 1e-9 && grad[i] >= -1e-8)
                || (x[i] >= hi[i] - 1e-9 && grad[i] <= 1e-8)
        })
    }

    #[test]
    fn unconstrained_minimum_inside_the_box_is_the_newton_step() {
        let h = SMatrix::<f64, 3, 3>::new(4.0, 1.0, 0.0, 1.0, 3.0, 0.5, 0.0, 0.5, 2.0);
        let g = SVector::<f64, 3>::new(0.3, -0.2, 0.1);
        let big = SVector::<f64, 3>::repeat(10.0);
        let s = solve(&h, &g, &-big, &big, &SVector::zeros()).unwrap();
        let exact = -h.cholesky().unwrap().solve(&g);
        assert!((s.x - exact).amax() < 1e-12);
        assert_eq!(s.free, [true; 3]);
    }

    #[test]
    fn constrained_minimum_satisfies_kkt_and_beats_a_grid() {
        let h = SMatrix::<f64, 3, 3>::new(2.0, 0.9, 0.3, 0.9, 1.5, -0.4, 0.3, -0.4, 1.0);
        let g = SVector::<f64, 3>::new(-3.0, 2.0, -0.5);
        let lo = SVector::<f64, 3>::new(-0.5, -0.5, -0.2);
        let hi = SVector::<f64, 3>::new(0.5, 0.5, 0.2);
        let s = solve(&h, &g, &lo, &hi, &SVector::zeros()).unwrap();
        assert!(kkt_holds(&h, &g, &lo, &hi, &s.x), "{:?}", s.x);
        assert!(s.free.iter().any(|f| !f), "some bound must be active");
        let best = objective(&h, &g, &s.x);
        for a in 0..=20 {
            for b in 0..=20 {
                for c in 0..=20 {
                    let p = SVector::<f64, 3>::new(
                        -0.5 + a as f64 * 0.05,
                        -0.5 + b as f64 * 0.05,
                        -0.2 + c as f64 * 0.02,
                    );
                    assert!(objective(&h, &g, &p) >= best - 1e-12);
                }
            }
        }
        // Feedback through the free set only: clamped rows of the solve are zero.
        let rhs = SMatrix::<f64, 3, 2>::repeat(1.0);
        let y = s.solve_free(&rhs);
        for (i, &f) in s.free.iter().enumerate() {
            if !f {
                assert_eq!(y.row(i).amax(), 0.0);
            }
        }
    }

    #[test]
    fn indefinite_hessian_is_reported() {
        let h = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::<f64, 3>::new(1.0, -1.0, 1.0));
        let g = SVector::<f64, 3>::new(0.1, 0.1, 0.1);
        let b = SVector::<f64, 3>::repeat(1.0);
        assert_eq!(
            solve(&h, &g, &-b, &b, &SVector::zeros()).unwrap_err(),
            BoxQpError::NotPositiveDefinite
        );
    }
}
