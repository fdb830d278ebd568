//! The race car of Sec. VI.B and Appendix D: a single-track ("bicycle") model with the Fiala
//! brush lateral tire model of the cited thesis (Hindiyeh 2013, ch. 2), driven through
//! first-order steering and drive-force lags.
//!
//! State `x = (x, y, psi, v_x, v_y, r, delta, F_x)` in \[m, m, rad, m/s, m/s, rad/s, rad, N\]:
//! world position, heading, body-frame longitudinal and lateral velocity, yaw rate, steering
//! angle, rear-wheel drive force. Control `u = (delta_des, F_x_des)` in \[rad, N\].
//! Only the two actuator states are directly actuated: `x^(c) = (delta, F_x)`,
//! [`ACTUATED_START`](Dynamics::ACTUATED_START) `= 6`, `G = [0; diag(k_delta, k_F)]`.
//!
//! ```text
//! x_dot     = v_x cos(psi) - v_y sin(psi)          y_dot = v_x sin(psi) + v_y cos(psi)
//! psi_dot   = r
//! v_x_dot   = (F_x - F_yF sin(delta)) / M + r v_y                 (printed: + r v_x beta)
//! v_y_dot   = (F_yF cos(delta) + F_yR) / M - r v_x
//! r_dot     = (a F_yF cos(delta) - b F_yR) / I_z
//! delta_dot = k_delta (delta_des - delta)        F_x_dot = k_F (F_x_des - F_x)
//! alpha_F   = atan(beta + a r / v_x) - delta     alpha_R = atan(beta - b r / v_x)
//! beta      = v_y / v_x
//! ```
//!
//! Where this departs from the printed Appendix D, and why (design note, erratum 4):
//! - The lags are `10 (des - actual)`; the printed `10 (actual - des)` is unstable.
//! - The printed model integrates both the sideslip `beta` and `v_y`, which encode the same
//!   quantity; integrated separately they drift apart. We keep `v_y` and use
//!   `beta = v_y / v_x`, the value for which the printed slip angles are the exact kinematic
//!   ones and `r v_x beta = r v_y`.
//! - The lateral and yaw equations keep `cos(delta)` on the front force (the printed ones use the
//!   small-steer `cos(delta) = 1` while the `v_x` equation keeps `sin(delta)`).
//! - The printed tire-force case split and `xi`, `gamma` (Eq. D1) are garbled; the forces follow
//!   Hindiyeh's Fiala model, see [`fiala_lateral_force`].
//! - The rear tire cannot transmit more than `mu F_zR`: the drive force entering `v_x_dot` is
//!   clipped to `[-mu F_zR, mu F_zR]`, and the rear lateral capacity is derated by it (`xi`).
//! - Slip angles and `beta` divide by `max(v_x, min_speed)` (default 0.5 m/s) so that standing
//!   still or reversing gives finite forces; the model is meant for forward driving.

use mppi_core::{Dynamics, Real};
use nalgebra::{SMatrix, SVector};

use super::race_lap::{self, RaceLapParams, RaceLapParamsOf};

/// Fiala brush-model lateral force of one (lumped) axle, Hindiyeh (2013), Eq. 2.5-2.7 \[N\].
///
/// With `t = tan(alpha)`, the friction limit `F_max = xi mu F_z` and the full-slide slip
/// `tan(alpha_sl) = 3 F_max / C`:
///
/// ```text
/// F_y = -C t + C^2 / (3 F_max) |t| t - C^3 / (27 F_max^2) t^3      if |t| < tan(alpha_sl)
/// F_y = -F_max sign(alpha)                                        otherwise
/// ```
///
/// `alpha` is the slip angle \[rad\], `cornering_stiffness` `C` \[N/rad\], `friction` `mu`,
/// `normal_load` `F_z` \[N\], `derating` `xi` in `(0, 1]` (the share of the friction circle
/// left by the longitudinal force). The force is continuous at `alpha_sl` and has slope `-C` at
/// `alpha = 0`. A non-positive `F_max` gives zero force.
pub fn fiala_lateral_force<T: Real>(
    alpha: T,
    cornering_stiffness: T,
    friction: T,
    normal_load: T,
    derating: T,
) -> T {
    race_lap::fiala(alpha, cornering_stiffness, friction, normal_load, derating)
}

/// The Appendix D bicycle model with a 1:5-scale rally car's parameters (see [`Default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaceCar<T> {
    /// Vehicle mass `M` \[kg\].
    pub mass: T,
    /// Yaw moment of inertia `I_z` \[kg m^2\].
    pub yaw_inertia: T,
    /// Distance from the centre of mass to the front axle `a` \[m\].
    pub front_axle: T,
    /// Distance from the centre of mass to the rear axle `b` \[m\].
    pub rear_axle: T,
    /// Cornering stiffness `C` of each lumped axle \[N/rad\] (Appendix D: 1200).
    pub cornering_stiffness: T,
    /// Tire-road friction coefficient `mu` (Appendix D: 0.55).
    pub friction: T,
    /// Steering lag gain `k_delta` \[1/s\] (Appendix D: 10).
    pub steer_gain: T,
    /// Drive-force lag gain `k_F` \[1/s\] (Appendix D: 10).
    pub force_gain: T,
    /// Floor on `v_x` in the slip-angle denominators \[m/s\].
    pub min_speed: T,
    /// Gravitational acceleration \[m/s^2\].
    pub gravity: T,
}

impl<T: Real> Default for RaceCar<T> {
    /// A 1:5-scale rally car of the AutoRally class the paper's group raced: `M = 21.7 kg`,
    /// wheelbase `0.6 m` with the centre of mass midway (`a = b = 0.3 m`), so the static load is
    /// `F_z = M g b / (a + b) = 106.4 N` per axle, and `I_z = 1.1 kg m^2` (radius of gyration
    /// 0.225 m, between a uniform 0.6 m x 0.3 m chassis plate, 0.81 kg m^2, and a uniform
    /// 0.9 m x 0.4 m body, 1.75 kg m^2). `C = 1200 N/rad`, `mu = 0.55` are Appendix D's. The
    /// values are [`RaceLapParams`]'s defaults, their one source.
    fn default() -> Self {
        Self::from_params(&RaceLapParams::default())
    }
}

impl<T: Real> RaceCar<T> {
    /// The model part of `p`.
    pub fn from_params(p: &RaceLapParams) -> Self {
        Self {
            mass: T::c(p.mass),
            yaw_inertia: T::c(p.yaw_inertia),
            front_axle: T::c(p.front_axle),
            rear_axle: T::c(p.rear_axle),
            cornering_stiffness: T::c(p.cornering_stiffness),
            friction: T::c(p.friction),
            steer_gain: T::c(p.steer_gain),
            force_gain: T::c(p.force_gain),
            min_speed: T::c(p.min_speed),
            gravity: T::c(p.gravity),
        }
    }

    /// The plant's parameters with this model's values (the track's and the steering limit's
    /// are the defaults; the dynamics do not read them).
    fn lifted(&self) -> RaceLapParamsOf<T> {
        let d = RaceLapParams::default();
        RaceLapParamsOf {
            mass: self.mass,
            yaw_inertia: self.yaw_inertia,
            front_axle: self.front_axle,
            rear_axle: self.rear_axle,
            cornering_stiffness: self.cornering_stiffness,
            friction: self.friction,
            steer_gain: self.steer_gain,
            force_gain: self.force_gain,
            min_speed: self.min_speed,
            gravity: self.gravity,
            semi_axis_x: T::c(d.semi_axis_x),
            semi_axis_y: T::c(d.semi_axis_y),
            w_track: T::c(d.w_track),
            target_speed: T::c(d.target_speed),
            w_speed: T::c(d.w_speed),
            steer_limit: T::c(d.steer_limit),
        }
    }

    /// Static normal load on the front axle `F_zF = M g b / (a + b)` \[N\].
    pub fn front_load(&self) -> T {
        race_lap::axle_loads(&self.lifted()).0
    }

    /// Static normal load on the rear axle `F_zR = M g a / (a + b)` \[N\].
    pub fn rear_load(&self) -> T {
        race_lap::axle_loads(&self.lifted()).1
    }

    /// Front and rear slip angles `(alpha_F, alpha_R)` \[rad\] at state `x`.
    pub fn slip_angles(&self, x: &SVector<T, 8>) -> (T, T) {
        race_lap::slip_angles(&self.lifted(), &column(x))
    }

    /// Lateral tire forces `(F_yF, F_yR)` and the transmitted drive force \[N\] at state `x`.
    pub fn tire_forces(&self, x: &SVector<T, 8>) -> (T, T, T) {
        race_lap::tire_forces(&self.lifted(), &column(x))
    }
}

fn column<T: Real>(x: &SVector<T, 8>) -> [T; 8] {
    let [c] = x.data.0;
    c
}

impl<T: Real> Dynamics<T, 8, 2> for RaceCar<T> {
    const ACTUATED_START: usize = 6;

    fn drift(&self, x: &SVector<T, 8>, _t: T) -> SVector<T, 8> {
        SVector::<T, 8>::from(race_lap::drift(&self.lifted(), &column(x)))
    }

    fn control_matrix(&self, _x: &SVector<T, 8>, _t: T) -> SMatrix<T, 8, 2> {
        let mut g = SMatrix::<T, 8, 2>::zeros();
        if let Some(e) = g.get_mut((6, 0)) {
            *e = self.steer_gain;
        }
        if let Some(e) = g.get_mut((7, 1)) {
            *e = self.force_gain;
        }
        g
    }

    fn control_effect(&self, _x: &SVector<T, 8>, u: &SVector<T, 2>, _t: T) -> SVector<T, 8> {
        let mut e = SVector::<T, 8>::zeros();
        e[6] = self.steer_gain * u.x;
        e[7] = self.force_gain * u.y;
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4;
    use crate::models::GRAVITY;

    fn straight(v: f64) -> SVector<f64, 8> {
        SVector::<f64, 8>::from([1.0, 2.0, 0.4, v, 0.0, 0.0, 0.0, 0.0])
    }

    #[test]
    fn straight_at_constant_speed_with_zero_drive_force_is_steady() {
        let car = RaceCar::<f64>::default();
        let x = straight(7.0);
        let dx = car.vector_field(&x, &SVector::<f64, 2>::zeros(), 0.0);
        assert!((dx[0] - 7.0 * 0.4f64.cos()).abs() < 1e-12);
        assert!((dx[1] - 7.0 * 0.4f64.sin()).abs() < 1e-12);
        for i in 2..8 {
            assert!(dx[i].abs() < 1e-12, "component {i}: {}", dx[i]);
        }
    }

    #[test]
    fn static_loads_sum_to_the_weight() {
        let car = RaceCar::<f64>::default();
        assert!((car.front_load() + car.rear_load() - 21.7 * GRAVITY).abs() < 1e-9);
        assert!((car.front_load() - 106.4385).abs() < 1e-3);
    }

    #[test]
    fn fiala_is_linear_for_small_slip_and_continuous_at_full_slide() {
        let (c, mu, fz): (f64, f64, f64) = (1200.0, 0.55, 106.4);
        let a = 1e-5;
        let slope = (fiala_lateral_force(a, c, mu, fz, 1.0)
            - fiala_lateral_force(-a, c, mu, fz, 1.0))
            / (2.0 * a);
        assert!((slope + c).abs() < 1e-3 * c, "slope {slope}");
        let alpha_sl = (3.0 * mu * fz / c).atan();
        let below = fiala_lateral_force(alpha_sl - 1e-9, c, mu, fz, 1.0);
        let above = fiala_lateral_force(alpha_sl + 1e-9, c, mu, fz, 1.0);
        assert!((below - above).abs() < 1e-4, "{below} vs {above}");
        assert!((above + mu * fz).abs() < 1e-9);
        // Odd in alpha, saturated at the friction limit, monotone up to the slide.
        assert!(
            (fiala_lateral_force(0.05, c, mu, fz, 1.0)
                + fiala_lateral_force(-0.05, c, mu, fz, 1.0))
            .abs()
                < 1e-12
        );
        assert!((fiala_lateral_force(0.5, c, mu, fz, 0.5) - (-0.5 * mu * fz)).abs() < 1e-12);
        let mut prev = 0.0;
        for i in 1..100 {
            let f = fiala_lateral_force(alpha_sl * f64::from(i) / 100.0, c, mu, fz, 1.0);
            assert!(f < prev);
            prev = f;
        }
        assert_eq!(fiala_lateral_force(0.1, c, mu, 0.0, 1.0), 0.0);
    }

    #[test]
    fn neutral_steer_car_turns_at_the_kinematic_yaw_rate() {
        // a = b, equal loads and stiffness: understeer gradient zero, so r = v delta / (a + b).
        let car = RaceCar::<f64>::default();
        let delta = 0.01;
        let u = SVector::<f64, 2>::new(delta, 0.0);
        let mut x = straight(3.0);
        x[6] = delta;
        for i in 0..300 {
            x = rk4(&car, &x, &u, f64::from(i) * 0.01, 0.01, 4);
        }
        let expected = x[3] * delta / 0.6;
        assert!(
            (x[5] - expected).abs() < 0.02 * expected,
            "r {} vs {}",
            x[5],
            expected
        );
    }

    #[test]
    fn steering_left_yaws_left_and_mirrors_right() {
        let car = RaceCar::<f64>::default();
        let mut left = straight(5.0);
        left[6] = 0.1;
        let mut right = left;
        right[6] = -0.1;
        let dl = car.drift(&left, 0.0);
        let dr = car.drift(&right, 0.0);
        assert!(dl[5] > 0.0 && dl[4] > 0.0);
        assert!((dl[5] + dr[5]).abs() < 1e-12 && (dl[4] + dr[4]).abs() < 1e-12);
        assert!((dl[3] - dr[3]).abs() < 1e-12);
    }

    #[test]
    fn drive_force_is_limited_by_rear_friction() {
        let car = RaceCar::<f64>::default();
        let mut x = straight(5.0);
        x[7] = 1e4;
        let dx = car.drift(&x, 0.0);
        assert!((dx[3] - 0.55 * car.rear_load() / 21.7).abs() < 1e-9);
        // The force state itself still lags towards its command.
        assert!((dx[7] + 10.0 * 1e4).abs() < 1e-6);
    }

    #[test]
    fn standing_still_and_reversing_stay_finite() {
        let car = RaceCar::<f64>::default();
        for v in [0.0, -1.0, 1e-12] {
            let mut x = straight(v);
            x[4] = 0.3;
            x[5] = 2.0;
            x[6] = 0.4;
            x[7] = 80.0;
            let dx = car.vector_field(&x, &SVector::<f64, 2>::new(0.2, 10.0), 0.0);
            assert!(dx.iter().all(|d| d.is_finite()), "v {v}: {dx}");
        }
    }

    #[test]
    fn control_effect_matches_the_matrix_and_g_is_zero_above_actuated_start() {
        let car = RaceCar::<f64>::default();
        let x = straight(4.0);
        let u = SVector::<f64, 2>::new(0.3, -20.0);
        let g = car.control_matrix(&x, 0.0);
        assert!((g * u - car.control_effect(&x, &u, 0.0)).norm() < 1e-12);
        for r in 0..6 {
            assert_eq!(g.row(r).norm(), 0.0);
        }
        let z = SVector::<f64, 2>::zeros();
        let u2 = SVector::<f64, 2>::new(-0.1, 5.0);
        let lhs = car.step(&x, &(u + u2), 0.0, 0.02);
        let rhs = car.step(&x, &u, 0.0, 0.02) + car.step(&x, &u2, 0.0, 0.02)
            - car.step(&x, &z, 0.0, 0.02);
        assert!((lhs - rhs).norm() < 1e-12);
    }

    #[test]
    fn f32_agrees_with_f64() {
        let x64 = SVector::<f64, 8>::from([1.0, -2.0, 0.3, 6.0, 0.4, 0.8, 0.12, 15.0]);
        let x32 = x64.map(|v| v as f32);
        let d64 = RaceCar::<f64>::default().drift(&x64, 0.0);
        let d32 = RaceCar::<f32>::default().drift(&x32, 0.0);
        for i in 0..8 {
            assert!(
                (f64::from(d32[i]) - d64[i]).abs() < 1e-4 * d64[i].abs().max(1.0),
                "{i}"
            );
        }
    }
}
