//! A team of `M` quadrotors flying the forest of Sec. VI.D, written once for every engine: each
//! vehicle is [`ForestFlight`]'s quadrotor with its forest cost, heading for its own goal; the
//! team adds a separation penalty and a crash when two vehicles touch (the cost of
//! [`TeamForestCost`](crate::costs::team::TeamForestCost) as a [`Plant`]).
//!
//! The state is laid out as [`Team`](super::team::Team)'s: the `12 M` body states first
//! (vehicle `i` at `12 i`), then the `4 M` rotor speeds (vehicle `i` at `12 M + 4 i`); vehicle
//! `i`'s controls are `4 i .. 4 i + 4`. Any vehicle's crash (trunk, ground, another vehicle)
//! ends the team's rollout.
//!
//! The team is a [`TeamPlant`] too: the same pieces, vehicle by vehicle, which the GPU engine
//! runs with one invocation per vehicle (`mppi_host_gpu::gpu::WgslPlant::team`).

use core::marker::PhantomData;

use mppi_core::plant::{
    ModelScalar, Of, Parameters, Plant, PlantCost, PlantParams, Query, TeamPlant, team_positions,
    team_state_index, vehicle_state,
};

use super::forest_flight::{
    ForestFlight, ForestFlightParams, ForestFlightParamsOf, cost_at, crash_and_clearance,
};
use super::quadrotor::{QUAD_NU, QUAD_NX};

/// Distance between neighbouring formation slots \[m\].
pub const FORMATION_SPACING: f64 = 2.0;
/// Weight `w_sep` of the separation penalty `w_sep (r_sep - r)^2` \[1/m^2\].
pub const SEPARATION_WEIGHT: f64 = 1000.0;
/// Separation `r_sep` below which the penalty applies \[m\].
pub const SEPARATION_DISTANCE: f64 = 1.0;
/// Most vehicles a team holds goals for (its parameters are one block, the GPU's included).
pub const MAX_TEAM: usize = 9;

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

/// A team's constants: one vehicle's ([`ForestFlightParams`], whose goal the team does not read),
/// the separation penalty's, and each vehicle's goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeamFlightParams {
    /// One vehicle's dynamics, weights, crash geometry and clock.
    pub vehicle: ForestFlightParams,
    /// `w_sep` \[1/m^2\].
    pub separation_weight: f64,
    /// `r_sep` \[m\].
    pub separation_distance: f64,
    /// Vehicle `i`'s goal `(x, y, z)` (those past the team's last vehicle are not read).
    pub goals: [[f64; 3]; MAX_TEAM],
}

impl TeamFlightParams {
    /// `vehicle`'s constants for an `m`-vehicle formation around `vehicle`'s goal: vehicle `i`
    /// flies to the goal plus [`formation_slot`]`(i, m)`, with the default separation penalty.
    pub fn formation(vehicle: ForestFlightParams, m: usize) -> Self {
        let goals = core::array::from_fn(|i| {
            let (dx, dy) = formation_slot(i, m);
            [vehicle.goal_x + dx, vehicle.goal_y + dy, vehicle.goal_z]
        });
        Self {
            vehicle,
            separation_weight: SEPARATION_WEIGHT,
            separation_distance: SEPARATION_DISTANCE,
            goals,
        }
    }
}

/// [`TeamFlightParams`] lifted to the scalar `S` a plant is evaluated on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeamFlightParamsOf<S> {
    /// One vehicle's.
    pub vehicle: ForestFlightParamsOf<S>,
    /// `w_sep`.
    pub separation_weight: S,
    /// `r_sep`.
    pub separation_distance: S,
    /// Each vehicle's goal.
    pub goals: [[S; 3]; MAX_TEAM],
}

const VEHICLE_NAMES: &[&str] = <ForestFlightParams as Parameters>::NAMES;
const TEAM_NAMES: [&str; 2 + 3 * MAX_TEAM] = [
    "separation_weight",
    "separation_distance",
    "goal_0_x",
    "goal_0_y",
    "goal_0_z",
    "goal_1_x",
    "goal_1_y",
    "goal_1_z",
    "goal_2_x",
    "goal_2_y",
    "goal_2_z",
    "goal_3_x",
    "goal_3_y",
    "goal_3_z",
    "goal_4_x",
    "goal_4_y",
    "goal_4_z",
    "goal_5_x",
    "goal_5_y",
    "goal_5_z",
    "goal_6_x",
    "goal_6_y",
    "goal_6_z",
    "goal_7_x",
    "goal_7_y",
    "goal_7_z",
    "goal_8_x",
    "goal_8_y",
    "goal_8_z",
];
const NAMES_LEN: usize = VEHICLE_NAMES.len() + TEAM_NAMES.len();
/// The vehicle's names, then the team's.
const NAMES: [&str; NAMES_LEN] = {
    let mut out = [""; NAMES_LEN];
    let mut i = 0;
    while i < VEHICLE_NAMES.len() {
        out[i] = VEHICLE_NAMES[i];
        i += 1;
    }
    let mut k = 0;
    while k < TEAM_NAMES.len() {
        out[VEHICLE_NAMES.len() + k] = TEAM_NAMES[k];
        k += 1;
    }
    out
};

impl TeamFlightParams {
    /// The team's own values in [`TEAM_NAMES`] order.
    fn team_values(&self) -> [f64; 2 + 3 * MAX_TEAM] {
        let mut v = [0.0; 2 + 3 * MAX_TEAM];
        v[0] = self.separation_weight;
        v[1] = self.separation_distance;
        for (d, g) in v[2..].chunks_exact_mut(3).zip(&self.goals) {
            d.copy_from_slice(g);
        }
        v
    }
}

impl Parameters for TeamFlightParams {
    type Of<S: ModelScalar> = TeamFlightParamsOf<S>;
    const NAMES: &'static [&'static str] = &NAMES;

    #[inline(always)]
    fn lift<S: ModelScalar>(&self, mut f: impl FnMut(usize, f64) -> S) -> TeamFlightParamsOf<S> {
        let vehicle = self.vehicle.lift(&mut f);
        let n = VEHICLE_NAMES.len();
        let own = self.team_values();
        let zero = S::constant(0.0);
        let mut lifted = [zero; 2 + 3 * MAX_TEAM];
        // A loop, not `array::map` with a closure: see `TeamFlight::vector_field`.
        for (i, (l, v)) in lifted.iter_mut().zip(own).enumerate() {
            *l = f(n + i, v);
        }
        let mut goals = [[zero; 3]; MAX_TEAM];
        for (g, l) in goals.iter_mut().zip(lifted[2..].chunks_exact(3)) {
            g.copy_from_slice(l);
        }
        TeamFlightParamsOf {
            vehicle,
            separation_weight: lifted[0],
            separation_distance: lifted[1],
            goals,
        }
    }

    fn value(&self, i: usize) -> Option<f64> {
        match i.checked_sub(VEHICLE_NAMES.len()) {
            None => self.vehicle.value(i),
            Some(k) => self.team_values().get(k).copied(),
        }
    }
}

/// `NX` and `NU` are not `16 M` and `4 M`, or the team has no vehicle or more than
/// [`MAX_TEAM`].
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
        if self.vehicles == 0 || self.vehicles > MAX_TEAM {
            return write!(
                f,
                "a team has 1 to {MAX_TEAM} quadrotors, not {}",
                self.vehicles
            );
        }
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

/// `M` quadrotors flying through trunks `E`, each to its goal in `params` (`NX = 16 M`,
/// `NU = 4 M`).
#[derive(Clone, Debug, PartialEq)]
pub struct TeamFlight<E, const M: usize, const NX: usize, const NU: usize> {
    /// One vehicle's constants, weights and clock, the separation penalty and the goals.
    pub params: TeamFlightParams,
    /// The trunks.
    pub trunks: E,
    shape: PhantomData<[(); M]>,
}

impl<E, const M: usize, const NX: usize, const NU: usize> TeamFlight<E, M, NX, NU> {
    /// The team, refused unless `1 <= M <= MAX_TEAM`, `NX = 16 M` and `NU = 4 M`.
    pub fn new(params: TeamFlightParams, trunks: E) -> Result<Self, TeamShapeError> {
        if M == 0 || M > MAX_TEAM || NX != QUAD_NX * M || NU != QUAD_NU * M {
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
    type Params = TeamFlightParams;
    type Env = E;
    const NAME: &'static str = "quadrotor team in the forest";
    fn params(&self) -> &TeamFlightParams {
        &self.params
    }
    fn env(&self) -> &E {
        &self.trunks
    }
}

/// The separation penalty of two vehicles at `a` and `b`, the crash weight if they touch, and
/// whether they do.
#[inline(always)]
fn pair<S: ModelScalar>(p: &TeamFlightParamsOf<S>, a: [S; 3], b: [S; 3]) -> (S, S, S::Mask) {
    let zero = S::constant(0.0);
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    let r = (dx * dx + dy * dy + dz * dz).sqrt();
    let gap = p.separation_distance - r;
    let penalty = S::select(
        r.lt(p.separation_distance),
        p.separation_weight * gap * gap,
        zero,
    );
    let touch = r.lt(p.vehicle.vehicle_radius + p.vehicle.vehicle_radius);
    (penalty, S::select(touch, p.vehicle.w_crash, zero), touch)
}

/// The separation penalty and whether two vehicles touch, over every pair.
#[inline(always)]
fn separation<E: Query<3>, S: ModelScalar, const M: usize, const NX: usize, const NU: usize>(
    p: &TeamFlightParamsOf<S>,
    x: &[S; NX],
) -> (S, S::Mask) {
    let mut team = [[S::constant(0.0); 3]; MAX_TEAM];
    team_positions::<TeamFlight<E, M, NX, NU>, S, NX, NU, QUAD_NX, QUAD_NU>(x, &mut team);
    let (mut penalty, mut collided) = (S::constant(0.0), S::never());
    for (a, pa) in team.iter().enumerate().take(M) {
        for pb in team.iter().take(M).skip(a + 1) {
            let (sep, crash, touch) = pair(p, *pa, *pb);
            penalty = penalty + sep;
            penalty = penalty + crash;
            collided = collided | touch;
        }
    }
    (penalty, collided)
}

/// Vehicle `j`'s goal, `j` a scalar: a select over the team's goals, so that every vehicle
/// runs the same code (`j` is exact: a small integer).
#[inline(always)]
fn goal_of<S: ModelScalar, const M: usize>(p: &TeamFlightParamsOf<S>, j: S) -> [S; 3] {
    let mut goal = p.goals[0];
    for (l, g) in p.goals.iter().enumerate().take(M).skip(1) {
        let here = j.gt(S::constant(l as f64 - 0.5));
        for (o, v) in goal.iter_mut().zip(g) {
            *o = S::select(here, *v, *o);
        }
    }
    goal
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
        let (mut q, mut crashed) = separation::<E, S, M, NX, NU>(p, x);
        for (i, goal) in p.goals.iter().enumerate().take(M) {
            let v = vehicle_state::<Self, S, NX, NU, QUAD_NX, QUAD_NU>(x, i);
            let (crash, clearance) = crash_and_clearance(&p.vehicle, trunks, &v, elapsed);
            q = q + cost_at(&p.vehicle, &v, crash, clearance, *goal);
            crashed = crashed | crash;
        }
        (q, crashed)
    }
}

/// The trunks' age at the end of step `step` (after `step + 1` steps).
#[inline(always)]
fn age_after<S: ModelScalar>(p: &ForestFlightParamsOf<S>, steps: S) -> S {
    p.field_age + steps * p.clock_dt
}

impl<E: Query<3>, const M: usize, const NX: usize, const NU: usize> PlantCost<NX>
    for TeamFlight<E, M, NX, NU>
{
    const CAN_TERMINATE: bool = true;

    /// The sum of the vehicles' forest costs (each to its goal) plus the separation penalty and
    /// the crash weight for each pair that touches, the trunks where they are at the end of
    /// step `step`.
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, trunks: &E, x: &[S; NX], step: S) -> S {
        let elapsed = age_after(&p.vehicle, step + S::constant(1.0));
        Self::cost_and_crash(p, trunks, x, elapsed).0
    }

    /// Any vehicle below the ground or inside a trunk (inflated by its radius), or two
    /// vehicles touching, with the trunks where they are after `steps` steps.
    #[inline(always)]
    fn terminated<S: ModelScalar>(p: &Of<Self, S>, trunks: &E, x: &[S; NX], steps: S) -> S::Mask {
        Self::cost_and_crash(p, trunks, x, age_after(&p.vehicle, steps)).1
    }

    /// One set of lookups for both.
    #[inline(always)]
    fn running_and_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        trunks: &E,
        x: &[S; NX],
        step: S,
    ) -> (S, S::Mask) {
        let elapsed = age_after(&p.vehicle, step + S::constant(1.0));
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
            let v = vehicle_state::<Self, S, NX, NU, QUAD_NX, QUAD_NU>(x, i);
            // A loop, not `array::from_fn`: closures are not inlined into the SIMD engine's
            // instruction-set wrappers.
            let mut ui = [zero; 4];
            for (j, e) in ui.iter_mut().enumerate() {
                *e = u.get(QUAD_NU * i + j).copied().unwrap_or(zero);
            }
            let f = <Self as TeamPlant<NX, NU, QUAD_NX, QUAD_NU>>::vehicle_field(p, &v, &ui, t);
            for (k, fk) in f.into_iter().enumerate() {
                if let Some(d) = dx.get_mut(team_state_index(M, QUAD_NX, BODY, i, k)) {
                    *d = fk;
                }
            }
        }
        dx
    }
}

impl<E: Query<3>, const M: usize, const NX: usize, const NU: usize>
    TeamPlant<NX, NU, QUAD_NX, QUAD_NU> for TeamFlight<E, M, NX, NU>
{
    const VEHICLES: usize = M;
    const LEADING: usize = BODY;

    #[inline(always)]
    fn vehicle_field<S: ModelScalar>(
        p: &Of<Self, S>,
        x: &[S; QUAD_NX],
        u: &[S; QUAD_NU],
        t: S,
    ) -> [S; QUAD_NX] {
        <ForestFlight<E> as Plant<16, 4>>::vector_field(&p.vehicle, x, u, t)
    }

    /// Vehicle `j`'s forest cost to its goal, plus the separation penalty and crash weight of
    /// each pair `(j, l)` with `l > j` (so the shares add up to the team's `q`).
    #[inline(always)]
    fn vehicle_running<S: ModelScalar>(
        p: &Of<Self, S>,
        trunks: &E,
        j: S,
        x: &[S; QUAD_NX],
        team: &[[S; 3]],
        step: S,
    ) -> S {
        let elapsed = age_after(&p.vehicle, step + S::constant(1.0));
        let (crash, clearance) = crash_and_clearance(&p.vehicle, trunks, x, elapsed);
        let mut q = cost_at(&p.vehicle, x, crash, clearance, goal_of::<S, M>(p, j));
        let zero = S::constant(0.0);
        for (l, other) in team.iter().enumerate().take(M) {
            let (sep, hit, _) = pair(p, [x[0], x[1], x[2]], *other);
            let owned = j.lt(S::constant(l as f64 - 0.5));
            q = q + S::select(owned, sep + hit, zero);
        }
        q
    }

    /// Vehicle `j` below the ground, inside a trunk, or touching another vehicle.
    #[inline(always)]
    fn vehicle_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        trunks: &E,
        j: S,
        x: &[S; QUAD_NX],
        team: &[[S; 3]],
        steps: S,
    ) -> S::Mask {
        let (mut crashed, _) =
            crash_and_clearance(&p.vehicle, trunks, x, age_after(&p.vehicle, steps));
        for (l, other) in team.iter().enumerate().take(M) {
            let (_, _, touch) = pair(p, [x[0], x[1], x[2]], *other);
            let l = S::constant(l as f64);
            let other_vehicle = j.lt(l - S::constant(0.5)) | j.gt(l + S::constant(0.5));
            crashed = crashed | (touch & other_vehicle);
        }
        crashed
    }
}

#[cfg(test)]
mod per_vehicle;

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
        let p = TeamFlightParams::formation(ForestFlightParams::default(), 3);
        assert!(TeamFlight::<(), 3, 48, 12>::new(p, ()).is_ok());
        let e = TeamFlight::<(), 3, 48, 8>::new(p, ()).unwrap_err();
        assert_eq!((e.vehicles, e.nx, e.nu), (3, 48, 8));
        assert!(e.to_string().contains("48 states and 12 controls"), "{e}");
        assert!(TeamFlight::<(), 0, 0, 0>::new(p, ()).is_err());
        let e = TeamFlight::<(), 10, 160, 40>::new(p, ()).unwrap_err();
        assert!(e.to_string().contains("1 to 9 quadrotors, not 10"), "{e}");
    }

    /// The parameter block: the vehicle's names, then the team's, each once, each value where
    /// `lift` reads it.
    #[test]
    fn the_parameters_are_the_vehicles_then_the_teams_in_one_order() {
        let mut p = TeamFlightParams::formation(ForestFlightParams::default(), 9);
        p.separation_weight = 812.0;
        p.goals[7] = [41.0, -3.5, 2.25];
        let names = <TeamFlightParams as Parameters>::NAMES;
        let vehicle = <ForestFlightParams as Parameters>::NAMES;
        assert_eq!(names.len(), vehicle.len() + 2 + 27);
        assert_eq!(&names[..vehicle.len()], vehicle);
        for (i, a) in names.iter().enumerate() {
            assert!(!a.is_empty() && !names[..i].contains(a), "{a} twice");
        }
        let mut seen = Vec::new();
        let lifted = p.lift(|i, v| {
            seen.push(i);
            assert_eq!(p.value(i), Some(v), "parameter {i} ({})", names[i]);
            v
        });
        assert_eq!(seen, (0..names.len()).collect::<Vec<_>>());
        assert_eq!(p.value(names.len()), None);
        assert_eq!(lifted.vehicle, p.vehicle.lift(|_, v| v));
        assert_eq!(lifted.separation_weight, 812.0);
        assert_eq!(lifted.goals, p.goals);
        let at = |n: &str| names.iter().position(|x| *x == n).unwrap();
        assert_eq!(p.value(at("goal_7_y")), Some(-3.5));
        assert_eq!(p.value(at("separation_distance")), Some(1.0));
        // The formation: vehicle i to the goal plus its slot.
        assert_eq!(
            p.goals[4],
            [p.vehicle.goal_x - 2.0, p.vehicle.goal_y, p.vehicle.goal_z]
        );
    }

    /// The per-vehicle view is the team: the vehicles' fields side by side, the shares adding
    /// up to `q` (to rounding), the team terminated when a vehicle is, on states with pairs in
    /// the separation band and touching, a vehicle on the ground and one in a trunk.
    #[test]
    fn the_vehicles_shares_make_up_the_team() {
        use mppi_core::plant::{team_positions, vehicle_state};
        type P = TeamFlight<Scan, 3, 48, 12>;
        let mut params =
            TeamFlightParams::formation(ForestFlightParams::default().hover_relative(), 3);
        params.goals[2] = [30.0, 4.0, 1.0];
        let plant = P::new(params, Scan(trunks())).unwrap();
        let p = params.lift(|_, v| v);
        let team = Team::<f64, 3, 48, 12>::new(Quadrotor::default().hover_relative()).unwrap();
        let (mut touching, mut crashed) = (0, 0);
        for k in 0..80 {
            let s = f64::from(k);
            let lead = state(s);
            let mut second = state(s + 0.5);
            let gap = 0.9 * (s * 0.37).sin().abs() + 0.05;
            (second[0], second[1], second[2]) = (lead[0] + gap, lead[1], lead[2]);
            let mut third = state(s + 20.0);
            if k % 9 == 0 {
                third[2] = -0.05;
            }
            let x: [f64; 48] = team.stack(&[lead, second, third]).into();
            let u: [f64; 12] = core::array::from_fn(|i| 40.0 * (s + i as f64).sin());
            let t = 0.01 * s;
            let f = <P as Plant<48, 12>>::vector_field(&p, &x, &u, t);
            let mut positions = [[0.0; 3]; 3];
            team_positions::<P, f64, 48, 12, 16, 4>(&x, &mut positions);
            let step = f64::from(k % 7);
            let (mut q, mut any) = (0.0, false);
            for j in 0..3 {
                let v = vehicle_state::<P, f64, 48, 12, 16, 4>(&x, j);
                assert_eq!(positions[j], [v[0], v[1], v[2]]);
                let uj: [f64; 4] = core::array::from_fn(|c| u[4 * j + c]);
                let fj = P::vehicle_field(&p, &v, &uj, t);
                for (sv, fv) in fj.iter().enumerate() {
                    assert_eq!(
                        *fv,
                        f[team_state_index(3, 16, 12, j, sv)],
                        "vehicle {j} state {sv}"
                    );
                }
                let jf = j as f64;
                q += P::vehicle_running(&p, plant.env(), jf, &v, &positions, step);
                any |= P::vehicle_terminated(&p, plant.env(), jf, &v, &positions, step + 1.0);
            }
            let want = P::running(&p, plant.env(), &x, step);
            assert!((q - want).abs() <= 1e-12 * want.abs(), "{k}: {q} vs {want}");
            let done = P::terminated(&p, plant.env(), &x, step + 1.0);
            assert_eq!(any, done, "{k}");
            touching += usize::from(gap < 0.3);
            crashed += usize::from(done);
        }
        assert!(
            touching > 5 && crashed > touching,
            "{touching} touching, {crashed} crashed"
        );
    }

    /// A vehicle's goal out of the team's by its index as a number, as the GPU's vehicles read
    /// it.
    #[test]
    fn each_vehicle_finds_its_own_goal() {
        let mut p = TeamFlightParams::formation(ForestFlightParams::default(), 9);
        for (j, g) in p.goals.iter_mut().enumerate() {
            *g = [j as f64, -(j as f64), 0.5 * j as f64];
        }
        let lifted = p.lift(|_, v| v);
        for j in 0..9 {
            assert_eq!(goal_of::<f64, 9>(&lifted, j as f64), p.goals[j]);
        }
        assert_eq!(goal_of::<f64, 3>(&lifted, 2.0), p.goals[2]);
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
        let params = TeamFlightParams::formation(ForestFlightParams::default().hover_relative(), 3);
        let team = Team::<f64, 3, 48, 12>::new(Quadrotor::default().hover_relative()).unwrap();
        let goals: [Vector3<f64>; 3] = core::array::from_fn(|i| Vector3::from(params.goals[i]));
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
