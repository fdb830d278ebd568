//! The cart-pole of Appendix C (motor-force input) with the swing-up cost of Sec. VI.A, in
//! scalar form and in lanes.
//!
//! State `(x, x_dot, theta, theta_dot, f)`, control `f_des`; `theta = 0` hangs down:
//!
//! ```text
//! x_ddot     = (f + m_p s (l theta_dot^2 + g c)) / (m_c + m_p s^2)
//! theta_ddot = (-f c - m_p l theta_dot^2 c s - (m_c + m_p) g s) / (l (m_c + m_p s^2))
//! f_dot      = 20 (f_des - f)
//! q(x)       = x^2 + 500 (1 + cos theta)^2 + theta_dot^2 + x_dot^2
//! ```
//!
//! The printed Appendix C drops the pole length `l` from the `theta_dot^2` terms; the
//! equations above are the standard cart-pole (Tedrake, *Underactuated Robotics*, ch. 3) that it
//! abbreviates, and reduce to it at `l = 1`.

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, MppiParams, Real};
use mppi_host_gpu::cpu::BatchModel;
use mppi_host_gpu::cpu::lanes::{self, Arith};

/// The cart-pole of Appendix C with the swing-up cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPole {
    /// Cart mass `m_c` (kg).
    pub cart_mass: f32,
    /// Pole mass `m_p` (kg).
    pub pole_mass: f32,
    /// Pole length `l` (m).
    pub length: f32,
    /// Gravity `g` (m/s^2).
    pub gravity: f32,
    /// Motor bandwidth (1/s) of `f_dot = k (f_des - f)`.
    pub motor_rate: f32,
}

impl Default for CartPole {
    /// Appendix C's constants.
    fn default() -> Self {
        Self {
            cart_mass: 1.0,
            pole_mass: 0.01,
            length: 0.25,
            gravity: 9.81,
            motor_rate: 20.0,
        }
    }
}

impl CartPole {
    /// The benchmark's controller parameters: `dt = 0.02`, the paper's `lambda = 1e-4` and
    /// `1/sqrt(rho) = 0.01` (so `R = 1`), exploration `nu = 1000`, `K` rollouts.
    pub fn benchmark_params(rollouts: usize) -> MppiParams<f32, 1> {
        let mut p = MppiParams::isotropic(1e-4, 1000.0, 0.02, rollouts, 0.01);
        p.seed = 1;
        p
    }
}

impl<T: Real> Dynamics<T, 5, 1> for CartPole {
    const ACTUATED_START: usize = 4;
    fn drift(&self, x: &SVector<T, 5>, _t: T) -> SVector<T, 5> {
        let (mc, mp, l, g) = (
            T::c(self.cart_mass.into()),
            T::c(self.pole_mass.into()),
            T::c(self.length.into()),
            T::c(self.gravity.into()),
        );
        let (s, c) = (x[2].sin(), x[2].cos());
        let (td, f) = (x[3], x[4]);
        let den = mc + mp * s * s;
        let xdd = (f + mp * s * (l * td * td + g * c)) / den;
        let tdd = (-f * c - mp * l * td * td * c * s - (mc + mp) * g * s) / (l * den);
        SVector::<T, 5>::new(x[1], xdd, td, tdd, -T::c(self.motor_rate.into()) * f)
    }
    fn control_matrix(&self, _x: &SVector<T, 5>, _t: T) -> SMatrix<T, 5, 1> {
        let mut g = SMatrix::<T, 5, 1>::zeros();
        g[4] = T::c(self.motor_rate.into());
        g
    }
}

impl<T: Real> Cost<T, 5> for CartPole {
    fn running(&self, x: &SVector<T, 5>, _step: usize) -> T {
        let up = T::one() + x[2].cos();
        x[0] * x[0] + T::c(500.0) * up * up + x[3] * x[3] + x[1] * x[1]
    }
}

impl CartPole {
    /// Lane `i`'s `q(x)`, given `cos theta`.
    #[inline(always)]
    fn state_cost<A: Arith, const L: usize>(x: &[[f32; L]; 5], i: usize, cos_theta: f32) -> f32 {
        let up = 1.0 + cos_theta;
        let q = A::madd(500.0 * up, up, x[0][i] * x[0][i]);
        A::madd(x[1][i], x[1][i], A::madd(x[3][i], x[3][i], q))
    }

    /// Lane `i`'s explicit Euler step, given `(sin theta, cos theta)`.
    #[inline(always)]
    fn step_lane<A: Arith, const L: usize>(
        &self,
        x: &mut [[f32; L]; 5],
        v: &[[f32; L]; 1],
        i: usize,
        (s, c): (f32, f32),
        dt: f32,
    ) {
        let (mc, mp, l, g, k) = (
            self.cart_mass,
            self.pole_mass,
            self.length,
            self.gravity,
            self.motor_rate,
        );
        let [p, pd, th, thd, f] = x;
        let (td, fi) = (thd[i], f[i]);
        // One division instead of two.
        let inv = 1.0 / A::madd(mp * s, s, mc);
        let ltd2 = l * td * td;
        let xdd = A::madd(mp * s, A::madd(g, c, ltd2), fi) * inv;
        let tdd = A::madd(-fi, c, -(mp * ltd2 * c + (mc + mp) * g) * s) * (inv * (1.0 / l));
        p[i] = A::madd(pd[i], dt, p[i]);
        pd[i] = A::madd(xdd, dt, pd[i]);
        th[i] = A::madd(td, dt, th[i]);
        thd[i] = A::madd(tdd, dt, thd[i]);
        f[i] = A::madd(k * dt, v[0][i] - fi, fi);
    }
}

impl<const L: usize> BatchModel<5, 1, L> for CartPole {
    #[inline(always)]
    fn step<A: Arith>(&self, x: &mut [[f32; L]; 5], v: &[[f32; L]; 1], _t: f32, dt: f32) {
        for i in 0..L {
            let sc = lanes::sin_cos::<A>(x[2][i]);
            self.step_lane::<A, L>(x, v, i, sc, dt);
        }
    }

    /// One `sin_cos` of the pole angle for the cost and the step (`lanes::cos` is
    /// `sin_cos(..).1` bit for bit, so this equals `running` then `step`).
    #[inline(always)]
    fn running_then_step<A: Arith>(
        &self,
        x: &mut [[f32; L]; 5],
        v: &[[f32; L]; 1],
        _step: usize,
        _t: f32,
        dt: f32,
    ) -> [f32; L] {
        let mut q = [0.0; L];
        for (i, q) in q.iter_mut().enumerate() {
            let sc = lanes::sin_cos::<A>(x[2][i]);
            *q = Self::state_cost::<A, L>(x, i, sc.1);
            self.step_lane::<A, L>(x, v, i, sc, dt);
        }
        q
    }

    #[inline(always)]
    fn running<A: Arith>(&self, x: &[[f32; L]; 5], _step: usize) -> [f32; L] {
        let mut q = [0.0; L];
        for (i, q) in q.iter_mut().enumerate() {
            *q = Self::state_cost::<A, L>(x, i, lanes::cos::<A>(x[2][i]));
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mppi_host_gpu::cpu::lanes::{Fused, Unfused};

    fn lanes_state() -> ([[f32; 8]; 5], [[f32; 8]; 1]) {
        let mut x = [[0.0f32; 8]; 5];
        for (j, xj) in x.iter_mut().enumerate() {
            for (l, v) in xj.iter_mut().enumerate() {
                *v = ((j * 8 + l) as f32 * 0.91).sin() * (1.0 + 3.0 * j as f32);
            }
        }
        let v = [core::array::from_fn(|l| (l as f32 - 3.5) * 2.0)];
        (x, v)
    }

    fn fused_equals_separate<A: Arith>() {
        let c = CartPole::default();
        let (x, v) = lanes_state();
        let mut a = x;
        let qa = BatchModel::<5, 1, 8>::running_then_step::<A>(&c, &mut a, &v, 3, 0.1, 0.02);
        let mut b = x;
        let qb = BatchModel::<5, 1, 8>::running::<A>(&c, &b, 3);
        BatchModel::<5, 1, 8>::step::<A>(&c, &mut b, &v, 0.1, 0.02);
        assert_eq!(qa.map(f32::to_bits), qb.map(f32::to_bits));
        assert_eq!(
            a.map(|r| r.map(f32::to_bits)),
            b.map(|r| r.map(f32::to_bits))
        );
    }

    #[test]
    fn shared_trigonometry_equals_cost_then_step_bit_for_bit() {
        fused_equals_separate::<Fused>();
        fused_equals_separate::<Unfused>();
    }

    #[test]
    fn lanes_agree_with_the_scalar_model_in_f64() {
        let c = CartPole::default();
        let (x, v) = lanes_state();
        for arith_fused in [false, true] {
            let mut y = x;
            let q = if arith_fused {
                BatchModel::<5, 1, 8>::running_then_step::<Fused>(&c, &mut y, &v, 0, 0.0, 0.02)
            } else {
                BatchModel::<5, 1, 8>::running_then_step::<Unfused>(&c, &mut y, &v, 0, 0.0, 0.02)
            };
            for l in 0..8 {
                let xs = SVector::<f64, 5>::from_fn(|j, _| f64::from(x[j][l]));
                let want_q = Cost::<f64, 5>::running(&c, &xs, 0);
                let u = SVector::<f64, 1>::new(f64::from(v[0][l]));
                let want = Dynamics::<f64, 5, 1>::step(&c, &xs, &u, 0.0, 0.02);
                assert!((f64::from(q[l]) - want_q).abs() <= 1e-5 * (1.0 + want_q.abs()));
                for j in 0..5 {
                    let got = f64::from(y[j][l]);
                    assert!(
                        (got - want[j]).abs() <= 1e-5 * (1.0 + want[j].abs()),
                        "fused {arith_fused}, lane {l}, state {j}: {got} vs {}",
                        want[j]
                    );
                }
            }
        }
    }
}
