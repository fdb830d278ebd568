//! Exact derivatives for the paper's models and costs: their `f64` parameters are converted to
//! the dual scalars ([`Rescale`]) and the models run unchanged.

use mppi_core::Real;
use nalgebra::Vector3;

use super::derivs::{Rescale, rescaled_cost, rescaled_dynamics};
use crate::costs::racecar::RaceTrackCost;
use crate::models::quadrotor::{QUAD_NU, QUAD_NX, Quadrotor};
use crate::models::racecar::RaceCar;

impl Rescale for RaceCar<f64> {
    type As<S: Real> = RaceCar<S>;
    fn rescale<S: Real>(&self) -> RaceCar<S> {
        RaceCar {
            mass: S::c(self.mass),
            yaw_inertia: S::c(self.yaw_inertia),
            front_axle: S::c(self.front_axle),
            rear_axle: S::c(self.rear_axle),
            cornering_stiffness: S::c(self.cornering_stiffness),
            friction: S::c(self.friction),
            steer_gain: S::c(self.steer_gain),
            force_gain: S::c(self.force_gain),
            min_speed: S::c(self.min_speed),
            gravity: S::c(self.gravity),
        }
    }
}
rescaled_dynamics!(RaceCar, 8, 2);

impl Rescale for Quadrotor<f64> {
    type As<S: Real> = Quadrotor<S>;
    fn rescale<S: Real>(&self) -> Quadrotor<S> {
        Quadrotor {
            mass: S::c(self.mass),
            arm_length: S::c(self.arm_length),
            inertia: Vector3::new(
                S::c(self.inertia.x),
                S::c(self.inertia.y),
                S::c(self.inertia.z),
            ),
            motor_gain: S::c(self.motor_gain),
            thrust_constant: S::c(self.thrust_constant),
            moment_constant: S::c(self.moment_constant),
            gravity: S::c(self.gravity),
            control_offset: S::c(self.control_offset),
        }
    }
}
rescaled_dynamics!(Quadrotor, QUAD_NX, QUAD_NU);

impl Rescale for RaceTrackCost<f64> {
    type As<S: Real> = RaceTrackCost<S>;
    fn rescale<S: Real>(&self) -> RaceTrackCost<S> {
        RaceTrackCost {
            semi_axis_x: S::c(self.semi_axis_x),
            semi_axis_y: S::c(self.semi_axis_y),
            track: S::c(self.track),
            target_speed: S::c(self.target_speed),
            speed: S::c(self.speed),
        }
    }
}
rescaled_cost!(RaceTrackCost, 8);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddp::derivs::{DiffCost, DiffDynamics, central_jacobian, relative_gap};
    use mppi_core::{Cost, Dynamics};
    use nalgebra::SVector;

    #[test]
    fn race_car_jacobians_match_central_differences_gripping_and_sliding() {
        let car = RaceCar::<f64>::default();
        let u = SVector::<f64, 2>::new(0.2, 15.0);
        // Gripping (small slip) and sliding (front slip past the Fiala limit) states.
        for x in [
            SVector::<f64, 8>::from([1.0, -5.0, 0.3, 6.0, 0.2, 0.4, 0.05, 10.0]),
            SVector::<f64, 8>::from([1.0, -5.0, 0.3, 6.0, -1.5, 2.5, 0.45, 30.0]),
        ] {
            let lin = car.linearize(&x, &u, 0.0, 0.02);
            let fa = central_jacobian(|x| car.step(x, &u, 0.0, 0.02), &x, 1e-6);
            let fb = central_jacobian(|u| car.step(&x, u, 0.0, 0.02), &u, 1e-6);
            assert!(
                relative_gap(&lin.a, &fa) < 1e-7,
                "A gap {}",
                relative_gap(&lin.a, &fa)
            );
            assert!(
                relative_gap(&lin.b, &fb) < 1e-7,
                "B gap {}",
                relative_gap(&lin.b, &fb)
            );
            assert!((lin.a - nalgebra::SMatrix::<f64, 8, 8>::identity()).amax() > 1e-3);
        }
    }

    #[test]
    fn quadrotor_jacobians_match_central_differences() {
        for q in [
            Quadrotor::<f64>::default(),
            Quadrotor::<f64>::default().hover_relative(),
        ] {
            quadrotor_case(q);
        }
    }

    fn quadrotor_case(q: Quadrotor<f64>) {
        let mut x = q.hover_state(1.0, 2.0, 3.0);
        let perturb = [
            0.0, 0.0, 0.0, 1.0, -0.5, 0.2, 0.2, -0.15, 0.4, 0.5, -0.3, 0.2, 40.0, -30.0, 20.0, 10.0,
        ];
        for (xi, p) in x.iter_mut().zip(perturb) {
            *xi += p;
        }
        let u = q.hover_control() + SVector::<f64, 4>::new(50.0, -20.0, 10.0, 0.0);
        let lin = q.linearize(&x, &u, 0.0, 0.02);
        // Rotor speeds are ~3000 rpm: a relative step keeps the difference quotient accurate.
        let fa = central_jacobian(|x| q.step(x, &u, 0.0, 0.02), &x, 1e-5);
        let fb = central_jacobian(|u| q.step(&x, u, 0.0, 0.02), &u, 1e-3);
        assert!(
            relative_gap(&lin.a, &fa) < 1e-7,
            "A gap {}",
            relative_gap(&lin.a, &fa)
        );
        assert!(
            relative_gap(&lin.b, &fb) < 1e-7,
            "B gap {}",
            relative_gap(&lin.b, &fb)
        );
        // Thrust couples rotor speed into vertical acceleration.
        assert!(lin.a[(5, 12)].abs() > 0.0);
    }

    /// The offset is part of the model: DDP linearises the hover-relative quadrotor exactly
    /// where it linearises the offset-free one at the shifted command.
    #[test]
    fn a_control_offset_linearises_as_the_shifted_command() {
        let raw = Quadrotor::<f64>::default();
        let rel = raw.hover_relative();
        let mut x = raw.hover_state(0.0, 1.0, 2.0);
        x[6] = 0.1;
        x[14] -= 25.0;
        let du = SVector::<f64, 4>::new(30.0, -10.0, 5.0, 0.0);
        let a = rel.linearize(&x, &du, 0.0, 0.02);
        let b = raw.linearize(&x, &du.add_scalar(raw.hover_rpm()), 0.0, 0.02);
        assert_eq!((a.next, a.a, a.b), (b.next, b.a, b.b));
        assert_eq!(a.next, rel.step(&x, &du, 0.0, 0.02));
        // Hover is the zero command.
        assert!(
            rel.vector_field(&rel.hover_state(0.0, 0.0, 2.0), &SVector::zeros(), 0.0)
                .amax()
                < 1e-9
        );
    }

    #[test]
    fn track_cost_gradient_and_hessian_match_central_differences() {
        let c = RaceTrackCost::<f64>::default();
        let x = SVector::<f64, 8>::from([10.0, -4.0, 0.3, 6.0, 0.2, 0.4, 0.05, 10.0]);
        let q = c.running_quadratic(&x, 0);
        let f = |x: &SVector<f64, 8>| SVector::<f64, 1>::new(c.running(x, 0));
        let g = central_jacobian(f, &x, 1e-6).transpose();
        let h = central_jacobian(|x| c.running_quadratic(x, 0).grad, &x, 1e-6);
        assert!((q.value - c.running(&x, 0)).abs() < 1e-12);
        assert!(relative_gap(&q.grad, &g) < 1e-8);
        assert!(relative_gap(&q.hess, &h) < 1e-7);
        assert!(q.hess[(0, 0)] > 0.0 && q.hess[(3, 3)] == 2.0);
    }
}
