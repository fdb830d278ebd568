//! iLQR: differential dynamic programming with first-order dynamics and exact second-order
//! costs (Li & Todorov 2004; regularisation and line search after Tassa, Erez & Todorov 2012;
//! control bounds after Tassa, Mansard & Todorov 2014).
//!
//! The problem is MPPI's own, with the same discrete model and the same scoring of the state a
//! step produces (Algorithm 1, lines 12-13):
//!
//! ```text
//! J(x_0, u) = sum_{i=0}^{N-1} dt [ q(x_{i+1}, i) + 1/2 u_i^T R u_i ] + phi(x_N),
//! x_{i+1} = x_i + (f(x_i) + G(x_i) u_i) dt,       lo <= u_i <= hi.
//! ```
//!
//! The backward pass attributes `dt q(x_{i+1}, i)` to the value function at `x_{i+1}`, so each
//! stage needs only `F`'s Jacobians and `q`'s Hessian, never `q o F`'s. With `V'` the next
//! value function's expansion, per step
//!
//! ```text
//! Q_x = A^T V'_x            Q_u = dt R u + B^T V'_x
//! Q_xx = A^T V'_xx A        Q_uu = dt R + B^T V'_xx B        Q_ux = B^T V'_xx A
//! ```
//!
//! and `(k, K)` come from the box QP on `Q_uu + mu I` (Levenberg-Marquardt on `Q_uu`), with no
//! feedback in the clamped controls. The value update uses the unregularised `Q_uu`:
//! `V_x = Q_x + K^T Q_uu k + K^T Q_u + Q_ux^T k`, `V_xx = Q_xx + K^T Q_uu K + K^T Q_ux + Q_ux^T K`.
//! The forward pass `u = clamp(u_bar + alpha k + K (x - x_bar))` backtracks on `alpha` until the
//! actual decrease is at least `armijo` times the predicted `alpha dV_1 + alpha^2 dV_2`.

use nalgebra::{SMatrix, SVector};

use super::boxqp;
use super::derivs::{DiffCost, DiffDynamics, Quadratic, StepJacobian};
use mppi_core::{Cost, Dynamics};

/// Settings of the solver, validated by [`Ilqr::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DdpSettings {
    /// Most iterations (backward + forward pass) per call of [`Ilqr::solve`]. At least 1.
    pub iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction. In `[0, 1)`.
    pub tolerance: f64,
    /// Initial Levenberg-Marquardt regularisation `mu` added to `Q_uu`. At least `mu_min`.
    pub mu_init: f64,
    /// Smallest `mu`. Positive.
    pub mu_min: f64,
    /// Largest `mu`: beyond it the iteration gives up. Above `mu_min`.
    pub mu_max: f64,
    /// Base factor of the quadratic `mu` schedule (Tassa et al. 2012, `Delta_0`). Above 1.
    pub mu_factor: f64,
    /// Step sizes tried by the line search: `1, 1/2, ..., 2^-(line_search_steps - 1)`. At least 1.
    pub line_search_steps: usize,
    /// Accept a step whose actual decrease is this fraction of the predicted one. In `(0, 1)`.
    pub armijo: f64,
}

impl Default for DdpSettings {
    fn default() -> Self {
        Self {
            iterations: 5,
            tolerance: 1e-4,
            mu_init: 1e-6,
            mu_min: 1e-6,
            mu_max: 1e10,
            mu_factor: 1.6,
            line_search_steps: 10,
            armijo: 1e-4,
        }
    }
}

/// A setting out of range or inputs the solver cannot use.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum DdpError {
    /// A setting is outside its documented range.
    InvalidSetting {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The range it must lie in.
        range: &'static str,
    },
    /// The control sequence handed to [`Ilqr::solve`] does not have the horizon's length.
    HorizonMismatch {
        /// The solver's horizon.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// The initial state or the cost of the initial guess is not finite.
    NonFinite,
}

impl core::fmt::Display for DdpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::InvalidSetting {
                field,
                value,
                range,
            } => {
                write!(f, "DDP setting `{field}` = {value} is outside {range}")
            }
            Self::HorizonMismatch { expected, got } => {
                write!(
                    f,
                    "DDP control sequence has {got} steps, the horizon is {expected}"
                )
            }
            Self::NonFinite => f.write_str("DDP initial state or initial cost is not finite"),
        }
    }
}

impl std::error::Error for DdpError {}

/// How one call of [`Ilqr::solve`] went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    /// Cost of the control sequence handed in (after projection onto the bounds).
    pub initial_cost: f64,
    /// Cost of the control sequence handed back.
    pub cost: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Iterations whose forward pass was accepted.
    pub accepted: usize,
    /// Whether the relative decrease fell below `tolerance`.
    pub converged: bool,
    /// Regularisation at the end (carried into the next call).
    pub mu: f64,
}

/// The iLQR solver for a fixed horizon, state and control size, with its workspace.
#[derive(Clone, Debug)]
pub struct Ilqr<const NX: usize, const NU: usize> {
    settings: DdpSettings,
    dt: f64,
    r: SMatrix<f64, NU, NU>,
    lo: SVector<f64, NU>,
    hi: SVector<f64, NU>,
    horizon: usize,
    mu: f64,
    delta: f64,
    xs: Vec<SVector<f64, NX>>,
    lin: Vec<StepJacobian<NX, NU>>,
    quad: Vec<Quadratic<NX>>,
    k: Vec<SVector<f64, NU>>,
    gains: Vec<SMatrix<f64, NU, NX>>,
    trial_x: Vec<SVector<f64, NX>>,
    trial_u: Vec<SVector<f64, NU>>,
}

fn check(field: &'static str, value: f64, ok: bool, range: &'static str) -> Result<(), DdpError> {
    if ok {
        Ok(())
    } else {
        Err(DdpError::InvalidSetting {
            field,
            value,
            range,
        })
    }
}

impl<const NX: usize, const NU: usize> Ilqr<NX, NU> {
    /// A solver for `horizon` steps of length `dt`, control cost `1/2 u^T R u` per unit time
    /// (`R` symmetric positive semi-definite: MPPI's `lambda Sigma_u^-1` for a like-for-like
    /// comparison) and control bounds `lo <= u <= hi` (entries may be infinite).
    pub fn new(
        settings: DdpSettings,
        dt: f64,
        horizon: usize,
        r: SMatrix<f64, NU, NU>,
        lo: SVector<f64, NU>,
        hi: SVector<f64, NU>,
    ) -> Result<Self, DdpError> {
        let s = settings;
        check("iterations", s.iterations as f64, s.iterations >= 1, ">= 1")?;
        check(
            "tolerance",
            s.tolerance,
            (0.0..1.0).contains(&s.tolerance),
            "[0, 1)",
        )?;
        check(
            "mu_min",
            s.mu_min,
            s.mu_min > 0.0 && s.mu_min.is_finite(),
            "(0, inf)",
        )?;
        check("mu_max", s.mu_max, s.mu_max > s.mu_min, "(mu_min, inf]")?;
        check(
            "mu_init",
            s.mu_init,
            s.mu_init >= s.mu_min && s.mu_init <= s.mu_max,
            "[mu_min, mu_max]",
        )?;
        check(
            "mu_factor",
            s.mu_factor,
            s.mu_factor > 1.0 && s.mu_factor.is_finite(),
            "(1, inf)",
        )?;
        let ls = s.line_search_steps as f64;
        check("line_search_steps", ls, s.line_search_steps >= 1, ">= 1")?;
        check(
            "armijo",
            s.armijo,
            s.armijo > 0.0 && s.armijo < 1.0,
            "(0, 1)",
        )?;
        check("dt", dt, dt > 0.0 && dt.is_finite(), "(0, inf)")?;
        check("horizon", horizon as f64, horizon >= 1, ">= 1")?;
        let sym = (r - r.transpose()).amax();
        let psd = r.iter().all(|v| v.is_finite())
            && sym <= 1e-12 * (1.0 + r.amax())
            && nalgebra::Cholesky::new(
                r + SMatrix::<f64, NU, NU>::identity() * (1e-12 * (1.0 + r.amax())),
            )
            .is_some();
        check("r", sym, psd, "symmetric positive semi-definite")?;
        for i in 0..NU {
            check("lo", lo[i], !lo[i].is_nan() && lo[i] <= hi[i], "[-inf, hi]")?;
            check("hi", hi[i], !hi[i].is_nan(), "[lo, inf]")?;
        }
        Ok(Self {
            settings,
            dt,
            r,
            lo,
            hi,
            horizon,
            mu: s.mu_init,
            delta: 1.0,
            xs: vec![SVector::zeros(); horizon + 1],
            lin: Vec::with_capacity(horizon),
            quad: Vec::with_capacity(horizon + 1),
            k: vec![SVector::zeros(); horizon],
            gains: vec![SMatrix::zeros(); horizon],
            trial_x: vec![SVector::zeros(); horizon + 1],
            trial_u: vec![SVector::zeros(); horizon],
        })
    }

    /// The horizon `N`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The step `dt` of the horizon \[s\].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The settings.
    pub fn settings(&self) -> &DdpSettings {
        &self.settings
    }

    /// Control bounds `(lo, hi)`.
    pub fn bounds(&self) -> (SVector<f64, NU>, SVector<f64, NU>) {
        (self.lo, self.hi)
    }

    /// Clamps `u` into the control bounds.
    pub fn clamp(&self, u: &SVector<f64, NU>) -> SVector<f64, NU> {
        u.zip_zip_map(&self.lo, &self.hi, |v, l, h| v.max(l).min(h))
    }

    /// The states of the last accepted trajectory, `x_0 .. x_N`.
    pub fn states(&self) -> &[SVector<f64, NX>] {
        &self.xs
    }

    /// The total cost `J(x_0, u)` of a control sequence (the objective in the module docs).
    pub fn cost<D: Dynamics<f64, NX, NU> + ?Sized, C: Cost<f64, NX> + ?Sized>(
        &self,
        model: &D,
        cost: &C,
        x0: &SVector<f64, NX>,
        t0: f64,
        us: &[SVector<f64, NU>],
    ) -> f64 {
        let mut x = *x0;
        let mut total = 0.0;
        for (i, u) in us.iter().enumerate() {
            x = model.step(&x, u, t0 + i as f64 * self.dt, self.dt);
            total += self.dt * (cost.running(&x, i) + 0.5 * u.dot(&(self.r * u)));
        }
        total + cost.terminal(&x)
    }

    fn rollout_trial<D: Dynamics<f64, NX, NU> + ?Sized, C: Cost<f64, NX> + ?Sized>(
        &mut self,
        model: &D,
        cost: &C,
        t0: f64,
        us: &[SVector<f64, NU>],
        alpha: f64,
    ) -> f64 {
        let dt = self.dt;
        let mut total = 0.0;
        self.trial_x[0] = self.xs[0];
        for (i, ubar) in us.iter().enumerate() {
            let dx = self.trial_x[i] - self.xs[i];
            let u = self.clamp(&(ubar + self.k[i] * alpha + self.gains[i] * dx));
            self.trial_u[i] = u;
            let next = model.step(&self.trial_x[i], &u, t0 + i as f64 * dt, dt);
            self.trial_x[i + 1] = next;
            total += dt * (cost.running(&next, i) + 0.5 * u.dot(&(self.r * u)));
        }
        total + cost.terminal(&self.trial_x[self.horizon])
    }

    fn increase_mu(&mut self) {
        let f = self.settings.mu_factor;
        self.delta = (self.delta * f).max(f);
        self.mu = (self.mu * self.delta).max(self.settings.mu_min);
    }

    fn decrease_mu(&mut self) {
        let f = self.settings.mu_factor;
        self.delta = (self.delta / f).min(1.0 / f);
        self.mu = (self.mu * self.delta).max(self.settings.mu_min);
    }

    /// Backward pass; `Some((dV_1, dV_2))` or `None` when `Q_uu + mu I` is not positive definite.
    fn backward(&mut self, us: &[SVector<f64, NU>]) -> Option<(f64, f64)> {
        let n = self.horizon;
        let eye = SMatrix::<f64, NU, NU>::identity();
        let last = self.quad.get(n)?;
        let mut vx = last.grad;
        let mut vxx = last.hess;
        let (mut dv1, mut dv2) = (0.0, 0.0);
        for i in (0..n).rev() {
            let StepJacobian { a, b, .. } = self.lin.get(i)?;
            let u = us.get(i)?;
            let qx = a.transpose() * vx;
            let qu = self.r * u * self.dt + b.transpose() * vx;
            let vxx_a = vxx * a;
            let qxx = a.transpose() * vxx_a;
            let quu = self.r * self.dt + b.transpose() * vxx * b;
            let quu = (quu + quu.transpose()) * 0.5;
            let qux = b.transpose() * vxx_a;
            let h = quu + eye * self.mu;
            let lo = self.lo - u;
            let hi = self.hi - u;
            let warm = self.k.get(i).copied().unwrap_or_else(SVector::zeros);
            let qp = boxqp::solve(&h, &qu, &lo, &hi, &warm).ok()?;
            let k = qp.x;
            let gain = -qp.solve_free(&qux);
            dv1 += k.dot(&qu);
            dv2 += 0.5 * k.dot(&(quu * k));
            let kt = gain.transpose();
            vx = qx + kt * (quu * k) + kt * qu + qux.transpose() * k;
            vxx = qxx + kt * quu * gain + kt * qux + qux.transpose() * gain;
            vxx = (vxx + vxx.transpose()) * 0.5;
            if i >= 1 {
                let c = self.quad.get(i)?;
                vx += c.grad;
                vxx += c.hess;
            }
            *self.k.get_mut(i)? = k;
            *self.gains.get_mut(i)? = gain;
        }
        Some((dv1, dv2))
    }

    fn expand<D: DiffDynamics<NX, NU> + ?Sized, C: DiffCost<NX> + ?Sized>(
        &mut self,
        model: &D,
        cost: &C,
        t0: f64,
        us: &[SVector<f64, NU>],
    ) {
        let dt = self.dt;
        self.lin.clear();
        self.quad.clear();
        // quad[i] is the expansion of everything charged at x_i: dt q(x_i, i-1) (+ phi at N).
        self.quad.push(Quadratic {
            value: 0.0,
            grad: SVector::zeros(),
            hess: SMatrix::zeros(),
        });
        for (i, (x, u)) in self.xs.iter().zip(us).enumerate() {
            self.lin.push(model.linearize(x, u, t0 + i as f64 * dt, dt));
        }
        for i in 1..=self.horizon {
            let mut q = cost.running_quadratic(&self.xs[i], i - 1);
            q.value *= dt;
            q.grad *= dt;
            q.hess *= dt;
            if i == self.horizon {
                let p = cost.terminal_quadratic(&self.xs[i]);
                q.value += p.value;
                q.grad += p.grad;
                q.hess += p.hess;
            }
            self.quad.push(q);
        }
    }

    /// Improves the control sequence `us` (length = horizon) in place from the state `x0` at
    /// time `t0`, running at most `settings.iterations` iterations. `us` is first projected onto
    /// the bounds; it never gets costlier.
    pub fn solve<D: DiffDynamics<NX, NU> + ?Sized, C: DiffCost<NX> + ?Sized>(
        &mut self,
        model: &D,
        cost: &C,
        x0: &SVector<f64, NX>,
        t0: f64,
        us: &mut [SVector<f64, NU>],
    ) -> Result<SolveReport, DdpError> {
        if us.len() != self.horizon {
            return Err(DdpError::HorizonMismatch {
                expected: self.horizon,
                got: us.len(),
            });
        }
        if !x0.iter().all(|v| v.is_finite()) {
            return Err(DdpError::NonFinite);
        }
        for u in us.iter_mut() {
            *u = self.clamp(u);
        }
        // Nominal trajectory.
        self.xs[0] = *x0;
        for (i, u) in us.iter().enumerate() {
            self.xs[i + 1] = Dynamics::<f64, NX, NU>::step(
                model,
                &self.xs[i],
                u,
                t0 + i as f64 * self.dt,
                self.dt,
            );
        }
        let initial_cost = self.cost(model, cost, x0, t0, us);
        if !initial_cost.is_finite() {
            return Err(DdpError::NonFinite);
        }
        let mut j = initial_cost;
        let mut report = SolveReport {
            initial_cost,
            cost: j,
            iterations: 0,
            accepted: 0,
            converged: false,
            mu: self.mu,
        };
        let mut stale = true;
        while report.iterations < self.settings.iterations {
            report.iterations += 1;
            if stale {
                self.expand(model, cost, t0, us);
                stale = false;
            }
            let Some((dv1, dv2)) = self.backward(us) else {
                self.increase_mu();
                if self.mu > self.settings.mu_max {
                    break;
                }
                continue;
            };
            let mut accepted = None;
            let mut alpha = 1.0;
            for _ in 0..self.settings.line_search_steps {
                let trial = self.rollout_trial(model, cost, t0, us, alpha);
                let expected = alpha * dv1 + alpha * alpha * dv2;
                let ok = trial.is_finite()
                    && trial < j
                    && (expected >= 0.0 || (trial - j) <= self.settings.armijo * expected);
                if ok {
                    accepted = Some(trial);
                    break;
                }
                alpha *= 0.5;
            }
            match accepted {
                Some(trial) => {
                    let gain = j - trial;
                    us.copy_from_slice(&self.trial_u);
                    self.xs.copy_from_slice(&self.trial_x);
                    j = trial;
                    stale = true;
                    report.accepted += 1;
                    self.decrease_mu();
                    if gain <= self.settings.tolerance * j.abs() {
                        report.converged = true;
                        break;
                    }
                }
                None => {
                    // No decrease along the Newton direction: near a minimum, or the model is
                    // too far from quadratic; a larger mu shortens the step.
                    if dv1.abs() <= self.settings.tolerance * j.abs() * 1e-3 {
                        report.converged = true;
                        break;
                    }
                    self.increase_mu();
                    if self.mu > self.settings.mu_max {
                        break;
                    }
                }
            }
        }
        report.cost = j;
        report.mu = self.mu;
        Ok(report)
    }
}

#[cfg(test)]
mod tests;
