//! The team forest cost of Sec. VI.D: each vehicle's Sec. VI.C terms plus a pairwise separation
//! penalty, for the partitioned team layout of [`crate::models::team`].

use mppi_core::{Cost, Real};
use nalgebra::{SVector, Vector3};

use super::quadrotor::{ForestScene, body_terms};
use crate::env::obstacles::ObstacleIndex;
use crate::models::quadrotor::{QUAD_NU, QUAD_NX};
use crate::models::team::{BODY_NX, TeamSizeError};
use crate::models::team_flight::{SEPARATION_DISTANCE, SEPARATION_WEIGHT};

/// `q(x) = sum_i q_i(x_i) + sum_{i<j} s(|p_i - p_j|)` for `M` quadrotors, per unit time.
///
/// - `q_i` is the single-vehicle forest cost ([`ForestScene::vehicle_cost`]) with vehicle `i`'s
///   own goal `goals[i]` (a formation slot), so the team is coupled only through this cost.
/// - The separation penalty (ours; the paper does not print one) is
///   `s(r) = w_sep (r_sep - r)^2` for `r < r_sep` (defaults `w_sep = 1000 /m^2`, `r_sep = 1 m`),
///   zero beyond; `r` is the 3-D distance between the vehicles' centres.
/// - Two vehicles closer than twice the vehicle radius collide: that adds the crash weight
///   (1000) once per pair and ends the rollout, like a crash into a trunk. Any vehicle's crash
///   ends the whole team's rollout (the state is frozen as a whole).
///
/// `NX` must be `16 M` ([`TeamForestCost::new`] checks).
#[derive(Clone, Copy, Debug)]
pub struct TeamForestCost<T, G, const M: usize, const NX: usize> {
    /// The world, shared by all vehicles.
    pub scene: ForestScene<T, G>,
    /// Each vehicle's desired position \[m\].
    pub goals: [Vector3<T>; M],
    /// Separation penalty weight `w_sep` \[1/m^2\].
    pub separation_weight: T,
    /// Separation distance `r_sep` below which the penalty applies \[m\].
    pub separation_distance: T,
}

impl<T: Real, G: ObstacleIndex<T>, const M: usize, const NX: usize> TeamForestCost<T, G, M, NX> {
    /// The team cost with the default separation penalty; `Err` unless `NX = 16 M`.
    pub fn new(scene: ForestScene<T, G>, goals: [Vector3<T>; M]) -> Result<Self, TeamSizeError> {
        if M == 0 || NX != QUAD_NX * M {
            return Err(TeamSizeError {
                vehicles: M,
                nx: NX,
                nu: QUAD_NU * M,
            });
        }
        Ok(Self {
            scene,
            goals,
            separation_weight: T::c(SEPARATION_WEIGHT),
            separation_distance: T::c(SEPARATION_DISTANCE),
        })
    }

    fn positions(x: &SVector<T, NX>) -> [Vector3<T>; M] {
        core::array::from_fn(|i| body_terms(x, BODY_NX * i).0)
    }

    /// Whether any two vehicles are closer than twice the vehicle radius.
    pub fn collided(&self, x: &SVector<T, NX>) -> bool {
        self.colliding_vehicle(x).is_some()
    }

    /// The first vehicle closer than twice the vehicle radius to a later one, if any.
    pub fn colliding_vehicle(&self, x: &SVector<T, NX>) -> Option<usize> {
        let p = Self::positions(x);
        let limit = self.scene.vehicle_radius + self.scene.vehicle_radius;
        p.iter()
            .enumerate()
            .position(|(i, a)| p.iter().skip(i + 1).any(|b| (a - b).norm() < limit))
    }

    /// The pairwise separation penalty plus the crash weight for colliding pairs.
    pub fn separation(&self, x: &SVector<T, NX>) -> T {
        let p = Self::positions(x);
        let limit = self.scene.vehicle_radius + self.scene.vehicle_radius;
        let mut s = T::zero();
        for (i, a) in p.iter().enumerate() {
            for b in p.iter().skip(i + 1) {
                let r = (a - b).norm();
                if r < self.separation_distance {
                    let gap = self.separation_distance - r;
                    s += self.separation_weight * gap * gap;
                }
                if r < limit {
                    s += self.scene.weights.crash;
                }
            }
        }
        s
    }
}

impl<T: Real, G: ObstacleIndex<T>, const M: usize, const NX: usize> TeamForestCost<T, G, M, NX> {
    /// Whether any vehicle hits the ground or a trunk (trunks as at time `t`), or two vehicles
    /// collide.
    pub fn crashed_at(&self, x: &SVector<T, NX>, t: T) -> bool {
        (0..M).any(|i| self.scene.crashed(&body_terms(x, BODY_NX * i).0, t)) || self.collided(x)
    }

    /// `q(x)` with the obstacles at time `t`.
    pub fn running_at(&self, x: &SVector<T, NX>, t: T) -> T {
        let mut q = self.separation(x);
        for (i, goal) in self.goals.iter().enumerate() {
            let (p, v, psi) = body_terms(x, BODY_NX * i);
            q += self.scene.vehicle_cost(&p, &v, psi, goal, t);
        }
        q
    }
}

impl<T: Real, G: ObstacleIndex<T>, const M: usize, const NX: usize> Cost<T, NX>
    for TeamForestCost<T, G, M, NX>
{
    fn running(&self, x: &SVector<T, NX>, step: usize) -> T {
        self.running_at(x, self.scene.time_of(step))
    }

    fn terminated(&self, x: &SVector<T, NX>) -> bool {
        self.crashed_at(x, self.scene.start_time)
    }

    fn terminated_at(&self, x: &SVector<T, NX>, step: usize) -> bool {
        self.crashed_at(x, self.scene.time_of(step))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costs::quadrotor::ForestCost;
    use crate::env::obstacles::{Cylinder, GridLayout, ObstacleGrid, Rect};
    use crate::models::quadrotor::Quadrotor;
    use crate::models::team::QuadTeam3;

    #[test]
    fn team_cost_is_the_sum_of_vehicle_costs_plus_separation() {
        let area = Rect {
            x_min: 0.0,
            x_max: 20.0,
            y_min: -5.0,
            y_max: 5.0,
        };
        let obs = [
            Cylinder::fixed(10.0, 0.0, 0.5),
            Cylinder::fixed(5.0, 3.0, 0.4),
        ];
        let layout = GridLayout::covering(&area, 2.0);
        let mut starts = [0u32; 51];
        let mut items = [0u32; 2];
        let grid = ObstacleGrid::build(layout, &obs, 0.0, None, &mut starts, &mut items).unwrap();
        let scene = ForestScene::new(grid);
        let goals = [
            Vector3::new(20.0, -1.0, 2.0),
            Vector3::new(20.0, 0.0, 2.0),
            Vector3::new(20.0, 1.0, 2.0),
        ];
        let cost = TeamForestCost::<f64, _, 3, 48>::new(scene, goals).unwrap();
        let q = Quadrotor::<f64>::default();
        let team = QuadTeam3::new(q).unwrap();
        let mut vehicles = [
            q.hover_state(2.0, -1.0, 2.0),
            q.hover_state(2.0, -0.4, 2.0),
            q.hover_state(3.0, 2.0, 1.0),
        ];
        vehicles[2][4] = 1.5;
        let x = team.stack(&vehicles);
        let single: f64 = (0..3)
            .map(|i| {
                ForestCost {
                    scene,
                    goal: goals[i],
                }
                .running(&vehicles[i], 4)
            })
            .sum();
        // Vehicles 0 and 1 are 0.6 m apart: 1000 * 0.4^2 = 160; the others are far apart.
        assert!((cost.running(&x, 4) - single - 160.0).abs() < 1e-9);
        assert!(!cost.terminated(&x));
        // Two vehicles 0.2 m apart (< 2 * 0.15 m) collide.
        vehicles[1] = q.hover_state(2.0, -0.8, 2.0);
        let x = team.stack(&vehicles);
        assert!(cost.terminated(&x));
        let single: f64 = (0..3)
            .map(|i| {
                ForestCost {
                    scene,
                    goal: goals[i],
                }
                .running(&vehicles[i], 4)
            })
            .sum();
        assert!((cost.running(&x, 4) - single - 1000.0 * 0.8f64.powi(2) - 1000.0).abs() < 1e-9);
        assert!(TeamForestCost::<f64, _, 3, 47>::new(scene, goals).is_err());
    }

    /// A team of one, controlled by MPPI, flies exactly like the single quadrotor: the team
    /// layout, dynamics and cost reduce to the single-vehicle ones.
    #[test]
    fn a_team_of_one_is_the_single_quadrotor_under_mppi() {
        use crate::models::team::Team;
        use mppi_core::{Mppi, MppiParams, ReferenceEngine};
        let area = Rect {
            x_min: 0.0,
            x_max: 20.0,
            y_min: -5.0,
            y_max: 5.0,
        };
        let obs = [
            Cylinder::fixed(3.0, 0.3, 0.5),
            Cylinder::fixed(6.0, -1.0, 0.4),
        ];
        let layout = GridLayout::covering(&area, 2.0);
        let mut starts = [0u32; 51];
        let mut items = [0u32; 2];
        let grid = ObstacleGrid::build(layout, &obs, 0.0, None, &mut starts, &mut items).unwrap();
        let scene = ForestScene::new(grid);
        let goal = Vector3::new(15.0, 0.0, 2.0);
        let q = Quadrotor::<f64>::default().hover_relative();
        let team = Team::<f64, 1, 16, 4>::new(q).unwrap();
        let mut params = MppiParams::<f64, 4>::isotropic(0.01, 50.0, 0.02, 16, 5.0);
        params.seed = 9;
        let mut a = Mppi::<f64, 16, 4, 20>::new(params).unwrap();
        let mut b = Mppi::<f64, 16, 4, 20>::new(params).unwrap();
        let mut ea = ReferenceEngine::new(q, ForestCost { scene, goal });
        let mut eb = ReferenceEngine::new(
            team,
            TeamForestCost::<f64, _, 1, 16>::new(scene, [goal]).unwrap(),
        );
        let x = q.hover_state(0.0, 0.0, 2.0);
        for i in 0..3 {
            let t = f64::from(i) * 0.02;
            let ua = a.step(&mut ea, &x, t).unwrap();
            let ub = b.step(&mut eb, &x, t).unwrap();
            assert!(
                (ua.control - ub.control).norm() < 1e-9,
                "{} vs {}",
                ua.control,
                ub.control
            );
        }
        assert_eq!(team.hover_control(), q.hover_control());
    }
}
