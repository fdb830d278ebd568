//! The elliptical-track cost of Sec. VI.B.

use mppi_core::{Cost, Real};
use nalgebra::SVector;

/// `q(x) = 100 d^2 + (v_x - 7)^2` with `d = |(x / 13)^2 + (y / 6)^2 - 1|` (Sec. VI.B), per unit
/// time, for the [`RaceCar`](crate::models::racecar::RaceCar) state
/// `(x, y, psi, v_x, v_y, r, delta, F_x)`.
///
/// `d` is an algebraic (not Euclidean) distance from the ellipse with semi-axes 13 m and 6 m
/// centred at the origin; it is dimensionless. No terminal cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaceTrackCost<T> {
    /// Semi-axis along `x` \[m\] (13).
    pub semi_axis_x: T,
    /// Semi-axis along `y` \[m\] (6).
    pub semi_axis_y: T,
    /// Weight on `d^2` (100).
    pub track: T,
    /// Desired forward speed \[m/s\] (7).
    pub target_speed: T,
    /// Weight on `(v_x - target)^2` (1).
    pub speed: T,
}

impl<T: Real> Default for RaceTrackCost<T> {
    fn default() -> Self {
        Self {
            semi_axis_x: T::c(13.0),
            semi_axis_y: T::c(6.0),
            track: T::c(100.0),
            target_speed: T::c(7.0),
            speed: T::one(),
        }
    }
}

impl<T: Real> RaceTrackCost<T> {
    /// The track error `d = |(x / a)^2 + (y / b)^2 - 1|`.
    pub fn track_error(&self, x: T, y: T) -> T {
        let (u, v) = (x / self.semi_axis_x, y / self.semi_axis_y);
        (u * u + v * v - T::one()).abs()
    }
}

impl<T: Real> Cost<T, 8> for RaceTrackCost<T> {
    fn running(&self, x: &SVector<T, 8>, _step: usize) -> T {
        let d = self.track_error(x[0], x[1]);
        let e = x[3] - self.target_speed;
        self.track * d * d + self.speed * e * e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f64, y: f64, v: f64) -> SVector<f64, 8> {
        SVector::<f64, 8>::from([x, y, 0.0, v, 0.0, 0.0, 0.0, 0.0])
    }

    #[test]
    fn hand_computed_values() {
        let c = RaceTrackCost::<f64>::default();
        assert!(c.running(&car(13.0, 0.0, 7.0), 0).abs() < 1e-12);
        assert!(c.running(&car(0.0, -6.0, 7.0), 0).abs() < 1e-12);
        // Centre of the ellipse at rest: 100 * 1 + 49.
        assert!((c.running(&car(0.0, 0.0, 0.0), 0) - 149.0).abs() < 1e-12);
        // (26, 0) at 5 m/s: d = 4 - 1 = 3, so 900 + 4.
        assert!((c.running(&car(26.0, 0.0, 5.0), 0) - 904.0).abs() < 1e-9);
        // Only forward speed counts: lateral velocity is free.
        let mut x = car(13.0, 0.0, 7.0);
        x[4] = 3.0;
        assert!(c.running(&x, 0).abs() < 1e-12);
    }
}
