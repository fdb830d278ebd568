//! An optional Savitzky-Golay smoother for the plan.
//!
//! The update of Eq. 34 adds a weighted average of the sampled noise to the plan. With few
//! effective samples that average keeps a high-frequency part the cost never asked for, and the
//! executed controls chatter. Smoothing the plan after the update removes it: each control is
//! replaced by the value at its own step of the least-squares polynomial of degree `p` fitted
//! to a window of `W` steps around it. Polynomials of degree up to `p` pass unchanged, so the
//! part of the plan that varies slowly along the horizon is kept.
//!
//! The ends are fitted, not padded: the first and last `(W - 1) / 2` steps take the value of
//! the polynomial fitted to the first (or last) full window, evaluated at their own position,
//! as scipy's `savgol_filter(..., mode="interp")` does. Padding with the edge value or mirroring
//! the plan, as some implementations do, biases exactly `u_0`, the control executed next,
//! towards a flat start.

use crate::{ParamError, Plan, Real};

/// A Savitzky-Golay smoother of window `W` (odd, at least 3) and polynomial order `p < W`,
/// with every coefficient in fixed arrays (`W * W` scalars, no heap).
///
/// Row `j` of [`coefficients`](Self::coefficients) gives the value at window position `j` of
/// the degree-`p` least-squares fit to the window's `W` samples: row `(W - 1) / 2` is the
/// centred filter, the rows before and after it serve the ends of a sequence.
///
/// ```
/// use mppi_core::{Plan, SavitzkyGolay, nalgebra::SVector};
/// let sg = SavitzkyGolay::<f64, 5>::new(2)?;
/// // A parabola along the horizon passes unchanged, ends included.
/// let steps = core::array::from_fn(|i| SVector::<f64, 1>::new((i as f64 - 3.0).powi(2)));
/// let mut plan = Plan::<f64, 1, 8>::from_steps(steps);
/// assert!(sg.apply(&mut plan));
/// for (u, v) in plan.iter().zip(&steps) {
///     assert!((u[0] - v[0]).abs() < 1e-12);
/// }
/// # Ok::<(), mppi_core::ParamError>(())
/// ```
///
/// The coefficients can be negative (for `p >= 2`), so a plan inside `[u_min, u_max]` can
/// leave the bounds after smoothing; [`Mppi::set_plan`](crate::Mppi::set_plan) clamps it back.
/// A non-finite control spreads to the `W` outputs whose windows hold it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SavitzkyGolay<T: Real, const W: usize> {
    order: usize,
    rows: [[T; W]; W],
}

impl<T: Real, const W: usize> SavitzkyGolay<T, W> {
    /// The smoother of polynomial order `order`. Refuses an even window or one below 3
    /// (`smoothing.window`), and an order outside `[0, W - 1]` (`smoothing.order`).
    ///
    /// The coefficients are computed here, once, in f64 with two `W x W` arrays on the stack
    /// (`16 W^2` bytes): build the smoother at setup, not in the control loop.
    pub fn new(order: usize) -> Result<Self, ParamError> {
        validate::<W>(order)?;
        let hat = hat_matrix::<W>(order);
        let mut rows = [[T::zero(); W]; W];
        for (row, h) in rows.iter_mut().zip(&hat) {
            for (c, v) in row.iter_mut().zip(h) {
                *c = T::c(*v);
            }
        }
        Ok(Self { order, rows })
    }

    /// The polynomial order `p`.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The `W` rows of `W` coefficients: row `j` maps the window's samples to the fitted value
    /// at window position `j`.
    pub fn coefficients(&self) -> &[[T; W]; W] {
        &self.rows
    }

    /// Smooths one sequence in place. Returns `false`, leaving it unchanged, when it is shorter
    /// than the window (`N < W`): no window of `W` samples fits, and a fit to fewer samples
    /// would be a different, less smoothing filter.
    pub fn apply_array<const N: usize>(&self, data: &mut [T; N]) -> bool {
        let Some(last_start) = N.checked_sub(W) else {
            return false;
        };
        let src = *data;
        for (t, out) in data.iter_mut().enumerate() {
            // The window centred on `t`, moved inside the sequence at the ends; `t` sits at
            // position `t - start` of it.
            let start = t.saturating_sub(W / 2).min(last_start);
            if let (Some(row), Some(window)) = (self.rows.get(t - start), src.get(start..start + W))
            {
                *out = row
                    .iter()
                    .zip(window)
                    .fold(T::zero(), |acc, (c, x)| acc + *c * *x);
            }
        }
        true
    }

    /// Smooths each control channel of the plan along the horizon, in place (one `[T; N]`
    /// buffer on the stack). Returns `false`, leaving the plan unchanged, when `N < W`.
    pub fn apply<const NU: usize, const N: usize>(&self, plan: &mut Plan<T, NU, N>) -> bool {
        if N < W {
            return false;
        }
        for channel in 0..NU {
            let mut column = [T::zero(); N];
            for (x, u) in column.iter_mut().zip(plan.iter()) {
                if let Some(v) = u.get(channel) {
                    *x = *v;
                }
            }
            self.apply_array(&mut column);
            for (x, u) in column.iter().zip(plan.iter_mut()) {
                if let Some(v) = u.get_mut(channel) {
                    *v = *x;
                }
            }
        }
        true
    }
}

/// The window and order checks of [`SavitzkyGolay::new`] (apart from it, so that they are
/// mutation-tested: cargo-mutants skips functions named `new`).
fn validate<const W: usize>(order: usize) -> Result<(), ParamError> {
    if W < 3 || W.is_multiple_of(2) {
        return Err(ParamError::OutOfRange {
            field: "smoothing.window",
            value: W as f64,
            allowed: "odd, >= 3",
        });
    }
    if order >= W {
        return Err(ParamError::CountOutOfRange {
            field: "smoothing.order",
            value: order as u64,
            min: 0,
            max: (W - 1) as u64,
        });
    }
    Ok(())
}

/// The projection `V (V^T V)^{-1} V^T` onto the polynomials of degree `<= order` sampled at
/// `W` equispaced points, in f64.
///
/// Built as `Q Q^T` from an orthonormal basis `Q` of those polynomials (the discrete Gram
/// polynomials): each degree is the previous one times the abscissa, orthogonalised against
/// every lower degree twice and normalised. This never forms `V^T V`, whose condition number is
/// that of the Vandermonde matrix squared, so the coefficients stay accurate up to `order = W -
/// 1` (where the projection is the identity). The orthogonalisation makes the basis independent
/// of the abscissa's origin and scale, so the sample index serves as abscissa.
fn hat_matrix<const W: usize>(order: usize) -> [[f64; W]; W] {
    // q[m]: the degree-m basis vector; the rows not yet built are zero, so orthogonalising
    // against every row is orthogonalising against the lower degrees.
    let mut q = [[0.0f64; W]; W];
    for m in 0..=order {
        let mut v = [1.0f64; W];
        if let Some(prev) = m.checked_sub(1).and_then(|l| q.get(l)) {
            for (i, (vi, p)) in v.iter_mut().zip(prev).enumerate() {
                *vi = i as f64 * p;
            }
        }
        for _ in 0..2 {
            for ql in &q {
                let d = dot(ql, &v);
                for (vi, qi) in v.iter_mut().zip(ql) {
                    *vi -= d * qi;
                }
            }
        }
        let norm = libm::sqrt(dot(&v, &v));
        if let Some(qm) = q.get_mut(m) {
            for (o, vi) in qm.iter_mut().zip(&v) {
                *o = vi / norm;
            }
        }
    }
    let mut hat = [[0.0f64; W]; W];
    for qm in &q {
        for (row, a) in hat.iter_mut().zip(qm) {
            for (h, b) in row.iter_mut().zip(qm) {
                *h += a * b;
            }
        }
    }
    hat
}

fn dot<const W: usize>(a: &[f64; W], b: &[f64; W]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
