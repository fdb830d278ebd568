//! MPC-DDP's forest cost (Sec. VI.C): the MPPI cost without the crash indicator and with the
//! smooth obstacle term `2000 sum_i exp(-d_i^2 / 2)` over the trunks within `cutoff` instead of
//! `350 exp(-d / 12)` on the nearest one:
//!
//! ```text
//! q = 2.5 (p_x - g_x)^2 + 2.5 (p_y - g_y)^2 + 150 (p_z - g_z)^2 + 50 psi^2 + |v|^2
//!     + 2000 sum_{i: d_i < cutoff} exp(-d_i^2 / 2),     d_i = max(0, |p_xy - c_i(t)| - r_i)
//! ```
//!
//! The cost reads only `p`, `v` and `psi`, so its Hessian is taken in those 7 coordinates
//! (second-order duals 7 wide, not 16) and scattered into the 16-state Hessian. Which trunks
//! are "nearby" is decided on the real part; terms beyond the cutoff are below `3e-5`.

use mppi_core::{Cost, Real};
use nalgebra::{SVector, Vector3};
use num_dual::Dual2SVec64;

use super::Ad;
use super::derivs::{DiffCost, Quadratic, quadratic};
use crate::env::obstacles::{Cylinder, Rect};
use crate::models::quadrotor::QUAD_NX;

/// State indices the cost reads: position (0..3), velocity (3..6), yaw (8).
const USED: [usize; 7] = [0, 1, 2, 3, 4, 5, 8];

/// The DDP forest cost; every parameter is `f64`, so one value serves every scalar type.
#[derive(Clone, Debug, PartialEq)]
pub struct DdpForestCost {
    /// Goal position `(x, y, z)` \[m\].
    pub goal: [f64; 3],
    /// Weight on the horizontal goal error (2.5).
    pub horizontal: f64,
    /// Weight on the altitude error (150).
    pub altitude: f64,
    /// Weight on `psi^2` (50).
    pub yaw: f64,
    /// Weight on `|v|^2` (1).
    pub velocity: f64,
    /// Amplitude of each obstacle term (2000).
    pub obstacle: f64,
    /// Trunks whose surface is farther than this are left out \[m\] (6).
    pub cutoff: f64,
    /// The trunks (positions at time zero; moving ones reflect off `bounds`).
    pub trunks: Vec<Cylinder<f64>>,
    /// The walls moving trunks reflect off.
    pub bounds: Option<Rect<f64>>,
    /// Time of the plan's initial state \[s\] (set before every solve).
    pub start_time: f64,
    /// Plan step \[s\]: step `i`'s state is dated `start_time + (i + 1) dt`.
    pub dt: f64,
}

impl DdpForestCost {
    /// The paper's weights for `trunks`, heading for `goal`, at 50 Hz.
    pub fn new(goal: [f64; 3], trunks: Vec<Cylinder<f64>>, bounds: Option<Rect<f64>>) -> Self {
        Self {
            goal,
            horizontal: 2.5,
            altitude: 150.0,
            yaw: 50.0,
            velocity: 1.0,
            obstacle: 2000.0,
            cutoff: 6.0,
            trunks,
            bounds,
            start_time: 0.0,
            dt: 0.02,
        }
    }

    fn time_of(&self, step: usize) -> f64 {
        self.start_time + (step as f64 + 1.0) * self.dt
    }

    /// The cost at position `p`, velocity `v`, yaw `psi` and time `t`.
    pub fn value<S: Real>(&self, p: &Vector3<S>, v: &Vector3<S>, psi: S, t: f64) -> S {
        let g = Vector3::new(S::c(self.goal[0]), S::c(self.goal[1]), S::c(self.goal[2]));
        let e = p - g;
        let mut q = S::c(self.horizontal) * (e.x * e.x + e.y * e.y)
            + S::c(self.altitude) * e.z * e.z
            + S::c(self.yaw) * psi * psi
            + S::c(self.velocity) * v.norm_squared();
        let (px, py) = (p.x.to_f64(), p.y.to_f64());
        for c in &self.trunks {
            let (cx, cy) = c.position_at(t, self.bounds.as_ref());
            let d_real = ((px - cx).powi(2) + (py - cy).powi(2)).sqrt() - c.radius;
            if d_real >= self.cutoff {
                continue;
            }
            let (dx, dy) = (p.x - S::c(cx), p.y - S::c(cy));
            let d = ((dx * dx + dy * dy).sqrt() - S::c(c.radius)).max(S::zero());
            q += S::c(self.obstacle) * (-(d * d) * S::c(0.5)).exp();
        }
        q
    }
}

impl<T: Real> Cost<T, QUAD_NX> for DdpForestCost {
    fn running(&self, x: &SVector<T, QUAD_NX>, step: usize) -> T {
        let p = Vector3::new(x[0], x[1], x[2]);
        let v = Vector3::new(x[3], x[4], x[5]);
        self.value(&p, &v, x[8], self.time_of(step))
    }
}

impl DiffCost<QUAD_NX> for DdpForestCost {
    fn running_quadratic(&self, x: &SVector<f64, QUAD_NX>, step: usize) -> Quadratic<QUAD_NX> {
        let z: [Ad<Dual2SVec64<7>>; 7] =
            core::array::from_fn(|k| Ad(Dual2SVec64::<7>::from_re(x[USED[k]]).derivative(k)));
        let p = Vector3::new(z[0], z[1], z[2]);
        let v = Vector3::new(z[3], z[4], z[5]);
        let small = quadratic(self.value(&p, &v, z[6], self.time_of(step)));
        let mut out = Quadratic {
            value: small.value,
            grad: SVector::zeros(),
            hess: nalgebra::SMatrix::zeros(),
        };
        for (a, &ia) in USED.iter().enumerate() {
            out.grad[ia] = small.grad[a];
            for (b, &ib) in USED.iter().enumerate() {
                out.hess[(ia, ib)] = small.hess[(a, b)];
            }
        }
        out
    }

    fn terminal_quadratic(&self, _x: &SVector<f64, QUAD_NX>) -> Quadratic<QUAD_NX> {
        Quadratic {
            value: 0.0,
            grad: SVector::zeros(),
            hess: nalgebra::SMatrix::zeros(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddp::derivs::{central_jacobian, relative_gap};

    #[test]
    fn gradient_and_hessian_match_central_differences_near_trunks() {
        let trunks = vec![
            Cylinder::fixed(5.0, 0.5, 0.3),
            Cylinder::fixed(6.0, -1.2, 0.4),
            Cylinder::fixed(30.0, 0.0, 0.4),
        ];
        let c = DdpForestCost::new([40.0, 0.0, 2.0], trunks, None);
        let mut x = SVector::<f64, QUAD_NX>::zeros();
        let s = [4.2, -0.1, 1.7, 3.0, 0.5, -0.2, 0.0, 0.0, 0.3];
        x.as_mut_slice()[..9].copy_from_slice(&s);
        let q = c.running_quadratic(&x, 3);
        let f = |x: &SVector<f64, QUAD_NX>| {
            SVector::<f64, 1>::new(Cost::<f64, QUAD_NX>::running(&c, x, 3))
        };
        assert!((q.value - f(&x)[0]).abs() < 1e-9);
        let g = central_jacobian(f, &x, 1e-6).transpose();
        let h = central_jacobian(|x| c.running_quadratic(x, 3).grad, &x, 1e-6);
        assert!(
            relative_gap(&q.grad, &g) < 1e-8,
            "{}",
            relative_gap(&q.grad, &g)
        );
        assert!(
            relative_gap(&q.hess, &h) < 1e-7,
            "{}",
            relative_gap(&q.hess, &h)
        );
        // The obstacle term is active: value exceeds the quadratic part by hundreds.
        let far = DdpForestCost {
            trunks: vec![],
            ..c.clone()
        };
        assert!(q.value - Cost::<f64, QUAD_NX>::running(&far, &x, 3) > 100.0);
    }
}
