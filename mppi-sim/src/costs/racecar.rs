//! The elliptical-track cost of Sec. VI.B.

use mppi_core::plant::Parameters;
use mppi_core::{Cost, Real};

use crate::models::race_lap::{self, RaceLapParams, RaceLapParamsOf};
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
    /// [`RaceLapParams`]'s defaults, their one source.
    fn default() -> Self {
        Self::from_params(&RaceLapParams::default())
    }
}

impl<T: Real> RaceTrackCost<T> {
    /// The track part of `p`.
    pub fn from_params(p: &RaceLapParams) -> Self {
        Self {
            semi_axis_x: T::c(p.semi_axis_x),
            semi_axis_y: T::c(p.semi_axis_y),
            track: T::c(p.w_track),
            target_speed: T::c(p.target_speed),
            speed: T::c(p.w_speed),
        }
    }

    /// The plant's parameters with this cost's values (the model's are the defaults; the cost
    /// does not read them).
    fn lifted(&self) -> RaceLapParamsOf<T> {
        let mut p = RaceLapParams::default().lift(|_, v| T::c(v));
        p.semi_axis_x = self.semi_axis_x;
        p.semi_axis_y = self.semi_axis_y;
        p.w_track = self.track;
        p.target_speed = self.target_speed;
        p.w_speed = self.speed;
        p
    }

    /// The track error `d = |(x / a)^2 + (y / b)^2 - 1|`.
    pub fn track_error(&self, x: T, y: T) -> T {
        race_lap::track_error(&self.lifted(), x, y)
    }
}

impl<T: Real> Cost<T, 8> for RaceTrackCost<T> {
    fn running(&self, x: &SVector<T, 8>, _step: usize) -> T {
        let [c] = x.data.0;
        race_lap::track_cost(&self.lifted(), &c)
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
