//! The quadrotor of Appendix E with the forest cost of Sec. VI.C, in scalar form and in lanes.
//!
//! State: position `r` (0-2), velocity (3-5), Euler angles `(phi, theta, psi)` (6-8), body
//! rates `(p, q, r)` (9-11), rotor speeds `Omega` in rpm (12-15). Control: the desired rotor
//! speeds *relative to hover*, `u = Omega_des - Omega_hover` (so the control cost
//! `u^T R u` penalises departures from hover, not flight itself):
//!
//! ```text
//! Phi_dot   = W(Phi)^{-1} omega,    W = [[c th, 0, -c ph s th], [0, 1, s ph], [s th, 0, c ph c th]]
//!           = (p c th + r s th,  q - s ph psi_dot,  (r c th - p s th) / c ph)
//! r_ddot    = (0, 0, -g) + R(Phi) e_3 sum_i F_i / m,     F_i = k_F Omega_i^2
//! omega_dot = I^{-1} [ (L(F_2 - F_4), L(F_3 - F_1), M_1 - M_2 + M_3 - M_4) - omega x I omega ]
//! Omega_dot = k_m (Omega_hover + u - Omega),               M_i = k_M Omega_i^2
//! q(x)      = 2.5 dx^2 + 2.5 dy^2 + 150 dz^2 + 50 psi^2 + |v|^2 + 350 e^{-d/12} + 1000 C
//! ```
//!
//! `d` is the distance to the nearest tree surface (trees are vertical cylinders of one
//! radius), and `C = 1` (a crash: the rollout freezes) below the ground or inside a tree.

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, MppiParams, Real};
use mppi_host_gpu::cpu::BatchModel;
use mppi_host_gpu::cpu::lanes::{self, Arith};

/// Appendix E's quadrotor in a forest of equal cylinders, written by hand for the CPU benchmark's
/// `quadrotor` suite: scalar and in lanes. The simulator's quadrotor is
/// [`models::quadrotor::Quadrotor`](crate::models::quadrotor::Quadrotor) and its plant
/// [`ForestFlight`](crate::models::forest_flight::ForestFlight) (the `quadrotor-plant` suite);
/// this one stays beside them while the plant is slower on the SIMD engine
/// (docs/performance.md, "The quadrotor as a plant").
#[derive(Clone, Debug, PartialEq)]
pub struct BenchQuadrotor {
    /// Mass `m` (kg).
    pub mass: f32,
    /// Gravity (m/s^2).
    pub gravity: f32,
    /// Moment arm `L` (m).
    pub arm: f32,
    /// Diagonal of the inertia `I` (kg m^2).
    pub inertia: [f32; 3],
    /// Motor constant `k_m` (1/s).
    pub motor_rate: f32,
    /// Force constant `k_F` (N/rpm^2).
    pub k_force: f32,
    /// Moment constant `k_M` (N m/rpm^2).
    pub k_moment: f32,
    /// Goal position.
    pub goal: [f32; 3],
    /// Tree centres `(x, y)`.
    pub trees: Vec<[f32; 2]>,
    /// Tree radius (m).
    pub tree_radius: f32,
}

impl BenchQuadrotor {
    /// Appendix E's constants, a goal 20 m ahead at 2 m height, and a 4 m grid of 16 trees
    /// (radius 0.25 m) between start and goal, each offset by a fixed pseudo-random jitter.
    pub fn benchmark() -> Self {
        let mut trees = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                let jitter = ((i * 7 + j * 13) % 10) as f32 * 0.1 - 0.5;
                trees.push([
                    4.0 + 4.0 * i as f32 + jitter,
                    -6.0 + 4.0 * j as f32 - jitter,
                ]);
            }
        }
        Self {
            mass: 0.25,
            gravity: 9.81,
            arm: 0.1,
            inertia: [2.5e-4, 2.5e-4, 1.2e-3],
            motor_rate: 20.0,
            k_force: 6.11e-8,
            k_moment: 1.5e-9,
            goal: [20.0, 0.0, 2.0],
            trees,
            tree_radius: 0.25,
        }
    }

    /// The rotor speed (rpm) at which the four rotors carry the weight.
    pub fn hover_rpm(&self) -> f32 {
        (self.mass * self.gravity / (4.0 * self.k_force)).sqrt()
    }

    /// Hovering at 2 m height at the origin, rotors at hover speed.
    pub fn hover_state(&self) -> SVector<f32, 16> {
        let mut x = SVector::<f32, 16>::zeros();
        x[2] = 2.0;
        let h = self.hover_rpm();
        for i in 12..16 {
            x[i] = h;
        }
        x
    }

    /// The benchmark's controller parameters: `dt = 0.02`, `lambda = 100`, rotor-speed
    /// noise `Sigma_u = (10 rpm)^2 I` (natural variance, `nu = 1`: about 70 rpm per step at
    /// `dt = 0.02`), rotor commands within 0..8000 rpm. The paper gives none of these.
    pub fn benchmark_params(&self, rollouts: usize) -> MppiParams<f32, 4> {
        let mut p = MppiParams::isotropic(100.0, 1.0, 0.02, rollouts, 10.0);
        let h = self.hover_rpm();
        p.u_min = SVector::<f32, 4>::repeat(-h);
        p.u_max = SVector::<f32, 4>::repeat(8000.0 - h);
        p.seed = 1;
        p
    }

    /// Squared distance from `(x, y)` to the nearest tree axis.
    #[inline(always)]
    fn nearest_sq(&self, x: f32, y: f32) -> f32 {
        let mut best = f32::INFINITY;
        for t in &self.trees {
            let (dx, dy) = (x - t[0], y - t[1]);
            let d = dx * dx + dy * dy;
            best = if d < best { d } else { best };
        }
        best
    }
}

impl BenchQuadrotor {
    /// [`nearest_sq`](Self::nearest_sq) of every lane: trees outside, lanes inside, so the
    /// inner loop vectorises across rollouts.
    #[inline(always)]
    fn nearest_sq_lanes<A: Arith, const L: usize>(&self, x: &[f32; L], y: &[f32; L]) -> [f32; L] {
        let mut best = [f32::INFINITY; L];
        for t in &self.trees {
            for ((b, px), py) in best.iter_mut().zip(x).zip(y) {
                let (dx, dy) = (px - t[0], py - t[1]);
                let d = A::madd(dx, dx, dy * dy);
                *b = if d < *b { d } else { *b };
            }
        }
        best
    }
}

impl<T: Real> Dynamics<T, 16, 4> for BenchQuadrotor {
    const ACTUATED_START: usize = 12;

    fn drift(&self, x: &SVector<T, 16>, _t: T) -> SVector<T, 16> {
        let k = |v: f32| T::c(v.into());
        let (sph, cph) = (x[6].sin(), x[6].cos());
        let (sth, cth) = (x[7].sin(), x[7].cos());
        let (sps, cps) = (x[8].sin(), x[8].cos());
        let (p, q, r) = (x[9], x[10], x[11]);
        let f: [T; 4] = core::array::from_fn(|i| k(self.k_force) * x[12 + i] * x[12 + i]);
        let m: [T; 4] = core::array::from_fn(|i| k(self.k_moment) * x[12 + i] * x[12 + i]);
        let thrust = (f[0] + f[1] + f[2] + f[3]) * (T::one() / k(self.mass));
        let [ix, iy, iz] = self.inertia.map(k);
        let [jx, jy, jz] = [T::one() / ix, T::one() / iy, T::one() / iz];
        let mut d = SVector::<T, 16>::zeros();
        d[0] = x[3];
        d[1] = x[4];
        d[2] = x[5];
        d[3] = (cps * sth + cth * sph * sps) * thrust;
        d[4] = (sps * sth - cps * cth * sph) * thrust;
        d[5] = cph * cth * thrust - k(self.gravity);
        let psi_dot = (r * cth - p * sth) / cph;
        d[6] = p * cth + r * sth;
        d[7] = q - sph * psi_dot;
        d[8] = psi_dot;
        let l = k(self.arm);
        d[9] = (l * (f[1] - f[3]) - (q * iz * r - r * iy * q)) * jx;
        d[10] = (l * (f[2] - f[0]) - (r * ix * p - p * iz * r)) * jy;
        d[11] = ((m[0] - m[1] + m[2] - m[3]) - (p * iy * q - q * ix * p)) * jz;
        let km = k(self.motor_rate);
        let h = k(self.hover_rpm());
        for i in 12..16 {
            d[i] = km * (h - x[i]);
        }
        d
    }

    fn control_matrix(&self, _x: &SVector<T, 16>, _t: T) -> SMatrix<T, 16, 4> {
        let mut g = SMatrix::<T, 16, 4>::zeros();
        for i in 0..4 {
            g[(12 + i, i)] = T::c(self.motor_rate.into());
        }
        g
    }

    fn control_effect(&self, _x: &SVector<T, 16>, u: &SVector<T, 4>, _t: T) -> SVector<T, 16> {
        let mut e = SVector::<T, 16>::zeros();
        for i in 0..4 {
            e[12 + i] = T::c(self.motor_rate.into()) * u[i];
        }
        e
    }
}

impl<T: Real> Cost<T, 16> for BenchQuadrotor {
    fn running(&self, x: &SVector<T, 16>, _step: usize) -> T {
        let k = |v: f32| T::c(v.into());
        let [gx, gy, gz] = self.goal.map(k);
        let (ex, ey, ez) = (x[0] - gx, x[1] - gy, x[2] - gz);
        let v2 = x[3] * x[3] + x[4] * x[4] + x[5] * x[5];
        let d = k(self.nearest_sq(x[0].to_f64() as f32, x[1].to_f64() as f32)).sqrt()
            - k(self.tree_radius);
        let crash = if Cost::<T, 16>::terminated(self, x) {
            k(1000.0)
        } else {
            T::zero()
        };
        k(2.5) * (ex * ex + ey * ey)
            + k(150.0) * ez * ez
            + k(50.0) * x[8] * x[8]
            + v2
            + k(350.0) * (-d / k(12.0)).exp()
            + crash
    }

    fn terminated(&self, x: &SVector<T, 16>) -> bool {
        let d2 = T::c(
            self.nearest_sq(x[0].to_f64() as f32, x[1].to_f64() as f32)
                .into(),
        );
        let r = T::c(self.tree_radius.into());
        x[2] < T::zero() || d2 < r * r
    }
}

impl BenchQuadrotor {
    /// `2.5 (ex^2 + ey^2) + 150 ez^2 + 50 psi^2 + |v|^2` of Sec. VI.C's cost.
    #[inline(always)]
    fn goal_cost<A: Arith>(ex: f32, ey: f32, ez: f32, psi: f32, v2: f32) -> f32 {
        let q = A::madd(2.5 * ex, ex, A::madd(2.5 * ey, ey, v2));
        A::madd(150.0 * ez, ez, A::madd(50.0 * psi, psi, q))
    }
}

impl<const L: usize> BatchModel<16, 4, L> for BenchQuadrotor {
    const CAN_TERMINATE: bool = true;

    #[inline(always)]
    fn step<A: Arith>(&self, x: &mut [[f32; L]; 16], v: &[[f32; L]; 4], _t: f32, dt: f32) {
        let [ix, iy, iz] = self.inertia;
        let (kf, km_, mass, g, arm) = (
            self.k_force,
            self.k_moment,
            self.mass,
            self.gravity,
            self.arm,
        );
        let (rate, h) = (self.motor_rate, self.hover_rpm());
        // Reciprocals once: a multiply per lane instead of a division.
        let (jx, jy, jz, inv_mass) = (1.0 / ix, 1.0 / iy, 1.0 / iz, 1.0 / mass);
        for i in 0..L {
            let (sph, cph) = lanes::sin_cos::<A>(x[6][i]);
            let (sth, cth) = lanes::sin_cos::<A>(x[7][i]);
            let (sps, cps) = lanes::sin_cos::<A>(x[8][i]);
            let (p, q, r) = (x[9][i], x[10][i], x[11][i]);
            // Plain arrays, not `array::from_fn` (its closure is not inlined into the
            // engine's instruction-set wrapper).
            let w2 = [
                x[12][i] * x[12][i],
                x[13][i] * x[13][i],
                x[14][i] * x[14][i],
                x[15][i] * x[15][i],
            ];
            let f = [kf * w2[0], kf * w2[1], kf * w2[2], kf * w2[3]];
            let m = [km_ * w2[0], km_ * w2[1], km_ * w2[2], km_ * w2[3]];
            let thrust = (f[0] + f[1] + f[2] + f[3]) * inv_mass;
            let psi_dot = (r * cth - p * sth) / cph;
            let d = [
                x[3][i],
                x[4][i],
                x[5][i],
                A::madd(cps, sth, cth * sph * sps) * thrust,
                A::madd(sps, sth, -(cps * cth * sph)) * thrust,
                A::madd(cph * cth, thrust, -g),
                p * cth + r * sth,
                q - sph * psi_dot,
                psi_dot,
                (arm * (f[1] - f[3]) - (q * iz * r - r * iy * q)) * jx,
                (arm * (f[2] - f[0]) - (r * ix * p - p * iz * r)) * jy,
                ((m[0] - m[1] + m[2] - m[3]) - (p * iy * q - q * ix * p)) * jz,
            ];
            for (xj, dj) in x.iter_mut().zip(d) {
                xj[i] = A::madd(dj, dt, xj[i]);
            }
            for j in 0..4 {
                let o = x[12 + j][i];
                x[12 + j][i] = A::madd(rate * dt, (h - o) + v[j][i], o);
            }
        }
    }

    #[inline(always)]
    fn running<A: Arith>(&self, x: &[[f32; L]; 16], _step: usize) -> [f32; L] {
        let [gx, gy, gz] = self.goal;
        let r = self.tree_radius;
        let near = self.nearest_sq_lanes::<A, L>(&x[0], &x[1]);
        let mut q = [0.0; L];
        for (i, q) in q.iter_mut().enumerate() {
            let (ex, ey, ez) = (x[0][i] - gx, x[1][i] - gy, x[2][i] - gz);
            let v2 = A::madd(
                x[5][i],
                x[5][i],
                A::madd(x[4][i], x[4][i], x[3][i] * x[3][i]),
            );
            let d2 = near[i];
            let d = d2.sqrt() - r;
            let crash = x[2][i] < 0.0 || d2 < r * r;
            *q = Self::goal_cost::<A>(ex, ey, ez, x[8][i], v2)
                + 350.0 * lanes::exp::<A>(-d / 12.0)
                + if crash { 1000.0 } else { 0.0 };
        }
        q
    }

    /// One tree search for both (the engine asks for both after every step).
    #[inline(always)]
    fn running_and_terminated<A: Arith>(
        &self,
        x: &[[f32; L]; 16],
        _step: usize,
    ) -> ([f32; L], [bool; L]) {
        let [gx, gy, gz] = self.goal;
        let r = self.tree_radius;
        let near = self.nearest_sq_lanes::<A, L>(&x[0], &x[1]);
        let mut q = [0.0; L];
        let mut crashed = [false; L];
        for (i, (q, c)) in q.iter_mut().zip(crashed.iter_mut()).enumerate() {
            let (ex, ey, ez) = (x[0][i] - gx, x[1][i] - gy, x[2][i] - gz);
            let v2 = A::madd(
                x[5][i],
                x[5][i],
                A::madd(x[4][i], x[4][i], x[3][i] * x[3][i]),
            );
            let d2 = near[i];
            let d = d2.sqrt() - r;
            *c = x[2][i] < 0.0 || d2 < r * r;
            *q = Self::goal_cost::<A>(ex, ey, ez, x[8][i], v2)
                + 350.0 * lanes::exp::<A>(-d / 12.0)
                + if *c { 1000.0 } else { 0.0 };
        }
        (q, crashed)
    }

    #[inline(always)]
    fn terminated<A: Arith>(&self, x: &[[f32; L]; 16]) -> [bool; L] {
        let r2 = self.tree_radius * self.tree_radius;
        let near = self.nearest_sq_lanes::<A, L>(&x[0], &x[1]);
        let mut out = [false; L];
        for (i, o) in out.iter_mut().enumerate() {
            *o = x[2][i] < 0.0 || near[i] < r2;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mppi_host_gpu::cpu::lanes::Fused;

    #[test]
    fn hover_is_an_equilibrium_and_about_3170_rpm() {
        let q = BenchQuadrotor::benchmark();
        let h = q.hover_rpm();
        assert!((h - 3168.0).abs() < 5.0, "{h}");
        let x = q.hover_state();
        let d = Dynamics::<f64, 16, 4>::drift(&q, &x.cast::<f64>(), 0.0);
        assert!(d.norm() < 1e-3, "{d}");
    }

    #[test]
    fn euler_rates_invert_the_body_rate_map() {
        let q = BenchQuadrotor::benchmark();
        let mut x = q.hover_state().cast::<f64>();
        let (ph, th) = (0.3, -0.2);
        x[6] = ph;
        x[7] = th;
        x[9] = 0.5;
        x[10] = -0.4;
        x[11] = 0.7;
        let d = Dynamics::<f64, 16, 4>::drift(&q, &x, 0.0);
        let (phd, thd, psd) = (d[6], d[7], d[8]);
        // W(Phi) Phi_dot must give back (p, q, r).
        let p = th.cos() * phd - ph.cos() * th.sin() * psd;
        let qq = thd + ph.sin() * psd;
        let r = th.sin() * phd + ph.cos() * th.cos() * psd;
        assert!((p - 0.5).abs() < 1e-12 && (qq + 0.4).abs() < 1e-12 && (r - 0.7).abs() < 1e-12);
    }

    #[test]
    fn fused_cost_and_crash_equal_the_separate_ones() {
        let q = BenchQuadrotor::benchmark();
        let mut x = [[0.0f32; 8]; 16];
        for (j, xj) in x.iter_mut().enumerate() {
            for (l, v) in xj.iter_mut().enumerate() {
                *v = ((j * 8 + l) as f32 * 0.77).sin() * 3.0 + if j == 0 { 4.0 } else { 0.0 };
            }
        }
        x[0][3] = q.trees[0][0];
        x[1][3] = q.trees[0][1];
        let (c, t) = BatchModel::<16, 4, 8>::running_and_terminated::<Fused>(&q, &x, 0);
        assert_eq!(c, BatchModel::<16, 4, 8>::running::<Fused>(&q, &x, 0));
        assert_eq!(t, BatchModel::<16, 4, 8>::terminated::<Fused>(&q, &x));
        assert!(t[3]);
    }

    #[test]
    fn ground_and_trees_are_crashes() {
        let q = BenchQuadrotor::benchmark();
        let mut x = q.hover_state();
        assert!(!Cost::<f32, 16>::terminated(&q, &x));
        x[2] = -0.1;
        assert!(Cost::<f32, 16>::terminated(&q, &x));
        x[2] = 1.0;
        x[0] = q.trees[0][0];
        x[1] = q.trees[0][1] + 0.1;
        assert!(Cost::<f32, 16>::terminated(&q, &x));
    }
}
