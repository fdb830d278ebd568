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
mod tests;
