//! Teams of `M` identical quadrotors as one system (Sec. IV and VI.D): 3 vehicles give 48 states
//! and 12 controls, 9 vehicles 144 states and 36 controls. The vehicles are coupled only through
//! the cost ([`crate::costs::team`]); the dynamics are `M` independent copies of
//! [`Quadrotor`].
//!
//! # Layout
//!
//! Eq. (2) needs the directly actuated states in one trailing block `x^(c)`, so the stacked state
//! is *partitioned*, not interleaved:
//!
//! ```text
//! x = ( body_0, body_1, .., body_{M-1},  rotors_0, rotors_1, .., rotors_{M-1} )
//!       `-- 12 M: (r, r_dot, Phi, omega) --'  `-- 4 M: Omega, rpm --'
//! u = ( Omega_des_0, .., Omega_des_{M-1} )       (4 M, rpm)
//! ```
//!
//! Vehicle `i`'s 16-state vector in the single-quadrotor layout is
//! `(x[12 i .. 12 i + 12], x[12 M + 4 i .. 12 M + 4 i + 4])` ([`Team::vehicle`]).
//! [`ACTUATED_START`](Dynamics::ACTUATED_START) is `12 M` and
//! `G = [0; k_m I_{4M}]`: block-diagonal with one `k_m I_4` block per vehicle, so the per-agent
//! update of Eq. (42) is the update restricted to each vehicle's 4 controls.
//!
//! Stable Rust cannot write `16 * M` in a const-generic position, so [`Team`] takes `NX` and `NU`
//! as well and [`Team::new`] checks `NX = 16 M`, `NU = 4 M`. Use the aliases [`QuadTeam3`] and
//! [`QuadTeam9`].

use core::fmt;

use mppi_core::{Dynamics, Real};
use nalgebra::{SMatrix, SVector};

use super::quadrotor::{QUAD_NU, QUAD_NX, Quadrotor};

/// Body (non-rotor) states per vehicle: position, velocity, Euler angles, body rates.
pub const BODY_NX: usize = 12;

/// `NX != 16 M` or `NU != 4 M` for a [`Team`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct TeamSizeError {
    /// Number of vehicles `M`.
    pub vehicles: usize,
    /// The `NX` given.
    pub nx: usize,
    /// The `NU` given.
    pub nu: usize,
}

impl fmt::Display for TeamSizeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "a team of {} quadrotors needs NX = {} and NU = {}, got NX = {} and NU = {}",
            self.vehicles,
            QUAD_NX * self.vehicles,
            QUAD_NU * self.vehicles,
            self.nx,
            self.nu
        )
    }
}

impl core::error::Error for TeamSizeError {}

/// `M` quadrotors stacked in the partitioned layout of the [module docs](self).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Team<T, const M: usize, const NX: usize, const NU: usize> {
    quad: Quadrotor<T>,
}

/// Three quadrotors: 48 states, 12 controls.
pub type QuadTeam3<T> = Team<T, 3, 48, 12>;
/// Nine quadrotors: 144 states, 36 controls.
pub type QuadTeam9<T> = Team<T, 9, 144, 36>;

/// Checks `NX = 16 M`, `NU = 4 M` (shared by the team model and the team cost).
pub(crate) fn check_team_size<const M: usize, const NX: usize, const NU: usize>()
-> Result<(), TeamSizeError> {
    if NX == QUAD_NX * M && NU == QUAD_NU * M && M > 0 {
        Ok(())
    } else {
        Err(TeamSizeError {
            vehicles: M,
            nx: NX,
            nu: NU,
        })
    }
}

/// Where state `k` of vehicle `i` (single-quadrotor layout) lies in the state of an
/// `m`-vehicle team: the `12 m` body states first, then the `4 m` rotor speeds.
pub const fn team_index(m: usize, i: usize, k: usize) -> usize {
    mppi_core::plant::team_state_index(m, BODY_NX + QUAD_NU, BODY_NX, i, k)
}

/// Reads vehicle `i`'s state in the single-quadrotor layout from a partitioned team state with
/// `m` vehicles. Entries outside `x` read as zero (never the case for a size-checked team).
pub fn vehicle_state<T: Real, const NX: usize>(
    x: &SVector<T, NX>,
    m: usize,
    i: usize,
) -> SVector<T, QUAD_NX> {
    let mut s = SVector::<T, QUAD_NX>::zeros();
    for (k, e) in s.iter_mut().enumerate() {
        let idx = team_index(m, i, k);
        *e = x.get(idx).copied().unwrap_or_else(T::zero);
    }
    s
}

/// Writes vehicle `i`'s single-quadrotor state `s` into a partitioned team state with `m`
/// vehicles (entries outside `x` are skipped).
pub fn set_vehicle_state<T: Real, const NX: usize>(
    x: &mut SVector<T, NX>,
    m: usize,
    i: usize,
    s: &SVector<T, QUAD_NX>,
) {
    for (k, v) in s.iter().enumerate() {
        let idx = team_index(m, i, k);
        if let Some(e) = x.get_mut(idx) {
            *e = *v;
        }
    }
}

impl<T: Real, const M: usize, const NX: usize, const NU: usize> Team<T, M, NX, NU> {
    /// A team of `M` copies of `quad`; `Err` unless `NX = 16 M` and `NU = 4 M` (and `M > 0`).
    pub fn new(quad: Quadrotor<T>) -> Result<Self, TeamSizeError> {
        check_team_size::<M, NX, NU>()?;
        Ok(Self { quad })
    }

    /// The vehicle model shared by all members.
    pub fn quadrotor(&self) -> &Quadrotor<T> {
        &self.quad
    }

    /// Vehicle `i`'s 16 states (single-quadrotor layout).
    pub fn vehicle(&self, x: &SVector<T, NX>, i: usize) -> SVector<T, QUAD_NX> {
        vehicle_state(x, M, i)
    }

    /// Stacks single-quadrotor states into a team state.
    pub fn stack(&self, vehicles: &[SVector<T, QUAD_NX>; M]) -> SVector<T, NX> {
        let mut x = SVector::<T, NX>::zeros();
        for (i, s) in vehicles.iter().enumerate() {
            set_vehicle_state(&mut x, M, i, s);
        }
        x
    }

    /// Every vehicle's hover control ([`Quadrotor::hover_control`]), stacked.
    pub fn hover_control(&self) -> SVector<T, NU> {
        SVector::<T, NU>::repeat(self.quad.hover_rpm() - self.quad.control_offset)
    }

    fn vehicle_control(u: &SVector<T, NU>, i: usize) -> SVector<T, QUAD_NU> {
        let mut v = SVector::<T, QUAD_NU>::zeros();
        for (k, e) in v.iter_mut().enumerate() {
            *e = u.get(QUAD_NU * i + k).copied().unwrap_or_else(T::zero);
        }
        v
    }
}

impl<T: Real, const M: usize, const NX: usize, const NU: usize> Dynamics<T, NX, NU>
    for Team<T, M, NX, NU>
{
    const ACTUATED_START: usize = BODY_NX * M;

    fn drift(&self, x: &SVector<T, NX>, t: T) -> SVector<T, NX> {
        let mut dx = SVector::<T, NX>::zeros();
        for i in 0..M {
            let d = self.quad.drift(&vehicle_state(x, M, i), t);
            set_vehicle_state(&mut dx, M, i, &d);
        }
        dx
    }

    /// Each vehicle's [`Quadrotor::vector_field`], so that a control offset is added to the
    /// commands as the single vehicle adds it.
    fn vector_field(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T) -> SVector<T, NX> {
        let mut dx = SVector::<T, NX>::zeros();
        for i in 0..M {
            let v = vehicle_state(x, M, i);
            let d = self.quad.vector_field(&v, &Self::vehicle_control(u, i), t);
            set_vehicle_state(&mut dx, M, i, &d);
        }
        dx
    }

    fn control_matrix(&self, _x: &SVector<T, NX>, _t: T) -> SMatrix<T, NX, NU> {
        let mut g = SMatrix::<T, NX, NU>::zeros();
        for j in 0..NU {
            if let Some(e) = g.get_mut((BODY_NX * M + j, j)) {
                *e = self.quad.motor_gain;
            }
        }
        g
    }

    fn control_effect(&self, _x: &SVector<T, NX>, u: &SVector<T, NU>, _t: T) -> SVector<T, NX> {
        let mut e = SVector::<T, NX>::zeros();
        for (j, uj) in u.iter().enumerate() {
            if let Some(v) = e.get_mut(BODY_NX * M + j) {
                *v = self.quad.motor_gain * *uj;
            }
        }
        e
    }
}

impl<T: Real, const M: usize, const NX: usize, const NU: usize> Team<T, M, NX, NU> {
    /// The control of vehicle `i` out of a stacked control (for per-vehicle diagnostics).
    pub fn control_of(&self, u: &SVector<T, NU>, i: usize) -> SVector<T, QUAD_NU> {
        Self::vehicle_control(u, i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4;

    #[test]
    fn wrong_sizes_are_rejected() {
        let q = Quadrotor::<f64>::default();
        assert!(QuadTeam3::new(q).is_ok());
        assert!(QuadTeam9::new(q).is_ok());
        let err = Team::<f64, 3, 48, 11>::new(q).unwrap_err();
        assert_eq!(err.nu, 11);
        assert!(std::format!("{err}").contains("NU = 12"));
        assert!(Team::<f64, 2, 48, 8>::new(q).is_err());
        assert!(Team::<f64, 0, 0, 0>::new(q).is_err());
    }

    #[test]
    fn actuated_block_is_the_trailing_rotor_block() {
        assert_eq!(
            <QuadTeam3<f64> as Dynamics<f64, 48, 12>>::ACTUATED_START,
            36
        );
        assert_eq!(
            <QuadTeam9<f64> as Dynamics<f64, 144, 36>>::ACTUATED_START,
            108
        );
        let team = QuadTeam3::new(Quadrotor::<f64>::default()).unwrap();
        let g = team.control_matrix(&SVector::zeros(), 0.0);
        for r in 0..36 {
            assert_eq!(g.row(r).norm(), 0.0);
        }
        // Block diagonal: vehicle i's rotor states depend only on vehicle i's controls.
        for j in 0..12 {
            for r in 36..48 {
                let expected = if r - 36 == j { 20.0 } else { 0.0 };
                assert_eq!(g[(r, j)], expected);
            }
        }
    }

    #[test]
    fn stacking_round_trips_and_matches_single_vehicle_dynamics() {
        let q = Quadrotor::<f64>::default();
        let team = QuadTeam3::new(q).unwrap();
        let mut vehicles = [
            q.hover_state(0.0, 0.0, 2.0),
            q.hover_state(1.0, 2.0, 3.0),
            q.hover_state(-1.0, 0.5, 1.0),
        ];
        vehicles[1][7] = 0.2;
        vehicles[2][9] = 0.5;
        vehicles[2][13] += 40.0;
        let x = team.stack(&vehicles);
        let mut u = team.hover_control();
        u[5] += 100.0;
        let dx = team.vector_field(&x, &u, 0.0);
        for (i, v) in vehicles.iter().enumerate() {
            assert_eq!(team.vehicle(&x, i), *v);
            let single = q.vector_field(v, &team.control_of(&u, i), 0.0);
            assert!((team.vehicle(&dx, i) - single).norm() < 1e-12);
        }
        assert!(
            (team.control_matrix(&x, 0.0) * u - team.control_effect(&x, &u, 0.0)).norm() < 1e-9
        );
    }

    #[test]
    fn hover_relative_team_hovers_at_zero_control() {
        let q = Quadrotor::<f64>::default().hover_relative();
        let team = QuadTeam3::new(q).unwrap();
        assert_eq!(team.hover_control(), SVector::<f64, 12>::zeros());
        let x = team.stack(&[q.hover_state(0.0, 0.0, 2.0); 3]);
        assert!(team.vector_field(&x, &team.hover_control(), 0.0).norm() < 1e-9);
    }

    #[test]
    fn hovering_team_stays_put() {
        let q = Quadrotor::<f64>::default();
        let team = QuadTeam9::new(q).unwrap();
        let vehicles: [SVector<f64, 16>; 9] =
            core::array::from_fn(|i| q.hover_state(f64::from(i as u8), 0.0, 2.0));
        let x0 = team.stack(&vehicles);
        let x = rk4(&team, &x0, &team.hover_control(), 0.0, 1.0, 50);
        assert!((x - x0).norm() < 1e-8);
    }
}
