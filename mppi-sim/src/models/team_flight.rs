//! A team of `M` quadrotors flying the forest of Sec. VI.D in formation, written once for every
//! engine: each vehicle is [`ForestFlight`]'s quadrotor with its forest cost, heading for its own
//! formation slot; the team adds a separation penalty and a crash when two vehicles touch
//! (the cost of [`TeamForestCost`](crate::costs::team::TeamForestCost) as a [`Plant`]).
//!
//! The state is laid out as [`Team`](super::team::Team)'s: the `12 M` body states first
//! (vehicle `i` at `12 i`), then the `4 M` rotor speeds (vehicle `i` at `12 M + 4 i`); vehicle
//! `i`'s controls are `4 i .. 4 i + 4`. Any vehicle's crash (trunk, ground, another vehicle)
//! ends the team's rollout.
//!
//! The parameters are one vehicle's [`ForestFlightParams`]; their goal is the formation's: vehicle
//! `i` flies to `goal + formation_slot(i, M)`.

use core::marker::PhantomData;

use mppi_core::plant::{ModelScalar, Of, Plant, PlantCost, PlantParams, Query};

use super::forest_flight::{
    ForestFlight, ForestFlightParams, ForestFlightParamsOf, cost_at, crash_and_clearance,
};
use super::quadrotor::{QUAD_NU, QUAD_NX};
use super::team::team_index;

/// Distance between neighbouring formation slots \[m\].
pub const FORMATION_SPACING: f64 = 2.0;
/// Weight `w_sep` of the separation penalty `w_sep (r_sep - r)^2` \[1/m^2\].
pub const SEPARATION_WEIGHT: f64 = 1000.0;
/// Separation `r_sep` below which the penalty applies \[m\].
pub const SEPARATION_DISTANCE: f64 = 1.0;

/// Body states per vehicle (position, velocity, Euler angles, body rates).
const BODY: usize = QUAD_NX - QUAD_NU;

/// Vehicle `i`'s slot of an `m`-vehicle formation, relative to the formation's point: rows of at
/// most three across `y`, [`FORMATION_SPACING`] apart, each row behind the last in `x`.
pub const fn formation_slot(i: usize, m: usize) -> (f64, f64) {
    let per_row = if m <= 3 { m } else { 3 };
    let per_row = if per_row == 0 { 1 } else { per_row };
    let (row, col) = (i / per_row, i % per_row);
    (
        -(row as f64) * FORMATION_SPACING,
        (col as f64 - (per_row as f64 - 1.0) / 2.0) * FORMATION_SPACING,
    )
}

/// `NX` and `NU` are not `16 M` and `4 M`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TeamShapeError {
    /// Vehicles.
    pub vehicles: usize,
    /// The state size given.
    pub nx: usize,
    /// The control size given.
    pub nu: usize,
}

impl core::fmt::Display for TeamShapeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "a team of {} quadrotors has {} states and {} controls, not {} and {}",
            self.vehicles,
            QUAD_NX * self.vehicles,
            QUAD_NU * self.vehicles,
            self.nx,
            self.nu
        )
    }
}

impl core::error::Error for TeamShapeError {}

/// `M` quadrotors flying through trunks `E` to the formation around the goal of `params`
/// (`NX = 16 M`, `NU = 4 M`).
#[derive(Clone, Debug, PartialEq)]
pub struct TeamFlight<E, const M: usize, const NX: usize, const NU: usize> {
    /// One vehicle's constants, weights and clock; the goal is the formation's.
    pub params: ForestFlightParams,
    /// The trunks.
    pub trunks: E,
    shape: PhantomData<([(); NX], [(); NU])>,
}

impl<E, const M: usize, const NX: usize, const NU: usize> TeamFlight<E, M, NX, NU> {
    /// The team, refused unless `M >= 1`, `NX = 16 M` and `NU = 4 M`.
    pub fn new(params: ForestFlightParams, trunks: E) -> Result<Self, TeamShapeError> {
        if M == 0 || NX != QUAD_NX * M || NU != QUAD_NU * M {
            return Err(TeamShapeError {
                vehicles: M,
                nx: NX,
                nu: NU,
            });
        }
        Ok(Self {
            params,
            trunks,
            shape: PhantomData,
        })
    }
}

impl<E: Query<3>, const M: usize, const NX: usize, const NU: usize> PlantParams
    for TeamFlight<E, M, NX, NU>
{
    type Params = ForestFlightParams;
    type Env = E;
    const NAME: &'static str = "quadrotor team in the forest";
    fn params(&self) -> &ForestFlightParams {
        &self.params
    }
    fn env(&self) -> &E {
        &self.trunks
    }
}

/// Vehicle `i`'s 16 states out of the team's.
#[inline(always)]
fn vehicle<S: ModelScalar, const M: usize, const NX: usize>(x: &[S; NX], i: usize) -> [S; 16] {
    let zero = S::constant(0.0);
    let mut v = [zero; 16];
    for (k, e) in v.iter_mut().enumerate() {
        *e = x.get(team_index(M, i, k)).copied().unwrap_or(zero);
    }
    v
}

/// The separation penalty and whether two vehicles touch, over every pair.
#[inline(always)]
fn separation<S: ModelScalar, const M: usize, const NX: usize>(
    p: &ForestFlightParamsOf<S>,
    x: &[S; NX],
) -> (S, S::Mask) {
    let zero = S::constant(0.0);
    let (weight, distance) = (
        S::constant(SEPARATION_WEIGHT),
        S::constant(SEPARATION_DISTANCE),
    );
    let touching = p.vehicle_radius + p.vehicle_radius;
    let at = |k: usize| x.get(k).copied().unwrap_or(zero);
    let (mut penalty, mut collided) = (zero, S::never());
    for a in 0..M {
        for b in a + 1..M {
            let (dx, dy, dz) = (
                at(BODY * a) - at(BODY * b),
                at(BODY * a + 1) - at(BODY * b + 1),
                at(BODY * a + 2) - at(BODY * b + 2),
            );
            let r = (dx * dx + dy * dy + dz * dz).sqrt();
            let gap = distance - r;
            penalty = penalty + S::select(r.lt(distance), weight * gap * gap, zero);
            let touch = r.lt(touching);
            penalty = penalty + S::select(touch, p.w_crash, zero);
            collided = collided | touch;
        }
    }
    (penalty, collided)
}

impl<E: Query<3>, const M: usize, const NX: usize, const NU: usize> TeamFlight<E, M, NX, NU> {
    /// The team's `q` and crash at `x`, the trunks `elapsed` seconds after their own time.
    #[inline(always)]
    fn cost_and_crash<S: ModelScalar>(
        p: &Of<Self, S>,
        trunks: &E,
        x: &[S; NX],
        elapsed: S,
    ) -> (S, S::Mask) {
        let (mut q, mut crashed) = separation::<S, M, NX>(p, x);
        for i in 0..M {
            let v = vehicle::<S, M, NX>(x, i);
            let (dx, dy) = formation_slot(i, M);
            let goal = [
                p.goal_x + S::constant(dx),
                p.goal_y + S::constant(dy),
                p.goal_z,
            ];
            let (crash, clearance) = crash_and_clearance(p, trunks, &v, elapsed);
            q = q + cost_at(p, &v, crash, clearance, goal);
            crashed = crashed | crash;
        }
        (q, crashed)
    }
}

impl<E: Query<3>, const M: usize, const NX: usize, const NU: usize> PlantCost<NX>
    for TeamFlight<E, M, NX, NU>
{
    const CAN_TERMINATE: bool = true;

    /// The sum of the vehicles' forest costs (each to its slot) plus the separation penalty and
    /// the crash weight for each pair that touches, the trunks where they are at the end of
    /// step `step`.
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, trunks: &E, x: &[S; NX], step: S) -> S {
        let elapsed = p.field_age + (step + S::constant(1.0)) * p.clock_dt;
        Self::cost_and_crash(p, trunks, x, elapsed).0
    }

    /// Any vehicle below the ground or inside a trunk (inflated by its radius), or two
    /// vehicles touching, with the trunks where they are after `steps` steps.
    #[inline(always)]
    fn terminated<S: ModelScalar>(p: &Of<Self, S>, trunks: &E, x: &[S; NX], steps: S) -> S::Mask {
        let elapsed = p.field_age + steps * p.clock_dt;
        Self::cost_and_crash(p, trunks, x, elapsed).1
    }

    /// One set of lookups for both.
    #[inline(always)]
    fn running_and_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        trunks: &E,
        x: &[S; NX],
        step: S,
    ) -> (S, S::Mask) {
        let elapsed = p.field_age + (step + S::constant(1.0)) * p.clock_dt;
        Self::cost_and_crash(p, trunks, x, elapsed)
    }
}

impl<E: Query<3>, const M: usize, const NX: usize, const NU: usize> Plant<NX, NU>
    for TeamFlight<E, M, NX, NU>
{
    const ACTUATED_START: usize = BODY * M;

    /// Each vehicle's Appendix E dynamics ([`ForestFlight`]'s), side by side.
    #[inline(always)]
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; NX], u: &[S; NU], t: S) -> [S; NX] {
        let zero = S::constant(0.0);
        let mut dx = [zero; NX];
        for i in 0..M {
            let v = vehicle::<S, M, NX>(x, i);
            // A loop, not `array::from_fn`: closures are not inlined into the SIMD engine's
            // instruction-set wrappers.
            let mut ui = [zero; 4];
            for (j, e) in ui.iter_mut().enumerate() {
                *e = u.get(QUAD_NU * i + j).copied().unwrap_or(zero);
            }
            let f = <ForestFlight<E> as Plant<16, 4>>::vector_field(p, &v, &ui, t);
            for (k, fk) in f.into_iter().enumerate() {
                if let Some(d) = dx.get_mut(team_index(M, i, k)) {
                    *d = fk;
                }
            }
        }
        dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costs::quadrotor::ForestScene;
    use crate::costs::team::TeamForestCost;
    use crate::env::obstacles::{GridLayout, ObstacleGrid, Rect};
    use crate::models::forest_flight::tests::{Scan, state, trunks};
    use crate::models::quadrotor::Quadrotor;
    use crate::models::team::Team;
    use mppi_core::plant::PlantModel;
    use mppi_core::{Cost, Dynamics};
    use nalgebra::{SVector, Vector3};

    type Three = TeamFlight<Scan, 3, 48, 12>;

    #[test]
    fn a_team_of_the_wrong_shape_is_refused() {
        let p = ForestFlightParams::default();
        assert!(TeamFlight::<(), 3, 48, 12>::new(p, ()).is_ok());
        let e = TeamFlight::<(), 3, 48, 8>::new(p, ()).unwrap_err();
        assert_eq!((e.vehicles, e.nx, e.nu), (3, 48, 8));
        assert!(e.to_string().contains("48 states and 12 controls"), "{e}");
        assert!(TeamFlight::<(), 0, 0, 0>::new(p, ()).is_err());
    }

    #[test]
    fn the_slots_are_rows_of_three_two_metres_apart() {
        assert_eq!(formation_slot(0, 1), (0.0, 0.0));
        assert_eq!(
            [0, 1, 2].map(|i| formation_slot(i, 3)),
            [(0.0, -2.0), (0.0, 0.0), (0.0, 2.0)]
        );
        assert_eq!(formation_slot(4, 9), (-2.0, 0.0));
        assert_eq!(formation_slot(8, 9), (-4.0, 2.0));
    }

    /// The plant is the hand-written team: `Team<f64>`'s vector field and `TeamForestCost`'s
    /// cost and crash test over the f64 grid (the clearance looked up in f32 here), with pairs
    /// inside the separation distance and touching.
    #[test]
    fn the_team_plant_is_the_team_and_its_forest_cost() {
        let list = trunks();
        let area = Rect {
            x_min: 0.0,
            x_max: 40.0,
            y_min: -6.0,
            y_max: 6.0,
        };
        let layout = GridLayout::covering(&area, 2.0);
        let mut starts = vec![0u32; layout.cells() + 1];
        let mut items = vec![0u32; list.len()];
        let grid = ObstacleGrid::build(layout, &list, 0.0, None, &mut starts, &mut items).unwrap();
        let params = ForestFlightParams::default().hover_relative();
        let team = Team::<f64, 3, 48, 12>::new(Quadrotor::default().hover_relative()).unwrap();
        let goals: [Vector3<f64>; 3] = core::array::from_fn(|i| {
            let (dx, dy) = formation_slot(i, 3);
            Vector3::new(params.goal_x + dx, params.goal_y + dy, params.goal_z)
        });
        let cost = TeamForestCost::<f64, _, 3, 48>::new(ForestScene::new(grid), goals).unwrap();
        let model = PlantModel(Three::new(params, Scan(list.clone())).unwrap());
        let (mut near, mut touching) = (0, 0);
        for k in 0..60 {
            let s = f64::from(k);
            let lead = state(s);
            // The second vehicle close to the first (inside r_sep every time, touching now and
            // then), the third elsewhere.
            let mut second = state(s + 0.5);
            let gap = 0.9 * (s * 0.37).sin().abs() + 0.05;
            (second[0], second[1], second[2]) = (lead[0] + gap, lead[1], lead[2]);
            let x = team.stack(&[lead, second, state(s + 20.0)]);
            near += usize::from(gap < SEPARATION_DISTANCE);
            touching += usize::from(gap < 0.3);
            let u = SVector::<f64, 12>::from_fn(|i, _| 40.0 * (s + i as f64).sin());
            let (f, want) = (
                model.vector_field(&x, &u, 0.0),
                team.vector_field(&x, &u, 0.0),
            );
            for i in 0..48 {
                let tol = 1e-12 * (1.0 + want[i].abs());
                assert!(
                    (f[i] - want[i]).abs() <= tol,
                    "{i}: {} vs {}",
                    f[i],
                    want[i]
                );
            }
            let step = k as usize % 7;
            let (got, want) = (model.running(&x, step), cost.running(&x, step));
            assert!(
                (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
                "{k}: {got} vs {want}"
            );
            assert_eq!(model.terminated(&x), cost.terminated(&x), "{k}");
            assert_eq!(
                model.terminated_at(&x, step),
                cost.terminated_at(&x, step),
                "{k}"
            );
        }
        assert!(
            near == 60 && touching > 5,
            "{near} near, {touching} touching"
        );
        // Any one vehicle on the ground ends the team's rollout.
        let mut low = state(3.0);
        low[2] = -0.01;
        let x = team.stack(&[state(1.0), state(21.0), low]);
        assert!(model.terminated(&x) && cost.terminated(&x));
    }
}
